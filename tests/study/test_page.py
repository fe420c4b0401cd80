"""Cohort functions of eits.study on small hand-made tables (no recordings)."""

from __future__ import annotations

import argparse
import re
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from eits import study
from eits.study import page, page_tables, settings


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
    assert page_tables.quality_table(empty).frame.iloc[:, 0].tolist() == ["median [IQR]", "n"]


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
    assert g.loc["graft detached: yes", "patients"] == 2  # the failed patient is not counted
    assert g.loc["graft detached: yes", "all: median (%)"] == 60.0
    # named by their meaning (issue 27: "False / True", then "attached / detached")
    assert g.loc["graft detached: no", "patients"] == 1
    assert g.loc["graft detached: not recorded", "patients"] == 1
    assert page.group_name(True, "cov_pseudophakic") == "pseudophakic: yes"
    assert page.group_name(1.0, "rebubbling") == "rebubbled: yes"
    assert page.group_name("70-79", "age_band") == "age band: 70-79"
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
    html = page_tables.table_html(page_tables.compliance_table(
        t.assign(report=["../a/index.html", None])))
    assert 'href="../a/index.html"' in html and html.count("<a ") == 2  # and the CSV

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


# =========================================================================== the page's tables
def _cohort():
    t = pd.DataFrame([
        _row("a", compliance_all_pct=10.0, episodes=8, worn_h=20.0, report="../a/index.html",
             study_graft_detachment=1, study_age_band="60-69", study_sex="F",
             study_eye="left", surgery_end="2026-04-01T09:30:00"),
        _row("b", compliance_all_pct=20.0, episodes=np.nan, worn_h=22.0,
             report="../b/index.html", study_graft_detachment=0, study_age_band="70-79",
             study_sex="M", study_eye=None, surgery_end="2026-04-02T13:30:00+02:00"),
        _row("c", compliance_all_pct=30.0, episodes=3, worn_h=23.0, report="../c/index.html",
             study_graft_detachment=0, study_age_band="70-79", study_sex="F",
             study_eye="right", surgery_end="2026-04-03T11:00:00"),
        _row("d", compliance_all_pct=40.0, episodes=4, worn_h=24.0, report="../d/index.html",
             study_graft_detachment=None, study_age_band=None, study_sex="F",
             study_eye="right", surgery_end="2026-04-04T15:00:00"),
        _row("e", status="failed", error="CwaFormatError: <b>x</b>", report=None,
             compliance_all_pct=99.0, worn_h=None, study_graft_detachment=1),
    ])
    hr = {p: pd.DataFrame({"hour": range(14), "within_30_deg_pct": np.linspace(10, 90, 14)})
          for p in "abcd"}
    prov = {"eits_version": "0.1", "git_commit": "abc", "generated": "2026-04-05T10:00:00",
            "registry": "data/patients.toml", "study_params": {"min_worn_h": 12.0},
            "inputs": {"data/raw/a.cwa": "f" * 64},
            "pipeline_params": {f"posture.p{i}_deg": i for i in range(7)}
            | {"posture.wear.head_down_up_y": -0.7}}
    return page.Cohort(table=t, quality=study.quality_overview(t),
                       hourly=study.cohort_hourly(hr), sectors=pd.DataFrame(),
                       outcome=study.outcome_groups(t), provenance=prov,
                       params=study.StudyParams(),
                       characteristics=page.characteristics(t, {"b": "left"}))


def test_every_table_is_written_as_the_csv_it_shows(tmp_path, check_tables):
    tables = page_tables.page_tables(_cohort())
    assert tuple(t.csv for t in tables.values()) == settings.TABLE_FILES
    written = page_tables.write_tables(tables, tmp_path, owned=None)
    assert [p.name for p in written] == list(settings.TABLE_FILES)
    html = "".join(page_tables.table_html(t) for t in tables.values())
    assert check_tables(html, tmp_path) == list(settings.TABLE_FILES)
    assert "&lt;b&gt;x&lt;/b&gt;" in html  # text from data is escaped
    assert "'-0.7" in (tmp_path / "parameters.csv").read_text()  # no formula in a sheet


def test_patient_tables_end_with_median_iqr_and_n_of_the_reports():
    c = _cohort()
    f = page_tables.compliance_table(c.table).frame.set_index("patient")
    col = "whole worn window (%)"
    # over a-d (10, 20, 30, 40; linear quartiles 17.5, 32.5), not the failed e (99)
    assert f.loc["median [IQR]", col] == "25.0 [17.5\u201332.5]"
    assert f.loc["n", col] == "4"
    m = page_tables.movement_table(c.table).frame.set_index("patient")
    assert m.loc["a", "deviation episodes (n)"] == "8"  # a count, never "8.0"
    assert m.loc["b", "deviation episodes (n)"] == ""  # missing
    assert m.loc["n", "deviation episodes (n)"] == "3"
    assert m.loc["median [IQR]", "deviation episodes (n)"] == "4 [3.5\u20136]"
    h = page_tables.hourly_table(c.hourly)
    assert set(h.frame["patients (n)"]) == {"4"} and h.parts == 2  # "patients 5.0"
    assert f.loc["b", "graft detached"] == "no" and f.loc["d", "graft detached"] == ""


def test_table_one_counts_the_cohort_by_outcome():
    c = _cohort()
    t1 = page_tables.characteristics_table(c.characteristics, c.table).frame
    assert list(t1.columns) == ["characteristic", "category", "all (n = 4)",
                                "graft detached: no (n = 2)",
                                "graft detached: not recorded (n = 1)",
                                "graft detached: yes (n = 1)"]
    assert t1.iloc[0, 2:].tolist() == ["4", "2", "1", "1"]
    age = t1[t1["category"].isin(["60-69", "70-79", "not recorded"])]
    assert age["category"].tolist() == ["60-69", "70-79", "not recorded"]
    assert age["all (n = 4)"].tolist() == ["1 (25 %)", "2 (50 %)", "1 (25 %)"]
    assert age["graft detached: no (n = 2)"].tolist() == ["0 (0 %)", "2 (100 %)", "0 (0 %)"]
    eye = t1[t1["category"].isin(["left", "right"])]
    assert eye["all (n = 4)"].tolist() == ["2 (50 %)", "2 (50 %)"]  # b's operated_eye
    sex = t1[t1["category"].isin(["female", "male"])]
    assert sex["all (n = 4)"].tolist() == ["3 (75 %)", "1 (25 %)"]
    clock = t1[t1["characteristic"].str.startswith("end of surgery")].iloc[0]
    # 09:30, 11:00, 13:30 (local, as written with its offset), 15:00: linear quartiles
    # 10.625 h and 13.875 h
    assert clock["all (n = 4)"] == "12:15 [10:38\u201313:52]"


def test_the_legend_hides_no_bar():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t = pd.DataFrame([_row(f"p{i}", compliance_all_pct=95.0 + i / 10,
                           compliance_first_pct=99.0) for i in range(6)])
    fig = page.fig_compliance(t)
    fig.canvas.draw()
    ax = fig.axes[0]
    legend = ax.get_legend().get_window_extent()
    bars = [b.get_window_extent() for b in ax.patches]
    assert len(bars) == 12 and not [b for b in bars if b.overlaps(legend)]
    plt.close(fig)


def test_every_label_is_a_documented_column_with_its_unit():
    text = (Path(__file__).resolve().parents[2] / "docs" / "exports.md").read_text("utf-8")
    part = [p for p in re.split(r"^## ", text, flags=re.M) if p.startswith("Study table")][0]
    documented = set(re.findall(r"^\| `([^`]+)` \|", part, flags=re.M))
    quality_only = {"level", "issues"}  # the data-quality overview's own
    assert set(settings.LABELS) - documented == quality_only
    for col, (label, kind) in settings.LABELS.items():
        assert not re.search(r"[a-z0-9]_[a-z0-9]", label), col
        unit = re.search(r"_(pct|min|h|s|deg|per_h)$", col)
        if unit and isinstance(kind, int):  # a quantity with a unit says it in its header
            assert re.search(r"\((%|min|h|s|deg|per h)\)$", label), (col, label)
