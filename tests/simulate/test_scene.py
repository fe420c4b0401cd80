"""Simulated recordings: truth consistency, sensor errors, round trip, determinism."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from eits.io import read_cwa
from eits.orientation.quaternion import from_rotvec, qconj, qmul, rotate, rotvec
from eits.simulate import (
    POSTURES,
    PatientParams,
    SensorErrors,
    Truth,
    simulate_bench,
    simulate_cube,
    simulate_patient,
    write_simulation,
)

SHORT = PatientParams(duration_h=2.0, start="2026-03-02 22:15:00", checkup_h=0.6,
                      toilet_visits=1, side_turns_per_h_day=3, side_turns_per_h_night=3)


@pytest.fixture(scope="module")
def sim():
    return simulate_patient(SHORT, seed=3, keep_full=True)


@pytest.fixture(scope="module")
def sim_files(sim, tmp_path_factory):
    path = tmp_path_factory.mktemp("sim") / "p.cwa"
    cwa, truth = write_simulation(sim, path)
    return read_cwa(cwa), Truth.load(truth)


def cumulative_product(q0, deltas):
    """q0 * d0 * d1 * ... as a parallel prefix product (Hillis-Steele), float64."""
    x = np.vstack([q0[None], deltas])
    d = 1
    while d < len(x):
        x[d:] = qmul(x[:-d], x[d:])
        d *= 2
    return x


def angle_between(q1, q2):
    return np.linalg.norm(rotvec(qmul(qconj(q1), q2)), axis=-1)


def test_integrating_true_gyro_reproduces_orientation(sim):
    t = sim.recording.t_s
    w = sim.gyr_true_dps[:-1] * np.pi / 180
    deltas = from_rotvec(w * np.diff(t)[:, None])
    q = cumulative_product(sim.q_sensor[0], deltas)
    err = angle_between(q, sim.q_sensor)
    assert err.max() < 1e-6  # rad, after 1.4 M steps
    # and the stored truth (head frame, 10 Hz, float32) is the same orientation
    k = np.searchsorted(t, sim.truth.t_s)
    q_head = qmul(sim.q_sensor[k], qconj(sim.truth.q_mount))
    assert angle_between(q_head, sim.truth.q_head.astype(float)).max() < 1e-6


def test_still_accelerometer_is_gravity_plus_errors(sim, sim_files):
    rec, truth = sim_files
    e = truth.errors
    still = truth.still.sort_values("stop", key=lambda s: s - truth.still.start).iloc[-5:]
    for row in still.itertuples():  # still but breathing: gravity sample by sample
        sl = slice(row.start, row.stop)
        g_sensor = rotate(qconj(sim.q_sensor[sl]), np.array([0.0, 0.0, 1.0]))
        expected = g_sensor * np.array(e.acc_scale) + np.array(e.acc_offset_g)
        n = row.stop - row.start
        tol = 4 * e.acc_noise_g / np.sqrt(n) + 0.5 / 4096
        resid = rec.acc_g[sl].astype(float) - expected
        np.testing.assert_allclose(resid.mean(axis=0), 0.0, atol=tol)
        assert np.std(resid, axis=0) == pytest.approx(
            np.full(3, np.hypot(e.acc_noise_g, 1 / 4096 / np.sqrt(12))), rel=0.1)


def test_sensor_errors_recovered_from_still_stretches(sim, sim_files):
    rec, truth = sim_files
    e = truth.errors
    long = truth.still[truth.still.stop - truth.still.start > 200 * 60]
    assert len(long) >= 5
    means, temps = [], []
    g = e.gyr_matrix()
    for row in long.itertuples():
        sl = slice(row.start + 200, row.stop - 200)
        # still but breathing: the measured rate less the true one is bias and noise
        resid = rec.gyr_dps[sl].astype(float) - sim.gyr_true_dps[sl] @ g.T
        means.append(resid.mean(axis=0))
        temps.append(np.interp(rec.t_s[sl], truth.bias_t_s, truth.temp_c).mean())
        # the mean still gyro is the true bias (white noise averages out)
        np.testing.assert_allclose(means[-1], truth.bias_at(rec.t_s[sl]).mean(axis=0),
                                   atol=0.01)
        sd = resid.std(axis=0)
        expect_sd = np.hypot(e.gyr_noise_dps_per_sqrt_hz * np.sqrt(200), 1 / 32.768 / np.sqrt(12))
        np.testing.assert_allclose(sd, expect_sd, rtol=0.1)
    # bias = b0 + k (T - T_ref): least squares over the still periods
    a = np.column_stack([np.ones(len(temps)), np.array(temps) - e.temp_ref_c])
    coef = np.linalg.lstsq(a, np.array(means), rcond=None)[0]
    np.testing.assert_allclose(coef[1], e.gyr_temp_coeff_dps_per_c, atol=0.01)
    np.testing.assert_allclose(coef[0], e.gyr_bias_dps, atol=0.1)
    # effective rate is the configured one
    assert rec.fs_hz == pytest.approx(200 * (1 + e.fs_rel_error), rel=2 * e.fs_drift_rel)


def test_accelerometer_offset_and_scale_recovered_from_postures(sim, sim_files):
    rec, truth = sim_files
    rows = []
    for row in truth.still[truth.still.stop - truth.still.start > 400].itertuples():
        g = rotate(qconj(sim.q_sensor[row.start]), np.array([0.0, 0.0, 1.0]))
        rows.append((g, rec.acc_g[row.start : row.stop].astype(float).mean(axis=0)))
    g = np.array([r[0] for r in rows])
    m = np.array([r[1] for r in rows])
    for ax in range(3):  # m = s * g + o, per axis
        s, o = np.polyfit(g[:, ax], m[:, ax], 1)
        assert s == pytest.approx(truth.errors.acc_scale[ax], abs=2e-3)
        assert o == pytest.approx(truth.errors.acc_offset_g[ax], abs=1e-3)


def test_round_trip_through_the_reader(sim, sim_files):
    rec, _ = sim_files
    src = sim.recording
    assert rec.n_samples == src.n_samples
    assert np.abs(rec.t_s - src.t_s).max() <= 1 / 32768
    np.testing.assert_array_equal(np.round(rec.acc_g * 4096),
                                  np.clip(np.round(src.acc_g * 4096), -32768, 32767))
    np.testing.assert_array_equal(np.round(rec.gyr_dps * 32.768),
                                  np.clip(np.round(src.gyr_dps * 32.768), -32768, 32767))
    np.testing.assert_allclose(rec.blocks["temp_c"], src.blocks["temp_c"], atol=75 / 256 / 2 + 1e-4)
    assert rec.qc["n_blocks_skipped"] == 0 and len(rec.qc["gaps"]) == 0


def test_patient_schedule_is_plausible(sim):
    tr = sim.truth
    t = sim.recording.t_s - sim.recording.t_s[0]
    first = tr.still.iloc[0]
    assert first.start == 0 and t[int(first.stop) - 1] >= 30  # supine, still >= 30 s
    mount_deg = np.degrees(np.linalg.norm(rotvec(tr.q_mount)))
    assert 3 <= mount_deg <= 20
    kinds = set(tr.events["kind"])
    assert {"checkup"} <= kinds and kinds & {"left", "right"}
    turns = tr.events[tr.events.kind.isin(["left", "right"])]
    assert turns["angle_deg"].between(30, 90).all()
    checkup = tr.events[tr.events.kind == "checkup"].iloc[0]
    assert checkup.t0_s == pytest.approx(0.6 * 3600)
    # upright during the check-up: gravity along head +y
    k = np.searchsorted(tr.t_s - tr.t_s[0], checkup.t0_s + 200)
    up_head = rotate(qconj(tr.q_head[k].astype(float)), np.array([0.0, 0.0, 1.0]))
    assert up_head[1] > 0.9
    assert POSTURES[tr.posture[int(checkup.t0_s) + 200]] == "upright"
    # a turn to the left puts the left ear (head +x) down: up is -x in the head frame
    left = tr.events[tr.events.kind == "left"]
    if len(left):
        e = left.iloc[0]
        k = np.searchsorted(tr.t_s - tr.t_s[0], 0.5 * (e.t0_s + e.t1_s))
        up_head = rotate(qconj(tr.q_head[k].astype(float)), np.array([0.0, 0.0, 1.0]))
        assert up_head[0] < -0.4
    # warming from room to skin temperature after taping
    assert tr.temp_c[0] < 23 and tr.temp_c[3000] > 30


def test_deterministic_for_a_seed():
    p = PatientParams(duration_h=0.2, checkup_h=0.1)
    a = simulate_patient(p, seed=5).recording
    b = simulate_patient(p, seed=5).recording
    c = simulate_patient(p, seed=6).recording
    np.testing.assert_array_equal(a.acc_g, b.acc_g)
    np.testing.assert_array_equal(a.gyr_dps, b.gyr_dps)
    assert not np.array_equal(a.gyr_dps[:1000], c.gyr_dps[:1000])


def test_sensor_errors_random_respects_ranges_and_keys():
    e = SensorErrors.random(np.random.default_rng(0))
    assert np.all(np.abs(e.gyr_bias_dps) <= 0.5)
    assert np.all((np.abs(e.gyr_temp_coeff_dps_per_c) >= 0.01)
                  & (np.abs(e.gyr_temp_coeff_dps_per_c) <= 0.05))
    assert np.all(np.abs(np.array(e.gyr_scale) - 1) <= 0.03)
    with pytest.raises(KeyError, match="gyro_bias"):
        SensorErrors.random(np.random.default_rng(0), gyro_bias=1)


def test_cube_protocol():
    sim = simulate_cube(seed=2, keep_full=True)
    ev = sim.truth.events
    rot = ev[ev.kind == "rotation"]
    assert list(rot.axis) == ["z", "z", "y", "y", "x", "x"]
    assert np.allclose(rot.angle_deg, [360, -360, 90, -90, 90, -90])
    assert np.allclose(rot.hand_angle_deg, rot.angle_deg, atol=8)
    assert not np.allclose(rot.hand_angle_deg, rot.angle_deg, atol=0.1)
    # the integrated true rate over each turn equals the hand's angle; with the hand's
    # correction before the next pause, the nominal angle
    t = sim.recording.t_s - sim.recording.t_s[0]
    ends = list(rot.t0_s.iloc[1:]) + [ev[ev.kind == "face"].t0_s.iloc[0] - 2.6]
    for r, nxt in zip(rot.itertuples(), ends, strict=True):
        ax = "xyz".index(r.axis)
        sl = (t >= r.t0_s - 0.5) & (t <= r.t1_s + 0.01)
        angle = np.sum(sim.gyr_true_dps[sl][:-1, ax] * np.diff(sim.recording.t_s[sl]))
        assert angle == pytest.approx(r.hand_angle_deg, abs=0.05)
        sl = (t >= r.t0_s - 0.5) & (t <= nxt - 0.5)
        angle = np.sum(sim.gyr_true_dps[sl][:-1, ax] * np.diff(sim.recording.t_s[sl]))
        assert angle == pytest.approx(r.angle_deg, abs=0.05)
    # six faces: each axis sees +1 g and -1 g
    g = sim.acc_true_g
    for ax in range(3):
        assert g[:, ax].max() > 0.99 and g[:, ax].min() < -0.99


def test_bench_reference_periods_every_hour():
    sim = simulate_bench(hours=2, seed=1)
    ref = sim.truth.events[sim.truth.events.kind == "reference"]
    assert len(ref) == 3
    np.testing.assert_allclose(ref.t0_s, [0, 3600, 7200], atol=1)
    assert np.allclose(ref.t1_s - ref.t0_s, 300)
    t = sim.truth.t_s - sim.truth.t_s[0]
    for r in ref.itertuples():
        q = sim.truth.q_head[(t > r.t0_s + 5) & (t < r.t1_s - 5)].astype(float)
        assert np.degrees(np.linalg.norm(rotvec(q), axis=1)).max() < 0.01


def test_truth_rows_read_from_the_file_equal_the_loaded_array(sim, tmp_path):
    """``Truth.load(rows_on_disk=True)``: ``q_head`` rows read from the .npz when asked
    (slices in order, overlapping by a row as truth_epochs reads them, backwards, past
    the end) are the loaded array's; anything but a row slice is refused."""
    from eits.epochs import truth_epochs

    _, truth_file = write_simulation(sim, tmp_path / "p.cwa")
    whole, lazy = Truth.load(truth_file), Truth.load(truth_file, rows_on_disk=True)
    q, rows = whole.q_head, lazy.q_head
    assert len(rows) == len(q) and rows.shape == q.shape and rows.dtype == q.dtype
    n = len(q)
    for a, b in [(0, 7), (6, 500), (499, 501), (3, 4), (n - 5, n + 10), (10, 10), (0, n)]:
        np.testing.assert_array_equal(rows[a:b], q[a:b])
    np.testing.assert_array_equal(np.asarray(rows, np.float64), q.astype(np.float64))
    with pytest.raises(TypeError, match="only rows"):
        rows[::2]
    t0 = float(whole.t_s[0])
    n_ep = int((whole.t_s[-1] - t0) // 1.0) + 1
    ea, eb = truth_epochs(whole, t0, n_ep), truth_epochs(lazy, t0, n_ep)
    pd.testing.assert_frame_equal(ea, eb)
