"""Clinically true figures on real study days (issue "Clinically true figures on real study
days").

Simulated study days, over seeds: the sensor on a table before surgery and in the operating
room, an off-head spell face up on the pillow, a re-taping at a new angle followed by a bed
calibration, the removal at the check-up and time on a table after it; the sensor is
calibrated with the thesis cube protocol (three still poses: no accelerometer values). A
temporary study folder (cube, patient, calibration, registry with ``sensor_removed`` and
``remounts``) is processed twice:

- ``pipeline``: :func:`eits.pipeline.process` as it is (one mount for the whole day);
- ``stretches``: the same steps called directly with what the pipeline does not wire in
  yet: :func:`eits.calibration.freeliving.acc_from_recording` (applied when it is not
  refused) and :func:`eits.frames.mount_stretches` / :func:`~eits.frames.to_head_frame_stretches`
  (one mount per taping from the registry's ``remounts``).

Figures against the truth (targets of the issue in brackets): time within 30 deg of supine
over the true worn window (0.5 percentage points), worn-window edges (2 min), off-head spells
of >= 10 min found and no false ones, the gravity-form sector histogram with the inner ring
as one bin (2 % of time in another cell), each mount (2 deg), accelerometer offsets from the
recording (3 mg).

Usage: python benchmarks/bench_clinical.py [--hours 8] [--seeds 0 1 2] [--six-faces]
Writes benchmarks/out/clinical.json.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
import warnings
from pathlib import Path

import numpy as np
import pandas as pd
from scipy.spatial.transform import Rotation

from eits import chain, fsutil, posture
from eits.calibration import apply, estimate_from_cube, load_calibration
from eits.calibration.freeliving import acc_from_recording, calibrate_from_recording
from eits.config import load_registry
from eits.epochs import epoch_table, truth_epochs
from eits.frames import mount_stretches, stretch_starts, to_head_frame_stretches
from eits.io import read_cwa
from eits.orientation import qconj, rotate
from eits.params import PipelineParams
from eits.pipeline import process
from eits.simulate import PatientParams, SensorErrors, Truth, simulate_cube, simulate_patient
from eits.simulate.truth import write_simulation
from eits.stationary import still_periods

OUT = Path(__file__).parent / "out" / "clinical.json"
DEVICE = 7001
START = "2026-03-02 11:30:00"


def day_params(hours: float) -> PatientParams:
    """A study day of ``hours`` after the end of surgery (see the module docstring)."""
    spells = [(0.4 * hours, 0.5)]
    if hours >= 16:
        spells.append((0.7 * hours, 0.25))
    return PatientParams(duration_h=hours, start=START, pre_surgery_h=1.0, removal_h=hours,
                         after_removal_h=0.5, off_head_spells=tuple(spells),
                         remount_bed_calibration=True)


def build_study(root: Path, seeds, hours: float, six_faces: bool) -> tuple[Path, dict]:
    """Cube, patients, calibration and registry in ``root``; returns the registry path and
    the true sensor errors per seed."""
    raw = root / "data" / "raw"
    lines = [f'[sensors."{DEVICE + s}"]\ncube_recording = "data/raw/cube{s}.cwa"\n'
             for s in seeds]
    errors = {}
    for s in seeds:
        e = SensorErrors.random(np.random.default_rng(100 + s))
        errors[s] = e
        write_simulation(simulate_cube(e, seed=s, six_faces=six_faces, device_id=DEVICE + s),
                         raw / f"cube{s}.cwa")
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            cal = estimate_from_cube(read_cwa(raw / f"cube{s}.cwa")).calibration
        cal.save(root / "data" / "sensors")
        sim = simulate_patient(day_params(hours), e, seed=s, device_id=DEVICE + s)
        write_simulation(sim, raw / f"p{s}.cwa")
        st = sim.truth.states()
        remounts = [pd.Timestamp(t, unit="s").round("s").isoformat()
                    for t in st[(st.status == "worn") & (st["mount"] > 0)].t_start_s]
        end = pd.Timestamp(START) + pd.Timedelta(hours=hours)
        lines.append(f"""[patients.p{s}]
recording = "data/raw/p{s}.cwa"
sensor = {DEVICE + s}
surgery_end = "{pd.Timestamp(START).isoformat()}"
sensor_removed = "{end.isoformat()}"
remounts = {json.dumps(remounts)}
operated_eye = "left"
truth = "data/raw/p{s}.truth.npz"
""")
    reg = root / "data" / "patients.toml"
    reg.write_text("\n".join(lines))
    return reg, errors


def with_stretches(entry, p: PipelineParams, sensors_dir: Path, changes=None):
    """The pipeline's steps with the free-living accelerometer fit and one mount per
    taping (what ``process`` does not wire in yet): the tapings from the registry's
    ``remounts``, or, with ``changes``, from detected mount changes (their ``end``: where
    the still stretch with the new mount starts)."""
    rec = read_cwa(entry.recording)
    cal = load_calibration(entry.sensor, sensors_dir)
    rec = apply(rec, cal, inplace=True)
    t_fit = time.perf_counter()
    rec, _, fit = calibrate_from_recording(rec, cal)  # warns (ignored here) when refused
    if fit is None:  # the cube gave accelerometer values: fit only to report it
        fit = acc_from_recording(rec, applied=cal)
    t_fit = time.perf_counter() - t_fit
    surgery_s = (entry.surgery_end - pd.Timestamp(0)).total_seconds() - rec.t_s[0]
    times = entry.remounts if changes is None else list(changes["end"])
    stretches = mount_stretches(rec, stretch_starts(rec, times), p.frames, surgery_s,
                                bed_calibration_s=entry.bed_calibration_s)
    rec = to_head_frame_stretches(rec, stretches, inplace=True)
    periods, _ = still_periods(rec, p.stationary)
    q = chain.orient(rec, periods, p, inplace=True).q
    df = epoch_table(rec, q, p.epoch_s)
    ep = posture.Epochs.from_table(df, entry=entry, params=p.posture)
    t0 = float(rec.t_s[0])
    return ep, stretches, fit, t0, cal, t_fit


def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    m = np.concatenate([[0], np.asarray(mask, int), [0]])
    e = np.flatnonzero(np.diff(m))
    return list(zip(e[::2], e[1::2], strict=True))


def _sector(up: np.ndarray) -> np.ndarray:
    """Gravity-form sector histogram with the inner ring as one bin."""
    h = posture.sector_histogram(posture.direction_deg(up), posture.tilt_deg(up))
    return np.concatenate([[h[0].sum()], h[1:].ravel()])


def score(ep: posture.Epochs, truth: Truth) -> dict:
    """Figures of one processed day against the truth (module docstring)."""
    df = ep.df
    tr = truth_epochs(truth, float(df["t_s"].iloc[0]), len(df))
    true = tr["true_status"].to_numpy()
    worn = (true == "worn") & tr["valid"].to_numpy(bool)
    up_o = df[["up_x", "up_y", "up_z"]].to_numpy(np.float64)
    up_t = tr[["up_x", "up_y", "up_z"]].to_numpy(np.float64)
    tilt_o, tilt_t = posture.tilt_deg(up_o), posture.tilt_deg(up_t)
    within_true = 100 * float(np.mean(tilt_t[worn] < 30))
    within_ours = 100 * float(np.mean(tilt_o[worn] < 30))
    incl = df["included"].to_numpy(bool)
    within_reported = 100 * float(np.mean(tilt_o[incl] < 30))
    # edges of the worn window (excluded epochs are inside it)
    ours_worn = df["status"].astype(str).isin(["worn", "excluded"]).to_numpy()
    e_true = np.flatnonzero(np.diff(worn.astype(int))) + 1
    e_ours = np.flatnonzero(np.diff(ours_worn.astype(int))) + 1
    ep_s = ep.epoch_s
    edge_err = [float(np.min(np.abs(e_ours - k)) * ep_s) if len(e_ours) else np.inf
                for k in e_true]
    spurious = [int(k) for k in e_ours
                if not len(e_true) or np.min(np.abs(e_true - k)) * ep_s > 600]
    # off-head spells of >= 10 min
    clock = df["clock"]
    true_sp = [(clock.iloc[a], clock.iloc[b - 1]) for a, b in _runs(true == "off head")
               if (b - a) * ep_s >= 600]
    ours_sp = [(r.start, r.end) for r in ep.spells.itertuples() if r.duration_min >= 10]
    found = sum(any(a < d and c < b for c, d in ours_sp) for a, b in true_sp)
    false = sum(not any(a < d and c < b for a, b in true_sp) for c, d in ours_sp)
    sect = 100 * posture.histogram_difference(_sector(up_o[worn]), _sector(up_t[worn]))
    return {"within30_true_pct": within_true, "within30_ours_pct": within_ours,
            "within30_diff_pp": within_ours - within_true,
            "within30_reported_pct": within_reported,
            "edges_true": int(len(e_true)), "edge_max_err_s": max(edge_err, default=0.0),
            "edges_spurious": len(spurious),
            "spells_true": len(true_sp), "spells_found": int(found),
            "spells_false": int(false), "sector_diff_pct": sect,
            "warnings": list(ep.warnings)}


def _angle(q1, q2) -> float:
    r = Rotation.from_quat(q1, scalar_first=True) * Rotation.from_quat(
        q2, scalar_first=True).inv()
    return float(np.degrees(r.magnitude()))


def mount_scores(stretches, truth: Truth, t0: float) -> list[dict]:
    """Each estimated mount against the true one, and the head's own tilt in the still
    window of its bed calibration (which the calibration takes for supine)."""
    out = []
    for k, s in enumerate(stretches):
        row = {"method": s.method, "certain": s.certain,
               "error_deg": _angle(s.q_mount, truth.mounts[k]) if k < len(truth.mounts)
               else None, "head_tilt_in_calibration_deg": None}
        w = s.info.get("still_window_s")
        if w is not None:
            sel = (truth.t_s >= t0 + w[0]) & (truth.t_s <= t0 + w[1])
            q = truth.q_head[sel].astype(np.float64)
            q = q[np.isfinite(q).all(axis=1)]
            if len(q):
                up = rotate(qconj(q[len(q) // 2]), np.array([0.0, 0.0, 1.0]))
                row["head_tilt_in_calibration_deg"] = float(np.degrees(np.arccos(
                    np.clip(up[2], -1, 1))))
        out.append(row)
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--hours", type=float, default=8.0, help="hours after the end of surgery")
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    ap.add_argument("--six-faces", action="store_true",
                    help="cube also rested on its six faces (accelerometer values from the cube)")
    args = ap.parse_args(argv)
    t_run = time.perf_counter()
    rows = []
    with tempfile.TemporaryDirectory(prefix="bench_clinical_") as tmp:
        root = Path(tmp)
        t_sim = time.perf_counter()
        reg_path, errors = build_study(root, args.seeds, args.hours, args.six_faces)
        t_sim = time.perf_counter() - t_sim
        reg = load_registry(reg_path)
        p0 = PipelineParams()
        for s in args.seeds:
            entry = reg.patient(f"p{s}")
            truth = Truth.load(entry.truth)
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                t = time.perf_counter()
                res = process(f"p{s}", registry=reg, cache=False, progress=False)
                t_pipe = time.perf_counter() - t
                ep_pipe = res.posture()
                pipe = score(ep_pipe, truth)
                changes = ep_pipe.mount_changes
                del res, ep_pipe
                t = time.perf_counter()
                ep, stretches, fit, t0, cal, t_fit = with_stretches(entry, p0.for_patient(entry),
                                                             reg.sensors_dir)
                t_wired = time.perf_counter() - t
                wired = score(ep, truth)
                ep_d, stretches_d, *_ = with_stretches(entry, p0.for_patient(entry),
                                                       reg.sensors_dir, changes)
                detected = score(ep_d, truth)
            off_err = (1000 * np.abs(fit.raw_offset_g - np.asarray(errors[s].acc_offset_g))
                       ).tolist() if fit.ok else None
            rows.append({"seed": s, "pipeline": pipe, "stretches": wired,
                         "stretches_detected": detected,
                         "mount_changes_detected": [str(x) for x in changes["end"]],
                         "mounts": mount_scores(stretches, truth, t0),
                         "mounts_detected": mount_scores(stretches_d, truth, t0),
                         "acc_fit": {**fit.summary(), "offset_error_mg": off_err},
                         "cube_acc_method": cal.acc_method,
                         "true_acc_offset_mg": (1000 * np.asarray(errors[s].acc_offset_g)
                                                ).tolist(),
                         "timings_s": {"pipeline": t_pipe, "stretches": t_wired,
                                       "acc_fit": t_fit}})
            print(f"seed {s}: pipeline {t_pipe:.1f} s, with stretches {t_wired:.1f} s (of which "
                  f"the accelerometer fit {t_fit:.1f} s)",
                  file=sys.stderr)
    run_s = time.perf_counter() - t_run
    print_table(rows, args, run_s, t_sim)
    OUT.parent.mkdir(parents=True, exist_ok=True)
    fsutil.write_text(OUT, json.dumps({"hours": args.hours, "seeds": args.seeds,
                                       "six_faces": args.six_faces, "run_s": run_s,
                                       "simulate_s": t_sim, "rows": rows},
                                      indent=1, default=float))
    print(f"\nwrote {OUT.relative_to(Path(__file__).parent.parent)}")
    return 0


def print_table(rows: list[dict], args, run_s: float, t_sim: float) -> None:
    cube = "six faces (accelerometer values)" if args.six_faces else "thesis protocol (3 poses)"
    print(f"# Clinical study days: {args.hours:g} h after surgery, seeds {args.seeds}, cube "
          f"{cube}; run {run_s:.0f} s (simulation {t_sim:.0f} s)\n")
    print("`pipeline` = eits.pipeline.process (the accelerometer calibrated from the "
          "recording, one mount per taping from the registry's remounts); `stretches` = the "
          "same functions called directly; `detected` = the tapings taken from the mount "
          "changes the worn window detected instead of the registry. Targets in brackets.\n")
    print("| seed | run | within 30 deg: truth % | ours % | diff pp [0.5] | reported % | "
          "edge max err s [120] | spurious edges | spells >=10 min found/true | false "
          "spells | sector diff % [2] |")
    print("|---|---|---:|---:|---:|---:|---:|---:|---|---:|---:|")
    for r in rows:
        for name in ("pipeline", "stretches", "stretches_detected"):
            x = r[name]
            label = name.replace("stretches_", "")
            print(f"| {r['seed']} | {label} | {x['within30_true_pct']:.2f} | "
                  f"{x['within30_ours_pct']:.2f} | {x['within30_diff_pp']:+.2f} | "
                  f"{x['within30_reported_pct']:.2f} | {x['edge_max_err_s']:.0f} | "
                  f"{x['edges_spurious']} | {x['spells_found']}/{x['spells_true']} | "
                  f"{x['spells_false']} | {x['sector_diff_pct']:.2f} |")
    print("\n| seed | mount | method | error vs true mount deg [2] | head tilt in its "
          "calibration deg |")
    print("|---|---:|---|---:|---:|")
    for r in rows:
        for k, m in [(k, m) for k, m in enumerate(r["mounts"])] + [
                (f"{k} (detected)", m) for k, m in enumerate(r["mounts_detected"])]:
            tilt = m["head_tilt_in_calibration_deg"]
            print(f"| {r['seed']} | {k} | {m['method']}{'' if m['certain'] else ' (uncertain)'} | "
                  f"{m['error_deg']:.2f} | {'-' if tilt is None else f'{tilt:.2f}'} |")
    print("\n| seed | cube acc | fit ok | windows | poses | unit gravity min | max | offset "
          "error mg [3] | residual mg before / after | reason |")
    print("|---|---|---|---:|---:|---|---|---|---|---|")
    for r in rows:
        f = r["acc_fit"]
        err = "-" if f["offset_error_mg"] is None else " ".join(
            f"{v:.2f}" for v in f["offset_error_mg"])
        reason = f["reason"].split(": ", 1)[-1][:90]
        print(f"| {r['seed']} | {r['cube_acc_method'][:24]} | {f['ok']} | {f['n_windows']} | "
              f"{f['n_poses']} | {f['axis_min']} | {f['axis_max']} | {err} | "
              f"{f['residual_mg_before']:.1f} / {f['residual_mg_after']:.1f} | {reason} |")


if __name__ == "__main__":
    sys.exit(main())
