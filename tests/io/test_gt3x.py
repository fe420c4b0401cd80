"""The .gt3x reader against ActiLife's export, pygt3x and the documented format."""

from __future__ import annotations

import sys
import warnings
import zipfile

import numpy as np
import pandas as pd
import pytest
from conftest import real_file

from eits.io import MissingExtraError, RecordingFormatError, RecordingWarning, read_gt3x
from eits.io.dispatch import serial_device_id

T0 = 1616169420  # the ISM file's first record (info.txt Start Date, device clock)


def quiet(path, **kw):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RecordingWarning)
        return read_gt3x(path, **kw)


# --------------------------------------------------------------------------- synthetic files
def record(typ: int, ts: int, payload: bytes) -> bytes:
    """A log record [G]: 1E, type, ts, size, payload, one's complement of the XOR."""
    head = bytes([0x1E, typ]) + int(ts).to_bytes(4, "little") + len(payload).to_bytes(2, "little")
    x = 0
    for c in head + payload:
        x ^= c
    return head + payload + bytes([~x & 0xFF])


def activity2(ts: int, counts) -> bytes:
    return record(0x1A, ts, np.asarray(counts, "<i2").tobytes())


INFO = ("Serial Number: MOS2E12345678\nDevice Type: wGT3XBT\nFirmware: 1.9.2\nSample Rate: 30\n"
        f"Start Date: {621355968000000000 + T0 * 10**7}\nStop Date: 0\n")


def write_gt3x(path, log: bytes, info: str = INFO):
    with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED) as z:
        z.writestr("info.txt", info)
        z.writestr("log.bin", log)
    return path


def counts_of(seconds: int, seed: int = 0):
    rng = np.random.default_rng(seed)
    return rng.integers(-2000, 2000, (seconds, 30, 3))


def log_of(counts, t0=T0) -> list[bytes]:
    return [activity2(t0 + s, c) for s, c in enumerate(counts)]


# --------------------------------------------------------------------------- real files
def test_neo_activity_bin_equals_actilife_export():
    """The NHANES layout (GT3X+ firmware 2.5.0) against ActiLife's CSV of the same file:
    every value equal to its 3 decimals, every count equal, the times the start plus
    n / 30 s."""
    rec = quiet(real_file("actigraph_neo.gt3x"))
    ref = np.loadtxt(real_file("actigraph_neo.reference.csv"), delimiter=",", skiprows=11)
    assert rec.acc_g.shape == ref.shape == (18004, 3)
    np.testing.assert_array_equal(np.round(rec.acc_g.astype(np.float64), 3), ref)
    np.testing.assert_array_equal(np.round(rec.acc_g.astype(np.float64) * 341), np.round(ref * 341))
    start = (pd.Timestamp("2021-12-20 11:55:00") - pd.Timestamp(0)).total_seconds()  # CSV header
    assert rec.t_s[0] == start
    assert np.abs(np.diff(rec.t_s) - 1 / 30).max() < 1e-6
    assert len(rec.segments) == 1 and len(rec.qc["gaps"]) == 0
    d = rec.device
    assert (d.fs_nominal_hz, d.acc_range_g, d.gyr_range_dps) == (30.0, 6.0, None)
    assert rec.gyr_dps is None
    assert d.device_id == serial_device_id("NEO1C04110003") and d.annotations["serial"] == \
        "NEO1C04110003"
    # one block a second, light from lux.bin, no temperature in the format
    with zipfile.ZipFile(real_file("actigraph_neo.gt3x")) as z:
        lux = np.frombuffer(z.read("lux.bin"), "<u2")
    assert len(rec.blocks) == 601 and (rec.blocks["sample_count"][:600] == 30).all()
    np.testing.assert_array_equal(rec.blocks["light"][:600], lux)
    assert np.isnan(rec.blocks["temp_c"]).all()


def test_idle_sleep_mode_is_gaps_by_default():
    """ISM_Enabled.gt3x (GT9X Link): 73 ACTIVITY2 records of 30 samples; the device slept
    68 s, 38 s and the last 121 s (EVENT 0x08 .. 0x09)."""
    with pytest.warns(RecordingWarning, match="idle sleep mode: 3 stretch"):
        rec = read_gt3x(real_file("actigraph_ism_enabled.gt3x"))
    assert rec.n_samples == 73 * 30 and len(rec.segments) == 3
    gaps = rec.qc["gaps"]
    assert gaps["reason"].tolist() == ["idle sleep mode"] * 2
    np.testing.assert_allclose(gaps["duration_s"], [68, 38], atol=1e-6)
    np.testing.assert_allclose(gaps["t_start_s"], [1616169444, 1616169537])
    ism = rec.qc["idle_sleep"]
    np.testing.assert_array_equal(ism["t_start_s"], [1616169444, 1616169537, 1616169599])
    np.testing.assert_array_equal(ism["duration_s"], [68, 38, 121])
    # the first sample as pygt3x 0.7.1 reads it (0.019531, 0.015625, 1.035156 g at 256/g)
    np.testing.assert_array_equal(rec.acc_g[0] * 256, [5, 4, 265])
    assert rec.t_s[0] == T0 and rec.device.acc_range_g == 8.0
    assert rec.blocks["battery_v"].iloc[0] == pytest.approx(4.09, abs=0.01)  # info.txt
    assert np.isnan(rec.blocks["temp_c"]).all()


def test_idle_sleep_mode_filled_as_actilife():
    """Filled: 300 s x 30 Hz (info.txt Start to Last Sample Time), as pygt3x gives; each
    sleep holds the last sample before it (pygt3x's own test: 1616169537-1616169574)."""
    rec = quiet(real_file("actigraph_ism_enabled.gt3x"), fill_idle_sleep=True)
    assert rec.n_samples == 9000 and len(rec.segments) == 1
    assert rec.qc["idle_sleep_filled_samples"] == 9000 - 73 * 30
    sleep = (rec.t_s >= 1616169537) & (rec.t_s < 1616169575)
    before = np.flatnonzero(rec.t_s < 1616169537)[-1]
    assert (rec.acc_g[sleep] == rec.acc_g[before]).all()
    assert int(rec.blocks["events"].sum()) == 68 + 38 + 121
    assert rec.t_s[-1] == pytest.approx(1616169720 - 1 / 30)


@pytest.mark.parametrize("fill", [False, True])
def test_same_as_pygt3x(fill):
    """Cross-implementation check against ActiGraph's pygt3x (the optional extra)."""
    pytest.importorskip("pygt3x.reader")
    path = real_file("actigraph_ism_enabled.gt3x")
    own, ref = quiet(path, fill_idle_sleep=fill), quiet(path, fill_idle_sleep=fill,
                                                        backend="pygt3x")
    np.testing.assert_array_equal(own.acc_g, ref.acc_g)
    np.testing.assert_array_equal(own.t_s, ref.t_s)
    assert len(own.segments) == len(ref.segments)


# --------------------------------------------------------------------------- the format
def test_documented_12bit_example(tmp_path):
    """ACTIVITY (0x00): the example of LogRecords/Activity.md, 3 samples in 14 bytes (the
    last nibble unused): Y, X, Z = (6, 8, -323), (7, 9, -321), (7, 8, -321)."""
    payload = bytes.fromhex("006008EBD007009EBF007008EBF0")
    info = INFO.replace("MOS2E12345678", "NEO1A12345678").replace("Rate: 30", "Rate: 3")
    rec = quiet(write_gt3x(tmp_path / "a.gt3x", record(0x00, T0, payload), info))
    np.testing.assert_array_equal(np.round(rec.acc_g * 341),
                                  [[8, 6, -323], [9, 7, -321], [8, 7, -321]])
    np.testing.assert_allclose(np.round(rec.acc_g.astype(float), 3),
                               [[0.023, 0.018, -0.947], [0.026, 0.021, -0.941],
                                [0.023, 0.021, -0.941]])
    np.testing.assert_allclose(rec.t_s, T0 + np.arange(3) / 3)


def test_activity2_counts_scale_and_order(tmp_path):
    counts = counts_of(5)
    rec = read_gt3x(write_gt3x(tmp_path / "a.gt3x", b"".join(log_of(counts))))
    np.testing.assert_array_equal(rec.acc_g * 256, counts.reshape(-1, 3))  # MOS: 256 LSB/g
    np.testing.assert_allclose(rec.t_s, T0 + np.arange(150) / 30)
    assert rec.qc["warnings"] == [] and len(rec.blocks) == 5


def test_parameters_record_gives_the_scale(tmp_path):
    """PARAMETERS (0x15) ACCEL_SCALE, address 0 id 55, 0x09400000 = 256 (the doc's example);
    here 0x0A400000 = 512 LSB/g, over the serial's 256."""
    params = bytes.fromhex("00003700") + (0x0A400000).to_bytes(4, "little")
    counts = counts_of(2)
    log = record(0x15, T0, params) + b"".join(log_of(counts))
    rec = read_gt3x(write_gt3x(tmp_path / "p.gt3x", log))
    np.testing.assert_array_equal(rec.acc_g * 512, counts.reshape(-1, 3))


def test_padding_usb_records_and_other_types_are_not_samples(tmp_path):
    counts = counts_of(3)
    r = log_of(counts)
    log = (r[0] + b"\x00\x00\x00" + record(0x1A, T0 + 1, b"\x01") + record(0x02, T0, b"\xd1\x0f")
           + r[1] + record(0x05, T0 + 1, b"\x10\x00") + r[2])
    rec = read_gt3x(write_gt3x(tmp_path / "a.gt3x", log))
    np.testing.assert_array_equal(rec.acc_g * 256, counts.reshape(-1, 3))
    assert rec.qc["n_blocks_skipped"] == 0
    assert rec.blocks["battery_v"].tolist() == pytest.approx([4.049] * 3)
    assert rec.blocks["light"].tolist() == [0, 16, 16]  # the latest LUX record by time


def test_corrupt_record_and_junk_are_skipped_and_reported(tmp_path):
    counts = counts_of(8)
    r = log_of(counts)
    bad = bytearray(r[2])
    bad[20] ^= 0xFF  # a payload byte: the checksum fails, the record is framed
    log = b"".join(r[:2]) + bytes(bad) + b"".join(r[3:5]) + b"\x55\x1e\x07garbage" + b"".join(r[5:])
    with pytest.warns(RecordingWarning, match="skipped 2 parts of log.bin"):
        rec = read_gt3x(write_gt3x(tmp_path / "c.gt3x", log))
    keep = np.r_[0:2, 3:8]
    np.testing.assert_array_equal(rec.acc_g * 256, counts[keep].reshape(-1, 3))
    sk = rec.qc["skipped_blocks"]
    assert sk["reason"].tolist() == ["checksum mismatch", "unreadable bytes"]
    assert sk["offset_bytes"].tolist() == [2 * len(r[0]), 5 * len(r[0])]
    assert rec.qc["gaps"]["duration_s"].round(6).tolist() == [1.0]  # the lost second


def test_truncated_log_keeps_every_whole_record(tmp_path):
    log = b"".join(log_of(counts_of(4)))
    with pytest.warns(RecordingWarning, match="truncated record"):
        rec = read_gt3x(write_gt3x(tmp_path / "t.gt3x", log[:-50]))
    assert rec.n_samples == 90 and rec.qc["truncated_bytes"] == len(log) // 4 - 50


def test_out_of_order_and_repeated_seconds(tmp_path):
    counts = counts_of(4)
    r = log_of(counts)
    log = r[0] + r[2] + r[1] + r[3] + activity2(T0 + 3, counts[0])
    with pytest.warns(RecordingWarning):
        rec = read_gt3x(write_gt3x(tmp_path / "o.gt3x", log))
    np.testing.assert_array_equal(rec.acc_g * 256, counts.reshape(-1, 3))
    assert (np.diff(rec.t_s) > 0).all()
    assert rec.qc["skipped_blocks"]["reason"].tolist() == ["duplicate time stamp"]


@pytest.mark.parametrize("cut", ["zip", "no_log", "no_rate", "empty_log"])
def test_unreadable_files_are_one_line_errors(tmp_path, cut):
    good = write_gt3x(tmp_path / "g.gt3x", b"".join(log_of(counts_of(3))))
    path = tmp_path / "bad.gt3x"
    if cut == "zip":
        path.write_bytes(good.read_bytes()[:-100])
    elif cut == "no_log":
        with zipfile.ZipFile(path, "w") as z:
            z.writestr("info.txt", INFO)
    elif cut == "no_rate":
        write_gt3x(path, b"".join(log_of(counts_of(3))), INFO.replace("Sample Rate", "Rate"))
    else:
        write_gt3x(path, record(0x02, T0, b"\xd1\x0f"))
    with pytest.raises(RecordingFormatError) as e:
        read_gt3x(path)
    msg = str(e.value)
    assert msg.startswith(str(path)) and "\n" not in msg


def test_activity3_without_pygt3x_names_the_extra(tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "pygt3x", None)  # import pygt3x raises ImportError
    monkeypatch.setitem(sys.modules, "pygt3x.reader", None)
    path = write_gt3x(tmp_path / "a3.gt3x", record(0x1B, T0, bytes(90)))
    with pytest.raises(MissingExtraError, match=r"pip install 'eits\[gt3x\]'") as e:
        read_gt3x(path)
    assert "\n" not in str(e.value) and "ACTIVITY3" in str(e.value)
    with pytest.raises(MissingExtraError, match=r"eits\[gt3x\]"):
        read_gt3x(real_file("actigraph_ism_enabled.gt3x"), backend="pygt3x")


def test_the_file_is_only_read(tmp_path):
    path = write_gt3x(tmp_path / "r.gt3x", b"".join(log_of(counts_of(2))))
    before, stat = path.read_bytes(), path.stat()
    path.chmod(0o444)
    quiet(path)
    assert path.read_bytes() == before and path.stat().st_mtime_ns == stat.st_mtime_ns


def test_a_zip_bomb_or_an_oversized_member_is_refused_unread(tmp_path, monkeypatch):
    """Fifth hostile pass: a 4 MB .gt3x whose log.bin inflates to 4 GiB took 8.6 GB."""
    import resource

    bomb = tmp_path / "bomb.gt3x"
    with zipfile.ZipFile(bomb, "w", zipfile.ZIP_DEFLATED, compresslevel=9) as z:
        z.writestr("info.txt", INFO)
        with z.open("log.bin", "w", force_zip64=True) as f:
            for _ in range(8):
                f.write(bytes(1 << 24))  # 128 MiB of zeros: ~1000x compressed
    before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    with pytest.raises(RecordingFormatError, match="compressed size.*refused unread"):
        quiet(bomb)
    assert resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - before < 64 * 1024  # KiB
    from eits.io import gt3x

    small = write_gt3x(tmp_path / "s.gt3x", b"".join(log_of(counts_of(3))))
    monkeypatch.setattr(gt3x, "MAX_MEMBER_BYTES", 100)
    with pytest.raises(RecordingFormatError, match="log.bin in the archive is"):
        quiet(small)


def test_a_corrupt_deflate_stream_is_one_line(tmp_path):
    """Fifth hostile pass: one flipped byte inside log.bin's data raised zlib.error."""
    good = write_gt3x(tmp_path / "g.gt3x", b"".join(log_of(counts_of(20))))
    data = bytearray(good.read_bytes())
    with zipfile.ZipFile(good) as z:
        info = z.getinfo("log.bin")
    at = info.header_offset + 30 + len(info.filename) + len(info.extra) + 40
    data[at] ^= 0xFF
    bad = tmp_path / "bad.gt3x"
    bad.write_bytes(bytes(data))
    with pytest.raises(RecordingFormatError, match="not a readable .gt3x"):
        quiet(bad)
