"""Sensor faults: stuck or dead channels, clipping and impossible temperatures.

A channel that does not change at all over ``stuck_window_s`` is stuck (a dead axis reads a
constant, often zero): a working MEMS axis always shows its noise, several counts at rest.
A sample at full scale is clipped: the true value was larger and the orientation integrated
through it is wrong. A temperature outside ``temp_range_c`` cannot come from a sensor on a
person or a table (the AX6's operating range is -20 to +60 degC). The epochs that hold such
samples are *excluded* (:mod:`eits.wear`), each with its reason, never counted as
compliant or not; still periods that touch a fault are not used for the drift model.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd

from eits._numeric import window_stats

#: Fault bits of an epoch (:func:`epoch_faults`), in reporting order.
FAULTS = {1: "accelerometer stuck", 2: "gyroscope stuck", 4: "accelerometer clipped",
          8: "gyroscope clipped", 16: "temperature out of range"}


@dataclass(frozen=True)
class FaultParams:
    """Parameters of :func:`epoch_faults`.

    Attributes
    ----------
    stuck_window_s : float, default 10
        A channel whose every sample is the same over a window this long is stuck, s.
    temp_range_c : (float, float), default (-20, 60)
        Temperatures a working sensor can report, degC (the AX6's operating range).
    clip_fraction : float, default 0.9999
        A sample at this share of the full scale or beyond is clipped.
    """

    stuck_window_s: float = 10.0
    temp_range_c: tuple = (-20.0, 60.0)
    clip_fraction: float = 0.9999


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


def _stuck(x: np.ndarray, w: int) -> np.ndarray:
    """Windows of ``w`` samples in which some axis of ``x`` never changes."""
    if x is None or len(x) < w:
        return np.zeros(0, dtype=bool)
    _, sd = window_stats(x, w)
    return (sd == 0).any(axis=1) | ~np.isfinite(sd).all(axis=1)


def find_faults(recording, params: FaultParams | None = None) -> Faults:
    """The faults of a recording as read (raw units, before calibration): stuck windows of
    either sensor, clipped samples and blocks with an impossible temperature."""
    p = params or FaultParams()
    rec = recording
    n = rec.n_samples
    w = max(2, int(round(p.stuck_window_s * rec.fs_hz)))
    rows = []

    def add_runs(mask, bits, scale):
        m = np.concatenate([[0], mask.astype(np.int8), [0]])
        e = np.flatnonzero(np.diff(m))
        for a, b in zip(e[::2], e[1::2], strict=True):
            rows.append((int(a) * scale, min(n, int(b) * scale), bits))

    add_runs(_stuck(rec.acc_g, w), 1, w)
    if rec.gyr_dps is not None:
        add_runs(_stuck(rec.gyr_dps, w), 2, w)
    dev = rec.device
    for x, full, bits in ((rec.acc_g, getattr(dev, "acc_range_g", None), 4),
                          (rec.gyr_dps, getattr(dev, "gyr_range_dps", None), 8)):
        if x is None or not full:
            continue
        idx = np.flatnonzero((np.abs(x) >= p.clip_fraction * full * 32767 / 32768).any(axis=1))
        if len(idx):  # clipped samples, joined into stretches
            cut = np.flatnonzero(np.diff(idx) > 1) + 1
            for seg in np.split(idx, cut):
                rows.append((int(seg[0]), int(seg[-1]) + 1, bits))
    temp = rec.blocks["temp_c"].to_numpy(np.float64)
    lo, hi = p.temp_range_c
    bad = ~np.isfinite(temp) | (temp < lo) | (temp > hi)
    if bad.any():
        s0 = rec.blocks["sample_start"].to_numpy(np.int64)
        cnt = rec.blocks["sample_count"].to_numpy(np.int64)
        for k in np.flatnonzero(bad):
            rows.append((int(s0[k]), int(s0[k] + cnt[k]), 16))
    df = pd.DataFrame(rows, columns=["start", "stop", "bits"])
    return Faults(df.sort_values("start", kind="stable").reset_index(drop=True))
