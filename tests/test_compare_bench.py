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
    from eits.compare import _folds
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
    real = compare._bench_pass
    monkeypatch.setattr(compare, "_bench_pass",
                        lambda *a, **k: calls.append(1) or real(*a, **k))
    for f in (project / "data" / "interim" / "b01").glob("*"):
        f.unlink()
    s = compare.bench_scores("b01")
    f = compare.bench_figures("b01")
    assert len(calls) == 1  # the figures were written with the scores
    assert list(f["euler"])[:3] == ["raw", "calibrated", "linear regression"]
    # the figures' "calibrated" version is the in-sample orientation that was scored
    assert set(s.model) >= {"raw", "calibrated", "linear_regression"}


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
    path = compare._first_hours_path(res, 3.0)
    on_the_way = pd.read_parquet(path)
    path.unlink()
    alone = compare.first_hours_sectors(res)
    pd.testing.assert_frame_equal(on_the_way, alone, atol=1e-9, rtol=0)
    label = next(v for v in compare.versions_in(alone) if "this report's model" in v)
    ep = res.epochs
    t0 = (pd.Timestamp(res.patient.surgery_end) - pd.Timestamp(0)).total_seconds()
    s0 = int(np.searchsorted(res.recording.t_s, t0))
    t_start = res.recording.t_s[s0]
    keep = (ep["t_s"] >= t_start) & (ep["t_s"] < t_start + 3 * 3600)
    up = ep.loc[keep, ["up_x", "up_y", "up_z"]].to_numpy(np.float64)
    zr = ep.loc[keep, ["zref_x", "zref_y", "zref_z"]].to_numpy(np.float64)
    n = len(alone)
    np.testing.assert_allclose(alone[f"{label}|tilt_deg"], tilt_deg(up)[:n])
    np.testing.assert_allclose(alone[f"{label}|direction_deg"], direction_deg(up)[:n])
    np.testing.assert_allclose(alone[f"{label}|thesis_direction_deg"],
                               thesis_direction_deg(zr)[:n])
    assert not np.allclose(alone["raw|tilt_deg"], alone["calibrated|tilt_deg"])
