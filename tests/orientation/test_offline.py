"""Offline (forward-backward) orientation: known answers, gating, segments, bad input,
parameters, and the real BROAD trial against its optical truth."""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from eits.orientation import (
    OfflineParams,
    from_rotvec,
    offline_orientation,
    qconj,
    qmul,
    rotate,
)
from eits.orientation.madgwick import madgwick_recording

BROAD = Path(__file__).parents[3] / "shared" / "data" / "broad-dev"
Z = np.array([0.0, 0.0, 1.0])
FS = 200.0


def tilt_err_deg(q_est, q_true):
    """Angle between the estimated and the true up direction in the body frame, deg."""
    u1 = rotate(qconj(np.asarray(q_est, float)), Z)
    u2 = rotate(qconj(np.asarray(q_true, float)), Z)
    return np.degrees(np.arccos(np.clip(np.sum(u1 * u2, axis=1), -1.0, 1.0)))


def heading_deg(q):
    q = np.asarray(q, float)
    return np.degrees(2 * np.arctan2(q[:, 3], q[:, 0]))


def specific_force(q_true, lin_ref_g=None):
    """Accelerometer (g, body frame) of orientation q_true: up (+1 g) plus linear acc."""
    f = np.tile(Z, (len(q_true), 1))
    if lin_ref_g is not None:
        f = f + lin_ref_g
    return rotate(qconj(q_true), f)


def test_static_tilt_is_exact():
    n = int(60 * FS)
    t = np.arange(n) / FS
    q_true = np.tile(from_rotvec(np.radians([30.0, -20.0, 0.0])), (n, 1))
    acc = specific_force(q_true)
    gyr = np.zeros((n, 3))
    q = offline_orientation(acc, gyr, t, out_dtype=np.float64)
    assert tilt_err_deg(q, q_true).max() < 1e-5  # noise-free: exact to rounding
    # with AX6-like noise (2.5 mg, 0.1 deg/s): the average over the low-pass
    rng = np.random.default_rng(1)
    q = offline_orientation(acc + rng.normal(0, 0.0025, acc.shape),
                            rng.normal(0, 0.1, gyr.shape), t)
    assert q.dtype == np.float32
    assert tilt_err_deg(q, q_true).max() < 0.05


@pytest.mark.parametrize("axis", [0, 2])
def test_constant_rate_integrates_exactly(axis):
    """20 deg/s for 30 s about the vertical (heading only) or about x (the nod: gravity
    turns in the body frame): the estimate follows the true rotation."""
    n = int(30 * FS)
    t = np.arange(n) / FS
    rate = np.zeros(3)
    rate[axis] = 20.0
    q_true = from_rotvec(np.radians(np.outer(t, rate)))
    acc = specific_force(q_true)
    gyr = np.tile(rate, (n, 1))
    q = offline_orientation(acc, gyr, t, out_dtype=np.float64)
    err = np.degrees(np.linalg.norm(
        2 * np.arctan2(np.linalg.norm(qmul(q, qconj(q_true))[:, 1:], axis=1),
                       np.abs(qmul(q, qconj(q_true))[:, 0]))[:, None], axis=1))
    assert err.max() < 1e-4  # whole rotation: 600 deg, error < 1e-4 deg
    if axis == 2:
        assert np.unwrap(np.radians(heading_deg(q)))[-1] == pytest.approx(
            np.radians(20.0 * t[-1]), abs=1e-8)


def test_constant_linear_acceleration_bound_and_gating():
    """A level, still sensor pushed with 0.2 g horizontally for 1 s (its velocity changes
    by 2 m/s and stays: an unbalanced acceleration). The zero-phase low-pass (kernel peak
    1/(4 tau) per unit area) bounds the tilt by a T / (4 tau) rad = 1.43 deg (tau 2 s);
    Madgwick (beta 0.033: 2 beta = 0.066 rad/s of tilt) reaches 3.8 deg. The acceleration
    gate (0.01 g) weighs the samples of norm 1.02 g by 0.2: tilt under a quarter of the
    bound."""
    n = int(60 * FS)
    t = np.arange(n) / FS
    q_true = np.tile([1.0, 0.0, 0.0, 0.0], (n, 1))
    lin = np.zeros((n, 3))
    a_g, dur_s = 0.2, 1.0
    lin[(t >= 30.0) & (t < 30.0 + dur_s), 0] = a_g
    acc = specific_force(q_true, lin)
    gyr = np.zeros((n, 3))
    seg = pd.DataFrame({"start": [0], "stop": [n]})
    e_off = tilt_err_deg(offline_orientation(acc, gyr, t, seg), q_true).max()
    e_mad = tilt_err_deg(madgwick_recording(acc, gyr, t, seg, 0.033), q_true).max()
    bound = np.degrees(a_g * dur_s / (4 * OfflineParams().tau_acc_s))
    assert 0.9 * bound < e_off < bound
    assert e_mad > 2 * e_off
    e_gate = tilt_err_deg(offline_orientation(acc, gyr, t, seg, OfflineParams(gate_g=0.01)),
                          q_true).max()
    assert e_gate < 0.25 * bound


def test_balanced_linear_acceleration_averages_out():
    """To and fro of a tilted sensor (x = A (1 - cos 2 pi f t), 0.2 g peak, 1 Hz, 10 s):
    the velocity A w sin(w t) has no mean, so the inertial-frame average removes the
    linear acceleration; Madgwick follows it."""
    n = int(60 * FS)
    t = np.arange(n) / FS
    q_true = np.tile(from_rotvec(np.radians([10.0, 5.0, 0.0])), (n, 1))
    lin = np.zeros((n, 3))
    shake = (t >= 25.0) & (t < 35.0)
    lin[shake, 0] = 0.2 * np.cos(2 * np.pi * 1.0 * (t[shake] - 25.0))
    acc = specific_force(q_true, lin)
    gyr = np.zeros((n, 3))
    q = offline_orientation(acc, gyr, t)
    e_mad = tilt_err_deg(madgwick_recording(acc, gyr, t, pd.DataFrame(
        {"start": [0], "stop": [n]}), 0.033), q_true).max()
    e_off = tilt_err_deg(q, q_true).max()
    assert e_off < 0.05
    assert e_mad > 10 * e_off


def test_segments_restart_and_keep_heading():
    n = 2000
    t = np.arange(n) / FS
    t[1000:] += 3600.0  # one hour gap
    q_true = np.tile([1.0, 0.0, 0.0, 0.0], (n, 1))
    acc = specific_force(q_true)
    acc[1000:] = [0.0, np.sin(0.3), np.cos(0.3)]  # tilted after the gap
    gyr = np.zeros((n, 3))
    gyr[:1000, 2] = 9.0  # 45 deg of heading before the gap
    seg = pd.DataFrame({"start": [0, 1000], "stop": [1000, n]})
    q = offline_orientation(acc, gyr, t, seg, out_dtype=np.float64)
    # no integration across the gap; the new tilt from the accelerometer, heading kept
    np.testing.assert_allclose(rotate(qconj(q[1000:]), Z), acc[1000:], atol=1e-6)
    assert heading_deg(q[[999]])[0] == pytest.approx(9.0 * (999 / FS), abs=1e-6)
    twist = heading_deg(q[1000:])
    assert np.abs(twist - heading_deg(q[[999]])[0]).max() < 1e-6
    # the zero-phase low-pass does not carry the new tilt back across the gap
    assert tilt_err_deg(q[:1000], q_true[:1000]).max() < 1e-5


def test_bad_samples_are_held_over():
    n = 4000
    t = np.arange(n) / FS
    q_true = from_rotvec(np.radians(np.outer(t, [0.0, 0.0, 10.0])))
    acc = specific_force(q_true)
    gyr = np.tile([0.0, 0.0, 10.0], (n, 1))
    acc[1000:1100] = np.nan  # no accelerometer: weight 0
    acc[2000:2100] = 0.0
    gyr[3000] = np.nan  # no gyroscope: not integrated
    t_bad = t.copy()
    t_bad[3500] = t_bad[3499]  # time not increasing: not integrated
    q = offline_orientation(acc, gyr, t_bad, out_dtype=np.float64)
    assert np.isfinite(q).all()
    assert tilt_err_deg(q, q_true).max() < 1e-5
    # the NaN gyro loses its step of 0.05 deg; the repeated time only moves a step on
    h = np.unwrap(np.radians(heading_deg(q)))
    assert np.degrees(h[-1]) == pytest.approx(10.0 * t[-1] - 10.0 / FS, abs=1e-6)


def test_parameters_are_checked():
    with pytest.raises(TypeError):
        OfflineParams(tau_acc=3.0)  # misspelt
    with pytest.raises(KeyError, match="tau_acc"):
        OfflineParams.from_dict({"tau_acc": 3.0})
    assert OfflineParams.from_dict({"tau_acc_s": 3.0}).tau_acc_s == 3.0
    with pytest.raises(ValueError, match="tau_acc_s"):
        OfflineParams(tau_acc_s=0.0)
    with pytest.raises(ValueError, match="gate_g"):
        OfflineParams(gate_g=-1.0)
    with pytest.raises(ValueError, match="do not match"):
        offline_orientation(np.zeros((5, 3)), np.zeros((4, 3)), np.arange(5.0))
    with pytest.raises(ValueError, match="segment"):
        offline_orientation(np.ones((5, 3)), np.zeros((5, 3)), np.arange(5.0),
                            pd.DataFrame({"start": [0], "stop": [9]}))
    assert offline_orientation(np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0)).shape == (0, 4)


def test_simulated_patient_tilt_better_than_madgwick():
    from eits.simulate import PatientParams, simulate_patient

    sim = simulate_patient(PatientParams(duration_h=0.15, checkup_h=0.08), seed=4,
                           keep_full=True)
    r = sim.recording
    # the true bias removed, as a perfect drift model would
    gyr = r.gyr_dps - sim.truth.bias_at(r.t_s)
    q_off = offline_orientation(r.acc_g, gyr, r.t_s, r.segments)
    q_mad = madgwick_recording(r.acc_g, gyr, r.t_s, r.segments, 0.033)
    # uncalibrated accelerometer offsets (up to 50 mg) bias both: compare their spread
    e_off = tilt_err_deg(q_off, sim.q_sensor)
    e_mad = tilt_err_deg(q_mad, sim.q_sensor)
    assert np.percentile(e_off, 99) - np.median(e_off) < \
        np.percentile(e_mad, 99) - np.median(e_mad)


def _broad_score(q, z):
    """Inclination and heading RMSE (deg) over the movement (the trials' README)."""
    qt = z["quat"].astype(float)
    ok = np.all(np.isfinite(qt), axis=1)
    mov = z["movement"].astype(bool)
    inc = tilt_err_deg(q[ok], qt[ok])
    d = qmul(np.asarray(q, float), qconj(qt))
    h = 2 * np.arctan2(d[:, 3], d[:, 0])
    t = z["t_s"]
    t0 = t[np.argmax(mov)]
    rest = (t >= t0 - 5) & (t < t0) & ok
    h = np.degrees(np.angle(np.exp(1j * (h - np.angle(np.mean(np.exp(1j * h[rest])))))))
    return (float(np.sqrt(np.mean(inc[mov[ok]] ** 2))),
            float(np.sqrt(np.mean(h[mov & ok] ** 2))))


@pytest.mark.skipif(not (BROAD / "10_undisturbed_slow_translation_A.cwa").exists(),
                    reason=f"BROAD trials not in {BROAD}")
def test_broad_translation_trial_against_optical_truth():
    """Trial 10 (translations with rotations): measured 0.240 deg inclination and 2.04 deg
    heading RMSE (VQF offline 0.242 / 2.04, Madgwick 1.11 / 1.53 after the same drift
    correction); tolerance 0.30 / 2.3 deg."""
    from eits import drift, stationary
    from eits.io import read_cwa

    trial = BROAD / "10_undisturbed_slow_translation_A"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        rec = read_cwa(trial.with_suffix(".cwa"))
        rec = drift.correct(rec, drift.fit("temperature_interp", rec, stationary.detect(rec)))
    z = dict(np.load(trial.with_suffix(".truth.npz")))
    inc, head = _broad_score(offline_orientation(rec.acc_g, rec.gyr_dps, rec.t_s,
                                                 rec.segments), z)
    assert inc < 0.30
    assert head < 2.3
    inc_mad, _ = _broad_score(madgwick_recording(rec.acc_g, rec.gyr_dps, rec.t_s,
                                                 rec.segments, 0.033), z)
    assert inc < inc_mad / 3


def test_compiled_fast_math_matches_interpreted_kernels():
    """The kernels are compiled with fast-math flags (FMA, reassociation, reciprocals):
    they agree with the same code run by the Python interpreter (strict IEEE)."""
    from eits.orientation import offline as off

    rng = np.random.default_rng(3)
    n = 3000
    t = np.arange(n) / FS + rng.normal(0, 1e-4, n)
    rate = np.radians(np.outer(np.sin(np.arange(n) / 300.0), [40.0, -25.0, 60.0]))
    q_true = from_rotvec(np.cumsum(rate, 0) / FS)  # any orientations: inputs only
    acc = specific_force(q_true) + rng.normal(0, 0.01, (n, 3))
    gyr = np.degrees(rate) + rng.normal(0, 0.1, (n, 3))
    acc[500] = np.nan
    q = offline_orientation(acc, gyr, t, out_dtype=np.float64,
                            params=OfflineParams(gate_g=0.2))
    ref = np.empty((n, 4))
    q0 = off.acc_to_q(np.nanmean(acc[:100], axis=0))  # the start: first still_s of acc
    m = int(10 * 2.0 * FS) + 2
    state = np.r_[q0, off._start_state.py_func(acc[:m], gyr[:m], t[:m], q0, 2.0, 0.2)]
    off._forward.py_func(acc, gyr, t, np.nan, state, 2.0, 0.2, ref)
    back = off._end_state.py_func(state, ref[-1])
    off._backward.py_func(gyr, t, np.nan, np.nan, back, 2.0, ref)
    half = -np.arctan2(back[13], back[10])
    off._turn_heading.py_func(ref, np.cos(half), np.sin(half), 0, len(ref))
    assert np.abs(q - ref).max() < 1e-9


def test_uncorrected_bias_tilt_stays_exact():
    """A still sensor rolled 20 deg, with an uncorrected bias of 0.5 deg/s about y for
    10 min: the gyro frame turns by 300 deg, gravity in it by as much. The symmetric
    low-pass follows the steady turn without lag (0.011 deg: the average of a vector on
    a cone points slightly towards its axis), the sequential correction stays continuous,
    and both ends start the filters in the steady state of a ramp (without that, 0.7 and
    1.9 deg of error in the first and last seconds)."""
    n = int(600 * FS)
    t = np.arange(n) / FS
    q_true = np.tile(from_rotvec(np.radians([20.0, 0.0, 0.0])), (n, 1))
    acc = specific_force(q_true)
    gyr = np.tile([0.0, 0.5, 0.0], (n, 1))
    q = offline_orientation(acc, gyr, t, out_dtype=np.float64)
    e = tilt_err_deg(q, q_true)
    assert np.isfinite(q).all()
    assert e.max() < 0.02
