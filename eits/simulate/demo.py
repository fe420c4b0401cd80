"""The demo sensor's recordings (:func:`make_demo`): cube, two bench recordings and the demo
patient's study day."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pandas as pd

from eits.simulate.bench import simulate_bench
from eits.simulate.cube import simulate_cube
from eits.simulate.errors import SensorErrors
from eits.simulate.patient import PatientParams, simulate_patient
from eits.simulate.truth import write_simulation

DEMO_DEVICE_ID = 0x5B0001  # 5963777, the demo sensor in data/patients.toml
DEMO_SEED = 2026
#: The demo patient's end of surgery (``surgery_end`` in data/patients.toml).
DEMO_SURGERY_END = "2026-03-02 11:30:00"
#: Start of the second (8 h) bench recording, after the patient's day.
DEMO_BENCH2_START = "2026-03-04 09:00:00"


def demo_patient_params(hours: float = 24.0, pre_surgery_h: float = 1.5,
                        after_removal_h: float = 0.5, **overrides) -> PatientParams:
    """The demo patient's day: ``pre_surgery_h`` on the table and in the operating room
    before the end of surgery (:data:`DEMO_SURGERY_END`), worn for ``hours`` (removed at
    the check-up then), ``after_removal_h`` on the table until read out."""
    return PatientParams(start=DEMO_SURGERY_END, duration_h=hours, pre_surgery_h=pre_surgery_h,
                         removal_h=hours, after_removal_h=after_removal_h, **overrides)


#: The positioning a multi-day patient is prescribed (SUPER-DMEK: Kladny et al., Am J
#: Ophthalmol 2024): supine, up to 10 min of every hour out of position; ``supine_days`` is
#: the patient's days of wear.
MULTI_DAY_REGIMEN = {"upright_allowance_min_per_hour": 10.0, "within_deg": 30.0}
#: Nominal rate of a multi-day recording, Hz (5 days at 100 Hz: 43 M samples).
MULTI_DAY_FS_HZ = 100.0


def multi_day_params(days: int, *, start: str = DEMO_SURGERY_END, fs_hz: float = MULTI_DAY_FS_HZ,
                     battery_h: float | None = None, retape_day: int | None = 3,
                     adherence_decline_per_day: float = 0.25, pre_surgery_h: float = 1.0,
                     after_removal_h: float = 0.3, **overrides) -> PatientParams:
    """A patient positioned for ``days`` days (SUPER-DMEK, :data:`MULTI_DAY_REGIMEN`): every
    day its night, three meals of 8 min and six toilet visits (each within the 10 min an
    hour allows), side turns that grow more frequent and longer over the days, worst
    around midnight (``adherence_decline_per_day``), a re-taping on day ``retape_day``
    (10:00: 15 min on the bedside table, a new mount, a bed calibration; None: none) and,
    with ``battery_h``, a battery that runs out before the check-up. The sensor is removed
    at the check-up ``days`` days after the end of surgery."""
    hours = 24.0 * days
    spells = ()
    if retape_day is not None:
        if not 1 <= retape_day <= days:
            raise ValueError(f"retape_day {retape_day}: must be a day of wear, 1 to {days}")
        s = pd.Timestamp(start)
        clock_h = s.hour + s.minute / 60
        spells = ((round(24.0 * (retape_day - 1) + (10.0 - clock_h) % 24, 4), 0.25, "table"),)
    kw = dict(duration_h=hours, fs_hz=fs_hz, start=start, pre_surgery_h=pre_surgery_h,
              removal_h=hours, after_removal_h=after_removal_h, battery_h=battery_h,
              meal_clock_h=(8.0, 12.5, 18.0), meal_min=8.0, toilet_visits=6,
              side_turns_per_h_day=0.8, side_turns_per_h_night=0.5, side_turn_median_s=180.0,
              adherence_decline_per_day=adherence_decline_per_day, off_head_spells=spells)
    return PatientParams(**{**kw, **overrides})


#: The manifest group of the files ``eits demo`` writes (the only files it rewrites).
DEMO_GROUP = "demo"


def demo_file_ok(path: Path, *, force: bool = False) -> None:
    """Raise unless ``eits demo`` may write ``path`` (and its truth file): a new file, or
    one the toolkit wrote as a demo file (listed in the folder's manifest, unchanged; or,
    written before manifests existed, a .cwa whose header says "EITS simulation", with its
    truth file). Never a foreign file in a raw-data folder, a registered file other than
    a demo file, or another existing file unless ``force``."""
    from eits import fsutil
    from eits.config import output_rules
    from eits.simulate.truth import truth_path_for

    truth = truth_path_for(path)
    legacy = _legacy_demo(path)
    rules = output_rules()
    for f in (path, truth):
        if legacy and (f.exists() and not fsutil.owned_files(f.parent).get(f.name)):
            continue  # a demo file of an earlier version (no manifest yet)
        fsutil.check_output(f, "eits demo", force=force, new_in_raw=True,
                            own_group=DEMO_GROUP, raw_dirs=rules["raw_dirs"],
                            protected=rules["protected"])


#: The demo files ``eits demo`` writes into the raw folder (only these may be demo files
#: of a version that kept no manifest).
DEMO_NAMES = ("demo.cwa", "demo_cube.cwa", "demo_bench.cwa", "demo_bench2.cwa")


def _legacy_demo(path: Path) -> bool:
    """Whether ``path`` is one of :data:`DEMO_NAMES` written by the toolkit before the demo
    files were recorded in a manifest (a simulated .cwa, header annotation "EITS
    simulation"). Any other simulated file (a study's, one a person registered) is not."""
    from eits.io.cwa import _parse_annotation

    if path.name not in DEMO_NAMES:
        return False
    try:
        if path.is_symlink() or not path.is_file():
            return False
        with open(path, "rb") as f:
            head = f.read(512)
        return len(head) == 512 and head[:2] == b"MD" and \
            _parse_annotation(head[64:512]).get("_c") == "EITS simulation"
    except (OSError, ValueError):
        return False


def make_demo(raw_dir: str | os.PathLike, *, hours: float = 24.0, bench_hours: int = 7,
              bench2_hours: int = 8, pre_surgery_h: float = 1.5,
              after_removal_h: float = 0.5, force: bool = False) -> list:
    """Write the demo sensor's cube recording, two bench recordings and the demo patient.

    All share one sensor (the same error parameters, device id :data:`DEMO_DEVICE_ID`), as
    in the project: a sensor is calibrated on the cube, tested on the bench and then taped
    on a patient; the thesis has two bench recordings of the same sensor, 7 h and 8 h.
    Files (with truth beside each, written atomically): ``demo_cube.cwa``,
    ``demo_bench.cwa`` (``bench_hours``), ``demo_bench2.cwa`` (``bench2_hours``; 0: not
    written), ``demo.cwa`` (:func:`demo_patient_params`: the recording starts
    ``pre_surgery_h`` before the end of surgery, the sensor is removed ``hours`` after it
    and lies on a table for ``after_removal_h``). Every argument and every target is
    checked (:func:`demo_file_ok`) before anything is simulated or written; the files are
    recorded in the folder's manifest (group :data:`DEMO_GROUP`), so a later ``eits demo``
    may write them again and nothing else.
    """
    raw_dir = Path(raw_dir)
    if not str(raw_dir).strip():
        raise ValueError("--raw-dir '': give the raw-data folder, e.g. data/raw")
    params = demo_patient_params(hours, pre_surgery_h, after_removal_h)
    params.check()  # before anything is written
    names = ["demo_cube.cwa", "demo_bench.cwa", *(["demo_bench2.cwa"] if bench2_hours else []),
             "demo.cwa"]
    for name in names:
        demo_file_ok(raw_dir / name, force=force)
    errors = SensorErrors.random(np.random.default_rng(DEMO_SEED))
    out = []
    kw = {"owned": DEMO_GROUP}
    out += write_simulation(simulate_cube(errors, seed=DEMO_SEED + 1, device_id=DEMO_DEVICE_ID),
                            raw_dir / "demo_cube.cwa", **kw)
    out += write_simulation(simulate_bench(errors, hours=bench_hours, seed=DEMO_SEED + 2,
                                           device_id=DEMO_DEVICE_ID), raw_dir / "demo_bench.cwa",
                            **kw)
    if bench2_hours:
        out += write_simulation(simulate_bench(errors, hours=bench2_hours, seed=DEMO_SEED + 4,
                                               device_id=DEMO_DEVICE_ID, start=DEMO_BENCH2_START),
                                raw_dir / "demo_bench2.cwa", **kw)
    out += write_simulation(simulate_patient(params, errors, seed=DEMO_SEED + 3,
                                             device_id=DEMO_DEVICE_ID), raw_dir / "demo.cwa",
                            **kw)
    return out
