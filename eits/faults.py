"""Sensor faults: stuck or dead channels, clipping and impossible temperatures.

A channel whose scatter over ``stuck_window_s`` falls far below the sensor's own noise floor
is stuck or dead (a dead axis reads a constant, or flickers by a count): a working MEMS axis
always shows its noise, several counts at rest. The floor is the median over the recording's
still windows of the median axis's white-noise scatter (from successive differences, which a
head's breathing and pulse hardly reach), so neither one dead axis, a channel frozen for
less than half the still time, nor breathing moves it. The magnitude of the acceleration,
sample by sample, is 1 g plus the head's own acceleration, whatever its attitude, and over
``stuck_window_s`` of ordinary head motion (not only at rest) its mean stays within a few mg
of 1 g: a window whose mean magnitude is off by ``acc_norm_tolerance_g`` while its scatter
stays under ``acc_norm_scatter_g`` has a dead or broken axis (a dead axis that reads noise
shows so wherever gravity has a part along it: |a| = sqrt(1 - g_x^2)). A sample at full
scale is clipped: the true value was larger and the orientation integrated through it is
wrong. A temperature outside ``temp_range_c`` cannot come from a sensor on a person or a
table (the AX6's operating range is -20 to +60 degC). The epochs that hold such samples are
*excluded* (:mod:`eits.wear`), each with its reason (a format that records no temperature,
NaN, has none to check), never counted as compliant or not; still periods that touch a fault
are not used for the drift model.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd

from eits._numeric import window_diff_scatter, window_norm_stats, window_stats
from eits.chunks import Chunks, InMemory
from eits.io import Recording

#: Fault bits of an epoch (:func:`epoch_faults`), in reporting order.
FAULTS = {1: "accelerometer stuck or dead", 2: "gyroscope stuck or dead",
          4: "accelerometer clipped", 8: "gyroscope clipped", 16: "temperature out of range"}


@dataclass(frozen=True)
class FaultParams:
    """Parameters of :func:`epoch_faults`.

    Attributes
    ----------
    stuck_window_s : float, default 10
        Window of the stuck test, s.
    stuck_ratio : float, default 0.35
        An axis whose scatter in a window is below this share of the noise floor (module
        docstring) is stuck or dead there (a working axis's noise stays within a factor of
        two of the floor; a dead axis that flickers by one count of an AX6 at +-2000 deg/s
        reads 0.3 of it).
    acc_norm_tolerance_g : float, default 0.2
        A still window whose accelerometer magnitude differs from 1 g by more than this
        has a broken axis, g (an uncalibrated AX6 reads within 0.1 g of 1 g at rest).
    acc_norm_scatter_g : float, default 0.1
        The magnitude test holds in windows whose magnitude scatters by less than this, g:
        rest, breathing, turning and talking, not walking or a fall, whose own
        accelerations move the mean.
    temp_range_c : (float, float), default (-20, 60)
        Temperatures a working sensor can report, degC (the AX6's operating range).
    clip_fraction : float, default 0.9999
        A sample at this share of the full scale or beyond is clipped.
    """

    stuck_window_s: float = 10.0
    stuck_ratio: float = 0.35
    acc_norm_tolerance_g: float = 0.2
    acc_norm_scatter_g: float = 0.1
    temp_range_c: tuple = (-20.0, 60.0)
    clip_fraction: float = 0.9999

    def __post_init__(self):
        for name, lo, hi in (("stuck_window_s", 0.5, 3600.0), ("stuck_ratio", 0.0, 1.0),
                             ("acc_norm_tolerance_g", 0.01, 1.0),
                             ("acc_norm_scatter_g", 0.0, 1.0), ("clip_fraction", 0.5, 1.0)):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and lo < v <= hi):
                raise ValueError(f"faults.{name} = {v!r}: must be above {lo:g} and at most "
                                 f"{hi:g}")
        lo, hi = self.temp_range_c
        if not lo < hi:
            raise ValueError(f"faults.temp_range_c = {self.temp_range_c!r}: (low, high), "
                             "low below high")


@dataclass
class Faults:
    """Faults of a recording: per-sample stretches and what they cost.

    Attributes
    ----------
    stretches : DataFrame (``start``, ``stop`` sample indices, stop exclusive; ``bits``)
    """

    stretches: pd.DataFrame

    def epoch_bits(self, t_s: np.ndarray, epoch_t_s: np.ndarray) -> np.ndarray:
        """The fault bits of each epoch (int8 OR of the stretches it touches)."""
        out = np.zeros(len(epoch_t_s), np.int16)
        if not len(self.stretches) or not len(epoch_t_s):
            return out.astype(np.int8)
        a = np.searchsorted(epoch_t_s, t_s[self.stretches["start"].to_numpy()], "right") - 1
        b = np.searchsorted(epoch_t_s, t_s[self.stretches["stop"].to_numpy() - 1], "right") - 1
        for i0, i1, bits in zip(np.clip(a, 0, None), np.clip(b, 0, None),
                                self.stretches["bits"].to_numpy(), strict=True):
            out[i0:i1 + 1] |= bits
        return out.astype(np.int8)

    def overlaps(self, start: np.ndarray, stop: np.ndarray) -> np.ndarray:
        """Which sample ranges ``[start, stop)`` touch a fault."""
        hit = np.zeros(len(start), dtype=bool)
        for a, b in zip(self.stretches["start"], self.stretches["stop"], strict=True):
            hit |= (np.asarray(start) < b) & (np.asarray(stop) > a)
        return hit


def describe(bits: np.ndarray, epoch_s: float) -> dict[str, float]:
    """Minutes of epochs with each fault (:data:`FAULTS`), only those present."""
    out = {}
    for bit, name in FAULTS.items():
        n = int((np.asarray(bits) & bit).astype(bool).sum())
        if n:
            out[name] = n * epoch_s / 60
    return out


def _stuck(x: np.ndarray, w: int, ratio: float, still_sd: float, moving_sd: float
           ) -> np.ndarray:
    """Windows of ``w`` samples in which some axis of ``x`` is stuck or dead (module
    docstring; the decision is :func:`_stuck_windows`, on the windows' statistics)."""
    if x is None or len(x) < w:
        return np.zeros(0, dtype=bool)
    return _stuck_windows(window_stats(x, w)[1], window_diff_scatter(x, w), ratio, still_sd,
                          moving_sd)


def _stuck_windows(sd: np.ndarray, noise: np.ndarray, ratio: float, still_sd: float,
                   moving_sd: float) -> np.ndarray:
    """Which windows have a stuck or dead axis, from each window's per-axis scatter ``sd``
    (:func:`eits._numeric.window_stats`) and white-noise scatter ``noise``
    (:func:`eits._numeric.window_diff_scatter`), both (windows, 3).

    The still windows are those with every axis's scatter under ``still_sd``; a
    recording without rest has none, and then only an axis that never changes while the
    others scatter by ``moving_sd`` or more counts. The floor is the axes' white-noise
    scatter: a breathing head's slow nod, spread over two axes by the mount, raises their
    plain scatter but not this, so the quiet third axis, whose plain scatter is its noise,
    is not taken for a stuck one. The floor is the median over all the recording's still
    windows: a global decision on per-window statistics, so the windows may come from
    chunks."""
    if not len(sd):
        return np.zeros(0, dtype=bool)
    mid = np.median(sd, axis=1)
    bad = ~np.isfinite(sd).all(axis=1) | ((sd == 0).any(axis=1) & (mid > moving_sd))
    still = np.isfinite(sd).all(axis=1) & (sd < still_sd).all(axis=1)
    mid_noise = np.median(noise, axis=1)
    quiet = mid_noise[still & (mid_noise > 0)]
    if len(quiet) >= 20:  # a floor to compare with: ten minutes of rest at least
        bad |= (sd < ratio * float(np.median(quiet))).any(axis=1)
    return bad


def _clipped_runs(x: np.ndarray, limit: float) -> list[tuple[int, int]]:
    """``[start, stop)`` runs of the rows of ``x`` with an axis at ``limit`` or beyond."""
    idx = np.flatnonzero((np.abs(x) >= limit).any(axis=1))
    if not len(idx):
        return []
    cut = np.flatnonzero(np.diff(idx) > 1) + 1
    return [(int(seg[0]), int(seg[-1]) + 1) for seg in np.split(idx, cut)]


def _joined(runs: list[tuple[int, int]]) -> list[tuple[int, int]]:
    """Consecutive runs that touch (one ends where the next starts: a chunk's edge) as one."""
    out: list[tuple[int, int]] = []
    for a, b in runs:
        if out and out[-1][1] == a:
            out[-1] = (out[-1][0], b)
        else:
            out.append((a, b))
    return out


def find_faults(recording: Recording | Chunks, params: FaultParams | None = None) -> Faults:
    """The faults of a recording as read (raw units, before calibration): stuck windows of
    either sensor, clipped samples and blocks with an impossible temperature.

    ``recording`` may be a :class:`~eits.chunks.Chunks`: one pass over chunks whose edges
    fall on the stuck test's windows collects each window's statistics and the clipped
    runs (joined across chunk edges); the decisions (the floor from the still windows, the
    medians) then run on those per-window statistics, so the result is the whole
    recording's to the last bit. Held: five (windows, 3) float64 arrays, windows of
    ``stuck_window_s`` (39.7 k rows for 79.4 M samples at 200 Hz)."""
    p = params or FaultParams()
    src = recording if isinstance(recording, Chunks) else \
        InMemory(recording, recording.n_samples)
    n = src.n_samples
    w = max(2, int(round(p.stuck_window_s * src.fs_hz)))
    dev = src.meta.device
    gyro = src.has_gyroscope
    full = {"acc_g": getattr(dev, "acc_range_g", None), "gyr_dps": getattr(dev, "gyr_range_dps",
                                                                          None) if gyro else None}
    stats: dict[str, list] = {k: [] for k in ("acc_sd", "acc_noise", "level", "scatter",
                                               "gyr_sd", "gyr_noise")}
    clipped: dict[str, list] = {"acc_g": [], "gyr_dps": []}
    for k0, c in src.chunks(align=w):
        parts = [("acc", c.acc_g)] + ([("gyr", c.gyr_dps)] if gyro else [])
        for name, x in parts:
            stats[f"{name}_sd"].append(window_stats(x, w)[1])
            stats[f"{name}_noise"].append(window_diff_scatter(x, w))
        level_g, scatter_g = window_norm_stats(c.acc_g, w)
        stats["level"].append(level_g)
        stats["scatter"].append(scatter_g)
        for f, fs in full.items():
            if fs:
                clipped[f] += [(k0 + a, k0 + b) for a, b in
                               _clipped_runs(getattr(c, f), p.clip_fraction * fs * 32767 / 32768)]
        del c, parts, x  # unmapped before the next chunk is mapped
    cat = {k: np.concatenate(v) if v else np.zeros(0) for k, v in stats.items()}
    rows = []

    def add_runs(mask, bits, scale):
        m = np.concatenate([[0], mask.astype(np.int8), [0]])
        e = np.flatnonzero(np.diff(m))
        for a, b in zip(e[::2], e[1::2], strict=True):
            rows.append((int(a) * scale, min(n, int(b) * scale), bits))

    # still: an accelerometer scatter under 10 mg, a gyroscope's under 0.5 deg/s (a
    # breathing head's included); moving: 5 mg and 0.05 deg/s, a few counts
    acc_bad = _stuck_windows(cat["acc_sd"], cat["acc_noise"], p.stuck_ratio, 0.01, 0.005)
    if len(acc_bad):  # the magnitude is 1 g at any attitude (module docstring)
        acc_bad |= ((cat["scatter"] < p.acc_norm_scatter_g)
                    & (np.abs(cat["level"] - 1.0) > p.acc_norm_tolerance_g))
    add_runs(acc_bad, 1, w)
    if gyro:
        add_runs(_stuck_windows(cat["gyr_sd"], cat["gyr_noise"], p.stuck_ratio, 0.5, 0.05),
                 2, w)
    for f, bits in (("acc_g", 4), ("gyr_dps", 8)):  # clipped samples, joined into stretches
        rows += [(a, b, bits) for a, b in _joined(clipped[f])]
    blocks = src.meta.blocks
    temp = blocks["temp_c"].to_numpy(np.float64)
    lo, hi = p.temp_range_c
    bad = np.isfinite(temp) & ((temp < lo) | (temp > hi))  # NaN: a format without one
    if bad.any():
        s0 = blocks["sample_start"].to_numpy(np.int64)
        cnt = blocks["sample_count"].to_numpy(np.int64)
        for k in np.flatnonzero(bad):
            rows.append((int(s0[k]), int(s0[k] + cnt[k]), 16))
    df = pd.DataFrame(rows, columns=["start", "stop", "bits"])
    return Faults(df.sort_values("start", kind="stable").reset_index(drop=True))
