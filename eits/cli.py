"""The ``eits`` command.

Subcommands: ``info`` (what a .cwa file holds), ``convert`` (to Parquet or CSV),
``simulate`` (synthetic recordings with ground truth), ``demo`` (the demo data),
``report``, ``notebook``, ``patients``, ``check-id``, ``study`` (every patient and the
cohort page).

Every error a user can cause (bad input, a missing or unwritable file or folder, a full
disk, a closed pipe, a bad argument) is printed as one line naming the file, key or
argument and what to do, with exit status 2; no traceback (``--debug`` shows it). Ctrl-C
exits with status 130 and leaves every output either as it was or complete.
"""

from __future__ import annotations

import argparse
import sys
import warnings
from pathlib import Path


def _fmt_time(t_s: float) -> str:
    import pandas as pd

    return str(pd.Timestamp(t_s, unit="s").round("ms"))


def _read(path):
    """:func:`eits.io.read_recording` of a regular file (any format it reads), a lack of
    memory as one line naming it."""
    from eits import fsutil
    from eits.io import read_recording

    fsutil.regular_file(path, "recording")  # /dev/zero is not an empty recording
    try:
        return read_recording(path)
    except MemoryError as exc:
        raise fsutil.out_of_memory(path, exc) from None


def cmd_info(args) -> int:
    from eits.io import CwaWarning

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", CwaWarning)  # printed below from qc
        rec = _read(args.file)
    d, qc = rec.device, rec.qc
    gyr = f"+-{d.gyr_range_dps:g} deg/s" if d.gyr_range_dps else "off"
    lines = [
        f"file            {rec.source}",
        f"device          {d.hardware} id {d.device_id}, session {d.session_id}, "
        f"firmware {d.firmware}",
        f"ranges          accelerometer +-{d.acc_range_g:g} g, gyroscope {gyr}",
        f"rate            nominal {d.fs_nominal_hz:g} Hz, effective {rec.fs_hz:.3f} Hz",
        f"samples         {rec.n_samples} in {qc['n_blocks_read']} blocks",
        f"time            {_fmt_time(rec.t_s[0])} -> {_fmt_time(rec.t_s[-1])} "
        f"(device clock), {rec.duration_s:.1f} s",
        f"segments        {len(rec.segments)}",
    ]
    for g in qc["gaps"].itertuples():
        lines.append(
            f"  gap           at {_fmt_time(g.t_start_s)}: {g.duration_s:.3f} s ({g.reason})"
        )
    lines += [
        f"skipped blocks  {qc['n_blocks_skipped']} of {qc['n_blocks_in_file']}"
        + (f" (first at byte {int(qc['skipped_blocks'].offset_bytes.iloc[0])})"
           if qc["n_blocks_skipped"] else ""),
        f"clipped         accelerometer {qc['clipped_acc']}"
        + (f", gyroscope {qc['clipped_gyr']}" if rec.gyr_dps is not None else "")
        + " (x, y, z)",
        f"temperature     {qc['temp_range_c'][0]:.1f} .. {qc['temp_range_c'][1]:.1f} deg C",
        f"AX6 axis swap   {qc['ax6_swap_corrected_samples']} samples corrected",
    ]
    for label, key in (("bad block times", "n_blocks_bad_time"),
                       ("duplicate blocks", "n_blocks_duplicate"),
                       ("reordered blocks", "n_blocks_out_of_order"),
                       ("other sessions", "n_blocks_session_mismatch")):
        if qc.get(key):
            lines.append(f"{label:<16}{qc[key]} (see eits.io.read_cwa qc['block_order'])")
    for c in qc.get("header_conflicts") or []:
        lines.append(f"header conflict {c}")
    if qc["truncated_bytes"]:
        lines.append(f"truncated       {qc['truncated_bytes']} bytes dropped at the end")
    if d.annotations and args.annotations:
        lines.append(f"annotation      {d.annotations}")
    elif d.annotations:  # OmGui users fill them with names: shown only when asked for
        lines.append(f"annotation      {len(d.annotations)} field(s), not shown (they may name "
                     "the patient); --annotations shows them")
    print("\n".join(lines))
    return 0


def cmd_convert(args) -> int:
    import pandas as pd

    from eits import fsutil
    from eits.config import output_rules

    src, out = Path(args.file), Path(args.out)
    fmt = args.format or ("csv" if out.suffix.lower() == ".csv" else "parquet")
    if out.exists() and src.exists() and out.resolve() == src.resolve():
        raise ValueError(f"convert: OUT {out} is the input file; choose another output path")
    # the one check of every writer: raw data, registered files, an existing OUT
    fsutil.check_output(out, "convert OUT", force=args.force, **output_rules())
    rec = _read(src)
    cols = {"t_s": rec.t_s}
    for i, ax in enumerate("xyz"):
        cols[f"acc_{ax}_g"] = rec.acc_g[:, i]
    if rec.gyr_dps is not None:
        for i, ax in enumerate("xyz"):
            cols[f"gyr_{ax}_dps"] = rec.gyr_dps[:, i]
    cols["temp_c"] = rec.temp_c()
    df = pd.DataFrame(cols)
    with fsutil.atomic_path(out) as tmp:  # Ctrl-C leaves no partial file
        if fmt == "csv":
            df.to_csv(tmp, index=False, float_format="%.6f")
        else:
            df.to_parquet(tmp, index=False)
    print(f"wrote {len(df)} samples to {out} ({fmt})")
    return 0


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="eits", description=__doc__.splitlines()[0])
    p.add_argument("--debug", action="store_true", help="show the traceback of an error")
    sub = p.add_subparsers(dest="command", required=True)
    s = sub.add_parser("info", help="print what a .cwa file holds")
    s.add_argument("file")
    s.add_argument("--annotations", action="store_true",
                   help="also print the header's annotation (OmGui's metadata fields, "
                        "which may hold names); never copied into a report or an export")
    s.set_defaults(func=cmd_info)
    s = sub.add_parser("convert", help="write a .cwa file as Parquet or CSV")
    s.add_argument("file")
    s.add_argument("out")
    s.add_argument("--format", choices=["parquet", "csv"], help="default: from the suffix")
    s.add_argument("--force", action="store_true", help="replace an existing OUT")
    s.set_defaults(func=cmd_convert)
    s = sub.add_parser("clean", help="delete the reports and cached results the toolkit "
                                      "wrote (only files its manifests list, unchanged)")
    s.set_defaults(func=cmd_clean)
    s = sub.add_parser("notebook", help="run a notebook with papermill into an HTML report")
    s.add_argument("name", help="notebook name in notebooks/, without .py")
    s.add_argument("--out", required=True, help="HTML file to write")
    s.add_argument("-p", "--param", action="append", default=[], metavar="KEY=VALUE")
    s.add_argument("--force", action="store_true",
                   help="replace an existing --out file the toolkit did not write")
    s.set_defaults(func=cmd_notebook)
    s = sub.add_parser("report", help="write reports/<patient>/ (notebooks 02-04 and an index)")
    s.add_argument("patient")
    s.add_argument("--set", action="append", default=[], metavar="NAME=VALUE", dest="sets",
                   help="a run parameter (eits.params.PipelineParams, dotted for a step's "
                        "own: --set drift_model=nmni --set stationary.outlier_dps=0.05)")
    s.add_argument("--force", action="store_true",
                   help="rebuild the report even when it is current")
    s.add_argument("--out", default=None, help="reports folder (default: reports/ of the "
                                               "study folder)")
    s.set_defaults(func=cmd_report)
    s = sub.add_parser("patients", help="list the registered patient ids, one per line")
    s.set_defaults(func=cmd_patients)
    s = sub.add_parser("check-id", help="exit 2 with the rule unless ID is a valid id")
    s.add_argument("id")
    s.add_argument("--kind", default="patient", choices=["patient", "bench", "sensor"])
    s.set_defaults(func=cmd_check_id)
    from eits.cli_simulate import add_cli
    from eits.cli_study import add_cli as add_study_cli

    add_cli(sub)
    add_study_cli(sub)
    return p


def cmd_report(args) -> int:
    from eits.params import PipelineParams
    from eits.reporting import build_patient_report

    times: dict[str, float] = {}
    out = build_patient_report(args.patient, args.out,
                               params=PipelineParams.from_assignments(args.sets),
                               force=args.force, timings=times)
    for name, sec in times.items():
        print(f"  {name:<40s} {sec:6.1f} s")
    if "report is current" in times:
        print(f"kept {out}/index.html: current (the same result, code and notebooks)")
    else:  # one run time: the index's "report run time" and summary.json's report_s
        print(f"wrote {out}/index.html (report run time {times.get('total', 0.0):.1f} s)")
    return 0


def cmd_patients(args) -> int:
    from eits.config import load_registry

    for pid in load_registry(check_files=False).patients:
        print(pid)
    return 0


def cmd_check_id(args) -> int:
    from eits.config import check_id

    check_id(args.id, args.kind)
    return 0


def cmd_clean(args) -> int:
    """The toolkit's own folders lose the files their manifests list and that are
    unchanged: ``reports/<id>`` and ``data/interim/<id>`` of the registered patients and
    benches, ``reports/study`` and ``reports/sensors``; nothing else (a copied report
    folder, its manifest with it, is a person's). A person's files stay, and so do folders
    that still hold any; a patient whose report is being built, or the study while it
    runs, is left alone (its lock)."""
    import contextlib

    from eits import fsutil
    from eits.config import load_registry
    from eits.reporting import STUDY_DIR

    reg = load_registry(check_files=False)
    reports, interim = reg.root / "reports", reg.interim_dir
    owned = {pid: [reports / pid, interim / pid] for pid in reg.patients}
    owned |= {bid: [interim / bid] for bid in reg.bench}
    owned[STUDY_DIR] = [reports / STUDY_DIR]
    owned["sensors"] = [reports / "sensors"]
    n, busy = 0, []
    if reports.is_dir() and not reports.is_symlink():  # what killed runs left
        from eits.reporting.publish import recover_all

        busy += recover_all(reports, reg.patients)
    for name, folders in owned.items():
        folders = [f for f in folders if f.is_dir() and not f.is_symlink()]
        if not folders:
            continue
        lock = (contextlib.nullcontext() if name not in (*reg.patients, STUDY_DIR)
                else fsutil.exclusive(reports / f".{name}.lock", name))
        try:
            with lock:
                for f in folders:
                    n += len(fsutil.remove_owned(f, reg.root, rmdir=True))
        except fsutil.SafetyError:
            busy.append(name)
    print(f"removed {n} file(s) the toolkit wrote; every other file is kept"
          + (f"; left alone while they run: {', '.join(sorted(set(busy)))}" if busy else ""))
    return 0


#: The manifest group of the pages ``eits notebook`` writes (the only files it rewrites
#: without --force).
NOTEBOOK_PAGES = "notebook page"


def cmd_notebook(args) -> int:
    from eits import fsutil
    from eits.reporting import run_notebook

    params = {}
    for item in args.param:
        key, sep, value = item.partition("=")
        if not sep or not key:
            raise ValueError(f"--param {item}: expected KEY=VALUE")
        params[key] = value
    from eits.config import output_rules

    # the registry, the files it names and raw data never; another existing file only
    # with --force, unless it is a page this command wrote before (its manifest)
    out = fsutil.check_output(Path(args.out).absolute(), "notebook --out", force=args.force,
                              own_group=NOTEBOOK_PAGES, **output_rules())
    seconds = run_notebook(args.name, params, out, owned=NOTEBOOK_PAGES)
    print(f"wrote {args.out} ({seconds:.1f} s)")
    return 0


def _message(exc: BaseException) -> str:
    """One line for an error a user can cause."""
    import errno

    if isinstance(exc, KeyError):
        return str(exc.args[0]) if exc.args else "unknown key"
    if isinstance(exc, OSError) and not str(exc).startswith(("convert", "no ")):
        what = exc.filename or ""
        fix = {errno.ENOSPC: "the disk is full; free space and run again",
               errno.EACCES: "permission denied; check the file's permissions",
               errno.EPERM: "permission denied; check the file's permissions",
               errno.ENOENT: "no such file or folder; check the path",
               errno.EISDIR: "is a folder; give a file name",
               errno.ENOTDIR: "a part of the path is not a folder",
               errno.EROFS: "read-only file system; write somewhere else"}.get(exc.errno)
        if fix:
            return f"{what}: {fix}" if what else fix
    return " ".join(str(exc).split()) or type(exc).__name__


def _user_errors() -> tuple:
    """The errors a user can cause: printed as one line, exit status 2 (imported when one
    occurred: a command that read a file has imported the reader already)."""
    from eits.config import ConfigError
    from eits.fsutil import SafetyError
    from eits.io import CwaFormatError

    return (CwaFormatError, ConfigError, SafetyError, OSError, ValueError, KeyError,
            RuntimeError)


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        rc = int(args.func(args) or 0)
        sys.stdout.flush()  # a closed pipe shows here, not at exit
        return rc
    except BrokenPipeError:  # `eits info f | head`: the reader went away; not an error
        import os

        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0
    except KeyboardInterrupt:
        print(f"eits {args.command}: interrupted; outputs are unchanged or complete",
              file=sys.stderr)
        return 130
    except MemoryError as exc:  # numpy's _ArrayMemoryError too: one line, not a traceback
        if args.debug:
            raise
        from eits.fsutil import out_of_memory

        msg = str(exc) if type(exc).__name__ == "OutOfMemory" else str(out_of_memory(None, exc))
        print(f"eits {args.command}: error: {msg}", file=sys.stderr)
        return 2
    except Exception as exc:
        if args.debug or not isinstance(exc, _user_errors()):
            raise
        print(f"eits {args.command}: error: {_message(exc)}", file=sys.stderr)
        return 2


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
