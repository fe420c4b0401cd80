"""Every step at the rates the devices a study brings record at (25-400 Hz): windows are in
seconds, not samples, so one simulated hour of a living head gives the same result at each,
with and without the gyroscope."""

from __future__ import annotations

import dataclasses
import warnings

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from eits import pipeline, posture
from eits.config import load_registry
from eits.epochs import truth_epochs

RATES = (25.0, 50.0, 100.0, 200.0, 400.0)


@pytest.fixture(scope="module")
def results(tmp_path_factory):
    """One 1 h patient (the same scene and seed) simulated at each rate, processed with its
    gyroscope and without (``<rate>`` and ``<rate>a``), with the truth."""
    from eits.simulate import PatientParams, SensorErrors, Truth, simulate_patient
    from eits.simulate.truth import write_simulation

    root = tmp_path_factory.mktemp("rates")
    raw = root / "data" / "raw"
    text = '[sensors."4341"]\n\n'
    truths = {}
    for fs in RATES:
        p = PatientParams(duration_h=1.0, start="2026-03-02 22:40:00", removal_h=0.9,
                          after_removal_h=0.1, fs_hz=fs, toilet_visits=0)
        sim = simulate_patient(p, SensorErrors(), seed=51, device_id=4341)
        name = f"r{int(fs)}"
        write_simulation(sim, raw / f"{name}.cwa")
        acc = dataclasses.replace(sim, recording=sim.recording.replace(
            gyr_dps=None, device=dataclasses.replace(sim.recording.device, gyr_range_dps=None)))
        write_simulation(acc, raw / f"{name}a.cwa")
        truths[fs] = Truth.load(raw / f"{name}.truth.npz")
        for pid in (name, f"{name}a"):
            text += (f'[patients.{pid}]\nrecording = "data/raw/{pid}.cwa"\nsensor = 4341\n'
                     'surgery_end = "2026-03-02T22:40:00"\nsensor_removed = '
                     '"2026-03-02T23:34:00"\noperated_eye = "left"\n\n')
    (root / "data" / "patients.toml").write_text(text)
    reg = load_registry(root / "data" / "patients.toml")
    from eits.params import PipelineParams

    params = PipelineParams(allow_uncalibrated=True)
    out = {}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for fs in RATES:
            for pid in (f"r{int(fs)}", f"r{int(fs)}a"):
                out[pid] = pipeline.process(pid, registry=reg, cache=False, params=params)
    return out, truths


def _within30_truth(res, truth) -> tuple[float, float]:
    ep = res.posture()
    df = ep.df
    tr = truth_epochs(truth, float(df["t_s"].iloc[0]), len(df), ep.epoch_s)
    worn = (tr["true_status"].astype(str).to_numpy() == "worn") & tr["valid"].to_numpy(bool)
    up = tr.loc[worn, ["up_x", "up_y", "up_z"]].to_numpy(np.float64)
    return 100 * float(np.mean(posture.tilt_deg(up) < 30)), worn.sum() * ep.epoch_s / 3600


@pytest.mark.parametrize("fs", RATES)
@pytest.mark.parametrize("gyro", [True, False], ids=["gyro", "acc-only"])
def test_every_rate_gives_the_truths_posture(results, fs, gyro):
    out, truths = results
    res = out[f"r{int(fs)}" + ("" if gyro else "a")]
    truth = truths[fs]
    assert res.has_gyroscope is gyro
    assert res.qc["fs_hz"] == pytest.approx(fs, rel=0.03)
    assert res.alignment["method"] == "gravity + nod"
    # the mount from the bed calibration, against the truth's first mount
    q = Rotation.from_quat(res.alignment["q_mount"], scalar_first=True)
    true = Rotation.from_quat(truth.mounts[0], scalar_first=True)
    assert np.degrees((q * true.inv()).magnitude()) < 2.0
    s = res.summary()
    within, worn_h = _within30_truth(res, truth)
    assert abs(s["compliance_all_pct"] - within) < 1.0
    assert abs(s["worn_h"] - worn_h) < 2 / 60
    if gyro:  # still periods on the breathing head, a drift model fitted on them
        assert res.qc["periods"]["used"] >= 5
        assert res.qc["drift_model"] == res.params["drift_model"]
