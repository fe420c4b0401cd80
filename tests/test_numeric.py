"""The compiled kernels of eits._numeric against the numpy they stand for."""

from __future__ import annotations

import numpy as np

from eits._numeric import epoch_posture


def test_epoch_posture_numbers_each_sample_as_the_floor_division():
    """Each sample's epoch is ``(t - t0) // epoch_s`` kept non-decreasing and below n_ep,
    also for samples on an epoch's start, a hair before it, a clock step back and a
    sample beyond the last epoch (the kernel divides only near the next start)."""
    rng = np.random.default_rng(4)
    epoch_s = 0.7
    rel = np.cumsum(rng.uniform(0.001, 0.02, 20_000))
    k = np.arange(1, int(rel[-1] / epoch_s))
    on = k * epoch_s  # samples exactly on the starts and one ulp before them
    rel = np.sort(np.concatenate([rel, on, np.nextafter(on, 0), np.nextafter(on, np.inf)]))
    rel[5000:5010] -= 3.0  # the clock stepping back
    t = np.concatenate([[0.0], rel])  # (t - t[0] is then t itself: the starts exactly)
    n_ep = int((t[-1] - t[0]) // epoch_s) - 2  # the last samples past the last epoch
    q = rng.normal(size=(len(t), 4)).astype(np.float32)
    gyr = rng.normal(size=(len(t), 3)).astype(np.float32)
    e = np.minimum(np.maximum.accumulate(((t - t[0]) // epoch_s).astype(np.int64)), n_ep - 1)
    count = np.bincount(e, minlength=n_ep)
    w, x, y, z = (q[:, i].astype(np.float64) for i in range(4))
    up_z = np.zeros(n_ep)
    np.add.at(up_z, e, 1.0 - 2.0 * (x * x + y * y))
    # two passes over two halves give the same as one (the second starts from the first's)
    for cuts in ([0, len(t)], [0, 7_777, len(t)]):
        last, parts = 0, []
        for i0, i1 in zip(cuts[:-1], cuts[1:], strict=True):
            part = epoch_posture(q, gyr, t, epoch_s, n_ep, i0, i1, last)
            last = part[4]
            parts.append(part)
        assert np.array_equal(sum(p[3] for p in parts), count)
        assert np.allclose(sum(p[0][:, 2] for p in parts), up_z, rtol=1e-12, atol=1e-9)
        assert last == e[-1]
