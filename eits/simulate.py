"""Synthetic AX6 recordings with known ground truth.

Three recordings, each written as a real ``.cwa`` file by :func:`eits.io.write_cwa`
with a compact truth file beside it (``<name>.truth.npz``):

- :func:`simulate_patient`: the first 24 h after DMEK (bed calibration, supine with
  small movements, turns to the side, sleep, sitting up and walking, the 3 h check-up,
  being moved in the bed), the sensor taped on the forehead with a mounting rotation;
- :func:`simulate_cube`: the thesis's cube calibration (section 3.1): 360 deg about z
  and back, 90 deg about y and back, 90 deg about x and back, turned by hand, with
  still pauses; optionally followed by the cube resting on each of its six faces;
- :func:`simulate_bench`: the thesis's bench test (section 3.2): 5 min still in the
  known starting position every hour, handled in between.

Sensor model (per axis, :class:`SensorErrors`)::

    gyr_meas = diag(gyr_scale) @ M @ w_true + b0 + k_T (T - T_ref) + b_rw(t) + n_g
    acc_meas = diag(acc_scale) @ f_true + acc_offset + n_a

with ``M`` the axis misalignment (identity plus small off-diagonal terms), ``b_rw`` a
random walk, white noises ``n``, and the result quantised to AX6 counts (±8 g,
±1000 deg/s) with clipping at full scale when the file is written. The true sample
rate is a little off nominal and drifts slowly. Conventions follow ALGORITHMS.md:
quaternions scalar-first, head (or sensor) to reference; reference z up.

Everything is deterministic for a seed and vectorised (processed in chunks of
samples); the Python loops run over schedule events, never over samples.
"""

from __future__ import annotations

import json
import os
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path

import numpy as np
import pandas as pd
from scipy.signal import lfilter

from eits.io import DeviceInfo, Recording, write_cwa
from eits.orientation.quaternion import from_rotvec, qconj, qmul, rotate, rotvec

DEG = np.pi / 180.0
POSTURES = ("supine", "left", "right", "prone", "upright")  # label codes 0..4
_CHUNK = 1 << 20


# =========================================================================== parameters
def _check_keys(cls, kwargs: dict) -> None:
    names = {f.name for f in fields(cls)}
    unknown = set(kwargs) - names
    if unknown:
        raise KeyError(f"{cls.__name__}: unknown parameter(s) {sorted(unknown)}; known: "
                       f"{sorted(names)}")


@dataclass
class SensorErrors:
    """Sensor error parameters, per axis (x, y, z), close to a consumer MEMS IMU like the AX6.

    Attributes
    ----------
    gyr_bias_dps : constant gyroscope bias at ``temp_ref_c``, deg/s (up to ±0.5).
    gyr_temp_coeff_dps_per_c : bias change per deg C, deg/s/°C (0.01-0.05 in magnitude).
    temp_ref_c : temperature at which the bias equals ``gyr_bias_dps``, °C.
    gyr_bias_rw_dps_per_sqrt_s : bias random walk, deg/s/sqrt(s).
    gyr_noise_dps_per_sqrt_hz : white noise density, deg/s/sqrt(Hz) (0.007, BMI160 class).
    gyr_scale : gain, measured = gain * true (thesis eq. 1), dimensionless (±3 %).
    gyr_misalignment_rad : off-diagonal terms of M as (xy, xz, yx, yz, zx, zy), rad (~1 deg).
    acc_offset_g : accelerometer offset, g (±50 mg).
    acc_scale : accelerometer gain, dimensionless (±2 %).
    acc_noise_g : accelerometer white noise, g rms per sample.
    fs_rel_error : relative error of the true sample rate from nominal (real files: -1 to -2.5 %).
    fs_drift_rel : amplitude of the slow relative rate variation.
    fs_drift_period_s : period of that variation, s.
    """

    gyr_bias_dps: tuple = (0.30, -0.20, 0.15)
    gyr_temp_coeff_dps_per_c: tuple = (0.020, -0.030, 0.015)
    temp_ref_c: float = 25.0
    gyr_bias_rw_dps_per_sqrt_s: float = 2e-4
    gyr_noise_dps_per_sqrt_hz: float = 0.007
    gyr_scale: tuple = (1.020, 0.985, 1.010)
    gyr_misalignment_rad: tuple = (0.010, -0.015, 0.012, 0.008, -0.011, 0.014)
    acc_offset_g: tuple = (0.020, -0.030, 0.015)
    acc_scale: tuple = (1.010, 0.990, 1.005)
    acc_noise_g: float = 0.0025
    fs_rel_error: float = -0.014
    fs_drift_rel: float = 1e-3
    fs_drift_period_s: float = 7200.0

    @classmethod
    def random(cls, rng: np.random.Generator, **overrides) -> SensorErrors:
        """Errors drawn within the ranges above (uniform), with optional fixed overrides."""
        _check_keys(cls, overrides)
        u = rng.uniform
        e = cls(
            gyr_bias_dps=tuple(u(-0.5, 0.5, 3)),
            gyr_temp_coeff_dps_per_c=tuple(u(0.01, 0.05, 3) * rng.choice([-1, 1], 3)),
            gyr_scale=tuple(1 + u(-0.03, 0.03, 3)),
            gyr_misalignment_rad=tuple(rng.normal(0, 1.0 * DEG, 6)),
            acc_offset_g=tuple(u(-0.05, 0.05, 3)),
            acc_scale=tuple(1 + u(-0.02, 0.02, 3)),
            fs_rel_error=float(u(-0.025, -0.01)),
        )
        for k, v in overrides.items():
            setattr(e, k, v)
        return e

    def gyr_matrix(self) -> np.ndarray:
        """``diag(gyr_scale) @ M``: maps the true rate to the measured rate (before bias)."""
        xy, xz, yx, yz, zx, zy = self.gyr_misalignment_rad
        m = np.array([[1.0, xy, xz], [yx, 1.0, yz], [zx, zy, 1.0]])
        return np.diag(self.gyr_scale) @ m


@dataclass
class TemperatureModel:
    """Sensor temperature: first-order approach to a target that depends on the situation.

    Attributes
    ----------
    room_c : temperature before the sensor is taped on, °C.
    skin_c : steady temperature on the forehead, °C.
    tau_s : time constant of the approach, s (tens of minutes for the first warm-up).
    night_delta_c : change under a blanket at night, °C.
    upright_delta_c : change while sitting up or walking (forehead in the open air), °C.
    """

    room_c: float = 22.0
    skin_c: float = 33.5
    tau_s: float = 900.0
    night_delta_c: float = 1.0
    upright_delta_c: float = -1.5


@dataclass
class PatientParams:
    """Timing of a simulated post-DMEK day. Times in hours from the end of surgery.

    Attributes
    ----------
    duration_h : recording length, h.
    fs_hz : nominal sample rate, Hz.
    start : local clock time at the end of surgery (ISO).
    mount_max_deg : the sensor's mounting rotation from the head frame, drawn up to this, deg.
    calib_still_s : supine still window of the bed calibration, s (>= 30).
    nod_amplitude_deg, nod_cycles, nod_period_s : the slow nod about the ears after it.
    checkup_h, checkup_min : the check-up (sitting up, short walk), h and min.
    night_start_h, night_end_h : clock hours of the night (sleep, blanket).
    side_turns_per_h_day, side_turns_per_h_night : rate of head turns to a side.
    side_turn_deg : (min, max) turn angle, deg.
    side_turn_median_s : median duration of a turn (log-normal, seconds to hours).
    prone_prob : chance that a night-time turn is to prone instead.
    toilet_visits : walks to the toilet (5 min, after the check-up, awake hours).
    meal_clock_h : clock hours of meals taken sitting up (20 min each).
    bed_moves : times the bed is wheeled and turned (heading change only).
    fidget_per_h_day, fidget_per_h_night : bouts of small head movements per hour.
    """

    duration_h: float = 24.0
    fs_hz: float = 200.0
    start: str = "2026-03-02 11:30:00"
    mount_max_deg: float = 20.0
    calib_still_s: float = 45.0
    nod_amplitude_deg: float = 20.0
    nod_cycles: int = 2
    nod_period_s: float = 5.0
    checkup_h: float = 3.0
    checkup_min: float = 15.0
    night_start_h: float = 23.0
    night_end_h: float = 7.0
    side_turns_per_h_day: float = 1.2
    side_turns_per_h_night: float = 0.6
    side_turn_deg: tuple = (30.0, 90.0)
    side_turn_median_s: float = 240.0
    prone_prob: float = 0.05
    toilet_visits: int = 4
    meal_clock_h: tuple = (18.0, 8.0)
    bed_moves: int = 2
    fidget_per_h_day: float = 20.0
    fidget_per_h_night: float = 3.0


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
                events=pd.read_json(__import__("io").StringIO(str(z["events"])),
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


# =========================================================================== trajectory
class Trajectory:
    """Piecewise rotation: on [t0, t1) ``q(t) = q0 * exp(delta * s(u))``, u = (t - t0)/(t1 - t0).

    ``delta`` is a body-frame rotation vector (rad), so a turn larger than 180 deg (the
    cube's 360) is one segment; ``s`` is the minimum-jerk profile plus a hand wobble.
    Segments are appended in time order and cover the whole recording.
    """

    def __init__(self, q_start=(1.0, 0.0, 0.0, 0.0)):
        self.t0: list[float] = []
        self.t1: list[float] = []
        self.q0: list[np.ndarray] = []
        self.delta: list[np.ndarray] = []
        self.wobble: list[float] = []
        self.q = np.asarray(q_start, dtype=float)
        self.t = 0.0

    def hold(self, duration_s: float) -> None:
        self.move(np.zeros(3), duration_s)

    def move(self, delta_body_rad, duration_s: float, wobble: float = 0.0) -> None:
        """Rotate by a body-frame rotation vector over ``duration_s``."""
        d = np.asarray(delta_body_rad, dtype=float)
        self.t0.append(self.t)
        self.t1.append(self.t + duration_s)
        self.q0.append(self.q.copy())
        self.delta.append(d)
        self.wobble.append(wobble)
        self.q = qmul(self.q, from_rotvec(d))
        self.t += duration_s

    def move_to(self, q_target, duration_s: float) -> None:
        """Rotate along the shortest path to ``q_target``."""
        self.move(rotvec(qmul(qconj(self.q), np.asarray(q_target, float))), duration_s)

    def arrays(self):
        return (np.array(self.t0), np.array(self.t1), np.array(self.q0), np.array(self.delta),
                np.array(self.wobble))

    @staticmethod
    def evaluate(arrays, t_rel: np.ndarray) -> np.ndarray:
        t0, t1, q0, delta, wob = arrays
        k = np.clip(np.searchsorted(t0, t_rel, side="right") - 1, 0, t0.size - 1)
        u = np.clip((t_rel - t0[k]) / (t1[k] - t0[k]), 0.0, 1.0)
        s = u**3 * (10 - 15 * u + 6 * u**2)  # minimum jerk
        s = s + wob[k] * np.sin(np.pi * u) ** 2 * np.sin(3 * np.pi * u)  # uneven hand rate
        return qmul(q0[k], from_rotvec(delta[k] * s[:, None]))


def _rot(axis: str, deg: float) -> np.ndarray:
    v = np.zeros(3)
    v["xyz".index(axis)] = deg * DEG
    return from_rotvec(v)


def _catmull_rom(knots: np.ndarray, spacing_s: float, t_rel: np.ndarray) -> np.ndarray:
    """Smooth (C1) interpolation of knot values (n, d) spaced ``spacing_s`` apart."""
    x = t_rel / spacing_s
    i = np.clip(np.floor(x).astype(np.int64), 1, knots.shape[0] - 3)
    u = (x - i)[:, None]
    p0, p1, p2, p3 = knots[i - 1], knots[i], knots[i + 1], knots[i + 2]
    return 0.5 * (2 * p1 + (-p0 + p2) * u + (2 * p0 - 5 * p1 + 4 * p2 - p3) * u**2
                  + (-p0 + 3 * p1 - 3 * p2 + p3) * u**3)


def _merge(bouts: list[tuple[float, float]]) -> list[tuple[float, float]]:
    """Union of intervals, as sorted non-overlapping (start, end) pairs."""
    out: list[list[float]] = []
    for a, b in sorted(bouts):
        if out and a <= out[-1][1] + 2.0:
            out[-1][1] = max(out[-1][1], b)
        else:
            out.append([a, b])
    return [(a, b) for a, b in out]


def _envelope(bouts: list[tuple[float, float]], ramp_s: float, t_rel: np.ndarray) -> np.ndarray:
    """0/1 envelope of bouts with smooth ramps."""
    if not bouts:
        return np.zeros_like(t_rel)
    xp, fp = [], []
    for a, b in sorted(bouts):
        r = min(ramp_s, 0.5 * (b - a))
        if xp and a <= xp[-1]:
            continue
        xp += [a, a + r, b - r, b]
        fp += [0.0, 1.0, 1.0, 0.0]
    e = np.interp(t_rel, xp, fp)
    return e * e * (3 - 2 * e)


# =========================================================================== the engine
@dataclass
class _Scene:
    """Everything that defines a simulated recording, before sampling."""

    traj: tuple
    duration_s: float
    fs_hz: float
    t0_epoch: float
    q_mount: np.ndarray
    micro_knots: np.ndarray  # (n, 3) standard normal knots
    micro_spacing_s: float
    micro_amp_rad: tuple  # (times, amplitudes) piecewise constant
    fidget_bouts: list
    nod: tuple | None  # (t_start, amplitude_rad, period_s, cycles)
    walk_bouts: list
    temp_target: tuple  # (times, targets) piecewise constant
    temp_model: TemperatureModel
    posture_times: tuple  # (times, codes) piecewise constant
    events: pd.DataFrame
    kind: str
    device_id: int
    params: dict


def _step_lookup(times, values, t):
    k = np.clip(np.searchsorted(times, t, side="right") - 1, 0, len(times) - 1)
    return np.asarray(values)[k]


def _sample_times(n: int, fs: float, err: SensorErrors, t0: float) -> np.ndarray:
    k = np.arange(n, dtype=np.float64)
    fe = fs * (1 + err.fs_rel_error)
    a = err.fs_drift_rel * err.fs_drift_period_s / (2 * np.pi)
    return t0 + k / fe + a * (1 - np.cos(2 * np.pi * k / (fe * err.fs_drift_period_s)))


def _render(scene: _Scene, err: SensorErrors, rng: np.random.Generator, keep_full: bool,
            truth_fs_hz: float) -> Simulation:
    fs = scene.fs_hz
    n = int(round(scene.duration_s * fs * (1 + err.fs_rel_error)))
    t_abs = _sample_times(n, fs, err, scene.t0_epoch)
    t_rel_all = t_abs - scene.t0_epoch

    # temperature and bias on a 1 s grid
    grid = np.arange(0.0, t_rel_all[-1] + 2.0, 1.0)
    target = _step_lookup(*scene.temp_target, grid)
    a = np.exp(-1.0 / scene.temp_model.tau_s)
    temp = lfilter([1 - a], [1, -a], target, zi=[a * scene.temp_model.room_c])[0]
    rw = np.cumsum(rng.normal(0, err.gyr_bias_rw_dps_per_sqrt_s, (grid.size, 3)), axis=0)
    bias = (np.asarray(err.gyr_bias_dps) + np.outer(temp - err.temp_ref_c,
                                                   err.gyr_temp_coeff_dps_per_c) + rw)

    acc = np.empty((n, 3), dtype=np.float32)
    gyr = np.empty((n, 3), dtype=np.float32)
    full_q = np.empty((n, 4)) if keep_full else None
    full_w = np.empty((n, 3), dtype=np.float64) if keep_full else None
    full_f = np.empty((n, 3), dtype=np.float64) if keep_full else None
    still = np.empty(n, dtype=bool)
    g_mat = err.gyr_matrix()
    sd_g = err.gyr_noise_dps_per_sqrt_hz * np.sqrt(fs)
    stride = max(1, int(round(fs / truth_fs_hz)))
    truth_idx = np.arange(0, n, stride)
    q_truth = np.empty((truth_idx.size, 4), dtype=np.float32)
    # static poses: one quaternion and one gravity vector per trajectory segment
    t0s, q0s = scene.traj[0], scene.traj[2]
    qs_static = qmul(q0s, scene.q_mount)
    fs_static = rotate(qconj(qs_static), np.array([0.0, 0.0, 1.0]))
    up = np.array([0.0, 0.0, 1.0])
    for c0 in range(0, n, _CHUNK):  # chunks of samples, for memory
        c1 = min(n, c0 + _CHUNK)
        m = c1 - c0
        tr = t_rel_all[c0 : min(n, c1 + 1)]
        seg = np.clip(np.searchsorted(t0s, tr, side="right") - 1, 0, t0s.size - 1)
        dyn = _dynamic(scene, tr, seg)
        q_s = qs_static[seg]
        q_head_dyn, _ = _head_orientation(scene, tr[dyn])
        q_s[dyn] = qmul(q_head_dyn, scene.q_mount)
        w = np.zeros((m, 3))
        nxt = min(tr.size - 1, m)
        need = np.zeros(m, dtype=bool)
        need[:nxt] = dyn[:nxt] | dyn[1 : nxt + 1] | (seg[:nxt] != seg[1 : nxt + 1])
        if need.any():
            i = np.flatnonzero(need)
            w[i] = rotvec(qmul(qconj(q_s[i]), q_s[i + 1])) / (tr[i + 1] - tr[i])[:, None]
        if nxt < m:  # last sample of the recording
            w[m - 1] = w[m - 2]
        q_s = q_s[:m]
        dyn = dyn[:m]
        f_s = fs_static[seg[:m]]
        lin = _linear_acc(scene, tr[:m][dyn])
        f_s[dyn] = rotate(qconj(q_s[dyn]), up + lin)
        w_dps = w / DEG
        tm = tr[:m]
        b = np.stack([np.interp(tm, grid, bias[:, i]) for i in range(3)], axis=1)
        gyr[c0:c1] = w_dps @ g_mat.T + b + rng.normal(0, sd_g, (m, 3))
        acc[c0:c1] = (f_s * np.asarray(err.acc_scale) + np.asarray(err.acc_offset_g)
                      + rng.normal(0, err.acc_noise_g, (m, 3)))
        still[c0:c1] = ~dyn & ~need
        sel = truth_idx[(truth_idx >= c0) & (truth_idx < c1)]
        q_truth[np.searchsorted(truth_idx, sel)] = qmul(q_s[sel - c0], qconj(scene.q_mount))
        if keep_full:
            full_q[c0:c1], full_w[c0:c1], full_f[c0:c1] = q_s, w_dps, f_s

    nb = -(-n // 40)
    starts = np.arange(nb) * 40
    blocks = pd.DataFrame({"sample_start": starts, "sample_count": np.minimum(40, n - starts),
                           "temp_c": np.interp(t_rel_all[starts], grid, temp).astype(np.float32),
                           "light": 0})
    device = DeviceInfo(device_id=scene.device_id, session_id=int(rng.integers(1, 2**31)),
                        hardware_type=0x64, hardware="AX6", firmware=56, fs_nominal_hz=fs,
                        acc_range_g=8.0, gyr_range_dps=1000.0,
                        annotations={"_c": "EITS simulation", "_sn": scene.kind})
    segments = pd.DataFrame({"start": [0], "stop": [n], "t_start_s": [t_abs[0]],
                             "t_end_s": [t_abs[-1]], "n_samples": [n],
                             "fs_hz": [(n - 1) / (t_abs[-1] - t_abs[0])]})
    qc = {"simulated": True, "gaps": pd.DataFrame(columns=["t_start_s", "duration_s",
                                                           "after_sample", "reason"])}
    rec = Recording(t_abs, acc, gyr, blocks, segments, device, qc=qc, source="")
    edges = np.flatnonzero(np.diff(np.concatenate([[0], still.view(np.int8), [0]])))
    s_start, s_stop = edges[::2], edges[1::2]
    still_df = pd.DataFrame({"start": s_start, "stop": s_stop, "t_start_s": t_abs[s_start],
                             "t_end_s": t_abs[s_stop - 1]})
    posture = _step_lookup(*scene.posture_times, grid).astype(np.int8)
    truth = Truth(
        t_s=t_abs[truth_idx], q_head=q_truth, q_mount=scene.q_mount, bias_t_s=grid + scene.t0_epoch,
        bias_dps=bias, temp_c=temp, still=still_df, posture=posture, events=scene.events,
        errors=err, params=scene.params, kind=scene.kind,
    )
    return Simulation(rec, truth, full_w, full_f, full_q)


def _dynamic(scene: _Scene, t_rel: np.ndarray, seg: np.ndarray) -> np.ndarray:
    """Samples where the head moves: a turn, a bout of small movements, the nod or walking."""
    t0, t1, _, delta, _ = scene.traj
    dyn = (np.abs(delta).sum(axis=1)[seg] > 0) & (t_rel < t1[seg])
    for bouts in (scene.fidget_bouts, scene.walk_bouts):
        if bouts:
            b = np.asarray(sorted(bouts))
            k = np.searchsorted(b[:, 0], t_rel, side="right") - 1
            dyn |= (k >= 0) & (t_rel < b[np.clip(k, 0, None), 1])
    if scene.nod is not None:
        ts, _, period, cycles = scene.nod
        dyn |= (t_rel > ts) & (t_rel < ts + period * cycles)
    return dyn


def _head_orientation(scene: _Scene, t_rel: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Head-to-reference quaternion at the given times (trajectory, small movements, nod)."""
    q = Trajectory.evaluate(scene.traj, t_rel)
    r = np.zeros((t_rel.size, 3))
    env = _envelope(scene.fidget_bouts, 1.0, t_rel)
    active = env > 0
    if active.any():
        amp = _step_lookup(*scene.micro_amp_rad, t_rel[active])
        r[active] = (env[active] * amp)[:, None] * _catmull_rom(
            scene.micro_knots, scene.micro_spacing_s, t_rel[active])
    if scene.nod is not None:
        ts, amp, period, cycles = scene.nod
        u = (t_rel - ts) / (period * cycles)
        on = (u > 0) & (u < 1)
        r[on, 0] += amp * np.sin(2 * np.pi * u[on] * cycles) * np.sin(np.pi * u[on]) ** 2
    if scene.walk_bouts:
        env_w = _envelope(scene.walk_bouts, 2.0, t_rel)
        on = env_w > 0
        # head bob while walking: small pitch/roll at the step frequency
        ph = 2 * np.pi * 1.8 * t_rel[on]
        r[on, 0] += env_w[on] * 2.0 * DEG * np.sin(ph)
        r[on, 2] += env_w[on] * 1.5 * DEG * np.sin(0.5 * ph)
    return qmul(q, from_rotvec(r)), active


def _linear_acc(scene: _Scene, t_rel: np.ndarray) -> np.ndarray:
    """Linear acceleration of the head in the reference frame (g): walking steps."""
    lin = np.zeros((t_rel.size, 3))
    if scene.walk_bouts:
        env = _envelope(scene.walk_bouts, 2.0, t_rel)
        ph = 2 * np.pi * 1.8 * t_rel
        lin[:, 2] = env * 0.15 * np.sin(ph)
        lin[:, 0] = env * 0.05 * np.sin(0.5 * ph)
    return lin


# =========================================================================== patient
def _heading(q_posture: np.ndarray, heading_deg: float) -> np.ndarray:
    return qmul(_rot("z", heading_deg), q_posture)


def _patient_scene(p: PatientParams, rng: np.random.Generator, device_id: int) -> _Scene:
    dur = p.duration_h * 3600.0
    start = pd.Timestamp(p.start)
    t0_epoch = (start - pd.Timestamp("1970-01-01")).total_seconds()
    clock_h0 = start.hour + start.minute / 60 + start.second / 3600

    def clock(t):  # clock hour of a recording time
        return (clock_h0 + t / 3600.0) % 24

    def is_night(t):
        h = clock(t)
        return h >= p.night_start_h or h < p.night_end_h

    # ------------------------------------------------------------ events (not overlapping)
    events: list[dict] = []
    calib_end = p.calib_still_s + p.nod_cycles * p.nod_period_s + 10.0

    def add(t_start, t_len, kind, **detail):
        t_end = t_start + t_len
        if t_start < calib_end + 60 or t_end > dur - 60:
            return False
        for e in events:
            if t_start < e["t1_s"] + 30 and e["t0_s"] < t_end + 30:
                return False
        events.append({"t0_s": float(t_start), "t1_s": float(t_end), "kind": kind, **detail})
        return True

    add(p.checkup_h * 3600, p.checkup_min * 60, "checkup")
    add(dur - 20 * 60, 15 * 60, "checkup")
    for h in p.meal_clock_h:
        dt_h = (h - clock_h0) % 24
        add(dt_h * 3600 + rng.uniform(-600, 600), 20 * 60, "meal")
    n_toilet, attempts = 0, 0
    lo, hi = p.checkup_h * 3600 + 1800, dur - 3600
    while n_toilet < p.toilet_visits and attempts < 1000 and hi > lo:
        attempts += 1
        t = rng.uniform(lo, hi)
        if not is_night(t) or rng.random() < 0.15:
            n_toilet += add(t, rng.uniform(4, 7) * 60, "toilet")
    for i in range(p.bed_moves):
        t = (0.4 if i == 0 else rng.uniform(4, 20)) * 3600 * min(1.0, p.duration_h / 24)
        add(t, 60.0, "bed_move", heading_change_deg=float(rng.choice([-1, 1]) * rng.uniform(90,
                                                                                              180)))
    # side turns, by a thinned Poisson process
    t = calib_end + 120
    rate_max = max(p.side_turns_per_h_day, p.side_turns_per_h_night) / 3600
    while t < dur:
        t += rng.exponential(1 / rate_max)
        rate = (p.side_turns_per_h_night if is_night(t) else p.side_turns_per_h_day) / 3600
        if rng.random() > rate / rate_max:
            continue
        length = float(np.clip(rng.lognormal(np.log(p.side_turn_median_s), 1.3), 5, 3 * 3600))
        night = is_night(t)
        if night and rng.random() < p.prone_prob:
            add(t, length, "prone", angle_deg=float(rng.uniform(150, 180)))
        else:
            side = rng.choice(["left", "right"])
            add(t, length, side, angle_deg=float(rng.uniform(*p.side_turn_deg)))
    events.sort(key=lambda e: e["t0_s"])

    # ------------------------------------------------------------ trajectory
    tr = Trajectory()
    heading = 0.0
    posture_t, posture_c = [0.0], [0]
    upright: list[tuple[float, float]] = []
    walk, fidget = [], []

    def supine_pose():
        return qmul(_rot("x", rng.normal(0, 3)), _rot("y", rng.normal(0, 2)))

    tr.hold(p.calib_still_s)  # bed calibration: supine, still; identity = reference
    tr.hold(p.nod_cycles * p.nod_period_s + 10.0)  # nod (added as a micro rotation) + rest
    nod = (p.calib_still_s, p.nod_amplitude_deg * DEG, p.nod_period_s, p.nod_cycles)
    rest = supine_pose()
    tr.move_to(_heading(rest, heading), 3.0)
    for e in events:
        gap = e["t0_s"] - tr.t
        if gap > 0:
            tr.hold(gap)
        kind = e["kind"]
        if kind == "bed_move":
            heading += e["heading_change_deg"]
            tr.move_to(_heading(rest, heading), e["t1_s"] - e["t0_s"])
            continue
        if kind in ("left", "right", "prone"):
            sign = 1.0 if kind == "left" else -1.0  # +y rotation: left ear down
            if kind == "prone":
                sign = rng.choice([-1.0, 1.0])
            pose = qmul(rest, _rot("y", sign * e["angle_deg"]))
            trans = float(rng.uniform(1.5, 4.0))
            tr.move_to(_heading(pose, heading), trans)
            tr.hold(max(0.0, e["t1_s"] - e["t0_s"] - 2 * trans))
            tr.move_to(_heading(rest, heading), trans)
            code = POSTURES.index(kind)
        else:  # upright: meal, toilet, check-up
            up = qmul(_rot("x", rng.uniform(75, 95)), _rot("y", rng.normal(0, 5)))
            h_up = heading + rng.uniform(-180, 180)
            tr.move_to(_heading(up, h_up), 4.0)
            length = e["t1_s"] - e["t0_s"] - 8.0
            if kind in ("toilet", "checkup"):
                # walk out and back: turns about the vertical while upright
                w0 = e["t0_s"] + 10.0
                w_len = min(120.0, 0.3 * length)
                walk += [(w0, w0 + w_len), (e["t1_s"] - 10 - w_len, e["t1_s"] - 10)]
                tr.hold(w_len * 0.5)
                tr.move(rotvec(qmul(qconj(tr.q), qmul(_rot("z", 180.0), tr.q))), 3.0)
                tr.hold(max(0.0, length - w_len - 6.0))
                tr.move(rotvec(qmul(qconj(tr.q), qmul(_rot("z", 180.0), tr.q))), 3.0)
                tr.hold(max(0.0, w_len * 0.5 - 0.0))
            else:
                tr.hold(length)
            rest = supine_pose()
            tr.move_to(_heading(rest, heading), 4.0)
            code = POSTURES.index("upright")
            fidget.append((e["t0_s"], e["t1_s"]))
            upright.append((e["t0_s"], e["t1_s"]))
        posture_t += [e["t0_s"] + 1.0, e["t1_s"] - 1.0]
        posture_c += [code, 0]
    if tr.t < dur + 10:
        tr.hold(dur + 10 - tr.t)

    # fidget bouts (small head movements), more by day than by night
    t = calib_end + 5
    while t < dur:
        rate = (p.fidget_per_h_night if is_night(t) else p.fidget_per_h_day) / 3600
        t += rng.exponential(1 / rate)
        fidget.append((t, t + rng.uniform(3, 40)))
        t = fidget[-1][1]
    # micro-movement amplitude: larger when awake and upright
    amp_t = np.arange(0.0, dur + 3600, 3600.0)
    amp_v = np.where([is_night(x) for x in amp_t], 0.8 * DEG, 2.0 * DEG)
    # temperature targets on a 1 min grid: skin, blanket at night, cooler while upright
    tm = TemperatureModel()
    tt = np.arange(0.0, dur + 60.0, 60.0)
    tv = tm.skin_c + tm.night_delta_c * np.array([is_night(x) for x in tt], dtype=float)
    for a_s, b_s in upright:
        tv[(tt >= a_s) & (tt < b_s)] += tm.upright_delta_c
    events_df = pd.DataFrame(events, columns=["t0_s", "t1_s", "kind", "angle_deg",
                                              "heading_change_deg"])
    mount_axis = rng.normal(size=3)
    mount_axis /= np.linalg.norm(mount_axis)
    q_mount = from_rotvec(mount_axis * rng.uniform(3, p.mount_max_deg) * DEG)
    return _Scene(
        traj=tr.arrays(), duration_s=dur, fs_hz=p.fs_hz, t0_epoch=t0_epoch, q_mount=q_mount,
        micro_knots=rng.normal(size=(int(dur / 0.5) + 8, 3)), micro_spacing_s=0.5,
        micro_amp_rad=(amp_t, amp_v), fidget_bouts=_merge(fidget), nod=nod,
        walk_bouts=_merge(walk),
        temp_target=(tt, tv), temp_model=tm,
        posture_times=(np.asarray(posture_t), np.asarray(posture_c)), events=events_df,
        kind="patient", device_id=device_id, params=asdict(p),
    )


def simulate_patient(
    params: PatientParams | None = None,
    errors: SensorErrors | None = None,
    *,
    seed: int = 0,
    device_id: int = 0x5B0001,
    keep_full: bool = False,
    truth_fs_hz: float = 10.0,
) -> Simulation:
    """Simulate a patient's first 24 h after DMEK (see the module docstring).

    Parameters
    ----------
    params : PatientParams
        Timing; default 24 h at 200 Hz.
    errors : SensorErrors
        Sensor errors; default drawn with :meth:`SensorErrors.random` from the seed.
    seed : int
        Everything random derives from it.
    device_id : int
        Device id written in the header (the calibration file is keyed by it).
    keep_full : bool
        Also return the full-rate true rate, specific force and sensor quaternion.
    truth_fs_hz : float
        Rate of the stored true orientation.
    """
    rng = np.random.default_rng(seed)
    params = params or PatientParams()
    errors = errors or SensorErrors.random(rng)
    scene = _patient_scene(params, rng, device_id)
    return _render(scene, errors, rng, keep_full, truth_fs_hz)


# =========================================================================== cube and bench
def _flat_scene(tr: Trajectory, kind: str, dur: float, fs: float, start: str, device_id: int,
                fidget: list, events: list, temp: TemperatureModel, params: dict) -> _Scene:
    t0_epoch = (pd.Timestamp(start) - pd.Timestamp("1970-01-01")).total_seconds()
    if tr.t < dur + 10:
        tr.hold(dur + 10 - tr.t)
    return _Scene(
        traj=tr.arrays(), duration_s=dur, fs_hz=fs, t0_epoch=t0_epoch,
        q_mount=np.array([1.0, 0.0, 0.0, 0.0]),
        micro_knots=np.random.default_rng(params.get("seed", 0) + 99).normal(
            size=(int(dur / 0.5) + 8, 3)),
        micro_spacing_s=0.5, micro_amp_rad=(np.array([0.0]), np.array([1.0 * DEG])),
        fidget_bouts=_merge(fidget), nod=None, walk_bouts=[],
        temp_target=(np.array([0.0]), np.array([temp.skin_c])), temp_model=temp,
        posture_times=(np.array([0.0]), np.array([0])),
        events=pd.DataFrame(events, columns=["t0_s", "t1_s", "kind", "axis", "angle_deg",
                                             "hand_angle_deg"]),
        kind=kind, device_id=device_id, params=params,
    )


CUBE_ROTATIONS = (("z", 360.0), ("z", -360.0), ("y", 90.0), ("y", -90.0), ("x", 90.0),
                  ("x", -90.0))


def simulate_cube(
    errors: SensorErrors | None = None,
    *,
    seed: int = 0,
    device_id: int = 0x5B0001,
    six_faces: bool = True,
    angle_error_deg: float = 2.0,
    fs_hz: float = 200.0,
    start: str = "2026-03-01 09:00:00",
    keep_full: bool = False,
) -> Simulation:
    """The cube calibration recording (thesis 3.1), turned by hand.

    Starting position: sensor z up. Each of :data:`CUBE_ROTATIONS` is a turn about
    the sensor axis (so 360 about z, then back; 90 about y and back; 90 about x and
    back), of uneven rate, lasting 3-8 s (16 s for 360), turned by hand: the turn
    overshoots or undershoots by ``N(0, angle_error_deg)`` (``hand_angle_deg`` in the
    events) and the hand then sets the cube down on its face or its mark, so the net
    rotation between the still pauses (5-10 s) is the nominal ``angle_deg``. With
    ``six_faces`` the cube then rests 10 s on each face, so the accelerometer sees
    +-1 g on every axis (an extension of the thesis protocol that lets the
    accelerometer be calibrated from the same recording). The events table holds the
    true angle of each turn.
    """
    rng = np.random.default_rng(seed)
    errors = errors or SensorErrors.random(rng)
    tr = Trajectory()
    events = []
    tr.hold(rng.uniform(15, 20))
    nominal = np.array([1.0, 0.0, 0.0, 0.0])
    for axis, angle in CUBE_ROTATIONS:
        hand_angle = angle + rng.normal(0, angle_error_deg)
        d = np.zeros(3)
        d["xyz".index(axis)] = hand_angle * DEG
        length = rng.uniform(3, 8) * (2 if abs(angle) > 180 else 1)
        events.append({"t0_s": tr.t, "t1_s": tr.t + length, "kind": "rotation", "axis": axis,
                       "angle_deg": float(angle), "hand_angle_deg": float(hand_angle)})
        tr.move(d, length, wobble=rng.uniform(-0.08, 0.08))
        # the hand over- or undershoots, then sets the cube down on its face / its mark
        nominal = qmul(nominal, _rot(axis, angle))
        tr.hold(rng.uniform(0.2, 3.0))
        tr.move_to(nominal, rng.uniform(0.8, 1.5))
        tr.hold(rng.uniform(5, 10))
    if six_faces:
        faces = [("x", 90), ("x", -90), ("y", 90), ("y", -90), ("x", 180)]
        for axis, angle in faces:
            q = _rot(axis, angle + rng.normal(0, 2))
            tr.move_to(q, 2.5)
            events.append({"t0_s": tr.t, "t1_s": tr.t + 10, "kind": "face", "axis": axis,
                           "angle_deg": float(angle)})
            tr.hold(10.0)
        tr.move_to([1.0, 0.0, 0.0, 0.0], 2.5)
        tr.hold(10.0)
    scene = _flat_scene(tr, "cube", tr.t, fs_hz, start, device_id, [], events,
                        TemperatureModel(room_c=23.0, skin_c=23.0), {"seed": seed,
                                                                     "six_faces": six_faces})
    return _render(scene, errors, rng, keep_full, 50.0)


def simulate_bench(
    errors: SensorErrors | None = None,
    *,
    hours: int = 7,
    seed: int = 0,
    device_id: int = 0x5B0001,
    still_min: float = 5.0,
    fs_hz: float = 200.0,
    start: str = "2026-03-01 10:00:00",
    keep_full: bool = False,
) -> Simulation:
    """The bench recording (thesis 3.2): still in the starting position for ``still_min``
    every hour, handled in between (turned to random orientations, held, set down).

    The reference still periods are in ``truth.events`` (kind ``"reference"``).
    """
    rng = np.random.default_rng(seed)
    errors = errors or SensorErrors.random(rng)
    tr = Trajectory()
    events, fidget = [], []
    for h in range(hours):
        events.append({"t0_s": tr.t, "t1_s": tr.t + still_min * 60, "kind": "reference",
                       "axis": "", "angle_deg": 0.0})
        tr.hold(still_min * 60)
        end = (h + 1) * 3600.0 - 20.0
        while tr.t < end - 60:
            target = from_rotvec(rng.normal(size=3) * rng.uniform(0.3, 1.0) * np.pi / np.sqrt(3))
            tr.move_to(target, rng.uniform(1.5, 5))
            hold = min(rng.exponential(90.0) + 5, end - tr.t - 10)
            if rng.random() < 0.5:  # held in the hand: moving slightly
                fidget.append((tr.t, tr.t + hold))
            tr.hold(max(hold, 1.0))
        tr.move_to([1.0, 0.0, 0.0, 0.0], 4.0)
        if tr.t < (h + 1) * 3600.0:
            tr.hold((h + 1) * 3600.0 - tr.t)
    events.append({"t0_s": tr.t, "t1_s": tr.t + still_min * 60, "kind": "reference",
                   "axis": "", "angle_deg": 0.0})
    tr.hold(still_min * 60)
    scene = _flat_scene(tr, "bench", tr.t, fs_hz, start, device_id, fidget, events,
                        TemperatureModel(room_c=23.0, skin_c=26.0, tau_s=1800.0),
                        {"seed": seed, "hours": hours})
    return _render(scene, errors, rng, keep_full, 10.0)


# =========================================================================== files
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


# =========================================================================== CLI
def add_cli(sub) -> None:
    """Register ``eits simulate``."""
    s = sub.add_parser("simulate", help="write a simulated recording (.cwa) and its truth")
    s.add_argument("kind", choices=["patient", "cube", "bench"])
    s.add_argument("out", help="output .cwa path; the truth goes beside it")
    s.add_argument("--seed", type=int, default=0)
    s.add_argument("--device-id", type=int, default=0x5B0001)
    s.add_argument("--hours", type=float, help="duration (patient: 24, bench: 7)")
    s.add_argument("--fs", type=float, default=200.0, help="nominal rate, Hz")
    s.add_argument("--start", help="local start time, ISO")
    s.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="a PatientParams or SensorErrors field (JSON value), e.g. "
                        "--set gyr_bias_dps=[0.1,0.2,0.3] --set side_turns_per_h_day=2")
    s.set_defaults(func=_cmd_simulate)
    d = sub.add_parser("demo", help="write the demo sensor's cube, bench and patient recordings")
    d.add_argument("--raw-dir", default="data/raw")
    d.add_argument("--hours", type=float, default=24.0)
    d.set_defaults(func=_cmd_demo)


def _cmd_demo(args) -> int:
    for path in make_demo(args.raw_dir, hours=args.hours):
        print(f"wrote {path}")
    return 0


def _cmd_simulate(args) -> int:
    p_over, e_over = {}, {}
    p_names = {f.name for f in fields(PatientParams)}
    e_names = {f.name for f in fields(SensorErrors)}
    for item in args.set:
        key, _, value = item.partition("=")
        try:
            val = json.loads(value)
        except json.JSONDecodeError:
            val = value
        if isinstance(val, list):
            val = tuple(val)
        if key in p_names:
            p_over[key] = val
        elif key in e_names:
            e_over[key] = val
        else:
            raise KeyError(f"--set {key}: not a PatientParams or SensorErrors field")
    rng = np.random.default_rng(args.seed + 7)
    errors = SensorErrors.random(rng, **e_over)
    if args.kind == "patient":
        p = PatientParams(fs_hz=args.fs, **p_over)
        if args.hours:
            p.duration_h = args.hours
        if args.start:
            p.start = args.start
        sim = simulate_patient(p, errors, seed=args.seed, device_id=args.device_id)
    elif args.kind == "cube":
        sim = simulate_cube(errors, seed=args.seed, device_id=args.device_id, fs_hz=args.fs)
    else:
        sim = simulate_bench(errors, seed=args.seed, device_id=args.device_id, fs_hz=args.fs,
                             hours=int(args.hours or 7))
    cwa, truth = write_simulation(sim, args.out)
    print(f"wrote {cwa} ({sim.recording.n_samples} samples) and {truth}")
    return 0


# =========================================================================== the demo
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
