"""Cohort functions of eits.study on small hand-made tables (no recordings)."""

from __future__ import annotations

import argparse

import numpy as np
import pandas as pd
import pytest

from eits import study
from eits.study import page


def _row(pid, **kw):
    base = {"patient": pid, "status": "ok", "error": None, "worn_h": 23.0,
            "hours_recorded": 25.0, "gaps": 0, "gaps_total_s": 0.0, "skipped_blocks": 0,
            "clipped_samples": 0, "off_head_h": 0.0, "calibrated": True,
            "calibration_gyr_method": "cube: bias", "drift_model": "temperature_interp",
            "drift_fallbacks": 0, "warnings_count": 0, "removal_source": "registry",
            "compliance_all_pct": 80.0, "compliance_first_pct": 90.0,
            "study_graft_detachment": False}
    base.update(kw)
    return base


def test_quality_overview_puts_the_worst_first():
    t = pd.DataFrame([
        _row("ok1"),
        _row("check1", skipped_blocks=5, warnings_count=2),
        _row("bad1", calibrated=False),
        _row("fail1", status="failed", error="CwaFormatError: x", worn_h=None),
        _row("bad2", worn_h=3.0, drift_model="temperature_interp (fallback: none)"),
    ])
    q = study.quality_overview(t)
    assert list(q["patient"]) == ["fail1", "bad2", "bad1", "check1", "ok1"]
    assert list(q["level"]) == ["failed", "bad", "bad", "check", "ok"]
    assert q.set_index("patient").loc["bad2", "score"] == 20
    assert q.set_index("patient").loc["check1", "issues"] == "5 blocks skipped; 2 warnings"
    assert "CwaFormatError" in q.iloc[0]["issues"]
    assert q.set_index("patient").loc["ok1", "issues"] == "none"
    # the thresholds are parameters
    strict = study.quality_overview(t, study.StudyParams(min_worn_h=24))
    assert strict.set_index("patient").loc["ok1", "level"] == "bad"
    empty = study.quality_overview(t.iloc[:0])  # a registry without patients
    assert not len(empty) and list(empty.columns) == list(q.columns)
    assert page.quality_shown(empty).empty


def test_cohort_hourly_median_and_quartiles():
    def hr(vals):
        return pd.DataFrame({"hour": range(len(vals)), "within_30_deg_pct": vals})

    h = study.cohort_hourly({"a": hr([10.0, 50.0]), "b": hr([20.0]), "c": hr([30.0, 70.0]),
                             "empty": pd.DataFrame()}, 30.0, hours=3)
    assert list(h.index) == [0, 1, 2]
    assert h.loc[0, "median (%)"] == 20.0
    assert h.loc[0, "p25 (%)"] == 15.0 and h.loc[0, "p75 (%)"] == 25.0
    assert h.loc[1, "median (%)"] == 60.0 and h.loc[1, "patients"] == 2
    assert h.loc[2, "patients"] == 0 and np.isnan(h.loc[2, "median (%)"])


def test_outcome_groups_counts_and_medians():
    t = pd.DataFrame([
        _row("a", compliance_all_pct=50.0, study_graft_detachment=1),
        _row("b", compliance_all_pct=70.0, study_graft_detachment=1),
        _row("c", compliance_all_pct=90.0, study_graft_detachment=0),
        _row("d", compliance_all_pct=95.0, study_graft_detachment=None),
        _row("e", status="failed", compliance_all_pct=None, study_graft_detachment=1),
    ])
    g = study.outcome_groups(t).set_index("group")
    assert g.loc["detached", "patients"] == 2  # the failed patient is not counted
    assert g.loc["detached", "all: median (%)"] == 60.0
    assert g.loc["attached", "patients"] == 1  # (the figure said "False / True")
    assert g.loc["not recorded", "patients"] == 1
    empty = study.outcome_groups(t[t.status == "failed"])
    assert list(empty.columns[:2]) == ["group", "patients"] and not len(empty)


def test_study_params_are_checked():
    with pytest.raises(TypeError):
        study.StudyParams(job=3)  # misspelt
    with pytest.raises(ValueError, match="jobs"):
        study.StudyParams(jobs=0)
    with pytest.raises(ValueError, match="outcome"):
        study.StudyParams(outcome="age")
    assert study.StudyParams(outcome="cov_diabetes").outcome == "cov_diabetes"


def test_cli_parses_and_checks_jobs():
    from eits.cli_study import _jobs, add_cli

    p = argparse.ArgumentParser()
    add_cli(p.add_subparsers(dest="command"))
    args = p.parse_args(["study", "-j", "3", "--retry-failed"])
    assert args.jobs == "3" and args.retry_failed and args.func.__name__ == "cmd_study"
    assert _jobs("3") == 3
    for bad in ("0", "x", "-1"):
        with pytest.raises(ValueError, match="--jobs"):
            _jobs(bad)


def test_figures_draw_with_data_and_empty():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t = pd.DataFrame([_row("a"), _row("b", compliance_all_pct=60.0,
                                      study_graft_detachment=True)])
    h = study.cohort_hourly({"a": pd.DataFrame({"hour": [0], "within_30_deg_pct": [5.0]})})
    sec = pd.DataFrame({"direction_deg": [0.0, 90.0], "tilt_deg": [10.0, 40.0]})
    for fig in (page.fig_compliance(t), page.fig_hourly(h), page.fig_sector(sec),
                page.fig_outcome(t)):
        assert fig.axes
        plt.close(fig)
    fig = page.fig_outcome(t.assign(status="failed"))
    plt.close(fig)
    html = page.table_html(t.assign(report=["../a/index.html", None]))
    assert 'href="../a/index.html"' in html and html.count("<a ") == 1


def test_a_simulated_study_says_so_and_a_patient_study_says_nothing():
    from types import SimpleNamespace

    from eits.study.page import simulated_html, simulated_text

    sim = SimpleNamespace(truth="t.npz")
    real = SimpleNamespace(truth=None)
    assert simulated_text(SimpleNamespace(patients={"a": real})) == ""
    assert simulated_text(SimpleNamespace(patients={"a": sim, "b": sim})).startswith(
        "SIMULATED: all recordings")
    assert "1 of 2" in simulated_text(SimpleNamespace(patients={"a": sim, "b": real}))
    assert "&lt;b&gt;" in simulated_html("<b>")
