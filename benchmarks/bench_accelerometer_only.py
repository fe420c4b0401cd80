"""The same living-head days with and without a gyroscope (issue 25): what the gravity form
loses when only the accelerometer is recorded (an AX3, an AX6 with its gyroscope off).

Each case and seed of :mod:`bench_clinical` (a breathing head, still supine sleep, off-head
spells on a pillow or a table, a recording that starts on the head) is simulated once and
written twice: as the AX6 recorded it (6 axes) and with the gyroscope off (3 axes, the same
accelerometer samples). Both are processed *found* (the registry lists no off-head spell or
re-taping) and scored against the truth with :func:`bench_clinical.score`, plus the tilt
error of every counted epoch (the angle between the estimated and the true upward
direction in head coordinates, so the mount's error is included). Printed side by side:
time within 30 deg against the truth (pp), the clinical sector histogram's difference (% of
time), worn time counted as off the head (min), off-head time counted as worn (min per
spell), and the tilt error's RMS and 95th percentile (deg).

The seeds (200-202) were not used to set any threshold. Usage:
``python benchmarks/bench_accelerometer_only.py [--hours 10] [--seeds 200 201 202]``. Writes
benchmarks/out/accelerometer_only.json and the section between the ``accelerometer-only``
markers of benchmarks/RESULTS.md.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import tempfile
import time
import warnings
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))
import bench_clinical as clinical  # noqa: E402  (a benchmark beside another)
from bench_clinical import (  # noqa: E402
    CASES,
    DEVICE,
    case_params,
    score,
    sensor_setup,
    truth_registry,
)

from eits import fsutil, posture  # noqa: E402
from eits.config import load_registry  # noqa: E402
from eits.epochs import truth_epochs  # noqa: E402
from eits.pipeline import process  # noqa: E402
from eits.simulate import Truth, simulate_patient  # noqa: E402
from eits.simulate.truth import write_simulation  # noqa: E402

HERE = Path(__file__).parent
OUT = HERE / "out" / "accelerometer_only.json"
RESULTS = HERE / "RESULTS.md"
MARKERS = ("<!-- accelerometer-only: benchmarks/bench_accelerometer_only.py -->",
           "<!-- /accelerometer-only -->")


def tilt_error(res, truth: Truth) -> dict:
    """RMS and 95th percentile of the angle between the estimated and the true upward
    direction over the counted epochs that the truth has worn, deg."""
    ep = res.posture()
    df = ep.df
    tr = truth_epochs(truth, float(df["t_s"].iloc[0]), len(df), ep.epoch_s)
    keep = (df["included"].to_numpy(bool) & tr["valid"].to_numpy(bool)
            & (tr["true_status"].astype(str).to_numpy() == "worn"))
    a = df.loc[keep, ["up_x", "up_y", "up_z"]].to_numpy(np.float64)
    b = tr.loc[keep, ["up_x", "up_y", "up_z"]].to_numpy(np.float64)
    err = np.degrees(np.arccos(np.clip(np.sum(a * b, axis=1), -1.0, 1.0)))
    tilt_diff = np.abs(posture.tilt_deg(a) - posture.tilt_deg(b))
    return {"up_err_rms_deg": float(np.sqrt(np.mean(err ** 2))) if len(err) else np.nan,
            "up_err_p95_deg": float(np.percentile(err, 95)) if len(err) else np.nan,
            "tilt_err_rms_deg": float(np.sqrt(np.mean(tilt_diff ** 2))) if len(err) else np.nan}


def run(root: Path, cases, seeds, hours: float) -> list[dict]:
    raw = root / "data" / "raw"
    sensors, errors = sensor_setup(root, seeds)
    rows = []
    for case in cases:
        for s in seeds:
            p = case_params(case, hours, np.random.default_rng([s, CASES.index(case)]))
            sim = simulate_patient(p, errors[s], seed=s, device_id=DEVICE + s)
            name = f"{case}{s}"
            write_simulation(sim, raw / f"{name}.cwa")
            acc = dataclasses.replace(sim, recording=sim.recording.replace(
                gyr_dps=None, device=dataclasses.replace(sim.recording.device,
                                                         gyr_range_dps=None)))
            write_simulation(acc, raw / f"{name}_acc.cwa")
            del sim, acc
            truth = Truth.load(raw / f"{name}.truth.npz")
            reg_path = root / "data" / f"{name}.toml"
            reg_path.write_text(sensors + "".join(
                truth_registry(truth, f"{name}_{how}", f"data/raw/{name}{suffix}.cwa",
                               DEVICE + s, p, False, f"data/raw/{name}.truth.npz")
                for how, suffix in (("gyro", ""), ("acc", "_acc"))))
            reg = load_registry(reg_path)
            for how in ("gyro", "acc"):
                t = time.perf_counter()
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore")
                    res = process(f"{name}_{how}", registry=reg, cache=False, progress=False)
                    sc = score(res, truth)
                    sc.update(tilt_error(res, truth))
                rows.append({"case": case, "seed": s, "how": how,
                             "run_s": time.perf_counter() - t, **sc})
                print(f"{case} seed {s} {how}: {rows[-1]['run_s']:.1f} s", file=sys.stderr)
    return rows


def _mean(rows, key):
    v = [r[key] for r in rows if r.get(key) is not None and np.isfinite(r[key])]
    return float(np.mean(v)) if v else float("nan")


def _worst(rows, key):
    v = [abs(r[key]) for r in rows if r.get(key) is not None and np.isfinite(r[key])]
    return float(np.max(v)) if v else float("nan")


def _spell_worn(rows):
    v = [sp["counted_worn_min"] for r in rows for sp in r["spells"]]
    return float(np.max(v)) if v else float("nan")


def table(rows: list[dict], hours: float, seeds) -> str:
    head = ("| case | sensor | within 30 deg vs truth, worst (pp) | sector diff., worst (%) | "
            "worn counted off, worst (min) | off-head counted worn, worst (min/spell) | "
            "up-vector error RMS, mean (deg) | p95, mean (deg) | run (s) |")
    lines = [f"Seeds {list(seeds)}, {hours:g} h days, found (nothing told); the same "
             "accelerometer samples with and without the gyroscope.", "", head,
             "|" + "---|" * 9]
    for case in dict.fromkeys(r["case"] for r in rows):
        for how, label in (("gyro", "AX6 (6 axes)"), ("acc", "accelerometer only")):
            sel = [r for r in rows if r["case"] == case and r["how"] == how]
            lines.append(
                f"| {case} | {label} | {_worst(sel, 'within30_diff_pp'):.2f} | "
                f"{_worst(sel, 'sector_diff_pct'):.2f} | {_worst(sel, 'worn_as_off_min'):.1f} | "
                f"{_spell_worn(sel):.1f} | {_mean(sel, 'up_err_rms_deg'):.2f} | "
                f"{_mean(sel, 'up_err_p95_deg'):.2f} | {_mean(sel, 'run_s'):.1f} |")
    g = [r for r in rows if r["how"] == "gyro"]
    a = [r for r in rows if r["how"] == "acc"]
    lines += ["", f"Over every case: up-vector error RMS {_mean(g, 'up_err_rms_deg'):.2f} deg "
                  f"with the gyroscope, {_mean(a, 'up_err_rms_deg'):.2f} deg without; time within "
                  f"30 deg against the truth worst {_worst(g, 'within30_diff_pp'):.2f} pp / "
                  f"{_worst(a, 'within30_diff_pp'):.2f} pp."]
    return "\n".join(lines)


def write_results(path: Path, md: str) -> None:
    """Replace the section between :data:`MARKERS` of ``path`` (added at the end if absent)."""
    title = "## Without a gyroscope (`benchmarks/bench_accelerometer_only.py`, issue 25)"
    clinical.write_results(path, f"{title}\n\n{md}", MARKERS)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--hours", type=float, default=10.0)
    ap.add_argument("--seeds", type=int, nargs="+", default=[200, 201, 202])
    ap.add_argument("--cases", nargs="+", default=[c for c in CASES if c != "breathing"]
                    + ["breathing"])
    ap.add_argument("--results", type=Path, default=RESULTS)
    args = ap.parse_args(argv)
    with tempfile.TemporaryDirectory(prefix="eits-acc-only-") as tmp:
        rows = run(Path(tmp), args.cases, args.seeds, args.hours)
    OUT.parent.mkdir(exist_ok=True)
    fsutil.write_text(OUT, json.dumps(rows, indent=1, default=str))
    md = table(rows, args.hours, args.seeds)
    print(md)
    write_results(args.results, md)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
