"""The demo sensor's recordings (:func:`make_demo`): cube, bench and the demo patient."""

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


def make_demo(raw_dir: str | os.PathLike, *, hours: float = 24.0, bench_hours: int = 7) -> list:
    """Write the demo sensor's cube recording, a bench recording and the demo patient.

    All three share one sensor (the same error parameters, device id
    :data:`DEMO_DEVICE_ID`), as in the project: a sensor is calibrated on the cube,
    tested on the bench and then taped on a patient. Files (with truth beside each):
    ``demo_cube.cwa``, ``demo_bench.cwa``, ``demo.cwa``.
    """
    raw_dir = Path(raw_dir)
    errors = SensorErrors.random(np.random.default_rng(DEMO_SEED))
    out = []
    out += write_simulation(simulate_cube(errors, seed=DEMO_SEED + 1, device_id=DEMO_DEVICE_ID),
                            raw_dir / "demo_cube.cwa")
    out += write_simulation(simulate_bench(errors, hours=bench_hours, seed=DEMO_SEED + 2,
                                           device_id=DEMO_DEVICE_ID), raw_dir / "demo_bench.cwa")
    out += write_simulation(simulate_patient(PatientParams(duration_h=hours), errors,
                                             seed=DEMO_SEED + 3, device_id=DEMO_DEVICE_ID),
                            raw_dir / "demo.cwa")
    return out
