"""The demo sensor's recordings (:func:`make_demo`): cube, two bench recordings and the demo
patient's study day."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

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


def make_demo(raw_dir: str | os.PathLike, *, hours: float = 24.0, bench_hours: int = 7,
              bench2_hours: int = 8, pre_surgery_h: float = 1.5,
              after_removal_h: float = 0.5) -> list:
    """Write the demo sensor's cube recording, two bench recordings and the demo patient.

    All share one sensor (the same error parameters, device id :data:`DEMO_DEVICE_ID`), as
    in the project: a sensor is calibrated on the cube, tested on the bench and then taped
    on a patient; the thesis has two bench recordings of the same sensor, 7 h and 8 h.
    Files (with truth beside each, written atomically): ``demo_cube.cwa``,
    ``demo_bench.cwa`` (``bench_hours``), ``demo_bench2.cwa`` (``bench2_hours``; 0: not
    written), ``demo.cwa`` (:func:`demo_patient_params`: the recording starts
    ``pre_surgery_h`` before the end of surgery, the sensor is removed ``hours`` after it
    and lies on a table for ``after_removal_h``).
    """
    raw_dir = Path(raw_dir)
    errors = SensorErrors.random(np.random.default_rng(DEMO_SEED))
    out = []
    out += write_simulation(simulate_cube(errors, seed=DEMO_SEED + 1, device_id=DEMO_DEVICE_ID),
                            raw_dir / "demo_cube.cwa")
    out += write_simulation(simulate_bench(errors, hours=bench_hours, seed=DEMO_SEED + 2,
                                           device_id=DEMO_DEVICE_ID), raw_dir / "demo_bench.cwa")
    if bench2_hours:
        out += write_simulation(simulate_bench(errors, hours=bench2_hours, seed=DEMO_SEED + 4,
                                               device_id=DEMO_DEVICE_ID, start=DEMO_BENCH2_START),
                                raw_dir / "demo_bench2.cwa")
    params = demo_patient_params(hours, pre_surgery_h, after_removal_h)
    out += write_simulation(simulate_patient(params, errors, seed=DEMO_SEED + 3,
                                             device_id=DEMO_DEVICE_ID), raw_dir / "demo.cwa")
    return out
