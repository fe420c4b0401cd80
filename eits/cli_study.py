"""``eits study``: every registered patient's report brought up to date, then the study
page ``reports/study/index.html`` with ``reports/study/patients.csv`` (:mod:`eits.study`).

Only reports that are missing or stale (their key differs from the one the pipeline would
compute now) are built, in parallel over patients (``-j/--jobs``, processes, or the
workers of a Dask cluster with ``--scheduler``); a patient whose report fails is a row of
the table with its error, and the study goes on.
"""

from __future__ import annotations

import contextlib
import time


def _jobs(text: str) -> int:
    try:
        n = int(text)
    except ValueError:
        n = 0
    if n < 1:
        raise ValueError(f"--jobs {text}: give a whole number >= 1")
    return n


def cmd_study(args) -> int:
    from eits import fsutil
    from eits.config import load_registry
    from eits.params import PipelineParams
    from eits.study import StudyParams, run_study
    from eits.workers import cluster_executor

    t0 = time.perf_counter()
    jobs = _jobs(args.jobs)
    reg = load_registry(check_files=False)
    if args.out is not None:
        fsutil.refuse_raw(args.out, reg.raw_dir, "--out")
    params = StudyParams(jobs=jobs, retry_failed=args.retry_failed,
                         deidentify=args.deidentify)
    progress = False if args.no_progress else None
    run_params = PipelineParams.from_assignments(args.sets)
    with (cluster_executor(args.scheduler) if args.scheduler
          else contextlib.nullcontext()) as executor:
        run = run_study(reg, args.out, params, run_params=run_params, progress=progress,
                        log=print, executor=executor)
    counts = run.plan["state"].value_counts().to_dict()
    print("patients: " + ", ".join(f"{n} {s}" for s, n in sorted(counts.items())))
    for pid, err in sorted(run.errors.items()):
        print(f"  {pid}: FAILED: {err}")
    for name, sec in run.timings_s.items():
        print(f"  {name:<40s} {sec:6.1f} s")
    print(f"wrote {run.folder}/index.html and patients.csv in {time.perf_counter() - t0:.1f} s")
    if run.deidentified is not None:
        print(f"wrote {run.deidentified}: the de-identified export to hand out; the codes' "
              f"key, {reg.relative(reg.key_file)}, stays in the study folder")
    return 0


def add_cli(sub) -> None:
    """Add ``eits study`` to the subcommands ``sub`` of the ``eits`` parser."""
    s = sub.add_parser("study", help="bring every patient's report up to date and write "
                                     "reports/study/ (index.html, patients.csv)")
    s.add_argument("-j", "--jobs", default="2",
                   help="patients processed at once, in separate processes (default 2; "
                        "with --scheduler, the cluster's workers decide)")
    s.add_argument("--scheduler", default=None, metavar="tcp://HOST:PORT|local:N",
                   help="build the reports on a Dask cluster: a running scheduler's address, "
                        "or local:N for N worker processes here; its workers must see the "
                        "study folder at the same path (needs pip install 'eits[cluster]')")
    s.add_argument("--out", default=None,
                   help="reports folder (default: reports/ of the study folder)")
    s.add_argument("--retry-failed", action="store_true",
                   help="build again the reports that failed before with the same inputs")
    s.add_argument("--set", action="append", default=[], metavar="NAME=VALUE", dest="sets",
                   help="a run parameter of every patient's report, as for eits report "
                        "(--set drift_model=nmni --set stationary.outlier_dps=0.05)")
    s.add_argument("--deidentify", action="store_true",
                   help="also write reports/study/deidentified.zip: exports and patients.csv "
                        "with times as hours since surgery, no dates, clock times, serials "
                        "or ids (patients as codes of data/study_key.csv); the registry's "
                        "[study] deidentify = true does the same")
    s.add_argument("--no-progress", action="store_true", help="no progress bar")
    s.set_defaults(func=cmd_study)
