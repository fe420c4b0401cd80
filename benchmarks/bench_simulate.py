"""Time to generate and write a simulated 24 h, 200 Hz patient recording (issue: <= 30 s),
a real study day (table before surgery, an off-head spell, removal, table after) and,
with ``--demo``, the whole demo data (:func:`eits.simulate.make_demo`).

Usage: python benchmarks/bench_simulate.py [--hours 24] [--seed 0] [--demo]
"""

from __future__ import annotations

import argparse
import os
import resource
import tempfile
import time

from eits.simulate import PatientParams, make_demo, simulate_patient, write_simulation


def study_day(hours: float) -> PatientParams:
    """1.5 h before surgery, worn ``hours`` with a 30 min off-head spell, 0.5 h after removal
    (shortened for short runs)."""
    if hours < 0.1:  # too short for removal and a spell: the table before surgery only
        return PatientParams(duration_h=hours, pre_surgery_h=0.05)
    spells = ((0.4 * hours, min(0.5, 0.05 * hours)),) if hours >= 1 else ()
    return PatientParams(duration_h=hours, pre_surgery_h=min(1.5, hours / 4), removal_h=hours,
                         after_removal_h=min(0.5, hours / 8), off_head_spells=spells)


def run(label: str, params: PatientParams, seed: int) -> None:
    t0 = time.perf_counter()
    sim = simulate_patient(params, seed=seed)
    t_gen = time.perf_counter() - t0
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        cwa, truth = write_simulation(sim, os.path.join(tmp, "patient.cwa"))
        t_write = time.perf_counter() - t0
        size_mb, truth_mb = os.path.getsize(cwa) / 1e6, os.path.getsize(truth) / 1e6
    n = sim.recording.n_samples
    hours = (sim.recording.t_s[-1] - sim.recording.t_s[0]) / 3600
    peak_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(f"{label}: {hours:.2f} h recorded, {n:,} samples, "
          f"states {' > '.join(dict.fromkeys(sim.truth.states().status))}")
    print(f"  generate {t_gen:6.2f} s   write .cwa + truth {t_write:5.2f} s   "
          f"total {t_gen + t_write:6.2f} s   ({1e9 * (t_gen + t_write) / n:.0f} ns/sample)")
    print(f"  .cwa {size_mb:.1f} MB, truth {truth_mb:.1f} MB, peak RSS {peak_mb:.0f} MB")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--hours", type=float, default=24.0)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--demo", action="store_true", help="also time make_demo (about 30 s)")
    args = ap.parse_args()
    simulate_patient(PatientParams(duration_h=0.01), seed=0)  # compile the kernels first
    run(f"simulate_patient {args.hours:g} h", PatientParams(duration_h=args.hours), args.seed)
    run(f"study day ({args.hours:g} h worn)", study_day(args.hours), args.seed)
    if args.demo:
        with tempfile.TemporaryDirectory() as tmp:
            t0 = time.perf_counter()
            files = make_demo(tmp)
            size = sum(os.path.getsize(f) for f in files) / 1e6
            print(f"make_demo: {time.perf_counter() - t0:.1f} s, {len(files)} files, {size:.0f} MB")


if __name__ == "__main__":
    main()
