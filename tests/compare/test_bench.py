"""The bench scoring (thesis eq. 6): out-of-sample folds, and scores and figures from one
pass over a bench recording."""

from __future__ import annotations

import numpy as np
import pytest

from eits.compare import score_models
from eits.evaluation import reference_table
from eits.simulate import simulate_bench
from eits.stationary import still_periods


def test_out_of_sample_folds_leave_out_what_they_score():
    """Each reference period is scored by the model fitted without the still periods that
    overlap it (and the rest of its fold), so NMNI no longer zeroes it; interleaved folds
    keep its neighbours in the fit."""
    from eits import chain
    from eits.compare.bench import _folds
    from eits.evaluation import rmse_eq6
    from eits.params import PipelineParams

    assert _folds(5) == [[0, 2, 4], [1, 3]]
    assert _folds(1) == [[0]]
    assert _folds(0) == []
    sim = simulate_bench(hours=2, seed=4)
    rec = sim.recording
    periods, _ = still_periods(rec)
    ref = reference_table(rec, [[0, 5], [60, 65], [120, 125]])
    s = score_models(rec, periods, ref, models=["nmni"])
    oos = s[(s.scoring == "out-of-sample") & (s.period != "all")].set_index("period")
    ins = s[(s.scoring == "in-sample") & (s.period != "all")].set_index("period")
    assert list(oos.index) == [0, 1, 2]
    # fold 1 = reference period 1 alone: fitted without its overlapping still periods
    p = PipelineParams()
    anchor = chain.orient(rec, periods, p).q
    r0, r1 = int(ref.start[1]), int(ref.stop[1])
    keep = ~((periods.stop > r0) & (periods.start < r1))
    q = chain.orient(rec.select(0, r1), periods[keep], p, model="nmni", fit_on=rec).q
    direct = rmse_eq6(q, ref.iloc[[1]], anchor=anchor[:r1]).iloc[0]
    assert oos.loc[oos.index[1], "sum_deg"] == pytest.approx(direct.sum_deg, rel=1e-9)
    # in sample NMNI zeroes the rate in the period: out of sample it must not
    assert not np.allclose(oos["yaw_deg"].to_numpy(), ins["yaw_deg"].to_numpy())


def test_bench_scores_and_figures_come_from_one_pass(project, monkeypatch):
    from eits import compare

    calls = []
    real = compare.bench._bench_pass
    monkeypatch.setattr(compare.bench, "_bench_pass",
                        lambda *a, **k: calls.append(1) or real(*a, **k))
    for f in (project / "data" / "interim" / "b01").glob("*"):
        f.unlink()
    s = compare.bench_scores("b01")
    f = compare.bench_figures("b01")
    assert len(calls) == 1  # the figures were written with the scores
    assert list(f["euler"])[:3] == ["raw", "calibrated", "linear regression"]
    assert set(s.model) >= {"raw", "calibrated", "linear_regression"}
    # each figure version is that model's in-sample orientation, every rate_hz-th second
    from eits import chain
    from eits.calibration import apply, load_calibration
    from eits.config import load_registry
    from eits.io import read_cwa
    from eits.orientation import euler
    from eits.params import PipelineParams

    reg = load_registry()
    b = reg.bench["b01"]
    raw = read_cwa(b.recording)
    rec = apply(raw, load_calibration(b.sensor, reg.sensors_dir))
    periods, _ = still_periods(rec)
    step = int(round(rec.fs_hz))
    p = PipelineParams()
    for label, model in (("calibrated", "none"), ("linear regression", "linear_regression"),
                         (f"{p.drift_model} (this report's model)", p.drift_model)):
        q = chain.orient(rec, periods, p, model=model).q[::step]
        np.testing.assert_allclose(f["euler"][label], euler(q.astype(np.float64)),
                                   atol=1e-3, err_msg=label)
    q = chain.orientation(raw.acc_g, raw.gyr_dps, raw.t_s, raw.segments, p)[::step]
    np.testing.assert_allclose(f["euler"]["raw"], euler(q.astype(np.float64)), atol=1e-3)


def test_first_hours_versions_are_the_reports_own_orientations(project):
    """The thesis figs. 14-16 table: computed on the way by the comparison or alone, the
    same; the run's model's columns are the report's own epochs (heading referenced to the
    bed calibration), and the raw version is not the calibrated one."""
    import pandas as pd

    from eits import compare, pipeline
    from eits.posture import direction_deg, thesis_direction_deg, tilt_deg

    res = pipeline.process("p01", keep_arrays=True, progress=False)
    for f in res.interim_dir.glob(f"{res.key}.*"):
        if ".cmp-" in f.name or ".first" in f.name:
            f.unlink()
    compare.comparison(res)
    path = compare.first_hours._first_hours_path(res, 3.0)
    on_the_way = pd.read_parquet(path)
    path.unlink()
    alone = compare.first_hours_sectors(res)
    pd.testing.assert_frame_equal(on_the_way, alone, atol=1e-9, rtol=0)
    from eits import chain
    from eits.epochs import epoch_table
    from eits.frames import MountStretch, to_head_frame_stretches
    from eits.io import read_cwa

    t0 = (pd.Timestamp(res.patient.surgery_end) - pd.Timestamp(0)).total_seconds()
    s0 = int(np.searchsorted(res.recording.meta.t_s, t0))
    t_start = res.recording.meta.t_s[s0]
    window = tuple(res.alignment["heading_window"])
    p = res.run_params
    base = res.recording.meta
    n = len(alone)

    def columns(rec, q):
        ep = epoch_table(rec, q, p.epoch_s)
        keep = (ep["t_s"] >= t_start) & (ep["t_s"] < t_start + 3 * 3600)
        up = ep.loc[keep, ["up_x", "up_y", "up_z"]].to_numpy(np.float64)
        zr = ep.loc[keep, ["zref_x", "zref_y", "zref_z"]].to_numpy(np.float64)
        return tilt_deg(up)[:n], direction_deg(up)[:n], thesis_direction_deg(zr)[:n]

    # the run's model, oriented again here: the report's own orientation
    label = next(v for v in compare.versions_in(alone) if "this report's model" in v)
    q = chain.orient(base, res.periods, p, heading_window=window).q
    for col, want in zip(("tilt_deg", "direction_deg", "thesis_direction_deg"),
                         columns(res.recording, q), strict=True):
        np.testing.assert_allclose(alone[f"{label}|{col}"], want, atol=1e-4, err_msg=col)
    # raw: the file read again, turned into head coordinates with the run's mounts
    raw = read_cwa(res.patient.recording)
    mounts = [MountStretch(start_s=m["start_s"], stop_s=m["stop_s"],
                           q_mount=np.asarray(m["q_mount"]), info={}, method=m["method"],
                           certain=m["certain"]) for m in res.alignment["mounts"]]
    raw = to_head_frame_stretches(raw, mounts, inplace=True)
    qr = chain.reference_heading(chain.orientation(raw.acc_g, raw.gyr_dps, raw.t_s,
                                                   raw.segments, p), window)
    tilt, _, _ = columns(raw, qr)
    ok = np.isfinite(tilt)
    np.testing.assert_allclose(alone["raw|tilt_deg"][ok], tilt[ok], atol=0.05)
    assert not np.allclose(alone["raw|tilt_deg"], alone["calibrated|tilt_deg"])
