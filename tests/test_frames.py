"""Sensor-to-head alignment from the bed calibration of simulated patients."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from eits.calibration import apply, estimate_from_cube
from eits.frames import AlignmentError, FrameParams, bed_alignment, to_head_frame
from eits.io import read_cwa
from eits.orientation import qconj, qmul, rotvec
from eits.simulate import (
    PatientParams,
    SensorErrors,
    simulate_cube,
    simulate_patient,
    write_simulation,
)

SHORT = PatientParams(duration_h=0.15, checkup_h=0.08)


def angle_deg(q1, q2):
    return float(np.degrees(np.linalg.norm(rotvec(qmul(q1, qconj(q2))))))


@pytest.fixture(scope="module", params=[0, 1, 2])
def patient(request, tmp_path_factory):
    seed = request.param
    e = SensorErrors.random(np.random.default_rng(100 + seed))
    d = tmp_path_factory.mktemp(f"p{seed}")
    write_simulation(simulate_cube(e, seed=seed), d / "cube.cwa")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        cal = estimate_from_cube(read_cwa(d / "cube.cwa")).calibration
    sim = simulate_patient(SHORT, e, seed=seed)
    write_simulation(sim, d / "p.cwa")
    return apply(read_cwa(d / "p.cwa"), cal), sim


def test_mount_recovered_within_1_deg(patient):
    rec, sim = patient
    q, info = bed_alignment(rec)
    assert info["method"] == "gravity + nod"
    assert angle_deg(q, sim.truth.q_mount) < 1.0
    assert info["mount_angle_deg"] == pytest.approx(
        np.degrees(np.linalg.norm(rotvec(sim.truth.q_mount))), abs=1.0)
    assert info["nod_amplitude_deg"] > 20 and info["gravity_spread_deg"] < 1


def test_configured_windows_and_head_frame(patient):
    rec, sim = patient
    p = sim.truth.params
    q, info = bed_alignment(rec, still_s=(2.0, p["calib_still_s"] - 2),
                            nod_s=(p["calib_still_s"] - 1, p["calib_still_s"] + 11))
    assert angle_deg(q, sim.truth.q_mount) < 1.0
    head = to_head_frame(rec, q)
    g = head.acc_g[200 : int(30 * rec.fs_hz)].astype(float).mean(axis=0)
    np.testing.assert_allclose(g / np.linalg.norm(g), [0, 0, 1], atol=2e-3)  # supine: +z up
    assert head.history[-1] == "head frame"


def test_without_nod_falls_back_to_axis_map(patient):
    rec, sim = patient
    p = sim.truth.params
    q, info = bed_alignment(rec, still_s=(2.0, p["calib_still_s"] - 2), nod_s=(2.0, 10.0))
    assert info["method"].startswith("gravity + nominal axis map")
    # z is still right: the error is only the mount's rotation about head z
    from eits.orientation import rotate
    z_est = rotate(qconj(q), [0, 0, 1.0])
    z_true = rotate(qconj(sim.truth.q_mount), [0, 0, 1.0])
    assert np.degrees(np.arccos(np.clip(z_est @ z_true, -1, 1))) < 1.0


def test_no_still_window_is_a_clear_error(patient):
    rec, _ = patient
    moving = rec.replace(gyr_dps=rec.gyr_dps + np.float32(5) * np.sin(
        np.arange(rec.n_samples, dtype=np.float32)[:, None] / 20))
    with pytest.raises(AlignmentError, match="bed_calibration_s"):
        bed_alignment(moving, FrameParams(search_s=60))
    with pytest.raises(ValueError, match="axis_map entry"):
        bed_alignment(rec, FrameParams(axis_map=("w", "y", "z")), nod_s=(2.0, 10.0))
