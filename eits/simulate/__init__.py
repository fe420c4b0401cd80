"""Synthetic AX6 recordings with known ground truth.

Three recordings, each written as a real ``.cwa`` file by :func:`eits.io.write_cwa`
with a compact truth file beside it (``<name>.truth.npz``, :class:`Truth`):

- :func:`simulate_patient` (:mod:`eits.simulate.patient`): the first 24 h after DMEK (bed
  calibration, supine with small movements, turns to the side, sleep, sitting up and
  walking, the 3 h check-up, being moved in the bed), the sensor taped on the forehead
  with a mounting rotation; optionally a real study day (:mod:`eits.simulate.day`): the
  sensor on a table before surgery and taped on in the operating room, off-head spells
  (face up on the pillow, cooling) with re-taping at a new angle, removal at the
  check-up and the table until read out, with the status of every second in the truth
  (:data:`STATUSES`); or several days (:func:`eits.simulate.demo.multi_day_params`: every
  day its night, meals and toilet visits, adherence declining over the days, a re-taping,
  a battery that runs out before the check-up), whose true compliance with a regimen hour
  by hour and day by day is in :mod:`eits.simulate.compliance`;
- :func:`simulate_cube` (:mod:`eits.simulate.cube`): the thesis's cube calibration
  (section 3.1): 360 deg about z and back, 90 deg about y and back, 90 deg about x and
  back, turned by hand, with still pauses; optionally followed by the cube resting on
  each of its six faces;
- :func:`simulate_bench` (:mod:`eits.simulate.bench`): the thesis's bench test (section
  3.2): 5 min still in the known starting position every hour, handled in between.

:func:`make_demo` writes the demo sensor's recordings (cube, 7 h and 8 h bench, the demo
patient's day); :func:`make_study` a simulated study of N patients with outcomes and its
registry (and, asked, two 5-day patients); :func:`eits.simulate.study.make_days_demo` the
multi-day demo patient with its registry.

Sensor model (per axis, :class:`SensorErrors`, :mod:`eits.simulate.errors`)::

    gyr_meas = diag(gyr_scale) @ M @ w_true + b0 + k_T (T - T_ref) + b_rw(t) + n_g
    acc_meas = diag(acc_scale) @ f_true + acc_offset + n_a

with ``M`` the axis misalignment (identity plus small off-diagonal terms), ``b_rw`` a
random walk, white noises ``n``, and the result quantised to AX6 counts (±8 g,
±1000 deg/s) with clipping at full scale when the file is written. The true sample
rate is a little off nominal and drifts slowly. Conventions follow docs/conventions.md:
quaternions scalar-first, head (or sensor) to reference; reference z up.

Everything is deterministic for a seed and vectorised (processed in chunks of
samples, :mod:`eits.simulate.scene`, moving samples in compiled kernels); the Python
loops run over schedule events, never over samples. Truth and files:
:mod:`eits.simulate.truth`; the command line: :mod:`eits.cli_simulate`.
"""

from eits.simulate.bench import simulate_bench
from eits.simulate.cube import CUBE_ROTATIONS, simulate_cube
from eits.simulate.demo import DEMO_DEVICE_ID, DEMO_SEED, make_demo
from eits.simulate.errors import DEG, SensorErrors, TemperatureModel
from eits.simulate.patient import PatientParams, simulate_patient
from eits.simulate.scene import Trajectory
from eits.simulate.study import StudyParams, make_study
from eits.simulate.truth import (
    POSTURES,
    STATUSES,
    Simulation,
    Truth,
    truth_path_for,
    write_simulation,
)

__all__ = [
    "CUBE_ROTATIONS", "DEG", "DEMO_DEVICE_ID", "DEMO_SEED", "POSTURES", "STATUSES", "PatientParams",
    "SensorErrors", "Simulation", "StudyParams", "TemperatureModel", "Trajectory", "Truth",
    "make_demo", "make_study",
    "simulate_bench", "simulate_cube", "simulate_patient", "truth_path_for", "write_simulation",
]
