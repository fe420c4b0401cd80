"""``eits simulate`` and ``eits demo``: simulated recordings from the command line."""

from __future__ import annotations

import json
from dataclasses import fields

import numpy as np

from eits.simulate import (
    PatientParams,
    SensorErrors,
    make_demo,
    simulate_bench,
    simulate_cube,
    simulate_patient,
    write_simulation,
)


def add_cli(sub) -> None:
    """Register ``eits simulate``."""
    s = sub.add_parser("simulate", help="write a simulated recording (.cwa) and its truth")
    s.add_argument("kind", choices=["patient", "cube", "bench"])
    s.add_argument("out", help="output .cwa path; the truth goes beside it")
    s.add_argument("--seed", type=int, default=0)
    s.add_argument("--device-id", type=int, default=0x5B0001)
    s.add_argument("--hours", type=float, help="duration (patient: 24, bench: 7)")
    s.add_argument("--fs", type=float, default=200.0, help="nominal rate, Hz")
    s.add_argument("--start", help="local start time, ISO")
    s.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="a PatientParams or SensorErrors field (JSON value), e.g. "
                        "--set gyr_bias_dps=[0.1,0.2,0.3] --set side_turns_per_h_day=2")
    s.set_defaults(func=_cmd_simulate)
    d = sub.add_parser("demo", help="write the demo sensor's cube, bench and patient recordings")
    d.add_argument("--raw-dir", default="data/raw")
    d.add_argument("--hours", type=float, default=24.0)
    d.set_defaults(func=_cmd_demo)


def _cmd_demo(args) -> int:
    for path in make_demo(args.raw_dir, hours=args.hours):
        print(f"wrote {path}")
    return 0


def _cmd_simulate(args) -> int:
    p_over, e_over = {}, {}
    p_names = {f.name for f in fields(PatientParams)}
    e_names = {f.name for f in fields(SensorErrors)}
    for item in args.set:
        key, _, value = item.partition("=")
        try:
            val = json.loads(value)
        except json.JSONDecodeError:
            val = value
        if isinstance(val, list):
            val = tuple(val)
        if key in p_names:
            p_over[key] = val
        elif key in e_names:
            e_over[key] = val
        else:
            raise KeyError(f"--set {key}: not a PatientParams or SensorErrors field")
    rng = np.random.default_rng(args.seed + 7)
    errors = SensorErrors.random(rng, **e_over)
    if args.kind == "patient":
        p = PatientParams(fs_hz=args.fs, **p_over)
        if args.hours:
            p.duration_h = args.hours
        if args.start:
            p.start = args.start
        sim = simulate_patient(p, errors, seed=args.seed, device_id=args.device_id)
    elif args.kind == "cube":
        sim = simulate_cube(errors, seed=args.seed, device_id=args.device_id, fs_hz=args.fs)
    else:
        sim = simulate_bench(errors, seed=args.seed, device_id=args.device_id, fs_hz=args.fs,
                             hours=int(args.hours or 7))
    cwa, truth = write_simulation(sim, args.out)
    print(f"wrote {cwa} ({sim.recording.n_samples} samples) and {truth}")
    return 0
