"""`make bench`: speed and accuracy side by side, as one table.

Speed, on a simulated 24 h, 200 Hz patient: each pipeline stage in s and ns/sample; our
Madgwick against ahrs (on a subset, scaled), VQF (C++ batch and offline) and imufusion
(its per-sample loop) on the same input; the peak resident memory of the whole pipeline
(measured in a child process).

Accuracy, on simulated patients and bench recordings with several seeds, each sensor
calibrated from its own simulated cube recording: heading and tilt RMS error and the
sector-histogram difference (gravity and thesis forms) for every bias model, VQF and
Fusion; thesis eq. 6 (out of sample) on the bench recordings.

Writes benchmarks/results.json and benchmarks/RESULTS.md.
Usage: python benchmarks/bench.py [--quick] [--out DIR] [--seeds 3]
"""

from __future__ import annotations

import argparse
import json
import os
import re
import resource
import subprocess
import sys
import tempfile
import time
import warnings
from pathlib import Path

import numpy as np
import pandas as pd

from eits import __version__
from eits.calibration import estimate_from_cube
from eits.compare import compare_models
from eits.config import load_registry
from eits.io import read_cwa
from eits.orientation.adapters import fusion_orientation, vqf_orientation
from eits.orientation.madgwick import madgwick
from eits.params import PipelineParams
from eits.pipeline import process
from eits.reporting import git_commit
from eits.simulate import (
    PatientParams,
    SensorErrors,
    Truth,
    simulate_bench,
    simulate_cube,
    simulate_patient,
    write_simulation,
)

HERE = Path(__file__).parent


def make_project(root: Path, seeds: list[int], hours: float, bench_hours: int) -> Path:
    """Simulated cube, bench and patient recordings per seed, calibrated, with a registry."""
    raw = root / "data" / "raw"
    lines = []
    for s in seeds:
        dev = 7000 + s
        e = SensorErrors.random(np.random.default_rng(900 + s))
        write_simulation(simulate_cube(e, seed=s, device_id=dev), raw / f"cube{s}.cwa")
        write_simulation(simulate_bench(e, hours=bench_hours, seed=s, device_id=dev),
                         raw / f"bench{s}.cwa")
        write_simulation(simulate_patient(PatientParams(duration_h=hours), e, seed=s,
                                          device_id=dev), raw / f"p{s}.cwa")
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            estimate_from_cube(read_cwa(raw / f"cube{s}.cwa")).calibration.save(
                root / "data" / "sensors")
        ref = [[60 * h, 60 * h + 5] for h in range(bench_hours + 1)]
        lines += [f'[sensors."{dev}"]', f'cube_recording = "data/raw/cube{s}.cwa"', "",
                  f"[patients.p{s}]", f'recording = "data/raw/p{s}.cwa"', f"sensor = {dev}",
                  'surgery_end = "2026-03-02T11:30:00"', 'operated_eye = "right"',
                  f'truth = "data/raw/p{s}.truth.npz"', "", f"[bench.b{s}]",
                  f'recording = "data/raw/bench{s}.cwa"', f"sensor = {dev}",
                  f"reference_periods_min = {ref}", ""]
    path = root / "data" / "patients.toml"
    path.write_text("\n".join(lines))
    return path


#: The model comparison with the arrays whole in memory: VQF's offline batch needs them.
WHOLE = PipelineParams.from_dict({"chunk.chunk_h": 0.0})


def speed(reg_path: Path, pid: str, ahrs_n: int) -> dict:
    """Stage timings, filter comparison and peak memory on one patient."""
    reg = load_registry(reg_path)
    with warnings.catch_warnings():  # also compiles and caches every numba kernel first
        warnings.simplefilter("ignore")
        res = process(pid, registry=reg, keep_arrays=True, cache=False, progress=False)
    # peak RSS of the whole pipeline, in a fresh child process (kernels loaded from the cache)
    code = ("import os,resource,warnings,json;warnings.simplefilter('ignore');"
            "from eits.config import load_registry;from eits.pipeline import process;"
            f"r=process('{pid}',registry=load_registry(r'{reg_path}'),cache=False,"
            "progress=False);hwm=[l for l in open('/proc/self/status') if l.startswith('VmHWM')]"
            ";print(json.dumps({'t':r.timings_s,'n':r.qc['n_samples'],"
            "'rss':int(hwm[0].split()[1])}))")
    # VmHWM: the peak of this process's own memory (ru_maxrss of a child started from a large
    # parent reports the parent's size at the fork)
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout.strip().splitlines()[-1]
    child = json.loads(out)
    n = child["n"]
    t0 = time.perf_counter()
    res.summary()
    t_post = time.perf_counter() - t0
    stages = dict(child["t"])
    stages.pop("total", None)
    stages["posture"] = t_post
    rec = res.recording.meta  # the head-frame recording, its rate before correction
    acc, gyr, t = rec.acc_g, rec.gyr_dps, rec.t_s
    filt = {}
    buf = np.zeros((n, 4), np.float32)
    madgwick(acc[:100], gyr[:100], t[:100])  # compiled (cached)
    best = min(_timed(lambda: madgwick(acc, gyr, t, out=buf)) for _ in range(3))
    filt["eits madgwick (numba)"] = best
    from eits.orientation import offline_orientation

    offline_orientation(acc[:100], gyr[:100], t[:100])  # compiled (cached)
    filt["eits offline estimator (numba, default)"] = min(
        _timed(lambda: offline_orientation(acc, gyr, t)) for _ in range(3))
    from ahrs.filters import Madgwick

    f = Madgwick()
    a64, g64 = acc[:ahrs_n].astype(float), np.radians(gyr[:ahrs_n].astype(float))
    q = np.zeros((ahrs_n, 4))
    q[0] = [1, 0, 0, 0]

    def run_ahrs():
        for k in range(1, ahrs_n):
            q[k] = f.updateIMU(q[k - 1], g64[k], a64[k], dt=t[k] - t[k - 1])

    filt["ahrs Madgwick (Python, scaled from subset)"] = _timed(run_ahrs) * n / ahrs_n
    filt["VQF C++ updateBatch"] = _timed(lambda: vqf_orientation(acc, gyr, t))
    filt["VQF offlineVQF"] = _timed(lambda: vqf_orientation(acc, gyr, t, offline=True))
    filt["imufusion (per-sample loop)"] = _timed(lambda: fusion_orientation(acc, gyr, t))
    return {"n_samples": n, "stages_s": stages, "filters_s": filt,
            "peak_rss_mb": child["rss"] / 1024, "processing_total_s": sum(stages.values())}


def _timed(fn) -> float:
    t0 = time.perf_counter()
    fn()
    return time.perf_counter() - t0


def accuracy(reg_path: Path, seeds: list[int], fusion: bool) -> tuple[pd.DataFrame, pd.DataFrame]:
    from eits.compare import bench_scores

    reg = load_registry(reg_path)
    rows, bench_rows = [], []
    for s in seeds:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            res = process(f"p{s}", registry=reg, keep_arrays=True, cache=False, progress=False,
                          params=WHOLE)
            truth = Truth.load(res.patient.truth)
            table, _, _ = compare_models(res, vqf="offline", fusion=fusion, truth=truth,
                                         workers=1)
            rows.append(table.assign(seed=s))
            del res
            sc = bench_scores(f"b{s}", registry=reg, cache=False)
        pooled = sc[sc.period == "all"]
        bench_rows.append(pooled.assign(seed=s))
    return pd.concat(rows), pd.concat(bench_rows)


def orientation_tables(quick: bool) -> list[str]:
    """The markdown tables of benchmarks/bench_orientation.py (the BROAD trials with optical
    truth, simulated patients, sensitivity, speed and memory of each estimator), run in a
    child process."""
    cmd = [sys.executable, str(HERE / "bench_orientation.py"), *(["--quick"] if quick else [])]
    out = subprocess.run(cmd, capture_output=True, text=True, check=True).stdout
    keep = [ln for ln in out.splitlines() if ln.startswith(("#", "|")) or not ln.strip()
            or ln[:1].isdigit()]
    return ["\n# Orientation estimators (`benchmarks/bench_orientation.py`)\n",
            *[("#" + ln) if ln.startswith("## ") else ln for ln in keep]]


def other_sections(out: Path) -> list[str]:
    """What the other benchmarks wrote into ``out``/RESULTS.md (``make bench-clinical``,
    about 20 minutes; the accelerometer-only, multi-day and memory sections): every line
    from the first section of another script (``<!-- name: benchmarks/... -->``) to the
    end, kept as it is when this script rewrites the file."""
    path = out / "RESULTS.md"
    text = path.read_text() if path.exists() else ""
    found = re.search(r"^<!-- [\w-]+: benchmarks/", text, flags=re.M)
    return ["", text[found.start():].rstrip("\n")] if found else []


def write_results(out: Path, sp: dict, acc: pd.DataFrame, bench: pd.DataFrame, args,
                  run_s: float, orientation_md: list[str] | None = None) -> None:
    n = sp["n_samples"]
    ours = sp["filters_s"]["eits madgwick (numba)"]
    acc_mean = acc.drop(columns=["seed"]).groupby("method", sort=False).mean()
    bench_oos = bench[bench.scoring == "out-of-sample"].groupby("model", sort=False)[
        "sum_deg"].mean()
    results = {
        "eits_version": __version__, "git_commit": git_commit(), "quick": args.quick,
        "seeds": args.seeds, "run_s": run_s,
        "speed": {**sp, "filters_ratio_to_eits": {k: v / ours for k, v in
                                                  sp["filters_s"].items()}},
        "accuracy_patients_mean": acc_mean.reset_index().to_dict(orient="records"),
        "accuracy_patients": acc.to_dict(orient="records"),
        "bench_eq6_out_of_sample_mean_deg": bench_oos.to_dict(),
    }
    out.mkdir(parents=True, exist_ok=True)
    (out / "results.json").write_text(json.dumps(results, indent=1, default=float))
    md = [f"# Benchmark results\n\nWritten by `make bench` (`benchmarks/bench.py`), eits "
          f"{__version__}, commit {git_commit()}, {time.strftime('%Y-%m-%d')}, "
          f"{'QUICK (tiny input)' if args.quick else 'full'} run in {run_s:.0f} s on this "
          "machine (2 cores). Simulated data: see `eits.simulate`.\n",
          f"## Speed: {n:,} samples ({n / 200 / 3600:.1f} h at 200 Hz)\n",
          "| stage | s | ns/sample |", "|---|---:|---:|"]
    for k, v in sp["stages_s"].items():
        md.append(f"| {k} | {v:.2f} | {v / n * 1e9:.0f} |")
    md.append(f"| **total** | **{sp['processing_total_s']:.2f}** | "
              f"{sp['processing_total_s'] / n * 1e9:.0f} |")
    md += [f"\nPeak resident memory of the whole pipeline: **{sp['peak_rss_mb']:.0f} MB**.\n",
           "| orientation filter, same input | s | ns/sample | x eits |", "|---|---:|---:|---:|"]
    for k, v in sp["filters_s"].items():
        md.append(f"| {k} | {v:.2f} | {v / n * 1e9:.0f} | {v / ours:.1f} |")
    cols = ["heading_rms_deg", "tilt_rms_deg", "sector_diff_gravity_all_pct",
            "sector_diff_thesis_all_pct", "sector_diff_gravity_first 3 h_pct",
            "sector_diff_gravity_hours 3-24_pct"]
    md += [f"\n## Accuracy on simulated patients (mean over seeds {args.seeds})\n",
           "Heading and tilt: RMS error against the truth over the whole recording, after "
           "removing each method's constant heading offset. Sector difference: % of time in a "
           "different cell of the sector plot than the truth (half the L1 distance of the "
           "normalised histograms).\n",
           "| method | heading RMS (deg) | tilt RMS (deg) | sector diff, gravity form, all (%) | "
           "sector diff, thesis form, all (%) | gravity, first 3 h (%) | gravity, hours 3-24 "
           "(%) |", "|---|---:|---:|---:|---:|---:|---:|"]
    for m, r in acc_mean.iterrows():
        md.append(f"| {m} | " + " | ".join(f"{r.get(c, np.nan):.2f}" for c in cols) + " |")
    md += ["\n## Thesis eq. 6 on simulated bench recordings (out of sample, mean over seeds)\n",
           "| model | summed RMSE roll + pitch + yaw (deg) |", "|---|---:|"]
    for m, v in bench_oos.items():
        md.append(f"| {m} | {v:.3f} |")
    md += orientation_md or []
    (out / "RESULTS.md").write_text("\n".join(md) + "\n")
    print("\n".join(md))


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true", help="tiny input (for the tests)")
    ap.add_argument("--out", default=str(HERE))
    ap.add_argument("--seeds", type=int, default=3)
    args = ap.parse_args()
    t0 = time.perf_counter()
    hours, bench_hours, n_seeds = (0.3, 1, 1) if args.quick else (24.0, 7, args.seeds)
    args.seeds = list(range(n_seeds))
    with tempfile.TemporaryDirectory() as tmp:
        reg = make_project(Path(tmp), args.seeds, hours, bench_hours)
        sp = speed(reg, "p0", ahrs_n=2000 if args.quick else 20000)
        acc, bench = accuracy(reg, args.seeds, fusion=True)
    orientation_md = orientation_tables(args.quick) + other_sections(Path(args.out))
    write_results(Path(args.out), sp, acc, bench, args, time.perf_counter() - t0,
                  orientation_md)
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(f"\nbench: {time.perf_counter() - t0:.0f} s, this process peaked at {peak:.0f} MB; "
          f"wrote {Path(args.out) / 'results.json'} and RESULTS.md")


if __name__ == "__main__":
    os.environ.setdefault("PYTHONWARNINGS", "ignore")
    main()
