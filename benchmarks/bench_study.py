"""Time a whole simulated study from raw files: ``eits study`` twice (prints, writes nothing
in the repository).

Stages: simulate the study (``eits.simulate.make_study``), calibrate its sensor, the first
study run (every report built, in ``--jobs`` processes), then a second run with nothing
changed (nothing reprocessed: hashing the recordings and notebook 05 only).

    .venv/bin/python benchmarks/bench_study.py --patients 4 --hours 24
    .venv/bin/python benchmarks/bench_study.py --patients 20 --hours 24   # the target

``--folder`` keeps the study folder (and reuses its recordings when they are there);
by default a temporary folder is used and removed. The package's code hash is checked
before and after: another engineer's edit in a shared work tree between the two runs
makes every report stale, which the script reports instead of a misleading time.
"""

from __future__ import annotations

import argparse
import os
import resource
import shutil
import sys
import tempfile
import time
import warnings
from pathlib import Path


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--patients", type=int, default=20)
    ap.add_argument("--hours", type=float, default=24.0)
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--fs", type=float, default=200.0, help="sample rate, Hz")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--folder", default=None, help="study folder to keep (and reuse)")
    args = ap.parse_args(argv)

    from eits.calibration import run_calibration
    from eits.config import load_registry
    from eits.pipeline import code_hash
    from eits.simulate import make_study
    from eits.study import StudyParams, run_study

    tmp = None
    root = Path(args.folder) if args.folder else Path(tempfile.mkdtemp(prefix="eits-study-"))
    if not args.folder:
        tmp = root
    registry = root / "data" / "patients.toml"
    times = {}
    try:
        t0 = time.perf_counter()
        if not registry.exists():
            make_study(root / "data" / "raw", args.patients, args.seed, hours=args.hours,
                       fs_hz=args.fs, registry=registry)
            times["simulate"] = time.perf_counter() - t0
        os.environ["EITS_REGISTRY"] = str(registry)
        reg = load_registry(registry)
        t1 = time.perf_counter()
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            for dev in reg.sensors:
                run_calibration(dev, save=True, registry=reg)
        times["calibrate"] = time.perf_counter() - t1
        size_mb = sum(e.recording.stat().st_size for e in reg.patients.values()) / 1e6
        print(f"study: {len(reg.patients)} patients x {args.hours:g} h at {args.fs:g} Hz "
              f"({size_mb:.0f} MB of .cwa), {os.cpu_count()} CPUs, jobs {args.jobs}, "
              f"load average {os.getloadavg()[0]:.1f}")
        code0 = code_hash.__wrapped__()
        p = StudyParams(jobs=args.jobs)
        t2 = time.perf_counter()
        cpu0 = _cpu_s()
        run1 = run_study(reg, params=p, progress=False,
                         log=lambda s: print("  " + s, flush=True))
        times["first run (eits study)"] = time.perf_counter() - t2
        cpu1 = _cpu_s() - cpu0
        code1 = code_hash.__wrapped__()
        t3 = time.perf_counter()
        run2 = run_study(reg, params=p, progress=False)
        times["second run, nothing changed"] = time.perf_counter() - t3
        code2 = code_hash.__wrapped__()
        print("stage                                     seconds")
        for name, sec in times.items():
            print(f"  {name:<40s} {sec:7.1f}")
        for label, run in (("first run", run1), ("second run", run2)):
            print(f"{label}: built {len(run.built)}, failed {len(run.errors)}")
            for name, sec in run.timings_s.items():
                print(f"  {name:<40s} {sec:7.1f}")
        if run1.built:
            per = sorted(run1.built.values())
            print(f"per patient report (in its worker): median {per[len(per) // 2]:.0f} s, "
                  f"max {per[-1]:.0f} s; stages, median over patients:")
            stages = {}
            for d in run1.report_timings_s.values():
                for k, v in d.items():
                    stages.setdefault(k, []).append(v)
            for k, v in stages.items():
                print(f"  {k:<40s} {sorted(v)[len(v) // 2]:7.1f}")
        n_cpu = min(args.jobs, os.cpu_count() or 1)
        print(f"first run CPU time (this process and its workers and kernels): {cpu1:.0f} s; "
              f"on {n_cpu} otherwise idle cores that is at least {cpu1 / n_cpu:.0f} s wall "
              f"(measured wall {times['first run (eits study)']:.0f} s)")
        total = times["calibrate"] + times[
            "first run (eits study)"]
        print(f"from raw files (calibration + first run): {total:.0f} s "
              f"= {total / 60:.1f} min")
        if code1 != code0 or code2 != code1:
            print("note: the package's source changed during the benchmark (shared work "
                  "tree); both runs used the code hash this process computed first, so the "
                  "second run still found every report current", file=sys.stderr)
    finally:
        if tmp is not None:
            shutil.rmtree(tmp, ignore_errors=True)
    return 0


def _cpu_s() -> float:
    """User + system CPU seconds of this process and its finished descendants."""
    me = resource.getrusage(resource.RUSAGE_SELF)
    kids = resource.getrusage(resource.RUSAGE_CHILDREN)
    return me.ru_utime + me.ru_stime + kids.ru_utime + kids.ru_stime


if __name__ == "__main__":
    sys.exit(main())
