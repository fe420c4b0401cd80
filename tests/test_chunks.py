"""A recording in chunks (:mod:`eits.chunks`): in memory and on disk, the chunks put back
together are the recording, their edges fall on the alignment, and a writable chunk's
change is kept."""

from __future__ import annotations

import numpy as np
import pytest

from eits.chunks import InMemory, OnDisk, chunk_ranges
from eits.io import read_cwa


@pytest.fixture(scope="module")
def rec(project):
    return read_cwa(project / "data" / "raw" / "p01.cwa")


def test_ranges_cover_the_samples_on_the_alignment():
    rs = chunk_ranges(1000, 300, align=70, start=5, stop=990)
    assert rs[0][0] == 5 and rs[-1][1] == 990
    assert all(a[1] == b[0] for a, b in zip(rs[:-1], rs[1:], strict=True))
    assert all(k1 % 70 == 0 for _, k1 in rs[:-1])
    assert chunk_ranges(10, 300, align=70) == [(0, 10)]
    assert chunk_ranges(10, 300, start=10) == []


@pytest.mark.parametrize("kind", ["memory", "disk"])
def test_chunks_put_together_are_the_recording(rec, tmp_path, kind):
    src = InMemory(rec, 100_000) if kind == "memory" else \
        OnDisk.from_recording(tmp_path / "r", rec, 100_000)
    parts = list((k0, c.t_s.copy(), c.acc_g.copy(), c.gyr_dps.copy(), c.segments)
                 for k0, c in src.chunks(align=250))
    assert len(parts) > 3
    np.testing.assert_array_equal(np.concatenate([p[1] for p in parts]), rec.t_s)
    np.testing.assert_array_equal(np.concatenate([p[2] for p in parts]), rec.acc_g)
    np.testing.assert_array_equal(np.concatenate([p[3] for p in parts]), rec.gyr_dps)
    assert sum(int(p[4]["n_samples"].sum()) for p in parts) == rec.n_samples
    np.testing.assert_array_equal(src.meta.acc_g, rec.acc_g)
    a, g, t = src.read(1000, 1500)
    np.testing.assert_array_equal(g, rec.gyr_dps[1000:1500])
    assert [k0 for k0, _ in src.chunks(reverse=True)] == \
        sorted((k0 for k0, _ in src.chunks()), reverse=True)


def test_a_writable_chunk_on_disk_keeps_its_change(rec, tmp_path):
    src = OnDisk.from_recording(tmp_path / "r", rec, 100_000)
    for _, c in src.chunks(writable=True):
        c.acc_g[...] *= 2.0
    np.testing.assert_array_equal(src.meta.acc_g, 2.0 * rec.acc_g)
    assert src._header.acc_g.size == 0  # the header holds no samples



@pytest.mark.parametrize("kind", ["memory", "disk"])
def test_times_at_scattered_samples_are_the_whole_arrays(rec, tmp_path, kind):
    """Unsorted, repeated, in every chunk and 2-d: ``meta.t_s[idx]``, read chunk by chunk."""
    src = InMemory(rec, 100_000) if kind == "memory" else \
        OnDisk.from_recording(tmp_path / "r", rec, 100_000)
    idx = np.random.default_rng(2).integers(0, rec.n_samples, 999)
    idx[:3] = [rec.n_samples - 1, 0, idx[5]]
    np.testing.assert_array_equal(src.times_at(idx), rec.t_s[idx])
    np.testing.assert_array_equal(src.times_at(idx.reshape(27, 37)), rec.t_s[idx].reshape(27, 37))
    assert src.times_at(np.zeros(0, np.int64)).shape == (0,)
    with pytest.raises(IndexError, match="out of range"):
        src.times_at([rec.n_samples])
    with pytest.raises(IndexError, match="out of range"):
        src.times_at([-1])


def test_long_wear_one_threshold_for_the_comparison_and_the_pages():
    """Past LONG_WEAR_H the pages render one at a time (and the comparison runs its models
    one at a time, the same function); up to it every page at once."""
    from types import SimpleNamespace

    from eits.ondisk import LONG_WEAR_H, long_wear
    from eits.reporting.build import _page_kernels

    def res(h):
        return SimpleNamespace(qc={"duration_s": h * 3600.0})

    assert not long_wear(LONG_WEAR_H * 3600.0) and long_wear(LONG_WEAR_H * 3600.0 + 1.0)
    assert _page_kernels(res(24.0), ["02", "03", "04"]) == 3
    assert _page_kernels(res(LONG_WEAR_H + 0.5), ["02", "03", "04"]) == 1
    assert _page_kernels(res(1.0), []) == 1


def test_a_scratch_file_without_disk_space_is_one_line(tmp_path, monkeypatch):
    """NpyFile.create reserves the file's space: a full disk is an error at creation that
    names the file and its size, not a crash when a window is first written."""
    import errno
    import os

    from eits.ondisk import NpyFile

    f = NpyFile.create(tmp_path / "q.npy", (1000, 4), np.float32)
    assert os.stat(f.path).st_blocks * 512 >= 16000  # reserved, not sparse

    def full(fd, offset, length):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(os, "posix_fallocate", full)
    with pytest.raises(OSError, match=r"no space on the disk for the scratch file .*q2\.npy "
                       r"\(0 MB\); free some"):
        NpyFile.create(tmp_path / "q2.npy", (1000, 4), np.float32)
