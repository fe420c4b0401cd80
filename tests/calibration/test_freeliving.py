"""Accelerometer calibration from the recording (free-living sphere fit, van Hees 2014)."""

from __future__ import annotations

import dataclasses
import warnings

import numpy as np
import pytest

from eits.calibration import SensorCalibration, apply, estimate_from_cube
from eits.calibration.freeliving import (
    FreeLivingParams,
    acc_from_recording,
    compare_with,
    still_windows,
)
from eits.io import read_cwa
from eits.simulate import (
    PatientParams,
    SensorErrors,
    simulate_bench,
    simulate_cube,
    simulate_patient,
    write_simulation,
)
from eits.stationary import detect

ERR = SensorErrors.random(np.random.default_rng(21))


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    """A 1 h bench recording (held in random orientations: poses over the whole sphere), a
    short patient day (head poses only) and a six-face cube, all of one sensor."""
    d = tmp_path_factory.mktemp("freeliving")
    write_simulation(simulate_bench(ERR, hours=1, seed=4), d / "bench.cwa")
    day = PatientParams(duration_h=0.6, checkup_h=0.3, toilet_visits=0, meal_clock_h=())
    write_simulation(simulate_patient(day, ERR, seed=5), d / "day.cwa")
    write_simulation(simulate_cube(ERR, seed=6), d / "cube.cwa")
    return d


def _offset_error_mg(fit):
    return 1000 * np.abs(fit.raw_offset_g - np.asarray(ERR.acc_offset_g))


def test_spanning_poses_reach_3_mg(files):
    rec = read_cwa(files / "bench.cwa")
    fit = acc_from_recording(rec)
    assert fit.ok, fit.reason
    assert _offset_error_mg(fit).max() <= 3.0
    np.testing.assert_allclose(fit.gain, ERR.acc_scale, atol=0.003)
    assert fit.n_windows > 50 and fit.n_poses >= 6
    assert (fit.axis_min < -0.3).all() and (fit.axis_max > 0.3).all()
    assert fit.residual_mg_before > 5 and fit.residual_mg_after < 1.0
    # the corrected recording: still windows at 1 g
    out = fit.apply(rec)
    w = still_windows(out)
    norm = np.linalg.norm(w[["ax", "ay", "az"]].to_numpy(), axis=1)
    assert np.sqrt(np.mean((norm - 1) ** 2)) < 1e-3
    assert out.acc_g is not rec.acc_g and out.history[-1] == "accelerometer free-living fit"


def test_within_given_still_periods(files):
    rec = read_cwa(files / "bench.cwa")
    periods = detect(rec)
    fit = acc_from_recording(rec, periods)
    assert fit.ok and fit.n_windows <= acc_from_recording(rec).n_windows
    assert _offset_error_mg(fit).max() <= 3.0
    # every window lies inside a period
    w = int(round(10.0 * rec.fs_hz))
    starts = fit.windows["start"].to_numpy()
    inside = [((periods.start <= s) & (periods.stop >= s + w)).any() for s in starts]
    assert all(inside)


def test_head_poses_alone_are_refused(files):
    rec = read_cwa(files / "day.cwa")
    fit = acc_from_recording(rec)
    assert not fit.ok
    assert "do not cover the sphere" in fit.reason and "day.cwa" in fit.reason
    assert "y [" in fit.reason  # the top of the head never points down or up when still
    assert fit.n_windows > 10 and np.allclose(fit.offset_g, 0) and np.allclose(fit.gain, 1)
    with pytest.raises(ValueError, match="refused"):
        fit.apply(rec)
    with pytest.raises(ValueError, match="refused"):
        fit.calibration(SensorCalibration(device_id=1))


def test_too_few_windows_refused(files):
    rec = read_cwa(files / "bench.cwa")
    fit = acc_from_recording(rec.select(0, int(60 * rec.fs_hz)))
    assert not fit.ok and "still windows" in fit.reason


def test_temperature_term_recovered(files):
    rec = read_cwa(files / "bench.cwa")
    temp = rec.temp_c(120.0)
    b = np.array([0.002, -0.0015, 0.0], np.float32)  # g/degC
    warm = rec.replace(acc_g=rec.acc_g + (temp[:, None] - np.float32(25.0)) * b)
    fit = acc_from_recording(warm)
    assert fit.ok and fit.temp_span_c > 2.0 and all(fit.temp_axes)
    np.testing.assert_allclose(fit.temp_coeff_g_per_c, b, atol=3e-4)
    # the offset at T_ref carries the temperature term there
    expected = np.asarray(ERR.acc_offset_g) + b * (fit.temp_ref_c - 25.0)
    assert 1000 * np.abs(fit.offset_g - expected).max() <= 3.0
    off = acc_from_recording(warm, params=FreeLivingParams(temperature="off"))
    assert not any(off.temp_axes)
    assert off.residual_mg_after > fit.residual_mg_after
    out = fit.apply(warm)
    w = still_windows(out)
    norm = np.linalg.norm(w[["ax", "ay", "az"]].to_numpy(), axis=1)
    assert np.sqrt(np.mean((norm - 1) ** 2)) < 1e-3


def test_composed_with_an_applied_calibration_and_compare(files):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        cal = estimate_from_cube(read_cwa(files / "cube.cwa")).calibration
    assert cal.acc_method.startswith("sphere fit")
    rec = read_cwa(files / "bench.cwa")
    fit = acc_from_recording(apply(rec, cal), applied=cal)
    assert fit.ok and _offset_error_mg(fit).max() <= 3.0
    assert 1000 * np.abs(fit.offset_g).max() < 3.0  # little left after the cube's values
    assert compare_with(cal, fit) == []
    wrong = dataclasses.replace(cal, acc_offset_g=(cal.acc_offset_g[0] + 0.02,
                                                   *cal.acc_offset_g[1:]))
    msgs = compare_with(wrong, acc_from_recording(rec))
    assert len(msgs) == 1 and "offset x" in msgs[0] and "cube calibration" in msgs[0]
    # the thesis cube (3 poses) has no accelerometer values: nothing to compare
    assert compare_with(SensorCalibration(device_id=1), fit) == []
    new = fit.calibration(cal)
    np.testing.assert_allclose(new.acc_offset_g, fit.raw_offset_g)
    assert new.acc_method.startswith("free-living sphere fit")
    assert new.gyr_bias_dps == cal.gyr_bias_dps
    assert "acc_freeliving_residual_mg_after" in new.residuals


def test_params_are_checked():
    with pytest.raises(KeyError, match="windw_s"):
        FreeLivingParams.from_dict({"windw_s": 5})
    with pytest.raises(ValueError, match="temperature"):
        FreeLivingParams(temperature="yes")
    with pytest.raises(ValueError, match="window_s"):
        FreeLivingParams(window_s=0)
    with pytest.raises(ValueError, match="sphere_rule"):
        FreeLivingParams(sphere_rule="gggr")


def test_calibrate_from_recording_in_one_call(files):
    from eits.calibration import CalibrationWarning, UncalibratedWarning
    from eits.calibration.freeliving import acc_uncalibrated, calibrate_from_recording

    bare = SensorCalibration(device_id=1)  # the thesis cube: no accelerometer values
    assert acc_uncalibrated(bare)
    rec = read_cwa(files / "bench.cwa")
    with warnings.catch_warnings():
        warnings.simplefilter("error", UncalibratedWarning)
        out, cal, fit = calibrate_from_recording(rec, bare, inplace=False)
    assert fit.ok and not acc_uncalibrated(cal) and out.acc_g is not rec.acc_g
    assert 1000 * np.abs(np.asarray(cal.acc_offset_g) - ERR.acc_offset_g).max() <= 3.0
    # what the pipeline stores with its result reads back (the fit's residuals are known
    # keys; a result could not be loaded from the cache before)
    back = SensorCalibration.from_toml(cal.to_toml())
    assert back.acc_offset_g == pytest.approx(cal.acc_offset_g)
    assert any(k.startswith("acc_freeliving_") for k in back.residuals)
    day = read_cwa(files / "day.cwa")
    with pytest.warns(UncalibratedWarning, match="UNCALIBRATED"):
        out, cal, fit = calibrate_from_recording(day, bare)
    assert out is day and cal is bare and not fit.ok
    # with the cube's accelerometer values the fit only checks them
    wrong = dataclasses.replace(bare, acc_offset_g=(0.02, 0.0, 0.0), acc_method="given")
    with pytest.warns(CalibrationWarning, match="offset"):
        out, cal, fit = calibrate_from_recording(apply(rec, wrong), wrong)
    assert cal is wrong and fit.ok


def test_one_sided_coverage_range_rule_versus_ggir(files):
    """Poses that never turn y below -0.1 (a head never points its top down): GGIR's rule
    refuses, the range rule fits, and the offsets are right."""
    rec = read_cwa(files / "bench.cwa")
    periods = detect(rec)
    half = periods[periods.grav_y > -0.1]
    ggir = acc_from_recording(rec, half, FreeLivingParams(sphere_rule="ggir"))
    assert not ggir.ok and "beyond +-0.3" in ggir.reason and "y [" in ggir.reason
    fit = acc_from_recording(rec, half)
    assert fit.ok and fit.axis_min[1] > -0.15 and fit.axis_max[1] - fit.axis_min[1] >= 0.8
    assert _offset_error_mg(fit).max() <= 3.0
    assert fit.iterations <= FreeLivingParams().max_iterations + FreeLivingParams().refine_rounds
    # without the refinement the closest-point iteration alone is further off
    slow = acc_from_recording(rec, half, FreeLivingParams(refine_rounds=0, max_iterations=20))
    assert _offset_error_mg(slow).max() > _offset_error_mg(fit).max()
