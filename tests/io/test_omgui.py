"""The OmGui raw CSV reader on the two real exports, with and without a header row."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import real_file

from eits.io import RecordingFormatError, read_cwa, read_omgui_csv, read_recording

HEADER = {4: "Time,Accel-X (g),Accel-Y (g),Accel-Z (g)\n",
          7: "Time,Accel-X (g),Accel-Y (g),Accel-Z (g),Gyro-X (d/s),Gyro-Y (d/s),Gyro-Z (d/s)\n"}


def with_header(tmp_path, name: str, columns: int):
    out = tmp_path / f"header_{name}"
    out.write_text(HEADER[columns] + real_file(name).read_text())
    return out


def test_ax6_export_matches_the_cwa_file_with_and_without_header(tmp_path):
    cwa = read_cwa(real_file("ax6_testfile.cwa"), correct_ax6_swap=False)  # stored order
    for path in (real_file("ax6_testfile.csv"), with_header(tmp_path, "ax6_testfile.csv", 7)):
        csv = read_recording(path)
        assert csv.n_samples == cwa.n_samples == 11320
        # SOURCES.md: the export matches cwa-convert to 1e-6 and 0.1 ms
        np.testing.assert_allclose(csv.acc_g, cwa.acc_g, atol=1e-6)
        np.testing.assert_allclose(csv.gyr_dps, cwa.gyr_dps, atol=2e-5)
        assert np.abs(csv.t_s - cwa.t_s).max() < 1.0 / 100  # cwa-convert's times, < 1 sample
        assert csv.device.hardware == "AX6" and csv.device.fs_nominal_hz == 100.0


def test_ax3_export_has_no_gyroscope_and_one_missing_row(tmp_path):
    cwa = read_cwa(real_file("ax3_testfile.cwa"))
    plain = read_omgui_csv(real_file("ax3_testfile.csv"))
    headed = read_recording(with_header(tmp_path, "ax3_testfile.csv", 4))
    for csv in (plain, headed):
        assert csv.gyr_dps is None and csv.device.gyr_range_dps is None
        assert csv.n_samples == 17399  # SOURCES.md: sample 22 (t = 1551178506.22) is missing
        keep = np.r_[0:22, 23:cwa.n_samples]
        np.testing.assert_allclose(csv.acc_g, cwa.acc_g[keep], atol=1e-6)
    np.testing.assert_array_equal(plain.acc_g, headed.acc_g)
    np.testing.assert_array_equal(plain.t_s, headed.t_s)


def test_qc_has_the_keys_of_read_cwa_and_no_temperature():
    csv = read_omgui_csv(real_file("ax3_testfile.csv"))
    assert set(read_cwa(real_file("ax3_testfile.cwa")).qc) <= set(csv.qc)
    assert np.isnan(csv.blocks["temp_c"]).all()
    assert csv.qc["n_blocks_read"] == len(csv.blocks) == len(csv.segments)
    assert csv.source == str(real_file("ax3_testfile.csv"))


def test_a_broken_row_is_a_one_line_error(tmp_path):
    lines = real_file("ax3_testfile.csv").read_text().splitlines()
    lines[5] = lines[5].replace(",", ",x", 1)
    bad = tmp_path / "bad.csv"
    bad.write_text("\n".join(lines) + "\n")
    with pytest.raises(RecordingFormatError, match="row 6 is not numeric") as e:
        read_omgui_csv(bad)
    assert "\n" not in str(e.value) and str(bad) in str(e.value)
    lines = real_file("ax3_testfile.csv").read_text().splitlines()
    lines[3] = lines[3] + ",1.0"
    bad.write_text("\n".join(lines) + "\n")
    with pytest.raises(RecordingFormatError) as e:
        read_omgui_csv(bad)
    assert "\n" not in str(e.value)
