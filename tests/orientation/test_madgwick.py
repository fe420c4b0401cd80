"""Madgwick against ahrs, Euler angles, bad input, VQF/Fusion adapters."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from ahrs.common.orientation import acc2q
from ahrs.filters import Madgwick
from conftest import real_file

from eits.io import CwaWarning, read_cwa
from eits.orientation import from_rotvec, qconj, qmul, rotate, rotvec
from eits.orientation.adapters import fusion_orientation, vqf_orientation
from eits.orientation.euler import euler, wrap_deg
from eits.orientation.madgwick import acc_to_q, madgwick, madgwick_recording
from eits.simulate import PatientParams, simulate_patient


def ahrs_reference(acc, gyr_dps, t, beta, q0):
    f = Madgwick(gain=beta)
    q = np.zeros((len(t), 4))
    q[0] = q0
    for k in range(1, len(t)):
        q[k] = f.updateIMU(q[k - 1], gyr_dps[k] * np.pi / 180, acc[k], dt=t[k] - t[k - 1])
    return q


@pytest.fixture(scope="module")
def sim():
    return simulate_patient(PatientParams(duration_h=0.15, checkup_h=0.08), seed=4,
                            keep_full=True)


@pytest.mark.parametrize("name", ["ax6_sample.cwa", "ax6_testfile.cwa"])
def test_matches_ahrs_on_real_recording(name):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", CwaWarning)
        rec = read_cwa(real_file(name))
    n = 4000
    acc, gyr, t = rec.acc_g[:n].astype(float), rec.gyr_dps[:n].astype(float), rec.t_s[:n]
    q0 = acc2q(acc[0])
    np.testing.assert_allclose(acc_to_q(acc[0]), q0, atol=1e-15)
    ref = ahrs_reference(acc, gyr, t, 0.1, q0)
    ours = madgwick(acc, gyr, t, beta=0.1, ahrs_compat=True)  # q0 default: acc2q(acc[0])
    assert np.abs(ours - ref).max() < 1e-9
    assert np.abs(np.diff(t)).std() > 0  # real, uneven time steps were used


def test_matches_ahrs_on_simulated_recording(sim):
    r = sim.recording
    sl = slice(20_000, 26_000)  # the nod and the move to rest
    acc, gyr, t = r.acc_g[sl].astype(float), r.gyr_dps[sl].astype(float), r.t_s[sl]
    q0 = acc2q(acc[0])
    ref = ahrs_reference(acc, gyr, t, 0.033, q0)
    assert np.abs(madgwick(acc, gyr, t, 0.033, q0) - ref).max() < 1e-9


def test_float32_output_and_tilt_against_truth(sim):
    r = sim.recording
    q = madgwick(r.acc_g, r.gyr_dps, r.t_s, out_dtype=np.float32)
    assert q.dtype == np.float32
    up_est = rotate(qconj(q.astype(float)), [0, 0, 1.0])
    up_true = rotate(qconj(sim.q_sensor), [0, 0, 1.0])
    err = np.degrees(np.arccos(np.clip((up_est * up_true).sum(axis=1), -1, 1)))
    assert np.median(err) < 4  # uncalibrated accelerometer offsets of up to 50 mg


def test_bad_input_is_defined():
    n = 400
    t = np.arange(n) / 100.0
    acc = np.tile([0.0, 0.0, 1.0], (n, 1))
    gyr = np.tile([0.0, 0.0, 10.0], (n, 1))  # 10 deg/s about z
    q_ok = madgwick(acc, gyr, t)
    acc_nan = acc.copy()
    acc_nan[100] = np.nan
    q = madgwick(acc_nan, gyr, t)
    np.testing.assert_array_equal(q[100], q[99])  # NaN sample skipped
    assert np.isfinite(q).all()
    t_bad = t.copy()
    t_bad[200] = t_bad[199]  # time not increasing
    q = madgwick(acc, gyr, t_bad)
    np.testing.assert_array_equal(q[200], q[199])
    acc0 = acc.copy()
    acc0[300:] = 0.0  # zero norm: gyro only, still integrates
    q = madgwick(acc0, gyr, t)
    yaw = np.degrees(2 * np.arctan2(q[:, 3], q[:, 0]))
    assert yaw[-1] == pytest.approx(np.degrees(2 * np.arctan2(q_ok[-1, 3], q_ok[-1, 0])), abs=1e-6)
    assert yaw[-1] == pytest.approx(10 * t[-1], abs=0.01)


def test_restart_after_gap_keeps_heading():
    import pandas as pd

    n = 1000
    t = np.arange(n) / 100.0
    t[500:] += 3600.0  # one hour gap
    acc = np.tile([0.0, 0.0, 1.0], (n, 1))
    acc[500:] = [0.0, np.sin(0.3), np.cos(0.3)]  # tilted after the gap
    gyr = np.zeros((n, 3))
    gyr[:500, 2] = 9.0  # 45 deg of heading before the gap
    seg = pd.DataFrame({"start": [0, 500], "stop": [500, n]})
    q = madgwick_recording(acc, gyr, t, seg, out_dtype=np.float64)
    # no integration across the gap, heading kept, tilt taken from the accelerometer
    up = rotate(qconj(q[500]), [0, 0, 1.0])
    np.testing.assert_allclose(up, acc[500], atol=1e-6)
    yaw_before = 2 * np.arctan2(q[499, 3], q[499, 0])
    twist = 2 * np.arctan2(q[500, 3], q[500, 0])
    assert np.degrees(abs(twist - yaw_before)) < 1.0


def test_euler_naming_sequence_and_wrap():
    q = from_rotvec(np.radians([[30, 0, 0], [0, 20, 0], [0, 0, 170], [0, 0, -190]]))
    rpy = euler(q)
    np.testing.assert_allclose(rpy[0], [30, 0, 0], atol=1e-9)  # roll about x: nodding
    np.testing.assert_allclose(rpy[1], [0, 20, 0], atol=1e-9)  # pitch about y
    np.testing.assert_allclose(rpy[2], [0, 0, 170], atol=1e-9)  # yaw about z
    np.testing.assert_allclose(rpy[3], [0, 0, 170], atol=1e-9)  # wrapped
    assert wrap_deg(-180.0) == 180.0
    # intrinsic ZYX: R = Rz(yaw) Ry(pitch) Rx(roll)
    qz, qy, qx = (from_rotvec(np.radians(v)) for v in ([0, 0, 40], [0, 15, 0], [25, 0, 0]))
    np.testing.assert_allclose(euler(qmul(qz, qmul(qy, qx))[None])[0], [25, 15, 40], atol=1e-9)
    # unwrap: a steady turn through 180 stays continuous
    turn = from_rotvec(np.radians(np.column_stack([np.zeros(50), np.zeros(50),
                                                   np.linspace(150, 250, 50)])))
    np.testing.assert_allclose(euler(turn, unwrap=True)[:, 2], np.linspace(150, 250, 50),
                               atol=1e-6)
    assert euler(turn)[-1, 2] == pytest.approx(-110)


@pytest.mark.parametrize("adapter", ["vqf", "vqf_offline", "fusion"])
def test_adapters_share_the_convention(sim, adapter):
    r = sim.recording
    f = {"vqf": lambda: vqf_orientation(r.acc_g, r.gyr_dps, r.t_s),
         "vqf_offline": lambda: vqf_orientation(r.acc_g, r.gyr_dps, r.t_s, offline=True),
         "fusion": lambda: fusion_orientation(r.acc_g, r.gyr_dps, r.t_s)}[adapter]
    q = f()
    assert q.shape == (r.n_samples, 4)
    up_est = rotate(qconj(q), [0, 0, 1.0])
    up_true = rotate(qconj(sim.q_sensor), [0, 0, 1.0])
    err = np.degrees(np.arccos(np.clip((up_est * up_true).sum(axis=1), -1, 1)))
    assert np.median(err[2000:]) < 4
    # heading changes agree with the truth over the first minute (about +-5 deg)
    k = int(60 * r.fs_hz)
    d_est = np.degrees(np.linalg.norm(rotvec(qmul(qconj(q[2000]), q[k]))))
    d_true = np.degrees(np.linalg.norm(rotvec(qmul(qconj(sim.q_sensor[2000]), sim.q_sensor[k]))))
    assert d_est == pytest.approx(d_true, abs=5)
