"""Drift-model accuracy on the simulated demo bench recording and the 24 h demo patient.

Targets (issue 5): on the 7 h bench recording the best model's summed eq. 6 RMSE (out of
sample) <= 10 % of calibrated-only; on the 24 h demo patient the best model's heading error
RMS <= 1/10 of calibrated-only and no worse than VQF offline. Needs `make demo-data` and the
demo sensor's calibration (`make calibration`).
Usage: python benchmarks/bench_drift.py [--no-patient] [--no-bench]
"""

from __future__ import annotations

import argparse
import warnings

from eits.calibration import apply, load_calibration
from eits.compare import compare_models, score_models
from eits.config import load_registry
from eits.evaluation import reference_table
from eits.io import read_cwa
from eits.params import PipelineParams
from eits.pipeline import process
from eits.simulate import Truth
from eits.stationary import still_periods


def bench(bid: str = "demo-bench") -> None:
    reg = load_registry()
    b = reg.bench[bid]
    raw = read_cwa(b.recording)
    rec = apply(raw, load_calibration(b.sensor))
    periods, _ = still_periods(rec)
    ref = reference_table(rec, b.reference_periods_min)
    s = score_models(rec, periods, ref, raw=raw)
    pooled = s[s.period == "all"].pivot(index="model", columns="scoring", values="sum_deg")
    base = pooled.loc["calibrated", "out-of-sample"]
    best = pooled["out-of-sample"].drop(["calibrated", "raw"], errors="ignore").idxmin()
    print(f"bench {bid}: summed eq. 6 RMSE (roll + pitch + yaw, deg) over {len(ref)} reference "
          "periods")
    print(pooled.round(3).to_string())
    ratio = pooled.loc[best, "out-of-sample"] / base
    print(f"  best out of sample: {best}, {pooled.loc[best, 'out-of-sample']:.3f} deg = "
          f"{100 * ratio:.1f} % of calibrated-only (target <= 10 %): "
          f"{'ok' if ratio <= 0.10 else 'FAIL'}")


def patient(pid: str = "demo") -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        # the arrays whole in memory: VQF's offline batch needs them
        res = process(pid, keep_arrays=True, cache=False, progress=False,
                      params=PipelineParams.from_dict({"chunk.chunk_h": 0.0}))
        truth = Truth.load(res.patient.truth)
        table, _, _ = compare_models(res, vqf="offline", truth=truth)
    print(f"\npatient {pid}: 24 h heading and tilt error against the simulated truth (deg)")
    print(table.round(3).to_string(index=False))
    t = table.set_index("method")
    base = t.loc["calibrated only", "heading_rms_deg"]
    models = t.drop(["calibrated only", "VQF (offline)"])
    best = models["heading_rms_deg"].idxmin()
    h = models.loc[best, "heading_rms_deg"]
    v = t.loc["VQF (offline)", "heading_rms_deg"]
    thesis = t.loc["linear_regression", "heading_rms_deg"]
    print(f"  best: {best} {h:.2f} deg = 1/{base / h:.0f} of calibrated-only ({base:.1f}; "
          f"target <= 1/10): {'ok' if h <= base / 10 else 'FAIL'}; VQF offline {v:.2f}: "
          f"{'ok' if h <= v else 'FAIL'}; thesis model {thesis:.2f}")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--no-bench", action="store_true")
    ap.add_argument("--no-patient", action="store_true")
    args = ap.parse_args()
    if not args.no_bench:
        bench()
    if not args.no_patient:
        patient()


if __name__ == "__main__":
    main()
