"""Cube calibration: estimation accuracy, division (not multiplication), files, errors."""

from __future__ import annotations

import json
import warnings

import numpy as np
import pytest

from eits.calibration import (
    CalibrationError,
    SensorCalibration,
    UncalibratedWarning,
    apply,
    estimate_from_cube,
    load_calibration,
    sphere_fit,
)
from eits.io import read_cwa
from eits.simulate import SensorErrors, simulate_cube, write_simulation


@pytest.fixture(scope="module")
def cube(tmp_path_factory):
    rng = np.random.default_rng(11)
    e = SensorErrors.random(rng, gyr_scale=(1.04, 0.96, 1.03), gyr_bias_dps=(0.8, -0.6, 0.3))
    sim = simulate_cube(e, seed=4)
    path = tmp_path_factory.mktemp("cube") / "cube.cwa"
    write_simulation(sim, path)
    return read_cwa(path), sim


def test_estimates_within_targets(cube):
    rec, sim = cube
    res = estimate_from_cube(rec)
    cal, e = res.calibration, sim.truth.errors
    assert list(res.rotations.axis) == ["z", "z", "y", "y", "x", "x"]
    np.testing.assert_allclose(cal.gyr_gain, e.gyr_scale, rtol=0.002)
    np.testing.assert_allclose(cal.gyr_bias_dps, sim.truth.bias_dps.mean(axis=0), atol=0.01)
    np.testing.assert_allclose(cal.acc_offset_g, e.acc_offset_g, atol=0.005)
    np.testing.assert_allclose(cal.acc_gain, e.acc_scale, rtol=0.005)
    assert cal.residuals["acc_norm_rms_mg_after"] < 1 < cal.residuals["acc_norm_rms_mg_before"]
    after = np.abs(cal.residuals["gyr_angle_error_deg_after"])
    before = np.abs(cal.residuals["gyr_angle_error_deg_before"])
    assert after.max() < 0.3 and before.max() > 2
    assert all(s >= 0 for s in cal.gyr_gain_spread + cal.gyr_bias_spread_dps)
    assert cal.device_id == rec.device.device_id and len(cal.source_sha256) == 64


def test_apply_divides_by_the_gain(cube):
    rec, sim = cube
    cal = estimate_from_cube(rec).calibration
    before = rec.gyr_dps.copy()
    out = apply(rec, cal)
    np.testing.assert_array_equal(rec.gyr_dps, before)  # raw untouched
    assert out.history[-1] == "calibrated"
    # integrated calibrated rate over the 360 deg turn gives 360; multiplying would not
    res = estimate_from_cube(rec)
    r = res.rotations.iloc[0]
    sl = (rec.t_s >= r.t_start_s) & (rec.t_s <= r.t_end_s)
    dt = np.diff(rec.t_s[sl], append=rec.t_s[sl][-1])
    angle = float(np.sum(out.gyr_dps[sl, 2] * dt))
    assert angle == pytest.approx(r.nominal_deg, abs=0.5)
    wrong = (rec.gyr_dps[sl, 2] - cal.gyr_bias_dps[2]) * cal.gyr_gain[2]
    assert abs(float(np.sum(wrong * dt)) - r.nominal_deg) > 10  # the thesis's multiplication
    # accelerometer: still poses have |a| = 1 g after calibration
    a = out.acc_g[res.periods.start.iloc[0] : res.periods.stop.iloc[0]].astype(float).mean(axis=0)
    assert np.linalg.norm(a) == pytest.approx(1.0, abs=1e-3)


def test_toml_round_trip_and_hand_written(tmp_path, cube):
    cal = estimate_from_cube(cube[0]).calibration
    path = cal.save(tmp_path)
    assert path.name == f"{cal.device_id}.toml"
    text = path.read_text()
    assert "bias_dps" in text and "correction" in text and "sha256" in text
    back = load_calibration(cal.device_id, tmp_path)
    np.testing.assert_allclose(back.gyr_gain, cal.gyr_gain)
    np.testing.assert_allclose(back.acc_offset_g, cal.acc_offset_g)
    hand = tmp_path / "42.toml"
    hand.write_text('device_id = 42\n[accelerometer]\noffset_g = [0.01, 0, -0.02]\n'
                    'gain = [1.0, 1.01, 0.99]\n')
    h = load_calibration(42, tmp_path)
    assert h.acc_gain == (1.0, 1.01, 0.99) and h.gyr_gain == (1.0, 1.0, 1.0)
    hand.write_text('device_id = 42\n[accelerometer]\ngain = [1.0, 1.01]\n')
    with pytest.raises(CalibrationError, match=r"42.toml: \[accelerometer\].gain = \[1.0, 1.01\] must be 3"):
        load_calibration(42, tmp_path)
    hand.write_text('device_id = 42\ngyro = 1\n')
    with pytest.raises(CalibrationError, match=r"unknown key\(s\) \['gyro'\]"):
        load_calibration(42, tmp_path)


def test_missing_calibration_names_device_and_command(tmp_path, cube):
    with pytest.raises(CalibrationError, match=r"sensor 777 .*make calibration SENSOR=777"):
        load_calibration(777, tmp_path)
    with pytest.warns(UncalibratedWarning, match="UNCALIBRATED"):
        cal = load_calibration(777, tmp_path, allow_uncalibrated=True)
    rec = cube[0]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UncalibratedWarning)
        out = apply(rec, cal)
    assert out.history[-1] == "uncalibrated"
    np.testing.assert_array_equal(out.gyr_dps, rec.gyr_dps)


def test_known_values_replace_the_sphere_fit(cube):
    known = SensorCalibration.known(0, acc_offset_g=(0.01, 0.02, 0.03), acc_gain=(1, 1, 1))
    cal = estimate_from_cube(cube[0], known=known).calibration
    assert cal.acc_offset_g == (0.01, 0.02, 0.03) and cal.acc_method.startswith("given")


def test_missing_rotation_is_named(cube):
    rec, sim = cube
    ev = sim.truth.events
    t_cut = rec.t_s[0] + ev[ev.kind == "rotation"].t0_s.iloc[4] - 1.0  # before the x turns
    short = rec.select(0, int(np.searchsorted(rec.t_s, t_cut)))
    with pytest.raises(CalibrationError, match=r"turn 5 \(x, declared \+90 deg\) not found: there is no big rotation"):
        estimate_from_cube(short)


def test_angle_off_beyond_tolerance_is_named(cube):
    rec = cube[0]
    fast = rec.replace(gyr_dps=rec.gyr_dps * np.float32(1.25))
    with pytest.raises(CalibrationError, match=r"turn 1 \(z, declared \+360 deg\): measured [+-]4\d\d\.\d deg, \+2\d\.\d % .*off the declared"):
        estimate_from_cube(fast)


def test_thesis_protocol_without_faces_warns_for_accelerometer(tmp_path):
    sim = simulate_cube(seed=1, six_faces=False)
    path = tmp_path / "c.cwa"
    write_simulation(sim, path)
    with pytest.warns(UncalibratedWarning, match="accelerometer not calibrated"):
        res = estimate_from_cube(read_cwa(path))
    assert res.calibration.acc_method == "none"
    np.testing.assert_allclose(res.calibration.gyr_gain, sim.truth.errors.gyr_scale, rtol=0.002)


def test_sphere_fit_known_answer():
    rng = np.random.default_rng(0)
    u = rng.normal(size=(200, 3))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    raw = u * [1.02, 0.97, 1.01] + [0.03, -0.04, 0.02]
    o, g, so, sg = sphere_fit(raw)
    np.testing.assert_allclose(o, [0.03, -0.04, 0.02], atol=1e-8)
    np.testing.assert_allclose(g, [1.02, 0.97, 1.01], atol=1e-8)


def test_apply_is_numpy_arithmetic_to_the_last_bit(cube):
    """apply's compiled passes give numpy's float32 values: ``(x - offset) / gain`` and,
    with the sensitivity matrix, ``(gyr - bias) @ inv(G).T``."""
    rec, _ = cube
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        cal = estimate_from_cube(rec).calibration
    got = apply(rec, cal)
    acc = rec.acc_g - np.asarray(cal.acc_offset_g, np.float32)
    acc /= np.asarray(cal.acc_gain, np.float32)
    gyr = rec.gyr_dps - np.asarray(cal.gyr_bias_dps, np.float32)
    if cal.gyr_matrix is None:
        gyr /= np.asarray(cal.gyr_gain, np.float32)
    else:
        gyr = gyr @ np.linalg.inv(np.asarray(cal.gyr_matrix)).T.astype(np.float32)
    assert np.array_equal(got.acc_g, acc) and np.array_equal(got.gyr_dps, gyr)


def test_rotation_kernel_is_numpy_matmul_to_the_last_bit():
    from eits._numeric import matmul3_inplace

    x = (np.random.default_rng(5).standard_normal((200_003, 3)) * 50).astype(np.float32)
    m = np.linalg.qr(np.random.default_rng(6).standard_normal((3, 3)))[0].astype(np.float32)
    y = x.copy()
    matmul3_inplace(y, m)
    assert np.array_equal(y, x @ m)


def test_background_check_is_the_pipeline_check(cube):
    """start_check (the fit in a second thread) returns what calibrate_from_recording does."""
    from eits.calibration.freeliving import calibrate_from_recording, start_check

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        cal = estimate_from_cube(cube[0]).calibration
        rec = apply(cube[0], cal)
        _, _, fit = calibrate_from_recording(rec, cal, inplace=False)
        fit2 = start_check(rec, cal)()
    same = [json.dumps(f.summary(), sort_keys=True, default=str) for f in (fit, fit2)]
    assert same[0] == same[1] and fit.reason == fit2.reason
