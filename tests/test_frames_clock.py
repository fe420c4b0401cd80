"""A clock that is off: the bed calibration found before the registered end of surgery, the
first mount checked as a re-taping's, a surgery end before the recording (issue 28)."""

from __future__ import annotations

import warnings

import numpy as np
import pandas as pd
from conftest import simulated_folder
from scipy.spatial.transform import Rotation

START = "2026-03-29 01:30:00"  # the spring daylight-saving night in Europe


def _run(root, surgery_end, entry=""):
    from eits.config import load_registry
    from eits.pipeline import process
    from eits.simulate import PatientParams, Truth

    p = PatientParams(duration_h=2.0, start=START, pre_surgery_h=1.5, surgery_min=40.0,
                      removal_h=2.0, fs_hz=50.0)
    reg = load_registry(simulated_folder(root, p, surgery_end=surgery_end, entry=entry))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        res = process("p", registry=reg, cache=False, progress=False)
    return res, Truth.load(root / "data" / "raw" / "p.truth.npz")


def test_a_ward_time_an_hour_late_finds_the_real_calibration_and_warns(tmp_path):
    late = pd.Timestamp(START) + pd.Timedelta(hours=1)  # written in the new local time
    res, truth = _run(tmp_path, late)
    assert any("60 min before the registered end of surgery" in w and "daylight" in w
               for w in res.warnings)
    q = res.alignment["mounts"][0]["q_mount"]
    err = (Rotation.from_quat(q, scalar_first=True)
           * Rotation.from_quat(truth.mounts[0], scalar_first=True).inv()).magnitude()
    assert np.degrees(err) < 2.0  # the real bed calibration, not a motion an hour later


def test_a_surgery_end_before_the_recording_is_said(tmp_path):
    early = pd.Timestamp(START) - pd.Timedelta(hours=2)  # 30 min before the recording starts
    res, _ = _run(tmp_path, early)
    assert any("before the recording starts" in w for w in res.warnings)


def test_a_registered_bed_calibration_still_checks_the_clock(tmp_path):
    """Third hostile pass: with ``bed_calibration_s`` given, a ward time an hour late was
    silent (the registered window was taken without the clock check)."""
    right, _ = _run(tmp_path / "a", None)
    assert not any("registered end of surgery" in w for w in right.warnings)
    a, b = right.alignment["still_window_s"]
    entry = f"bed_calibration_s = [{a:.1f}, {b:.1f}]"
    same, _ = _run(tmp_path / "b", None, entry)
    assert not any("registered end of surgery" in w for w in same.warnings)
    late = pd.Timestamp(START) + pd.Timedelta(hours=1)
    res, _ = _run(tmp_path / "c", late, entry)
    assert any("registered bed calibration" in w and "60 min before the registered end of "
               "surgery" in w for w in res.warnings)
