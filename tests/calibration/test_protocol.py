"""The cube protocol as data, the verdict, and the calibration run (registry protocol, save)."""

from __future__ import annotations

import types
import warnings

import numpy as np
import pytest

from eits.calibration import (
    CUBE_PROTOCOL,
    FULL_TURNS_PROTOCOL,
    THESIS_PROTOCOL,
    CalibrationError,
    Turn,
    VerdictParams,
    assess,
    estimate_from_cube,
    file_sha256,
    load_calibration,
    parse_protocol,
    protocol_name,
    run_calibration,
)
from eits.config import Registry
from eits.io import read_cwa
from eits.simulate import SensorErrors, simulate_cube, write_simulation

DEVICE = 4343


@pytest.fixture(scope="module")
def cube(tmp_path_factory):
    e = SensorErrors.random(np.random.default_rng(21), gyr_scale=(1.03, 0.97, 1.02))
    root = tmp_path_factory.mktemp("proj")
    path, _ = write_simulation(simulate_cube(e, seed=7, device_id=DEVICE),
                               root / "data" / "raw" / "cube.cwa")
    return root, path, read_cwa(path), e


def test_named_and_listed_protocols():
    assert parse_protocol("thesis") == THESIS_PROTOCOL
    assert parse_protocol(" Full_Turns ") == FULL_TURNS_PROTOCOL
    assert CUBE_PROTOCOL == (("z", 360.0), ("z", -360.0), ("y", 90.0), ("y", -90.0),
                             ("x", 90.0), ("x", -90.0))
    assert parse_protocol(CUBE_PROTOCOL) == THESIS_PROTOCOL
    turns = parse_protocol([["x", 360], ["x", -360], ["y", 360], ["z", 180], ["z", -180]])
    assert turns[3] == Turn("z", 180.0) and len(turns) == 5
    assert {t.angle_deg for t in FULL_TURNS_PROTOCOL} == {360.0, -360.0}
    assert protocol_name(FULL_TURNS_PROTOCOL) == "full_turns"
    assert protocol_name(turns) == "custom"


@pytest.mark.parametrize(("value", "pattern"), [
    ("thesys", r"registry x: unknown protocol 'thesys'; use one of \['full_turns', 'thesis'\]"),
    ([], r"registry x: the protocol is empty"),
    ([["z", 360], ["y", 90]], r"registry x: no turn about x; the gains"),
    ([["z", 360], ["y"], ["x", 90]], r"registry x: entry 2 must be a pair"),
    ([["w", 360], ["y", 90], ["x", 90]], r"registry x: entry 1 .*axis must be 'x', 'y' or 'z'"),
    ([["z", "a lot"], ["y", 90], ["x", 90]], r"registry x: entry 1 .*must be a number"),
    ([["z", 2], ["y", 90], ["x", 90]], r"registry x: entry 1 .*10 to 1080 deg"),
    (42, r"registry x: a protocol is a name or a list"),
])
def test_bad_protocols_name_where(value, pattern):
    with pytest.raises(CalibrationError, match=pattern):
        parse_protocol(value, "registry x")


def test_gain_from_all_turns_and_its_spread(cube):
    res = estimate_from_cube(cube[2])
    rot, cal = res.rotations, res.calibration
    assert res.protocol == THESIS_PROTOCOL and cal.protocol.startswith("thesis")
    for ax, axis in enumerate("xyz"):
        g = rot.loc[rot.axis == axis, "gain"].to_numpy()
        assert len(g) == 2
        assert cal.gyr_gain_spread[ax] == pytest.approx(np.std(g, ddof=1))
    np.testing.assert_allclose(cal.gyr_gain, cube[3].gyr_scale, rtol=0.002)
    # the angle shown after BOTH bias and gain correction is the declared one (not 370)
    assert np.abs(rot.integrated_calibrated_deg - rot.nominal_deg).max() < 0.3
    assert np.abs(rot.integrated_deg - rot.nominal_deg).max() > 5  # bias only: gain left
    assert cal.residuals["gyr_gain_per_turn"] == rot.gain.round(6).tolist()


def test_declared_protocol_that_was_not_turned_names_turn_and_measurement(cube):
    rec = cube[2]
    with pytest.raises(CalibrationError, match=r"turn 3 \(y, declared \+360 deg\): measured "
                       r"[+-]\d\d\.\d deg, -7\d\.\d % \([+-]2\d\d\.\d deg\) off the declared "
                       r"[+-]360 deg \(tolerance 10 %\).*full_turns"):
        estimate_from_cube(rec, protocol="full_turns")
    with pytest.raises(CalibrationError, match=r"turn 2 \(z, declared \+360 deg\): measured "
                       r"[+-]3\d\d\.\d deg, the other way than declared relative to turn 1 "
                       r"\(z, declared \+360 deg\)"):
        estimate_from_cube(rec, protocol=[["z", 360], ["z", 360], ["y", 90], ["y", -90],
                                          ["x", 90], ["x", -90]])


def test_turns_out_of_order_are_named(tmp_path):
    sim = simulate_cube(seed=2, six_faces=False)
    path, _ = write_simulation(sim, tmp_path / "c.cwa")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        with pytest.raises(CalibrationError, match=r"turn 5 \(y, declared \+90 deg\) not found: "
                           r"there is no big rotation between still pauses after turn 4"):
            estimate_from_cube(read_cwa(path), protocol=[["z", 360], ["z", -360], ["x", 90],
                                                         ["x", -90], ["y", 90], ["y", -90]])


def test_verdict(cube, tmp_path):
    res = estimate_from_cube(cube[2])
    v = assess(res)
    assert v.level == "usable" and "all within the limits" in v.markdown()
    strict = assess(res, VerdictParams(angle_error_check_deg=1e-4, angle_error_bad_deg=1e-3))
    assert strict.level == "not usable" and "turn angle error" in strict.reasons[0]
    check = assess(res, VerdictParams(acc_rms_check_mg=1e-3))
    assert check.level == "check" and "accelerometer residual" in check.reasons[0]
    with pytest.raises(KeyError, match="angle_error_chek_deg"):
        VerdictParams.from_dict({"angle_error_chek_deg": 1})
    path, _ = write_simulation(simulate_cube(seed=1, six_faces=False), tmp_path / "c.cwa")
    with pytest.warns(UserWarning, match="accelerometer not calibrated"):
        three = estimate_from_cube(read_cwa(path))
    v3 = assess(three)
    assert v3.level == "check" and "accelerometer is not calibrated" in v3.markdown()


def test_run_takes_the_registry_protocol_and_saves_only_when_asked(cube):
    root, path, rec, _ = cube
    entry = types.SimpleNamespace(device_id=DEVICE, cube_recording=path,
                                  cube_protocol=(("z", 360.0), ("z", 360.0), ("y", 90.0),
                                                 ("y", -90.0), ("x", 90.0), ("x", -90.0)))
    reg = Registry(path=root / "data" / "patients.toml", sensors={DEVICE: entry})
    # the registry's (wrong) protocol is used, and named in the error
    with pytest.raises(CalibrationError, match=r"turn 2 \(z, declared \+360 deg\).*other way"):
        run_calibration(str(DEVICE), registry=reg)
    # before SensorEntry has cube_protocol (or with None): the thesis protocol
    reg.sensors[DEVICE] = types.SimpleNamespace(device_id=DEVICE, cube_recording=path)
    run = run_calibration(str(DEVICE), registry=reg)
    assert run.path is None and run.protocol_source == "the default"
    assert not (root / "data" / "sensors").exists()  # not saved by default
    assert run.cube_path == "data/raw/cube.cwa" == run.result.calibration.source_file
    assert "Not saved" in run.summary_markdown() and str(root) not in run.summary_markdown()
    # a parameter overrides; save writes data/sensors/<id>.toml and reports its sha256
    run = run_calibration(str(DEVICE), registry=reg, protocol="thesis", save=True)
    assert run.path == root / "data" / "sensors" / f"{DEVICE}.toml"
    assert run.sha256 == file_sha256(run.path)
    text = run.summary_markdown()
    assert f"<code>data/sensors/{DEVICE}.toml</code>, sha256 <code>{run.sha256}</code>" in text
    assert "Protocol: thesis (z +360 deg" in text and str(root) not in text
    assert load_calibration(DEVICE, root / "data" / "sensors").protocol.startswith("thesis")
    table = run.turns_table()
    assert list(table["declared (deg)"].abs()) == [360, 360, 90, 90, 90, 90]
    assert (table["bias and gain corrected (deg)"] - table["declared (deg)"]).abs().max() < 0.3


def _calibrate(tmp_path, name, **kw):
    rng = np.random.default_rng(kw.pop("err_seed"))
    e = SensorErrors.random(rng, gyr_scale=tuple(1 + rng.uniform(-0.05, 0.05, 3)),
                            gyr_bias_dps=tuple(rng.uniform(-1, 1, 3)))
    sim = simulate_cube(e, angle_error_deg=3.0, **kw)
    path, _ = write_simulation(sim, tmp_path / f"{name}.cwa")
    res = estimate_from_cube(read_cwa(path), protocol=kw.get("protocol"))
    cal = res.calibration
    gain_err = np.abs(np.array(cal.gyr_gain) / e.gyr_scale - 1)
    bias_err = np.abs(np.array(cal.gyr_bias_dps) - sim.truth.bias_dps.mean(axis=0))
    return res, gain_err, bias_err


@pytest.mark.parametrize("seed", [0, 1])
def test_full_turns_with_uneven_rates_calibrate_as_well_as_the_thesis(tmp_path, seed):
    full, g_full, b_full = _calibrate(tmp_path, "full", err_seed=50 + seed, seed=seed,
                                      protocol="full_turns", rate_jitter=0.6)
    thesis, g_th, b_th = _calibrate(tmp_path, "thesis", err_seed=50 + seed, seed=seed)
    assert full.protocol == FULL_TURNS_PROTOCOL
    assert list(full.rotations.declared_deg) == [360, -360, 360, -360, 360, -360]
    for g, b in ((g_full, b_full), (g_th, b_th)):
        assert g.max() < 0.002 and b.max() < 0.01  # benchmark targets: 0.2 %, 0.01 deg/s
    assert full.calibration.protocol.startswith("full_turns")
    assert np.abs(full.rotations.error_after_deg).max() < 0.3


def test_simulated_turns_follow_the_protocol_with_uneven_rates():
    smooth = simulate_cube(seed=3)
    again = simulate_cube(seed=3, protocol="thesis", rate_jitter=0.0)
    np.testing.assert_array_equal(smooth.recording.gyr_dps, again.recording.gyr_dps)
    sim = simulate_cube(seed=3, protocol=[["x", 180], ["x", -180], ["y", 90], ["z", 720]],
                        rate_jitter=0.5, six_faces=False)
    ev = sim.truth.events[sim.truth.events.kind == "rotation"]
    assert list(zip(ev.axis, ev.angle_deg, strict=True)) == [("x", 180), ("x", -180),
                                                             ("y", 90), ("z", 720)]
    with pytest.raises(ValueError, match="rate_jitter must be 0 to 0.9"):
        simulate_cube(rate_jitter=1.5)
    with pytest.raises(CalibrationError, match="simulate_cube protocol: unknown protocol"):
        simulate_cube(protocol="full")


def test_thesis_protocol_with_three_still_poses_keeps_working(tmp_path):
    path, _ = write_simulation(simulate_cube(seed=5, six_faces=False, rate_jitter=0.4),
                               tmp_path / "three.cwa")
    with pytest.warns(UserWarning, match="accelerometer not calibrated"):
        res = estimate_from_cube(read_cwa(path))
    assert res.calibration.acc_method == "none" and res.calibration.acc_offset_g == (0, 0, 0)
    assert assess(res).level == "check"


def test_command_line_text_parameters():
    from eits.calibration import as_flag

    assert as_flag("True", "save") is True and as_flag("False", "save") is False
    assert as_flag(False, "save") is False and as_flag("0", "save") is False
    with pytest.raises(CalibrationError, match=r"parameter save = 'Ture': expected True or"):
        as_flag("Ture", "save")
    assert parse_protocol('[["z", 360], ["z", -360], ["y", 360], ["x", 360]]')[2] == Turn("y", 360)
    with pytest.raises(CalibrationError, match=r"parameter protocol: .* is not a list"):
        parse_protocol('[["z", 360],', "parameter protocol")


def test_run_with_save_text_false_writes_nothing(cube):
    root, path, _, _ = cube
    reg = Registry(path=root / "data" / "patients.toml",
                   sensors={DEVICE: types.SimpleNamespace(device_id=DEVICE, cube_recording=path)})
    run = run_calibration(str(path), registry=reg, save="False", protocol="thesis")
    assert run.path is None and run.sensor == "data/raw/cube.cwa"
    assert run.protocol_source == "from the parameter"


def test_several_turns_about_an_axis_are_averaged(tmp_path):
    protocol = [["z", 360], ["z", -360], ["z", 360], ["z", -360], ["y", 90], ["y", -90],
                ["x", 180], ["x", -180]]
    res, gain_err, bias_err = _calibrate(tmp_path, "many", err_seed=77, seed=8,
                                         protocol=protocol, rate_jitter=0.3)
    rot, cal = res.rotations, res.calibration
    assert list(rot.axis) == ["z"] * 4 + ["y", "y", "x", "x"]
    assert cal.gyr_gain_spread[2] == pytest.approx(rot.loc[rot.axis == "z", "gain"].std(ddof=1))
    assert gain_err.max() < 0.002 and bias_err.max() < 0.01
    assert cal.protocol.startswith("custom (z +360 deg, z -360 deg, z +360 deg")


def test_a_big_motion_outside_the_protocol_is_a_warning(tmp_path):
    turned = [["x", 90], ["x", -90], *[list(t) for t in CUBE_PROTOCOL]]
    path, _ = write_simulation(simulate_cube(seed=4, protocol=turned), tmp_path / "extra.cwa")
    with pytest.warns(UserWarning, match=r"big rotation\(s\) \[x [+-]\d\d, x [+-]\d\d\] before "
                      r"turn 1 \(z, declared \+360 deg\) are not in the protocol"):
        res = estimate_from_cube(read_cwa(path))  # declared: the thesis protocol
    assert any("not in the protocol" in w for w in res.warnings)
    assert list(res.rotations.axis) == ["z", "z", "y", "y", "x", "x"]
    assert assess(res).level == "check"
