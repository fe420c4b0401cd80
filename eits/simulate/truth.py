"""Ground truth of a simulated recording, and writing a simulation to disk.

A simulation is written as a real ``.cwa`` file (:func:`eits.io.write_cwa`) with a compact
truth file beside it (``<name>.truth.npz``, :func:`truth_path_for`).
"""

from __future__ import annotations

import io
import json
import os
import threading
import zipfile
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from eits.io import Recording, write_cwa
from eits.simulate.errors import SensorErrors

#: Posture label codes 0..5 of :attr:`Truth.posture` ("off head": no head posture, the sensor
#: lies on a table or a pillow).
POSTURES = ("supine", "left", "right", "prone", "upright", "off head")
#: Status codes 0..3 of :attr:`Truth.status`, the state of the sensor each second.
STATUSES = ("before surgery", "worn", "off head", "after removal")
#: Sample rates a .cwa file can hold (3200 / 2^k Hz, CWA_FORMAT): 3200 down to 6.25 Hz.
CWA_RATES_HZ = tuple(3200.0 / 2**k for k in range(10))


def check_cwa_rate(fs_hz: float, name: str) -> None:
    """Raise ValueError naming ``name`` unless ``fs_hz`` can be written to a .cwa file."""
    if fs_hz not in CWA_RATES_HZ:
        raise ValueError(f"{name} {fs_hz:g}: not a .cwa sample rate; use one of "
                         f"{', '.join(f'{r:g}' for r in reversed(CWA_RATES_HZ))} Hz")


class NpzRows:
    """Rows of one array of a ``.npz`` file read from the file when asked (``x[a:b]``),
    never the whole array held: an orientation of days on a 10 Hz grid is 125 MB a
    truth, and the model comparison reads it a slice at a time, in order.

    A compressed member is inflated from the start of the slice's stream position
    (forward reads continue, a read before the last one starts over), so reads in order
    cost one pass. ``np.asarray(x)`` reads every row. Thread-safe (one lock)."""

    def __init__(self, path: str | os.PathLike, name: str):
        self.path, self.name = os.fspath(path), name
        self._lock = threading.Lock()
        self._zip = zipfile.ZipFile(self.path)
        self._f = self._zip.open(f"{name}.npy")
        fmt = np.lib.format
        version = fmt.read_magic(self._f)
        header = fmt.read_array_header_1_0 if version == (1, 0) else \
            fmt.read_array_header_2_0
        shape, fortran, dtype = header(self._f)
        if fortran or not shape:
            raise ValueError(f"{self.path}: {name} is not a C-ordered array of rows")
        self.shape, self.dtype = tuple(shape), np.dtype(dtype)
        self._data_at = self._f.tell()
        self._row_bytes = int(np.prod(self.shape[1:], dtype=np.int64)) * self.dtype.itemsize
        self._last: tuple[int, bytes] = (0, b"")

    def __len__(self) -> int:
        return self.shape[0]

    @property
    def ndim(self) -> int:
        return len(self.shape)

    def __getitem__(self, k):
        if not isinstance(k, slice) or k.step not in (None, 1):
            raise TypeError(f"{self.name}: only rows a:b can be read, not {k!r}")
        a, b, _ = k.indices(len(self))
        b = max(a, b)
        rb = self._row_bytes
        with self._lock:
            lo, last = self._last  # the rows read last (a slice read next may overlap)
            if lo <= a < lo + len(last) // rb:  # its overlap from them, the rest after
                head = last[(a - lo) * rb:(b - lo) * rb]
                start = lo + len(last) // rb
            else:
                head, start = b"", a
            tail = b""
            if b > start:
                self._f.seek(self._data_at + start * rb)
                tail = self._f.read((b - start) * rb)
            raw = head + tail if head else tail
            self._last = (a, raw)
        if len(raw) != (b - a) * rb:
            raise ValueError(f"{self.path}: {self.name} ends before row {b}")
        return np.frombuffer(raw, self.dtype).reshape((b - a,) + self.shape[1:])

    def __array__(self, dtype=None, copy=None):
        x = self[:]
        return x if dtype is None else x.astype(dtype)

    def close(self) -> None:
        self._f.close()
        self._zip.close()


@dataclass
class Truth:
    """Ground truth of a simulated recording.

    Attributes
    ----------
    t_s : times of the truth grid (``truth_fs_hz``), s since the epoch (device clock).
    q_head : head (or sensor, for cube/bench) to reference quaternion on that grid, float32;
        NaN while the sensor is off the head (on the table before surgery or after removal,
        off-head spells): there is no head orientation then.
    q_mount : the first mount: sensor-to-head rotation (rotates sensor coordinates into head
        coordinates), ``mounts[0]``.
    bias_t_s, bias_dps : true gyroscope bias (sensor frame) on a 1 s grid.
    temp_c : true sensor temperature on the 1 s grid.
    still : DataFrame of still intervals (``start``, ``stop`` sample index,
        ``t_start_s``, ``t_end_s``): no movement but, on a living head, breathing and the
        pulse (:mod:`eits.simulate.physio`).
    posture : scheduled posture label on the 1 s grid (codes into :data:`POSTURES`).
    events : the schedule (DataFrame: t0_s, t1_s in s from the start of the recording,
        kind, detail).
    errors : the sensor errors used; params : the simulation parameters.
    status : state of the sensor on the 1 s grid, codes into :data:`STATUSES`: "before
        surgery" (recording start to the end of surgery: on a table, then taped on in the
        operating room), "worn", "off head" (a spell on the pillow), "after removal" (on a
        table after the check-up). Cube and bench recordings: "worn" throughout.
    mount_index : mount in force on the 1 s grid, an index into ``mounts``; -1 while the
        sensor is off the head.
    mounts : (m, 4) every mount (taping) in order: sensor-to-head quaternions.
    t0_epoch_s : start of the recording, s since the epoch (device clock); the 1 s grid
        starts there.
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
    status: np.ndarray | None = None
    mount_index: np.ndarray | None = None
    mounts: np.ndarray | None = None
    t0_epoch_s: float | None = None

    def __post_init__(self):
        n = len(self.bias_t_s)
        if self.status is None:
            self.status = np.full(n, STATUSES.index("worn"), dtype=np.int8)
        if self.mount_index is None:
            self.mount_index = np.zeros(n, dtype=np.int8)
        if self.mounts is None:
            self.mounts = np.asarray(self.q_mount, dtype=np.float64)[None]
        if self.t0_epoch_s is None:
            self.t0_epoch_s = float(self.bias_t_s[0]) if n else 0.0

    def save(self, path: str | os.PathLike) -> None:
        """Write the truth as a compressed ``.npz`` (numbers) with JSON metadata.

        ``path`` is a path (written as given, no ``.npz`` appended) or a binary file."""
        arrays = dict(
            t_s=self.t_s, q_head=self.q_head.astype(np.float32), q_mount=self.q_mount,
            bias_t_s=self.bias_t_s, bias_dps=self.bias_dps.astype(np.float32),
            temp_c=self.temp_c.astype(np.float32), posture=self.posture,
            still=self.still[["start", "stop", "t_start_s", "t_end_s"]].to_numpy(np.float64),
            events=np.array(self.events.to_json(orient="records")),
            errors=np.array(json.dumps(asdict(self.errors))),
            params=np.array(json.dumps(self.params)), kind=np.array(self.kind),
            status=np.asarray(self.status, np.int8),
            mount_index=np.asarray(self.mount_index, np.int8),
            mounts=np.asarray(self.mounts, np.float64), t0_epoch_s=np.float64(self.t0_epoch_s),
        )
        if isinstance(path, (str, os.PathLike)):
            with open(path, "wb") as f:
                np.savez_compressed(f, **arrays)
        else:
            np.savez_compressed(path, **arrays)

    @classmethod
    def load(cls, path: str | os.PathLike, rows_on_disk: bool = False) -> Truth:
        """Read a truth file written by :meth:`save` (files written before the day states
        existed load with status "worn" and one mount throughout). ``rows_on_disk``:
        ``q_head`` an :class:`NpzRows` (its rows read from the file when asked), for
        a reader of slices in order (the model comparison of days of wear)."""
        with np.load(path, allow_pickle=False) as z:
            still = pd.DataFrame(z["still"], columns=["start", "stop", "t_start_s", "t_end_s"])
            still[["start", "stop"]] = still[["start", "stop"]].astype(np.int64)
            err = json.loads(str(z["errors"]))
            extra = {k: z[k] for k in ("status", "mount_index", "mounts") if k in z.files}
            if "t0_epoch_s" in z.files:
                extra["t0_epoch_s"] = float(z["t0_epoch_s"])
            return cls(
                t_s=z["t_s"], q_head=NpzRows(path, "q_head") if rows_on_disk else z["q_head"],
                q_mount=z["q_mount"], bias_t_s=z["bias_t_s"],
                bias_dps=z["bias_dps"], temp_c=z["temp_c"], still=still, posture=z["posture"],
                events=pd.read_json(io.StringIO(str(z["events"])),
                                    orient="records"),
                errors=SensorErrors(**{k: tuple(v) if isinstance(v, list) else v
                                       for k, v in err.items()}),
                params=json.loads(str(z["params"])), kind=str(z["kind"]), **extra,
            )

    def bias_at(self, t_s: np.ndarray) -> np.ndarray:
        """True gyroscope bias (deg/s, sensor frame) at the given times."""
        return np.stack([np.interp(t_s, self.bias_t_s, self.bias_dps[:, i]) for i in range(3)],
                        axis=1)

    def _second(self, t_s) -> np.ndarray:
        k = np.floor(np.asarray(t_s, dtype=np.float64) - self.bias_t_s[0]).astype(np.int64)
        return np.clip(k, 0, len(self.bias_t_s) - 1)

    def status_at(self, t_s) -> np.ndarray:
        """Status labels (strings of :data:`STATUSES`) at the given times."""
        return np.asarray(STATUSES, dtype=object)[self.status[self._second(t_s)]]

    def mount_at(self, t_s) -> np.ndarray:
        """Mount in force (sensor-to-head quaternion) at the given times; NaN off the head."""
        k = self.mount_index[self._second(t_s)].astype(np.int64)
        q = np.asarray(self.mounts, np.float64)[np.clip(k, 0, None)].copy()
        q[k < 0] = np.nan
        return q

    def states(self) -> pd.DataFrame:
        """The day's states as runs of the 1 s grid: ``status``, ``mount`` (index into
        ``mounts``, -1 off the head), ``t_start_s``, ``t_end_s`` (s since the epoch),
        ``duration_s``."""
        code = self.status.astype(np.int64) * 1000 + self.mount_index.astype(np.int64) + 1
        cut = np.concatenate([[0], np.flatnonzero(np.diff(code)) + 1, [code.size]])
        t = np.asarray(self.bias_t_s, np.float64)
        t_end = np.append(t[1:], t[-1] + 1.0)
        return pd.DataFrame({
            "status": [STATUSES[self.status[i]] for i in cut[:-1]],
            "mount": self.mount_index[cut[:-1]].astype(int),
            "t_start_s": t[cut[:-1]], "t_end_s": t_end[cut[1:] - 1],
            "duration_s": t_end[cut[1:] - 1] - t[cut[:-1]],
        })

    def worn_only(self) -> Truth:
        """This truth restricted to the seconds the sensor is "worn" (after the end of
        surgery, before removal, not in an off-head spell): the orientation grid and the
        still intervals keep only worn times; the 1 s grids are unchanged. Use it to score
        orientation (e.g. :func:`eits.evaluation.errors_against_truth`, whose heading
        alignment then starts at the bed calibration)."""
        worn = self.status_at(self.t_s) == "worn"
        still = self.still[self.status_at(self.still.t_start_s.to_numpy()) == "worn"]
        return Truth(
            t_s=self.t_s[worn], q_head=self.q_head[worn], q_mount=self.q_mount,
            bias_t_s=self.bias_t_s, bias_dps=self.bias_dps, temp_c=self.temp_c,
            still=still.reset_index(drop=True), posture=self.posture, events=self.events,
            errors=self.errors, params=self.params, kind=self.kind, status=self.status,
            mount_index=self.mount_index, mounts=self.mounts, t0_epoch_s=self.t0_epoch_s,
        )


@dataclass
class Simulation:
    """A simulated recording (float samples before quantisation) and its truth."""

    recording: Recording
    truth: Truth
    gyr_true_dps: np.ndarray | None = None  # noise- and error-free sensor rate, if kept
    acc_true_g: np.ndarray | None = None
    q_sensor: np.ndarray | None = None  # full-rate sensor-to-reference quaternions, if kept


def write_simulation(sim: Simulation, path: str | os.PathLike, *,
                     damage: Callable[[Path], None] | None = None,
                     owned: str | None = None) -> tuple[Path, Path]:
    """Write ``path`` (.cwa) and ``<path stem>.truth.npz`` beside it, atomically: each goes
    to a temporary name in the same folder first and is then renamed over the target, so an
    interruption leaves either the old files or complete new ones, never a partial file.

    The caller checks first that both may be written (:func:`eits.fsutil.check_output`:
    ``eits simulate`` and ``eits demo`` never replace raw data, a registered recording or
    an existing file without ``--force``). ``owned``: the manifest group both files are
    recorded in (``"demo"``: the demo files, which ``eits demo`` may write again).
    ``damage``, if given, is called with the temporary .cwa path before the rename (a
    simulated corrupt stretch, see :func:`eits.simulate.study.corrupt_blocks`)."""
    from eits import fsutil

    path = Path(path)
    truth_path = truth_path_for(path)
    with fsutil.atomic_path(truth_path, suffix=".tmp", owned=owned) as tmp_truth:
        sim.truth.save(tmp_truth)
    with fsutil.atomic_path(path, suffix=".cwa.tmp", owned=owned) as tmp_cwa:
        write_cwa(sim.recording, tmp_cwa)
        if damage is not None:
            damage(tmp_cwa)
    return path, truth_path


def truth_path_for(cwa_path: str | os.PathLike) -> Path:
    """Where the truth of a simulated .cwa file lives."""
    p = Path(cwa_path)
    return p.with_name(p.stem + ".truth.npz")
