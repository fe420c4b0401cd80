"""The reader on mutated real files whose blocks keep valid checksums.

Each test copies a real recording, changes fields of some blocks (or of the header), rewrites
the block checksums so the blocks are "valid", and reads the result.
"""

from __future__ import annotations

import hashlib
import warnings

import numpy as np
import pytest
from conftest import real_file
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from eits.io import CwaFormatError, CwaWarning, ReadParams, content_hash, read_cwa
from eits.io._consistency import REASON_DUPLICATE, REASON_RATE, REASON_TIME
from eits.io.cwa import block_checksum
from eits.io.cwa_write import pack_timestamps

DAY_S = 86400


# ----------------------------------------------------------------- helpers
class Cwa:
    """A real file's bytes as a header and a (n, 512) block array, for mutation."""

    def __init__(self, name: str):
        data = real_file(name).read_bytes()
        self.header = bytearray(data[:1024])
        self.blocks = np.frombuffer(data[1024:], dtype=np.uint8).reshape(-1, 512).copy()

    def field(self, off: int, dtype: str) -> np.ndarray:
        """A little-endian field of every block, as a writable view."""
        size = np.dtype(dtype).itemsize
        return self.blocks[:, off : off + size].view(dtype).reshape(-1)

    @property
    def seq(self):
        return self.field(10, "<u4")

    @property
    def timestamp(self):
        return self.field(14, "<u4")

    def unix_s(self) -> np.ndarray:
        from eits.io.cwa import unpack_timestamps

        return unpack_timestamps(self.timestamp)[0]

    def set_time(self, which, seconds) -> None:
        self.timestamp[which] = pack_timestamps(np.asarray(seconds))

    def write(self, path, blocks=None) -> str:
        b = self.blocks if blocks is None else blocks
        b = b.copy()
        b[:, 510:512] = block_checksum(b).view(np.uint8).reshape(-1, 2)  # every block valid
        path.write_bytes(bytes(self.header) + b.tobytes())
        return path


def quiet(path, **kw):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", CwaWarning)
        return read_cwa(path, **kw)


def packed(year, month, day, hour=12, minute=0, second=0) -> int:
    return ((year - 2000) << 26) | (month << 22) | (day << 17) | (hour << 12) | (minute << 6) \
        | second


def assert_time_sane(rec):
    """Times strictly increase in every segment and segments follow each other."""
    assert (np.diff(rec.t_s) > 0).all()
    seg = rec.segments
    assert (seg["t_start_s"].to_numpy()[1:] > seg["t_end_s"].to_numpy()[:-1]).all()
    assert rec.duration_s >= 0


def samples_without(orig, blocks_removed, per_block):
    keep = np.setdiff1d(np.arange(orig.n_samples // per_block), blocks_removed)
    return (keep[:, None] * per_block + np.arange(per_block)).ravel()


# ----------------------------------------------------------------- 1. corrupt timestamps
@pytest.mark.parametrize("shift_s", [10 * 365 * DAY_S, 3 * 3600, -2 * DAY_S, 45.0, -1.0])
@pytest.mark.parametrize("where", [[100], [100, 101, 102], [0], [258]])
def test_far_timestamp_is_a_corrupt_block(tmp_path, shift_s, where):
    cwa = Cwa("ax6_sample.cwa")
    cwa.set_time(where, cwa.unix_s()[where] + shift_s)
    rec = quiet(cwa.write(tmp_path / "t.cwa"))
    orig = quiet(real_file("ax6_sample.cwa"))
    sk = rec.qc["skipped_blocks"]
    assert sk["file_block"].tolist() == where
    assert set(sk["reason"]) == {REASON_TIME}
    assert rec.qc["n_blocks_bad_time"] == len(where)
    assert sk["detail"].str.contains("from the time its sequence id predicts").all()
    idx = samples_without(orig, where, 40)
    np.testing.assert_array_equal(rec.acc_g, orig.acc_g[idx])
    np.testing.assert_allclose(rec.t_s, orig.t_s[idx], atol=0.02)
    assert rec.duration_s <= orig.duration_s + 1e-6
    assert_time_sane(rec)


def test_genuine_gap_stays_a_gap(tmp_path):
    """The clock steps forward once, consistently before and after: a gap, not corruption."""
    cwa = Cwa("ax6_sample.cwa")
    cwa.set_time(slice(150, None), cwa.unix_s()[150:] + 600)
    with pytest.warns(CwaWarning, match="1 gap"):
        rec = read_cwa(cwa.write(tmp_path / "gap.cwa"))
    orig = quiet(real_file("ax6_sample.cwa"))
    assert rec.qc["n_blocks_skipped"] == 0 and rec.n_samples == orig.n_samples
    gaps = rec.qc["gaps"]
    assert gaps["reason"].tolist() == ["time jump"] and gaps["after_sample"].iloc[0] == 6000
    assert gaps["duration_s"].iloc[0] == pytest.approx(600, abs=0.5)
    np.testing.assert_allclose(rec.t_s[6000:] - 600, orig.t_s[6000:], atol=0.02)
    assert_time_sane(rec)


def test_short_stretch_between_two_forward_gaps_is_kept(tmp_path):
    """Three blocks between two genuine forward steps of the clock are data, not corruption."""
    cwa = Cwa("ax6_sample.cwa")
    t = cwa.unix_s()
    cwa.set_time(slice(100, 103), t[100:103] + 30)
    cwa.set_time(slice(103, None), t[103:] + 60)
    rec = quiet(cwa.write(tmp_path / "two.cwa"))
    assert rec.qc["n_blocks_skipped"] == 0 and rec.n_samples == 10360
    gaps = rec.qc["gaps"]
    assert gaps["after_sample"].tolist() == [4000, 4120]
    np.testing.assert_allclose(gaps["duration_s"], [30, 30], atol=0.5)
    assert_time_sane(rec)


def test_gap_on_a_real_corrupt_file_is_kept():
    """The GGIRread file's checksum-failed blocks 13-14 still make one gap (no time check)."""
    rec = quiet(real_file("ax3_testfile_corrupt_blocks_0_13_14_142_143_144.cwa"))
    assert rec.qc["n_blocks_bad_time"] == 0 and len(rec.qc["gaps"]) == 1


@pytest.mark.parametrize("name", ["ax6_testfile.cwa", "ax6_sample.cwa", "ax3_testfile.cwa",
                                  "ax3_sample.cwa", "example-610-steps.cwa"])
def test_real_files_have_no_integrity_findings(name):
    with warnings.catch_warnings():
        warnings.simplefilter("error", CwaWarning)
        try:
            rec = read_cwa(real_file(name))
        except CwaWarning as w:  # only the known, expected warnings
            assert "clipped" in str(w), str(w)
            rec = quiet(real_file(name))
    qc = rec.qc
    assert qc["n_blocks_skipped"] == 0 and qc["header_conflicts"] == []
    assert qc["n_blocks_duplicate"] == qc["n_blocks_out_of_order"] == 0
    assert qc["n_blocks_session_mismatch"] == 0 and qc["data_start_bytes"] == 1024
    assert len(qc["block_order"]) == 0 and len(rec.segments) == 1


# ----------------------------------------------------------------- 4. calendar and session
@pytest.mark.parametrize("stamp, text", [
    (packed(2019, 2, 31), "31 February"), (packed(2019, 13, 1), "month 13"),
    (packed(2019, 10, 29, hour=25), "hour 25"), (packed(2019, 2, 29), "29 Feb, common year"),
    (packed(2019, 10, 29, minute=61), "minute 61"),
])
def test_invalid_calendar_date_is_a_corrupt_block(tmp_path, stamp, text):
    cwa = Cwa("ax6_sample.cwa")
    cwa.timestamp[77] = stamp
    rec = quiet(cwa.write(tmp_path / "cal.cwa"))
    sk = rec.qc["skipped_blocks"]
    assert sk["file_block"].tolist() == [77], text
    assert sk["reason"].tolist() == ["invalid timestamp"]
    assert f"0x{stamp:08X}" in sk["detail"].iloc[0]
    assert rec.n_samples == 10360 - 40


def test_leap_day_is_a_valid_date(tmp_path):
    cwa = Cwa("ax6_sample.cwa")
    t = cwa.unix_s()
    leap = np.datetime64("2020-02-29T10:00:00").astype("datetime64[s]").astype(np.int64)
    cwa.set_time(slice(None), t - t[0] + leap)
    rec = quiet(cwa.write(tmp_path / "leap.cwa"))
    assert rec.qc["n_blocks_skipped"] == 0
    assert str(np.datetime64(int(rec.t_s[0]), "s")).startswith("2020-02-29")


def test_other_session_id_is_reported_and_kept(tmp_path):
    cwa = Cwa("ax6_testfile.cwa")
    cwa.field(6, "<u4")[[30, 31]] = 4242
    with pytest.warns(CwaWarning, match="2 of 283 data blocks carry session id 4242"):
        rec = read_cwa(cwa.write(tmp_path / "s.cwa"))
    assert rec.qc["n_blocks_session_mismatch"] == 2
    assert {"field": "sessionId", "header": 993, "blocks": "4242",
            "used": "blocks kept"} in rec.qc["header_conflicts"]
    assert rec.n_samples == 11320


# ----------------------------------------------------------------- 2. duplicates and order
def test_duplicated_block_is_dropped(tmp_path):
    cwa = Cwa("ax6_sample.cwa")
    b = np.insert(cwa.blocks, 51, cwa.blocks[50], axis=0)  # block 50 written twice
    with pytest.warns(CwaWarning, match="duplicate"):
        rec = read_cwa(cwa.write(tmp_path / "dup.cwa", b))
    orig = quiet(real_file("ax6_sample.cwa"))
    qc = rec.qc
    assert qc["n_blocks_duplicate"] == 1
    row = qc["block_order"].iloc[0]
    assert (row.file_block, row.action, row.sequence_id) == (51, "dropped", 50)
    assert "identical copy of file block 50" in row.reason
    assert qc["skipped_blocks"]["reason"].tolist() == [REASON_DUPLICATE]
    np.testing.assert_array_equal(rec.acc_g, orig.acc_g)
    np.testing.assert_array_equal(rec.t_s, orig.t_s)


@pytest.mark.parametrize("name, per_block", [("ax6_sample.cwa", 40), ("ax3_testfile.cwa", 120)])
def test_swapped_blocks_are_reordered(tmp_path, name, per_block):
    cwa = Cwa(name)
    b = cwa.blocks.copy()
    b[[60, 61]] = b[[61, 60]]
    rec = quiet(cwa.write(tmp_path / "swap.cwa", b))
    orig = quiet(real_file(name))
    qc = rec.qc
    assert qc["n_blocks_out_of_order"] == 1 and qc["n_blocks_skipped"] == 0
    row = qc["block_order"].iloc[0]
    assert (row.file_block, row.action, row.sequence_id) == (61, "reordered", 60)
    assert "after sequence id 61" in row.reason
    np.testing.assert_array_equal(rec.acc_g, orig.acc_g)
    np.testing.assert_allclose(rec.t_s, orig.t_s, atol=1e-9)
    assert len(rec.segments) == 1
    assert rec.blocks["sequence_id"].is_monotonic_increasing


def test_block_moved_far_is_put_back(tmp_path):
    cwa = Cwa("ax6_testfile.cwa")
    b = np.concatenate([np.delete(cwa.blocks, 20, axis=0), cwa.blocks[20:21]])  # to the end
    rec = quiet(cwa.write(tmp_path / "moved.cwa", b))
    orig = quiet(real_file("ax6_testfile.cwa"))
    assert rec.qc["n_blocks_out_of_order"] == 1
    assert rec.qc["block_order"]["file_block"].tolist() == [282]
    np.testing.assert_array_equal(rec.acc_g, orig.acc_g)  # the swap correction follows it
    np.testing.assert_allclose(rec.t_s, orig.t_s, atol=1e-9)


def test_out_of_order_block_with_a_wrong_time_is_skipped(tmp_path):
    cwa = Cwa("ax6_sample.cwa")
    cwa.seq[120] = 30  # claims to be block 30, but its time is that of block 120
    rec = quiet(cwa.write(tmp_path / "ooo.cwa"))
    sk = rec.qc["skipped_blocks"]
    assert sk["file_block"].tolist() == [120] and sk["reason"].tolist() == [REASON_TIME]
    assert rec.n_samples == 10360 - 40
    assert_time_sane(rec)


@pytest.mark.parametrize("shift_s", [-365 * DAY_S, -600.0, 20 * 365 * DAY_S])
def test_short_run_far_in_time_is_dropped(tmp_path, shift_s):
    """A lone block claiming sequence id 5 before a run starting at 0, far in time."""
    cwa = Cwa("ax6_sample.cwa")
    lone = cwa.blocks[5:6].copy()
    cwa.blocks = np.concatenate([lone, cwa.blocks])
    cwa.set_time([0], cwa.unix_s()[0] + shift_s)
    rec = quiet(cwa.write(tmp_path / "lone.cwa"))
    sk = rec.qc["skipped_blocks"]
    assert sk["file_block"].tolist() == [0] and sk["reason"].tolist() == [REASON_TIME]
    assert rec.n_samples == 10360 and len(rec.segments) == 1
    assert_time_sane(rec)


def test_restart_with_the_clock_set_back_never_runs_backwards(tmp_path):
    cwa = Cwa("ax6_sample.cwa")
    seq, t = cwa.seq, cwa.unix_s()
    seq[150:] = np.arange(cwa.blocks.shape[0] - 150)  # logging restarted ...
    cwa.set_time(slice(150, None), t[150:] - 20)  # ... with the clock 20 s behind
    with pytest.warns(CwaWarning, match="time overlaps other data"):
        rec = read_cwa(cwa.write(tmp_path / "back.cwa"), correct_ax6_swap=False)
    assert_time_sane(rec)
    sk = rec.qc["skipped_blocks"]
    assert set(sk["reason"]) == {"time overlaps other data"}
    # 20 s of blocks overlap the first run (about 50 blocks at 98.4 Hz, 40 samples each)
    assert 45 <= len(sk) <= 55 and sk["file_block"].min() == 150


def test_restart_into_the_past_reorders_segments(tmp_path):
    """A second run recorded (by its clock) a day before the first: nothing is dropped."""
    cwa = Cwa("ax6_sample.cwa")
    seq, t = cwa.seq, cwa.unix_s()
    seq[150:] = np.arange(cwa.blocks.shape[0] - 150)
    cwa.set_time(slice(150, None), t[150:] - DAY_S)
    rec = quiet(cwa.write(tmp_path / "past.cwa"), correct_ax6_swap=False)
    assert_time_sane(rec)
    assert rec.n_samples == 10360 and rec.qc["n_blocks_skipped"] == 0
    assert rec.blocks["file_block"].iloc[0] == 150  # the earlier run comes first


# ----------------------------------------------------------------- 3. header against blocks
def test_packet_length_ffff_loses_nothing(tmp_path):
    cwa = Cwa("ax6_testfile.cwa")
    cwa.header[2:4] = b"\xff\xff"
    with pytest.warns(CwaWarning, match="packetLength 0xFFFF would put the data at byte 66048"):
        rec = read_cwa(cwa.write(tmp_path / "pl.cwa"))
    assert rec.n_samples == 11320 and rec.qc["data_start_bytes"] == 1024
    assert rec.qc["header_conflicts"][0]["field"] == "packetLength"
    np.testing.assert_array_equal(rec.acc_g, quiet(real_file("ax6_testfile.cwa")).acc_g)


def test_ax3_hardware_type_on_ax6_blocks(tmp_path):
    cwa = Cwa("ax6_testfile.cwa")
    cwa.header[4] = 0x00  # AX3
    with pytest.warns(CwaWarning, match="hardwareType 0x00 means AX3"):
        rec = read_cwa(cwa.write(tmp_path / "hw.cwa"))
    orig = quiet(real_file("ax6_testfile.cwa"))
    assert rec.device.hardware == "AX6" and rec.device.hardware_type == 0x64
    assert rec.qc["ax6_swap_corrected_samples"] == 1024  # the firmware swap is undone
    np.testing.assert_array_equal(rec.acc_g, orig.acc_g)
    assert [c["field"] for c in rec.qc["header_conflicts"]] == ["hardwareType"]


def test_header_rate_and_gyro_range_follow_the_blocks(tmp_path):
    cwa = Cwa("ax6_testfile.cwa")
    cwa.header[36] = 0x08  # 25 Hz +-16 g (blocks: 0x0A, 100 Hz)
    cwa.header[35] = 0x00  # gyroscope off (blocks: gyro code 5, +-250 dps)
    with pytest.warns(CwaWarning, match="samplingRate 0x08"):
        rec = read_cwa(cwa.write(tmp_path / "rate.cwa"))
    assert rec.device.fs_nominal_hz == 100.0 and rec.device.gyr_range_dps == 250.0
    assert {c["field"] for c in rec.qc["header_conflicts"]} == {"samplingRate", "sensorConfig"}


def test_one_block_with_another_rate_code_is_skipped(tmp_path):
    cwa = Cwa("ax6_sample.cwa")
    cwa.blocks[5, 24] = 0x0F  # 3200 Hz, early in the file where its time alone looks fine
    rec = quiet(cwa.write(tmp_path / "rc.cwa"))
    sk = rec.qc["skipped_blocks"]
    assert sk["file_block"].tolist() == [5] and sk["reason"].tolist() == [REASON_RATE]
    assert_time_sane(rec)


# ----------------------------------------------------------------- 5. fuzz: valid blocks
FIELDS = {"timestamp": (14, "<u4"), "sequence": (10, "<u4"), "count": (28, "<u2"),
          "rate": (24, "u1"), "session": (6, "<u4"), "offset": (26, "<i2")}

field_mutation = st.one_of(
    st.tuples(st.sampled_from(sorted(FIELDS)), st.integers(0, 10_000), st.integers(0, 2**32 - 1)),
    # the timestamp of a block moved by up to three days, as a valid date
    st.tuples(st.just("shift"), st.integers(0, 10_000), st.integers(-3 * DAY_S, 3 * DAY_S)),
)


block_op = st.tuples(st.sampled_from(["duplicate", "swap", "move"]), st.integers(0, 10_000),
                    st.integers(0, 10_000))


@settings(max_examples=80, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(name=st.sampled_from(["ax6_sample.cwa", "ax3_testfile.cwa"]),
       muts=st.lists(field_mutation, min_size=1, max_size=6),
       ops=st.lists(block_op, max_size=3))
def test_valid_blocks_with_mutated_fields(name, muts, ops, tmp_path_factory):
    """Raise CwaFormatError, or return sane times and a plausible duration."""
    cwa = Cwa(name)
    for op, i, j in ops:  # whole blocks written twice, swapped or moved
        b, nb = cwa.blocks, cwa.blocks.shape[0]
        i, j = i % nb, j % nb
        if op == "duplicate":
            cwa.blocks = np.insert(b, j, b[i], axis=0)
        elif op == "swap":
            b[[i, j]] = b[[j, i]]
        else:
            cwa.blocks = np.insert(np.delete(b, i, axis=0), j % (nb - 1), b[i], axis=0)
    nb = cwa.blocks.shape[0]
    t = cwa.unix_s()
    for fname, k, value in muts:
        k %= nb
        if fname == "shift":
            cwa.set_time([k], t[k] + value)
            continue
        off, dtype = FIELDS[fname]
        f = cwa.field(off, dtype)
        info = np.iinfo(f.dtype)
        f[k] = value % (int(info.max) - int(info.min) + 1) + int(info.min)
    path = cwa.write(tmp_path_factory.mktemp("fz") / "f.cwa")
    try:
        rec = quiet(path)
    except CwaFormatError as exc:
        assert str(path) in str(exc)
        return
    orig = quiet(real_file(name))
    assert_time_sane(rec)
    assert np.isfinite(rec.t_s).all()
    n_copies = sum(op == "duplicate" for op, _, _ in ops)  # a changed copy is other data
    assert rec.n_samples == int(rec.blocks["sample_count"].sum())
    assert rec.n_samples <= orig.n_samples + 120 * n_copies
    assert len(np.unique(rec.blocks["file_block"])) == len(rec.blocks)
    # a kept block is at most as far as a shifted timestamp (3 days) or a changed
    # timestampOffset (32768 samples) can put a restart; never years
    assert rec.duration_s <= orig.duration_s + 3 * DAY_S + 32768 / 12.5
    assert rec.qc["n_blocks_read"] + rec.qc["n_blocks_skipped"] <= nb


# ----------------------------------------------------------------- content hash (cache key)
def test_content_hash_while_reading(tmp_path):
    path = real_file("ax6_testfile.cwa")
    expect = "sha256:" + hashlib.sha256(path.read_bytes()).hexdigest()
    assert content_hash(path) == expect
    rec = quiet(path, params=ReadParams(content_hash="sha256"))
    assert rec.qc["content_hash"] == expect
    assert quiet(path).qc["content_hash"] is None
    b2 = quiet(path, params=ReadParams(content_hash="blake2b")).qc["content_hash"]
    assert b2 == "blake2b:" + hashlib.blake2b(path.read_bytes()).hexdigest()
    with pytest.raises(ValueError):
        read_cwa(path, params=ReadParams(content_hash="no-such-hash"))
    with pytest.raises(TypeError):
        ReadParams(time_tolerance=2.0)  # a misspelt parameter name raises
