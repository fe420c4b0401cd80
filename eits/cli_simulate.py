"""``eits simulate`` and ``eits demo``: simulated recordings from the command line.

Bad arguments raise ValueError with a one-line message naming the argument (the CLI's
``main`` prints it, no traceback); every argument and every output is checked before
anything is simulated. ``eits simulate`` writes to ``data/simulated/`` unless told
otherwise and never into raw data, over a registered recording or registry, or over an
existing file without ``--force`` (:func:`eits.fsutil.check_output`, the check of
``eits convert``); ``eits demo`` writes the demo files into ``data/raw/`` and rewrites only
files it wrote itself (their folder's manifest). Files are written atomically
(:func:`eits.simulate.write_simulation`).
"""

from __future__ import annotations

import argparse
import json
import math
import re
from dataclasses import MISSING, fields
from pathlib import Path

DEFAULT_RAW = Path("data/raw")
#: Where ``eits simulate`` writes without an OUT (not raw data: nothing but the demo
#: writes into data/raw).
DEFAULT_SIMULATED = Path("data/simulated")
#: The longest recording simulated, h (an AX6 holds about 10 days at 200 Hz; a study day
#: is 24 h).
MAX_HOURS = 240.0
#: Device ids a .cwa header holds (16 bits, and 16 more for ids above 65535).
MAX_DEVICE_ID = 0xFFFFFFFF
ISO_LOCAL = re.compile(r"\d{4}-\d{2}-\d{2}[T ]\d{2}:\d{2}(:\d{2}(\.\d+)?)?")


def add_cli(sub) -> None:
    """Register ``eits simulate`` and ``eits demo``."""
    s = sub.add_parser("simulate", help="write a simulated recording (.cwa) and its truth")
    s.add_argument("kind", choices=["patient", "cube", "bench"])
    s.add_argument("out", nargs="?", default=None,
                   help="output .cwa path; the truth goes beside it (default: "
                        "data/simulated/sim_<kind>_<seed>.cwa; never in data/raw)")
    s.add_argument("--seed", type=int, default=0)
    s.add_argument("--device-id", type=int, default=0x5B0001)
    s.add_argument("--hours", type=float, help="duration (patient: 24, bench: 7 whole hours)")
    s.add_argument("--days", type=int, default=1, metavar="N",
                   help="patient: N > 1 days positioned (eits.simulate.demo.multi_day_params: "
                        "meals and toilet visits every day, adherence declining, re-taped on "
                        "day 3; --fs 100 unless given)")
    s.add_argument("--fs", type=float, default=None, help="nominal rate, Hz (default 200)")
    s.add_argument("--accelerometer-only", action="store_true",
                   help="patient: an AX6 recording only its accelerometer (as an AX3 would)")
    s.add_argument("--start", help="local start time, ISO (patient: the end of surgery)")
    s.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="a PatientParams or SensorErrors field (JSON value), e.g. "
                        "--set gyr_bias_dps=[0.1,0.2,0.3] --set side_turns_per_h_day=2 "
                        "--set off_head_spells=[[5,0.5]]")
    s.add_argument("--force", action="store_true",
                   help="replace an existing OUT (never raw data or a registered recording)")
    s.set_defaults(func=_cmd_simulate)
    d = sub.add_parser("demo", help="write the demo sensor's cube, bench and patient recordings, "
                                    "or with --study N a simulated study of N patients")
    d.add_argument("--raw-dir", default=str(DEFAULT_RAW))
    d.add_argument("--hours", type=float, default=None,
                   help="wear time after the end of surgery, h (removed at the check-up "
                        "then; default 24)")
    d.add_argument("--days", type=int, default=1, metavar="N",
                   help="N > 1: a patient positioned N days (SUPER-DMEK, 100 Hz, re-taped on "
                        "day 3) to RAW_DIR/days/ and its registry instead")
    d.add_argument("--study", type=int, default=None, metavar="N",
                   help="write N study patients to RAW_DIR/study/ and their registry instead")
    d.add_argument("--multi-day", action=argparse.BooleanOptionalAction, default=True,
                   help="--study: also the two 5-day patients at 100 Hz (a few minutes and "
                        "about 1.1 GB more)")
    d.add_argument("--seed", type=int, default=0, help="seed of the study (--study)")
    d.add_argument("--registry", default=None,
                   help="registry to write with --study or --days (default: "
                        "RAW_DIR/../study/patients.toml, RAW_DIR/../days/patients.toml)")
    d.add_argument("--force", action="store_true",
                   help="replace existing files that are not raw data, a registered "
                        "recording or a registry (the demo's own files are always rewritten)")
    d.set_defaults(func=_cmd_demo)


def _positive(name: str, value, integer: bool = False, most: float | None = None) -> None:
    if value is None or not math.isfinite(value) or value <= 0 or (
            integer and float(value) != int(value)) or (most is not None and value > most):
        kind = "a whole number" if integer else "a number"
        upto = f" and at most {most:g}" if most is not None else ""
        raise ValueError(f"{name} {value:g}: must be {kind} > 0{upto}")


def _cmd_demo(args) -> int:
    from eits.simulate import make_demo, make_study  # (the simulator only when asked)
    from eits.simulate.study import MULTI_DAY_PATIENTS, make_days_demo

    hours = 24.0 if args.hours is None else args.hours
    _positive("--hours", hours, most=MAX_HOURS)
    _positive("--days", args.days, integer=True, most=MAX_HOURS / 24)
    if not args.raw_dir.strip():
        raise ValueError("--raw-dir '': give the raw-data folder, e.g. data/raw")
    if args.study is not None:
        if args.study < 1:
            raise ValueError(f"--study {args.study}: the number of patients must be >= 1")
        if args.days != 1:
            raise ValueError(f"--days {args.days}: not with --study (the study's multi-day "
                             "patients come with --multi-day)")
        reg = make_study(args.raw_dir, args.study, args.seed, hours=hours,
                         registry=args.registry, force=args.force, multi_day=args.multi_day)
        n = args.study + (len(MULTI_DAY_PATIENTS) if args.multi_day else 0)
        print(f"wrote {n} study recordings to {Path(args.raw_dir) / 'study'} and {reg}")
        return 0
    if args.days > 1:
        if args.hours is not None:
            raise ValueError(f"--hours {args.hours:g}: not with --days {args.days} (the "
                             f"patient wears the sensor {args.days} days)")
        reg = make_days_demo(args.raw_dir, args.days, registry=args.registry, force=args.force)
        print(f"wrote the {args.days}-day patient to {Path(args.raw_dir) / 'days'} and {reg}")
        return 0
    if args.registry is not None:
        raise ValueError("--registry: only with --study N or --days N (the demo's registry "
                         "is data/patients.toml)")
    for path in make_demo(args.raw_dir, hours=hours, force=args.force):
        print(f"wrote {path}")
    return 0


def _number(x) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)


def _coerce(item: str, default, name: str):
    """The ``--set`` value parsed (JSON, else a plain string) and checked against the type of
    the field's default; raise ValueError naming the argument."""
    _, _, raw = item.partition("=")
    try:
        val = json.loads(raw)
    except json.JSONDecodeError:
        val = raw
    want = None
    if isinstance(default, bool):
        want = "true or false" if not isinstance(val, bool) else None
    elif isinstance(default, int):
        want = "a whole number" if not (_number(val) and float(val) == int(val)) else None
        val = int(val) if want is None else val
    elif isinstance(default, float) or (default is None and name in ("removal_h", "battery_h")):
        if not (_number(val) or (default is None and val is None)):
            want = "a number" + (" or null" if default is None else "")
    elif isinstance(default, str):
        want = "a string" if not isinstance(val, str) else None
    elif isinstance(default, tuple):
        def tup(v):
            return tuple(tup(x) for x in v) if isinstance(v, list) else v

        def leaves(v):
            return [y for x in v for y in leaves(x)] if isinstance(v, (list, tuple)) else [v]

        if not isinstance(val, list) or not all(_number(x) for x in leaves(val)):
            want = "a JSON list of numbers, e.g. [1, 2]"
        elif default and len(val) != len(default):
            want = f"a list of {len(default)} numbers"
        val = tup(val) if want is None else val
    if want:
        raise ValueError(f"--set {item}: {name} takes {want}")
    return val


def _overrides(items: list[str]) -> tuple[dict, dict]:
    from eits.simulate import PatientParams, SensorErrors

    p_fields = {f.name: f for f in fields(PatientParams)}
    e_fields = {f.name: f for f in fields(SensorErrors)}
    p_over, e_over = {}, {}
    for item in items:
        key, sep, _ = item.partition("=")
        if not sep:
            raise ValueError(f"--set {item}: expected KEY=VALUE")
        f = p_fields.get(key) or e_fields.get(key)
        if f is None:
            raise ValueError(f"--set {item}: {key!r} is not a PatientParams or SensorErrors "
                             f"field; known: {', '.join(sorted([*p_fields, *e_fields]))}")
        default = f.default if f.default is not MISSING else None
        (p_over if key in p_fields else e_over)[key] = _coerce(item, default, key)
    return p_over, e_over


def _cmd_simulate(args) -> int:
    import numpy as np
    import pandas as pd

    from eits import fsutil
    from eits.config import output_rules
    from eits.simulate import (
        PatientParams,
        SensorErrors,
        simulate_bench,
        simulate_cube,
        simulate_patient,
        write_simulation,
    )
    from eits.simulate.demo import MULTI_DAY_FS_HZ, multi_day_params
    from eits.simulate.truth import check_cwa_rate, truth_path_for

    _positive("--days", args.days, integer=True, most=MAX_HOURS / 24)
    if args.days > 1 and (args.kind != "patient" or args.hours is not None):
        raise ValueError(f"--days {args.days}: only for `eits simulate patient`, without --hours")
    fs = args.fs if args.fs is not None else MULTI_DAY_FS_HZ if args.days > 1 else 200.0
    _positive("--fs", fs)
    check_cwa_rate(fs, "--fs")
    if args.hours is not None:
        _positive("--hours", args.hours, integer=args.kind == "bench", most=MAX_HOURS)
    if not 0 <= args.device_id <= MAX_DEVICE_ID:
        raise ValueError(f"--device-id {args.device_id}: a .cwa device id is a whole number "
                         f"from 0 to {MAX_DEVICE_ID}")
    out = Path(args.out) if args.out else DEFAULT_SIMULATED / f"sim_{args.kind}_{args.seed}.cwa"
    if out.suffix.lower() != ".cwa":
        raise ValueError(f"simulate OUT {out}: give a .cwa file name")
    rules = output_rules()
    for f in (out, truth_path_for(out)):  # before anything is simulated
        fsutil.check_output(f, "simulate OUT", force=args.force, **rules)
    if args.start is not None:
        if not ISO_LOCAL.fullmatch(args.start):
            raise ValueError(f"--start {args.start}: not a local date-time; write it as ISO "
                             "without a zone, e.g. 2026-03-02T11:30:00")
        try:
            pd.Timestamp(args.start)
        except ValueError:
            raise ValueError(f"--start {args.start}: not a valid date-time") from None
    p_over, e_over = _overrides(args.set)
    if args.accelerometer_only and args.kind != "patient":
        raise ValueError(f"--accelerometer-only: `eits simulate {args.kind}` needs the "
                         "gyroscope (a cube or bench recording calibrates and scores it)")
    if p_over and args.kind != "patient":
        raise ValueError(f"--set {', '.join(p_over)}: PatientParams fields apply to "
                         "`eits simulate patient` only")
    fs_err = e_over.get("fs_rel_error")
    if fs_err is not None and not -0.5 < fs_err < 0.5:
        raise ValueError(f"--set fs_rel_error={fs_err:g}: the relative error of the sample "
                         "rate must lie between -0.5 and 0.5 (real files: -0.01 to -0.025)")
    rng = np.random.default_rng(args.seed + 7)
    errors = SensorErrors.random(rng, **e_over)
    start = {"start": args.start} if args.start else {}
    if args.kind == "patient":
        try:
            kw = {"fs_hz": fs, **start, **p_over}
            p = (multi_day_params(args.days, retape_day=3 if args.days >= 3 else None, **kw)
                 if args.days > 1 else PatientParams(**kw))
            if args.hours:
                p.duration_h = args.hours
            p.check()
        except ValueError as exc:
            raise ValueError(f"--set/--hours: {exc}") from None
        try:
            sim = simulate_patient(p, errors, seed=args.seed, device_id=args.device_id,
                                   gyroscope=not args.accelerometer_only)
        except (ZeroDivisionError, OverflowError, FloatingPointError) as exc:
            raise ValueError(f"--set/--hours: these values cannot be simulated ({exc}); "
                             "choose values like the defaults") from None
    elif args.kind == "cube":
        sim = simulate_cube(errors, seed=args.seed, device_id=args.device_id, fs_hz=fs,
                            **start)
    else:
        sim = simulate_bench(errors, seed=args.seed, device_id=args.device_id, fs_hz=fs,
                             hours=int(args.hours or 7), **start)
    cwa, truth = write_simulation(sim, out)
    print(f"wrote {cwa} ({sim.recording.n_samples} samples) and {truth}")
    return 0
