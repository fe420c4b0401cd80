"""Re-taped mounts: one sensor-to-head rotation per taping (eits.frames.mount_stretches)."""

from __future__ import annotations

import warnings

import numpy as np
import pandas as pd
import pytest

from eits.calibration import apply, estimate_from_cube
from eits.frames import (
    MountStretch,
    bed_alignment,
    mount_stretches,
    stretch_starts,
    to_head_frame,
    to_head_frame_stretches,
)
from eits.io import read_cwa
from eits.orientation import qconj, qmul, rotate, rotvec
from eits.simulate import PatientParams, SensorErrors, simulate_cube, simulate_patient
from eits.simulate.truth import write_simulation
from eits.stationary import detect

ERR = SensorErrors.random(np.random.default_rng(31))


def day(bed: bool) -> PatientParams:
    return PatientParams(duration_h=1.0, fs_hz=100.0, checkup_h=0.25, toilet_visits=0,
                         meal_clock_h=(), bed_moves=0, off_head_spells=((0.3, 0.15),),
                         mount_max_deg=25.0, remount_bed_calibration=bed)


def angle_deg(q1, q2):
    return float(np.degrees(np.linalg.norm(rotvec(qmul(q1, qconj(q2))))))


@pytest.fixture(scope="module")
def cal(tmp_path_factory):
    d = tmp_path_factory.mktemp("cube")
    write_simulation(simulate_cube(ERR, seed=2), d / "cube.cwa")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return estimate_from_cube(read_cwa(d / "cube.cwa")).calibration


def _simulated(tmp_path_factory, cal, bed: bool, seed: int):
    d = tmp_path_factory.mktemp(f"remount{int(bed)}")
    sim = simulate_patient(day(bed), ERR, seed=seed)
    write_simulation(sim, d / "p.cwa")
    rec = apply(read_cwa(d / "p.cwa"), cal)
    st = sim.truth.states()
    t_remount = st[(st.status == "worn") & (st["mount"] == 1)].t_start_s.iloc[0]
    return rec, sim.truth, float(t_remount - rec.t_s[0])


@pytest.fixture(scope="module")
def retaped(tmp_path_factory, cal):
    return _simulated(tmp_path_factory, cal, True, 7)


@pytest.fixture(scope="module")
def retaped_no_bed(tmp_path_factory, cal):
    return _simulated(tmp_path_factory, cal, False, 8)


def calibration_defined_mount(truth, k: int, window_s, t0_s: float) -> np.ndarray:
    """The mount a bed calibration defines: head z along gravity in its still window, head
    x along the true head x (the nod axis) made orthogonal to it. The simulator holds the
    head at the exact reference in the first calibration, but re-tapes with the head at a
    random supine rest (a few deg of tilt), which such a calibration cannot see."""
    from scipy.spatial.transform import Rotation

    sel = (truth.t_s >= t0_s + window_s[0]) & (truth.t_s <= t0_s + window_s[1])
    q = truth.q_head[sel].astype(np.float64)
    up = rotate(qconj(q[len(q) // 2]), np.array([0.0, 0.0, 1.0]))  # head frame
    r = Rotation.from_quat(truth.mounts[k], scalar_first=True).as_matrix()  # sensor -> head
    z = r.T @ up
    x = r.T @ np.array([1.0, 0.0, 0.0])
    x = (x - (x @ z) * z) / np.linalg.norm(x - (x @ z) * z)
    q_def = Rotation.from_matrix(np.vstack([x, np.cross(z, x), z])).as_quat(scalar_first=True)
    return q_def, float(np.degrees(np.arccos(np.clip(up[2], -1, 1))))


def _up_error_deg(rec_head, truth, a_s: float, b_s: float) -> np.ndarray:
    """Angle between the head-frame gravity and the true upward direction (head frame) in
    the still periods of [a_s, b_s)."""
    t = rec_head.t_s - rec_head.t_s[0]
    i0, i1 = (int(x) for x in np.searchsorted(t, [a_s, b_s]))
    periods = detect(rec_head.select(i0, i1))
    periods = periods[periods.duration_s >= 5]
    assert len(periods) >= 3
    out = []
    for r in periods.itertuples():
        g = rec_head.acc_g[i0 + r.start:i0 + r.stop].astype(np.float64).mean(axis=0)
        mid = rec_head.t_s[i0 + (r.start + r.stop) // 2]
        q = truth.q_head[np.argmin(np.abs(truth.t_s - mid))].astype(np.float64)
        up = rotate(qconj(q / np.linalg.norm(q)), np.array([0.0, 0.0, 1.0]))
        out.append(np.degrees(np.arccos(np.clip(g @ up / np.linalg.norm(g), -1, 1))))
    return np.asarray(out)


def test_each_mount_recovered_within_2_deg(retaped):
    rec, truth, remount_s = retaped
    stretches = mount_stretches(rec, [remount_s], surgery_s=0.0)
    assert [s.method for s in stretches] == ["bed calibration"] * 2
    assert all(isinstance(s, MountStretch) and s.certain for s in stretches)
    assert stretches[0].stop_s == stretches[1].start_s == remount_s
    assert angle_deg(stretches[0].q_mount, truth.mounts[0]) < 1.0
    for k, s in enumerate(stretches):
        q_def, tilt = calibration_defined_mount(truth, k, s.info["still_window_s"], rec.t_s[0])
        assert angle_deg(s.q_mount, q_def) < 1.0
        # against the true mount: off by the head's own tilt in that calibration only
        assert angle_deg(s.q_mount, truth.mounts[k]) < tilt + 1.0
    # the two tapings really differ: one mount for the day would be wrong after the spell
    assert angle_deg(truth.mounts[0], truth.mounts[1]) > 3.0
    assert stretches[1].info["angle_to_previous_deg"] == pytest.approx(
        angle_deg(truth.mounts[0], truth.mounts[1]), abs=5.0)
    assert stretches[1].info["still_window_s"][0] >= remount_s
    assert "gravity_spread_deg" in stretches[1].info and "nod_planarity" in stretches[1].info
    d = stretches[1].as_dict()
    assert d["method"] == "bed calibration" and len(d["q_mount"]) == 4


def test_retaped_stretch_aligned_with_its_own_mount(retaped):
    rec, truth, remount_s = retaped
    stretches = mount_stretches(rec, [remount_s])
    head = to_head_frame_stretches(rec, stretches, inplace=False)
    assert head.history[-1] == "head frame (2 mounts)" and head.acc_g is not rec.acc_g
    end = stretches[1].stop_s - 60
    err = _up_error_deg(head, truth, remount_s + 60, end)
    # right up to the head's own tilt in the re-taping's calibration (which defines supine)
    _, tilt = calibration_defined_mount(truth, 1, stretches[1].info["still_window_s"],
                                        rec.t_s[0])
    assert np.median(err) < tilt + 1.0
    # with the first mount only, posture after the re-taping is off by the mount change
    one = to_head_frame(rec, stretches[0].q_mount)
    assert np.median(_up_error_deg(one, truth, remount_s + 60, end)) > np.median(err) + 3.0
    # before the re-taping both agree
    np.testing.assert_array_equal(head.acc_g[:1000], one.acc_g[:1000])


def test_without_a_bed_calibration_the_mount_is_estimated(retaped_no_bed):
    rec, truth, remount_s = retaped_no_bed
    stretches = mount_stretches(rec, [remount_s])
    s = stretches[1]
    assert s.method == "estimated from the stretch" and not s.certain
    assert "not found" in s.info["bed_calibration"]
    assert s.info["supine_share"] >= 0.3
    # head z from the dominant (supine) posture: the supine rest is within a few deg of z
    z_est = rotate(qconj(s.q_mount), np.array([0.0, 0.0, 1.0]))
    z_true = rotate(qconj(truth.mounts[1]), np.array([0.0, 0.0, 1.0]))
    assert np.degrees(np.arccos(np.clip(z_est @ z_true, -1, 1))) < 6.0
    head = to_head_frame_stretches(rec, stretches, inplace=False)
    err = _up_error_deg(head, truth, remount_s + 60, s.stop_s - 60)
    assert np.median(err) < 6.0


def test_registry_times_and_edge_cases(retaped):
    rec, _, remount_s = retaped
    clock = pd.to_datetime(rec.t_s[0] + remount_s, unit="s")
    assert stretch_starts(rec, [clock])[0] == pytest.approx(remount_s, abs=1e-3)
    # no re-taping: one stretch, the same mount as bed_alignment
    only = mount_stretches(rec, [])
    q, _ = bed_alignment(rec)
    # the same window, found as a checked calibration (its edges to the sample)
    assert len(only) == 1 and angle_deg(only[0].q_mount, q) < 1e-3
    # re-tapings before the end of surgery or after the recording are ignored
    assert len(mount_stretches(rec, [-5.0, 1e9])) == 1
    with pytest.raises(ValueError, match="no mount stretches"):
        to_head_frame_stretches(rec, [])


@pytest.mark.parametrize("noted_late_s", [-90.0, 50.0])
def test_remount_noted_early_or_late(retaped, noted_late_s):
    """A re-taping noted 90 s early (the sensor still on the pillow) or 50 s late (in the
    middle of the nod): the still window on the pillow is no calibration, the re-taping's is,
    and the stretch starts at it."""
    rec, truth, remount_s = retaped
    stretches = mount_stretches(rec, [remount_s + noted_late_s])
    s = stretches[1]
    assert s.method == "bed calibration", s.info
    assert abs(s.info["still_window_s"][0] - remount_s) < 5.0
    assert s.start_s == pytest.approx(min(remount_s + noted_late_s, s.info["still_window_s"][0]))
    assert stretches[0].stop_s == s.start_s
    q_def, _ = calibration_defined_mount(truth, 1, s.info["still_window_s"], rec.t_s[0])
    assert angle_deg(s.q_mount, q_def) < 1.0
