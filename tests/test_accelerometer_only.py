"""Recordings without a gyroscope (AX3, an AX6 with its gyroscope off, ActiGraph, GENEActiv,
an OmGui CSV): still periods, the nod and the gravity form from the accelerometer alone, a
report without the pages that need a gyroscope, and a study row for each format."""

from __future__ import annotations

import dataclasses
import os
import shutil
import warnings

import numpy as np
import pandas as pd
import pytest
from conftest import real_file

from eits import pipeline
from eits.config import load_registry
from eits.epochs import gravity_table
from eits.io import DeviceInfo, Recording
from eits.stationary import StationaryParams, detect


def _turning(rate_dps: float, *, seconds: float = 60.0, fs: float = 100.0,
             noise_g: float = 0.0) -> Recording:
    """Gravity turning about head x at ``rate_dps`` (no gyroscope)."""
    n = int(seconds * fs)
    t = 1.7e9 + np.arange(n) / fs
    a = np.radians(rate_dps) * (t - t[0])
    acc = np.stack([np.zeros(n), np.sin(a), np.cos(a)], axis=1)
    acc += np.random.default_rng(0).normal(0, noise_g, acc.shape)
    dev = DeviceInfo(device_id=1, session_id=0, hardware_type=0, hardware="AX3", firmware=45,
                     fs_nominal_hz=fs, acc_range_g=8.0, gyr_range_dps=None)
    nb = -(-n // 120)
    blocks = pd.DataFrame({"sample_start": np.arange(nb) * 120, "sample_count": 120,
                           "temp_c": np.full(nb, 33.0)})
    return Recording(t, acc.astype(np.float32), None, blocks, pd.DataFrame(), dev)


def test_a_slow_turn_is_not_still_without_a_gyroscope():
    """A turn of 3 deg/s moves gravity by 1.5 deg in a window, under the scatter limit: only
    the turn of gravity's direction (the gyroscope's absolute limit, in deg/s) tells it."""
    p = StationaryParams()
    assert len(detect(_turning(3.0), p)) == 0
    still = detect(_turning(0.5), p)
    assert len(still) == 1 and still["duration_s"].iloc[0] > 55
    assert still[["gyr_x_dps", "gyr_y_dps", "gyr_z_dps"]].isna().all().all()  # no rate


def test_an_accelerometer_noisier_than_the_limit_still_finds_its_rest():
    """At rest with 7 mg per axis (12 mg over three, an AX3's quietest windows), the limit
    follows the recording's own noise floor."""
    rest = _turning(0.0, noise_g=0.007)
    assert len(detect(rest, StationaryParams())) == 1
    assert len(detect(rest, StationaryParams(acc_noise_factor=0.0))) == 0


def test_the_noise_floor_ignores_a_stuck_stretch_and_is_capped():
    """A flat (stuck) 2 % of the samples does not pull the floor to zero, and a vibration
    of 40 mg per axis sets no floor of its own (the limit stays at acc_std_max_g)."""
    rest = _turning(0.0, noise_g=0.007)
    acc = rest.acc_g.copy()
    acc[1000:1120] = acc[1000]  # 2 % of the minute, stuck
    still = detect(rest.replace(acc_g=acc), StationaryParams())
    assert still["duration_s"].max() > 55
    shaking = _turning(0.0, noise_g=0.04)
    assert len(detect(shaking, StationaryParams())) == 0


@pytest.mark.parametrize("rate_dps", [2.0, 10.0, 40.0])
def test_gravity_speed_is_the_turn_rate(rate_dps):
    ep = gravity_table(_turning(rate_dps, seconds=20.0), 1.0)
    assert ep["speed_dps"].iloc[2:-2].to_numpy() == pytest.approx(rate_dps, rel=0.02)
    assert ep[["zref_x", "zref_y", "zref_z"]].isna().all().all()  # no heading: no thesis form


@pytest.fixture(scope="module")
def both(tmp_path_factory):
    """One simulated 2 h patient written twice: the AX6 as recorded (p6) and with its
    gyroscope off (p3, the same accelerometer samples), both processed."""
    from eits.calibration import estimate_from_cube
    from eits.io import read_cwa
    from eits.simulate import (
        PatientParams,
        SensorErrors,
        simulate_cube,
        simulate_patient,
        write_simulation,
    )

    root = tmp_path_factory.mktemp("acc_only")
    raw = root / "data" / "raw"
    e = SensorErrors.random(np.random.default_rng(41))
    write_simulation(simulate_cube(e, seed=42, device_id=4331), raw / "cube.cwa")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        estimate_from_cube(read_cwa(raw / "cube.cwa")).calibration.save(root / "data" / "sensors")
    p = PatientParams(duration_h=2.0, start="2026-03-02 22:40:00", removal_h=1.8,
                      after_removal_h=0.2)
    sim = simulate_patient(p, e, seed=43, device_id=4331)
    write_simulation(sim, raw / "p6.cwa")
    acc = dataclasses.replace(sim, recording=sim.recording.replace(
        gyr_dps=None, device=dataclasses.replace(sim.recording.device, gyr_range_dps=None)))
    write_simulation(acc, raw / "p3.cwa")
    entry = ('sensor = 4331\nsurgery_end = "2026-03-02T22:40:00"\n'
             'sensor_removed = "2026-03-03T00:28:00"\noperated_eye = "right"\n')
    (root / "data" / "patients.toml").write_text(
        f'[sensors."4331"]\ncube_recording = "data/raw/cube.cwa"\n\n'
        f'[patients.p6]\nrecording = "data/raw/p6.cwa"\n{entry}\n'
        f'[patients.p3]\nrecording = "data/raw/p3.cwa"\n{entry}')
    reg = load_registry(root / "data" / "patients.toml")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return {k: pipeline.process(k, registry=reg, cache=False) for k in ("p6", "p3")}


def test_without_a_gyroscope_the_gravity_form_matches(both):
    """The same head with and without the gyroscope: the same mount (from the nod gravity
    shows), the same time within 30 deg and sector histogram to a fraction of a point."""
    from eits.posture import sector_histogram

    g, a = both["p6"], both["p3"]
    assert g.has_gyroscope and not a.has_gyroscope
    assert a.qc["drift_model"] == pipeline.NO_GYRO_MODEL and a.model_table.empty
    assert a.alignment["method"] == "gravity + nod"
    qa, qg = np.array(a.alignment["q_mount"]), np.array(g.alignment["q_mount"])
    assert np.degrees(2 * np.arccos(min(1.0, abs(qa @ qg)))) < 1.0
    sg, sa = g.summary(), a.summary()
    assert abs(sa["compliance_all_pct"] - sg["compliance_all_pct"]) < 0.5
    assert abs(sa["worn_h"] - sg["worn_h"]) < 0.05
    hg, ha = (sector_histogram(r.posture().df["direction_deg"], r.posture().df["tilt_deg"])
              for r in (g, a))
    assert 0.5 * np.abs(hg / hg.sum() - ha / ha.sum()).sum() < 0.01
    assert a.epochs[["zref_x", "zref_y", "zref_z"]].isna().all().all()
    assert a.posture().df["thesis_direction_deg"].isna().all()
    with pytest.raises(ValueError, match="no gyroscope"):
        a.signals()


@pytest.fixture(scope="module")
def real_study(tmp_path_factory):
    """A study of real accelerometer-only files, one of each format: an AX3 .cwa, an
    ActiGraph .gt3x, a GENEActiv .bin and an OmGui CSV. They were not worn on a head, so
    each entry names a still window as its bed calibration, as the error without one says."""
    files = {"ax3": ("ax3_sample.cwa", 51888, "2020-02-12T09:03:38", "[153.7, 158.7]"),
             "gt3x": ("actigraph_neo.gt3x", 1277369470, "2021-12-20T11:55:00", None),
             "genea": ("gnactv_sample.bin", 51386, "2019-05-21T16:16:44", "[0.0, 5.0]"),
             "csv": ("ax3_testfile.csv", 0, "2019-02-26T10:55:06", "[63.4, 68.4]")}
    root = tmp_path_factory.mktemp("real_acc_only")
    (root / "data" / "raw").mkdir(parents=True)
    text = ""
    for pid, (name, sensor, end, bed) in files.items():
        shutil.copy(real_file(name), root / "data" / "raw" / name)
        text += (f'[sensors."{sensor}"]\n\n[patients.{pid}]\nrecording = "data/raw/{name}"\n'
                 f'sensor = {sensor}\nsurgery_end = "{end}"\noperated_eye = "left"\n'
                 + (f"bed_calibration_s = {bed}\n" if bed else "") + "\n")
    (root / "data" / "patients.toml").write_text(text)
    from eits import study

    old = os.environ.get("EITS_REGISTRY")
    os.environ["EITS_REGISTRY"] = str(root / "data" / "patients.toml")
    try:
        reg = load_registry(root / "data" / "patients.toml")
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            run = study.run_study(reg, params=study.StudyParams(jobs=2), progress=False)
    finally:
        if old is None:
            os.environ.pop("EITS_REGISTRY")
        else:
            os.environ["EITS_REGISTRY"] = old
    return root, run, files


def test_every_format_gives_a_report_and_a_study_row(real_study):
    from eits.reporting.index import NO_GYRO_PAGES

    root, run, files = real_study
    t = pd.read_csv(root / "reports" / "study" / "patients.csv").set_index("patient")
    assert sorted(t.index) == sorted(files)
    assert (t["status"] == "ok").all(), t["error"].to_dict()
    assert (t["drift_model"] == pipeline.NO_GYRO_MODEL).all()
    assert t["compliance_all_pct"].between(0, 100).all()
    for pid in files:
        folder = root / "reports" / pid
        assert (folder / "04_head_posture.html").exists()
        assert not (folder / "02_stationary_periods.html").exists()
        assert not (folder / "03_drift_correction.html").exists()
        index = (folder / "index.html").read_text()
        assert NO_GYRO_PAGES.split(":")[0] in index and "no gyroscope" in index
        assert 'href="03_drift_correction.html"' not in index
        for export in ("epochs.csv", "episodes.csv", "summary.json", "periods.csv"):
            assert (folder / export).exists()
    assert (root / "reports" / "study" / "index.html").exists()


def test_eits_simulate_writes_an_accelerometer_only_patient(tmp_path):
    from eits.cli import main
    from eits.io import read_recording

    out = tmp_path / "acc.cwa"
    assert main(["simulate", "patient", str(out), "--hours", "0.05", "--fs", "25",
                 "--accelerometer-only"]) == 0
    rec = read_recording(out)
    assert rec.gyr_dps is None and rec.device.hardware == "AX6"
    assert rec.n_samples == pytest.approx(0.05 * 3600 * 25, rel=0.05)


@pytest.fixture(scope="module", params=[25.0, 100.0], ids=["25Hz", "100Hz"])
def ax3_noise_day(request, tmp_path_factory):
    """A 3.5 h accelerometer-only day with an AX3's noise (5.6 mg per axis): 30 min on the
    bedside table from 1.2 h, re-taped without a bed calibration, taken off at 3 h; no
    sensor_removed and no off_head in the registry (both must be found)."""
    from eits.simulate import PatientParams, SensorErrors, Truth, simulate_patient
    from eits.simulate.truth import write_simulation

    fs = request.param
    root = tmp_path_factory.mktemp(f"ax3noise{int(fs)}")
    raw = root / "data" / "raw"
    p = PatientParams(duration_h=3.5, start="2026-03-02 21:00:00", removal_h=3.0,
                      after_removal_h=0.5, fs_hz=fs, off_head_spells=((1.2, 0.5, "table"),),
                      toilet_visits=0)
    sim = simulate_patient(p, SensorErrors(acc_noise_g=0.0056), seed=61, device_id=4351,
                           gyroscope=False)
    write_simulation(sim, raw / "a.cwa")
    (root / "data" / "patients.toml").write_text(
        '[sensors."4351"]\n\n[patients.a]\nrecording = "data/raw/a.cwa"\nsensor = 4351\n'
        'surgery_end = "2026-03-02T21:00:00"\noperated_eye = "left"\n')
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        res = pipeline.process("a", registry=load_registry(root / "data" / "patients.toml"),
                               cache=False)
    return res, Truth.load(raw / "a.truth.npz")


def test_an_ax3s_noise_still_finds_the_table_and_the_retaping(ax3_noise_day):
    """Without a gyroscope the worn-window rule's speed test (tuned on a gyroscope's rate)
    once found no still stretch at an AX3's noise: off-head time and the re-taping after it
    went unseen and compliance was computed with the wrong mount."""
    from eits.epochs import truth_epochs
    from eits.posture import tilt_deg

    res, truth = ax3_noise_day
    ep = res.posture()
    st = truth.states()
    spell = st[st.status == "off head"].iloc[0]
    a, b = (pd.Timestamp(x, unit="s") for x in (spell.t_start_s, spell.t_end_s))
    covered = sum(max(pd.Timedelta(0), min(b, r.end) - max(a, r.start)).total_seconds()
                  for r in ep.spells.itertuples())
    assert covered >= 0.8 * (b - a).total_seconds()
    back = spell.t_end_s - truth.t0_epoch_s
    assert any(abs(m["start_s"] - back) <= 600 for m in res.alignment["mounts"][1:])
    df = ep.df
    tr = truth_epochs(truth, float(df["t_s"].iloc[0]), len(df), ep.epoch_s)
    worn = (tr["true_status"].astype(str).to_numpy() == "worn") & tr["valid"].to_numpy(bool)
    true_pct = 100 * np.mean(tilt_deg(tr.loc[worn, ["up_x", "up_y", "up_z"]].to_numpy()) < 30)
    assert abs(res.summary()["compliance_all_pct"] - true_pct) < 2.0
