"""Compiled sample decoders for the .cwa reader (numba, cached on disk).

One pass over the accepted blocks writes float32 samples and counts full-scale
values; numpy alone needs several passes and temporaries for the same work.
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True, nogil=True)
def decode_int16(
    words, block, start, count, bps_words, acc_slot, gyr_slot, acc_scale, gyr_scale,
    acc_full, n_swap, out_acc, out_gyr, clip_acc, clip_gyr,
):  # pragma: no cover - compiled
    """Decode int16 samples (packings 0x32, 0x62, 0x92).

    ``words`` is the data region as uint16-aligned int16; block ``b`` starts at word
    ``256 * b`` and its samples at word ``256 * b + 15``. ``acc_slot`` / ``gyr_slot``
    are the word offsets of the accelerometer / gyroscope triple inside a sample
    (``gyr_slot < 0``: no gyroscope). The first ``n_swap[k]`` samples of block ``k``
    are stored with the two triples exchanged (AX6 firmware quirk) and are put back.
    """
    for k in range(block.shape[0]):
        base = 256 * block[k] + 15
        o = start[k]
        sa = acc_scale[k]
        sg = gyr_scale[k]
        fa = acc_full[k] - 1
        for i in range(count[k]):
            p = base + i * bps_words
            a0 = acc_slot
            g0 = gyr_slot
            if i < n_swap[k]:
                a0 = gyr_slot
                g0 = acc_slot
            for ax in range(3):
                va = words[p + a0 + ax]
                out_acc[o + i, ax] = va * sa
                if va >= fa or va <= -fa:
                    clip_acc[ax] += 1
                if g0 >= 0:
                    vg = words[p + g0 + ax]
                    out_gyr[o + i, ax] = vg * sg
                    if vg >= 32767 or vg <= -32767:
                        clip_gyr[ax] += 1


@njit(cache=True, nogil=True)
def decode_packed(words, block, start, count, acc_scale, acc_full, out_acc, clip_acc):
    """Decode DWORD-packed 3-axis samples (0x30): 10-bit x, y, z and a 2-bit exponent.

    ``words`` is the data region as uint16; each packed sample is two words, low first.
    """  # pragma: no cover - compiled
    for k in range(block.shape[0]):
        base = 256 * block[k] + 15
        o = start[k]
        sa = acc_scale[k]
        fa = acc_full[k] - 1
        for i in range(count[k]):
            w = np.int64(words[base + 2 * i]) | (np.int64(words[base + 2 * i + 1]) << 16)
            e = (w >> 30) & 3
            for ax in range(3):
                v = (w >> (10 * ax)) & 0x3FF
                if v >= 512:
                    v -= 1024
                v = v << e
                out_acc[o + i, ax] = v * sa
                if v >= fa or v <= -fa:
                    clip_acc[ax] += 1


def empty_counts() -> np.ndarray:
    """A per-axis counter array for the kernels."""
    return np.zeros(3, dtype=np.int64)


@njit(cache=True, nogil=True, inline="always")
def _time_at(x, j, a_idx, a_t, fs_lo, fs_hi):  # pragma: no cover - compiled
    """The time of sample index ``x`` and the anchor interval ``j`` it lies in (searched
    forward from the given ``j``): linear between anchors, ``fs_lo`` / ``fs_hi`` before
    the first and after the last one (shared by :func:`fill_times` and :func:`times_at`,
    so a sample's time does not depend on which of them computed it)."""
    m = a_idx.shape[0]
    if x < a_idx[0]:
        return a_t[0] + (x - a_idx[0]) / fs_lo, j
    if x > a_idx[m - 1]:
        return a_t[m - 1] + (x - a_idx[m - 1]) / fs_hi, j
    while j < m - 2 and a_idx[j + 1] < x:
        j += 1
    if m == 1:
        return a_t[0], j
    f = (x - a_idx[j]) / (a_idx[j + 1] - a_idx[j])
    return a_t[j] + f * (a_t[j + 1] - a_t[j]), j


@njit(cache=True, nogil=True)
def fill_times(t_out, s0, s1, off, a_idx, a_t, fs_lo, fs_hi):  # pragma: no cover - compiled
    """Sample times of samples ``s0:s1`` into ``t_out[s0 - off:s1 - off]`` by linear
    interpolation between anchors.

    ``a_idx`` (strictly increasing sample indices, float64) and ``a_t`` (their times);
    before the first and after the last anchor the rates ``fs_lo`` / ``fs_hi`` are used.
    One pass, no temporaries. Returns the index of the first sample not later than its
    predecessor (float resolution, implausible anchors), or -1 when times increase.
    """
    bad = -1
    j = 0
    for i in range(s0, s1):
        t_out[i - off], j = _time_at(np.float64(i), j, a_idx, a_t, fs_lo, fs_hi)
        if bad < 0 and i > s0 and not t_out[i - off] > t_out[i - off - 1]:
            bad = i
    return bad


@njit(cache=True, nogil=True)
def times_at(idx, a_idx, a_t, fs_lo, fs_hi, t_out):  # pragma: no cover - compiled
    """The times of the sample indices ``idx`` (sorted) into ``t_out``, as
    :func:`fill_times` computes them."""
    j = 0
    for k in range(idx.shape[0]):
        t_out[k], j = _time_at(np.float64(idx[k]), j, a_idx, a_t, fs_lo, fs_hi)


@njit(cache=True, nogil=True)
def chain_pieces(run, first_e, last_e, weight, tol, candidate):  # pragma: no cover - compiled
    """Heaviest chain of pieces whose clock offsets never go backwards, per logging run.

    Pieces (stretches of blocks whose time agrees with their sequence ids) are taken in
    file order; piece ``j`` may precede piece ``i`` in a chain when
    ``last_e[j] <= first_e[i] + tol`` (the clock offset does not step back). Returns
    the pieces of the chain of largest total ``weight`` in each run (a weighted longest
    non-decreasing subsequence, O(P log P) with a max-Fenwick tree). Pieces with
    ``candidate`` False are never chosen.
    """
    n = run.shape[0]
    keep = np.zeros(n, dtype=np.bool_)
    i0 = 0
    while i0 < n:
        i1 = i0 + 1
        while i1 < n and run[i1] == run[i0]:
            i1 += 1
        m = i1 - i0
        keys = last_e[i0:i1].copy()
        order = np.argsort(keys)
        sk = keys[order]
        rank = np.empty(m, dtype=np.int64)
        for r in range(m):
            rank[order[r]] = r
        tree_v = np.zeros(m + 1)
        tree_i = np.full(m + 1, -1, dtype=np.int64)
        dp = np.full(m, -1.0)
        prev = np.full(m, -1, dtype=np.int64)
        for i in range(m):
            if not candidate[i0 + i]:
                continue
            p = np.searchsorted(sk, first_e[i0 + i] + tol, side="right")
            best = 0.0
            bj = -1
            while p > 0:
                if tree_v[p] > best:
                    best = tree_v[p]
                    bj = tree_i[p]
                p -= p & (-p)
            dp[i] = weight[i0 + i] + best
            prev[i] = bj
            p = rank[i] + 1
            while p <= m:
                if dp[i] > tree_v[p]:
                    tree_v[p] = dp[i]
                    tree_i[p] = i
                p += p & (-p)
        bi = -1
        bv = 0.0
        for i in range(m):
            if dp[i] > bv:
                bv = dp[i]
                bi = i
        while bi >= 0:
            keep[i0 + bi] = True
            bi = prev[bi]
        i0 = i1
    return keep


def warm_up() -> None:
    """Load the decoder and time kernels from the disk cache (types as the reader calls
    them: a read-only int16 view of the file, int64 block arrays) on empty input, so a
    reader in a fresh process can do this beside its first, numpy-only stages."""
    words = np.zeros(256, dtype=np.int16)
    words.flags.writeable = False
    none = np.zeros(0, dtype=np.int64)
    scale = np.zeros(0)
    out = np.zeros((0, 3), dtype=np.float32)
    decode_int16(words, none, none, none, 6, 3, 0, scale, scale, none, none, out, out,
                 empty_counts(), empty_counts())
    fill_times(np.zeros(2), 0, 2, 0, np.array([0.0, 1.0]), np.array([0.0, 0.01]), 100.0, 100.0)
