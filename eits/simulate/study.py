"""A simulated study (:func:`make_study`): N patients on the demo sensor, with outcomes.

Each patient's day is a real study day (:class:`~eits.simulate.patient.PatientParams`):
the sensor on a table before surgery, taped on in the operating room, worn ``hours``,
removed at the check-up and left on a table until read out. Patients differ in
compliance: a propensity ``c`` in [0, 1] (Beta distributed) sets how often and how long
they turn to the side or prone; every head breathes and has a pulse; some have off-head
spells (on a cooling pillow, a warm pillow or the bedside table, then re-taped at a new
angle), some of which the nursing record notes (registry ``off_head`` and ``remounts``),
some still supine sleep, some recordings start on the head (:data:`CASE_PATIENTS` makes
sure each case is there); one recording has a corrupt stretch of blocks (zeroed and garbage
bytes) that the reader must skip. The outcome ``graft_detachment`` is drawn with a
logistic probability that rises as the *realised* early compliance (fraction of the worn
first 3 h with the head within ``compliant_tilt_deg`` of supine, from the truth) falls::

    logit P(detachment) = detach_logit0 + detach_logit_slope * (1 - early_compliance)

Asked (``multi_day``), two multi-day patients follow, ``m01`` and ``m02``
(:data:`MULTI_DAY_PATIENTS`): 5 days at 100 Hz on SUPER-DMEK's regimen, which their
registry entries carry, re-taped on day 3; m02's battery runs out on day 5. They draw from
their own random stream, so the other patients are the same with them or without.
:func:`make_days_demo` writes one such patient with its own registry (``eits demo --days``).

Files: ``<raw_dir>/study/sNN.cwa`` with ``sNN.truth.npz`` beside it, the study truth
``<raw_dir>/study/study_truth.csv`` (propensity, realised early compliance, detachment
probability, corrupt blocks: simulation truth, not registry data) and the registry TOML.
Everything is written atomically (temporary file in the same folder, then renamed).
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from eits.io.cwa import BLOCK_BYTES, HEADER_BYTES
from eits.orientation.quaternion import rotate
from eits.simulate.cube import simulate_cube
from eits.simulate.demo import (
    DEMO_DEVICE_ID,
    DEMO_GROUP,
    DEMO_SEED,
    MULTI_DAY_FS_HZ,
    MULTI_DAY_REGIMEN,
    demo_file_ok,
    multi_day_params,
)
from eits.simulate.errors import SensorErrors
from eits.simulate.patient import PatientParams, _write_patient, simulate_patient, write_patient
from eits.simulate.truth import Simulation, check_cwa_rate, write_simulation


@dataclass
class StudyParams:
    """How the simulated study's patients vary.

    Attributes
    ----------
    first_surgery : default "2026-04-01 10:00:00". End of the first patient's surgery
        (local clock); one patient per day after it, at a random clock time.
    surgery_clock_h : default (9.0, 16.0). Range of the clock hour of the end of surgery.
    pre_surgery_h : default (0.5, 2.0). Range of the recording time before the end of
        surgery, h.
    after_removal_h : default (0.2, 1.0). Range of the time on the table after removal, h.
    compliance_beta : default (2.5, 1.5). Beta(a, b) of the compliance propensity.
    off_head_prob : default 0.35. Chance of off-head spells (patient s01 always has one).
    off_head_min : default (10.0, 90.0). Range of a spell's duration, min.
    noted_prob : default 0.5. Chance that a spell (and its re-taping) is in the registry.
    remount_calibration_prob : default 0.7. Chance of a bed calibration after re-taping.
    compliant_tilt_deg : default 30. Head within this of supine counts as compliant, deg.
    detach_logit0, detach_logit_slope : default -2.2, 4.0. The outcome model above.
    rebubbling_prob : default 0.7. Chance of rebubbling after a detachment (never without).
    age_bands, age_probs : the age bands and their probabilities.
    corrupt_blocks : default (2, 3). Zeroed, then garbage blocks (random bytes after the
        block type, failing the checksum) in the corrupt recording (the last patient), at
        40 % of the file.
    off_head_places : where a sensor lies during a spell
        (:data:`eits.simulate.patient.OFF_HEAD_PLACES`), drawn uniformly.
    still_sleep_prob, still_sleep_h : default 0.4, (1, 4). Chance of still supine sleep
        soon after lights out (only breathing and the pulse move the head) and its range, h.
    on_head_start_prob : default 0.2. Chance that the recording starts on the head (the
        sensor taped on before it was started: no table time before surgery).

    Patients s01-s05 always show one case each (:data:`CASE_PATIENTS`).
    """

    first_surgery: str = "2026-04-01 10:00:00"
    surgery_clock_h: tuple = (9.0, 16.0)
    pre_surgery_h: tuple = (0.5, 2.0)
    after_removal_h: tuple = (0.2, 1.0)
    compliance_beta: tuple = (2.5, 1.5)
    off_head_prob: float = 0.35
    off_head_min: tuple = (10.0, 90.0)
    noted_prob: float = 0.5
    remount_calibration_prob: float = 0.7
    compliant_tilt_deg: float = 30.0
    detach_logit0: float = -2.2
    detach_logit_slope: float = 4.0
    rebubbling_prob: float = 0.7
    age_bands: tuple = ("50-59", "60-69", "70-79", "80-89")
    age_probs: tuple = (0.15, 0.35, 0.35, 0.15)
    corrupt_blocks: tuple = (2, 3)
    off_head_places: tuple = ("pillow", "warm pillow", "table")
    still_sleep_prob: float = 0.4
    still_sleep_h: tuple = (1.0, 4.0)
    on_head_start_prob: float = 0.2


def corrupt_blocks(path: Path, first_block: int, n_zero: int, n_garbage: int,
                   rng: np.random.Generator) -> None:
    """Damage data blocks of a .cwa file in place: ``n_zero`` zeroed blocks from
    ``first_block``, then ``n_garbage`` blocks whose bytes after the block type and length
    (the first 4) are random, so their checksums fail (used on a temporary file before it
    is renamed into place; raw recordings are never modified)."""
    with open(path, "r+b") as f:
        f.seek(HEADER_BYTES + first_block * BLOCK_BYTES)
        f.write(bytes(n_zero * BLOCK_BYTES))
        for _ in range(n_garbage):
            f.seek(4, os.SEEK_CUR)
            f.write(rng.integers(0, 256, BLOCK_BYTES - 4, dtype=np.uint8).tobytes())


#: The manifest group of a registry ``make_study`` wrote (the only registry it replaces).
STUDY_REGISTRY_GROUP = "demo registry"

#: Patients that always show one case of a living head's study day (issue 26), by index:
#: an off-head spell on the pillow whose re-taping the registry does not list (s01), still
#: supine sleep (s02), a warm pillow (s03), the bedside table (s04) and a recording that
#: starts on the head, without table time (s05).
CASE_PATIENTS = {0: "pillow", 1: "still sleep", 2: "warm pillow", 3: "table", 4: "on head"}


def _patient_params(rng: np.random.Generator, sp: StudyParams, i: int, hours: float,
                    fs_hz: float) -> tuple[PatientParams, float, bool]:
    """The day of patient ``i``, its compliance propensity and whether its off-head spells
    must be left out of the registry (the re-taping is to be found)."""
    c = float(rng.beta(*sp.compliance_beta))
    lax = 1.0 - c
    end = pd.Timestamp(sp.first_surgery).normalize() + pd.Timedelta(days=i) + pd.Timedelta(
        minutes=round(rng.uniform(*sp.surgery_clock_h) * 60))
    case = CASE_PATIENTS.get(i)
    spells = []
    calib_s = PatientParams().calib_s
    if case in ("pillow", "warm pillow", "table") or (case is None
                                                     and rng.random() < sp.off_head_prob):
        lo = max(0.15 * hours, (calib_s + 120) / 3600)  # after the first bed calibration
        hi = min(0.8 * hours, hours - (calib_s + 120) / 3600)  # room for re-taping after
        for k in range(1 + int(rng.random() < 0.3)):
            length_h = min(rng.uniform(*sp.off_head_min) / 60, 0.1 * hours)
            if hi - lo <= length_h:
                break
            start_h = rng.uniform(lo, hi - length_h)
            where = case if case and k == 0 else str(rng.choice(sp.off_head_places))
            if all(start_h + length_h + 0.1 < a or start_h > a + b + 0.1 for a, b, _ in spells):
                spells.append((round(start_h, 4), round(length_h, 4), where))
    sleep = ()
    if case == "still sleep" or (case is None and rng.random() < sp.still_sleep_prob):
        clock_h = end.hour + end.minute / 60
        a_h = (23.5 - clock_h) % 24 + float(rng.uniform(0.0, 1.0))  # soon after lights out
        length_h = float(rng.uniform(*sp.still_sleep_h))
        if case == "still sleep" and a_h + length_h >= hours - 1:  # a short study: by day
            a_h, length_h = 0.3 * hours, min(length_h, 0.3 * hours)
        if a_h + length_h < hours - 1 and all(a_h + length_h + 0.2 < a or a_h > a + b + 0.2
                                              for a, b, _ in spells):
            sleep = ((round(a_h, 4), round(length_h, 4)),)
    pre_h = float(rng.uniform(*sp.pre_surgery_h))
    surgery_min = float(rng.uniform(25, 60))
    if case == "on head" or (case is None and rng.random() < sp.on_head_start_prob):
        surgery_min = max(surgery_min, pre_h * 60 + 1)  # taped on before the recording
    p = PatientParams(
        duration_h=hours, fs_hz=fs_hz, start=end.isoformat(sep=" "),
        pre_surgery_h=pre_h, surgery_min=surgery_min, removal_h=hours,
        after_removal_h=float(rng.uniform(*sp.after_removal_h)),
        off_head_spells=tuple(sorted(spells)), still_sleep=sleep,
        remount_bed_calibration=bool(case != "pillow"
                                     and rng.random() < sp.remount_calibration_prob),
        side_turns_per_h_day=0.3 + 3.0 * lax, side_turns_per_h_night=0.2 + 1.5 * lax,
        side_turn_median_s=120.0 + 1500.0 * lax, side_turn_deg=(30.0, 60.0 + 30.0 * lax),
        prone_prob=0.02 + 0.2 * lax, toilet_visits=2 + int(round(4 * lax)),
        fidget_per_h_day=10.0 + 20.0 * lax,
    )
    return p, c, case == "pillow"


def early_compliance(sim: Simulation, p: PatientParams, tilt_deg: float) -> float:
    """Fraction of the worn truth samples in the first 3 h after the end of surgery with
    the head within ``tilt_deg`` of supine (NaN if none are worn)."""
    tr = sim.truth
    t = tr.t_s - tr.t0_epoch_s - p.pre_surgery_h * 3600.0
    sel = (t >= 0) & (t < 3 * 3600.0) & (tr.status_at(tr.t_s) == "worn")
    if not sel.any():
        return float("nan")
    z = rotate(np.asarray(tr.q_head[sel], np.float64), np.array([0.0, 0.0, 1.0]))[:, 2]
    return float(np.mean(z >= np.cos(np.radians(tilt_deg))))


def _iso(t: pd.Timestamp) -> str:
    return t.strftime("%Y-%m-%dT%H:%M:%S")


#: The demo study's multi-day patients (``make_study(multi_day=True)``): id and the
#: arguments of :func:`eits.simulate.demo.multi_day_params` (5 days, re-taped on day 3; m02's
#: battery runs out on day 5, before the check-up).
MULTI_DAY_PATIENTS = (("m01", {}), ("m02", {"battery_h": 4 * 24 + 10.0}))
MULTI_DAY_DAYS = 5


def _registry_target(registry: Path, who: str, force: bool, rules: dict) -> None:
    """Raise unless ``registry`` may be written: a new .toml file, or one an earlier run of
    the demo wrote (manifest group :data:`STUDY_REGISTRY_GROUP`), never raw data or
    another registry."""
    from eits import fsutil

    if registry.suffix != ".toml":
        raise fsutil.SafetyError(f"{who}: the registry {registry} must be a .toml file")
    if (registry.exists() or registry.is_symlink()) and not fsutil.is_owned(
            registry, group=STUDY_REGISTRY_GROUP):
        raise fsutil.SafetyError(f"{who}: the registry {registry} exists and was not "
                                 "written by eits demo; it is never replaced: choose another "
                                 "--registry path")
    fsutil.check_output(registry, who, protected=[
        p for p in rules["protected"] if Path(p).resolve() != registry.resolve()],
        raw_dirs=rules["raw_dirs"], own_group=STUDY_REGISTRY_GROUP, force=force)


def _demo_sensor(raw_dir: Path, force: bool) -> tuple[SensorErrors, Path]:
    """The demo sensor's errors and its cube recording, written if absent (the same
    recording as :func:`eits.simulate.make_demo` writes)."""
    errors = SensorErrors.random(np.random.default_rng(DEMO_SEED))
    cube = raw_dir / "demo_cube.cwa"
    if not cube.exists():
        demo_file_ok(cube, force=force)
        write_simulation(simulate_cube(errors, seed=DEMO_SEED + 1, device_id=DEMO_DEVICE_ID),
                         cube, owned=DEMO_GROUP)
    return errors, cube


def _sensor_lines(rel, cube: Path) -> list[str]:
    return [f'[sensors."{DEMO_DEVICE_ID}"]', f'cube_recording = "{rel(cube)}"',
            'notes = "Demo sensor (simulated AX6): every study patient wears it."', ""]


def _toml_key(pid: str) -> str:
    """An id as a TOML key: bare, or quoted when it holds a dot (``demo-4.6d``), which a
    bare key would split into tables."""
    return pid if "." not in pid else f'"{pid}"'


def _entry_lines(pid: str, p: PatientParams, cwa: Path, truth: Path, rel, eye: str,
                 noted: list, regimen: dict | None = None) -> list[str]:
    """A simulated patient's registry entry: its files, surgery and removal, the bed
    calibration window, the ``noted`` off-head spells (and their re-tapings) and, given,
    its ``regimen``."""
    surgery_end = pd.Timestamp(p.start)
    t_pre = p.pre_surgery_h * 3600.0
    lines = [
        f"[patients.{_toml_key(pid)}]", f'recording = "{rel(cwa)}"',
        f"sensor = {DEMO_DEVICE_ID}",
        f'surgery_end = "{_iso(surgery_end)}"',
        f'sensor_removed = "{_iso(surgery_end + pd.Timedelta(hours=p.removal_h))}"',
        f'operated_eye = "{eye}"',
        f"bed_calibration_s = [{t_pre + 1:.1f}, {t_pre + p.calib_still_s - 1:.1f}]",
        f'truth = "{rel(truth)}"',
    ]
    if noted:
        spans = [(surgery_end + pd.Timedelta(hours=a), surgery_end + pd.Timedelta(hours=a + b))
                 for a, b, _ in noted]
        lines.append("off_head = [" + ", ".join(f'["{_iso(a)}", "{_iso(b)}"]'
                                                for a, b in spans) + "]")
        lines.append("remounts = [" + ", ".join(f'"{_iso(b)}"' for _, b in spans) + "]")
    if regimen:
        lines.append("regimen = { " + ", ".join(f"{k} = {v:g}" for k, v in regimen.items())
                     + " }")
    return lines


def make_study(raw_dir: str | os.PathLike, n: int, seed: int = 0, *, hours: float = 24.0,
               registry: str | os.PathLike | None = None, fs_hz: float = 200.0,
               params: StudyParams | None = None, force: bool = False,
               multi_day: bool = False) -> Path:
    """Simulate a study of ``n`` patients (see the module docstring) and write its registry.

    Parameters
    ----------
    raw_dir : path
        The raw folder (``data/raw``): recordings go to ``raw_dir/study/``; the demo cube
        ``raw_dir/demo_cube.cwa`` (the study sensor's calibration) is written if absent.
    n : int
        Number of patients (>= 1), ids ``s01``, ``s02``, ...
    seed : int
        Everything random derives from it.
    hours : float
        Wear time after the end of surgery (removal at the check-up then), h.
    registry : path, optional
        The registry TOML; default ``raw_dir/../study/patients.toml``
        (``data/study/patients.toml``). Paths in it are relative to its root (the folder
        above the registry's folder, as :func:`eits.config.load_registry` reads them).
    fs_hz : float
        Nominal sample rate, Hz (a .cwa rate, 3200 / 2^k: ..., 25, 50, 100, 200).
    params : StudyParams
    force : bool
        Replace existing files that are not the toolkit's own demo files (never raw data,
        a registered recording or a registry).
    multi_day : bool
        Also the two multi-day patients of :data:`MULTI_DAY_PATIENTS` (5 days at 100 Hz,
        SUPER-DMEK's regimen in their entries; about 2 x 550 MB and a few minutes to
        simulate), after the others, which they leave unchanged.

    Every argument and every target is checked before anything is simulated or written:
    the recordings and the study truth may replace only demo files the toolkit wrote
    (manifest group ``demo``); an existing registry is never replaced (unless it is the
    one an earlier ``make_study`` wrote, unchanged).

    Returns
    -------
    Path of the registry written.
    """
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
        raise ValueError(f"make_study: n = {n!r}: the number of patients must be an integer >= 1")
    if not np.isfinite(hours) or hours <= 0:
        raise ValueError(f"make_study: hours = {hours!r}: must be > 0")
    check_cwa_rate(fs_hz, "make_study: fs_hz =")
    sp = params or StudyParams()
    raw_dir = Path(raw_dir)
    folder = raw_dir / "study"
    registry = Path(registry) if registry else raw_dir.parent / "study" / "patients.toml"
    root = registry.resolve().parent.parent

    def rel(path: Path) -> str:
        return Path(os.path.relpath(path.resolve(), root)).as_posix()

    if not str(raw_dir).strip():
        raise ValueError("make_study: raw_dir '': give the raw-data folder, e.g. data/raw")
    _first, *_ = _patient_params(np.random.default_rng([seed, 7]), sp, 0, hours, fs_hz)
    try:
        _first.check()  # before anything is written
    except ValueError as exc:
        raise ValueError(f"make_study: hours = {hours!r}: {exc}") from None
    from eits import fsutil
    from eits.config import output_rules

    rules = output_rules()
    _registry_target(registry, "make_study", force, rules)
    ids = [f"s{i + 1:02d}" for i in range(n)] + (
        [pid for pid, _ in MULTI_DAY_PATIENTS] if multi_day else [])
    for f in [*(folder / f"{pid}.cwa" for pid in ids), folder / "study_truth.csv"]:
        demo_file_ok(f, force=force) if f.suffix == ".cwa" else fsutil.check_output(
            f, "make_study", force=force, new_in_raw=True, own_group=DEMO_GROUP,
            raw_dirs=rules["raw_dirs"], protected=rules["protected"])
    errors, cube = _demo_sensor(raw_dir, force)
    rng = np.random.default_rng([seed, 7])
    corrupt_i = n - 1
    lines = [
        f"# Simulated study (eits.simulate.study.make_study, n={n}, seed={seed}, "
        f"hours={hours:g}): not patient data.",
        "# Paths are relative to the folder above this file's folder (eits.config).", "",
        *_sensor_lines(rel, cube),
    ]
    rows = []

    def add(pid, p, c, unlisted, sim, rng, damage=None, bad="", regimen=None, written=None):
        """Write one patient (unless ``written``: its files), draw its outcome and add its
        entry and truth row."""
        cwa, truth = written or write_simulation(sim, folder / f"{pid}.cwa", damage=damage,
                                                 owned=DEMO_GROUP)
        ec = early_compliance(sim, p, sp.compliant_tilt_deg)
        prob = 1 / (1 + np.exp(-(sp.detach_logit0 + sp.detach_logit_slope
                                 * (1 - (ec if np.isfinite(ec) else c)))))
        detach = bool(rng.random() < prob)
        rebubble = bool(detach and rng.random() < sp.rebubbling_prob)
        eye = str(rng.choice(["left", "right"]))
        sex = str(rng.choice(["F", "M"]))
        age = str(rng.choice(list(sp.age_bands), p=list(sp.age_probs)))
        noted = [s for s in p.off_head_spells if rng.random() < sp.noted_prob
                 and not unlisted]
        lines.extend(_entry_lines(pid, p, cwa, truth, rel, eye, noted, regimen))
        lines.extend([f'notes = "Simulated study patient (seed {seed}), not patient data."', "",
                      f"[patients.{pid}.study]",
                      f"graft_detachment = {'true' if detach else 'false'}",
                      f"rebubbling = {'true' if rebubble else 'false'}",
                      f'age_band = "{age}"', f'sex = "{sex}"', f'eye = "{eye}"', ""])
        rows.append({"id": pid, "compliance_propensity": round(c, 4),
                     "early_compliance_true": round(ec, 4), "detachment_prob": round(prob, 4),
                     "graft_detachment": detach, "rebubbling": rebubble,
                     "off_head_spells_h": ";".join(f"{a:g}+{b:g}" for a, b, _ in p.off_head_spells),
                     "off_head_places": ";".join(w for _, _, w in p.off_head_spells),
                     "still_sleep_h": ";".join(f"{a:g}+{b:g}" for a, b in p.still_sleep),
                     "starts_on_head": p.surgery_min >= p.pre_surgery_h * 60,
                     "noted_in_registry": len(noted), "corrupt_blocks": bad,
                     "days": p.days, "battery_h": p.battery_h})

    for i in range(n):
        pid = ids[i]
        p, c, unlisted = _patient_params(rng, sp, i, hours, fs_hz)
        sim = simulate_patient(p, errors, seed=seed * 1000 + i + 1, device_id=DEMO_DEVICE_ID)
        damage, bad = None, ""
        if i == corrupt_i:
            nb = len(sim.recording.blocks)
            k0 = int(0.4 * nb)
            nz, ng = sp.corrupt_blocks
            t = sim.recording.t_s - sim.recording.t_s[0]
            s0, s1 = k0 * 40, min((k0 + nz + ng) * 40, len(t)) - 1
            ev = pd.DataFrame([{"t0_s": t[s0], "t1_s": t[s1], "kind": "corrupt_blocks",
                                "detail": f"blocks {k0}-{k0 + nz + ng - 1}: {nz} zeroed, "
                                          f"{ng} garbage (checksum)"}])
            sim.truth.events = pd.concat([sim.truth.events, ev], ignore_index=True)
            drng = np.random.default_rng([seed, 99])

            def damage(tmp, k0=k0, nz=nz, ng=ng, drng=drng):
                corrupt_blocks(tmp, k0, nz, ng, drng)

            bad = f"{k0}-{k0 + nz + ng - 1}"
        add(pid, p, c, unlisted, sim, rng, damage, bad)
        del sim
    mrng = np.random.default_rng([seed, 8])  # the multi-day patients' own draws
    for j, (pid, kw) in enumerate(MULTI_DAY_PATIENTS if multi_day else ()):
        end = pd.Timestamp(sp.first_surgery).normalize() + pd.Timedelta(days=n + j) + \
            pd.Timedelta(minutes=round(mrng.uniform(*sp.surgery_clock_h) * 60))
        p = multi_day_params(MULTI_DAY_DAYS, start=end.isoformat(sep=" "), **kw)
        # days: written a chunk at a time (the truth kept, the recording never held)
        cwa, truth, sim = _write_patient(folder / f"{pid}.cwa", p, errors,
                                         seed=seed * 1000 + 900 + j,
                                         device_id=DEMO_DEVICE_ID, owned=DEMO_GROUP)
        add(pid, p, float("nan"), False, sim, mrng, written=(cwa, truth),
            regimen={"supine_days": float(MULTI_DAY_DAYS), **MULTI_DAY_REGIMEN})
        del sim
    fsutil.write_text(folder / "study_truth.csv", pd.DataFrame(rows).to_csv(index=False),
                      owned=DEMO_GROUP)
    fsutil.write_text(registry, "\n".join(lines), owned=STUDY_REGISTRY_GROUP)
    return registry


def make_days_demo(raw_dir: str | os.PathLike, days: float, *,
                   registry: str | os.PathLike | None = None, force: bool = False,
                   fs_hz: float = MULTI_DAY_FS_HZ, supine_days: float | None = None) -> Path:
    """The multi-day demo patient (``eits demo --days N``) and its registry.

    ``demo-<days>d``: :func:`eits.simulate.demo.multi_day_params` on the demo sensor
    (``fs_hz``, 100 Hz; re-taped on day 3 when there is one, the re-taping noted in the
    registry), with the regimen of ``supine_days`` (default ``days``) days of SUPER-DMEK
    positioning (:data:`MULTI_DAY_REGIMEN`) in its entry. ``days`` may hold a part day
    (4.6 days at 200 Hz: the AX6's capacity, 79.4 M samples). The recording is written a
    chunk at a time (:func:`eits.simulate.patient.write_patient`: bounded memory, however
    many days). Files: ``<raw_dir>/days/demo_<days>d.cwa`` with its truth, the demo cube if
    absent, and the registry (default ``raw_dir/../days/patients.toml``; paths relative to
    the folder above its folder), written as :func:`make_study` writes its own: checked
    first, atomically, never over another registry. Returns the registry's path."""
    if isinstance(days, bool) or not isinstance(days, (int, float, np.number)) or not (
            2 <= days <= 10):
        raise ValueError(f"make_days_demo: days = {days!r}: 2 to 10 days (one day is the "
                         "demo patient of make_demo; an AX6 holds about 10 days)")
    check_cwa_rate(fs_hz, "make_days_demo: fs_hz")
    from eits import fsutil
    from eits.config import output_rules

    raw_dir = Path(raw_dir)
    if not str(raw_dir).strip():
        raise ValueError("make_days_demo: raw_dir '': give the raw-data folder, e.g. data/raw")
    registry = Path(registry) if registry else raw_dir.parent / "days" / "patients.toml"
    root = registry.resolve().parent.parent

    def rel(path: Path) -> str:
        return Path(os.path.relpath(path.resolve(), root)).as_posix()

    p = multi_day_params(days, retape_day=3 if days >= 3 else None, fs_hz=fs_hz)
    target = raw_dir / "days" / f"demo_{days:g}d.cwa"
    _registry_target(registry, "make_days_demo", force, output_rules())
    demo_file_ok(target, force=force)
    errors, cube = _demo_sensor(raw_dir, force)
    cwa, truth = write_patient(target, p, errors, seed=DEMO_SEED + 5,
                               device_id=DEMO_DEVICE_ID, owned=DEMO_GROUP)
    pid = f"demo-{days:g}d"
    lines = [f"# The multi-day demo patient (eits.simulate.study.make_days_demo, {days} days): "
             "not patient data.",
             "# Paths are relative to the folder above this file's folder (eits.config).", "",
             *_sensor_lines(rel, cube),
             *_entry_lines(pid, p, cwa, truth, rel, "right", list(p.off_head_spells),
                           {"supine_days": float(supine_days or days), **MULTI_DAY_REGIMEN}),
             f'notes = "Simulated patient, not patient data: {days:g} days at '
             f'{p.fs_hz:g} Hz, re-taped on day 3 (noted)."' if p.off_head_spells else
             f'notes = "Simulated patient, not patient data: {days:g} days at {p.fs_hz:g} Hz."',
             ""]
    fsutil.write_text(registry, "\n".join(lines), owned=STUDY_REGISTRY_GROUP)
    return registry
