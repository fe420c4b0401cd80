"""Bias models: the thesis rules, NMNI, temperature, fallbacks; eq. 6 and errors vs truth."""

from __future__ import annotations

import warnings

import numpy as np
import pandas as pd
import pytest

from eits import drift
from eits.compare import score_models
from eits.evaluation import errors_against_truth, reference_table, rms, rmse_eq6
from eits.io import DeviceInfo, Recording
from eits.orientation import from_rotvec
from eits.simulate import simulate_bench
from eits.stationary import still_periods


def synthetic(bias_per_segment, still, fs=50.0, seg_s=60.0, temp=None):
    """Gyro = bias (per segment) + motion in the moving segments."""
    rng = np.random.default_rng(0)
    n_seg = len(bias_per_segment)
    m = int(seg_s * fs)
    gyr = np.vstack([np.tile(b, (m, 1)) for b in bias_per_segment]).astype(np.float32)
    gyr += rng.normal(0, 0.02, gyr.shape).astype(np.float32)
    for k, s in enumerate(still):
        if not s:
            gyr[k * m : (k + 1) * m] += (30 * np.sin(np.arange(m) / fs * 3))[:, None]
    n = n_seg * m
    acc = np.tile(np.float32([0, 0, 1]), (n, 1))
    t = 1.7e9 + np.arange(n) / fs
    nb = n // 40
    temps = np.full(nb, 30.0) if temp is None else np.interp(np.arange(nb), [0, nb], temp)
    blocks = pd.DataFrame({"sample_start": np.arange(nb) * 40, "sample_count": 40,
                           "temp_c": temps})
    segs = pd.DataFrame({"start": [0], "stop": [n], "t_start_s": [t[0]], "t_end_s": [t[-1]],
                         "n_samples": [n], "fs_hz": [fs]})
    dev = DeviceInfo(1, 1, 0x64, "AX6", 56, fs, 8.0, 1000.0)
    rec = Recording(t, acc, gyr, blocks, segs, dev)
    periods = pd.DataFrame({"start": [k * m for k, s in enumerate(still) if s],
                            "stop": [(k + 1) * m for k, s in enumerate(still) if s]})
    periods = detect_like(rec, periods)
    return rec, periods, m


def detect_like(rec, periods):
    from eits.stationary import _periods_table

    return _periods_table(rec, periods["start"].to_numpy(), periods["stop"].to_numpy())


B = [[0.1, 0.0, -0.2], [0.5, 0.0, 0.0], [0.3, 0.2, 0.1], [0.0, 0.0, 0.0], [0.7, -0.1, 0.2]]
STILL = [True, False, True, False, True]


def test_thesis_rule_between_periods_is_mean_of_neighbours():
    rec, periods, m = synthetic(B, STILL)
    model = drift.fit("linear_regression", rec, periods)
    b = drift.bias_series(rec, model)
    mid = slice(m + m // 2, m + m // 2 + 1)  # inside the first moving segment
    np.testing.assert_allclose(b[mid][0], 0.5 * (np.array(B[0]) + np.array(B[2])), atol=0.005)
    np.testing.assert_allclose(b[m // 2], B[0], atol=0.005)  # inside: the period's line
    alpha, beta = model.alpha_beta()
    assert alpha.shape == (3, 3) and beta.shape == (3, 3)
    assert np.abs(beta.to_numpy()).max() < 1e-3  # constant biases: no slope


def test_interpolated_and_nmni():
    rec, periods, m = synthetic(B, STILL)
    interp = drift.bias_series(rec, drift.fit("linear_interp", rec, periods))
    k = m + m // 2  # halfway between the end of period 0 and the start of period 2
    np.testing.assert_allclose(interp[k], 0.5 * (np.array(B[0]) + np.array(B[2])), atol=0.01)
    k = m + m // 4
    np.testing.assert_allclose(interp[k], 0.75 * np.array(B[0]) + 0.25 * np.array(B[2]),
                               atol=0.01)
    nm = drift.fit("nmni", rec, periods)
    b = drift.bias_series(rec, nm)
    np.testing.assert_allclose(b[m + 10], B[0], atol=0.005)  # causal: the last period's bias
    gyr, _ = drift.apply(rec, nm)
    assert np.all(gyr[: m] == 0) and np.all(gyr[2 * m : 3 * m] == 0)  # no motion, no integration
    assert np.abs(gyr[m : 2 * m]).max() > 1


def test_temperature_model_recovers_slope():
    slope = np.array([0.03, -0.02, 0.05])
    temps = np.linspace(22, 34, 9)
    bias = [0.1 + slope * (tc - 22) for tc in temps]
    still = [k % 2 == 0 for k in range(9)]
    rec, periods, m = synthetic(bias, still, temp=[22 - 0.7, 34 + 0.7])
    model = drift.fit("temperature", rec, periods)
    np.testing.assert_allclose(model.coef["c1_dps_per_c"], slope, atol=0.003)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # a well-posed fit warns about nothing
        drift.fit("temperature_interp", rec, periods)


def test_fallbacks_warn_and_are_recorded():
    rec, periods, m = synthetic(B, STILL)
    with pytest.warns(drift.DriftWarning, match="falling back to no drift correction"):
        model = drift.fit("nmni", rec, periods.iloc[0:0])
    assert model.warnings and np.all(drift.bias_series(rec, model) == 0)
    late = detect_like(rec, pd.DataFrame({"start": [4 * m], "stop": [5 * m]}))
    with pytest.warns(drift.DriftWarning, match=r"no still period in the first 0.03+ h"):
        drift.fit("nmni", rec, late, drift.DriftParams(first_hour_s=120))
    with pytest.warns(drift.DriftWarning, match="constant bias, no slope"):
        drift.fit("temperature", rec, periods)
    with pytest.raises(KeyError, match="unknown drift model 'kalman'"):
        drift.fit("kalman", rec, periods)


def test_slow_turn_periods_are_rejected():
    bias = [[0.1, 0.1, 0.1]] * 11
    still = [True] * 11
    bias[5] = [0.1, 0.1, 1.5]  # a slow smooth turn that passed the still test
    rec, periods, m = synthetic(bias, still)
    used, info = still_periods(rec, periods=periods)
    assert info["rejected"] == 1 and len(used) == 10
    assert not ((used.start < 6 * m) & (used.stop > 5 * m)).any()  # the turn is not used
    model = drift.fit("linear_interp", rec, used)
    assert len(model.table) == 10


def test_rmse_eq6_known_answer():
    q = np.tile(from_rotvec(np.radians([10.0, 0, 0])), (100, 1))
    ref = pd.DataFrame({"start": [0, 50], "stop": [50, 100], "t_start_s": [0.0, 1.0]})
    r = rmse_eq6(q, ref)
    np.testing.assert_allclose(r.loc["all", ["roll_deg", "pitch_deg", "yaw_deg"]].astype(float),
                               [10, 0, 0], atol=1e-9)
    assert r.loc["all", "sum_deg"] == pytest.approx(10)


def test_errors_against_truth_heading_and_tilt():
    class T:
        t_s = np.arange(0, 100.0, 0.1)
        q_head = np.tile([1.0, 0, 0, 0], (1000, 1))

    yaw = np.radians(np.linspace(0, 20, 1000))  # heading drifts to 20 deg
    q = np.column_stack([np.cos(yaw / 2), 0 * yaw, 0 * yaw, np.sin(yaw / 2)])
    e = errors_against_truth(q, T.t_s, T, align_s=1.0)
    assert e.heading_err_deg.iloc[-1] == pytest.approx(20, abs=0.1)
    assert rms(e.tilt_err_deg) < 1e-6
    tilt = from_rotvec(np.radians([[5.0, 0, 0]] * 1000))
    assert errors_against_truth(tilt, T.t_s, T).tilt_err_deg.mean() == pytest.approx(5)

    class Late(T):  # no head before the surgery: NaN truth first
        q_head = np.where(np.arange(1000)[:, None] < 200, np.nan, T.q_head)

    e = errors_against_truth(q, Late.t_s, Late, align_s=1.0)
    assert e.heading_err_deg.iloc[:200].isna().all()
    assert e.heading_err_deg.iloc[-1] == pytest.approx(20 - 4, abs=0.2)  # offset at 20 s


def test_scores_against_truth_in_slices_equal_the_whole_grid():
    """The bounded-memory scoring gives errors_against_truth's rows and RMS: to the last
    bit in one slice, within rounding in slices (the heading offset gathered across them:
    the worn truth starts mid-slice and its 30 s window spans slices)."""
    from eits.evaluation import scores_against_truth, truth_grid

    rng = np.random.default_rng(5)
    t_est = np.arange(0, 600.0, 0.01)  # a 100 Hz estimate, a 10 Hz truth

    class T:
        t_s = np.arange(0.05, 600.0, 0.1)
        q_head = from_rotvec(rng.normal(0, 0.3, (len(t_s), 3))).astype(np.float32)

    T.q_head[:1234] = np.nan  # no head on the sensor yet
    q = from_rotvec(rng.normal(0, 0.3, (len(t_est), 3)))
    k, conj = truth_grid(t_est, T)
    whole = errors_against_truth(q, t_est, T, grid=(k, conj))
    ref = {"heading_rms_deg": rms(whole.heading_err_deg), "tilt_rms_deg": rms(whole.tilt_err_deg)}
    one, s1 = scores_against_truth(lambda at: q[at], k, T, keep_every=3)
    assert one == ref  # one slice: the same sums
    pd.testing.assert_frame_equal(s1, whole.iloc[::3].reset_index(drop=True))
    for rows in (7, 100, 250):  # 25 s slices: the 30 s heading window spans two
        part, s = scores_against_truth(lambda at: q[at], k, T, keep_every=3, rows=rows)
        assert part.keys() == ref.keys()
        for name, v in ref.items():
            assert part[name] == pytest.approx(v, rel=1e-13)
        pd.testing.assert_frame_equal(s, s1)
    none = scores_against_truth(lambda at: q[at], k[:0], T)[0]
    assert np.isnan(none["heading_rms_deg"]) and np.isnan(none["tilt_rms_deg"])


def test_models_beat_calibrated_only_out_of_sample():
    sim = simulate_bench(hours=2, seed=3)
    from eits.calibration import SensorCalibration, apply

    e = sim.truth.errors
    cal = SensorCalibration.known(sim.recording.device.device_id, gyr_gain=e.gyr_scale, acc_offset_g=e.acc_offset_g,
                                  acc_gain=e.acc_scale, gyr_bias_dps=e.gyr_bias_dps)
    rec = apply(sim.recording, cal)
    periods, _ = still_periods(rec)
    ref = reference_table(rec, [[0, 5], [60, 65], [120, 125]])
    s = score_models(rec, periods, ref, models=["none", "linear_regression", "nmni"])
    pooled = s[s.period == "all"].set_index(["model", "scoring"])["sum_deg"]
    assert pooled[("linear_regression", "out-of-sample")] < 0.5 * pooled[("calibrated",
                                                                           "out-of-sample")]
    assert set(s.scoring) == {"in-sample", "out-of-sample"}


def test_eq6_unwraps_so_more_drift_never_scores_less():
    n = 20000
    ref = pd.DataFrame({"start": [n - 100], "stop": [n], "t_start_s": [0.0]})

    def drifting(total_deg):
        yaw = np.radians(np.linspace(0.0, total_deg, n))
        return from_rotvec(np.stack([np.zeros(n), np.zeros(n), yaw], axis=1))

    anchor = drifting(0.0)
    small = rmse_eq6(drifting(10.0), ref, anchor=anchor)
    full = rmse_eq6(drifting(360.0), ref, anchor=anchor)
    assert small.loc["all", "yaw_deg"] == pytest.approx(10.0, abs=0.5)
    assert full.loc["all", "yaw_deg"] == pytest.approx(360.0, abs=10)
    assert full.loc["all", "sum_deg"] > small.loc["all", "sum_deg"]
    # wrapped (no anchor) the 360 deg drift ends near 0 and scores below the 10 deg one
    assert rmse_eq6(drifting(360.0), ref).loc["all", "sum_deg"] < small.loc["all", "sum_deg"]


def test_eq6_relative_heading_ignores_the_shared_motion():
    rng = np.random.default_rng(1)
    n = 5000
    motion = from_rotvec(np.cumsum(rng.normal(0, 0.05, (n, 3)), axis=0))  # tumbles, winds
    drift_rot = from_rotvec(np.stack([np.zeros(n), np.zeros(n),
                                      np.radians(np.linspace(0, 400, n))], axis=1))
    from eits.evaluation import relative_heading_deg
    from eits.orientation.quaternion import qmul

    h = relative_heading_deg(qmul(drift_rot, motion), motion)
    assert h[-1] == pytest.approx(400.0, abs=1e-6)


@pytest.mark.parametrize("name", [m for m in drift.MODELS if m != "none"])
def test_in_place_correction_is_the_bias_series_to_the_last_bit(name):
    """correct(inplace) and corrected_rate subtract every model's bias in one compiled pass
    (two halves), without the bias series: the float32 values of ``gyr - bias_series``,
    NMNI zeros included."""
    slope = np.array([0.03, -0.02, 0.05])
    temps = np.linspace(22, 34, 9)
    bias = [0.1 + slope * (tc - 22) for tc in temps]
    rec, periods, _ = synthetic(bias, [k % 2 == 0 for k in range(9)], temp=[21.3, 34.7])
    model = drift.fit(name, rec, periods)
    expected, _ = drift.apply(rec, model)
    out = drift.correct(rec.replace(gyr_dps=rec.gyr_dps.copy()), model, inplace=True)
    assert np.array_equal(out.gyr_dps, expected)
    # the chain's corrected rate without the bias series: the same values, input untouched
    before = rec.gyr_dps.copy()
    assert np.array_equal(drift.corrected_rate(rec, model), expected)
    assert np.array_equal(rec.gyr_dps, before)


def test_since_start_indexes_and_searches_as_the_array():
    from eits._numeric import SinceStart

    t = 1.7e9 + np.cumsum(np.random.default_rng(3).uniform(0.004, 0.006, 50_000))
    rel, lazy = t - t[0], SinceStart(t)
    probe = np.r_[rel[[0, 1, 999, 49_999]], rel[77] + 1e-9, rel[78] - 1e-12, -1.0, 1e6]
    for side in ("left", "right"):
        assert np.array_equal(lazy.searchsorted(probe, side=side),
                              np.searchsorted(rel, probe, side=side))
    assert lazy.searchsorted(rel[5]) == np.searchsorted(rel, rel[5])
    assert np.array_equal(lazy[[3, 40_000]], rel[[3, 40_000]]) and lazy[-1] == rel[-1]


@pytest.mark.parametrize("name", drift.MODELS)
@pytest.mark.parametrize("step", [1, 7, 1000])
def test_bias_series_every_step_th_sample_is_the_full_series_decimated(name, step):
    """A figure's bias series (every step-th sample) without the 24 h series: exactly the
    full series decimated, for every model (period edges, lines, knots, temperature)."""
    slope = np.array([0.03, -0.02, 0.05])
    temps = np.linspace(22, 34, 9)
    bias = [0.1 + slope * (tc - 22) for tc in temps]
    rec, periods, _ = synthetic(bias, [k % 2 == 0 for k in range(9)], temp=[21.3, 34.7])
    model = drift.fit(name, rec, periods)
    full = drift.bias_series(rec, model)
    assert np.array_equal(drift.bias_series(rec, model, step=step), full[::step])
    assert np.ptp(full) > 0 or name == "none"  # a series that could differ


@pytest.mark.parametrize("name", [m for m in drift.MODELS if not m.startswith("temperature")])
def test_bias_series_of_a_recording_cut_short_is_the_full_series_cut(name):
    """The bench's out-of-sample orientation ends at its fold's last period: the model is
    fitted on the whole recording and its periods reach past the cut (the compiled lines
    must stop at the cut, as numpy's slices did). (The temperature models smooth the cut
    recording's own temperature, which differs near the cut.)"""
    bias = [np.array([0.1, -0.2, 0.3]) + 0.01 * k for k in range(9)]
    rec, periods, _ = synthetic(bias, [k % 2 == 0 for k in range(9)], temp=[21.3, 34.7])
    model = drift.fit(name, rec, periods)
    cut = int(periods["start"].iloc[4]) + 7  # inside a period
    head = rec.select(0, cut)
    assert np.array_equal(drift.bias_series(head, model), drift.bias_series(rec, model)[:cut])
    # and its corrected rate: the compiled pass cuts the periods and segments as numpy does
    expected = head.gyr_dps - drift.bias_series(rec, model)[:cut]
    drift._zero_periods(expected, model)  # (NMNI)
    assert np.array_equal(drift.corrected_rate(head, model), expected)


def _chunked(rec, chunk_samples, tmp_path=None):
    from eits.chunks import InMemory, OnDisk

    return InMemory(rec, chunk_samples) if tmp_path is None else \
        OnDisk.from_recording(tmp_path / f"c{chunk_samples}", rec, chunk_samples)


@pytest.mark.parametrize("name", drift.MODELS)
@pytest.mark.parametrize("chunk", [333, 1000])  # edges inside blocks (40) and periods (3000)
def test_chunked_correction_is_the_whole_to_the_last_bit(name, chunk):
    """On a Chunks each chunk is corrected with the whole recording's tables (time of
    sample 0, the blocks' smoothed temperature, the periods and knots): the same float32
    rate and bias series as the whole recording, in one chunk or many."""
    slope = np.array([0.03, -0.02, 0.05])
    temps = np.linspace(22, 34, 9)
    bias = [0.1 + slope * (tc - 22) for tc in temps]
    rec, periods, _ = synthetic(bias, [k % 2 == 0 for k in range(9)], temp=[21.3, 34.7])
    src = _chunked(rec, chunk)
    fits = drift.period_fits(rec, periods)
    pd.testing.assert_frame_equal(drift.period_fits(src, periods), fits)
    model = drift.fit(name, rec, periods, fits=fits)
    expected, full = drift.apply(rec, model)
    assert np.array_equal(drift.corrected_rate(src, model), expected)
    assert np.array_equal(drift.corrected_rate(src, model, 1234, 5678), expected[1234:5678])
    assert np.array_equal(drift.bias_series(src, model), full)
    assert np.array_equal(drift.bias_series(src, model, step=7), full[::7])
    acc, gyr, t = drift.corrected_read(src, model)(4000, 9001)
    assert np.array_equal(gyr, expected[4000:9001]) and np.array_equal(t, rec.t_s[4000:9001])
    # in place, chunk by chunk (writable chunks of a copy)
    copy = _chunked(rec.replace(gyr_dps=rec.gyr_dps.copy()), chunk)
    drift.correct(copy, model, inplace=True)
    assert np.array_equal(copy.meta.gyr_dps, expected)
    assert copy.meta.history[-1] == f"drift: {model.name}"
    with pytest.raises(ValueError, match="in place only"):
        drift.correct(src, model)


def test_chunked_overlapping_periods_take_the_series_as_the_whole():
    """Periods that overlap (a reviewed file) take the bias series, where one period's line
    overwrites the other's; chunked the same (the interpolated model: the thesis rule's
    segments cannot be made of unsorted edges, whole or chunked)."""
    rec, periods, m = synthetic(B, STILL)
    periods = detect_like(rec, pd.DataFrame({"start": [0, m // 2, 4 * m],
                                             "stop": [m, 3 * m // 2, 5 * m]}))
    model = drift.fit("linear_interp", rec, periods)
    assert drift.Correction(rec, model).kind == "series"
    expected, _ = drift.apply(rec, model)
    assert np.array_equal(drift.corrected_rate(_chunked(rec, 777), model), expected)


@pytest.fixture(scope="module")
def p01(project):
    from eits.pipeline import process

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        res = process("p01", keep_arrays=True, cache=False, progress=False)
    return res.recording.meta, res.periods


@pytest.mark.parametrize("chunk_s", [47, 900])
def test_chunked_on_disk_drift_equals_the_whole_on_the_test_patient(p01, tmp_path, chunk_s):
    """The 1 h test patient's head-frame rate on disk in chunks of 47 s and 15 min: every
    model's period fits, bias series and corrected rate are the whole recording's, and
    the file is left uncorrected."""
    rec, periods = p01
    src = _chunked(rec, int(chunk_s * rec.fs_hz), tmp_path)
    fits = drift.period_fits(rec, periods)
    pd.testing.assert_frame_equal(drift.period_fits(src, periods), fits)
    for name in drift.MODELS:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", drift.DriftWarning)
            model = drift.fit(name, src, periods, fits=fits)
        assert np.array_equal(drift.corrected_rate(src, model),
                              drift.corrected_rate(rec, model)), name
        assert np.array_equal(drift.bias_series(src, model, step=2000),
                              drift.bias_series(rec, model, step=2000)), name
    assert np.array_equal(np.load(src.files["gyr_dps"].path), rec.gyr_dps)
    # corrected in place on disk, chunk by chunk (the run's model)
    drift.correct(src, model, inplace=True)
    assert np.array_equal(np.load(src.files["gyr_dps"].path), drift.corrected_rate(rec, model))
    assert src.meta.history[-1] == f"drift: {model.name}"
