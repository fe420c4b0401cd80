"""The chunked reader equals the whole read (issue 24, bounded memory): real files, a
simulated one with a gap and clipping, a file with blocks out of order and repeated, any
sample range, and the content hash."""

from __future__ import annotations

import warnings

import numpy as np
import pandas as pd
import pytest
from conftest import real_file

from eits.io import ReadParams, cwa_chunks, read_cwa, write_cwa
from eits.io.cwa import block_checksum
from eits.io.cwa_chunks import CwaChunks, iter_chunks
from eits.io.recording import DeviceInfo, Recording

REAL = ["ax6_sample.cwa", "ax6_testfile.cwa", "ax3_sample.cwa", "ax3_testfile.cwa",
        "ax3_testfile_corrupt_blocks_0_13_14_142_143_144.cwa", "example-610-steps.cwa"]


def quiet(fn, *args, **kw):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return fn(*args, **kw)


@pytest.fixture(autouse=True)
def small_screen_ranges(monkeypatch):
    """Screen 7 blocks per mapped range, so the small files are screened in many."""
    monkeypatch.setattr(cwa_chunks, "SCREEN_BLOCKS", 7)


def assert_chunks_are_the_whole(path, chunk_samples):
    whole = quiet(read_cwa, path)
    chunks = quiet(lambda: list(iter_chunks(path, chunk_samples)))
    assert len(chunks) > 1
    np.testing.assert_array_equal(np.concatenate([c.t_s for c in chunks]), whole.t_s)
    np.testing.assert_array_equal(np.concatenate([c.acc_g for c in chunks]), whole.acc_g)
    if whole.gyr_dps is None:
        assert all(c.gyr_dps is None for c in chunks)
    else:
        np.testing.assert_array_equal(np.concatenate([c.gyr_dps for c in chunks]),
                                      whole.gyr_dps)
    # blocks and segments: each chunk's rows, counted from its first sample
    first = np.cumsum([0] + [c.n_samples for c in chunks[:-1]])
    blocks = pd.concat([c.blocks.assign(sample_start=c.blocks["sample_start"] + k)
                        for c, k in zip(chunks, first, strict=True)], ignore_index=True)
    pd.testing.assert_frame_equal(blocks, whole.blocks)
    for c, k in zip(chunks, first, strict=True):
        pd.testing.assert_frame_equal(c.segments, whole.select(k, k + c.n_samples).segments)
        assert c.device == whole.device
    clipped = np.sum([c.qc["clipped_acc"] for c in chunks], axis=0)
    assert clipped.tolist() == whole.qc["clipped_acc"]
    for key in ("n_blocks_read", "n_blocks_skipped", "ax6_swap_corrected_samples",
                "n_blocks_duplicate", "n_blocks_out_of_order", "temp_range_c"):
        assert chunks[0].qc[key] == whole.qc[key], key
    pd.testing.assert_frame_equal(chunks[0].qc["gaps"], whole.qc["gaps"])
    pd.testing.assert_frame_equal(chunks[0].qc["skipped_blocks"], whole.qc["skipped_blocks"])
    return whole, chunks


@pytest.mark.parametrize("name", REAL)
@pytest.mark.parametrize("chunk_samples", [40, 2000])
def test_real_files_in_chunks(name, chunk_samples):
    assert_chunks_are_the_whole(real_file(name), chunk_samples)


def _simulated(n=12_000, fs=100.0, gap_at=5000, gap_s=7.5, seed=1) -> Recording:
    rng = np.random.default_rng(seed)
    k = np.arange(n)
    t = 1.7e9 + 0.37 + k / (fs * 1.011) + 3e-3 * np.sin(k / n * 5)
    t[gap_at:] += gap_s
    acc = rng.normal(0, 0.3, (n, 3)).astype(np.float32)
    acc[:, 2] += 1
    gyr = rng.normal(0, 40, (n, 3)).astype(np.float32)
    gyr[4321, 1] = 3000.0  # clipped at full scale, in one chunk only
    dev = DeviceInfo(device_id=0x5B0042, session_id=3, hardware_type=0x64, hardware="AX6",
                     firmware=55, fs_nominal_hz=fs, acc_range_g=8.0, gyr_range_dps=2000.0)
    nb = -(-n // 40)
    blocks = pd.DataFrame({"sample_start": np.arange(nb) * 40, "sample_count": 40,
                           "temp_c": np.linspace(24, 31, nb)})
    return Recording(t, acc, gyr, blocks, pd.DataFrame(), dev)


def test_simulated_file_with_a_gap_swap_and_clipping(tmp_path):
    """Firmware 55 (the first 1024 samples of a run swapped), a gap, a clipped sample."""
    path = tmp_path / "sim.cwa"
    write_cwa(_simulated(), path)
    whole, chunks = assert_chunks_are_the_whole(path, 1500)
    assert len(whole.segments) == 2 and whole.qc["ax6_swap_corrected_samples"] == 1024
    assert sum(c.qc["clipped_gyr"][1] for c in chunks) == 1


def test_blocks_out_of_order_and_repeated(tmp_path):
    """Two blocks swapped in the file and one written twice: the chunks follow the whole
    read's order (sequence order, the repeat dropped)."""
    path = tmp_path / "sim.cwa"
    write_cwa(_simulated(gap_at=11_000), path)
    data = np.fromfile(path, np.uint8)
    blocks = data[1024:].reshape(-1, 512).copy()
    blocks[[40, 41]] = blocks[[41, 40]]
    blocks = np.insert(blocks, 120, blocks[100], axis=0)
    blocks[:, 510:512] = block_checksum(blocks).view(np.uint8).reshape(-1, 2)
    (tmp_path / "mixed.cwa").write_bytes(data[:1024].tobytes() + blocks.tobytes())
    whole, _ = assert_chunks_are_the_whole(tmp_path / "mixed.cwa", 997)
    assert whole.qc["n_blocks_out_of_order"] >= 1 and whole.qc["n_blocks_duplicate"] == 1


def test_any_sample_range_and_the_hash(tmp_path):
    path = tmp_path / "sim.cwa"
    write_cwa(_simulated(), path)
    p = ReadParams(content_hash="sha256")
    whole = quiet(read_cwa, path, params=p)
    cw = quiet(CwaChunks, path, p)
    assert cw.recording.qc["content_hash"] == whole.qc["content_hash"]
    for k0, k1 in [(0, 1), (13, 4999), (4990, 5010), (11_999, 12_000), (7, 12_000)]:
        part, ref = cw.select(k0, k1), whole.select(k0, k1)
        np.testing.assert_array_equal(part.t_s, ref.t_s)
        np.testing.assert_array_equal(part.acc_g, ref.acc_g)
        np.testing.assert_array_equal(part.gyr_dps, ref.gyr_dps)
        pd.testing.assert_frame_equal(part.blocks, ref.blocks)
        pd.testing.assert_frame_equal(part.segments, ref.segments)
    with pytest.raises(ValueError, match="hold none"):
        cw.select(500, 500)


def _read_all(fn, *args, **kw):
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        out = fn(*args, **kw)
    return out, sorted(str(c.message) for c in caught)


@pytest.mark.parametrize("name", ["ax6_sample.cwa", "ax3_testfile.cwa",
                                  "ax3_testfile_corrupt_blocks_0_13_14_142_143_144.cwa",
                                  "simulated"])
def test_read_on_disk_is_the_whole_read(tmp_path, name):
    """Real files (one with corrupt blocks) and the simulated one with a clipped sample:
    the same samples, tables, qc and warnings as the whole read."""
    from eits.chunks import read_on_disk
    from eits.io import read_recording

    if name == "simulated":
        path = tmp_path / "sim.cwa"
        write_cwa(_simulated(), path)
    else:
        path = real_file(name)
    whole, said = _read_all(read_recording, path)
    src, said_chunked = _read_all(read_on_disk, path, tmp_path / "r", chunk_samples=1000)
    m = src.meta
    for f in ("t_s", "acc_g", "gyr_dps"):
        a, b = getattr(m, f), getattr(whole, f)
        assert (a is None) == (b is None), f
        if b is not None:
            np.testing.assert_array_equal(a, b, err_msg=f)
    pd.testing.assert_frame_equal(m.blocks, whole.blocks)
    assert sorted(m.qc) == sorted(whole.qc)
    for k, v in whole.qc.items():
        if isinstance(v, pd.DataFrame):
            pd.testing.assert_frame_equal(m.qc[k], v)
        else:
            assert m.qc[k] == v, k
    assert said_chunked == said
