"""The study level (eits.study, eits study, notebook 05) on a small simulated study:
three 1 h patients and one whose recording is not a .cwa file."""

from __future__ import annotations

import json
import os
import re
import shutil
import warnings
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from eits import study
from eits.config import load_registry

DOCS = Path(__file__).resolve().parent.parent / "docs"
N = 3


def documented(section: str) -> list[str]:
    text = (DOCS / "exports.md").read_text(encoding="utf-8")
    parts = [p for p in re.split(r"^## ", text, flags=re.M) if p.startswith(section)]
    assert len(parts) == 1, section
    return re.findall(r"^\| `([^`]+)` \|", parts[0], flags=re.M)


def _code_hash() -> str:
    """The code hash this process's keys use (computed once per process, so another
    engineer's edit in a shared work tree does not make this test's reports stale)."""
    from eits.pipeline import code_hash

    return code_hash()


@pytest.fixture(scope="module")
def sim_study(tmp_path_factory):
    """A study folder (registry, calibration) with N simulated patients and a bad one,
    after one `run_study`; EITS_REGISTRY points to it for the module."""
    from eits.calibration import run_calibration
    from eits.simulate import make_study

    root = tmp_path_factory.mktemp("study")
    registry = make_study(root / "data" / "raw", N, seed=3, hours=1.0, fs_hz=50.0,
                          registry=root / "data" / "patients.toml")
    (root / "data" / "raw" / "bad.cwa").write_bytes(b"not a cwa file " * 4000)
    with open(registry, "a", encoding="utf-8") as f:
        f.write('\n[patients.bad]\nrecording = "data/raw/bad.cwa"\nsensor = 5963777\n'
                'surgery_end = "2026-04-01T10:00:00"\n\n[patients.bad.study]\n'
                'graft_detachment = true\n')
    old = os.environ.get("EITS_REGISTRY")
    os.environ["EITS_REGISTRY"] = str(registry)
    reg = load_registry(registry)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        run_calibration(5963777, save=True, registry=reg)
    code = _code_hash()
    run = study.run_study(reg, params=study.StudyParams(jobs=2), progress=False)
    yield root, reg, run, code
    if old is None:
        os.environ.pop("EITS_REGISTRY")
    else:
        os.environ["EITS_REGISTRY"] = old


def test_first_run_builds_every_report_and_the_study_page(sim_study):
    root, reg, run, _ = sim_study
    ids = [f"s{i:02d}" for i in range(1, N + 1)]
    assert sorted(run.built) == ids
    assert set(run.plan["state"]) == {"missing", "failed"} or set(run.plan["state"]) == {
        "missing"}
    for pid in ids:
        assert (root / "reports" / pid / "index.html").exists()
    out = root / "reports" / "study"
    assert sorted(p.name for p in out.iterdir()) == sorted(study.STUDY_FILES)
    assert not list((root / "reports").glob(".study.*-*"))  # no temporary folder left


def test_a_failing_recording_is_a_row_with_its_error(sim_study):
    root, reg, run, _ = sim_study
    t = pd.read_csv(root / "reports" / "study" / "patients.csv")
    assert list(t["patient"]) == [*[f"s{i:02d}" for i in range(1, N + 1)], "bad"]
    bad = t.set_index("patient").loc["bad"]
    assert bad["status"] == "failed"
    assert "data/raw/bad.cwa" in bad["error"] and "\n" not in bad["error"]
    assert str(root) not in bad["error"]  # paths relative to the study folder
    assert np.isnan(bad["compliance_all_pct"])
    assert bad["study_graft_detachment"] == 1  # outcomes kept
    failed = json.loads((root / "reports" / "study" / "failed.json").read_text())
    assert set(failed) == {"bad"} and failed["bad"]["error"] == bad["error"]
    assert (t.loc[t.patient != "bad", "status"] == "ok").all()


def test_patients_csv_equals_each_summary_json(sim_study):
    root, reg, run, _ = sim_study
    t = pd.read_csv(root / "reports" / "study" / "patients.csv").set_index("patient")
    for pid in [f"s{i:02d}" for i in range(1, N + 1)]:
        s = json.loads((root / "reports" / pid / "summary.json").read_text())
        assert t.loc[pid, "key"] == s["key"]
        for c in study.SUMMARY_COLUMNS:
            v, ref = t.loc[pid, c], s[c]
            if ref is None:
                assert pd.isna(v), (pid, c)
            elif isinstance(ref, bool):
                assert int(v) == int(ref), (pid, c)
            elif isinstance(ref, int | float):
                assert float(v) == pytest.approx(ref, rel=1e-6, abs=1e-6), (pid, c)
            else:
                assert str(v) == str(ref), (pid, c)
        entry = reg.patients[pid]
        assert int(t.loc[pid, "study_graft_detachment"]) == int(entry.study["graft_detachment"])
        assert t.loc[pid, "study_age_band"] == entry.study["age_band"]
        assert t.loc[pid, "report"] == f"../{pid}/index.html"
        assert len(t.loc[pid, "recording_sha256"]) == 64


def test_every_study_column_is_documented(sim_study):
    root, *_ = sim_study
    cols = pd.read_csv(root / "reports" / "study" / "patients.csv").columns
    names = documented("Study table")
    missing = [c for c in cols if c not in names
               and not (c.startswith("cov_") and "cov_NAME" in names)]
    assert not missing, f"docs/exports.md 'Study table' lacks {missing}"


def test_the_page_shows_quality_table_figures_and_provenance(sim_study):
    root, *_ = sim_study
    page = (root / "reports" / "study" / "index.html").read_text()
    for heading in ("Data quality, worst first", "Patients", "Compliance per patient",
                    "The cohort hour by hour", "Where the heads pointed",
                    "Compliance by outcome", "Provenance"):
        assert heading in page, heading
    assert page.count("<img") >= 4  # compliance, hourly, sector plot, outcome
    assert "<script" not in page.lower()
    assert str(root) not in page  # paths relative
    assert 'href="../s01/index.html"' in page
    assert "bad.cwa" in page  # the failing recording's error is on the page
    prov = json.loads((root / "reports" / "study" / "provenance.json").read_text())
    assert prov["inputs"]["data/raw/study/s01.cwa"] == pd.read_csv(
        root / "reports" / "study" / "patients.csv").set_index("patient").loc[
        "s01", "recording_sha256"]
    assert "data/sensors/5963777.toml" in prov["inputs"]


def test_current_key_is_the_reports_key(sim_study):
    root, reg, run, code = sim_study
    assert _code_hash() == code
    for pid in ("s01", "s02"):
        s = json.loads((root / "reports" / pid / "summary.json").read_text())
        assert study.current_key(pid, registry=reg) == s["key"]
        assert study.report_state(pid, root / "reports", s["key"]) == "current"


def test_second_run_reprocesses_nothing(sim_study):
    root, reg, run, code = sim_study
    page = root / "reports" / "study" / "index.html"
    before = {p: p.stat().st_mtime_ns for p in (root / "reports").glob("s0*/index.html")}
    run2 = study.run_study(reg, progress=False)
    assert run2.built == {}
    states = run2.plan.set_index("patient")["state"]
    assert (states.drop("bad") == "current").all()
    assert states["bad"] == "failed before"  # not retried while its key is the same
    assert "bad" in run2.errors
    assert {p: p.stat().st_mtime_ns for p in before} == before
    assert page.exists()


def test_a_stale_report_is_found(sim_study, tmp_path):
    root, reg, run, code = sim_study
    for pid in ("s01", "s02"):
        shutil.copytree(root / "reports" / pid, tmp_path / pid)
    s = json.loads((tmp_path / "s02" / "summary.json").read_text())
    s["key"] = "0" * 16
    (tmp_path / "s02" / "summary.json").write_text(json.dumps(s))
    pl = study.plan(reg, tmp_path).set_index("patient")
    assert pl.loc["s01", "state"] == "current"
    assert pl.loc["s02", "state"] == "stale"
    assert pl.loc["s03", "state"] == "missing"
    assert pl.loc["bad", "state"] == "missing"  # failed.json of tmp_path is not passed
    with_failed = study.plan(reg, tmp_path, failed={"bad": {"key": pl.loc["bad", "key"],
                                                            "error": "x"}})
    assert with_failed.set_index("patient").loc["bad", "state"] == "failed before"
    retry = study.plan(reg, tmp_path, failed={"bad": {"key": pl.loc["bad", "key"],
                                                      "error": "x"}}, retry_failed=True)
    assert retry.set_index("patient").loc["bad", "state"] == "missing"


def test_exports_in_the_report_folder_give_the_same_row(sim_study, tmp_path):
    """A report written with the exports and one without (read from the cache) give the
    same row."""
    from eits import exports, pipeline

    root, reg, run, _ = sim_study
    s = json.loads((root / "reports" / "s01" / "summary.json").read_text())
    shutil.copytree(root / "reports" / "s01", tmp_path / "s01")
    for name in exports.EXPORT_FILES:
        (tmp_path / "s01" / name).unlink(missing_ok=True)
    from_cache = study.patient_row("s01", tmp_path, reg)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        exports.write_exports(pipeline.load("s01", s["key"], registry=reg), tmp_path / "s01")
    from_files = study.patient_row("s01", tmp_path, reg)
    assert from_files.keys() == from_cache.keys()
    for k, v in from_cache.items():
        if isinstance(v, float):
            assert from_files[k] == pytest.approx(v, abs=1e-5), k
        else:
            assert from_files[k] == v, k
