"""Trajectories, scenes and the renderer that samples a scene into a recording.

A :class:`_Scene` holds everything that defines a simulated recording before sampling
(the piecewise :class:`Trajectory`, small-movement bouts, the nod, walking, temperature
targets, the mount); :func:`_render` samples it at the sensor's true (slightly off
nominal) rate, applies the sensor errors (:mod:`eits.simulate.errors`) and returns the
:class:`~eits.simulate.truth.Simulation`. Everything is vectorised, in chunks of samples;
the Python loops run over schedule events, never over samples.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import pandas as pd

from eits.io import DeviceInfo, Recording
from eits.orientation.quaternion import from_rotvec, qconj, qmul, rotate, rotvec
from eits.simulate._kernels import (
    assemble,
    body_rate,
    breathe,
    catmull_rom,
    expmap_mul,
    mul_right,
    mul_rows,
    to_body,
)
from eits.simulate.errors import DEG, SensorErrors, TemperatureModel
from eits.simulate.physio import Physiology
from eits.simulate.truth import STATUSES, Simulation, Truth

_CHUNK = 1 << 20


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
        return expmap_mul(q0[k], delta[k] * s[:, None])


def _rot(axis: str, deg: float) -> np.ndarray:
    v = np.zeros(3)
    v["xyz".index(axis)] = deg * DEG
    return from_rotvec(v)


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
    nod: tuple | list | None  # (t_start, amplitude_rad, period_s, cycles), or a list of them
    walk_bouts: list
    temp_target: tuple  # (times, targets) piecewise constant
    temp_model: TemperatureModel
    posture_times: tuple  # (times, codes) piecewise constant
    events: pd.DataFrame
    kind: str
    device_id: int
    params: dict
    # the day's states (patients); None: one mount (q_mount) and status "worn" throughout
    temp_tau: tuple | None = None  # (times, time constants s) piecewise constant
    mounts: np.ndarray | None = None  # (m, 4) the mounts (tapings) in order
    mount_times: tuple | None = None  # (times, index into mounts; -1 = off the head)
    status_times: tuple | None = None  # (times, codes into STATUSES)
    vibration_bouts: list = field(default_factory=list)  # (start, end) on a table
    vibration_g: float = 0.0  # rms accelerometer vibration in those bouts, g
    physio: Physiology | None = None  # breathing and pulse while on the head (patients)

    def nods(self) -> list:
        if self.nod is None:
            return []
        return list(self.nod) if isinstance(self.nod, list) else [self.nod]

    def mount_table(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(times, index, mounts with identity appended): ``mounts[index]`` is the mount in
        force, index -1 (the identity row) off the head."""
        mounts = self.q_mount[None] if self.mounts is None else np.asarray(self.mounts)
        mounts = np.vstack([mounts, [[1.0, 0.0, 0.0, 0.0]]])
        if self.mount_times is None:
            return np.array([0.0]), np.array([0]), mounts
        return np.asarray(self.mount_times[0]), np.asarray(self.mount_times[1]), mounts


def _step_lookup(times, values, t):
    k = np.clip(np.searchsorted(times, t, side="right") - 1, 0, len(times) - 1)
    return np.asarray(values)[k]


def _chunk_times(c0: int, c1: int, fs: float, err: SensorErrors, t0: float) -> np.ndarray:
    """Times of samples ``c0:c1`` at the true rate, slightly off nominal and drifting
    slowly. :func:`_render` asks for each chunk of ``_CHUNK`` samples from sample 0 alone,
    so the times are the same whether the recording is held whole or written a chunk at
    a time."""
    fe = fs * (1 + err.fs_rel_error)
    a = err.fs_drift_rel * err.fs_drift_period_s / (2 * np.pi)
    k = np.arange(c0, c1, dtype=np.float64)
    return t0 + k / fe + a * (1 - np.cos(2 * np.pi * k / (fe * err.fs_drift_period_s)))


def _device(scene: _Scene, session_id: int) -> DeviceInfo:
    return DeviceInfo(device_id=scene.device_id, session_id=session_id, hardware_type=0x64,
                      hardware="AX6", firmware=56, fs_nominal_hz=scene.fs_hz,
                      acc_range_g=8.0, gyr_range_dps=1000.0,
                      annotations={"_c": "EITS simulation", "_sn": scene.kind})


def _render(scene: _Scene, err: SensorErrors, rng: np.random.Generator, keep_full: bool,
            truth_fs_hz: float, writer=None) -> Simulation:
    """Sample ``scene`` a chunk of ``_CHUNK`` samples at a time. ``writer``: a
    :class:`eits.io.cwa_write.CwaWriter` (on ``_device(scene, 0)``) that each chunk goes
    to as it is made, closed here with the session drawn at the end; the recording is
    then never held (the returned simulation's ``recording`` is None) and the file is
    the one :func:`write_simulation` writes of the whole recording."""
    fs = scene.fs_hz
    n = int(round(scene.duration_s * fs * (1 + err.fs_rel_error)))
    whole = writer is None
    if not whole and keep_full:
        raise ValueError("_render: keep_full holds the whole recording; not with a writer")

    def times(c0):
        return _chunk_times(c0, min(n, c0 + _CHUNK), fs, err, scene.t0_epoch)

    t_last = times((n - 1) // _CHUNK * _CHUNK)[-1]
    # temperature and bias on a 1 s grid
    grid = np.arange(0.0, t_last - scene.t0_epoch + 2.0, 1.0)
    target = _step_lookup(*scene.temp_target, grid)
    tau = (np.full(grid.size, scene.temp_model.tau_s) if scene.temp_tau is None
           else _step_lookup(*scene.temp_tau, grid).astype(np.float64))
    temp = _first_order(target, tau, scene.temp_model.room_c)
    rw = np.cumsum(rng.normal(0, err.gyr_bias_rw_dps_per_sqrt_s, (grid.size, 3)), axis=0)
    bias = (np.asarray(err.gyr_bias_dps) + np.outer(temp - err.temp_ref_c,
                                                   err.gyr_temp_coeff_dps_per_c) + rw)

    t_abs = np.empty(n) if whole else None
    acc = np.empty((n, 3), dtype=np.float32) if whole else None
    gyr = np.empty((n, 3), dtype=np.float32) if whole else None
    full_q = np.empty((n, 4)) if keep_full else None
    full_w = np.empty((n, 3), dtype=np.float64) if keep_full else None
    full_f = np.empty((n, 3), dtype=np.float64) if keep_full else None
    g_mat = err.gyr_matrix()
    sd_g = err.gyr_noise_dps_per_sqrt_hz * np.sqrt(fs)
    stride = max(1, int(round(fs / truth_fs_hz)))
    truth_idx = np.arange(0, n, stride)
    q_truth = np.empty((truth_idx.size, 4), dtype=np.float32)
    t_truth = np.empty(truth_idx.size)
    nb = -(-n // 40)
    temp_block = np.empty(nb, dtype=np.float32)
    # still runs: their edges (a sample that starts or ends one) and the times of their
    # first and last samples, collected chunk by chunk
    edges, edge_t, prev_still, prev_t = [], [], False, np.nan
    # static poses: one quaternion and one gravity vector per trajectory segment
    t0s, q0s = scene.traj[0], scene.traj[2]
    m_times, m_index, mounts = scene.mount_table()

    def mount_at(t):  # the mount in force (identity off the head) and whether on the head
        k = _step_lookup(m_times, m_index, t)
        return mounts[k], k >= 0

    if scene.mount_times is None:  # one mount: the same arithmetic as always
        qs_static = qmul(q0s, scene.q_mount)
    else:
        qs_static = qmul(q0s, mount_at(t0s)[0])
    vib = np.asarray(sorted(scene.vibration_bouts)) if scene.vibration_bouts else None
    fs_static = rotate(qconj(qs_static), np.array([0.0, 0.0, 1.0]))
    up = np.array([0.0, 0.0, 1.0])
    t_next = times(0)
    for c0 in range(0, n, _CHUNK):  # chunks of samples, for memory
        c1 = min(n, c0 + _CHUNK)
        m = c1 - c0
        t_c, t_next = t_next, (times(c1) if c1 < n else None)
        tr = (t_c if t_next is None else np.concatenate([t_c, t_next[:1]])) - scene.t0_epoch
        seg = np.clip(np.searchsorted(t0s, tr, side="right") - 1, 0, t0s.size - 1)
        dyn = _dynamic(scene, tr, seg)
        q_s = qs_static[seg]
        q_head_dyn, _ = _head_orientation(scene, tr[dyn])
        if scene.mount_times is None:
            q_s[dyn] = mul_right(q_head_dyn, np.asarray(scene.q_mount, np.float64))
        else:
            q_s[dyn] = mul_rows(q_head_dyn, mount_at(tr[dyn])[0])
        alive = np.zeros(tr.size, dtype=bool)
        if scene.physio is not None:  # a living head: breathing and pulse (head frame)
            q_m, alive = mount_at(tr)
            breathe(q_s, scene.physio.rotation(tr)[0], q_m, alive)
        w = np.zeros((m, 3))
        nxt = min(tr.size - 1, m)
        need = np.zeros(m, dtype=bool)
        moving = dyn | alive
        turn = np.zeros(m, dtype=bool)  # a movement (not breathing): not still in the truth
        turn[:nxt] = dyn[:nxt] | dyn[1 : nxt + 1] | (seg[:nxt] != seg[1 : nxt + 1])
        need[:nxt] = turn[:nxt] | alive[:nxt] | alive[1 : nxt + 1]
        if need.any():
            i = np.flatnonzero(need)
            w[i] = body_rate(q_s, tr, i)
        if nxt < m:  # last sample of the recording
            w[m - 1] = w[m - 2]
        q_s = q_s[:m]
        dyn = dyn[:m]
        moving = moving[:m]
        f_s = fs_static[seg[:m]]
        lin = np.zeros((m, 3))
        lin[dyn] = _linear_acc(scene, tr[:m][dyn])
        f_s[moving] = to_body(q_s[moving], up + lin[moving])
        tm = tr[:m]
        b = np.stack([np.interp(tm, grid, bias[:, i]) for i in range(3)], axis=1)
        noise_g = rng.normal(0, sd_g, (m, 3))
        noise_a = rng.normal(0, err.acc_noise_g, (m, 3))
        acc_c = acc[c0:c1] if whole else np.empty((m, 3), dtype=np.float32)
        gyr_c = gyr[c0:c1] if whole else np.empty((m, 3), dtype=np.float32)
        assemble(w, g_mat, b, noise_g, f_s, np.asarray(err.acc_scale, np.float64),
                 np.asarray(err.acc_offset_g, np.float64), noise_a, gyr_c, acc_c)
        if vib is not None:  # a sensor on a table: tiny vibration, no rotation
            k = np.searchsorted(vib[:, 0], tm, side="right") - 1
            on = (k >= 0) & (tm < vib[np.clip(k, 0, None), 1])
            if on.any():
                acc_c[on] += rng.normal(0, scene.vibration_g, (int(on.sum()), 3))
        still_c = ~dyn & ~turn
        change = np.flatnonzero(np.diff(np.concatenate([[prev_still], still_c]).view(np.int8)))
        # a run starts at sample c0 + i (its time), or the one before ends there (the time
        # of sample c0 + i - 1, in the chunk before for i = 0)
        t_edge = np.where(still_c[change], t_c[change], t_c[np.maximum(change - 1, 0)])
        t_edge[(change == 0) & ~still_c[change]] = prev_t
        edges.append(c0 + change)
        edge_t.append(t_edge)
        prev_still, prev_t = bool(still_c[-1]), t_c[-1]
        bs = np.arange(-(-c0 // 40) * 40, c1, 40)  # the blocks that start in the chunk
        temp_block[bs // 40] = np.interp(t_c[bs - c0] - scene.t0_epoch, grid, temp)
        if whole:
            t_abs[c0:c1] = t_c
        else:
            writer.write(t_c, acc_c, gyr_c, temp_block[bs // 40])
        sel = truth_idx[(truth_idx >= c0) & (truth_idx < c1)]
        t_truth[np.searchsorted(truth_idx, sel)] = t_c[sel - c0]
        if scene.mount_times is None:
            q_truth[np.searchsorted(truth_idx, sel)] = qmul(q_s[sel - c0], qconj(scene.q_mount))
        else:  # no head orientation while the sensor is off the head: NaN
            q_m, on_head = mount_at(tr[sel - c0])
            q_h = qmul(q_s[sel - c0], qconj(q_m))  # the breathing head's orientation
            q_h[~on_head] = np.nan
            q_truth[np.searchsorted(truth_idx, sel)] = q_h
        if keep_full:
            full_q[c0:c1], full_w[c0:c1], full_f[c0:c1] = q_s, w / DEG, f_s

    if prev_still:  # the last run ends with the recording
        edges.append(np.array([n]))
        edge_t.append(np.array([prev_t]))
    device = _device(scene, int(rng.integers(1, 2**31)))
    rec = None
    if whole:
        starts = np.arange(nb) * 40
        blocks = pd.DataFrame({"sample_start": starts,
                               "sample_count": np.minimum(40, n - starts),
                               "temp_c": temp_block, "light": 0})
        segments = pd.DataFrame({"start": [0], "stop": [n], "t_start_s": [t_abs[0]],
                                 "t_end_s": [t_abs[-1]], "n_samples": [n],
                                 "fs_hz": [(n - 1) / (t_abs[-1] - t_abs[0])]})
        qc = {"simulated": True, "gaps": pd.DataFrame(columns=["t_start_s", "duration_s",
                                                               "after_sample", "reason"])}
        rec = Recording(t_abs, acc, gyr, blocks, segments, device, qc=qc, source="")
    else:
        writer.close(session_id=device.session_id)
    edges = np.concatenate(edges).astype(np.int64)
    edge_t = np.concatenate(edge_t).astype(np.float64)
    still_df = pd.DataFrame({"start": edges[::2], "stop": edges[1::2],
                             "t_start_s": edge_t[::2], "t_end_s": edge_t[1::2]})
    posture = _step_lookup(*scene.posture_times, grid).astype(np.int8)
    if scene.status_times is None:
        status = np.full(grid.size, STATUSES.index("worn"), dtype=np.int8)
    else:
        status = _step_lookup(*scene.status_times, grid).astype(np.int8)
    mount_index = _step_lookup(m_times, m_index, grid).astype(np.int8)
    truth = Truth(
        t_s=t_truth, q_head=q_truth, q_mount=scene.q_mount, bias_t_s=grid + scene.t0_epoch,
        bias_dps=bias, temp_c=temp, still=still_df, posture=posture, events=scene.events,
        errors=err, params=scene.params, kind=scene.kind, status=status,
        mount_index=mount_index, mounts=mounts[:-1], t0_epoch_s=scene.t0_epoch,
    )
    return Simulation(rec, truth, full_w, full_f, full_q)


def _first_order(target: np.ndarray, tau_s: np.ndarray, x0: float) -> np.ndarray:
    """First-order approach to ``target`` on a 1 s grid with a piecewise constant time
    constant: ``x[k] = a x[k-1] + (1 - a) target[k]``, ``a = exp(-1 s / tau)``."""
    # imported here: scipy.signal (and scipy.stats with it) takes 1-3 s of CPU to import,
    # which a report that only loads a Truth need not pay
    from scipy.signal import lfilter

    out = np.empty(target.size)
    cuts = np.concatenate([[0], np.flatnonzero(np.diff(tau_s)) + 1, [target.size]])
    prev = x0
    for i0, i1 in zip(cuts[:-1], cuts[1:], strict=True):
        a = np.exp(-1.0 / tau_s[i0])
        out[i0:i1] = lfilter([1 - a], [1, -a], target[i0:i1], zi=[a * prev])[0]
        prev = out[i1 - 1]
    return out


def _dynamic(scene: _Scene, t_rel: np.ndarray, seg: np.ndarray) -> np.ndarray:
    """Samples where the head moves: a turn, a bout of small movements, the nod or walking."""
    t0, t1, _, delta, _ = scene.traj
    dyn = (np.abs(delta).sum(axis=1)[seg] > 0) & (t_rel < t1[seg])
    for bouts in (scene.fidget_bouts, scene.walk_bouts):
        if bouts:
            b = np.asarray(sorted(bouts))
            k = np.searchsorted(b[:, 0], t_rel, side="right") - 1
            dyn |= (k >= 0) & (t_rel < b[np.clip(k, 0, None), 1])
    for ts, _, period, cycles in scene.nods():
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
        r[active] = (env[active] * amp)[:, None] * catmull_rom(
            scene.micro_knots, scene.micro_spacing_s, t_rel[active])
    for ts, amp, period, cycles in scene.nods():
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
    return expmap_mul(q, r), active


def _linear_acc(scene: _Scene, t_rel: np.ndarray) -> np.ndarray:
    """Linear acceleration of the head in the reference frame (g): walking steps."""
    lin = np.zeros((t_rel.size, 3))
    if scene.walk_bouts:
        env = _envelope(scene.walk_bouts, 2.0, t_rel)
        ph = 2 * np.pi * 1.8 * t_rel
        lin[:, 2] = env * 0.15 * np.sin(ph)
        lin[:, 0] = env * 0.05 * np.sin(0.5 * ph)
    return lin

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
