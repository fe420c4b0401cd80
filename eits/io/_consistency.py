"""Consistency of a .cwa file's accepted data blocks with each other (reader stage "blocks").

A block can pass its checksum and still be wrong: a flipped bit in a timestamp before the
checksum was computed, a block written twice, blocks in the wrong order. This module decides,
from the blocks' sequence ids, timestamps and rate codes together, which blocks to use and in
which order. Everything works on per-block arrays; no Python loop runs per block.

The rules (each is documented in :func:`check_blocks`) rely on one quantity, the *clock
offset* of a block (CWA_FORMAT §8):

    e_k = t_k - rho * x_k,   x_k = (sequence_k * capacity_k + anchor_k) / fs_k        (1)

where ``t_k`` is the block's anchor time (timestamp + fractional second), ``anchor_k`` the
sample index within the block that the timestamp refers to, ``capacity_k`` the samples a full
block holds (40, 80 or 120), ``fs_k`` the nominal rate, and ``rho`` the run's ratio of
true to nominal sample period (the median over consecutive block pairs, so a few bad
timestamps cannot move it). While a device logs, ``e`` changes only by the slow drift of
its true rate; a corrupt timestamp makes ``e`` jump for one block and back, a real gap in
the recording makes it step once and stay.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from eits.io._kernels import chain_pieces

REASON_RATE = "rate code or packing differs from the rest of its logging run"
REASON_TIME = "timestamp disagrees with its sequence id and the blocks around it"
REASON_DUPLICATE = "duplicate sequence id"


@dataclass
class BlockMeta:
    """Per-block fields of the accepted blocks, in file order (all arrays of one length)."""

    pos: np.ndarray  # file block index
    seq: np.ndarray  # sequence id, int64
    t: np.ndarray  # anchor time, s (float64)
    anchor: np.ndarray  # sample index within the block that ``t`` refers to, int64
    fs: np.ndarray  # nominal rate, Hz
    cap: np.ndarray  # samples a full block of this packing holds
    key: np.ndarray  # rate code << 8 | numAxesBPS


@dataclass
class BlockChecks:
    """Result of :func:`check_blocks`.

    ``order`` indexes the :class:`BlockMeta` arrays: the blocks to use, in the order to use
    them. ``session`` (same length) numbers the stretches of one consistent clock.
    ``dropped`` indexes the blocks not used, with ``dropped_reason`` and ``dropped_detail``
    (str arrays). ``reordered`` indexes the blocks that were moved into sequence order and
    ``reordered_after`` the sequence id each one followed in the file.
    """

    order: np.ndarray
    session: np.ndarray
    dropped: np.ndarray
    dropped_reason: np.ndarray
    dropped_detail: np.ndarray
    reordered: np.ndarray
    reordered_after: np.ndarray
    duplicate_of: np.ndarray  # for each dropped duplicate (in ``dropped`` order) the kept one


def _runs(seq: np.ndarray, t: np.ndarray, half_block: np.ndarray, *,
          any_drop: bool) -> tuple[np.ndarray, np.ndarray]:
    """Logging runs. A new run starts at sequence id 0 after another id, or after id 0 with
    another time (a restart after a one-block run; a duplicate repeats the time too);
    with ``any_drop`` also wherever the sequence id goes down."""
    start = np.ones(seq.size, dtype=bool)
    zero_again = (seq[1:] == 0) & ((seq[:-1] != 0) | (np.abs(np.diff(t)) > half_block[1:]))
    start[1:] = zero_again | ((seq[1:] < seq[:-1]) if any_drop else False)
    return np.cumsum(start) - 1, start


def _group_median(values: np.ndarray, group: np.ndarray, n_groups: int, default: float):
    """Lower median of ``values`` per group id (vectorised), ``default`` for empty groups."""
    out = np.full(n_groups, default)
    if values.size == 0:
        return out, np.zeros(n_groups, dtype=np.int64)
    o = np.lexsort((values, group))
    g, v = group[o], values[o]
    starts = np.flatnonzero(np.r_[True, g[1:] != g[:-1]])
    counts = np.diff(np.r_[starts, g.size])
    out[g[starts]] = v[starts + (counts - 1) // 2]
    n = np.zeros(n_groups, dtype=np.int64)
    n[g[starts]] = counts
    return out, n


def _rate_outliers(run: np.ndarray, key: np.ndarray) -> np.ndarray:
    """Blocks whose rate/packing key differs from a strict majority of their run."""
    n_runs = int(run[-1]) + 1
    combo = run.astype(np.int64) * 65536 + key
    uk, cnt = np.unique(combo, return_counts=True)
    urun = uk >> 16
    o = np.lexsort((-cnt, urun))
    first = o[np.r_[True, urun[o][1:] != urun[o][:-1]]]
    mode = np.full(n_runs, -1, dtype=np.int64)
    mode_n = np.zeros(n_runs, dtype=np.int64)
    mode[urun[first]] = uk[first] & 0xFFFF
    mode_n[urun[first]] = cnt[first]
    strict = 2 * mode_n > np.bincount(run, minlength=n_runs)
    return strict[run] & (key != mode[run])


def _short_runs_out_of_order(run, t, keep, min_run_blocks, tol, half_block):
    """Blocks of short runs whose time is not after the long run before them in the file
    and before the long run after it (a restart is later than the data before it); a
    short run before the first or after the last long run must also join it in time
    (within ``tol`` and two blocks): nothing else bounds its time."""
    n_runs = int(run[-1]) + 1
    if n_runs < 2:
        return np.zeros(run.size, dtype=bool)
    kept = np.flatnonzero(keep)
    r = run[kept]
    n = np.bincount(r, minlength=n_runs)
    t_first = np.full(n_runs, np.nan)
    t_last = np.full(n_runs, np.nan)
    t_first[r[::-1]] = t[kept][::-1]  # the first kept block of each run
    t_last[r] = t[kept]
    long = n >= min_run_blocks
    k = np.arange(n_runs)
    prev_l = np.maximum.accumulate(np.where(long, k, -1))
    prev_l = np.r_[-1, prev_l[:-1]]
    next_l = np.minimum.accumulate(np.where(long, k, n_runs)[::-1])[::-1]
    next_l = np.r_[next_l[1:], n_runs]
    early = (prev_l >= 0) & (t_first < t_last[np.maximum(prev_l, 0)] - tol)
    late = (next_l < n_runs) & (t_last > t_first[np.minimum(next_l, n_runs - 1)] + tol)
    near = tol + 4.0 * float(half_block.max())
    has_prev, has_next = prev_l >= 0, next_l < n_runs
    far_before = ~has_prev & has_next & (t_first[np.minimum(next_l, n_runs - 1)] - t_last > near)
    far_after = has_prev & ~has_next & (t_first - t_last[np.maximum(prev_l, 0)] > near)
    bad = ~long & (n > 0) & (early | late | far_before | far_after)
    return keep & bad[run]


def _clock_offsets(m: BlockMeta, run: np.ndarray, min_pairs: int) -> tuple[np.ndarray, ...]:
    """Nominal time from the sequence id ``x`` (eq. 1), the run's period ratio and ``e``."""
    x = (m.seq * m.cap + m.anchor) / m.fs
    n_runs = int(run[-1]) + 1
    dx, dt = np.diff(x), np.diff(m.t)
    ok = (run[1:] == run[:-1]) & (dx > 0) & (dt > 0)
    ratio = dt[ok] / dx[ok]
    overall = float(np.median(ratio)) if ratio.size else 1.0
    rho, n_pairs = _group_median(ratio, run[1:][ok], n_runs, overall)
    rho = np.where(n_pairs >= min_pairs, rho, overall)
    rho = np.clip(rho, 0.5, 2.0)[run]
    return x, rho, m.t - rho * x


def check_blocks(m: BlockMeta, *, time_tolerance_s: float, rate_tolerance: float,
                 min_run_blocks: int) -> BlockChecks:
    """Which accepted blocks to use, and in which order.

    Parameters
    ----------
    m : BlockMeta
        The blocks that passed their own checks (checksum, length, timestamp), file order.
    time_tolerance_s : float
        Largest disagreement between a block's time and the time its neighbours and its
        sequence id predict, s; plus ``rate_tolerance`` times the time between them.
    rate_tolerance : float
        Relative drift of the true rate allowed over a hole in the sequence.
    min_run_blocks : int
        A stretch of at least this many blocks (or at least half its run) on one clock is
        trusted as real data.

    Returns
    -------
    BlockChecks

    Notes
    -----
    1. *Logging runs.* A run starts at sequence id 0 (a restart; after id 0 only with
       another time). Within the stretches where the sequence id does not go down, the
       rate code and packing must be those of the strict majority of its blocks; other
       blocks are corrupt (``REASON_RATE``).
    2. *Pieces.* Within a run, consecutive blocks belong to one piece when their clock
       offsets (eq. 1) agree: ``|e_k - e_(k-1)| <= time_tolerance_s + rate_tolerance *
       |x_k - x_(k-1)|``. A corrupt timestamp forms a short piece of its own.
    3. *Which pieces are real.* Of a run's pieces, the heaviest chain (most blocks) in
       which the clock offset never steps back (``e_last(j) <= e_first(i) +
       time_tolerance_s``) is kept. A piece is *long* with at least ``min_run_blocks``
       blocks or half of its run; a short kept piece before the first or after the last
       long kept piece of its run must agree with that long piece (tolerance of rule 2).
       The rest are corrupt (``REASON_TIME``), and so is a whole run shorter than
       ``min_run_blocks`` whose time is not between the long runs before and after it
       in the file (a restart comes later than the data before it), or, before the
       first or after the last long run, does not join it in time. So a block whose
       time is years or hours away from its neighbours is dropped (wherever it is in the
       run), while a genuine gap, where the clock is consistent before and after and
       steps forward once, stays a gap (both sides are long pieces in one chain).
    4. *Sessions and order.* The blocks kept form sessions: a new session starts where
       the time predicted from the previous block (``t_(k-1) + rho * (x_k - x_(k-1))``)
       misses by more than the tolerance of rule 2, where the rate code changes, or at
       sequence id 0 (after another id, or after id 0 with another time). Within a
       session blocks are put in sequence-id order (a block found after a higher
       sequence id is *reordered*; its time agreed with its sequence id, or rule 3
       dropped it), and a repeated sequence id with the same time (within half a block)
       is a duplicate: the first copy in the file is kept and the repeat dropped
       (``REASON_DUPLICATE``).
    """
    n = m.seq.size
    idx = np.arange(n)
    dropped, d_reason, d_detail = [], [], []

    run, _ = _runs(m.seq, m.t, 0.5 * m.cap / m.fs, any_drop=True)
    bad_rate = _rate_outliers(run, m.key) if n else np.zeros(0, bool)
    if bad_rate.any():
        dropped.append(idx[bad_rate])
        d_reason.append(np.full(int(bad_rate.sum()), REASON_RATE, dtype=object))
        k = m.key[bad_rate]
        d_detail.append(np.char.add(np.char.mod("rate code 0x%02X, ", k >> 8),
                                    np.char.mod("packing 0x%02X", k & 0xFF)).astype(object))
    live = idx[~bad_rate]
    del run  # the temporaries of this function are dropped once used: 2 M blocks (4.6 days
    # at 200 Hz) take 16 MB an array, and some forty of them would otherwise stay alive
    sub = m if live.size == n else BlockMeta(*(getattr(m, f)[live] for f in (
        "pos", "seq", "t", "anchor", "fs", "cap", "key")))
    half_block = 0.5 * sub.cap / sub.fs
    run, run_start = _runs(sub.seq, sub.t, half_block, any_drop=False)
    x, rho, e = _clock_offsets(sub, run, min_pairs=8)

    # pieces (rule 2)
    same = run[1:] == run[:-1]
    tol = time_tolerance_s + rate_tolerance * np.abs(np.diff(x))
    jump = same & (np.abs(np.diff(e)) > tol)
    p_start = run_start.copy()
    p_start[1:] |= jump
    del same, tol, jump
    pid = np.cumsum(p_start) - 1
    p_first = np.flatnonzero(p_start)
    p_last = np.r_[p_first[1:] - 1, live.size - 1]
    p_n = p_last - p_first + 1
    p_run = run[p_first]
    keep_block = np.ones(live.size, dtype=bool)
    if p_first.size > run[-1] + 1:  # some run has more than one piece
        run_n = np.bincount(run)
        long = (p_n >= min_run_blocks) | (2 * p_n >= run_n[p_run])
        keep_piece = chain_pieces(p_run, e[p_first], e[p_last], p_n.astype(np.float64),
                                  float(time_tolerance_s), np.ones(p_n.size, dtype=bool))
        # a short piece outside the kept long pieces of its run must agree with the nearest
        kl = keep_piece & long
        k = np.arange(p_n.size)
        prev_l = np.maximum.accumulate(np.where(kl, k, -1))
        next_l = np.minimum.accumulate(np.where(kl, k, p_n.size)[::-1])[::-1]
        has_prev = (prev_l >= 0) & (p_run[np.maximum(prev_l, 0)] == p_run)
        has_next = (next_l < p_n.size) & (p_run[np.minimum(next_l, p_n.size - 1)] == p_run)
        pp, nn = np.maximum(prev_l, 0), np.minimum(next_l, p_n.size - 1)

        def agree(a_last, b_first):  # piece a's last block, then piece b's first
            return (np.abs(e[b_first] - e[a_last])
                    <= time_tolerance_s + rate_tolerance * np.abs(x[b_first] - x[a_last]))

        ok_prev = agree(p_last[pp], p_first)
        ok_next = agree(p_last, p_first[nn])
        orphan = keep_piece & ~long & (has_prev != has_next)
        keep_piece &= ~(orphan & ((has_prev & ~ok_prev) | (has_next & ~ok_next)))
        keep_block = keep_piece[pid]
        bad = np.flatnonzero(~keep_block)
        if bad.size:
            # the clock offset of the nearest kept block of the same run, for the message
            k = np.arange(live.size)
            before = np.maximum.accumulate(np.where(keep_block, k, -1))[bad]
            after = np.minimum.accumulate(np.where(keep_block, k, live.size)[::-1])[::-1][bad]
            ref = np.where((before >= 0) & (run[np.maximum(before, 0)] == run[bad]), before,
                           np.where((after < live.size)
                                    & (run[np.minimum(after, live.size - 1)] == run[bad]),
                                    after, -1))
            dev = np.where(ref >= 0, e[bad] - e[np.maximum(ref, 0)], np.nan)
            dropped.append(live[bad])
            d_reason.append(np.full(bad.size, REASON_TIME, dtype=object))
            text = np.char.mod("%+.6g s from the time its sequence id predicts",
                               np.nan_to_num(dev))
            d_detail.append(np.where(np.isfinite(dev), text,
                                     "no block of its run agrees with it").astype(object))

    # short runs out of time order (rule 3b)
    bad_run = _short_runs_out_of_order(run, sub.t, keep_block, min_run_blocks,
                                       time_tolerance_s, half_block)
    if bad_run.any():
        dropped.append(live[bad_run])
        d_reason.append(np.full(int(bad_run.sum()), REASON_TIME, dtype=object))
        d_detail.append(np.full(int(bad_run.sum()), "a short logging run out of time order "
                                "with the runs around it", dtype=object))
        keep_block &= ~bad_run

    # sessions and order (rule 4)
    ks = np.flatnonzero(keep_block)
    seq_k, t_k, x_k, key_k = sub.seq[ks], sub.t[ks], x[ks], sub.key[ks]
    new = np.ones(ks.size, dtype=bool)
    if ks.size > 1:
        dx = np.diff(x_k)
        miss = np.abs(np.diff(t_k) - rho[ks][1:] * dx)
        repeat_later = ((seq_k[1:] == 0) & (seq_k[:-1] == 0)
                        & (np.abs(np.diff(t_k)) > half_block[ks][1:]))
        new[1:] = ((miss > time_tolerance_s + rate_tolerance * np.abs(dx))
                   | (key_k[1:] != key_k[:-1]) | ((seq_k[1:] == 0) & (seq_k[:-1] != 0))
                   | repeat_later)
    session = np.cumsum(new) - 1
    del new, rho, run, run_start, p_start, pid
    skey = session.astype(np.int64) * (1 << 34) + seq_k
    reordered = np.zeros(0, dtype=np.int64)
    reordered_after = np.zeros(0, dtype=np.int64)
    dup_of = np.zeros(0, dtype=np.int64)
    if ks.size > 1 and (np.diff(skey) <= 0).any():
        running = np.maximum.accumulate(skey)
        order = np.lexsort((np.arange(ks.size), skey))
        sk = skey[order]
        tk = t_k[order]
        dup = np.r_[False, sk[1:] == sk[:-1]]
        first_of = order[np.maximum.accumulate(np.where(~dup, np.arange(ks.size), 0))]
        # a repeat is a duplicate when it also repeats the time (within half a block)
        dup &= np.abs(tk - t_k[first_of]) <= half_block[ks][order]
        first_of = order[np.maximum.accumulate(np.where(~dup, np.arange(ks.size), 0))]
        is_dup = np.zeros(ks.size, dtype=bool)
        is_dup[order[dup]] = True
        late = np.r_[False, skey[1:] < running[:-1]] & ~is_dup
        reordered = live[ks[late]]
        reordered_after = running[np.flatnonzero(late) - 1] % (1 << 34)
        if dup.any():
            dropped.append(live[ks[order[dup]]])
            dup_of = live[ks[first_of[dup]]]
            d_reason.append(np.full(int(dup.sum()), REASON_DUPLICATE, dtype=object))
            d_detail.append(np.full(int(dup.sum()), "", dtype=object))  # filled by the reader
        final = order[~dup]
    else:
        final = np.arange(ks.size)
    if dropped:
        dr = np.concatenate(dropped)
        o = np.argsort(dr, kind="stable")
        return BlockChecks(
            order=live[ks[final]], session=session[final], dropped=dr[o],
            dropped_reason=np.concatenate(d_reason)[o],
            dropped_detail=np.concatenate(d_detail)[o], reordered=reordered,
            reordered_after=reordered_after, duplicate_of=_dup_of_sorted(dr, o, dup_of),
        )
    empty = np.zeros(0, dtype=np.int64)
    return BlockChecks(order=live[ks[final]], session=session[final], dropped=empty,
                       dropped_reason=np.zeros(0, dtype=object),
                       dropped_detail=np.zeros(0, dtype=object), reordered=reordered,
                       reordered_after=reordered_after, duplicate_of=empty)


def _dup_of_sorted(dr: np.ndarray, o: np.ndarray, dup_of: np.ndarray) -> np.ndarray:
    """For each dropped block (sorted order) the block it duplicates, or -1."""
    full = np.full(dr.size, -1, dtype=np.int64)
    if dup_of.size:
        full[dr.size - dup_of.size:] = dup_of  # duplicates are appended last
    return full[o]
