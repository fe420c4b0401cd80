"""Compiled one-pass reductions used by several steps (numba, cached on disk).

They read float32 sample arrays and accumulate in float64 without making float64
copies of 24 h of data; the in-place kernels (:func:`affine_inplace`,
:func:`subtract_temp_bias`, :func:`subtract_bias`) do in one pass what numpy does in
several, with the same float32 roundings. Every kernel releases the GIL (``nogil``), so
two threads can run two of them, or two halves of one (:func:`run_halves`), on two cores.
:class:`SinceStart` stands for ``t_s - t_s[0]`` without the 24 h copy.
"""

from __future__ import annotations

import bisect
import threading

import numpy as np
from numba import njit
from numba.extending import intrinsic


class SinceStart:
    """``t_s - t_s[0]`` (s from the first sample) without the full-size float64 copy.

    Indexing and :meth:`searchsorted` give exactly what the same operations on the array
    ``t_s - t_s[0]`` give (the subtraction is done per element, on demand).

    Parameters
    ----------
    t_s : ndarray float64 (N,)
        Sample times, non-decreasing.
    """

    def __init__(self, t_s: np.ndarray):
        self.t_s = t_s
        self.t0_s = t_s[0]

    def __len__(self) -> int:
        return len(self.t_s)

    def __getitem__(self, k):
        return self.t_s[k] - self.t0_s

    def searchsorted(self, v, side: str = "left"):
        """``np.searchsorted(t_s - t_s[0], v, side)`` (scalar or 1-d ``v``)."""
        find = bisect.bisect_left if side == "left" else bisect.bisect_right
        t0 = self.t0_s

        def one(x):
            return find(self.t_s, x, key=lambda ti: ti - t0)

        if np.ndim(v) == 0:
            return np.int64(one(v))
        return np.array([one(x) for x in np.asarray(v).ravel()], dtype=np.int64)


def background(fn, *args):
    """Start ``fn(*args)`` in a second thread; returns ``wait()``, which joins it and gives
    its result (or raises its exception). For work that releases the GIL (compiled
    ``nogil`` kernels, large numpy operations, hashing), so it runs beside the caller's."""
    box = {}

    def run():
        try:
            box["result"] = fn(*args)
        except BaseException as exc:  # re-raised by wait(), in the caller's thread
            box["error"] = exc

    th = threading.Thread(target=run, daemon=True)
    th.start()

    def wait():
        th.join()
        if "error" in box:
            raise box["error"]
        return box["result"]

    return wait


def run_halves(fn, n: int, split=None):
    """``fn(0, m)`` in a second thread beside ``fn(m, n)``; returns both results.

    ``m`` is ``n // 2`` or ``split(n // 2)``; ``fn`` should spend its time in a ``nogil``
    kernel so the two halves run on two cores. An exception in either half is raised.
    """
    m = n // 2 if split is None else int(split(n // 2))
    wait = background(fn, 0, m)
    try:
        b = fn(m, n)
    finally:
        a = wait()
    return a, b


@njit(cache=True, nogil=True)
def window_stats(x, w):  # pragma: no cover - compiled
    """Mean and standard deviation of consecutive windows of ``w`` rows of ``x`` (n, d)."""
    nw = x.shape[0] // w
    d = x.shape[1]
    mean = np.empty((nw, d))
    std = np.empty((nw, d))
    for k in range(nw):
        for j in range(d):
            s = 0.0
            base = np.float64(x[k * w, j])  # shifted sums: no loss of precision
            ss = 0.0
            for i in range(k * w, (k + 1) * w):
                v = np.float64(x[i, j]) - base
                s += v
                ss += v * v
            m = s / w
            mean[k, j] = base + m
            var = ss / w - m * m
            std[k, j] = np.sqrt(var) if var > 0.0 else 0.0
    return mean, std


@njit(cache=True, nogil=True)
def window_diff_scatter(x, w):  # pragma: no cover - compiled
    """The white-noise scatter of consecutive windows of ``w`` rows of ``x`` (n, d): the
    standard deviation of the successive differences over sqrt 2, which equals the
    standard deviation of white noise and hardly sees slow motion (a sine of frequency f
    at rate fs is scaled by 2 sin(pi f / fs): 0.013 for breathing at 0.3 Hz and 100 Hz).
    A window holding NaN gives NaN."""
    nw = x.shape[0] // w
    d = x.shape[1]
    out = np.empty((nw, d))
    for k in range(nw):
        for j in range(d):
            s = 0.0
            ss = 0.0
            for i in range(k * w + 1, (k + 1) * w):
                v = np.float64(x[i, j]) - np.float64(x[i - 1, j])
                s += v
                ss += v * v
            m = s / (w - 1)
            var = ss / (w - 1) - m * m
            if var > 0.0:
                out[k, j] = np.sqrt(0.5 * var)
            elif var == var:  # rounding below zero: no scatter
                out[k, j] = 0.0
            else:  # NaN in the window
                out[k, j] = var
    return out


@njit(cache=True, nogil=True)
def window_norm_stats(x, w):  # pragma: no cover - compiled
    """Mean and standard deviation of the Euclidean norm of each row of ``x`` (n, d) over
    consecutive windows of ``w`` rows: a rotation-invariant level, without an (n,) array."""
    nw = x.shape[0] // w
    d = x.shape[1]
    mean = np.empty(nw)
    std = np.empty(nw)
    for k in range(nw):
        s = 0.0
        ss = 0.0
        base = -1.0
        for i in range(k * w, (k + 1) * w):
            q = 0.0
            for j in range(d):
                q += np.float64(x[i, j]) * np.float64(x[i, j])
            v = np.sqrt(q)
            if base < 0.0:
                base = v  # shifted sums, as in window_stats
            v -= base
            s += v
            ss += v * v
        m = s / w
        mean[k] = base + m
        var = ss / w - m * m
        std[k] = np.sqrt(var) if var > 0.0 else 0.0
    return mean, std


@njit(cache=True, nogil=True)
def segment_means(x, start, stop):  # pragma: no cover - compiled
    """Mean of ``x[start[i]:stop[i]]`` (rows) for each i, float64 (m, d)."""
    m = start.shape[0]
    d = x.shape[1]
    out = np.zeros((m, d))
    for i in range(m):
        n = stop[i] - start[i]
        if n <= 0:
            continue
        for r in range(start[i], stop[i]):
            for j in range(d):
                out[i, j] += x[r, j]
        for j in range(d):
            out[i, j] /= n
    return out


@njit(cache=True, nogil=True)
def segment_lines(t, t_origin, x, start, stop):  # pragma: no cover - compiled
    """Least-squares line ``x = alpha + beta * t`` per segment and column (thesis eqs. 2-4),
    ``t`` counted from ``t_origin`` (the times used are ``t[r] - t_origin``).

    Returns alpha (m, d), beta (m, d) and the segment means (m, d); t in float64.
    """
    m = start.shape[0]
    d = x.shape[1]
    alpha = np.zeros((m, d))
    beta = np.zeros((m, d))
    mean = np.zeros((m, d))
    for i in range(m):
        n = stop[i] - start[i]
        if n <= 0:
            continue
        t0 = t[start[i]] - t_origin
        st = 0.0
        stt = 0.0
        for r in range(start[i], stop[i]):
            u = (t[r] - t_origin) - t0
            st += u
            stt += u * u
        tm = st / n
        sxx = stt - n * tm * tm
        for j in range(d):
            sx = 0.0
            stx = 0.0
            for r in range(start[i], stop[i]):
                v = np.float64(x[r, j])
                sx += v
                stx += ((t[r] - t_origin) - t0) * v
            xm = sx / n
            b = (stx - n * tm * xm) / sxx if sxx > 0.0 else 0.0
            beta[i, j] = b
            alpha[i, j] = xm - b * (tm + t0)
            mean[i, j] = xm
    return alpha, beta, mean


@njit(cache=True, nogil=True)
def epoch_posture(q, gyr, t, epoch_s, n_ep, i0, i1, last0):  # pragma: no cover - compiled
    """Per-epoch sums for posture over samples ``i0:i1``: upward direction in head
    coordinates (third row of R), head z axis in the reference frame (third column of R),
    angular speed, and counts.

    ``q`` (n, 4) head-to-reference quaternions, ``gyr`` (n, 3) deg/s, ``t`` (n,) s; epoch
    ``floor((t - t[0]) / epoch_s)``, kept non-decreasing (from ``last0``, the epoch of
    sample ``i0 - 1``; 0 for ``i0 = 0``) and below ``n_ep``. Returns the sums, the counts and
    the epoch of sample ``i1 - 1`` (the ``last0`` of a pass that goes on from ``i1``).

    The floor division (an ``fmod``, most of the pass's time) is taken only from a
    sample at or within a relative 1e-9 below the next epoch's start on: the floor of
    the exact quotient, which ``//`` gives, cannot exceed ``last`` below it, so every
    sample keeps the epoch it had (3x faster on 9 M samples, the same sums).
    """
    up = np.zeros((n_ep, 3))
    zr = np.zeros((n_ep, 3))
    speed = np.zeros(n_ep)
    count = np.zeros(n_ep, dtype=np.int64)
    last = last0
    t_first = t[0]
    below = (last + 1) * epoch_s * (1.0 - 1e-9)  # every time before it is in epoch `last`
    for i in range(i0, i1):
        rel = t[i] - t_first
        e = last
        if not rel < below:  # (also NaN, as before)
            e = np.int64(rel // epoch_s)
            if e < last:
                e = last
            if e > n_ep - 1:
                e = n_ep - 1
            last = e
            below = (last + 1) * epoch_s * (1.0 - 1e-9)
        w = np.float64(q[i, 0])
        x = np.float64(q[i, 1])
        y = np.float64(q[i, 2])
        z = np.float64(q[i, 3])
        r22 = 1.0 - 2.0 * (x * x + y * y)
        up[e, 0] += 2.0 * (x * z - w * y)
        up[e, 1] += 2.0 * (y * z + w * x)
        up[e, 2] += r22
        zr[e, 0] += 2.0 * (x * z + w * y)
        zr[e, 1] += 2.0 * (y * z - w * x)
        zr[e, 2] += r22
        g0 = np.float64(gyr[i, 0])
        g1 = np.float64(gyr[i, 1])
        g2 = np.float64(gyr[i, 2])
        speed[e] += np.sqrt(g0 * g0 + g1 * g1 + g2 * g2)
        count[e] += 1
    return up, zr, speed, count, last


@njit(cache=True, nogil=True)
def next_epoch_start(t, i, epoch_s, n_ep):  # pragma: no cover - compiled
    """The first sample from ``i`` on whose epoch (as :func:`epoch_posture` numbers it,
    for non-decreasing ``t``) differs from sample ``i - 1``'s, or ``len(t)``."""
    n = t.shape[0]
    if i <= 0:
        return 0
    prev = min(np.int64((t[i - 1] - t[0]) // epoch_s), n_ep - 1)
    while i < n and min(np.int64((t[i] - t[0]) // epoch_s), n_ep - 1) == prev:
        i += 1
    return i


@intrinsic
def _fma(typingctx, a, b, c):  # pragma: no cover - compiled
    """``a * b + c`` with one rounding (LLVM ``fma``), in the type of ``a``."""
    def codegen(context, builder, signature, args):
        return builder.fma(*args)

    return a(a, a, a), codegen


@njit(cache=True, nogil=True)
def matmul3_inplace(x, m):  # pragma: no cover - compiled
    """``x[i] = x[i] @ m`` in place for float32 ``x`` (n, 3) and ``m`` (3, 3).

    Each element is ``fma(x2, m2j, fma(x1, m1j, x0 * m0j))``: the operations of the
    OpenBLAS sgemm kernel numpy calls for ``x @ m`` (equal to the last bit on the
    recordings of ``tests/``), in one pass without threads: numpy's BLAS starts threads
    of its own, which on a shared 2-core machine wait for each other (0.05 s became 1-2
    s per 24 h array under load).
    """
    for i in range(x.shape[0]):
        a0 = x[i, 0]
        a1 = x[i, 1]
        a2 = x[i, 2]
        for j in range(3):
            x[i, j] = _fma(a2, m[2, j], _fma(a1, m[1, j], a0 * m[0, j]))


@njit(cache=True, nogil=True)
def matmul3_add_inplace(x, m, offset):  # pragma: no cover - compiled
    """``x[i] = x[i] @ m + offset`` in place for float32 ``x`` (n, 3), with float64 ``m``
    (3, 3) and ``offset`` (3,): in float64, then rounded to float32, as numpy's
    ``x @ m + offset`` with a float64 ``m`` assigned back into ``x`` (each element
    ``fma(x2, m2j, fma(x1, m1j, x0 * m0j)) + offset_j``, the order of the BLAS kernel; see
    :func:`matmul3_inplace`), in one pass without BLAS threads or a float64 copy."""
    for i in range(x.shape[0]):
        a0 = np.float64(x[i, 0])
        a1 = np.float64(x[i, 1])
        a2 = np.float64(x[i, 2])
        for j in range(3):
            x[i, j] = _fma(a2, m[2, j], _fma(a1, m[1, j], a0 * m[0, j])) + offset[j]


@njit(cache=True, nogil=True)
def affine_inplace(x, offset, gain):  # pragma: no cover - compiled
    """``x[:, j] = (x[:, j] - offset[j]) / gain[j]`` in place, in the precision of ``x``
    (with float32 ``offset`` and ``gain``: exactly numpy's ``x -= offset; x /= gain``, in
    one pass instead of two broadcasting passes)."""
    for i in range(x.shape[0]):
        for j in range(x.shape[1]):
            x[i, j] = (x[i, j] - offset[j]) / gain[j]


@njit(cache=True, nogil=True, inline="always")
def _interp_step(xi, xp, fp, j):  # pragma: no cover - compiled
    """``interp(xi, xp, fp)`` (linear, constant beyond the ends) for queries that do not
    decrease: the value and the cursor ``j`` (the knot at or before ``xi``), advanced from
    the previous query's, so a pass over sorted queries walks the knots once."""
    m = xp.shape[0]
    if xi <= xp[0]:
        return np.float64(fp[0]), j
    if xi >= xp[m - 1]:
        return np.float64(fp[m - 1]), j
    while xp[j + 1] < xi:
        j += 1
    f = (xi - xp[j]) / (xp[j + 1] - xp[j])
    return fp[j] + f * (fp[j + 1] - fp[j]), j


@njit(cache=True, nogil=True)
def subtract_temp_bias(gyr, block_mid, block_temp_c, t, c0, c1, t0c, knots_t, resid, i0,
                       i1):  # pragma: no cover - compiled
    """``gyr[i0:i1] -= bias`` for the temperature models, in one pass and without the bias
    series (each sample on its own: two threads may take two ranges).

    The bias is what :func:`linear_temp_bias` writes (float32, with the same roundings)
    given the per-sample temperature :meth:`eits.io.Recording.temp_c` (float32: the
    block temperatures ``block_temp_c`` interpolated at the sample indices between the
    block middles ``block_mid``, as :func:`interp_sorted`); ``gyr`` is float32 (n, 3).
    """
    m = knots_t.shape[0]
    k = 0
    jb = 0
    for i in range(i0, i1):
        v, jb = _interp_step(np.float64(i), block_mid, block_temp_c, jb)
        dtemp = np.float64(np.float32(v)) - t0c
        ti = t[i]
        r = -1
        f = 0.0
        if m > 0:
            if ti <= knots_t[0]:
                r = 0
            elif ti >= knots_t[m - 1]:
                r = m - 1
            else:
                while knots_t[k + 1] < ti:
                    k += 1
                f = (ti - knots_t[k]) / (knots_t[k + 1] - knots_t[k])
        for j in range(3):
            b = np.float32(c0[j] + c1[j] * dtemp)
            if r >= 0:
                b = np.float32(np.float64(b) + resid[r, j])
            elif m > 0:
                b = np.float32(np.float64(b) + (resid[k, j] + f * (resid[k + 1, j] - resid[k, j])))
            gyr[i, j] = gyr[i, j] - b


@njit(cache=True, nogil=True)
def subtract_bias(src, out, t, t0, edges, seg_vals, kt, kv_t, start, stop, alpha, beta, i0,
                  i1):  # pragma: no cover - compiled
    """``out[i] = src[i] - bias[i]`` (float32 (n, 3); ``out`` may be ``src``) for
    ``i0 <= i < i1``, with the bias of the models without temperature exactly as
    :func:`eits.drift.bias_series` writes it (float32), in one pass and without the series.

    Inside a still period (``start``/``stop`` sample indices, sorted, not overlapping; cut
    to the rows) the period's line ``alpha + beta (t - t0)`` (thesis eq. 2; when ``alpha``
    has rows); elsewhere ``interp(t, kt, kv_t[c])`` (:func:`interp_sorted_columns`) when
    ``kt`` has knots, else ``seg_vals[j]`` (float32) on the samples from ``edges[j - 1]``
    to ``edges[j]`` (sorted and cut to the rows, as ``np.repeat`` of the segments). Each
    sample on its own: two threads may take two ranges.
    """
    n = src.shape[0]
    n_per = start.shape[0] if alpha.shape[0] > 0 else 0
    m = kt.shape[0]
    p = 0  # the first period that ends after sample i
    j = 0  # the segment of sample i: the number of edges at or before it
    k = 0  # the knot at or before t[i] (walked from the first, as interp_sorted_columns)
    for i in range(i0, i1):
        while p < n_per and min(stop[p], n) <= i:
            p += 1
        if p < n_per and start[p] <= i:
            dt = t[i] - t0
            for c in range(3):
                out[i, c] = src[i, c] - np.float32(alpha[p, c] + beta[p, c] * dt)
        elif m > 0:
            xi = t[i]
            if xi <= kt[0]:
                for c in range(3):
                    out[i, c] = src[i, c] - np.float32(kv_t[c, 0])
            elif xi >= kt[m - 1]:
                for c in range(3):
                    out[i, c] = src[i, c] - np.float32(kv_t[c, m - 1])
            else:
                while kt[k + 1] < xi:
                    k += 1
                f = (xi - kt[k]) / (kt[k + 1] - kt[k])
                for c in range(3):
                    out[i, c] = src[i, c] - np.float32(kv_t[c, k] + f * (kv_t[c, k + 1]
                                                                        - kv_t[c, k]))
        else:
            while j < edges.shape[0] and edges[j] <= i:
                j += 1
            for c in range(3):
                out[i, c] = src[i, c] - seg_vals[j, c]


@njit(cache=True, nogil=True)
def interp_sorted(x, xp, fp, out, add):  # pragma: no cover - compiled
    """``out[i] (+)= interp(x[i], xp, fp)`` for non-decreasing ``x``: linear, constant beyond
    the ends, one pass without temporaries (``out`` may be float32)."""
    j = 0
    for i in range(x.shape[0]):
        v, j = _interp_step(x[i], xp, fp, j)
        if add:
            out[i] += v
        else:
            out[i] = v


@njit(cache=True, nogil=True)
def interp_sorted_columns(x, xp, fp_t, out):  # pragma: no cover - compiled
    """``out[i, c] = interp(x[i], xp, fp_t[c])`` for every column ``c`` of ``out`` and
    non-decreasing ``x`` (``fp_t``: the knot values, one row per column; the values of
    :func:`interp_sorted` per column, in one pass over the rows)."""
    m = xp.shape[0]
    j = 0
    for i in range(x.shape[0]):
        xi = x[i]
        if xi <= xp[0]:
            for c in range(out.shape[1]):
                out[i, c] = fp_t[c, 0]
        elif xi >= xp[m - 1]:
            for c in range(out.shape[1]):
                out[i, c] = fp_t[c, m - 1]
        else:  # the arithmetic of _interp_step, the fraction shared by the columns
            while xp[j + 1] < xi:
                j += 1
            f = (xi - xp[j]) / (xp[j + 1] - xp[j])
            for c in range(out.shape[1]):
                out[i, c] = fp_t[c, j] + f * (fp_t[c, j + 1] - fp_t[c, j])


@njit(cache=True, nogil=True)
def period_lines(out, t, t0, start, stop, alpha, beta, idx):  # pragma: no cover - compiled
    """``out[k, j] = alpha[i, j] + beta[i, j] (t[k] - t0)`` (float64, stored as ``out``'s
    float32) for the samples ``k`` of period ``i`` (sample indices ``start[i]:stop[i]``):
    each still period's own line (thesis eq. 2), the values numpy gives, in one pass.
    ``idx``: the sample index of each row of ``out`` and ``t`` (sorted), or empty when
    the rows are all samples. A period beyond the rows (a recording cut short, fitted on
    the whole one) is cut to them."""
    n = out.shape[0]
    for i in range(start.shape[0]):
        if idx.shape[0] == 0:
            k0, k1 = min(max(start[i], 0), n), min(max(stop[i], 0), n)
        else:
            k0 = np.searchsorted(idx, start[i])
            k1 = np.searchsorted(idx, stop[i])
        for k in range(k0, k1):
            dt = t[k] - t0
            for j in range(3):
                out[k, j] = alpha[i, j] + beta[i, j] * dt


@njit(cache=True, nogil=True)
def linear_temp_bias(out, temp, t, c0, c1, t0c, knots_t, resid):  # pragma: no cover
    """``out[i, j] = c0[j] + c1[j] (temp[i] - t0c) + interp(t[i], knots_t, resid[:, j])``.

    ``t`` non-decreasing; ``knots_t`` may be empty (no residual term).
    """
    m = knots_t.shape[0]
    k = 0
    for i in range(out.shape[0]):
        dtemp = np.float64(temp[i]) - t0c
        ti = t[i]
        for j in range(3):
            out[i, j] = c0[j] + c1[j] * dtemp
        if m == 0:
            continue
        if ti <= knots_t[0]:
            for j in range(3):
                out[i, j] += resid[0, j]
        elif ti >= knots_t[m - 1]:
            for j in range(3):
                out[i, j] += resid[m - 1, j]
        else:
            while knots_t[k + 1] < ti:
                k += 1
            f = (ti - knots_t[k]) / (knots_t[k + 1] - knots_t[k])
            for j in range(3):
                out[i, j] += resid[k, j] + f * (resid[k + 1, j] - resid[k, j])


def runs(mask) -> tuple[np.ndarray, np.ndarray]:
    """Start and stop (exclusive) indices of the runs of True in ``mask``."""
    m = np.concatenate([[0], np.asarray(mask).astype(np.int8), [0]])
    e = np.flatnonzero(np.diff(m))
    return e[::2], e[1::2]
