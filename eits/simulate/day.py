"""The states of a real study day around the patient's ward time.

A recording starts before surgery with the sensor on a table, the sensor is taped on in
the operating room, may come off the head (face up on the pillow) and be re-taped at a new
angle, and is removed at the 24 h check-up and lies on a table until it is read out. The
ward day is built by :func:`eits.simulate.patient._patient_scene` in ward time (0 = end of
surgery); :func:`prepend_pre_surgery` puts the time before surgery in front of it.

While the sensor is off the head the trajectory is the sensor's own orientation and the
mount in force is the identity (mount index -1); the truth's head orientation is NaN then.
Off the head the sensor approaches room temperature with
:attr:`~eits.simulate.errors.TemperatureModel.off_tau_s` (minutes: a small case in air),
on the head skin temperature with ``tau_s``.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from eits.orientation.quaternion import from_rotvec, qmul, rotvec
from eits.simulate.errors import DEG
from eits.simulate.scene import Trajectory, _merge, _rot, _Scene, _step_lookup
from eits.simulate.truth import POSTURES, STATUSES


def draw_mount(rng: np.random.Generator, max_deg: float) -> np.ndarray:
    """A random mounting rotation (sensor to head): random axis, 3 deg to ``max_deg``."""
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    return from_rotvec(axis * rng.uniform(3, max_deg) * DEG)


def table_pose(rng: np.random.Generator, face: str, tilt_max_deg: float) -> np.ndarray:
    """Sensor-to-reference orientation of a sensor lying flat: ``face`` "up" (sensor z up),
    "down" or "random"; random heading; the surface slanted up to ``tilt_max_deg``."""
    up = rng.random() < 0.5 if face == "random" else face == "up"
    q = _rot("z", rng.uniform(-180, 180))
    if tilt_max_deg > 0:
        a = rng.uniform(0, 2 * np.pi)
        q = qmul(from_rotvec(np.array([np.cos(a), np.sin(a), 0.0])
                             * rng.uniform(0, tilt_max_deg) * DEG), q)
    return q if up else qmul(q, _rot("x", 180.0))


def set_interval(times, values, a: float, b: float, value) -> tuple[np.ndarray, np.ndarray]:
    """A piecewise constant function (``times``, ``values``) with ``value`` on [a, b)."""
    times = np.asarray(times, dtype=np.float64)
    new_t = np.union1d(times, [a, b])
    new_v = _step_lookup(times, np.asarray(values, dtype=np.float64), new_t)
    new_v[(new_t >= a) & (new_t < b)] = value
    return new_t, new_v


def without_overlap(bouts: list, quiet: list) -> list:
    """The bouts that do not touch any of the ``quiet`` intervals."""
    return [(a, b) for a, b in bouts if not any(a < q1 and q0 < b for q0, q1 in quiet)]


class DayStates:
    """The mounts, status and off-head stretches of a ward day as they happen (ward time,
    0 = end of surgery), and the event rows they add."""

    def __init__(self, first_mount: np.ndarray | None, calib_end_s: float):
        self.mounts = [] if first_mount is None else [first_mount]
        self.mount_t, self.mount_i = [0.0], [0]
        self.status_t, self.status_c = [0.0], [STATUSES.index("worn")]
        self.off: list = []  # (start, end, target degC or None = room, off the head)
        self.quiet: list = []  # (start, end) without small head movements
        self.vibration: list = []  # (start, end) on a table
        self.nods: list = []  # extra bed calibrations' nods
        self.rows = [{"t0_s": 0.0, "t1_s": calib_end_s, "kind": "bed_calibration"}]

    def _taken_off(self, tr: Trajectory, status: str) -> float:
        t_off = tr.t
        tr.q = qmul(tr.q, self.mounts[-1])  # from here the trajectory is the sensor's
        self.mount_t.append(t_off), self.mount_i.append(-1)
        self.status_t.append(t_off), self.status_c.append(STATUSES.index(status))
        return t_off

    def off_head_spell(self, tr: Trajectory, p, t_on: float, heading_deg: float,
                       rng: np.random.Generator, posture_t: list, posture_c: list,
                       where: str = "pillow", warm_c: float | None = None) -> np.ndarray:
        """Taken off now and left until ``t_on`` ``where``: "pillow" (face up, cooling),
        "warm pillow" (face up under the blanket, kept at ``warm_c``) or "table" (the
        bedside table: flat, ``p.table_face``, room temperature, table vibration); then
        re-taped at a new random mount with the head supine at the bed's heading, then
        (``p.remount_bed_calibration``) a bed calibration as at the start. Returns the new
        supine rest pose (no heading)."""
        t_off = self._taken_off(tr, "off head")
        if where == "table":
            tr.move_to(table_pose(rng, p.table_face, 0.0), 5.0)
            self.vibration.append((t_off + 5.0, t_on - 5.0))
        else:
            tr.move_to(table_pose(rng, "up", p.pillow_tilt_deg), 4.0)
        tr.hold(max(1.0, t_on - 4.0 - tr.t))
        self.mounts.append(draw_mount(rng, p.mount_max_deg))
        rest = qmul(_rot("x", rng.normal(0, 3)), _rot("y", rng.normal(0, 2)))
        if p.remount_bed_calibration:
            # the bed calibration that follows defines supine, as at the start: the head
            # lies straight for it (the draws above keep the random sequence)
            rest = np.array([1.0, 0.0, 0.0, 0.0])
        head = qmul(_rot("z", heading_deg), rest)
        tr.move_to(qmul(head, self.mounts[-1]), 4.0)
        tr.q = head  # the head's again, with the new mount
        self.mount_t.append(tr.t), self.mount_i.append(len(self.mounts) - 1)
        self.status_t.append(tr.t), self.status_c.append(STATUSES.index("worn"))
        posture_t += [t_off, tr.t]
        posture_c += [POSTURES.index("off head"), 0]
        self.off.append((t_off, tr.t, warm_c if where == "warm pillow" else None))
        angle = float(np.degrees(np.linalg.norm(rotvec(self.mounts[-1]))))
        self.rows += [{"t0_s": t_off, "t1_s": tr.t, "kind": "off_head", "detail": where},
                      {"t0_s": tr.t - 4.0, "t1_s": tr.t, "kind": "remount", "angle_deg": angle}]
        if p.remount_bed_calibration:
            c0 = tr.t
            tr.hold(p.calib_still_s)
            self.nods.append((tr.t, p.nod_amplitude_deg * DEG, p.nod_period_s, p.nod_cycles))
            tr.hold(p.nod_cycles * p.nod_period_s + 10.0)
            self.rows.append({"t0_s": c0, "t1_s": tr.t, "kind": "bed_calibration"})
        self.quiet.append((t_off - 5.0, tr.t + 2.0))
        return rest

    def removal(self, tr: Trajectory, p, t_removal: float, t_end: float,
                rng: np.random.Generator, posture_t: list, posture_c: list) -> None:
        """Taken off at ``t_removal`` (the check-up), on a table until ``t_end``."""
        if tr.t < t_removal:
            tr.hold(t_removal - tr.t)
        self._taken_off(tr, "after removal")
        tr.move_to(table_pose(rng, p.table_face, 0.0), 5.0)
        tr.hold(t_end + 10 - tr.t)
        posture_t.append(t_removal), posture_c.append(POSTURES.index("off head"))
        self.off.append((t_removal, t_end + 10, None))
        self.quiet.append((t_removal - 5.0, t_end + 10))
        self.vibration.append((t_removal + 5.0, t_end + 10))
        self.rows.append({"t0_s": t_removal, "t1_s": t_end, "kind": "table"})


def _shift(pw: tuple | None, dt: float, default_value) -> tuple[np.ndarray, np.ndarray]:
    if pw is None:
        return np.array([dt]), np.array([default_value])
    return np.asarray(pw[0], dtype=np.float64) + dt, np.asarray(pw[1])


def prepend_pre_surgery(scene: _Scene, p, rng: np.random.Generator) -> _Scene:
    """Put ``p.pre_surgery_h`` before the ward scene (see :class:`PatientParams`): the sensor
    on a table, taped on ``p.surgery_min`` before the end of surgery (operating room:
    supine, head nearly still, small movements now and then), the last minute moved with
    the patient onto the bed (the ward scene starts at the bed calibration, head at the
    reference)."""
    t_pre = p.pre_surgery_h * 3600.0
    t_tape = max(0.0, t_pre - p.surgery_min * 60.0)
    tm = scene.temp_model
    or_head = qmul(_rot("z", rng.uniform(-180, 180)),
                   qmul(_rot("x", rng.normal(0, 4)), _rot("y", rng.normal(0, 3))))
    rows = []
    if t_tape > 0:
        tr = Trajectory(q_start=table_pose(rng, p.table_face, 0.0))
        tr.hold(t_tape)
        tr.move_to(qmul(or_head, scene.q_mount), 6.0)  # picked up and taped on
        tr.q = or_head
        rows.append({"t0_s": 0.0, "t1_s": t_tape, "kind": "table"})
    else:
        tr = Trajectory(q_start=or_head)
    t_on = tr.t
    transfer_s = min(60.0, 0.3 * (t_pre - t_on))
    tr.hold(t_pre - transfer_s - t_on)  # operating room
    tr.move_to([1.0, 0.0, 0.0, 0.0], transfer_s)  # onto the bed
    rows.append({"t0_s": t_on, "t1_s": t_pre, "kind": "operating_room"})
    fidget, t = [], t_on + 30.0
    while True:  # small head movements in the operating room, now and then
        t += rng.exponential(600.0)
        if t > t_pre - transfer_s - 20:
            break
        fidget.append((t, t + rng.uniform(3, 15)))
    fidget.append((t_pre - transfer_s, t_pre - 1.0))

    pre = tr.arrays()
    ward = scene.traj
    traj = (np.concatenate([pre[0], ward[0] + t_pre]), np.concatenate([pre[1], ward[1] + t_pre]),
            np.concatenate([pre[2], ward[2]]), np.concatenate([pre[3], ward[3]]),
            np.concatenate([pre[4], ward[4]]))

    def cat(first_t, first_v, pw, default):
        t_w, v_w = _shift(pw, t_pre, default)
        return np.concatenate([first_t, t_w]), np.concatenate([first_v, v_w])

    worn = STATUSES.index("worn")
    on_t, on_i = ([0.0, t_on], [-1, 0]) if t_tape > 0 else ([0.0], [0])
    events = scene.events.copy()
    events[["t0_s", "t1_s"]] += t_pre
    events = pd.concat([pd.DataFrame(rows, columns=events.columns), events], ignore_index=True)
    duration = scene.duration_s + t_pre
    n_knots = int(duration / 0.5) + 8
    knots = np.vstack([scene.micro_knots,
                       rng.normal(size=(max(0, n_knots - len(scene.micro_knots)), 3))])
    return _Scene(
        traj=traj, duration_s=duration, fs_hz=scene.fs_hz, t0_epoch=scene.t0_epoch - t_pre,
        q_mount=scene.q_mount, micro_knots=knots, micro_spacing_s=scene.micro_spacing_s,
        micro_amp_rad=cat([0.0], [0.5 * DEG], scene.micro_amp_rad, None),
        fidget_bouts=_merge(fidget + [(a + t_pre, b + t_pre) for a, b in scene.fidget_bouts]),
        nod=[(ts + t_pre, *rest) for ts, *rest in scene.nods()],
        walk_bouts=[(a + t_pre, b + t_pre) for a, b in scene.walk_bouts],
        temp_target=cat([0.0, t_on], [tm.room_c, tm.skin_c], scene.temp_target, None),
        temp_model=tm,
        temp_tau=cat([0.0, t_on], [tm.off_tau_s, tm.tau_s], scene.temp_tau, tm.tau_s),
        posture_times=cat([0.0, t_on], [POSTURES.index("off head"), 0], scene.posture_times,
                          None),
        events=events, kind=scene.kind, device_id=scene.device_id, params=scene.params,
        mounts=scene.mounts, mount_times=cat(on_t, on_i, scene.mount_times, 0),
        status_times=cat([0.0], [STATUSES.index("before surgery")], scene.status_times, worn),
        vibration_bouts=([(5.0, t_tape)] if t_tape > 5 else [])
        + [(a + t_pre, b + t_pre) for a, b in scene.vibration_bouts],
        vibration_g=p.table_vibration_g, physio=scene.physio,
    )
