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

from eits import fsutil, study
from eits.config import load_registry
from eits.study import settings, table

DOCS = Path(__file__).resolve().parents[2] / "docs"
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
    # the registry given reaches every step and page: the environment's points nowhere
    os.environ["EITS_REGISTRY"] = str(root / "no-such-registry.toml")
    reg = load_registry(registry)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        run_calibration(5963777, save=True, registry=reg)
    code = _code_hash()
    run = study.run_study(reg, params=study.StudyParams(jobs=2), progress=False)
    os.environ["EITS_REGISTRY"] = str(registry)  # for the module's command-line tests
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
    assert sorted(p.name for p in out.iterdir()) == sorted(
        [*study.STUDY_FILES, ".eits-manifest.json", ".eits-manifest.lock"])
    assert set(fsutil.owned_files(out)) == set(study.STUDY_FILES)  # all of them recorded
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
        for c in settings.SUMMARY_COLUMNS:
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
               and not (c.startswith("cov_") and "cov_NAME" in names)
               and re.sub(r"^day_\d+_", "day_N_", c) not in names]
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
    # issue 27: the demo study says it is simulated, first (3 of the 4 name a truth)
    assert "SIMULATED: 3 of 4 recordings of this study" in page
    assert page.index("SIMULATED: 3 of 4") < page.index("Data quality, worst first")
    prov = json.loads((root / "reports" / "study" / "provenance.json").read_text())
    assert prov["inputs"]["data/raw/study/s01.cwa"] == pd.read_csv(
        root / "reports" / "study" / "patients.csv").set_index("patient").loc[
        "s01", "recording_sha256"]
    assert "data/sensors/5963777.toml" in prov["inputs"]


def test_the_page_reads_as_a_papers_supplement(sim_study, check_tables):
    """Issue 27: the page says the study is simulated, has the patient pages' print
    stylesheet (one source), headers with units, and each table's CSV beside it with
    the cells the page shows."""
    from eits.reporting import print_css

    root, *_ = sim_study
    out = root / "reports" / "study"
    page = (out / "index.html").read_text(encoding="utf-8")
    assert "simulated" in page.lower()
    assert "@media print" in page and print_css() in page
    assert sorted(check_tables(page, out)) == sorted(settings.TABLE_FILES)
    assert "graft detached: yes" in page and "median [IQR]" in page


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
    from_cache = table.patient_row("s01", tmp_path, reg)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        exports.write_exports(pipeline.load("s01", s["key"], registry=reg), tmp_path / "s01")
    from_files = table.patient_row("s01", tmp_path, reg)
    assert from_files.keys() == from_cache.keys()
    for k, v in from_cache.items():
        if isinstance(v, float):
            assert from_files[k] == pytest.approx(v, abs=1e-5), k
        else:
            assert from_files[k] == v, k


# --------------------------------------------------------------------------- issue 28
HOSTILE = "x<img src=x onerror=alert(11)>.cwa"


def _sub_registry(root: Path, name: str, keep: list[str], extra: str = "") -> Path:
    """A registry beside the study's with only the patients ``keep`` (and ``extra``)."""
    import tomllib

    import tomli_w

    raw = tomllib.loads((root / "data" / "patients.toml").read_text())
    raw["patients"] = {k: v for k, v in raw["patients"].items() if k in keep}
    path = root / "data" / name
    path.write_text(tomli_w.dumps(raw) + extra)
    return path


def _cli_study(registry: Path, out: Path, *args, timeout=600):
    import subprocess
    import sys

    return subprocess.run([sys.executable, "-m", "eits.cli", "study", "--out", str(out),
                           "--no-progress", *args], capture_output=True, text=True,
                          timeout=timeout, env={**os.environ, "EITS_REGISTRY": str(registry)})


def test_one_missing_recording_fails_only_its_row(sim_study):
    """One missing recording (named with a tag) among three: only its row fails, on the
    command line, the page and failed.json; the page carries no live tag; a person's files
    in reports/study/ survive the next run."""
    from test_hostile import has_csp, live_script

    root, reg, run, _ = sim_study
    registry = _sub_registry(root, "patients_missing.toml", ["s01", "s02"], f"""
[patients.xa]
recording = "data/raw/{HOSTILE}"
sensor = 5963777
surgery_end = "2026-04-01T10:00:00"
""")
    out = root / "reports-missing"
    out.mkdir()
    for pid in ("s01", "s02"):  # current reports (their manifests come along)
        shutil.copytree(root / "reports" / pid, out / pid)
    p = _cli_study(registry, out)
    assert p.returncode == 0, p.stderr
    failed_lines = [line for line in p.stdout.splitlines() if "FAILED" in line]
    assert len(failed_lines) == 1 and failed_lines[0].strip().startswith("xa: FAILED: ")
    assert "nan" not in p.stdout.lower().replace("nanosec", "")
    assert "patients: 2 current, 1 failed" in p.stdout
    failed = json.loads((out / "study" / "failed.json").read_text())
    assert set(failed) == {"xa"} and HOSTILE in failed["xa"]["error"]
    page = (out / "study" / "index.html").read_text()
    assert "3 patients</strong>: 2 with a report, 1 failed" in page
    assert live_script(page) == [] and has_csp(page)
    assert "x&lt;img src=x onerror=alert(11)&gt;.cwa" in page
    t = pd.read_csv(out / "study" / "patients.csv").set_index("patient")
    assert list(t["status"]) == ["ok", "ok", "failed"]
    mine = {"index_old.html": "<p>mine</p>", "notes.txt": "mine", "patients_v1.csv": "a\n",
            "patients.csv.bak": "b\n"}
    for name, text in mine.items():
        (out / "study" / name).write_text(text)
    p = _cli_study(registry, out)
    assert p.returncode == 0, p.stderr
    for name, text in mine.items():
        assert (out / "study" / name).read_text() == text, name


def test_the_study_reads_results_from_the_store_not_a_page(sim_study, tmp_path):
    root, reg, run, _ = sim_study
    shutil.copytree(root / "reports" / "s01", tmp_path / "s01")
    s = json.loads((tmp_path / "s01" / "summary.json").read_text())
    true = s["compliance_all_pct"]
    s["compliance_all_pct"] = 99.9
    (tmp_path / "s01" / "summary.json").write_text(json.dumps(s))
    row = table.patient_row("s01", tmp_path, reg, s["key"])
    assert row["compliance_all_pct"] == pytest.approx(true) and true != 99.9
    assert study.report_state("s01", tmp_path, s["key"], reg.interim_dir) == "stale"


def _children(pid: int) -> list[int]:
    out = []
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                stat = (d / "stat").read_text()
            except OSError:
                continue
            if int(stat.rsplit(")", 1)[1].split()[1]) == pid:
                out.append(int(d.name))
    return out


@pytest.mark.skipif(not Path("/proc").is_dir(), reason="needs /proc to find the workers")
def test_a_killed_study_leaves_no_worker_and_the_next_run_proceeds(sim_study, tmp_path):
    import signal
    import subprocess
    import sys
    import time

    from test_workers import _ended

    root, reg, run, _ = sim_study
    registry = _sub_registry(root, "patients_kill.toml", ["s01"])
    out = tmp_path / "reports"
    proc = subprocess.Popen([sys.executable, "-m", "eits.cli", "study", "--jobs", "1", "--out",
                             str(out), "--no-progress"], stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL,
                            env={**os.environ, "EITS_REGISTRY": str(registry)})
    deadline = time.time() + 120
    while not list(out.glob(".s01.partial-*")):  # a worker is building the report
        assert time.time() < deadline and proc.poll() is None, "the study never started"
        time.sleep(0.05)
    workers = _children(proc.pid)
    assert workers
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    t0 = time.time()
    while True:  # the study lock is free within seconds
        try:
            with fsutil.exclusive(out / ".study.lock", "a study run"):
                break
        except fsutil.SafetyError:
            assert time.time() - t0 < 15, "the study lock is still held after the kill"
            time.sleep(0.05)
    for w in workers:
        assert _ended(w, timeout_s=15), f"worker {w} goes on after the study was killed"
    p = _cli_study(registry, out, "--jobs", "1")  # the next run proceeds and finishes
    assert p.returncode == 0, p.stderr
    assert (out / "s01" / "index.html").exists() and (out / "study" / "index.html").exists()
    assert not list(out.glob(".s01.partial-*"))


def test_a_report_running_elsewhere_is_not_waited_for(sim_study, tmp_path):
    """The study never waits on a patient's lock (issue 23): a patient whose report
    another process is building is a row saying so, left out of failed.json, and built by
    the next run."""
    root, _, _, _ = sim_study
    reg = load_registry(_sub_registry(root, "busy.toml", ["s01"]))
    out = tmp_path / "reports"
    out.mkdir()
    with fsutil.exclusive(out / ".s01.lock", "a report of patient s01"):
        first = study.run_study(reg, out_root=out, progress=False)
    assert "already running" in first.errors["s01"] and first.busy == {"s01"}
    assert json.loads((out / "study" / "failed.json").read_text()) == {}
    second = study.run_study(reg, out_root=out, progress=False)
    assert not second.errors and "s01" in second.built


def test_the_study_runs_the_settings_it_is_given_and_says_so(sim_study, tmp_path):
    """``eits study --set`` takes the names of ``eits report --set``; every report is
    built with them (its key) and the study's provenance shows them (issue 23)."""
    from eits.cli import main
    from eits.params import PipelineParams

    root, _, _, _ = sim_study
    reg_path = _sub_registry(root, "set.toml", ["s01"])
    out = tmp_path / "reports"
    old = os.environ["EITS_REGISTRY"]
    os.environ["EITS_REGISTRY"] = str(reg_path)
    try:
        assert main(["study", "--out", str(out), "--no-progress",
                     "--set", "drift_model=nmni", "--set", "stationary.outlier_dps=0.05"]) == 0
    finally:
        os.environ["EITS_REGISTRY"] = old
    prov = json.loads((out / "study" / "provenance.json").read_text())
    assert prov["pipeline_params"]["drift_model"] == "nmni"
    assert prov["pipeline_params"]["stationary.outlier_dps"] == "0.05"
    p = PipelineParams.from_assignments(["drift_model=nmni", "stationary.outlier_dps=0.05"])
    reg = load_registry(reg_path)
    key = json.loads((out / "s01" / "summary.json").read_text())["key"]
    assert key == study.current_key("s01", registry=reg, params=p)
    assert key != study.current_key("s01", registry=reg)


def test_make_passes_each_set_item_as_one_argument_and_runs_none(tmp_path):
    """``make report SET="a=1 b=..."``: each item one ``--set`` argument, nothing in it run
    by the shell (the Makefile's SETS snippet, evaluated as make runs it)."""
    import subprocess

    makefile = (Path(__file__).resolve().parents[2] / "Makefile").read_text()
    line = next(ln for ln in makefile.splitlines() if ln.startswith("SETS := "))
    snippet = line.split(":=", 1)[1].strip().replace("$$", "$")
    marker = tmp_path / "ran"
    env = {**os.environ, "SET": f"drift_model=nmni x=$(touch {marker}) y=*"}
    got = subprocess.run(["bash", "-c", snippet + '; printf "%s\\n" "${sets[@]}"'],
                         capture_output=True, text=True, env=env, cwd=tmp_path).stdout
    assert got.splitlines() == ["--set", "drift_model=nmni", "--set", "x=$(touch",
                                "--set", f"{marker})", "--set", "y=*"]
    assert not marker.exists()


def test_an_edited_failed_json_is_not_believed(sim_study, tmp_path):
    """Fifth hostile pass (M2): a hand-written failed.json marked a patient 'failed before'
    and kept its report from being built; only the file the last run wrote counts."""
    root, _, _, _ = sim_study
    reg = load_registry(_sub_registry(root, "faked.toml", ["s01"]))
    out = tmp_path / "reports"
    (out / "study").mkdir(parents=True)
    key = study.current_key("s01", registry=reg)
    (out / "study" / "failed.json").write_text(json.dumps(
        {"s01": {"key": key, "error": "FAKE: recording corrupt"}}))
    run = study.run_study(reg, out_root=out, progress=False)
    assert "s01" in run.built and not run.errors
    assert json.loads((out / "study" / "failed.json").read_text()) == {}


# --------------------------------------------------------------------------- issue 24
def test_a_dask_cluster_builds_the_same_study(sim_study, tmp_path, monkeypatch):
    """Issue 24: the study on a 2-worker Dask LocalCluster (``--scheduler local:2``: worker
    processes, which share only the study folder with the runner) gives the local run's
    ``patients.csv``, the failing recording's row included. A copy of the study's data
    (raw recordings, registry, calibration) without its cache: every report is computed
    again, on the cluster."""
    pytest.importorskip("distributed", reason="the optional extra 'cluster' (dask, "
                        "distributed) is not installed: pip install 'eits[cluster]'")
    from eits.workers import cluster_executor

    root, _, _, _ = sim_study
    other = tmp_path / "study"
    shutil.copytree(root / "data", other / "data", ignore=shutil.ignore_patterns("interim"))
    reg = load_registry(other / "data" / "patients.toml")
    monkeypatch.setenv("EITS_REGISTRY", str(reg.path))  # the study page's registry
    with cluster_executor("local:2") as executor:
        run = study.run_study(reg, progress=False, executor=executor)
    assert sorted(run.built) == [f"s{i:02d}" for i in range(1, N + 1)]
    assert set(run.errors) == {"bad"}
    local = pd.read_csv(root / "reports" / "study" / "patients.csv")
    cluster = pd.read_csv(other / "reports" / "study" / "patients.csv")
    pd.testing.assert_frame_equal(cluster, local)


@pytest.mark.parametrize(("processes", "threads", "fix"), [
    (True, 1, "DASK_DISTRIBUTED__WORKER__DAEMON=False"),  # Dask's default: daemonic
    (False, 2, "one thread each")])
def test_a_cluster_whose_workers_cannot_build_a_report_is_refused_once(
        sim_study, tmp_path, processes, threads, fix):
    """Issue 24: a Dask worker that would build a report wrongly is refused before any
    patient, with the fix: a daemonic one (Dask's default) cannot start a report's worker
    process; one of two threads would mix two reports' warnings. No report and no failure
    recorded against the patient (the next run builds it)."""
    distributed = pytest.importorskip("distributed", reason="the optional extra 'cluster' "
                                      "(dask, distributed) is not installed")
    root, _, _, _ = sim_study
    reg = load_registry(_sub_registry(root, "refused.toml", ["s01"]))
    out = tmp_path / "reports"
    with distributed.LocalCluster(n_workers=1, threads_per_worker=threads, processes=processes,
                                  dashboard_address=None) as cluster, \
            distributed.Client(cluster) as client, pytest.raises(RuntimeError, match=fix):
        study.run_study(reg, out_root=out, progress=False,
                        executor=client.get_executor(pure=False))
    assert not (out / "s01").exists() and not (out / "study").exists()
