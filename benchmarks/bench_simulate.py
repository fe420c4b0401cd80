"""Time to generate and write a simulated 24 h, 200 Hz patient recording (issue: <= 30 s).

Usage: python benchmarks/bench_simulate.py [--hours 24] [--seed 0]
"""

from __future__ import annotations

import argparse
import os
import resource
import tempfile
import time

from eits.simulate import PatientParams, simulate_patient, write_simulation


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--hours", type=float, default=24.0)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    t0 = time.perf_counter()
    sim = simulate_patient(PatientParams(duration_h=args.hours), seed=args.seed)
    t_gen = time.perf_counter() - t0
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        cwa, truth = write_simulation(sim, os.path.join(tmp, "patient.cwa"))
        t_write = time.perf_counter() - t0
        size_mb, truth_mb = os.path.getsize(cwa) / 1e6, os.path.getsize(truth) / 1e6
    n = sim.recording.n_samples
    peak_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(f"simulate_patient: {args.hours:g} h, {n:,} samples")
    print(f"  generate {t_gen:6.2f} s   write .cwa + truth {t_write:5.2f} s   "
          f"total {t_gen + t_write:6.2f} s")
    print(f"  .cwa {size_mb:.1f} MB, truth {truth_mb:.1f} MB, peak RSS {peak_mb:.0f} MB")


if __name__ == "__main__":
    main()
