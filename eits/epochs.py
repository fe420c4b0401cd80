"""Posture epochs: one row per epoch, the inputs of the posture figures.

Two builders make the epoch table (the epoch length recorded in ``df.attrs["epoch_s"]``):

- :func:`epoch_table` from a recording and its head orientation (the pipeline), with the
  micro-motion statistics of :mod:`eits.micromotion` when given;
- :func:`gravity_table` from the accelerometer alone (a recording without a gyroscope);
- :func:`truth_epochs` from the ground truth of a simulated recording.

Which epochs count (the worn window, off-head spells) is :mod:`eits.wear`.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from eits._numeric import epoch_posture, next_epoch_start, run_halves
from eits.chunks import Chunks, InMemory
from eits.ondisk import NpyFile
from eits.orientation import qconj, rotate


# =========================================================================== epoch tables
def epoch_length(df: pd.DataFrame, epoch_s: float | None = None) -> float:
    """The epoch length of a table: ``df.attrs["epoch_s"]``, else the spacing of ``t_s``,
    else the ``epoch_s`` given; never a guess.

    Raises ValueError if a given ``epoch_s`` disagrees with the table's own, or if there is
    none to be had (a table of one epoch without ``attrs``, and no ``epoch_s``).
    """
    own = df.attrs.get("epoch_s")
    if own is None and "t_s" in df and len(df) > 1:
        own = float(np.median(np.diff(df["t_s"].to_numpy(np.float64))))
    if epoch_s is not None and own is not None and not np.isclose(own, epoch_s, rtol=1e-6):
        raise ValueError(f"epoch table has {own:g} s epochs, but epoch_s={epoch_s:g} was given")
    if epoch_s is None and own is None:
        raise ValueError("epoch table without its epoch length (attrs['epoch_s']) and with "
                         "fewer than two epochs to measure it: give epoch_s")
    out = float(epoch_s if epoch_s is not None else own)
    if not out > 0:
        raise ValueError(f"epoch length must be positive, found {out!r}")
    return out


def epoch_table(rec, q_head, epoch_s: float = 1.0, micro: dict | None = None, *,
                chunk_samples: int | None = None) -> pd.DataFrame:
    """Per-epoch posture inputs from the head orientation.

    Parameters
    ----------
    rec : Recording
        Head-frame, calibrated, drift-corrected recording (``t_s``, ``gyr_dps``, blocks
        with ``temp_c``).
    q_head : ndarray (N, 4), or :class:`eits.ondisk.NpyFile`
        Head-to-reference quaternions, scalar first (on disk: read ``chunk_samples`` rows
        at a time, the same sums).
    epoch_s : float
        Epoch length, s; epoch ``k`` holds the samples with
        ``k <= (t - t[0]) / epoch_s < k + 1``.

    Returns
    -------
    DataFrame
        ``t_s`` (epoch start, device clock, s), ``up_x/y/z`` (unit upward direction in
        head coordinates: the third row of the rotation matrix, the gravity form),
        ``zref_x/y/z`` (head z axis in the reference frame, the thesis form),
        ``speed_dps`` (mean angular speed), ``valid`` (at least half the nominal number
        of samples), ``temp_c`` (temperature of the block holding the epoch's first
        sample, interpolated), and the arrays of ``micro`` (per epoch, e.g.
        :func:`eits.micromotion.micro_motion` of ``epoch_starts(rec, epoch_s)``) as columns.
        ``attrs["epoch_s"]`` is the epoch length.
    """
    if not epoch_s > 0:
        raise ValueError(f"epoch_s must be positive, found {epoch_s!r}")
    if isinstance(rec, Chunks):
        return _epoch_table_chunks(rec, q_head, float(epoch_s), micro, chunk_samples)
    t = rec.t_s
    n_ep = int((t[-1] - t[0]) // epoch_s) + 1
    sums = _epoch_sums_chunked if isinstance(q_head, NpyFile) else _epoch_sums
    up, zr, speed, counts = sums(q_head, rec.gyr_dps, t, float(epoch_s), n_ep,
                                 chunk_samples=chunk_samples)
    up /= np.maximum(np.linalg.norm(up, axis=1, keepdims=True), 1e-12)
    zr /= np.maximum(np.linalg.norm(zr, axis=1, keepdims=True), 1e-12)
    t_ep = t[0] + np.arange(n_ep) * epoch_s
    first = np.searchsorted(t, t_ep)  # first sample per epoch
    return _posture_frame(rec, t_ep, first, up, zr, speed / np.maximum(counts, 1),
                          counts >= 0.5 * epoch_s * rec.fs_hz, epoch_s, micro, "epoch_table")


def _posture_frame(rec, t_ep, first, up, zr, speed, valid, epoch_s: float, micro,
                   who: str) -> pd.DataFrame:
    """The epoch table's columns (:func:`epoch_table`, :func:`gravity_table`): float32
    directions and speed, ``valid``, the temperature of each epoch's first sample
    (``first``, interpolated between blocks) and the ``micro`` columns, one per epoch."""
    n_ep = len(t_ep)
    cols = {"t_s": t_ep}
    for i, ax in enumerate("xyz"):
        cols[f"up_{ax}"] = up[:, i].astype(np.float32)
    for i, ax in enumerate("xyz"):
        cols[f"zref_{ax}"] = zr[:, i].astype(np.float32)
    cols["speed_dps"] = np.asarray(speed).astype(np.float32)
    cols["valid"] = valid
    cols["temp_c"] = np.interp(first, rec.block_mid(), rec.blocks["temp_c"].to_numpy()
                               ).astype(np.float32)
    for name, v in (micro or {}).items():
        if len(v) != n_ep:
            raise ValueError(f"{who}: micro-motion column {name} has {len(v)} values "
                             f"for {n_ep} epochs")
        cols[name] = v
    df = pd.DataFrame(cols)
    df.attrs["epoch_s"] = float(epoch_s)
    return df


def gravity_table(rec, epoch_s: float = 1.0, micro: dict | None = None, *,
                  step_s: float = 0.25) -> pd.DataFrame:
    """Per-epoch posture inputs of a recording without a gyroscope (an AX3), as
    :func:`epoch_table`'s.

    ``up_x/y/z`` is the epoch's mean accelerometer direction in head coordinates (a still
    accelerometer reads +1 g up; the mean over the epoch averages out the small linear
    accelerations of a head in bed); ``zref_x/y/z`` NaN (the thesis form needs the heading,
    which only a gyroscope gives); ``speed_dps`` the mean rate at which gravity's direction
    turns between consecutive means over ``step_s`` (the angle between them / ``step_s``,
    averaged over the epoch): every rotation but one about the vertical, with a floor of the
    accelerometer's noise (AX3: about 0.2 deg/s at 100 Hz). ``valid``, ``temp_c``, the
    ``micro`` columns and ``attrs["epoch_s"]`` as in :func:`epoch_table`.
    """
    if not epoch_s > 0 or not step_s > 0:
        raise ValueError(f"epoch_s and step_s must be positive, found {epoch_s!r}, {step_s!r}")
    src = _as_chunks(rec)
    t_ep = epoch_starts(src, epoch_s)
    n_ep = len(t_ep)
    start = src.searchsorted(t_ep)
    stop = np.append(start[1:], src.n_samples).astype(np.int64)
    up = _segment_means_chunks(src, "acc_g", start, stop, _edges_at(src, start))
    up /= np.maximum(np.linalg.norm(up, axis=1, keepdims=True), 1e-12)
    return _posture_frame(src.meta, t_ep, start, up, np.full((n_ep, 3), np.nan),
                          gravity_speed_dps(src, epoch_s, n_ep, step_s),
                          (stop - start) >= 0.5 * epoch_s * src.fs_hz, epoch_s, micro,
                          "gravity_table")


def gravity_speed_dps(rec, epoch_s: float, n_ep: int, step_s: float = 0.25) -> np.ndarray:
    """Per epoch, the mean rate at which gravity's direction turns (deg/s): the angle
    between consecutive means of the accelerometer over ``step_s``, over the time between
    them, each step counted in the epoch it ends in; a step across a data gap counts 0."""
    src = _as_chunks(rec)
    t0, t1 = float(src.meta.t_s[0]), float(src.meta.t_s[-1])
    t_step = t0 + np.arange(int((t1 - t0) // step_s) + 1) * step_s
    s0 = src.searchsorted(t_step)
    s1 = np.append(s0[1:], src.n_samples).astype(np.int64)
    filled = s1 > s0
    g = _segment_means_chunks(src, "acc_g", s0, s1, _edges_at(src, s0))[filled]
    g /= np.maximum(np.linalg.norm(g, axis=1, keepdims=True), 1e-12)
    turn = np.degrees(np.arccos(np.clip(np.sum(g[1:] * g[:-1], axis=1), -1.0, 1.0)))
    dt = np.diff(t_step[filled])
    rate = np.where(dt <= 1.5 * step_s, turn / np.maximum(dt, 1e-9), 0.0)
    e = np.minimum(((t_step[filled][1:] - t0) // epoch_s).astype(np.int64), n_ep - 1)
    return np.bincount(e, rate, minlength=n_ep) / np.maximum(np.bincount(e, minlength=n_ep), 1)


def sensor_table(rec, epoch_s: float, mounts, micro: dict | None = None) -> pd.DataFrame:
    """An epoch table from a calibrated recording before orientation, for the off-head
    cues (:func:`eits.wear.wear_status` reads it as it reads :func:`epoch_table`'s).

    ``up_x/y/z`` is the epoch's mean accelerometer direction (gravity, for the still
    stretches the cues are read on) in head coordinates of the mount in force, ``mounts``
    a sequence of ``(start_s, q_mount)`` (s from the start of the recording, sensor-to-head
    quaternions; the first covers everything before the second); ``speed_dps`` the norm
    of the epoch's mean rate (bias included: below 1 deg/s at rest; without a gyroscope
    :func:`gravity_speed_dps`); ``valid``, ``temp_c`` and the ``micro`` columns as in
    :func:`epoch_table`.
    """
    from eits.orientation.quaternion import to_scipy

    src = _as_chunks(rec)
    t0 = float(src.meta.t_s[0])
    t_ep = epoch_starts(src, epoch_s)
    start = src.searchsorted(t_ep)
    stop = np.append(start[1:], src.n_samples).astype(np.int64)
    ranges = _edges_at(src, start)
    acc = _segment_means_chunks(src, "acc_g", start, stop, ranges)
    up = acc / np.maximum(np.linalg.norm(acc, axis=1, keepdims=True), 1e-12)
    rel = t_ep - t0
    bounds = [float(m[0]) for m in mounts[1:]]
    k = np.searchsorted(np.asarray(bounds), rel, side="right") if bounds else \
        np.zeros(len(rel), np.int64)
    for i, (_, q) in enumerate(mounts):
        sel = k == i
        up[sel] = up[sel] @ to_scipy(np.asarray(q, np.float64)).as_matrix().T
    cols = {"t_s": t_ep}
    for i, ax in enumerate("xyz"):
        cols[f"up_{ax}"] = up[:, i]
    if src.has_gyroscope:
        cols["speed_dps"] = np.linalg.norm(
            _segment_means_chunks(src, "gyr_dps", start, stop, ranges), axis=1)
    else:  # no gyroscope: how fast gravity turns (a re-taping is then unobservable)
        cols["speed_dps"] = gravity_speed_dps(src, epoch_s, len(t_ep))
    cols["valid"] = (stop - start) >= 0.5 * epoch_s * src.fs_hz
    cols["temp_c"] = np.interp(start, src.meta.block_mid(),
                               src.meta.blocks["temp_c"].to_numpy())
    for name, v in (micro or {}).items():
        cols[name] = v
    df = pd.DataFrame(cols)
    df.attrs["epoch_s"] = float(epoch_s)
    return df


def epoch_starts(rec, epoch_s: float = 1.0) -> np.ndarray:
    """Start times (s, device clock) of the epochs :func:`epoch_table` makes of ``rec``
    (a recording, or one in chunks)."""
    t = rec.meta.t_s if isinstance(rec, Chunks) else rec.t_s
    t0, t1 = float(t[0]), float(t[-1])
    return t0 + np.arange(int((t1 - t0) // epoch_s) + 1) * epoch_s


def _as_chunks(rec) -> Chunks:
    """``rec`` as chunks: a recording in memory is one chunk (the same kernels on the same
    samples as a whole-array run)."""
    return rec if isinstance(rec, Chunks) else InMemory(rec, max(1, rec.n_samples))


def _epoch_sums(q, gyr, t, epoch_s: float, n_ep: int, chunk_samples=None):
    """:func:`eits._numeric.epoch_posture` over all samples, the two halves (split where an
    epoch starts) on two cores. Each epoch's sums come from one half, so they are the
    single pass's to the last bit; the second half is redone from the first's last epoch
    should its assumed start differ (times that step back)."""
    n = len(t)

    def split(m):
        return next_epoch_start(t, m, epoch_s, n_ep)

    def part(i0, i1):
        last0 = 0 if i0 == 0 else max(0, min(int((t[i0 - 1] - t[0]) // epoch_s), n_ep - 1))
        return epoch_posture(q, gyr, t, epoch_s, n_ep, i0, i1, last0), last0

    (a, _), (b, last0) = run_halves(part, n, split)
    if a[4] != last0:  # times stepped back in the first half: go on from where it ended
        b = epoch_posture(q, gyr, t, epoch_s, n_ep, split(n // 2), n, a[4])
    return a[0] + b[0], a[1] + b[1], a[2] + b[2], a[3] + b[3]


def _epoch_sums_chunked(q, gyr, t, epoch_s: float, n_ep: int, chunk_samples=None):
    """:func:`_epoch_sums` with ``q`` on disk (:class:`eits.ondisk.NpyFile`), read a chunk of
    about ``chunk_samples`` rows at a time. Chunks end where an epoch starts, so each
    epoch's sums come from one chunk (the single pass's to the last bit); the kernel numbers
    epochs from ``t[0]``, so each chunk's arrays are given with the recording's first
    sample in front (row 0, not summed)."""
    n = len(t)
    sums = [np.zeros((n_ep, 3)), np.zeros((n_ep, 3)), np.zeros(n_ep), np.zeros(n_ep, np.int64)]
    last = 0
    k0 = 0
    while k0 < n:
        k1 = n if not chunk_samples else next_epoch_start(t, min(n, k0 + chunk_samples),
                                                          epoch_s, n_ep)
        k1 = max(k1, min(n, k0 + 1))
        with q.window(k0, k1, writable=False) as part:
            qc = np.concatenate([part[:1], part])
        tc = np.concatenate([t[:1], t[k0:k1]])
        gc = np.concatenate([gyr[:1], gyr[k0:k1]])
        *part_sums, last = epoch_posture(qc, gc, tc, epoch_s, n_ep, 1, k1 - k0 + 1, last)
        for acc, add in zip(sums, part_sums, strict=True):
            acc += add
        k0 = k1
    return tuple(sums)


# ------------------------------------------------------------- a recording in chunks
def _edges_at(src: Chunks, starts: np.ndarray) -> list[tuple[int, int]]:
    """The chunks' ranges, each inner edge moved on to the next of ``starts`` (sorted
    sample indices: where an epoch or step starts), so every epoch lies in one chunk."""
    n = src.n_samples
    out, k0 = [], 0
    for _, e in src.ranges()[:-1]:
        j = int(np.searchsorted(starts, e))
        e = int(starts[j]) if j < len(starts) else n
        if k0 < e < n:
            out.append((k0, e))
            k0 = e
    return out + [(k0, n)] if k0 < n else out


def _segment_means_chunks(src: Chunks, field: str, start: np.ndarray, stop: np.ndarray,
                          ranges: list[tuple[int, int]]) -> np.ndarray:
    """:func:`eits._numeric.segment_means` of ``field`` over ``[start, stop)``, each
    segment inside one of ``ranges`` (the same kernel on the same samples)."""
    from eits._numeric import segment_means

    out = np.full((len(start), 3), np.nan)
    for k0, c in src.over(ranges):
        k1 = k0 + c.n_samples
        j0, j1 = np.searchsorted(start, [k0, k1])
        if j1 > j0:
            out[j0:j1] = segment_means(getattr(c, field), start[j0:j1] - k0,
                                       np.minimum(stop[j0:j1], k1) - k0)
    return out


def _epoch_table_chunks(src: Chunks, q_head, epoch_s: float, micro, chunk_samples):
    """:func:`epoch_table` of a recording in chunks (``q_head`` an ``NpyFile`` or an
    array): the kernel's sums chunk by chunk, each chunk ending where an epoch starts (so
    each epoch's sums come from one chunk: the whole run's to the last bit), with the
    recording's first sample in front (row 0, not summed) as :func:`_epoch_sums_chunked`."""
    from eits.ondisk import windowed

    meta = src.meta
    t00 = float(meta.t_s[0])
    n_ep = int((float(meta.t_s[-1]) - t00) // epoch_s) + 1
    q = windowed(q_head)
    head = src.select(0, 1)
    with q.window(0, 1, writable=False) as w:
        q00 = np.array(w)
    sums = [np.zeros((n_ep, 3)), np.zeros((n_ep, 3)), np.zeros(n_ep), np.zeros(n_ep, np.int64)]
    last, n = 0, src.n_samples
    k0 = 0
    for _, e in src.ranges(chunk_samples=chunk_samples):  # each edge moved to an epoch's start
        k1 = n if e >= n else next_epoch_start(meta.t_s, max(e, k0 + 1), epoch_s, n_ep)
        if k1 <= k0:
            continue
        with src.window(k0, k1) as c, q.window(k0, k1, writable=False) as part:
            qc = np.concatenate([q00, part])
            tc = np.concatenate([head.t_s, c.t_s])
            gc = np.concatenate([head.gyr_dps, c.gyr_dps])
        *part_sums, last = epoch_posture(qc, gc, tc, epoch_s, n_ep, 1, k1 - k0 + 1, last)
        for acc, add in zip(sums, part_sums, strict=True):
            acc += add
        k0 = k1
    up, zr, speed, counts = sums
    up /= np.maximum(np.linalg.norm(up, axis=1, keepdims=True), 1e-12)
    zr /= np.maximum(np.linalg.norm(zr, axis=1, keepdims=True), 1e-12)
    t_ep = t00 + np.arange(n_ep) * epoch_s
    return _posture_frame(meta, t_ep, src.searchsorted(t_ep), up, zr,
                          speed / np.maximum(counts, 1), counts >= 0.5 * epoch_s * src.fs_hz,
                          epoch_s, micro, "epoch_table")


#: Rows of a truth read at a time by :func:`truth_epochs`.
TRUTH_ROWS = 1 << 20


def _epoch_slices(e: np.ndarray, rows: int) -> list[tuple[int, int]]:
    """``[0, len(e))`` in slices of about ``rows``, each ending where ``e`` changes."""
    n, out, a = len(e), [], 0
    while a < n:
        b = min(n, a + rows)
        while b < n and e[b] == e[b - 1]:
            b += 1
        out.append((a, b))
        a = b
    return out


def truth_epochs(truth, t0_s: float, n_epochs: int, epoch_s: float = 1.0) -> pd.DataFrame:
    """Per-epoch posture inputs from the ground truth of a simulated recording.

    Columns as :func:`epoch_table`: ``t_s``, ``up_x/y/z`` and ``zref_x/y/z`` (the mean
    over the epoch's truth samples, normalised), ``speed_dps`` (true angular speed from
    consecutive truth quaternions, ``2 arccos|q_i . q_i+1| / dt``), ``valid`` (the epoch
    has truth samples with a head orientation: the truth is NaN off the head),
    ``temp_c`` (true sensor temperature at the epoch start), and
    ``true_status`` when the truth carries a per-second status (``truth.status_at``, or
    ``truth.status`` as labels). ``attrs["epoch_s"]`` is the epoch length.
    """
    if not epoch_s > 0:
        raise ValueError(f"epoch_s must be positive, found {epoch_s!r}")
    t = np.asarray(truth.t_s, np.float64)
    e_all = np.empty(len(t), np.int64)  # each truth row's epoch (floats a slice at a time)
    for a in range(0, len(t), TRUTH_ROWS):
        e_all[a:a + TRUTH_ROWS] = np.floor((t[a:a + TRUTH_ROWS] - t0_s) / epoch_s)
    cols = {"t_s": t0_s + np.arange(n_epochs) * epoch_s}
    sums = {"up": np.zeros((n_epochs, 3)), "zref": np.zeros((n_epochs, 3))}
    counts = np.zeros(n_epochs, np.int64)
    speed, pairs = np.zeros(n_epochs), np.zeros(n_epochs)

    def add(into, e, weights=None):  # bincount over the slice's own epochs only
        if e.size:
            lo = int(e.min())
            into[lo:int(e.max()) + 1] += np.bincount(e - lo, weights)

    # the truth's rows a slice at a time (an eighth of TRUTH_ROWS: each slice's float64
    # copies and rotations, 300 MB at a million rows), each slice ending where an epoch
    # does, so each epoch's sums come from one slice (the same sums, in the same order,
    # as one pass over all the rows)
    for a, b in _epoch_slices(e_all, TRUTH_ROWS // 8):
        q = np.asarray(truth.q_head[a:min(b + 1, len(t))], np.float64)  # and the next row
        e = e_all[a:b]
        ok = (e >= 0) & (e < n_epochs) & np.isfinite(q[:b - a]).all(axis=1)
        qk = q[:b - a][ok]
        ek = e[ok]
        for name, v in (("up", rotate(qconj(qk), np.array([0.0, 0.0, 1.0]))),
                        ("zref", rotate(qk, np.array([0.0, 0.0, 1.0])))):
            for i in range(3):
                add(sums[name][:, i], ek, v[:, i])
        add(counts, ek)
        m = len(q) - 1  # the pairs (i, i + 1) that start in this slice
        if m > 0:
            okq = np.isfinite(q).all(axis=1)
            ok_all = (e_all[a:a + m + 1] >= 0) & (e_all[a:a + m + 1] < n_epochs) & okq
            dot = np.abs(np.sum(q[1:] * q[:-1], axis=1))
            rate = np.degrees(2 * np.arccos(np.clip(dot, 0.0, 1.0))) / \
                np.maximum(np.diff(t[a:a + m + 1]), 1e-9)
            ok2 = ok_all[:-1] & ok_all[1:]
            add(speed, e_all[a:a + m][ok2], rate[ok2])
            add(pairs, e_all[a:a + m][ok2])
    for name, s in sums.items():
        s /= np.maximum(np.linalg.norm(s, axis=1, keepdims=True), 1e-12)
        for i, ax in enumerate("xyz"):
            cols[f"{name}_{ax}"] = s[:, i]
    speed /= np.maximum(pairs, 1)
    cols["speed_dps"] = speed
    cols["valid"] = counts > 0
    grid = np.asarray(getattr(truth, "bias_t_s", []), np.float64)
    temp = np.asarray(getattr(truth, "temp_c", []), np.float64)
    if len(grid) and len(grid) == len(temp):
        cols["temp_c"] = np.interp(cols["t_s"], grid, temp)
    status = getattr(truth, "status", None)
    if status is not None and len(grid) == len(status):
        if hasattr(truth, "status_at"):  # the truth's labels (its own code order)
            cols["true_status"] = np.asarray(truth.status_at(cols["t_s"]), dtype=object)
        else:
            lab = np.asarray(status)
            idx = np.clip(np.searchsorted(grid, cols["t_s"], side="right") - 1, 0,
                          len(grid) - 1)
            cols["true_status"] = lab[idx]
    df = pd.DataFrame(cols)
    df.attrs["epoch_s"] = float(epoch_s)
    return df
