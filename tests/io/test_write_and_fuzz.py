"""write_cwa -> read_cwa round trips, gaps, and mutated real files."""

from __future__ import annotations

import warnings

import numpy as np
import pandas as pd
import pytest
from conftest import real_file
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from eits.cli import main
from eits.io import CwaFormatError, CwaWarning, DeviceInfo, Recording, read_cwa, write_cwa
from eits.io.cwa import block_checksum


def make_recording(n=4000, fs=200.0, rate_error=0.013, gap_at=None, gap_s=0.0, seed=0):
    rng = np.random.default_rng(seed)
    k = np.arange(n)
    t = 1.7e9 + 0.123 + k / (fs * (1 + rate_error)) + 2e-3 * np.sin(k / n * 3)
    if gap_at is not None:
        t[gap_at:] += gap_s
    acc = rng.normal(0, 0.3, (n, 3)).astype(np.float32)
    acc[:, 2] += 1
    gyr = rng.normal(0, 50, (n, 3)).astype(np.float32)
    gyr[10, 0] = 2000  # beyond +-1000: clipped at full scale
    dev = DeviceInfo(device_id=0x5B1234, session_id=7, hardware_type=0x64, hardware="AX6",
                     firmware=56, fs_nominal_hz=fs, acc_range_g=8.0, gyr_range_dps=1000.0,
                     annotations={"_sc": "demo 1"})
    nb = -(-n // 40)
    blocks = pd.DataFrame({"sample_start": np.arange(nb) * 40, "sample_count": 40,
                           "temp_c": np.linspace(21, 33, nb)})
    return Recording(t, acc, gyr, blocks, pd.DataFrame(), dev)


def test_write_read_round_trip(tmp_path):
    rec = make_recording()
    path = tmp_path / "sim.cwa"
    write_cwa(rec, path)
    with pytest.warns(CwaWarning, match="clipped"):
        back = read_cwa(path)
    assert back.n_samples == rec.n_samples
    np.testing.assert_array_equal(np.round(back.acc_g * 4096), np.round(rec.acc_g * 4096))
    exp_gyr = np.clip(np.round(rec.gyr_dps * 32.768), -32768, 32767)
    np.testing.assert_array_equal(np.round(back.gyr_dps * 32.768), exp_gyr)
    # one tick of the 15-bit fractional-second field
    assert np.abs(back.t_s - rec.t_s).max() <= 1 / 32768
    assert back.device.device_id == rec.device.device_id
    assert back.device.annotations == {"_sc": "demo 1"}
    assert back.qc["clipped_gyr"] == [1, 0, 0]
    np.testing.assert_allclose(back.blocks["temp_c"], rec.blocks["temp_c"], atol=75 / 256)
    assert back.fs_hz == pytest.approx(200 * 1.013, rel=1e-3)


def test_writer_in_uneven_pieces_writes_the_whole_recordings_file(tmp_path):
    """CwaWriter (a recording written as it is made, issue 24): samples in pieces that end
    inside blocks, each with the temperature of the blocks that start in it, and the
    session given only at the end, make write_cwa's file of the whole recording byte for
    byte (header and every block's session and checksum rewritten)."""
    import dataclasses

    from eits.io.cwa_write import CwaWriter

    rec = make_recording(n=4037)
    write_cwa(rec, tmp_path / "whole.cwa")
    temp = rec.blocks["temp_c"].to_numpy()
    dev0 = dataclasses.replace(rec.device, session_id=0)
    with CwaWriter(tmp_path / "pieces.cwa", dev0) as w:
        for k0, k1 in [(0, 37), (37, 1000), (1000, 1003), (1003, 4037)]:
            w.write(rec.t_s[k0:k1], rec.acc_g[k0:k1], rec.gyr_dps[k0:k1],
                    temp[-(-k0 // 40):-(-k1 // 40)])
        w.close(session_id=rec.device.session_id)
    assert (tmp_path / "pieces.cwa").read_bytes() == (tmp_path / "whole.cwa").read_bytes()


def test_accelerometer_only_round_trip(tmp_path):
    """An AX6 with its gyroscope off: 3-axis blocks (0x32) of 80 samples, read back with no
    gyroscope, the same counts and times."""
    rec = make_recording(n=4100)
    acc_only = rec.replace(gyr_dps=None, device=rec.device.__class__(
        **{**rec.device.__dict__, "gyr_range_dps": None}))
    path = tmp_path / "acc.cwa"
    write_cwa(acc_only, path)
    raw = np.fromfile(path, np.uint8)[1024:].reshape(-1, 512)
    assert set(raw[:, 25]) == {0x32} and len(raw) == -(-4100 // 80)
    back = read_cwa(path)
    assert back.gyr_dps is None and back.device.gyr_range_dps is None
    assert back.n_samples == rec.n_samples
    np.testing.assert_array_equal(np.round(back.acc_g * 4096), np.round(rec.acc_g * 4096))
    assert np.abs(back.t_s - rec.t_s).max() <= 1 / 32768


def test_time_gap_is_recorded(tmp_path):
    rec = make_recording(gap_at=2000, gap_s=12.5)
    path = tmp_path / "gap.cwa"
    write_cwa(rec, path)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", CwaWarning)
        back = read_cwa(path)
    gaps = back.qc["gaps"]
    assert len(gaps) == 1 and gaps["reason"].iloc[0] == "time jump"
    assert gaps["duration_s"].iloc[0] == pytest.approx(12.5, abs=0.01)
    assert gaps["after_sample"].iloc[0] == 2000
    assert np.abs(back.t_s - rec.t_s).max() <= 1 / 32768


# ----------------------------------------------------------------- mutations (hypothesis)
SOURCE_FILES = ["ax6_sample.cwa", "ax3_testfile.cwa"]


def _valid_block_values(data: bytes):
    """Checksum status of each block of a byte string, as the format defines it."""
    start = 1024
    nb = max(0, (len(data) - start) // 512)
    blocks = np.frombuffer(data[start : start + nb * 512], dtype=np.uint8).reshape(nb, 512)
    words = blocks.view("<u2")
    return (words.sum(axis=1, dtype=np.uint32) & 0xFFFF) == 0


mutation = st.one_of(
    st.tuples(st.just("truncate"), st.integers(0, 140_000)),
    st.tuples(st.just("flip"), st.lists(st.tuples(st.integers(0, 140_000), st.integers(1, 255)),
                                        min_size=1, max_size=20)),
    st.tuples(st.just("zero"), st.lists(st.integers(0, 300), min_size=1, max_size=10)),
    st.tuples(st.just("restart"), st.integers(1, 250)),
)


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(name=st.sampled_from(SOURCE_FILES), m=mutation)
def test_mutated_files_raise_only_format_errors(name, m, tmp_path_factory):
    data = bytearray(real_file(name).read_bytes())
    kind, arg = m
    if kind == "truncate":
        data = data[: arg % (len(data) + 1)]
    elif kind == "flip":
        for pos, xor in arg:
            data[pos % len(data)] ^= xor
    elif kind == "zero":
        nb = (len(data) - 1024) // 512
        for k in arg:
            o = 1024 + 512 * (k % nb)
            data[o : o + 512] = bytes(512)
    else:  # sequence counter restarts at block `arg`, checksums fixed
        b = np.frombuffer(bytes(data[1024:]), dtype=np.uint8).reshape(-1, 512).copy()
        k = arg % b.shape[0]
        seq = np.arange(b.shape[0], dtype=np.uint32)
        seq[k:] -= k
        b[:, 10:14] = seq.view(np.uint8).reshape(-1, 4)
        b[:, 510:512] = block_checksum(b).view(np.uint8).reshape(-1, 2)
        data[1024:] = b.tobytes()
    path = tmp_path_factory.mktemp("mut") / "m.cwa"
    path.write_bytes(bytes(data))
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", CwaWarning)
            rec = read_cwa(path)
    except CwaFormatError as exc:
        assert str(path) in str(exc)
        return
    ok = _valid_block_values(bytes(data))
    used = rec.blocks["file_block"].to_numpy()
    assert ok[used].all(), "samples taken from a block whose checksum fails"
    assert rec.n_samples == int(rec.blocks["sample_count"].sum())
    assert np.isfinite(rec.t_s).all() and np.isfinite(rec.acc_g).all()
    if kind == "restart":  # nothing lost silently, file order kept
        orig = read_cwa(real_file(name), correct_ax6_swap=False)
        sk = rec.qc["skipped_blocks"]
        overlap = sk[sk["reason"] == "time overlaps other data"] if len(sk) else sk
        per_block = int(rec.blocks["sample_count"].max())
        assert rec.n_samples + per_block * len(overlap) == orig.n_samples
        if len(overlap):
            return  # a block reported as skipped (the known case below)
        if rec.gyr_dps is None:
            np.testing.assert_array_equal(rec.acc_g, orig.acc_g)


# ----------------------------------------------------------------- CLI
def test_cli_info_and_convert(tmp_path, capsys):
    assert main(["info", str(real_file("ax6_testfile.cwa"))]) == 0
    out = capsys.readouterr().out
    for text in ("AX6 id 6011834", "effective 99.0", "+-250 deg/s", "1024 samples corrected",
                 "gyroscope [303, 166, 245]"):
        assert text in out
    dst = tmp_path / "x.parquet"
    assert main(["convert", str(real_file("ax6_sample.cwa")), str(dst)]) == 0
    df = pd.read_parquet(dst)
    assert len(df) == 10360 and {"t_s", "acc_x_g", "gyr_z_dps", "temp_c"} <= set(df.columns)
    assert main(["convert", str(real_file("ax6_sample.cwa")), str(tmp_path / "x.csv")]) == 0
    assert len(pd.read_csv(tmp_path / "x.csv")) == 10360


def test_cli_error_is_one_line(tmp_path, capsys):
    bad = tmp_path / "bad.cwa"
    bad.write_bytes(b"hello")
    assert main(["info", str(bad)]) == 2
    err = capsys.readouterr().err
    assert "not a .cwa file" in err and str(bad) in err and "Traceback" not in err


@pytest.mark.xfail(strict=True, reason="known: a restart 3 blocks into ax6_sample.cwa times "
                   "its first short segment so that the next block seems to overlap it, and "
                   "that block (40 samples) is skipped, reported, instead of kept")
def test_a_restart_after_three_blocks_keeps_every_block(tmp_path):
    data = bytearray(real_file("ax6_sample.cwa").read_bytes())
    b = np.frombuffer(bytes(data[1024:]), dtype=np.uint8).reshape(-1, 512).copy()
    seq = np.arange(b.shape[0], dtype=np.uint32)
    seq[3:] -= 3
    b[:, 10:14] = seq.view(np.uint8).reshape(-1, 4)
    b[:, 510:512] = block_checksum(b).view(np.uint8).reshape(-1, 2)
    path = tmp_path / "r.cwa"
    path.write_bytes(bytes(data[:1024]) + b.tobytes())
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", CwaWarning)
        assert read_cwa(path).n_samples == read_cwa(real_file("ax6_sample.cwa")).n_samples
