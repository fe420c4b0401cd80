"""The .cwa reader against the official decodings of real AX3/AX6 files."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from conftest import real_file

from eits.io import CwaFormatError, CwaWarning, read_cwa, read_omgui_csv
from eits.io.cwa import block_checksum

# effective rates from SOURCES.md (linear fit of the block timestamps)
RATES = {"ax6_testfile.cwa": 99.03, "ax6_sample.cwa": 98.40, "ax3_testfile.cwa": 98.86,
         "ax3_sample.cwa": 197.25, "example-610-steps.cwa": 98.52}


def read_quiet(path):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", CwaWarning)
        return read_cwa(path)


def f32_tol(values):
    """1e-5, or the float32 resolution of the reference value where that is coarser."""
    return np.maximum(1e-5, 2 * np.spacing(np.abs(values).astype(np.float32)).astype(float))


@pytest.mark.parametrize(
    "name, swap, gyr_range, acc_lsb",
    [("ax6_testfile", 1024, 250.0, 2048), ("ax6_sample", 128, 2000.0, 2048)],
)
def test_ax6_matches_reference_counts_and_floats(name, swap, gyr_range, acc_lsb):
    rec = read_quiet(real_file(f"{name}.cwa"))
    ref_int = np.loadtxt(real_file(f"{name}.reference-int.csv"), delimiter=",")
    ref = np.loadtxt(real_file(f"{name}.reference.csv"), delimiter=",")
    n = len(ref_int)
    assert rec.device.gyr_range_dps == gyr_range
    assert rec.qc["ax6_swap_corrected_samples"] == swap
    # the reference holds the stored order: swap its columns back in the first samples
    exp_acc, exp_gyr = ref_int[:, 1:4].copy(), ref_int[:, 4:7].copy()
    exp_acc[:swap], exp_gyr[:swap] = ref_int[:swap, 4:7], ref_int[:swap, 1:4]
    np.testing.assert_array_equal(np.round(rec.acc_g[:n] * acc_lsb), exp_acc)
    np.testing.assert_array_equal(np.round(rec.gyr_dps[:n] * (32768 / gyr_range)), exp_gyr)
    # floats after the swap region, within 1e-5 (or the reference's own float32 resolution)
    a, g = rec.acc_g[swap:n], rec.gyr_dps[swap:n]
    assert (np.abs(a - ref[swap:, 1:4]) <= f32_tol(ref[swap:, 1:4])).all()
    assert (np.abs(g - ref[swap:, 4:7]) <= f32_tol(ref[swap:, 4:7])).all()
    # times: cwa-convert ignores the fractional field; the two differ by < 1 sample
    assert np.abs(rec.t_s[:n] - ref[:, 0]).max() < 1.0 / rec.device.fs_nominal_hz


@pytest.mark.parametrize("name, swap", [("ax6_testfile.cwa", 1024), ("ax6_sample.cwa", 128)])
def test_ax6_swap_correction_gives_gravity_in_the_accelerometer(name, swap):
    rec = read_quiet(real_file(name))
    norm_acc = np.linalg.norm(rec.acc_g[:swap], axis=1)
    assert 0.95 < np.median(norm_acc) < 1.05  # corrected: gravity, |a| = 1 g
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", CwaWarning)
        raw = read_cwa(real_file(name), correct_ax6_swap=False)
    stored = np.median(np.linalg.norm(raw.acc_g[:swap], axis=1))
    assert abs(stored - 1) > 0.5  # stored order: gyro counts where the accelerometer should be
    np.testing.assert_array_equal(raw.acc_g[swap:], rec.acc_g[swap:])


def test_ax3_packed_matches_omgui_export():
    rec = read_quiet(real_file("ax3_testfile.cwa"))
    ref = np.loadtxt(real_file("ax3_testfile.csv"), delimiter=",")
    # the export lacks sample 22 (SOURCES.md); every other row matches
    keep = np.delete(np.arange(rec.n_samples), 22)
    assert len(ref) == len(keep)
    np.testing.assert_array_equal(np.round(rec.acc_g[keep] * 256), np.round(ref[:, 1:4] * 256))
    # OmGui/cwa-convert space samples at the nominal 100 Hz from an anchor up to 139 samples into
    # the block; the true rate is 98.86 Hz, so they differ from our times by up to ~1.5 samples
    assert np.abs(rec.t_s[keep] - ref[:, 0]).max() < 0.02
    assert rec.gyr_dps is None


@pytest.mark.parametrize("name", sorted(RATES))
def test_effective_rate_from_block_timestamps(name):
    rec = read_quiet(real_file(name))
    assert rec.fs_hz == pytest.approx(RATES[name], abs=0.02)
    assert rec.fs_hz != rec.device.fs_nominal_hz
    assert (np.diff(rec.t_s) > 0).all()
    # per-sample dt follows the measured rate, not the nominal one
    assert np.mean(np.diff(rec.t_s)) == pytest.approx(1 / RATES[name], rel=2e-4)


def test_corrupt_blocks_are_skipped_and_reported():
    path = real_file("ax3_testfile_corrupt_blocks_0_13_14_142_143_144.cwa")
    with pytest.warns(CwaWarning, match="skipped 6 of 145 blocks"):
        rec = read_cwa(path)
    clean = read_quiet(real_file("ax3_testfile.cwa"))
    qc = rec.qc
    assert qc["n_blocks_skipped"] == 6
    assert qc["skipped_blocks"]["file_block"].tolist() == [0, 13, 14, 142, 143, 144]
    assert set(qc["skipped_blocks"]["reason"]) == {"checksum"}
    assert rec.n_samples == 16680
    valid = np.setdiff1d(np.arange(145), [0, 13, 14, 142, 143, 144])
    idx = (valid[:, None] * 120 + np.arange(120)).ravel()
    np.testing.assert_array_equal(rec.acc_g, clean.acc_g[idx])
    # the hole of blocks 13-14 is a recorded gap of 240 samples
    assert len(qc["gaps"]) == 1
    assert qc["gaps"]["duration_s"].iloc[0] == pytest.approx(240 / 98.86, rel=0.01)
    np.testing.assert_allclose(rec.t_s, clean.t_s[idx], atol=2e-3)


def test_file_without_fractional_timestamps(real):
    rec = read_quiet(real("example-610-steps.cwa"))
    assert rec.n_samples == 71400
    assert rec.device.device_id == 1841
    assert rec.duration_s == pytest.approx(724.7, abs=0.5)
    assert (rec.blocks["events"] & 0x04 != 0).sum() == 2  # two double taps
    assert len(rec.segments) == 1


def test_header_fields():
    rec = read_quiet(real_file("ax6_testfile.cwa"))
    d = rec.device
    assert (d.device_id, d.session_id, d.hardware, d.firmware) == (6011834, 993, "AX6", 54)
    assert d.annotations == {"_sc": "993", "_sn": "test"}
    assert (d.fs_nominal_hz, d.acc_range_g) == (100.0, 16.0)
    b = rec.blocks
    assert b["temp_c"].between(0, 50).all() and b["battery_v"].between(3, 4.5).all()
    assert rec.qc["clipped_gyr"] == [303, 166, 245]
    assert read_quiet(real_file("ax6_sample.cwa")).device.device_id == 6011802


# ----------------------------------------------------------------- bad input
def test_empty_not_cwa_and_header_only(tmp_path):
    empty = tmp_path / "empty.cwa"
    empty.write_bytes(b"")
    with pytest.raises(CwaFormatError, match="empty"):
        read_cwa(empty)
    text = tmp_path / "notes.cwa"
    text.write_bytes(b"time,ax,ay,az\n" * 100)
    with pytest.raises(CwaFormatError, match="not a .cwa file"):
        read_cwa(text)
    header = tmp_path / "header.cwa"
    header.write_bytes(real_file("ax6_sample.cwa").read_bytes()[:1024])
    with pytest.raises(CwaFormatError, match="header only") as err:
        read_cwa(header)
    assert str(header) in str(err.value)
    with pytest.raises(CwaFormatError, match="cannot open"):
        read_cwa(tmp_path / "missing.cwa")


def _blocks(data: bytes) -> np.ndarray:
    return np.frombuffer(data, dtype=np.uint8)[1024:].reshape(-1, 512).copy()


def _file(header: bytes, blocks: np.ndarray) -> bytes:
    return header[:1024] + blocks.tobytes()


def _fix(blocks: np.ndarray, which) -> None:
    blocks[which, 510:512] = block_checksum(blocks[which]).view(np.uint8).reshape(-1, 2)


def test_unknown_packing_names_block(tmp_path):
    data = real_file("ax6_sample.cwa").read_bytes()
    b = _blocks(data)
    b[5, 25] = 0x77
    _fix(b, [5])
    path = tmp_path / "odd.cwa"
    path.write_bytes(_file(data, b))
    with pytest.raises(CwaFormatError, match=r"data block 5 .*0x77") as err:
        read_cwa(path)
    assert err.value.offset == 1024 + 5 * 512


def test_truncated_last_block_keeps_everything_before(tmp_path):
    data = real_file("ax6_sample.cwa").read_bytes()
    path = tmp_path / "cut.cwa"
    path.write_bytes(data[: len(data) - 300])
    with pytest.warns(CwaWarning, match="212 bytes .* truncated"):
        rec = read_cwa(path)
    full = read_quiet(real_file("ax6_sample.cwa"))
    assert rec.n_samples == full.n_samples - 40
    assert rec.qc["truncated_bytes"] == 212
    np.testing.assert_array_equal(rec.acc_g, full.acc_g[:-40])


def test_restarted_sequence_never_overwrites(tmp_path):
    data = real_file("ax6_sample.cwa").read_bytes()
    b = _blocks(data)
    seq = b[:, 10:14].copy().view("<u4").ravel()
    seq[150:] = np.arange(b.shape[0] - 150)  # logging resumed: counter back at 0
    b[:, 10:14] = seq.astype("<u4").view(np.uint8).reshape(-1, 4)
    _fix(b, slice(None))
    path = tmp_path / "restart.cwa"
    path.write_bytes(_file(data, b))
    with pytest.warns(CwaWarning, match="logging restarted"):
        rec = read_cwa(path, correct_ax6_swap=False)
    orig = read_cwa(real_file("ax6_sample.cwa"), correct_ax6_swap=False)
    assert rec.n_samples == orig.n_samples
    np.testing.assert_array_equal(rec.gyr_dps, orig.gyr_dps)  # file order, nothing lost
    assert len(rec.segments) == 2 and rec.qc["gaps"]["reason"].tolist() == ["logging restarted"]
    assert (rec.blocks["segment"].to_numpy()[150:] == 1).all()


def test_read_omgui_csv_matches_cwa():
    csv = read_omgui_csv(real_file("ax6_testfile.csv"))
    rec = read_cwa(real_file("ax6_testfile.cwa"), correct_ax6_swap=False)
    assert csv.n_samples == rec.n_samples
    np.testing.assert_allclose(csv.acc_g, rec.acc_g, atol=1e-6)
    np.testing.assert_allclose(csv.gyr_dps, rec.gyr_dps, atol=2e-5)
    assert csv.fs_hz == pytest.approx(99.04, abs=0.02)
