"""The time of every sample of a .cwa file from its blocks' anchors (CWA_FORMAT §8), for the
whole file at once or for any range of samples.

Each used block gives an anchor (a sample index and its time); within a segment the time
of sample ``i`` is interpolated linearly between the anchors around it, and extrapolated
at the segment's local rate over its first / last second of anchors beyond them
(:func:`eits.io._kernels.fill_times`). A segment whose anchors give no plausible clock
(a rate outside half to twice the blocks' rate, or times that do not increase) is spaced
at the nominal rate from its first anchor instead. A sample's time depends only on its
index and its segment's anchors, so :meth:`Clock.fill` of any range gives the same values
as the whole file's times (the chunked reader, :func:`eits.io.cwa_chunks.iter_chunks`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from eits._numeric import run_halves
from eits.io._kernels import fill_times, times_at

#: Samples per scratch window when the times are checked without the whole array.
CHECK_WINDOW = 1 << 20


@dataclass(frozen=True)
class SegmentClock:
    """One segment's clock: samples ``s0:s1``, its anchors ``a_i`` (sample index,
    float64, increasing) and ``a_t`` (s), the rates before / after them, or
    ``linear``: spaced at ``fs_lo`` from the first anchor (no plausible clock)."""

    s0: int
    s1: int
    a_i: np.ndarray
    a_t: np.ndarray
    fs_lo: float
    fs_hi: float
    linear: bool = False

    def fill(self, out: np.ndarray, i0: int, i1: int, off: int) -> int:
        """Times of samples ``i0:i1`` (inside the segment) into ``out[i0 - off:i1 - off]``;
        the first non-increasing sample or -1."""
        if self.linear:
            out[i0 - off:i1 - off] = self.a_t[0] + (np.arange(i0, i1, dtype=np.float64)
                                                    - self.a_i[0]) / self.fs_lo
            return -1
        return fill_times(out, i0, i1, off, self.a_i, self.a_t, self.fs_lo, self.fs_hi)

    def at(self, idx: np.ndarray) -> np.ndarray:
        """Times of the sorted sample indices ``idx`` (inside the segment)."""
        idx = np.asarray(idx, np.int64)
        if self.linear:
            return self.a_t[0] + (idx.astype(np.float64) - self.a_i[0]) / self.fs_lo
        out = np.empty(idx.size)
        times_at(idx, self.a_i, self.a_t, self.fs_lo, self.fs_hi, out)
        return out


@dataclass(frozen=True)
class Clock:
    """The clocks of all segments, in sample order."""

    segments: tuple[SegmentClock, ...]

    def fill(self, i0: int, i1: int, out: np.ndarray | None = None) -> np.ndarray:
        """The times of samples ``i0:i1`` (float64), in ``out`` if given."""
        out = np.empty(i1 - i0) if out is None else out
        for c in self.segments:
            a, b = max(i0, c.s0), min(i1, c.s1)
            if a < b:
                c.fill(out, a, b, i0)
        return out

    def at(self, idx: np.ndarray) -> np.ndarray:
        """The times of the sorted sample indices ``idx``."""
        idx = np.asarray(idx, np.int64)
        out = np.empty(idx.size)
        s1 = np.array([c.s1 for c in self.segments], np.int64)
        where = np.searchsorted(s1, idx, side="right")
        for k in np.unique(where):
            sel = where == k
            out[sel] = self.segments[int(k)].at(idx[sel])
        return out


def segment_clock(s0, s1, a_i, a_t, fs_block, fallback_fs, t=None) -> tuple:
    """The clock of samples ``s0:s1`` from their anchors; returns (clock, fs_eff, note).

    With ``t`` (the whole file's times) the times are written into it as they are
    checked; without it they are checked in scratch windows of :data:`CHECK_WINDOW`
    samples (the same values, in bounded memory).
    """
    keep = np.ones(a_i.size, dtype=bool)
    keep[1:] = (np.diff(a_i) > 0) & (np.diff(a_t) > 0)
    a_i, a_t = a_i[keep], a_t[keep]
    if a_i.size >= 2:
        fs_eff = float((a_i[-1] - a_i[0]) / (a_t[-1] - a_t[0]))
    else:
        fs_eff = fallback_fs or fs_block
    # beyond the first/last anchor: the local rate over >= 1 s of anchors (the rate drifts)
    fs_lo, fs_hi = fs_eff, fs_eff
    if a_i.size >= 2:
        m = min(int(np.searchsorted(a_t, a_t[0] + 1.0)), a_i.size - 1)
        fs_lo = (a_i[m] - a_i[0]) / (a_t[m] - a_t[0])
        m = max(int(np.searchsorted(a_t, a_t[-1] - 1.0, side="right")) - 1, 0)
        fs_hi = (a_i[-1] - a_i[m]) / (a_t[-1] - a_t[m]) if m < a_i.size - 1 else fs_eff
    lo, hi = 0.5 * fs_block, 2.0 * fs_block
    clock = SegmentClock(int(s0), int(s1), a_i, a_t, float(fs_lo), float(fs_hi))
    if all(lo <= f <= hi for f in (fs_eff, fs_lo, fs_hi)) and _increasing(clock, t):
        return clock, fs_eff, ""
    # the anchors do not describe a plausible clock: evenly spaced at the nominal rate
    note = (f"samples {s0}-{s1 - 1}: the block timestamps give no plausible rate; spaced at "
            f"the nominal {fs_block:g} Hz from the first timestamp")
    clock = SegmentClock(int(s0), int(s1), a_i, a_t, float(fs_block), float(fs_block),
                         linear=True)
    if t is not None:
        clock.fill(t, clock.s0, clock.s1, 0)
    return clock, fs_block, note


def _increasing(c: SegmentClock, t: np.ndarray | None) -> bool:
    """Whether the clock's times increase strictly over its segment (written into ``t``
    when given: two halves on two cores, then the one comparison across the cut)."""
    s0, s1 = c.s0, c.s1
    if t is not None:
        bad = run_halves(lambda i0, i1: c.fill(t, s0 + i0, s0 + i1, 0), s1 - s0)
        mid = s0 + (s1 - s0) // 2
        return max(bad) < 0 and (mid in (s0, s1) or t[mid] > t[mid - 1])
    buf = np.empty(min(CHECK_WINDOW, s1 - s0) + 1)
    last = -np.inf
    for i0 in range(s0, s1, CHECK_WINDOW):
        i1 = min(s1, i0 + CHECK_WINDOW)
        if c.fill(buf, i0, i1, i0) >= 0 or not buf[0] > last:
            return False
        last = buf[i1 - i0 - 1]
    return True


def sample_times(seg_first, seg_last, start, n_per, anchor_idx, anchor_t, fs_block,
                 t=None) -> tuple:
    """The clock of every segment (blocks ``seg_first[k]..seg_last[k]``), their table rows
    ``(s0, s1, t_start_s, t_end_s, n_samples, fs_hz)`` and the notes of degraded
    segments; with ``t`` the whole file's times are written into it."""
    clocks, rows, notes = [], [], []
    fallback_fs = None
    for k0, k1 in zip(seg_first, seg_last, strict=True):  # one pass per segment
        s0, s1 = int(start[k0]), int(start[k1] + n_per[k1])
        c, fs_eff, note = segment_clock(s0, s1, anchor_idx[k0:k1 + 1].astype(np.float64),
                                        anchor_t[k0:k1 + 1], float(fs_block[k0]),
                                        fallback_fs, t)
        if note:
            notes.append(note)
        elif k1 > k0 and fallback_fs is None:
            fallback_fs = fs_eff
        ends = c.at(np.array([s0, s1 - 1]))
        rows.append((s0, s1, float(ends[0]), float(ends[1]), s1 - s0, fs_eff))
        clocks.append(c)
    return Clock(tuple(clocks)), rows, notes
