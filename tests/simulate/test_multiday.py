"""Multi-day simulated patients (issue 24): every day its night, meals and toilet visits,
adherence declining over the days, a re-taping on the day asked, a battery that stops the
recording early; the truth's hour and day tables; the pipeline's days table on such a
recording; the demo study's multi-day patients and the command line."""

from __future__ import annotations

import hashlib
import tempfile
import tomllib
import warnings
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from conftest import simulated_folder

from eits.cli import main
from eits.config.regimen import Regimen
from eits.simulate import PatientParams, Truth, simulate_patient, write_simulation
from eits.simulate.compliance import surgery_end_of, true_days, true_hours
from eits.simulate.demo import demo_patient_params, multi_day_params
from eits.simulate.patient import _patient_scene

START = "2026-03-02 14:00:00"  # re-taped at 10:00 on day 2: 44 h after the end of surgery
BATTERY_H = 45.5  # the hours from 46 on are not recorded
REGIMEN = Regimen(supine_days=2, upright_allowance_min_per_hour=10)


def _two_days(fs_hz: float = 25.0) -> PatientParams:
    return multi_day_params(2, start=START, fs_hz=fs_hz, retape_day=2, battery_h=BATTERY_H)


@pytest.fixture(scope="module")
def two_days(tmp_path_factory):
    """Two days at 25 Hz, re-taped on day 2, the battery empty 2 h before the check-up,
    processed by the pipeline with the 2-day SUPER-DMEK regimen and the re-taping noted."""
    from eits.config import load_registry
    from eits.pipeline import process

    root = tmp_path_factory.mktemp("two_days")
    p = _two_days()
    a, b, _ = p.off_head_spells[0]
    end = pd.Timestamp(p.start)
    off = [end + pd.Timedelta(hours=a), end + pd.Timedelta(hours=a + b)]
    entry = (f'off_head = [["{off[0].isoformat()}", "{off[1].isoformat()}"]]\n'
             f'remounts = ["{off[1].isoformat()}"]\n'
             "regimen = { supine_days = 2, upright_allowance_min_per_hour = 10 }")
    reg = load_registry(simulated_folder(root, p, seed=31, device=4331, entry=entry))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        res = process("p", registry=reg, cache=False, progress=False)
        ep = res.posture()
    return p, Truth.load(root / "data" / "raw" / "p.truth.npz"), res, ep


def _ward_h(truth: Truth, t_s) -> np.ndarray:
    """Hours after the end of surgery of device-clock times."""
    return (np.asarray(t_s, np.float64) - truth.t0_epoch_s) / 3600 - truth.params["pre_surgery_h"]


def test_multi_day_params_fit_the_regimen_and_retape_on_day_3():
    p = multi_day_params(5)
    assert p.days == 5 and p.wear_h == 120 and p.fs_hz == 100
    (a_h, len_h, where), = p.off_head_spells
    assert 48 <= a_h < 72 and where == "table"  # day 3 is hours 48-72
    assert p.meal_min < 10  # a meal fits in the 10 min an hour allows
    assert multi_day_params(3, retape_day=None).off_head_spells == ()
    with pytest.raises(ValueError, match="retape_day"):
        multi_day_params(2, retape_day=3)
    with pytest.raises(ValueError, match="battery_h"):
        PatientParams(duration_h=48, battery_h=48)  # must end before the end of wear
    with pytest.raises(ValueError, match="meal_min"):
        PatientParams(meal_min=-1)


def test_adherence_declines_over_the_days_worst_around_midnight():
    """Side-turn minutes per day grow with the day; late in the stay, more of them near
    midnight than near noon (the scene's schedule only: nothing rendered)."""
    per_day, midnight, noon = np.zeros(5), 0.0, 0.0
    for seed in range(3):
        p = PatientParams(duration_h=120, start="2026-03-02 12:00:00", fs_hz=25.0,
                          adherence_decline_per_day=0.5)
        ev = _patient_scene(p, np.random.default_rng(seed), 1, np.random.default_rng([seed, 1]),
                            seed).events
        turns = ev[ev.kind.isin(["left", "right", "prone"])]
        minutes = (turns.t1_s - turns.t0_s).to_numpy() / 60
        day = (turns.t0_s.to_numpy() // 86400).astype(int)
        per_day += np.bincount(day, minutes, minlength=5)[:5]
        clock = (12 + turns.t0_s.to_numpy() / 3600) % 24
        late = day >= 3
        midnight += minutes[late & ((clock >= 21) | (clock < 3))].sum()
        noon += minutes[late & (clock >= 9) & (clock < 15)].sum()
    assert per_day[3:].mean() > 1.5 * per_day[:2].mean()
    assert midnight > 2 * noon


def test_every_day_has_its_night_meals_and_toilet_visits(two_days):
    p, truth, _, _ = two_days
    ev = truth.events
    h = _ward_h(truth, truth.t0_epoch_s + ev.t0_s.to_numpy())
    day = (h // 24).astype(int) + 1
    for d in (1, 2):
        assert ((ev.kind == "meal") & (day == d)).sum() >= 2
        assert ((ev.kind == "toilet") & (day == d)).sum() >= 1
    # each night under the blanket: the sensor warmer at 02-05 than at 14-17 of that day
    clock = (pd.Timestamp(p.start).hour + _ward_h(truth, truth.bias_t_s)) % 24
    for d in (0, 1):
        in_day = (_ward_h(truth, truth.bias_t_s) >= 24 * d) & (
            _ward_h(truth, truth.bias_t_s) < 24 * (d + 1))
        worn = truth.status == 1
        night = truth.temp_c[in_day & worn & (clock >= 2) & (clock < 5)]
        afternoon = truth.temp_c[in_day & worn & (clock >= 14) & (clock < 17)]
        assert len(night) and len(afternoon)
        assert night.mean() > afternoon.mean() + 0.5


def test_retaped_on_the_day_asked(two_days):
    _, truth, _, _ = two_days
    st = truth.states()
    off = st[st.status == "off head"]
    assert len(off) == 1
    at_h = _ward_h(truth, off.t_start_s.iloc[0])
    assert 24 <= at_h < 48
    after = st[st.t_start_s >= off.t_end_s.iloc[0]]
    assert after.iloc[0].status == "worn" and after.iloc[0]["mount"] == 1


def test_the_battery_stops_the_recording(two_days):
    p, truth, res, _ = two_days
    assert p.recorded_h == BATTERY_H
    rec_h = _ward_h(truth, truth.t_s[-1])
    assert rec_h == pytest.approx(BATTERY_H, abs=0.01)  # (the clock drifts by seconds)
    assert set(truth.states().status) == {"before surgery", "worn", "off head"}  # no removal
    ev = truth.events
    battery = ev[ev.kind == "battery empty"]
    assert len(battery) == 1
    assert battery.t0_s.iloc[0] == pytest.approx((p.pre_surgery_h + BATTERY_H) * 3600)
    assert (ev.t0_s < battery.t0_s.iloc[0] + 1e-6).all()  # nothing scheduled after it
    hours = (res.arrays["t_s"][-1] - res.arrays["t_s"][0]) / 3600
    assert hours == pytest.approx(p.pre_surgery_h + BATTERY_H, abs=0.01)


def test_truth_tables_count_only_recorded_time(two_days):
    p, truth, _, _ = two_days
    assert surgery_end_of(truth) == pd.Timestamp(p.start)
    hrs = true_hours(truth, REGIMEN)
    assert len(hrs) == 48
    after = hrs[hrs.hour >= 46]
    assert (after.status == "not recorded").all() and (after.recorded_min == 0).all()
    assert 25 < hrs.loc[45, "recorded_min"] < 35
    days = true_days(truth, REGIMEN).set_index("day")
    assert list(days.index) == [1, 2]
    # day 2: the battery ends it 2.5 h early and the re-taping takes a quarter of an hour
    assert 20.5 < days.loc[2, "recorded_h"] < BATTERY_H - 24 - 0.2
    assert days.loc[2, "hours_not_recorded"] == 2
    assert days.loc[2, "status"] != "met"
    assert (days[[f"hours_{s}" for s in ("met", "not_met", "undetermined", "not_recorded")]]
            .sum(axis=1) == 24).all()
    assert ((days.within_regimen_pct > 50) & (days.within_regimen_pct < 100)).all()


def test_the_pipeline_marks_the_hours_after_the_battery_not_recorded(two_days):
    from eits import regimen

    p, truth, res, ep = two_days
    reg = res.regimen()
    assert reg == REGIMEN
    hrs = regimen.hours_table(ep, reg)
    after = hrs[hrs.hour >= 46]
    assert len(after) == 2 and (after.status == "not recorded").all()
    days = regimen.days_table(ep, reg, hrs).set_index("day")
    assert days.loc[2, "hours_not_recorded"] >= 2
    s = regimen.summary(ep, reg)
    assert s["regimen_recorded_pct"] < 100 * (BATTERY_H - 0.2) / 48
    # the pipeline's day against the truth's
    true = true_days(truth, reg).set_index("day")
    for d in (1, 2):
        assert abs(days.loc[d, "within_regimen_pct"] - true.loc[d, "within_regimen_pct"]) < 1.0
        assert abs(days.loc[d, "hours_met"] - true.loc[d, "hours_met"]) <= 1


def test_a_one_day_patient_is_unchanged():
    """The multi-day parameters at their defaults leave a day as it was: the .cwa of the demo
    patient's day (here at 12.5 Hz) has the SHA-256 it had before they existed (commit
    ade529f); a deliberate change to the simulator updates this digest."""
    sim = simulate_patient(demo_patient_params(fs_hz=12.5), seed=3)
    assert sim.recording.n_samples == 1146260
    with tempfile.TemporaryDirectory() as d:
        cwa, _ = write_simulation(sim, Path(d) / "x.cwa")
        digest = hashlib.sha256(cwa.read_bytes()).hexdigest()
    assert digest.startswith("2ed4318e5e92be4e")


def test_the_study_gains_two_multi_day_patients_and_keeps_the_others(tmp_path, monkeypatch):
    """``make_study(multi_day=True)``: m01 and m02 after the others, which stay byte for byte
    as without them; their entries carry the regimen, m02's recording stops early (the
    patients shortened here to 2 days at 12.5 Hz, without a re-taping)."""
    import eits.simulate.study as study
    from eits.config import load_registry

    real = study.multi_day_params
    monkeypatch.setattr(study, "MULTI_DAY_DAYS", 2)
    monkeypatch.setattr(study, "MULTI_DAY_PATIENTS", (("m01", {}), ("m02", {"battery_h": 30.0})))
    monkeypatch.setattr(study, "multi_day_params",
                        lambda days, **kw: real(days, fs_hz=12.5, retape_day=None, **kw))
    regs = {}
    for multi in (False, True):
        raw = tmp_path / str(multi) / "data" / "raw"
        regs[multi] = study.make_study(raw, 1, seed=2, hours=0.5, fs_hz=25.0, multi_day=multi)
    same = [(tmp_path / str(m) / "data" / "raw" / "study" / "s01.cwa").read_bytes()
            for m in (False, True)]
    assert same[0] == same[1]
    text = {m: regs[m].read_text() for m in regs}
    s01 = {m: text[m][text[m].index("[patients.s01]"):].split("[patients.m01]")[0].strip()
           for m in text}
    assert s01[False] == s01[True]
    reg = load_registry(regs[True])
    assert sorted(reg.patients) == ["m01", "m02", "s01"]
    for pid in ("m01", "m02"):
        e = reg.patient(pid)
        assert e.regimen == {"supine_days": 2.0, "upright_allowance_min_per_hour": 10.0,
                             "within_deg": 30.0}
        assert e.removed - e.surgery_end == pd.Timedelta(days=2)
    assert "regimen" not in tomllib.loads(text[True])["patients"]["s01"]
    t2 = Truth.load(reg.patient("m02").truth)
    assert _ward_h(t2, t2.t_s[-1]) == pytest.approx(30.0, abs=0.01)


@pytest.mark.parametrize("argv, needle", [
    (["demo", "--days", "2", "--study", "1"], "--days 2: not with --study"),
    (["demo", "--days", "2", "--hours", "30"], "--hours 30: not with --days 2"),
    (["demo", "--days", "0"], "--days 0"),
    (["simulate", "cube", "--days", "2"], "--days 2: only for `eits simulate patient`"),
])
def test_days_arguments_are_checked(argv, needle, capsys, tmp_path):
    assert main([*argv, "--raw-dir", str(tmp_path)] if argv[0] == "demo" else argv) == 2
    assert needle in capsys.readouterr().err


def test_simulate_patient_days(tmp_path, capsys):
    out = tmp_path / "p.cwa"
    assert main(["simulate", "patient", str(out), "--days", "2", "--fs", "12.5",
                 "--set", "battery_h=30"]) == 0
    truth = Truth.load(tmp_path / "p.truth.npz")
    assert truth.params["adherence_decline_per_day"] > 0  # the multi-day patient's
    assert _ward_h(truth, truth.t_s[-1]) == pytest.approx(30.0, abs=0.01)
    assert "battery empty" in set(truth.events.kind)


def test_days_demo_writes_the_patient_and_its_registry(tmp_path, monkeypatch):
    """``eits demo --days 3`` (here at 12.5 Hz): the patient re-taped on day 3, noted in its
    entry with the 3-day regimen; a registry that is not the demo's is never replaced, and
    nothing is written then."""
    import eits.simulate.study as study
    from eits import fsutil
    from eits.config import load_registry

    real = study.multi_day_params
    monkeypatch.setattr(study, "multi_day_params",
                        lambda days, **kw: real(days, **{**kw, "fs_hz": 12.5}))
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("EITS_REGISTRY", str(tmp_path / "none.toml"))
    raw = tmp_path / "data" / "raw"
    assert main(["demo", "--days", "3", "--raw-dir", str(raw)]) == 0
    path = tmp_path / "data" / "days" / "patients.toml"
    e = load_registry(path).patient("demo-3d")
    assert e.regimen == {"supine_days": 3.0, "upright_allowance_min_per_hour": 10.0,
                         "within_deg": 30.0}
    assert len(e.remounts) == 1 and 48 <= (e.remounts[0] - e.surgery_end) / pd.Timedelta(
        hours=1) < 72
    assert Path(e.recording) == raw / "days" / "demo_3d.cwa" and Path(e.truth).exists()
    cwa_sha = fsutil.file_sha256(raw / "days" / "demo_3d.cwa")
    path.write_text("# a person's registry\n")  # no longer the demo's own: never replaced
    assert main(["demo", "--days", "3", "--raw-dir", str(raw)]) == 2
    assert path.read_text() == "# a person's registry\n"
    assert fsutil.file_sha256(raw / "days" / "demo_3d.cwa") == cwa_sha  # refused first


def test_a_patient_written_a_chunk_at_a_time_is_its_whole_simulation(tmp_path):
    """write_patient (days in bounded memory, issue 24) sends each chunk of samples to the
    file as it is made: the .cwa and the truth (still runs, times) are those of
    write_simulation of the whole simulation, byte for byte, over 2 chunks of 2^20
    samples."""
    from eits.simulate import SensorErrors
    from eits.simulate.patient import write_patient

    p, e = _two_days(12.5), SensorErrors.random(np.random.default_rng(3))
    whole = write_simulation(simulate_patient(p, e, seed=4), tmp_path / "whole.cwa")
    parts = write_patient(tmp_path / "parts.cwa", p, e, seed=4)
    assert Truth.load(parts[1]).t_s.size > 2**20  # (at 12.5 Hz the truth has every sample)
    for a, b in zip(whole, parts, strict=True):
        assert a.read_bytes() == b.read_bytes(), b.name


def test_days_demo_of_a_part_day_at_200_hz(tmp_path):
    """The AX6's capacity is 4.6 days at 200 Hz: make_days_demo takes part days and a rate
    (here 2.5 days at 6.25 Hz) and the regimen's days apart from them."""
    from eits.config import load_registry
    from eits.simulate.study import make_days_demo

    reg = make_days_demo(tmp_path / "data" / "raw", 2.5, fs_hz=6.25, supine_days=5,
                         registry=tmp_path / "data" / "patients.toml")
    e = load_registry(reg).patient("demo-2.5d")
    assert e.regimen["supine_days"] == 5.0 and Path(e.recording).name == "demo_2.5d.cwa"
    assert (e.sensor_removed - e.surgery_end) == pd.Timedelta(days=2.5)
    t = Truth.load(e.truth)
    assert t.params["fs_hz"] == 6.25
