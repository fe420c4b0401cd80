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
