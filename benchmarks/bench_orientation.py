"""Offline orientation estimator against Madgwick and VQF: accuracy and speed.

1. The four real BROAD trials in ``../shared/data/broad-dev`` (AX6 .cwa + optical truth):
   each goes through the pipeline's preprocessing (``stationary.detect`` ->
   ``drift.fit("temperature_interp")`` -> ``drift.correct``) and then through
   ``offline_orientation``, Madgwick (beta 0.033), VQF offline and VQF batch on the same
   corrected input; inclination and heading RMSE by the rule of the trials' README
   (inclination: angle between estimated and true world z in the sensor frame; heading:
   rotation about world z after removing its mean over the 5 s of rest before the
   movement; RMSE over the movement phase, NaN truth left out).
2. Simulated patients (seeds 1-3, 6 h by default): the full pipeline (cube calibration,
   head frame, drift model) with Madgwick, and the offline estimator and VQF offline on
   the same corrected input; tilt and heading RMS against the truth (eits.evaluation).
3. Sensitivity of the two main parameters (``tau_acc_s``, ``gate_g``) on both.
4. Speed in ns/sample on one simulated 24 h input (VQF offline and batch timed on a 2 h
   slice and scaled, saying so) and each estimator's peak memory (VmHWM of a child
   process that loads the input and runs only that estimator), plus the peak of the whole
   24 h pipeline with ``orientation="offline"``.

Writes ``benchmarks/out/orientation.json`` and prints markdown tables for RESULTS.md.
Usage: python benchmarks/bench_orientation.py [--hours 6] [--seeds 1 2 3] [--quick]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
import warnings
from pathlib import Path

import numpy as np

from eits import drift, stationary
from eits.io import read_cwa
from eits.orientation import OfflineParams, offline_orientation, qconj, qmul, rotate
from eits.orientation.adapters import vqf_orientation
from eits.orientation.madgwick import madgwick_recording

HERE = Path(__file__).resolve().parent
BROAD = HERE.parents[1] / "shared" / "data" / "broad-dev"
Z = np.array([0.0, 0.0, 1.0])


# ------------------------------------------------------------------------------ BROAD
def broad_trials() -> list[str]:
    return sorted(p.stem for p in BROAD.glob("*.cwa") if p.with_suffix(".truth.npz").exists())


def broad_load(trial: str):
    """The trial's recording, drift-corrected as the pipeline does, its uncorrected
    gyroscope, and its truth."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        rec = read_cwa(BROAD / f"{trial}.cwa")
        periods = stationary.detect(rec)
        model = drift.fit("temperature_interp", rec, periods)
        gyr_raw = rec.gyr_dps.copy()
        rec = drift.correct(rec, model)
    with np.load(BROAD / f"{trial}.truth.npz") as z:
        truth = {k: z[k] for k in ("t_s", "quat", "movement")}
    if len(truth["t_s"]) != rec.n_samples:
        raise ValueError(f"{trial}: truth has {len(truth['t_s'])} samples, the .cwa "
                         f"{rec.n_samples}")
    return rec, gyr_raw, truth


def broad_score(q: np.ndarray, truth: dict) -> tuple[float, float]:
    """Inclination and heading RMSE (deg) over the movement phase (trials' README)."""
    qt = truth["quat"].astype(np.float64)
    q = np.asarray(q, np.float64)
    t, mov = truth["t_s"], truth["movement"].astype(bool)
    ok = np.all(np.isfinite(qt), axis=1)
    ze, zt = rotate(qconj(q), Z), rotate(qconj(np.where(ok[:, None], qt, 1.0)), Z)
    inc = np.degrees(np.arccos(np.clip(np.sum(ze * zt, axis=1), -1.0, 1.0)))
    d = qmul(q, qconj(qt))
    h = 2.0 * np.arctan2(d[:, 3], d[:, 0])
    t0 = t[np.argmax(mov)]
    rest = (t >= t0 - 5.0) & (t < t0) & ok
    h = np.degrees(np.angle(np.exp(1j * (h - np.angle(np.mean(np.exp(1j * h[rest])))))))
    sel = mov & ok
    return float(np.sqrt(np.mean(inc[sel] ** 2))), float(np.sqrt(np.mean(h[sel] ** 2)))


def estimators(params: OfflineParams | None = None) -> dict:
    return {
        "eits offline": lambda r: offline_orientation(r.acc_g, r.gyr_dps, r.t_s, r.segments,
                                                      params),
        "Madgwick beta 0.033": lambda r: madgwick_recording(r.acc_g, r.gyr_dps, r.t_s,
                                                            r.segments, 0.033),
        "VQF offline": lambda r: vqf_orientation(r.acc_g, r.gyr_dps, r.t_s, offline=True),
        "VQF batch": lambda r: vqf_orientation(r.acc_g, r.gyr_dps, r.t_s),
    }


def broad_table(data: dict) -> dict:
    rows = {}
    for name, fn in estimators().items():
        rows[name] = {tr: broad_score(fn(rec), truth) for tr, (rec, _, truth) in data.items()}
    # the README's reference figure: VQF offline on the uncorrected gyroscope
    rows["VQF offline, uncorrected gyro"] = {
        tr: broad_score(vqf_orientation(rec.acc_g, raw, rec.t_s, offline=True), truth)
        for tr, (rec, raw, truth) in data.items()}
    return rows


# ------------------------------------------------------------------------------ simulated
def sim_project(root: Path, seeds: list[int], hours: float) -> Path:
    """Cube and patient recordings per seed, cube-calibrated, with a registry (bench.py)."""
    from eits.calibration import estimate_from_cube
    from eits.simulate import (
        PatientParams,
        SensorErrors,
        simulate_cube,
        simulate_patient,
        write_simulation,
    )

    raw = root / "data" / "raw"
    lines = []
    for s in seeds:
        dev = 7100 + s
        e = SensorErrors.random(np.random.default_rng(900 + s))
        write_simulation(simulate_cube(e, seed=s, device_id=dev), raw / f"cube{s}.cwa")
        write_simulation(simulate_patient(PatientParams(duration_h=hours), e, seed=s,
                                          device_id=dev), raw / f"p{s}.cwa")
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            estimate_from_cube(read_cwa(raw / f"cube{s}.cwa")).calibration.save(
                root / "data" / "sensors")
        lines += [f'[sensors."{dev}"]', f'cube_recording = "data/raw/cube{s}.cwa"', "",
                  f"[patients.p{s}]", f'recording = "data/raw/p{s}.cwa"', f"sensor = {dev}",
                  'surgery_end = "2026-03-02T11:30:00"', 'operated_eye = "right"',
                  f'truth = "data/raw/p{s}.truth.npz"', ""]
    path = root / "data" / "patients.toml"
    path.write_text("\n".join(lines))
    return path


def sim_load(reg_path: Path, seeds: list[int]) -> dict:
    """Per seed: the pipeline's head-frame, drift-corrected recording, its Madgwick
    orientation and the truth."""
    from eits.config import load_registry
    from eits.params import PipelineParams
    from eits.pipeline import process
    from eits.simulate import Truth

    reg = load_registry(reg_path)
    out = {}
    # the default is the offline estimator; the arrays in memory (no chunks)
    madgwick = PipelineParams.from_dict({"orientation": "madgwick", "chunk.chunk_h": 0.0})
    for s in seeds:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            res = process(f"p{s}", registry=reg, params=madgwick, keep_arrays=True,
                          cache=False, progress=False)
        whole = res.corrected()
        out[s] = (whole.select(0, whole.n_samples), res.q_head, Truth.load(res.patient.truth))
    return out


def sim_score(q, rec, truth) -> tuple[float, float]:
    """Tilt and heading RMS (deg) against the simulated truth (eits.evaluation)."""
    from eits.evaluation import errors_against_truth, rms

    err = errors_against_truth(q, rec.t_s, truth)
    return rms(err.tilt_err_deg), rms(err.heading_err_deg)


# ------------------------------------------------------------------------------ speed
CHILD = r"""
import json, sys, time, numpy as np
def hwm():
    return [int(l.split()[1]) for l in open('/proc/self/status') if l.startswith('VmHWM')][0]
name, path, n_run = sys.argv[1], sys.argv[2], int(sys.argv[3])
from eits.orientation import offline_orientation
from eits.orientation.madgwick import madgwick_recording
from eits.orientation.adapters import vqf_orientation
import pandas as pd
z = np.load(path)
acc, gyr, t = z['acc'][:n_run], z['gyr'][:n_run], z['t'][:n_run]
seg = pd.DataFrame({'start': [0], 'stop': [len(t)]})
small = slice(0, 2000)
fns = {
 'eits offline': lambda a, g, tt, s: offline_orientation(a, g, tt, s),
 'Madgwick beta 0.033': lambda a, g, tt, s: madgwick_recording(a, g, tt, s, 0.033),
 'VQF offline': lambda a, g, tt, s: vqf_orientation(a, g, tt, offline=True),
 'VQF batch': lambda a, g, tt, s: vqf_orientation(a, g, tt),
}
fn = fns[name]
fn(acc[small], gyr[small], t[small], pd.DataFrame({'start': [0], 'stop': [2000]}))  # compile
base = hwm()
best = cpu = np.inf
for _ in range(int(sys.argv[4])):
    t0, c0 = time.perf_counter(), time.process_time()
    q = fn(acc, gyr, t, seg)
    best, cpu = min(best, time.perf_counter() - t0), min(cpu, time.process_time() - c0)
    del q
print(json.dumps({'s': best, 'cpu_s': cpu, 'n': len(t), 'hwm_kb': hwm(), 'base_kb': base}))
"""


def speed(path: Path, n: int, repeats: int, slice_n: int) -> dict:
    """ns/sample and peak memory of each estimator, each in its own child process."""
    out = {}
    for name in estimators():
        n_run = slice_n if name.startswith("VQF") else n
        r = subprocess.run([sys.executable, "-c", CHILD, name, str(path), str(n_run),
                            str(1 if name.startswith("VQF") else repeats)],
                           capture_output=True, text=True, check=True)
        d = json.loads(r.stdout.strip().splitlines()[-1])
        own = (d["hwm_kb"] - d["base_kb"]) / 1024
        out[name] = {"ns_per_sample": 1e9 * d["s"] / d["n"],
                     "cpu_ns_per_sample": 1e9 * d["cpu_s"] / d["n"], "timed_samples": d["n"],
                     "scaled": d["n"] < n, "peak_mb": d["hwm_kb"] / 1024, "own_mb": own,
                     "own_mb_full": own * n / d["n"], "seconds_full": d["s"] * n / d["n"]}
        print(f"  {name}: {out[name]['ns_per_sample']:.0f} ns/sample "
              f"({d['n']:,} samples{', scaled' if d['n'] < n else ''}), "
              f"peak {out[name]['peak_mb']:.0f} MB (own {own:.0f} MB)", flush=True)
    return out


def pipeline_peak(hours: float, workdir: Path) -> dict:
    """VmHWM of the whole pipeline on a simulated patient with orientation='offline'."""
    reg = sim_project(workdir / "p24", [0], hours)
    code = ("import json,warnings;warnings.simplefilter('ignore');"
            "from eits.config import load_registry;from eits.pipeline import process;"
            "from eits.params import PipelineParams;"
            f"reg=load_registry(r'{reg}');"
            "process('p0',registry=reg,cache=False,progress=False,"
            "params=PipelineParams(orientation='{m}'));"  # compile / cache the kernels
            "r=process('p0',registry=reg,cache=False,progress=False,"
            "params=PipelineParams(orientation='{m}'));"
            "hwm=[l for l in open('/proc/self/status') if l.startswith('VmHWM')];"
            "print(json.dumps({'n':r.qc['n_samples'],'t':r.timings_s,"
            "'rss':int(hwm[0].split()[1])}))")
    out = {}
    for m in ("madgwick", "offline"):
        r = subprocess.run([sys.executable, "-c", code.replace("{m}", m)], capture_output=True,
                           text=True, check=True)
        d = json.loads(r.stdout.strip().splitlines()[-1])
        out[m] = {"n_samples": d["n"], "peak_mb": d["rss"] / 1024,
                  "chain_s": d["t"].get("chain", d["t"].get("orientation", float("nan"))),
                  "total_s": d["t"].get("total", float("nan"))}
        print(f"  pipeline with {m}: peak {out[m]['peak_mb']:.0f} MB on {d['n']:,} samples",
              flush=True)
    return out


# ------------------------------------------------------------------------------ main
def md_table(header: list[str], rows: list[list]) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" + "---:|" * (len(header) - 1)]
    lines += ["| " + " | ".join(str(c) for c in r) + " |" for r in rows]
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--hours", type=float, default=6.0, help="simulated patients, h")
    ap.add_argument("--seeds", type=int, nargs="+", default=[1, 2, 3])
    ap.add_argument("--speed-hours", type=float, default=24.0)
    ap.add_argument("--vqf-hours", type=float, default=2.0, help="slice VQF is timed on")
    ap.add_argument("--no-pipeline", action="store_true", help="skip the 24 h pipeline peak")
    ap.add_argument("--quick", action="store_true", help="1 seed of 1 h, 2 h speed input")
    args = ap.parse_args()
    if args.quick:
        args.hours, args.seeds, args.speed_hours, args.vqf_hours = 1.0, [1], 2.0, 0.5
        args.no_pipeline = True
    result: dict = {"params": vars(args), "offline_params": vars(OfflineParams())}
    t_start = time.perf_counter()

    # 1. BROAD
    trials = broad_trials()
    if trials:
        data = {tr: broad_load(tr) for tr in trials}
        tab = broad_table(data)
        result["broad"] = tab
        rows = []
        for name, per in tab.items():
            v = np.array(list(per.values()))
            rows.append([name, *[f"{a:.3f} / {b:.2f}" for a, b in v],
                         f"**{v[:, 0].mean():.3f} / {v[:, 1].mean():.2f}**"])
        print("\n## BROAD trials: inclination / heading RMSE (deg), drift-corrected input\n")
        print(md_table(["estimator", *[tr.split("_", 1)[0] + " " + tr.rsplit("_", 1)[1]
                                        for tr in trials], "mean"], rows))
    else:
        print(f"BROAD trials not found in {BROAD}: skipped")

    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        # 2. simulated patients
        reg = sim_project(tmp / "sim", args.seeds, args.hours)
        sims = sim_load(reg, args.seeds)
        rows, simres = [], {}
        for s, (rec, q_mad, truth) in sims.items():
            q_off = offline_orientation(rec.acc_g, rec.gyr_dps, rec.t_s, rec.segments)
            q_vqf = vqf_orientation(rec.acc_g, rec.gyr_dps, rec.t_s, offline=True)
            simres[s] = {"Madgwick beta 0.033": sim_score(q_mad, rec, truth),
                         "eits offline": sim_score(q_off, rec, truth),
                         "VQF offline": sim_score(q_vqf, rec, truth)}
            del q_off, q_vqf
            rows += [[f"seed {s}", name, f"{a:.3f}", f"{b:.2f}"]
                     for name, (a, b) in simres[s].items()]
        result["simulated"] = {str(k): v for k, v in simres.items()}
        print(f"\n## Simulated patients ({args.hours:g} h, pipeline preprocessing): "
              "tilt / heading RMS (deg)\n")
        print(md_table(["patient", "estimator", "tilt RMS", "heading RMS"], rows))

        # 3. sensitivity
        grid = [dict(tau_acc_s=v) for v in (1.0, 1.5, 2.0, 3.0, 4.0, 6.0)]
        grid += [dict(tau_acc_s=v, gate_g=g) for g in (0.1, 0.3, 1.0) for v in (2.0, 4.0)]
        rows, sens = [], []
        for g in grid:
            p = OfflineParams(**g)
            b = (np.mean([broad_score(offline_orientation(r.acc_g, r.gyr_dps, r.t_s,
                                                          r.segments, p), tr)
                          for r, _, tr in data.values()], axis=0) if trials else [np.nan] * 2)
            sm = np.mean([sim_score(offline_orientation(r.acc_g, r.gyr_dps, r.t_s,
                                                        r.segments, p), r, tru)
                          for r, _, tru in sims.values()], axis=0)
            sens.append({**g, "broad_inc": b[0], "broad_head": b[1], "sim_tilt": sm[0],
                         "sim_head": sm[1]})
            rows.append([", ".join(f"{k} = {v:g}" for k, v in g.items()),
                         f"{b[0]:.3f}", f"{b[1]:.2f}", f"{sm[0]:.3f}", f"{sm[1]:.2f}"])
        result["sensitivity"] = sens
        print("\n## Sensitivity (others at their defaults; means over trials / seeds)\n")
        print(md_table(["parameter", "BROAD inclination", "BROAD heading", "sim tilt RMS",
                        "sim heading RMS"], rows))
        del sims

        # 4. speed and memory on a simulated 24 h input
        from eits.simulate import PatientParams, simulate_patient

        print(f"\n## Speed on {args.speed_hours:g} h at 200 Hz (each in its own process)",
              flush=True)
        sim = simulate_patient(PatientParams(duration_h=args.speed_hours), seed=5)
        rec = sim.recording
        del sim
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            rec = drift.correct(rec, drift.fit("temperature_interp", rec,
                                               stationary.detect(rec)), inplace=True)
        path = tmp / "speed.npz"
        np.savez(path, acc=rec.acc_g, gyr=rec.gyr_dps, t=rec.t_s)
        n = rec.n_samples
        del rec
        sp = speed(path, n, repeats=3, slice_n=int(args.vqf_hours * 3600 * 200))
        # wall time includes the page faults of the fresh output; CPU time is less
        # disturbed by the other jobs of a shared machine
        result["speed"] = {"n_samples": n, **sp}
        rows = [[name, f"{d['ns_per_sample']:.0f}", f"{d['cpu_ns_per_sample']:.0f}",
                 f"{d['seconds_full']:.2f}",
                 f"{d['own_mb_full']:.0f}",
                 (f"{d['timed_samples'] / 720000:g} h slice, scaled" if d["scaled"]
                  else "whole input")] for name, d in sp.items()]
        print(f"\n{n:,} samples ({n / 720000:.1f} h at 200 Hz); memory: VmHWM increase "
              "over the loaded input (linear in N: scaled like the time for a slice)\n")
        print(md_table(["estimator", "ns/sample (wall)", "ns/sample (CPU)", "s for the input",
                        "own memory (MB)", "timed on"], rows))
        if not args.no_pipeline:
            print("\n## Whole pipeline peak memory (simulated patient, VmHWM)", flush=True)
            result["pipeline"] = pl = pipeline_peak(args.speed_hours, tmp)
            print()
            print(md_table(["orientation", "samples", "peak memory (MB)",
                            "drift + orientation (s)", "pipeline total (s)"],
                           [[m, f"{d['n_samples']:,}", f"{d['peak_mb']:.0f}",
                             f"{d['chain_s']:.2f}", f"{d['total_s']:.2f}"]
                            for m, d in pl.items()]))
    result["seconds"] = time.perf_counter() - t_start
    out = HERE / "out" / "orientation.json"
    out.parent.mkdir(exist_ok=True)
    tmp_path = out.with_suffix(".json.tmp")
    tmp_path.write_text(json.dumps(result, indent=1, default=float))
    os.replace(tmp_path, out)
    print(f"\nwrote {out} ({result['seconds']:.0f} s)")


if __name__ == "__main__":
    main()
