"""The run's one parameter object: nested and dotted names, misspellings refused."""

from __future__ import annotations

import pytest

from eits.params import PipelineParams


def test_nested_and_dotted_names_reach_the_steps():
    p = PipelineParams.from_dict({"drift": {"temp_smooth_s": 60.0},
                                  "stationary.outlier_dps": 0.05, "drift_model": "nmni"})
    assert p.drift.temp_smooth_s == 60.0 and p.stationary.outlier_dps == 0.05
    assert p.drift_model == "nmni" and p.stationary.window_s == 0.5  # the rest: defaults
    q = p.replace(**{"posture.first_hours": 2.0})
    assert q.posture.first_hours == 2.0 and q.stationary.outlier_dps == 0.05
    assert PipelineParams.from_dict(p.to_dict()) == p  # round trip (tuples kept)


@pytest.mark.parametrize("bad, name", [({"drift": {"outlier_dsp": 1}}, "outlier_dsp"),
                                       ({"stationary.gyro_threshold": 1}, "gyro_threshold"),
                                       ({"betta": 0.1}, "betta")])
def test_misspelt_parameter_raises_naming_it(bad, name):
    with pytest.raises(KeyError, match=name):
        PipelineParams.from_dict(bad)


def test_bad_choices_are_refused():
    with pytest.raises(KeyError, match="drift_model 'kalman'"):
        PipelineParams(drift_model="kalman")
    with pytest.raises(KeyError, match="orientation 'ekf'"):
        PipelineParams(orientation="ekf")


def test_night_comes_from_the_patient():
    class Entry:
        night = ("22:00", "06:00")

    assert PipelineParams().for_patient(Entry()).posture.night == ("22:00", "06:00")


def test_rows_list_every_leaf():
    rows = dict(PipelineParams().rows())
    assert rows["drift_model"] == "temperature_interp" and rows["stationary.window_s"] == "0.5"
    assert rows["posture.thresholds_deg"] == "15, 30, 45, 60, 90"


@pytest.mark.parametrize("bad", [{"stationary.outlier_dps": "abc"}, {"beta": True},
                                 {"allow_uncalibrated": 1}, {"stationary.outlier_neighbours": 2.5},
                                 {"drift_model": 3}])
def test_wrong_types_are_refused(bad):
    with pytest.raises(ValueError, match=next(iter(bad)).split(".")[-1]):
        PipelineParams.from_dict(bad)


def test_ints_for_floats_are_fine():
    assert PipelineParams.from_dict({"epoch_s": 2}).epoch_s == 2.0


@pytest.mark.parametrize("setting, name", [
    ({"epoch_s": 1e308}, "epoch_s"), ({"epoch_s": 0.0}, "epoch_s"),
    ({"posture.headline_deg": -30.0}, "headline_deg"),
    ({"posture.thresholds_deg": [15.0, 400.0]}, "thresholds_deg"),
    ({"posture.first_hours": 0.0}, "first_hours"), ({"posture.sectors": 0}, "sectors"),
])
def test_impossible_values_are_refused_with_their_name(setting, name):
    with pytest.raises(ValueError, match=name):
        PipelineParams.from_dict(setting)


def _changed(default):
    """Values other than ``default`` to try for a setting (the first valid one is used)."""
    import dataclasses  # noqa: F401

    if isinstance(default, bool):
        return [not default]
    if isinstance(default, int):
        return [default + 1, max(1, default - 1)]
    if isinstance(default, float):
        return [default * 0.9 if default else 0.1, default * 1.1 + 0.01, default * 0.5]
    if isinstance(default, tuple):
        if all(isinstance(x, float) for x in default) and default:
            return [tuple(x * 0.9 for x in default), tuple(x * 1.1 for x in default),
                    default[:-1]]  # (thresholds must keep the headline angle)
        if default and all(isinstance(x, str) for x in default):
            return [tuple(reversed(default)), ("y", "x", "z")]
    if isinstance(default, str):
        return {"temperature_interp": ["nmni"], "offline": ["madgwick"], "auto": ["off"],
                "range": ["ggir"]}.get(default, [])
    if default is None:
        return ["sha256"]
    return []


def test_every_setting_reaches_the_stage_key_and_the_provenance(project):
    """Each leaf of the settings tree, set through ``--set`` as the command line does,
    changes the processing's key and shows in the provenance rows (issue 23)."""
    import dataclasses

    from eits.config import load_registry
    from eits.params import PipelineParams
    from eits.pipeline import cache_key

    reg = load_registry()
    entry = reg.patient("p01")
    base = PipelineParams().for_patient(entry)

    def key(p):
        return cache_key(entry, reg, p.for_patient(entry), sensors_dir=reg.sensors_dir,
                         recording_sha256="0" * 64)

    def leaves(obj, prefix=""):
        for f in dataclasses.fields(obj):
            v = getattr(obj, f.name)
            if dataclasses.is_dataclass(v):
                yield from leaves(v, f"{prefix}{f.name}.")
            else:
                yield f"{prefix}{f.name}", v

    k0, rows0 = key(base), dict(base.rows())
    untried = []
    for name, default in leaves(base):
        if name == "posture.night":  # the patient entry's night wins (for_patient)
            continue
        for v in _changed(default):
            import json

            try:
                p = PipelineParams.from_assignments([f"{name}={json.dumps(v)}"])
            except (ValueError, KeyError):
                continue
            assert key(p) != k0, name
            assert dict(p.rows())[name] != rows0[name], name
            break
        else:
            untried.append(name)
    assert not untried, f"no valid other value tried for {untried}"


@pytest.mark.parametrize("item, match", [
    ("beta=-5", "beta = -5.0: must not be negative"),
    ("beta=NaN", "expected a finite number"),
    ("stationary.outlier_dps=Infinity", "expected a finite number"),
    ("stationary.outlier_dps=-1", "must not be negative"),
    ("micromotion.window_s=0", "must be > 0"),
    ('posture.night=["07:00", "07:00"]', "two different clock times"),
    ("posture.thresholds_deg=[]", "must hold the headline angle"),
    ("epoch_s=1e-9", "an epoch is 0.1 to 3600 s"),
])
def test_a_setting_out_of_range_is_one_line_before_anything_runs(project, item, match,
                                                                   capsys):
    """Fourth hostile pass: --set beta=NaN or -5 published a 0 % compliance report."""
    from eits.cli import main

    before = sorted(str(p) for p in (project / "reports").rglob("*")) \
        if (project / "reports").exists() else []
    assert main(["report", "p01", "--set", item]) == 2
    err = capsys.readouterr().err
    assert match in err and err.count("\n") == 1
    after = sorted(str(p) for p in (project / "reports").rglob("*")) \
        if (project / "reports").exists() else []
    assert after == before
