"""A living head on real study days: still periods, off-head spells and re-tapings found
without being told (issue 26).

Every simulated head breathes and has a pulse (:mod:`eits.simulate.physio`). For each case
and seed one day is simulated and processed twice by :func:`eits.pipeline.process`: *told*
(the registry lists every off-head spell and re-taping, from the truth) and *found* (the
registry lists neither: the toolkit must find them). Cases:

- ``breathing``: no breathing, and breathing of 0.02, 0.1 and 0.3 deg: still periods found
  on the head and the heading error (goal: within 1.5x the error without breathing; a head
  without breathing has no micro-motion and reads as off the head, so that baseline is
  processed with the off-head cue switched off);
- ``still_sleep``: 1-4 h of still supine sleep (only breathing and the pulse move the head):
  worn time falsely excluded (goal: <= 2 min per night);
- ``pillow``, ``warm_pillow``, ``table``: an off-head spell of 20-60 min on a cooling
  pillow, a warm pillow that keeps its temperature, the bedside table, then re-taped at a
  new angle without a bed calibration: off-head time counted as worn (goal: <= 5 min per
  spell of >= 15 min), the re-taping found and its mount within 2 deg;
- ``starts_on_head``: the recording starts on the head (no table time): still periods on
  the head, a report-ready result.

Every case: time within 30 deg over the counted time against the truth's worn time (goal:
0.5 pp) and the gravity-form sector histogram with the inner ring as one cell (goal: 1 % of
time in another cell). ``--study N`` also runs the demo study (``eits.simulate.make_study``)
told and found.

The default seeds (100-102) were not looked at while the thresholds were set (those used
seeds 1, 3, 5, 11 and 12). Usage: ``python benchmarks/bench_clinical.py [--hours 10]
[--seeds 100 101 102] [--study 0]``. Writes benchmarks/out/clinical.json and the section
between the ``clinical`` markers of benchmarks/RESULTS.md.

``--multi-day 5`` (issue 24) adds 5-day patients (:func:`eits.simulate.demo.multi_day_params`
at 100 Hz: meals and toilet visits within SUPER-DMEK's 10 min an hour, adherence declining
over the days, re-taped on day 3 with the re-taping noted; the last seed's battery runs out
on the last day), seeds 300-302 (held out: the simulator was developed on seeds 5 and 31).
Each is simulated and written in one fresh process and processed in another, so each
stage's peak RSS is its own; per day, the pipeline's :func:`eits.regimen.days_table` is
held against the truth's (:func:`eits.simulate.compliance.true_days`): compliance (goal:
within 0.5 pp) and the regimen's met hours (goal: within 1 a day). Written between the
``multi-day`` markers of RESULTS.md; ``--cases`` with no case runs only these.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing
import resource
import sys
import tempfile
import time
import warnings
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np
import pandas as pd
from scipy.spatial.transform import Rotation

from eits import fsutil, posture
from eits.calibration import estimate_from_cube
from eits.config import load_registry
from eits.epochs import truth_epochs
from eits.evaluation import errors_against_truth, rms
from eits.io import read_cwa
from eits.params import PipelineParams
from eits.pipeline import process
from eits.simulate import PatientParams, SensorErrors, Truth, simulate_cube, simulate_patient
from eits.simulate.truth import write_simulation

HERE = Path(__file__).parent
OUT = HERE / "out" / "clinical.json"
RESULTS = HERE / "RESULTS.md"
DEVICE = 7001
START = "2026-03-02 20:30:00"  # the night falls inside a 10 h day
NO_CUE = PipelineParams.from_dict({"posture.wear.micro_absent": 0.0,
                                   "posture.wear.micro_present": 0.0})
CASES = ("breathing", "still_sleep", "pillow", "warm_pillow", "table", "starts_on_head")
BREATHS = (None, 0.02, 0.1, 0.3)


def case_params(case: str, hours: float, rng: np.random.Generator,
                breath: float | None = 0.1, calibrated: bool = False) -> PatientParams:
    """The day of one case (module docstring); random draws from ``rng``; ``calibrated``:
    a bed calibration (still, nod) follows a re-taping."""
    kw = dict(duration_h=hours, start=START, pre_surgery_h=0.5, removal_h=hours,
              after_removal_h=0.3, remount_bed_calibration=calibrated,
              living=breath is not None, breath_amp_deg=breath)
    if case == "still_sleep":
        a_h = float(rng.uniform(2.6, 3.0))  # soon after 23:00
        kw["still_sleep"] = ((a_h, float(min(rng.uniform(1.0, 4.0), hours - a_h - 1.0))),)
        kw["living"], kw["breath_amp_deg"] = True, None  # drawn: 0.02-0.3 deg
    elif case in ("pillow", "warm_pillow", "table"):
        where = case.replace("_", " ")
        length_h = float(rng.uniform(20, 60) / 60)
        kw["off_head_spells"] = ((float(rng.uniform(1.0, max(1.0, hours - 1.5 - length_h))),
                                  length_h, where),)
        kw["living"], kw["breath_amp_deg"] = True, None
    elif case == "starts_on_head":
        kw.update(pre_surgery_h=0.5, surgery_min=40.0, living=True, breath_amp_deg=None)
    return PatientParams(**kw)


def _iso(t: pd.Timestamp) -> str:
    return t.round("s").isoformat()


def truth_registry(truth: Truth, pid: str, rec: str, sensor: int, p: PatientParams,
                   told: bool, truth_file: str) -> str:
    """A registry entry; ``told`` lists every off-head spell and re-taping of the truth."""
    surgery = pd.Timestamp(p.start)
    lines = [f"[patients.{pid}]", f'recording = "{rec}"', f"sensor = {sensor}",
             f'surgery_end = "{_iso(surgery)}"',
             f'sensor_removed = "{_iso(surgery + pd.Timedelta(hours=p.removal_h))}"',
             'operated_eye = "left"', f'truth = "{truth_file}"']
    if told:
        st = truth.states()
        off = st[st.status == "off head"]
        if len(off):
            spans = [(pd.Timestamp(a, unit="s"), pd.Timestamp(b, unit="s"))
                     for a, b in zip(off.t_start_s, off.t_end_s, strict=True)]
            lines.append("off_head = [" + ", ".join(f'["{_iso(a)}", "{_iso(b)}"]'
                                                    for a, b in spans) + "]")
            lines.append("remounts = [" + ", ".join(f'"{_iso(b)}"' for _, b in spans) + "]")
    return "\n".join(lines) + "\n"


def _sector(up: np.ndarray) -> np.ndarray:
    """Gravity-form sector histogram with the inner ring as one cell (the clinical form)."""
    h = posture.sector_histogram(posture.direction_deg(up), posture.tilt_deg(up))
    return np.concatenate([[h[0].sum()], h[1:].ravel()])


def _angle(q1, q2) -> float:
    r = Rotation.from_quat(q1, scalar_first=True) * Rotation.from_quat(
        q2, scalar_first=True).inv()
    return float(np.degrees(r.magnitude()))


def _z_angle(q1, q2) -> float:
    """Angle between the head z axes (out of the forehead) of two mounts, in sensor
    coordinates, deg: what tilt from supine depends on (a mount estimated without a nod
    cannot see its rotation about that axis)."""
    z1, z2 = (Rotation.from_quat(q, scalar_first=True).inv().apply([0.0, 0.0, 1.0])
              for q in (q1, q2))
    return float(np.degrees(np.arccos(np.clip(z1 @ z2, -1.0, 1.0))))


def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    m = np.concatenate([[0], np.asarray(mask, int), [0]])
    e = np.flatnonzero(np.diff(m))
    return list(zip(e[::2], e[1::2], strict=True))


def score(res, truth: Truth) -> dict:
    """Figures of one processed day against its truth (module docstring)."""
    ep = res.posture()
    df = ep.df
    ep_s = ep.epoch_s
    tr = truth_epochs(truth, float(df["t_s"].iloc[0]), len(df), ep_s)
    true = tr["true_status"].to_numpy().astype(str)
    ours = df["status"].astype(str).to_numpy()
    worn = (true == "worn") & tr["valid"].to_numpy(bool)
    up_o = df[["up_x", "up_y", "up_z"]].to_numpy(np.float64)
    up_t = tr[["up_x", "up_y", "up_z"]].to_numpy(np.float64)
    incl = df["included"].to_numpy(bool)
    within_true = 100 * float(np.mean(posture.tilt_deg(up_t[worn]) < 30))
    within_ours = 100 * float(np.mean(posture.tilt_deg(up_o[incl]) < 30)) if incl.any() \
        else float("nan")
    sect = 100 * posture.histogram_difference(_sector(up_o[incl]), _sector(up_t[worn]))
    worn_as_off = float(((true == "worn") & (ours == "off head")).sum() * ep_s / 60)
    spells = []
    for a, b in _runs(true == "off head"):
        if (b - a) * ep_s >= 15 * 60:
            spells.append({"true_min": (b - a) * ep_s / 60,
                           "counted_worn_min": float((ours[a:b] == "worn").sum() * ep_s / 60)})
    # re-tapings: a mount stretch starting within 10 min of each true one, and its error
    st = truth.states()
    t0 = float(truth.t0_epoch_s)
    mounts = res.alignment["mounts"]
    retape = []
    for row in st[(st.status == "worn") & (st["mount"] > 0)].itertuples():
        at = row.t_start_s - t0
        near = [m for m in mounts[1:] if abs(m["start_s"] - at) <= 600]
        err = _angle(near[0]["q_mount"], truth.mounts[row.mount]) if near else None
        retape.append({"found": bool(near), "mount_error_deg": err,
                       "z_error_deg": _z_angle(near[0]["q_mount"], truth.mounts[row.mount])
                       if near else None,
                       "method": near[0]["method"] if near else None})
    first = _angle(mounts[0]["q_mount"], truth.mounts[0])
    mid = 0.5 * (res.periods["t_start_s"] + res.periods["t_end_s"]).to_numpy()  # clock s
    on_head = truth.status_at(mid) == "worn" if len(mid) else np.zeros(0, bool)
    dur = res.periods["duration_s"].to_numpy()
    out = {"within30_true_pct": within_true, "within30_ours_pct": within_ours,
           "within30_diff_pp": within_ours - within_true, "sector_diff_pct": sect,
           "worn_as_off_min": worn_as_off, "spells": spells, "retapings": retape,
           "first_mount_error_deg": first, "periods_on_head": int(on_head.sum()),
           "periods_on_head_h": float(dur[on_head].sum() / 3600),
           "periods_off_head": int((~on_head).sum()), "review": int(len(ep.review)),
           "drift_model": res.qc.get("drift_model")}
    a = res.arrays
    if "q_head" in a and not retape:  # heading: one mount (a new one has its own reference)
        err = errors_against_truth(a["q_head"].astype(np.float64), a["t_s"], truth.worn_only())
        out["heading_rms_deg"] = rms(err["heading_err_deg"])
        out["tilt_rms_deg"] = rms(err["tilt_err_deg"])
    return out


def _sensor(root: Path, seed: int) -> SensorErrors:
    e = SensorErrors.random(np.random.default_rng(100 + seed))
    raw = root / "data" / "raw"
    write_simulation(simulate_cube(e, seed=seed, device_id=DEVICE + seed), raw / f"cube{seed}.cwa")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        cal = estimate_from_cube(read_cwa(raw / f"cube{seed}.cwa")).calibration
    cal.save(root / "data" / "sensors")
    return e


def sensor_setup(root: Path, seeds) -> tuple[str, dict]:
    """Each seed's sensor: its registry entries (the cube recordings) and its errors, the
    calibration saved (:func:`_sensor`)."""
    sensors = "".join(f'[sensors."{DEVICE + s}"]\ncube_recording = "data/raw/cube{s}.cwa"\n\n'
                      for s in seeds)
    return sensors, {s: _sensor(root, s) for s in seeds}


def run_cases(root: Path, cases, seeds, hours: float) -> list[dict]:
    """Every case and seed, told and found."""
    raw = root / "data" / "raw"
    sensors, errors = sensor_setup(root, seeds)
    rows = []
    for case in cases:
        for s in seeds:
            breaths = BREATHS if case == "breathing" else (0.1,)
            spell = case in ("pillow", "warm_pillow", "table")
            for breath, calibrated in [(b, c) for b in breaths
                                       for c in ((False, True) if spell else (False,))]:
                p = case_params(case, hours, np.random.default_rng([s, CASES.index(case)]),
                                breath, calibrated)
                sim = simulate_patient(p, errors[s], seed=s, device_id=DEVICE + s)
                name = (f"{case}{s}_{'none' if breath is None else breath}"
                        f"{'_cal' if calibrated else ''}").replace(".", "p")
                write_simulation(sim, raw / f"{name}.cwa")
                del sim
                truth = Truth.load(raw / f"{name}.truth.npz")
                reg_text = sensors + "".join(
                    truth_registry(truth, f"{name}_{how}", f"data/raw/{name}.cwa", DEVICE + s,
                                   p, how == "told", f"data/raw/{name}.truth.npz")
                    for how in ("told", "found"))
                reg_path = root / "data" / f"{name}.toml"
                reg_path.write_text(reg_text)
                reg = load_registry(reg_path)
                # a head without breathing has no micro-motion, so it reads as off the head:
                # its heading (the baseline) is taken with the off-head cue switched off
                params = NO_CUE if breath is None and case == "breathing" else None
                for how in ("told", "found"):
                    t = time.perf_counter()
                    with warnings.catch_warnings():
                        warnings.simplefilter("ignore")
                        res = process(f"{name}_{how}", registry=reg, cache=False,
                                      progress=False, params=params)
                        sc = score(res, truth)
                    rows.append({"case": case + (" + bed cal." if calibrated else ""),
                                 "seed": s, "breath_deg": breath, "how": how,
                                 "run_s": time.perf_counter() - t,
                                 "physiology": truth.params.get("physiology"), **sc})
                    print(f"{case} seed {s} breath {breath} {how}: {rows[-1]['run_s']:.1f} s",
                          file=sys.stderr)
    return rows


def run_study(root: Path, n: int, hours: float) -> list[dict]:
    """The demo study (:func:`eits.simulate.make_study`), each patient told and found."""
    from eits.simulate import make_study
    from eits.simulate.demo import DEMO_DEVICE_ID

    reg_path = make_study(root / "data" / "raw", n, registry=root / "data" / "study.toml",
                          hours=hours)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        estimate_from_cube(read_cwa(root / "data" / "raw" / "demo_cube.cwa")
                           ).calibration.save(root / "data" / "sensors")
    base = load_registry(reg_path)
    rows = []
    text = f'[sensors."{DEMO_DEVICE_ID}"]\ncube_recording = "data/raw/demo_cube.cwa"\n\n'
    for pid in base.patients:
        e = base.patient(pid)
        truth = Truth.load(e.truth)
        p = PatientParams(**{k: (tuple(v) if isinstance(v, list) else v)
                             for k, v in truth.params.items()
                             if k in PatientParams.__dataclass_fields__})
        for how in ("told", "found"):
            text += truth_registry(truth, f"{pid}_{how}", base.relative(e.recording),
                                   DEMO_DEVICE_ID, p, how == "told", base.relative(e.truth))
            text += f"bed_calibration_s = {list(e.bed_calibration_s)}\n" \
                if e.bed_calibration_s else ""
    reg2 = root / "data" / "study_told_found.toml"
    reg2.write_text(text)
    reg = load_registry(reg2)
    for pid in base.patients:
        truth = Truth.load(base.patient(pid).truth)
        for how in ("told", "found"):
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                res = process(f"{pid}_{how}", registry=reg, cache=False, progress=False)
                rows.append({"case": "study", "seed": pid, "breath_deg": None, "how": how,
                             "physiology": truth.params.get("physiology"),
                             **score(res, truth)})
            print(f"study {pid} {how}", file=sys.stderr)
    return rows


def _fmt(v, spec=".2f") -> str:
    return "-" if v is None or (isinstance(v, float) and not np.isfinite(v)) else format(v, spec)


def table(rows: list[dict]) -> str:
    """The results as markdown (one row per case, seed and how, then the goals)."""
    out = ["| case | seed | breath deg | how | periods on head (h) | heading RMS deg | "
           "worn as off min | off counted worn min (per spell) | re-taping found, mount "
           "err deg (z axis) | within 30: truth % | diff pp | sector diff % | review |",
           "|---|---|---:|---|---:|---:|---:|---|---|---:|---:|---:|---:|"]
    for r in rows:
        spells = ", ".join(f"{s['counted_worn_min']:.1f}/{s['true_min']:.0f}"
                           for s in r["spells"]) or "-"
        ret = ", ".join((f"yes {_fmt(x['mount_error_deg'])} (z {_fmt(x['z_error_deg'])})")
                        if x["found"] else "no" for x in r["retapings"]) or "-"
        b = r["breath_deg"]
        if b is None and r["physiology"]:
            b = r["physiology"]["breath_amp_deg"]
        out.append(f"| {r['case']} | {r['seed']} | {_fmt(b)} | {r['how']} | "
                   f"{r['periods_on_head']} ({r['periods_on_head_h']:.2f}) | "
                   f"{_fmt(r.get('heading_rms_deg'))} | {r['worn_as_off_min']:.1f} | {spells} | "
                   f"{ret} | {r['within30_true_pct']:.2f} | {r['within30_diff_pp']:+.2f} | "
                   f"{r['sector_diff_pct']:.2f} | {r['review']} |")
    return "\n".join(out)


def goals(rows: list[dict]) -> str:
    """Each goal of issue 26, told and found, over every row of a living head (worst case;
    the head without breathing is only the heading baseline)."""
    lines = ["| goal | told | found |", "|---|---|---|"]

    living = [r for r in rows if not (r["case"] == "breathing" and r["breath_deg"] is None)]

    def worst(how, f, agg=max):
        vals = [v for r in living if r["how"] == how for v in f(r)]
        return agg(vals) if vals else None

    checks = [
        ("worn time falsely excluded, min per day [<= 2 per night of still sleep]",
         lambda r: [r["worn_as_off_min"]], ".1f"),
        ("off-head time counted as worn, min per spell >= 15 min [<= 5]",
         lambda r: [s["counted_worn_min"] for s in r["spells"]], ".1f"),
        ("re-tapings found [all]", lambda r: [x["found"] for x in r["retapings"]], None),
        ("mount error of a re-taping with a bed calibration, deg [<= 2]",
         lambda r: [x["mount_error_deg"] for x in r["retapings"]
                    if x["mount_error_deg"] is not None and x["method"] == "bed calibration"],
         ".2f"),
        ("head z axis error of a re-taping without one (estimated), deg [<= 2]",
         lambda r: [x["z_error_deg"] for x in r["retapings"]
                    if x["z_error_deg"] is not None and x["method"] != "bed calibration"],
         ".2f"),
        ("|time within 30 deg - truth|, pp [<= 0.5]",
         lambda r: [abs(r["within30_diff_pp"])], ".2f"),
        ("clinical sector histogram, % in another cell [<= 1]",
         lambda r: [r["sector_diff_pct"]], ".2f"),
    ]
    for name, f, spec in checks:
        cells = []
        for how in ("told", "found"):
            if spec is None:
                vals = [v for r in living if r["how"] == how for v in f(r)]
                cells.append(f"{sum(vals)}/{len(vals)}" if vals else "-")
            else:
                cells.append(_fmt(worst(how, f), spec))
        lines.append(f"| {name} | {cells[0]} | {cells[1]} |")
    br = [r for r in rows if r["case"] == "breathing" and r["how"] == "found"]
    if br:
        for seed in sorted({r["seed"] for r in br}):
            rs = {r["breath_deg"]: r for r in br if r["seed"] == seed}
            base = rs.get(None, {}).get("heading_rms_deg")
            txt = ", ".join(f"{b}: {_fmt(rs[b].get('heading_rms_deg'))}"
                            f" ({_fmt(rs[b].get('heading_rms_deg') / base, '.2f')}x)"
                            for b in BREATHS[1:] if b in rs and base)
            lines.append(f"| heading RMS deg, seed {seed}, no breathing {_fmt(base)} "
                         f"[<= 1.5x] | | {txt} |")
    return "\n".join(lines)


MULTI_DAY_SEEDS = (300, 301, 302)


def _peak_mb(who=resource.RUSAGE_SELF) -> float:
    return resource.getrusage(who).ru_maxrss / 1024


def multi_day_case(days: int, seed: int, last: bool, fs_hz: float) -> PatientParams:
    """The 5-day patient of one seed: surgery ending at a clock hour from the seed; the
    last seed's battery runs out 14 h before the check-up."""
    from eits.simulate.demo import multi_day_params

    rng = np.random.default_rng([seed, 24])
    start = pd.Timestamp("2026-05-04") + pd.Timedelta(minutes=round(rng.uniform(9, 16) * 60))
    return multi_day_params(days, start=start.isoformat(sep=" "), fs_hz=fs_hz,
                            retape_day=3 if days >= 3 else None,
                            battery_h=24.0 * days - 14 if last and days > 1 else None)


def _simulate_one(root: str, days: int, seed: int, last: bool, fs_hz: float) -> dict:
    """In a fresh process: the sensor's cube and calibration, the patient simulated and
    written; the time of each and this process's peak RSS."""
    root = Path(root)
    e = _sensor(root, seed)
    p = multi_day_case(days, seed, last, fs_hz)
    t = time.perf_counter()
    sim = simulate_patient(p, e, seed=seed, device_id=DEVICE + seed)
    t_sim = time.perf_counter() - t
    n = sim.recording.n_samples
    rss_sim = _peak_mb()
    t = time.perf_counter()
    write_simulation(sim, root / "data" / "raw" / f"md{seed}.cwa")
    return {"samples": n, "simulate_s": t_sim, "write_s": time.perf_counter() - t,
            "simulate_peak_mb": rss_sim, "simulate_write_peak_mb": _peak_mb()}


def _process_one(root: str, days: int, seed: int, last: bool, fs_hz: float) -> dict:
    """In a fresh process: the pipeline on the recording (its registry lists the re-taping
    and the regimen), then each day against the truth."""
    from eits import regimen
    from eits.config.regimen import Regimen
    from eits.simulate.compliance import true_days
    from eits.simulate.demo import MULTI_DAY_REGIMEN

    root = Path(root)
    p = multi_day_case(days, seed, last, fs_hz)
    reg_t = {"supine_days": float(days), **MULTI_DAY_REGIMEN}
    truth = Truth.load(root / "data" / "raw" / f"md{seed}.truth.npz")
    text = (f'[sensors."{DEVICE + seed}"]\ncube_recording = "data/raw/cube{seed}.cwa"\n\n'
            + truth_registry(truth, f"md{seed}", f"data/raw/md{seed}.cwa", DEVICE + seed, p,
                             True, f"data/raw/md{seed}.truth.npz")
            + "regimen = { " + ", ".join(f"{k} = {v:g}" for k, v in reg_t.items()) + " }\n")
    path = root / "data" / f"md{seed}.toml"
    path.write_text(text)
    t = time.perf_counter()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        res = process(f"md{seed}", registry=load_registry(path), cache=False, progress=False)
        ep = res.posture()
    t_proc = time.perf_counter() - t
    reg = res.regimen()
    assert reg == Regimen(**reg_t), (reg, reg_t)
    ours = regimen.days_table(ep, reg).set_index("day")
    true = true_days(truth, reg).set_index("day")
    s = regimen.summary(ep, reg)
    rows = []
    for d in true.index:
        o, r = ours.loc[d] if d in ours.index else None, true.loc[d]
        row = {"seed": seed, "day": int(d), "battery": p.battery_h,
               "recorded_h_true": float(r.recorded_h),
               "recorded_h_ours": float(o.recorded_h) if o is not None else 0.0,
               "within_true_pct": float(r.within_regimen_pct),
               "within_ours_pct": float(o.within_regimen_pct) if o is not None else np.nan}
        row["within_diff_pp"] = row["within_ours_pct"] - row["within_true_pct"]
        for k in ("met", "not_met", "undetermined", "not_recorded"):
            row[f"{k}_true"] = int(r[f"hours_{k}"])
            row[f"{k}_ours"] = int(o[f"hours_{k}"]) if o is not None else 0
        rows.append(row)
    return {"days": rows, "process_s": t_proc, "process_peak_mb": _peak_mb(),
            "recorded_pct_ours": s["regimen_recorded_pct"],
            "recorded_pct_true": 100 * float(true.recorded_h.sum()) / reg.prescribed_h}


def run_multi_day(root: Path, days: int, seeds, fs_hz: float) -> list[dict]:
    """Every seed: simulated in one fresh process, processed in another (module docstring)."""
    spawn = multiprocessing.get_context("spawn")
    out = []
    for i, seed in enumerate(seeds):
        args = (str(root), days, seed, i == len(seeds) - 1, fs_hz)
        rec = {"seed": seed}
        for fn in (_simulate_one, _process_one):
            with ProcessPoolExecutor(max_workers=1, mp_context=spawn) as pool:
                rec.update(pool.submit(fn, *args).result())
        print(f"multi-day seed {seed}: {rec['samples']:,} samples, simulate "
              f"{rec['simulate_s']:.0f} s + write {rec['write_s']:.0f} s (peak "
              f"{rec['simulate_write_peak_mb']:.0f} MB), process {rec['process_s']:.0f} s "
              f"(peak {rec['process_peak_mb']:.0f} MB)", file=sys.stderr)
        (root / "data" / "raw" / f"md{seed}.cwa").unlink()  # 0.5 GB each
        out.append(rec)
    return out


def multi_day_md(recs: list[dict], days: int, fs_hz: float, run_s: float) -> str:
    """The multi-day section of RESULTS.md: the goals, each recording's time and memory,
    and every day against the truth."""
    rows = [r for rec in recs for r in rec["days"]]
    rec_rows = [r for r in rows if r["recorded_h_true"] > 0]
    pp = max((abs(r["within_diff_pp"]) for r in rec_rows), default=float("nan"))
    met = max((abs(r["met_ours"] - r["met_true"]) for r in rows), default=0)
    peak = max(max(x["simulate_write_peak_mb"], x["process_peak_mb"]) for x in recs)
    out = [f"## Multi-day patients (`benchmarks/bench_clinical.py --multi-day {days}`, "
           "issue 24)\n",
           f"{days} days at {fs_hz:g} Hz, SUPER-DMEK regimen (supine within 30 deg, 10 min "
           "of every hour allowed out), seeds "
           f"{[x['seed'] for x in recs]} (held out), run {run_s:.0f} s on 2 shared cores; "
           "the last seed's battery runs out 14 h before the check-up. Truth: the true head "
           "orientation and worn status (`eits.simulate.compliance`); ours: "
           "`eits.regimen.days_table` of the pipeline's epochs.\n",
           "| goal | worst |", "|---|---|",
           f"| per-day compliance, pipeline - truth, pp [<= 0.5] | {pp:.2f} |",
           f"| met hours per day, pipeline - truth [<= 1] | {met} |",
           f"| peak RSS of one stage (simulate + write, or process), MB | {peak:.0f} |", "",
           "| seed | samples | simulate s | write s | peak MB (simulate / + write) | "
           "process s | peak MB | recorded % of prescribed (ours / truth) |",
           "|---|---:|---:|---:|---|---:|---:|---|"]
    for x in recs:
        out.append(f"| {x['seed']} | {x['samples']:,} | {x['simulate_s']:.0f} | "
                   f"{x['write_s']:.0f} | {x['simulate_peak_mb']:.0f} / "
                   f"{x['simulate_write_peak_mb']:.0f} | {x['process_s']:.0f} | "
                   f"{x['process_peak_mb']:.0f} | {x['recorded_pct_ours']:.1f} / "
                   f"{x['recorded_pct_true']:.1f} |")
    out += ["", "| seed | day | recorded h (ours / truth) | within 30 deg: truth % | diff pp | "
            "met (ours / truth) | not met | undetermined | not recorded |",
            "|---|---:|---|---:|---:|---|---|---|---|"]
    for r in rows:
        out.append(f"| {r['seed']} | {r['day']} | {r['recorded_h_ours']:.2f} / "
                   f"{r['recorded_h_true']:.2f} | {_fmt(r['within_true_pct'])} | "
                   f"{_fmt(r['within_diff_pp'], '+.2f')} | " + " | ".join(
                       f"{r[k + '_ours']} / {r[k + '_true']}"
                       for k in ("met", "not_met", "undetermined", "not_recorded")) + " |")
    return "\n".join(out)


MARKERS = ("<!-- clinical: benchmarks/bench_clinical.py -->", "<!-- /clinical -->")
MULTI_DAY_MARKERS = ("<!-- multi-day: benchmarks/bench_clinical.py --multi-day -->",
                     "<!-- /multi-day -->")


def write_results(path: Path, md: str, markers: tuple[str, str] = MARKERS) -> None:
    """Replace the section between ``markers`` of ``path`` (RESULTS.md; added at the end if
    absent): by default the ``clinical`` one."""
    begin, end = markers
    text = path.read_text() if path.exists() else ""
    block = f"{begin}\n{md}\n{end}"
    if begin in text and end in text:
        text = text[:text.index(begin)] + block + text[text.index(end) + len(end):]
    else:
        text = text.rstrip() + "\n\n" + block + "\n"
    fsutil.write_text(path, text)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--hours", type=float, default=10.0, help="hours after the end of surgery")
    ap.add_argument("--seeds", type=int, nargs="+", default=[100, 101, 102])
    ap.add_argument("--cases", nargs="*", default=list(CASES), choices=CASES,
                    help="the living-head cases (none: only --multi-day)")
    ap.add_argument("--study", type=int, default=0, help="patients of the demo study (0: none)")
    ap.add_argument("--study-hours", type=float, default=24.0)
    ap.add_argument("--multi-day", type=int, default=0, metavar="DAYS",
                    help="multi-day patients of DAYS days (0: none; issue 24: 5)")
    ap.add_argument("--multi-day-seeds", type=int, nargs="+", default=list(MULTI_DAY_SEEDS))
    ap.add_argument("--multi-day-fs", type=float, default=100.0, help="their rate, Hz")
    ap.add_argument("--out", type=Path, default=OUT, help="the JSON written")
    ap.add_argument("--results", type=Path, default=RESULTS,
                    help="the RESULTS.md whose clinical section is replaced")
    args = ap.parse_args(argv)
    t_run = time.perf_counter()
    rows, study, multi, text = [], [], [], []
    with tempfile.TemporaryDirectory(prefix="bench_clinical_") as tmp:
        root = Path(tmp)
        if args.cases or args.study:
            rows = run_cases(root, args.cases, args.seeds, args.hours)
            study = run_study(root, args.study, args.study_hours) if args.study else []
            run_s = time.perf_counter() - t_run
            md = ["## A living head (`benchmarks/bench_clinical.py`, issue 26)\n",
                  f"{args.hours:g} h days after surgery, seeds {args.seeds} (not used to set "
                  f"the thresholds), run {run_s:.0f} s. *told*: the registry lists every "
                  "off-head spell and re-taping; *found*: it lists none. Spells: counted worn "
                  "/ true min.\n",
                  "### Goals (worst case over every row)\n", goals(rows + study), "",
                  "### Cases\n", table(rows)]
            if study:
                md += ["", f"### The demo study ({args.study} patients, {args.study_hours:g} h)"
                       "\n", goals(study), "", table(study)]
            text.append("\n".join(md))
            write_results(args.results, text[-1])
        if args.multi_day:
            t_md = time.perf_counter()
            multi = run_multi_day(root, args.multi_day, args.multi_day_seeds, args.multi_day_fs)
            text.append(multi_day_md(multi, args.multi_day, args.multi_day_fs,
                                     time.perf_counter() - t_md))
            write_results(args.results, text[-1], MULTI_DAY_MARKERS)
    run_s = time.perf_counter() - t_run
    print("\n\n".join(text))
    print(f"peak RSS, this process and its children: {_peak_mb():.0f} MB / "
          f"{_peak_mb(resource.RUSAGE_CHILDREN):.0f} MB")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    fsutil.write_text(args.out, json.dumps({"args": vars(args), "run_s": run_s, "rows": rows,
                                            "study": study, "multi_day": multi}, indent=1,
                                           default=str))
    return 0


if __name__ == "__main__":
    sys.exit(main())
