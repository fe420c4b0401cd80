"""The ``eits`` command.

Subcommands: ``info`` (what a .cwa file holds), ``convert`` (to Parquet or CSV),
``simulate`` (synthetic recordings with ground truth), ``demo`` (the demo data).
Errors in the input are printed as one line naming the file and what to do, with
exit status 2; no traceback.
"""

from __future__ import annotations

import argparse
import sys
import warnings
from pathlib import Path

import pandas as pd

from eits.io import CwaFormatError, CwaWarning, read_cwa


def _fmt_time(t_s: float) -> str:
    return str(pd.Timestamp(t_s, unit="s").round("ms"))


def cmd_info(args) -> int:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", CwaWarning)  # printed below from qc
        rec = read_cwa(args.file)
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
        f"clipped         accelerometer {qc['clipped_acc']}, gyroscope {qc['clipped_gyr']} "
        "(x, y, z)",
        f"temperature     {qc['temp_range_c'][0]:.1f} .. {qc['temp_range_c'][1]:.1f} deg C",
        f"AX6 axis swap   {qc['ax6_swap_corrected_samples']} samples corrected",
    ]
    if qc["truncated_bytes"]:
        lines.append(f"truncated       {qc['truncated_bytes']} bytes dropped at the end")
    if d.annotations:
        lines.append(f"annotation      {d.annotations}")
    print("\n".join(lines))
    return 0


def cmd_convert(args) -> int:
    rec = read_cwa(args.file)
    cols = {"t_s": rec.t_s}
    for i, ax in enumerate("xyz"):
        cols[f"acc_{ax}_g"] = rec.acc_g[:, i]
    if rec.gyr_dps is not None:
        for i, ax in enumerate("xyz"):
            cols[f"gyr_{ax}_dps"] = rec.gyr_dps[:, i]
    cols["temp_c"] = rec.temp_c()
    df = pd.DataFrame(cols)
    out = Path(args.out)
    fmt = args.format or ("csv" if out.suffix.lower() == ".csv" else "parquet")
    if fmt == "csv":
        df.to_csv(out, index=False, float_format="%.6f")
    else:
        df.to_parquet(out, index=False)
    print(f"wrote {len(df)} samples to {out} ({fmt})")
    return 0


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="eits", description=__doc__.splitlines()[0])
    sub = p.add_subparsers(dest="command", required=True)
    s = sub.add_parser("info", help="print what a .cwa file holds")
    s.add_argument("file")
    s.set_defaults(func=cmd_info)
    s = sub.add_parser("convert", help="write a .cwa file as Parquet or CSV")
    s.add_argument("file")
    s.add_argument("out")
    s.add_argument("--format", choices=["parquet", "csv"], help="default: from the suffix")
    s.set_defaults(func=cmd_convert)
    s = sub.add_parser("notebook", help="run a notebook with papermill into an HTML report")
    s.add_argument("name", help="notebook name in notebooks/, without .py")
    s.add_argument("--out", required=True, help="HTML file to write")
    s.add_argument("-p", "--param", action="append", default=[], metavar="KEY=VALUE")
    s.set_defaults(func=cmd_notebook)
    s = sub.add_parser("report", help="write reports/<patient>/ (notebooks 02-04 and an index)")
    s.add_argument("patient")
    s.add_argument("--out", default=None, help="reports folder (default: reports/)")
    s.set_defaults(func=cmd_report)
    s = sub.add_parser("patients", help="list the registered patient ids")
    s.set_defaults(func=cmd_patients)
    from eits.cli_simulate import add_cli

    add_cli(sub)
    return p


def cmd_report(args) -> int:
    import time

    from eits.reporting import REPO_ROOT, build_patient_report

    t0 = time.perf_counter()
    out = build_patient_report(args.patient, args.out or REPO_ROOT / "reports")
    print(f"wrote {out}/index.html in {time.perf_counter() - t0:.1f} s")
    return 0


def cmd_patients(args) -> int:
    from eits.config import load_registry

    print(" ".join(load_registry(check_files=False).patients))
    return 0


def cmd_notebook(args) -> int:
    from eits.reporting import run_notebook

    params = {}
    for item in args.param:
        key, sep, value = item.partition("=")
        if not sep:
            raise ValueError(f"--param {item}: expected KEY=VALUE")
        params[key] = value
    seconds = run_notebook(args.name, params, args.out)
    print(f"wrote {args.out} ({seconds:.1f} s)")
    return 0


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except (CwaFormatError, FileNotFoundError, ValueError, KeyError, RuntimeError) as exc:
        msg = str(exc) if not isinstance(exc, KeyError) else exc.args[0]
        print(f"eits {args.command}: error: {msg}", file=sys.stderr)
        return 2


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
