"""The simulated post-DMEK patient day (:func:`simulate_patient`).

The first 24 h after DMEK: bed calibration, supine with small movements, turns to the
side, sleep, sitting up and walking, the 3 h check-up, being moved in the bed, the
sensor taped on the forehead with a mounting rotation.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
import pandas as pd

from eits.orientation.quaternion import from_rotvec, qconj, qmul, rotvec
from eits.simulate.errors import DEG, SensorErrors, TemperatureModel
from eits.simulate.scene import Trajectory, _merge, _render, _rot, _Scene
from eits.simulate.truth import POSTURES, Simulation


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
