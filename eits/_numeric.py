"""Compiled one-pass reductions used by several steps (numba, cached on disk).

They read float32 sample arrays and accumulate in float64 without making float64
copies of 24 h of data.
"""

from __future__ import annotations

import numpy as np
from numba import njit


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
def segment_lines(t, x, start, stop):  # pragma: no cover - compiled
    """Least-squares line ``x = alpha + beta * t`` per segment and column (thesis eqs. 2-4).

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
        t0 = t[start[i]]
        st = 0.0
        stt = 0.0
        for r in range(start[i], stop[i]):
            u = t[r] - t0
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
                stx += (t[r] - t0) * v
            xm = sx / n
            b = (stx - n * tm * xm) / sxx if sxx > 0.0 else 0.0
            beta[i, j] = b
            alpha[i, j] = xm - b * (tm + t0)
            mean[i, j] = xm
    return alpha, beta, mean


@njit(cache=True, nogil=True)
def epoch_posture(q, gyr, t, epoch_s, n_ep):  # pragma: no cover - compiled
    """Per-epoch sums for posture: upward direction in head coordinates (third row of R),
    head z axis in the reference frame (third column of R), angular speed, and counts.

    ``q`` (n, 4) head-to-reference quaternions, ``gyr`` (n, 3) deg/s, ``t`` (n,) s; epoch
    ``floor((t - t[0]) / epoch_s)``, kept non-decreasing and below ``n_ep``.
    """
    up = np.zeros((n_ep, 3))
    zr = np.zeros((n_ep, 3))
    speed = np.zeros(n_ep)
    count = np.zeros(n_ep, dtype=np.int64)
    last = 0
    for i in range(q.shape[0]):
        e = np.int64((t[i] - t[0]) // epoch_s)
        if e < last:
            e = last
        if e > n_ep - 1:
            e = n_ep - 1
        last = e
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
    return up, zr, speed, count


@njit(cache=True, nogil=True)
def interp_sorted(x, xp, fp, out, add):  # pragma: no cover - compiled
    """``out[i] (+)= interp(x[i], xp, fp)`` for non-decreasing ``x``: linear, constant beyond
    the ends, one pass without temporaries (``out`` may be float32)."""
    m = xp.shape[0]
    j = 0
    for i in range(x.shape[0]):
        xi = x[i]
        if xi <= xp[0]:
            v = fp[0]
        elif xi >= xp[m - 1]:
            v = fp[m - 1]
        else:
            while xp[j + 1] < xi:
                j += 1
            f = (xi - xp[j]) / (xp[j + 1] - xp[j])
            v = fp[j] + f * (fp[j + 1] - fp[j])
        if add:
            out[i] += v
        else:
            out[i] = v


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
