"""The GENEActiv .bin reader against scikit-digital-health's reading of the same file."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from conftest import real_file

from eits.io import RecordingFormatError, RecordingWarning, read_geneactiv


def quiet(path):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RecordingWarning)
        return read_geneactiv(path)


@pytest.fixture(scope="module")
def ref():
    return np.load(real_file("gnactv_sample.skdh-reference.npz"))


def test_matches_skdh_reference(ref):
    """3 pages of 300 samples at 50 Hz. skdh keeps 4 decimals of g (so <= 5e-5 g apart)
    and floors the light to whole lux per sample (so the page means are < 1 lux apart);
    times and temperatures are the same numbers."""
    rec = quiet(real_file("gnactv_sample.bin"))
    assert rec.n_samples == len(ref["time"]) == 900
    assert np.abs(rec.acc_g - ref["accel"]).max() <= 5e-5 + 1e-6
    np.testing.assert_allclose(rec.t_s, ref["time"], rtol=0, atol=1e-6)
    temp = np.repeat(rec.blocks["temp_c"].to_numpy(np.float64), 300)
    np.testing.assert_allclose(temp, ref["temperature"], atol=1e-5)
    light = ref["light"].reshape(3, 300).mean(axis=1)
    assert (0 <= rec.blocks["light"] - light).all() and (rec.blocks["light"] - light < 1).all()
    assert rec.blocks["temp_c"].tolist() == pytest.approx([28.2, 28.1, 29.1])
    assert rec.qc["temp_range_c"] == pytest.approx((28.1, 29.1))


def test_header_fields_and_accelerometer_only():
    rec = quiet(real_file("gnactv_sample.bin"))
    d = rec.device
    assert d.device_id == 51386 and d.annotations["serial"] == "051386"  # numeric serial
    assert (d.fs_nominal_hz, d.acc_range_g, d.gyr_range_dps) == (50.0, 8.0, None)
    assert rec.gyr_dps is None and d.hardware == "GENEActiv 1.1"
    assert rec.blocks["sequence_id"].tolist() == [0, 1, 2]
    assert rec.blocks["battery_v"].tolist() == pytest.approx([4.1642] * 3)


def test_page_times_make_the_gap():
    """Page 1 starts 6.5 s after page 0 (300 samples = 6 s): a 0.5 s gap, as skdh's
    times show; page 2 follows page 1 exactly."""
    with pytest.warns(RecordingWarning, match="1 gap"):
        rec = read_geneactiv(real_file("gnactv_sample.bin"))
    assert len(rec.segments) == 2
    np.testing.assert_allclose(rec.qc["gaps"]["duration_s"], [0.5], atol=1e-6)
    assert rec.segments["stop"].tolist() == [300, 900]


def pages(data: bytes) -> list[int]:
    out, i = [], data.find(b"Recorded Data")
    while i >= 0:
        out.append(i)
        i = data.find(b"Recorded Data", i + 1)
    return out


def test_truncated_last_page_keeps_the_others(tmp_path):
    data = real_file("gnactv_sample.bin").read_bytes()
    cut = tmp_path / "cut.bin"
    cut.write_bytes(data[:pages(data)[2] + 500])
    with pytest.warns(RecordingWarning, match="last page .* incomplete"):
        rec = read_geneactiv(cut)
    assert rec.n_samples == 600 and rec.qc["truncated_bytes"] == 500
    np.testing.assert_array_equal(rec.acc_g, quiet(real_file("gnactv_sample.bin")).acc_g[:600])


def test_corrupt_page_is_skipped_and_reported(tmp_path):
    data = bytearray(real_file("gnactv_sample.bin").read_bytes())
    hex_at = data.index(b"Measurement Frequency:50.0", pages(bytes(data))[1]) + 30
    data[hex_at + 100] = ord("Z")  # not a hexadecimal digit
    bad = tmp_path / "bad.bin"
    bad.write_bytes(bytes(data))
    with pytest.warns(RecordingWarning, match="skipped 1 unreadable page"):
        rec = read_geneactiv(bad)
    assert rec.n_samples == 600 and rec.qc["n_blocks_skipped"] == 1
    assert rec.qc["skipped_blocks"]["file_block"].tolist() == [1]
    assert rec.blocks["sequence_id"].tolist() == [0, 2]


@pytest.mark.parametrize("what", ["header_only", "not_geneactiv", "no_calibration"])
def test_unreadable_files_are_one_line_errors(tmp_path, what):
    data = real_file("gnactv_sample.bin").read_bytes()
    path = tmp_path / "x.bin"
    if what == "header_only":
        path.write_bytes(data[:pages(data)[0]])
    elif what == "not_geneactiv":
        path.write_bytes(b"Some other device\n" + data)
    else:
        path.write_bytes(data.replace(b"x gain:25522", b"x gain:"))
    with pytest.raises(RecordingFormatError) as e:
        read_geneactiv(path)
    assert str(e.value).startswith(str(path)) and "\n" not in str(e.value)
