"""Calibration file safety: every number range-checked, every key known, errors that name
the file, the key, the value, the limit and the fix; nothing out of limits is written."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from eits.calibration import (
    LIMITS,
    CalibrationError,
    SensorCalibration,
    check_values,
    load_calibration,
)

GOOD = """device_id = 42
[gyroscope]
bias_dps = [0.3, -0.2, 0.1]
gain = [1.02, 0.98, 1.01]
[accelerometer]
offset_g = [0.02, -0.03, 0.01]
gain = [1.01, 0.99, 1.0]
"""


def write(tmp_path, text: str):
    (tmp_path / "42.toml").write_text(text)


def rot_z(deg: float) -> np.ndarray:
    c, s = np.cos(np.radians(deg)), np.sin(np.radians(deg))
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])


def test_good_file_loads(tmp_path):
    write(tmp_path, GOOD)
    cal = load_calibration(42, tmp_path)
    assert cal.gyr_gain == (1.02, 0.98, 1.01) and cal.acc_offset_g == (0.02, -0.03, 0.01)


@pytest.mark.parametrize(("old", "new", "pattern"), [
    # the units slip of the safety issue: 20 g instead of 0.02 g
    ("offset_g = [0.02,", "offset_g = [20.0,",
     r"42\.toml: \[accelerometer\]\.offset_g = \[20\.0, -0\.03, 0\.01\]: x = 20 is outside the "
     r"physical limits -0\.5 to 0\.5 g .*units slip.*make calibration SENSOR=42"),
    ("offset_g = [0.02, -0.03, 0.01]", "offset_g = [0.02, -0.03, -0.6]",
     r"\[accelerometer\]\.offset_g .*z = -0\.6 is outside .*-0\.5 to 0\.5 g"),
    ("gain = [1.01, 0.99, 1.0]", "gain = [1.01, 0.99, 1.25]",
     r"\[accelerometer\]\.gain .*z = 1\.25 is outside the physical limits 0\.8 to 1\.2"),
    ("gain = [1.02, 0.98, 1.01]", "gain = [1.02, 0.7, 1.01]",
     r"\[gyroscope\]\.gain .*y = 0\.7 is outside the physical limits 0\.8 to 1\.2.*SENSOR=42"),
    ("bias_dps = [0.3,", "bias_dps = [57.3,",
     r"\[gyroscope\]\.bias_dps .*x = 57\.3 is outside the physical limits -50 to 50 deg/s"),
    ("bias_dps = [0.3,", "bias_dps = [nan,", r"\[gyroscope\]\.bias_dps .*x = nan is outside"),
    ("gain = [1.02, 0.98, 1.01]", "gain = [1.02, inf, 1.01]", r"\[gyroscope\]\.gain .*y = inf"),
    ("gain = [1.02,", "gian = [1.0, 1.0, 1.0]\ngain = [1.02,",
     r"unknown key\(s\) \['gian'\] in \[gyroscope\].*SENSOR=42"),
    ("[accelerometer]\n", "[accelerometer]\noffset_mg = [1, 2, 3]\n",
     r"unknown key\(s\) \['offset_mg'\] in \[accelerometer\]"),
    ("device_id = 42\n", "device_id = 42\n[source]\nfle = 'x.cwa'\n",
     r"unknown key\(s\) \['fle'\] in \[source\]"),
    ("device_id = 42\n", "device_id = 42\n[residuals]\nacc_norm_rms_mg_after = nan\n",
     r"\[residuals\.acc_norm_rms_mg_after\] holds nan; every number must be finite"),
    ("device_id = 42\n", "device_id = 42\n[residuals]\nwhatever = 1\n",
     r"unknown key\(s\) \['whatever'\] in \[residuals\]"),
    ("[gyroscope]\n", "[gyroscope]\nbias_spread_dps = [0.01, -0.02, 0.0]\n",
     r"bias_spread_dps .*y = -0\.02 is outside .*a spread is >= 0"),
    ("[gyroscope]\n", "[gyroscope]\ncorrection = 'gyr_dps = (gyr_raw_dps - bias_dps) * gain'\n",
     r"\[gyroscope\]\.correction = .* is not what eits applies"),
    ("device_id = 42", "device_id = 4.2", r"device_id = 4\.2 must be a non-negative integer"),
    ("device_id = 42", "device_id = 43", r"42\.toml: device_id = 43 is another sensor's"),
])
def test_bad_value_is_refused_with_file_key_value_limit_and_fix(tmp_path, old, new, pattern):
    assert old in GOOD
    write(tmp_path, GOOD.replace(old, new, 1))
    with pytest.raises(CalibrationError, match=pattern) as info:
        load_calibration(42, tmp_path)
    assert str(tmp_path / "42.toml") in str(info.value)
    assert isinstance(info.value, ValueError)


def matrix_text(g: np.ndarray, gain=None) -> str:
    gain = np.diag(g) if gain is None else gain
    rows = ", ".join("[" + ", ".join(repr(float(v)) for v in r) + "]" for r in g)
    return (f"device_id = 42\n[gyroscope]\ngain = [{', '.join(repr(float(v)) for v in gain)}]\n"
            f"matrix = [{rows}]\n")


def test_matrix_must_be_close_to_a_rotation_scaled_identity(tmp_path):
    ok = 1.02 * rot_z(1.5) + np.array([[0, 0.004, 0], [0, 0, 0], [0.003, 0, 0]])
    write(tmp_path, matrix_text(ok))
    np.testing.assert_allclose(load_calibration(42, tmp_path).gyr_matrix, ok)
    write(tmp_path, matrix_text(1.02 * rot_z(8.0)))
    with pytest.raises(CalibrationError, match=r"\[gyroscope\]\.matrix = .* not close to a "
                       r"rotation-scaled identity: its rotation part turns by 8\.0 deg \(limit "
                       r"5 deg\).*SENSOR=42"):
        load_calibration(42, tmp_path)
    write(tmp_path, matrix_text(np.diag([1.0, 1.0, -1.0]), gain=[1.0, 1.0, 1.0]))
    with pytest.raises(CalibrationError, match=r"and reflects"):
        load_calibration(42, tmp_path)
    # diagonal within limits, but a cross-axis coupling that scales one direction by 1.3
    write(tmp_path, matrix_text(np.array([[1.1, 0.2, 0], [0.2, 1.1, 0], [0, 0, 1.0]])))
    with pytest.raises(CalibrationError, match=r"principal gains \[1\.3, 1\.0, 0\.9\] are "
                       r"outside the physical limits 0\.8 to 1\.2"):
        load_calibration(42, tmp_path)
    write(tmp_path, matrix_text(np.eye(3), gain=[1.0, 1.05, 1.0]))
    with pytest.raises(CalibrationError, match=r"\[gyroscope\]\.gain = .* differs from the "
                       r"matrix diagonal .*apply uses the matrix"):
        load_calibration(42, tmp_path)
    write(tmp_path, "device_id = 42\n[gyroscope]\nmatrix = [[1, 0], [0, 1]]\n")
    with pytest.raises(CalibrationError, match=r"\[gyroscope\]\.matrix = .* must be 3 x 3"):
        load_calibration(42, tmp_path)


def test_save_refuses_values_out_of_limits_and_writes_nothing(tmp_path):
    cal = SensorCalibration.known(42, acc_offset_g=(9.81, 0.0, 0.0))
    with pytest.raises(CalibrationError, match=r"offset_g .*x = 9\.81 is outside"):
        cal.save(tmp_path)
    assert list(tmp_path.iterdir()) == []
    good = SensorCalibration.known(42, acc_offset_g=(0.01, 0.0, 0.0))
    path = good.save(tmp_path)
    from eits import fsutil

    names = sorted(p.name for p in tmp_path.iterdir())  # no temporary file left
    assert names == sorted(["42.toml", fsutil.MANIFEST, ".eits-manifest.lock"])
    assert fsutil.is_owned(path, group="calibration")  # recorded: a later save may replace
    assert load_calibration(42, tmp_path).acc_offset_g == (0.01, 0.0, 0.0)
    assert path == tmp_path / "42.toml"


def test_limits_are_the_documented_ones():
    assert (LIMITS.acc_offset_max_g, LIMITS.gain_min, LIMITS.gain_max,
            LIMITS.gyr_bias_max_dps) == (0.5, 0.8, 1.2, 50.0)
    readme = (Path(__file__).parents[2] / "data" / "sensors" / "README.md").read_text()
    for text in ("0.5 g", "0.8", "1.2", "50 deg/s", f"{LIMITS.matrix_rotation_max_deg:g} deg"):
        assert text in readme
    with pytest.raises(CalibrationError, match="where.toml"):
        check_values(SensorCalibration(7, gyr_gain=(1.0, 1.0, 2.0)), "where.toml")
