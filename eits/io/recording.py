"""The one in-memory type every step of the pipeline works on."""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
import pandas as pd


@dataclass(frozen=True)
class DeviceInfo:
    """What the .cwa header says about the device and its configuration.

    Attributes
    ----------
    device_id : int
        Full 32-bit device id (lower 16 bits | upperDeviceId << 16).
    session_id : int
        Session id from the header.
    hardware_type : int
        Header hardwareType byte (0x64 = AX6; 0x00, 0xFF, 0x17 = AX3).
    hardware : str
        ``"AX6"`` or ``"AX3"``.
    firmware : int
        Firmware revision.
    fs_nominal_hz : float
        Configured sample rate.
    acc_range_g : float
        Configured accelerometer range (+- g).
    gyr_range_dps : float or None
        Configured gyroscope range (+- deg/s); None when the gyroscope is off.
    logging_start : str, logging_end : str
        Configured logging window (device clock, ISO text; "always"/"never").
    annotations : dict
        Decoded header annotation (``name=value`` pairs).
    """

    device_id: int
    session_id: int
    hardware_type: int
    hardware: str
    firmware: int
    fs_nominal_hz: float
    acc_range_g: float
    gyr_range_dps: float | None
    logging_start: str = "always"
    logging_end: str = "never"
    annotations: dict = field(default_factory=dict)


@dataclass(frozen=True)
class Recording:
    """An IMU recording: samples, their true times, per-block metadata and QC.

    Attributes
    ----------
    t_s : ndarray, float64, shape (N,)
        Time of each sample, seconds since 1970-01-01 on the device clock read as
        UTC (the device clock carries no time zone).
    acc_g : ndarray, float32, shape (N, 3)
        Accelerometer, g, sensor frame.
    gyr_dps : ndarray, float32, shape (N, 3) or None
        Gyroscope, deg/s, sensor frame; None for an accelerometer-only device.
    blocks : DataFrame
        One row per accepted data block: ``file_block`` (index in the file),
        ``offset_bytes``, ``sequence_id``, ``sample_start``, ``sample_count``,
        ``t_s`` (time of its first sample), ``temp_c``, ``battery_v``, ``light``,
        ``events``, ``segment``.
    segments : DataFrame
        Continuous stretches of samples: ``start`` and ``stop`` sample index
        (stop exclusive), ``t_start_s``, ``t_end_s``, ``n_samples``, ``fs_hz``
        (effective rate from the block timestamps).
    device : DeviceInfo
        Header information.
    qc : dict
        Data-quality information (see :func:`eits.io.read_cwa`): skipped blocks,
        gaps, corrections applied, clipping counts, dropped bytes.
    source : str
        Path of the file the recording came from ("" if made in memory).
    history : tuple of str
        Processing steps applied since reading (e.g. ``"calibrated"``).
    """

    t_s: np.ndarray
    acc_g: np.ndarray
    gyr_dps: np.ndarray | None
    blocks: pd.DataFrame
    segments: pd.DataFrame
    device: DeviceInfo
    qc: dict[str, Any] = field(default_factory=dict)
    source: str = ""
    history: tuple[str, ...] = ()

    @property
    def n_samples(self) -> int:
        """Number of samples."""
        return int(self.t_s.shape[0])

    @property
    def duration_s(self) -> float:
        """Time from the first to the last sample, s (gaps included)."""
        return float(self.t_s[-1] - self.t_s[0]) if self.n_samples else 0.0

    @property
    def fs_hz(self) -> float:
        """Effective sample rate over all segments (samples per second of recorded time)."""
        seg = self.segments
        span = float((seg["n_samples"] / seg["fs_hz"]).sum()) if len(seg) else 0.0
        return float(seg["n_samples"].sum() / span) if span > 0 else self.device.fs_nominal_hz

    def block_temp_c(self, smooth_s: float = 0.0) -> np.ndarray:
        """Temperature per block, deg C, optionally smoothed.

        Parameters
        ----------
        smooth_s : float
            Width of a centred moving average over the blocks, s. The AX6 stores
            temperature in steps of 75/256 = 0.29 deg C; smoothing over a minute or two
            turns the staircase of a slow change into a ramp.
        """
        b = self.blocks
        temp = b["temp_c"].to_numpy(np.float64)
        if smooth_s > 0 and len(temp) > 2:
            per_block = float(np.median(b["sample_count"])) / max(self.fs_hz, 1e-9)
            k = int(round(smooth_s / per_block)) | 1
            if k > 1:
                pad = np.pad(temp, k // 2, mode="edge")
                c = np.cumsum(np.concatenate([[0.0], pad]))
                temp = (c[k:] - c[:-k]) / k
        return temp

    def block_mid(self) -> np.ndarray:
        """Sample index (fractional) of the middle of each block."""
        b = self.blocks
        return b["sample_start"].to_numpy() + 0.5 * b["sample_count"].to_numpy()

    def temp_c(self, smooth_s: float = 0.0, at: np.ndarray | None = None) -> np.ndarray:
        """Temperature per sample, deg C (float32), interpolated between block middles
        (see :meth:`block_temp_c` for ``smooth_s``); with ``at`` only at those sample
        indices (sorted; the same values)."""
        from eits._numeric import interp_sorted

        x = np.arange(self.n_samples, dtype=np.float64) if at is None else \
            np.asarray(at, np.float64)
        out = np.empty(len(x), dtype=np.float32)
        interp_sorted(x, self.block_mid(), self.block_temp_c(smooth_s), out, False)
        return out

    def select(self, start: int, stop: int) -> Recording:
        """Samples ``start:stop`` as a new recording (blocks and segments clipped to them)."""
        start, stop = max(0, int(start)), min(self.n_samples, int(stop))
        blocks, seg = clip_tables(self.blocks, self.segments, start, stop)
        return replace(
            self, t_s=self.t_s[start:stop], acc_g=self.acc_g[start:stop],
            gyr_dps=None if self.gyr_dps is None else self.gyr_dps[start:stop],
            blocks=blocks, segments=seg, history=self.history + (f"samples {start}:{stop}",),
        )

    def replace(self, **changes) -> Recording:
        """A new recording with some fields replaced (the original is untouched)."""
        return replace(self, **changes)


def clip_tables(blocks: pd.DataFrame, segments: pd.DataFrame, start: int,
                stop: int) -> tuple[pd.DataFrame, pd.DataFrame]:
    """The blocks and segments of samples ``start:stop``, their sample indices counted
    from ``start`` (as :meth:`Recording.select` and the chunked reader cut them).

    Cut with numpy and one row selection: the chunked passes cut a chunk's tables
    hundreds of times per recording, and a mask, a copy and column assignments through
    pandas took 3-4 ms a cut (3 s of a 24 h processing's 20 s)."""
    first = blocks["sample_start"].to_numpy()
    rows = np.flatnonzero((first + blocks["sample_count"].to_numpy() > start) & (first < stop))
    b = blocks.iloc[_as_slice(rows)].reset_index(drop=True)
    b["sample_start"] = np.maximum(b["sample_start"].to_numpy() - start, 0)
    if not len(segments):
        return b, segments.reset_index(drop=True)
    s0, s1 = segments["start"].to_numpy(), segments["stop"].to_numpy()
    keep = (s1 > start) & (s0 < stop)
    cols = {c: segments[c].to_numpy()[keep] for c in segments.columns}
    cols["start"] = np.maximum(cols["start"] - start, 0)
    cols["stop"] = np.minimum(cols["stop"] - start, stop - start)
    cols["n_samples"] = cols["stop"] - cols["start"]
    return b, pd.DataFrame(cols)


def _as_slice(rows: np.ndarray) -> slice | np.ndarray:
    """Sorted row numbers as a slice when they are consecutive (a view, no gather)."""
    if rows.size and int(rows[-1]) - int(rows[0]) + 1 == rows.size:
        return slice(int(rows[0]), int(rows[-1]) + 1)
    return rows


def segments_from_time(t_s: np.ndarray, fs_nominal_hz: float, gap_factor: float = 2.0) -> tuple:
    """Split samples into continuous segments where the time step exceeds ``gap_factor`` periods.

    Returns
    -------
    segments : DataFrame
        As :attr:`Recording.segments`.
    gaps : DataFrame
        ``t_start_s``, ``duration_s``, ``after_sample``, ``reason`` for each break.
    """
    t_s = np.asarray(t_s, dtype=np.float64)
    n = t_s.size
    dt = np.diff(t_s)
    brk = np.flatnonzero((dt > gap_factor / fs_nominal_hz) | (dt <= 0)) + 1
    starts = np.concatenate([[0], brk]).astype(np.int64)
    stops = np.concatenate([brk, [n]]).astype(np.int64)
    rows = []
    for s0, s1 in zip(starts, stops, strict=False):
        span = t_s[s1 - 1] - t_s[s0]
        fs = (s1 - s0 - 1) / span if s1 - s0 > 1 and span > 0 else fs_nominal_hz
        rows.append((int(s0), int(s1), t_s[s0], t_s[s1 - 1], int(s1 - s0), float(fs)))
    segments = pd.DataFrame(rows, columns=["start", "stop", "t_start_s", "t_end_s", "n_samples",
                                           "fs_hz"])
    gap_rows = [
        (t_s[s - 1] + 1.0 / fs_nominal_hz, t_s[s] - t_s[s - 1] - 1.0 / fs_nominal_hz, int(s),
         "time jump")
        for s in brk
    ]
    gaps = pd.DataFrame(gap_rows, columns=["t_start_s", "duration_s", "after_sample", "reason"])
    return segments, gaps
