"""The benchmark scripts run on tiny inputs (no timing is asserted)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

BENCH = Path(__file__).parent.parent / "benchmarks"


def run(*args, timeout=300):
    out = subprocess.run([sys.executable, *map(str, args)], capture_output=True, text=True,
                         timeout=timeout)
    assert out.returncode == 0, out.stderr[-2000:]
    return out.stdout


def test_bench_quick_writes_table_and_json(tmp_path):
    out = run(BENCH / "bench.py", "--quick", "--out", tmp_path, timeout=900)
    res = json.loads((tmp_path / "results.json").read_text())
    assert res["quick"] is True
    assert {"read", "calibrate", "align", "periods", "chain", "epochs", "posture"} <= set(
        res["speed"]["stages_s"])
    assert "VQF offlineVQF" in res["speed"]["filters_s"] and res["speed"]["peak_rss_mb"] > 0
    assert "eits offline estimator (numba, default)" in res["speed"]["filters_s"]
    methods = {r["method"] for r in res["accuracy_patients_mean"]}
    assert {"calibrated only", "linear_regression", "nmni", "temperature", "VQF (offline)",
            "Fusion"} <= methods
    md = (tmp_path / "RESULTS.md").read_text()
    assert "| stage | s | ns/sample |" in md and "heading RMS" in md
    assert "ns/sample" in out
    assert "# Orientation estimators" in md and "Sensitivity" in md


def test_bench_clinical_scores_told_and_found(tmp_path):
    out = run(BENCH / "bench_clinical.py", "--hours", "3", "--seeds", "0", "--cases", "pillow",
              "--out", tmp_path / "c.json", "--results", tmp_path / "R.md", timeout=600)
    rows = json.loads((tmp_path / "c.json").read_text())["rows"]
    assert {r["how"] for r in rows} == {"told", "found"} and all(r["spells"] for r in rows)
    assert "<!-- clinical" in (tmp_path / "R.md").read_text() and "| goal |" in out


def test_bench_clinical_multi_day_scores_each_day(tmp_path):
    """The multi-day part alone (no living-head case): a 2-day patient at 12.5 Hz whose
    battery runs out, each day's compliance and met hours against the truth."""
    out = run(BENCH / "bench_clinical.py", "--cases", "--multi-day", "2", "--multi-day-fs",
              "12.5", "--multi-day-seeds", "7", "--out", tmp_path / "c.json", "--results",
              tmp_path / "R.md", timeout=600)
    res = json.loads((tmp_path / "c.json").read_text())
    assert res["rows"] == [] and len(res["multi_day"]) == 1
    rec = res["multi_day"][0]
    assert [d["day"] for d in rec["days"]] == [1, 2] and rec["process_peak_mb"] > 0
    assert rec["days"][1]["recorded_h_true"] < 24 - 13  # the battery: 14 h before the end
    assert rec["days"][1]["not_recorded_true"] >= 13
    md = (tmp_path / "R.md").read_text()
    assert "<!-- multi-day" in md and "<!-- clinical" not in md and "peak RSS" in out


@pytest.mark.parametrize("script, args, text", [
    ("bench_read.py", ["--hours", "0.02"], "MB/s"),
    ("bench_simulate.py", ["--hours", "0.05"], "generate"),
    ("bench_calibration.py", ["--n", "1"], "gyr gain %"),
    ("bench_memory.py", ["--hours", "0.1", "--capacity-samples", "300000", "--chunk-samples",
                         "50000", "--no-write"], "offline estimator"),
])
def test_single_benchmarks_run(script, args, text):
    assert text in run(BENCH / script, *args)


def test_make_bench_keeps_every_other_scripts_section(tmp_path):
    """`make bench` rewrites RESULTS.md: the sections of the other benchmarks (clinical,
    accelerometer-only, multi-day, memory) and the prose between them stay; it kept only
    the clinical one before."""
    import importlib.util

    spec = importlib.util.spec_from_file_location("bench_main", BENCH / "bench.py")
    bench = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bench)
    kept = ("<!-- clinical: benchmarks/bench_clinical.py -->\nA\n<!-- /clinical -->\n\n"
            "Why seed 301 ...\n\n<!-- memory: benchmarks/bench_memory.py -->\nB\n"
            "<!-- /memory -->")
    (tmp_path / "RESULTS.md").write_text("# Benchmark results\n\nold speed table\n\n" + kept
                                         + "\n")
    assert bench.other_sections(tmp_path) == ["", kept]
    (tmp_path / "RESULTS.md").write_text("# Benchmark results\n\nno sections\n")
    assert bench.other_sections(tmp_path) == []


def test_tree_peak_sums_every_process_of_the_tree():
    """The report's sampler walks the tree from its root: a grandchild's memory (here
    200 MB touched by a process two levels down) is in the peak, and each process is named
    by its role."""
    import importlib.util

    spec = importlib.util.spec_from_file_location("bench_memory", BENCH / "bench_memory.py")
    bm = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bm)
    grandchild = ("import time, numpy as np; a = np.ones(200 * 2**20, np.uint8); "
                  "time.sleep(1.5)")
    child = f"import subprocess, sys; subprocess.run([sys.executable, '-c', {grandchild!r}])"
    res = bm.tree_peak([sys.executable, "-c", child], env=None, period_s=0.05)
    peak = res["peak"]
    assert peak["pss_mb"] >= 200 and peak["rss_mb"] >= peak["pss_mb"] * 0.9
    roles = {role: r["Pss"] for role, _, r in peak["processes"]}
    assert set(roles) == {"eits report", Path(sys.executable).name}  # root and grandchild
    assert roles[Path(sys.executable).name] >= 200 > roles["eits report"]


def test_capacity_files_make_a_study_folder_a_report_runs_on(tmp_path):
    """benchmarks/capacity_files.py (here 2 days at 6.25 Hz instead of the AX6's capacity):
    the recording, its calibrated sensor and a registry whose patient has the 5-day
    regimen."""
    from eits.config import load_registry

    out = run(BENCH / "capacity_files.py", "--out", tmp_path, "--days", "2", "--fs", "6.25")
    assert "| 2 | 6.25 |" in out
    reg = load_registry(tmp_path / "2d-6.25hz" / "data" / "patients.toml")
    entry = reg.patient("demo-2d")
    assert entry.regimen["supine_days"] == 5.0 and Path(entry.recording).is_file()
    assert (reg.sensors_dir / "5963777.toml").is_file()
