"""Ground truth of a simulated recording, and writing a simulation to disk.

A simulation is written as a real ``.cwa`` file (:func:`eits.io.write_cwa`) with a compact
truth file beside it (``<name>.truth.npz``, :func:`truth_path_for`).
"""

from __future__ import annotations

import io
import json
import os
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from eits.io import Recording, write_cwa
from eits.simulate.errors import SensorErrors

POSTURES = ("supine", "left", "right", "prone", "upright")  # label codes 0..4


@dataclass
class Truth:
    """Ground truth of a simulated recording.

    Attributes
    ----------
    t_s : times of the truth grid (``truth_fs_hz``), s since the epoch (device clock).
    q_head : head (or sensor, for cube/bench) to reference quaternion on that grid, float32.
    q_mount : sensor-to-head rotation (rotates sensor coordinates into head coordinates).
    bias_t_s, bias_dps : true gyroscope bias (sensor frame) on a 1 s grid.
    temp_c : true sensor temperature on the 1 s grid.
    still : DataFrame of truly motionless intervals (``start``, ``stop`` sample index,
        ``t_start_s``, ``t_end_s``).
    posture : scheduled posture label on the 1 s grid (codes into :data:`POSTURES`).
    events : the schedule (DataFrame: t0_s, t1_s, kind, detail).
    errors : the sensor errors used; params : the simulation parameters.
    """

    t_s: np.ndarray
    q_head: np.ndarray
    q_mount: np.ndarray
    bias_t_s: np.ndarray
    bias_dps: np.ndarray
    temp_c: np.ndarray
    still: pd.DataFrame
    posture: np.ndarray
    events: pd.DataFrame
    errors: SensorErrors
    params: dict = field(default_factory=dict)
    kind: str = "patient"

    def save(self, path: str | os.PathLike) -> None:
        """Write the truth as a compressed ``.npz`` (numbers) with JSON metadata."""
        np.savez_compressed(
            path, t_s=self.t_s, q_head=self.q_head.astype(np.float32), q_mount=self.q_mount,
            bias_t_s=self.bias_t_s, bias_dps=self.bias_dps.astype(np.float32),
            temp_c=self.temp_c.astype(np.float32), posture=self.posture,
            still=self.still[["start", "stop", "t_start_s", "t_end_s"]].to_numpy(np.float64),
            events=np.array(self.events.to_json(orient="records")),
            errors=np.array(json.dumps(asdict(self.errors))),
            params=np.array(json.dumps(self.params)), kind=np.array(self.kind),
        )

    @classmethod
    def load(cls, path: str | os.PathLike) -> Truth:
        """Read a truth file written by :meth:`save`."""
        with np.load(path, allow_pickle=False) as z:
            still = pd.DataFrame(z["still"], columns=["start", "stop", "t_start_s", "t_end_s"])
            still[["start", "stop"]] = still[["start", "stop"]].astype(np.int64)
            err = json.loads(str(z["errors"]))
            return cls(
                t_s=z["t_s"], q_head=z["q_head"], q_mount=z["q_mount"], bias_t_s=z["bias_t_s"],
                bias_dps=z["bias_dps"], temp_c=z["temp_c"], still=still, posture=z["posture"],
                events=pd.read_json(io.StringIO(str(z["events"])),
                                    orient="records"),
                errors=SensorErrors(**{k: tuple(v) if isinstance(v, list) else v
                                       for k, v in err.items()}),
                params=json.loads(str(z["params"])), kind=str(z["kind"]),
            )

    def bias_at(self, t_s: np.ndarray) -> np.ndarray:
        """True gyroscope bias (deg/s, sensor frame) at the given times."""
        return np.stack([np.interp(t_s, self.bias_t_s, self.bias_dps[:, i]) for i in range(3)],
                        axis=1)


@dataclass
class Simulation:
    """A simulated recording (float samples before quantisation) and its truth."""

    recording: Recording
    truth: Truth
    gyr_true_dps: np.ndarray | None = None  # noise- and error-free sensor rate, if kept
    acc_true_g: np.ndarray | None = None
    q_sensor: np.ndarray | None = None  # full-rate sensor-to-reference quaternions, if kept

def write_simulation(sim: Simulation, path: str | os.PathLike) -> tuple[Path, Path]:
    """Write ``path`` (.cwa) and ``<path stem>.truth.npz`` beside it."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    write_cwa(sim.recording, path)
    truth_path = truth_path_for(path)
    sim.truth.save(truth_path)
    return path, truth_path


def truth_path_for(cwa_path: str | os.PathLike) -> Path:
    """Where the truth of a simulated .cwa file lives."""
    p = Path(cwa_path)
    return p.with_name(p.stem + ".truth.npz")
