"""The simulated post-DMEK patient day (:func:`simulate_patient`).

The first 24 h after DMEK: bed calibration, supine with small movements, turns to the
side, sleep, sitting up and walking, the 3 h check-up, being moved in the bed, the
sensor taped on the forehead with a mounting rotation. A real study day adds, when
asked (:class:`PatientParams`): the sensor on a table before surgery and taped on in the
operating room, spells off the head (face up on the pillow, cooling) with re-taping at a
new angle and a new bed calibration, and removal at the check-up with the sensor on a
table until it is read out (:mod:`eits.simulate.day`). A recording of several days has
every day its night (by clock hour), meals and toilet visits, and may show adherence that
declines over the days and a battery that runs out before the check-up.
"""

from __future__ import annotations

import dataclasses
import math
import os
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from eits.orientation.quaternion import qconj, qmul, rotvec
from eits.simulate.day import (
    DayStates,
    draw_mount,
    prepend_pre_surgery,
    set_interval,
    without_overlap,
)
from eits.simulate.errors import DEG, SensorErrors, TemperatureModel
from eits.simulate.physio import Physiology
from eits.simulate.scene import Trajectory, _device, _merge, _render, _rot, _Scene
from eits.simulate.truth import POSTURES, Simulation, truth_path_for

#: Where a sensor lies during an off-head spell (:attr:`PatientParams.off_head_spells`).
OFF_HEAD_PLACES = ("pillow", "warm pillow", "table")


@dataclass
class PatientParams:
    """Timing of a simulated post-DMEK day. Times in hours from the end of surgery.

    Attributes
    ----------
    duration_h : recording length after the end of surgery, h, when the sensor is not
        removed (``removal_h`` None); with ``removal_h`` the recording runs to
        ``removal_h + after_removal_h`` instead.
    fs_hz : nominal sample rate, Hz (> 0).
    start : local clock time at the end of surgery (ISO); the recording starts
        ``pre_surgery_h`` before it.
    mount_max_deg : the sensor's mounting rotation from the head frame, drawn between 3 deg
        and this, deg (also for every re-taping).
    calib_still_s : supine still window of the bed calibration, s (>= 30).
    nod_amplitude_deg, nod_cycles, nod_period_s : the slow nod about the ears after it.
    checkup_h, checkup_min : the check-up (sitting up, short walk), h and min.
    night_start_h, night_end_h : clock hours of the night (sleep, blanket).
    side_turns_per_h_day, side_turns_per_h_night : rate of head turns to a side.
    side_turn_deg : (min, max) turn angle, deg.
    side_turn_median_s : median duration of a turn (log-normal, seconds to hours).
    prone_prob : chance that a night-time turn is to prone instead.
    toilet_visits : walks to the toilet per day of wear (4-7 min, after the check-up,
        mostly in awake hours).
    meal_clock_h : clock hours of meals taken sitting up, every day.
    meal_min : default 20. Minutes of each meal sitting up (SUPER-DMEK allows 10 min out of
        position in every hour: a regimen patient eats within it).
    bed_moves : times the bed is wheeled and turned (heading change only).
    fidget_per_h_day, fidget_per_h_night : bouts of small head movements per hour.
    pre_surgery_h : default 0 (off). Recording time before the end of surgery, h: the
        sensor lies still on a table (flat, ``table_face``, room temperature, tiny table
        vibration) and is taped on ``surgery_min`` before the end of surgery (operating
        room: supine, head nearly still), then moved with the patient to the bed, where the
        bed calibration starts at the end of surgery. Status "before surgery" throughout.
    surgery_min : default 40. Minutes on the head in the operating room (>= 2; at most
        ``pre_surgery_h``: the rest of the pre-surgery time is on the table).
    removal_h : default None (off: worn to the end of the recording). Hours after the end
        of surgery the sensor is taken off at the check-up (status "after removal" from
        then on).
    after_removal_h : default 0. Hours the removed sensor lies still on a table (room
        temperature) until it is read out; needs ``removal_h``.
    table_face : default "random". How the sensor lies on the table: "up" (sensor z up),
        "down" or "random" (either, from the seed).
    table_vibration_g : default 0.0005. Rms accelerometer vibration on a table, g (no
        rotation).
    off_head_spells : default () (off). ((start_h, duration_h[, where]), ...) after the
        end of surgery: the sensor lies still ``where``: "pillow" (the default: face up,
        cooling to room temperature with :attr:`TemperatureModel.off_tau_s`), "warm
        pillow" (face up under the blanket, keeping ``skin_c - 1`` degC) or "table" (the
        bedside table: flat, room temperature, table vibration); it is then re-taped at a
        new random mount (3 deg to ``mount_max_deg``). Spells must lie after the first bed
        calibration and before the end of wear and not overlap other spells.
    still_sleep : default () (off). ((start_h, duration_h), ...) after the end of surgery:
        still supine sleep, with neither turns nor small movements (only breathing and the
        pulse move the head); the other events keep clear of it.
    living : default True. Breathing and the pulse move the head whenever the sensor is on
        it (:mod:`eits.simulate.physio`); False gives the perfectly still head of older
        simulations.
    breath_amp_deg, breath_hz, pulse_amp_deg : default None (drawn from the seed:
        0.02-0.3 deg log-uniform, 0.15-0.4 Hz, a tenth of the breathing amplitude). The
        breathing nod (peak, deg), its rate (Hz) and the pulse's peak rotation (deg).
    pillow_tilt_deg : default 8. Largest slant of the pillow under a face-up sensor, deg.
    remount_bed_calibration : default True. After each re-taping, a bed calibration as at
        the start (``calib_still_s`` supine still, then the nod).
    adherence_decline_per_day : default 0 (off). Adherence that declines over the days:
        on day ``d`` (from 0, counted from the end of surgery) the side-turn rate and the
        median length of a turn are multiplied by ``1 + a d (1 + cos(2 pi c / 24))``, ``c``
        the clock hour: on average ``1 + a d``, twice that around midnight and none of it
        at noon (patients keep their head position worst around midnight).
    battery_h : default None (off). Hours after the end of surgery the battery runs out:
        the recording stops then, before the removal and the check-up (``< wear_h``);
        what the patient does after it is not recorded (an event row "battery empty").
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
    pre_surgery_h: float = 0.0
    surgery_min: float = 40.0
    removal_h: float | None = None
    after_removal_h: float = 0.0
    table_face: str = "random"
    table_vibration_g: float = 0.0005
    off_head_spells: tuple = ()
    pillow_tilt_deg: float = 8.0
    remount_bed_calibration: bool = True
    still_sleep: tuple = ()
    living: bool = True
    breath_amp_deg: float | None = None
    breath_hz: float | None = None
    pulse_amp_deg: float | None = None
    meal_min: float = 20.0
    adherence_decline_per_day: float = 0.0
    battery_h: float | None = None

    def __post_init__(self):
        self.check()

    @property
    def wear_h(self) -> float:
        """Hours from the end of surgery to the end of wear (removal or end of recording)."""
        return self.duration_h if self.removal_h is None else float(self.removal_h)

    @property
    def days(self) -> int:
        """Days of wear from the end of surgery (a part day counts): meals and toilet
        visits are scheduled on each."""
        return max(1, math.ceil(self.wear_h / 24.0 - 1e-9))

    @property
    def recorded_h(self) -> float:
        """Hours after the end of surgery the recording runs (to the battery's end, else to
        the end of the time on the table after removal, else ``duration_h``)."""
        end = self.wear_h + (self.after_removal_h if self.removal_h is not None else 0.0)
        return end if self.battery_h is None else min(end, float(self.battery_h))

    @property
    def calib_s(self) -> float:
        """Length of a bed calibration (still window, nod, rest), s."""
        return self.calib_still_s + self.nod_cycles * self.nod_period_s + 10.0

    def check(self) -> None:
        """Raise ValueError naming the field when a value cannot be simulated."""
        def bad(name, why):
            raise ValueError(f"PatientParams.{name} = {getattr(self, name)!r}: {why}")

        for name in ("duration_h", "fs_hz", "surgery_min", "calib_still_s", "mount_max_deg",
                     "pre_surgery_h", "after_removal_h", "table_vibration_g", "pillow_tilt_deg",
                     "meal_min", "adherence_decline_per_day"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                bad(name, "must be a finite number")
        for name in ("duration_h", "fs_hz", "surgery_min", "calib_still_s"):
            if getattr(self, name) <= 0:
                bad(name, "must be > 0")
        for name in ("pre_surgery_h", "after_removal_h", "table_vibration_g", "pillow_tilt_deg",
                     "meal_min", "adherence_decline_per_day"):
            if getattr(self, name) < 0:
                bad(name, "must be >= 0")
        if not 1 <= self.meal_min <= 60:
            bad("meal_min", "must be 1 to 60 min (sitting up and lying down take seconds)")
        if self.mount_max_deg < 3:
            bad("mount_max_deg", "must be >= 3 deg (mounts are drawn from 3 deg up)")
        if 0 < self.pre_surgery_h * 60 < 2:
            bad("pre_surgery_h", "must be 0 (off) or at least 2 min")

        def ward_time(name):  # None, or hours after the end of surgery past the calibration
            v = getattr(self, name)
            if v is None:
                return False
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                bad(name, "must be None or a finite number of hours")
            if v * 3600 < self.calib_s + 120:
                bad(name, "must leave the bed calibration and 2 min of wear before it")
            return True

        if not ward_time("removal_h") and self.after_removal_h > 0:
            bad("after_removal_h", "needs removal_h (the time the sensor is taken off)")
        if ward_time("battery_h") and self.battery_h >= self.wear_h:
            bad("battery_h", f"must end before the removal or the end of wear "
                             f"({self.wear_h:g} h): a battery that outlasts the wear stops "
                             "nothing")
        if self.table_face not in ("up", "down", "random"):
            bad("table_face", 'must be "up", "down" or "random"')
        try:
            spells = [(float(x[0]), float(x[1]), str(x[2]) if len(x) > 2 else "pillow")
                      for x in self.off_head_spells]
            if any(len(x) not in (2, 3) for x in self.off_head_spells):
                raise ValueError
        except (TypeError, ValueError, IndexError):
            bad("off_head_spells", "must be a list of (start_h, duration_h[, where]) items")
        for a, b, where in spells:
            if not (math.isfinite(a) and math.isfinite(b)) or b <= 0:
                bad("off_head_spells", f"spell ({a}, {b}): duration must be > 0 h")
            if where not in OFF_HEAD_PLACES:
                bad("off_head_spells", f"spell ({a}, {b}, {where!r}): where must be one of "
                                       f"{', '.join(OFF_HEAD_PLACES)}")
        self.off_head_spells = tuple(spells)
        try:
            sleeps = [(float(a), float(b)) for a, b in self.still_sleep]
        except (TypeError, ValueError):
            bad("still_sleep", "must be a list of (start_h, duration_h) pairs")
        if any(not (math.isfinite(a) and math.isfinite(b)) or b <= 0 for a, b in sleeps):
            bad("still_sleep", "durations must be > 0 h")
        self.still_sleep = tuple(sleeps)
        for name in ("breath_amp_deg", "breath_hz", "pulse_amp_deg"):
            v = getattr(self, name)
            if v is not None and (isinstance(v, bool) or not isinstance(v, (int, float))
                                  or not math.isfinite(v) or v < 0):
                bad(name, "must be None (drawn) or a finite number >= 0")
        if self.breath_amp_deg is not None and self.breath_amp_deg > 2.0:
            bad("breath_amp_deg", "must be <= 2 deg (a breath nods the head by a fraction of a "
                                  "degree)")

    def physiology(self, rng: np.random.Generator) -> Physiology | None:
        """The breathing and pulse of this patient (None when not ``living``): the fixed
        values given here, the others drawn from ``rng``."""
        if not self.living:
            return None
        fixed = {k: getattr(self, k) for k in ("breath_amp_deg", "breath_hz", "pulse_amp_deg")
                 if getattr(self, k) is not None}
        return Physiology.draw(rng, **fixed)


def _heading(q_posture: np.ndarray, heading_deg: float) -> np.ndarray:
    return qmul(_rot("z", heading_deg), q_posture)


def _patient_scene(p: PatientParams, rng: np.random.Generator, device_id: int,
                   drng: np.random.Generator | None = None, seed: int = 0) -> _Scene:
    """The scene of a patient day. ``rng`` draws everything of the ordinary day, ``drng``
    the study-day states (so a day without them is the same as before they existed)."""
    drng = drng if drng is not None else np.random.default_rng(0)
    dur = p.wear_h * 3600.0  # end of wear, s after the end of surgery
    end = dur + p.after_removal_h * 3600.0 if p.removal_h is not None else dur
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
    calib_end = p.calib_s

    def add(t_start, t_len, kind, **detail):
        t_end = t_start + t_len
        if t_start < calib_end + 60 or t_end > dur - 60:
            return False
        for e in events:
            if t_start < e["t1_s"] + 30 and e["t0_s"] < t_end + 30:
                return False
        events.append({"t0_s": float(t_start), "t1_s": float(t_end), "kind": kind, **detail})
        return True

    for a_h, len_h, where in p.off_head_spells:  # first: the other events keep clear
        reserve = len_h * 3600 + (p.calib_s if p.remount_bed_calibration else 0.0) + 5.0
        if not add(a_h * 3600, reserve, "off_head", t_on_s=(a_h + len_h) * 3600,
                   where=where):
            raise ValueError(
                f"PatientParams.off_head_spells: spell ({a_h:g} h, {len_h:g} h) must start "
                f">= {(calib_end + 60) / 3600:.3f} h, end (with its re-taping and bed "
                f"calibration) <= {(dur - 60) / 3600:.3f} h and keep 30 s from other spells")
    for a_h, len_h in p.still_sleep:  # still supine sleep: nothing else happens in it
        if not add(a_h * 3600, len_h * 3600, "still_sleep"):
            raise ValueError(
                f"PatientParams.still_sleep: ({a_h:g} h, {len_h:g} h) must start >= "
                f"{(calib_end + 60) / 3600:.3f} h, end <= {(dur - 60) / 3600:.3f} h and keep "
                "30 s from off-head spells")
    add(p.checkup_h * 3600, p.checkup_min * 60, "checkup")
    add(dur - 20 * 60, 15 * 60, "checkup")
    for day_k in range(p.days):  # every day its meals and toilet visits
        for h in p.meal_clock_h:
            dt_h = (h - clock_h0) % 24 + 24 * day_k
            add(dt_h * 3600 + rng.uniform(-600, 600), p.meal_min * 60, "meal")
    n_toilet, attempts = 0, 0
    lo, hi = p.checkup_h * 3600 + 1800, dur - 3600
    while n_toilet < p.toilet_visits * p.days and attempts < 1000 * p.days and hi > lo:
        attempts += 1
        t = rng.uniform(lo, hi)
        if not is_night(t) or rng.random() < 0.15:
            n_toilet += add(t, rng.uniform(4, 7) * 60, "toilet")
    for i in range(p.bed_moves):
        t = (0.4 if i == 0 else rng.uniform(4, 20)) * 3600 * min(1.0, p.wear_h / 24)
        add(t, 60.0, "bed_move", heading_change_deg=float(rng.choice([-1, 1]) * rng.uniform(90,
                                                                                              180)))
    def lapse(t):  # adherence declining over the days, worst around midnight
        if not p.adherence_decline_per_day:
            return 1.0
        return 1.0 + p.adherence_decline_per_day * (t // 86400.0) * (
            1.0 + math.cos(2 * math.pi * clock(t) / 24.0))

    # side turns, by a thinned Poisson process
    t = calib_end + 120
    lapse_max = 1.0 + 2.0 * p.adherence_decline_per_day * (p.days - 1)
    rate_max = max(p.side_turns_per_h_day, p.side_turns_per_h_night) / 3600 * lapse_max
    while t < dur:
        t += rng.exponential(1 / rate_max)
        f = lapse(t)
        rate = (p.side_turns_per_h_night if is_night(t) else p.side_turns_per_h_day) / 3600 * f
        if rng.random() > rate / rate_max:
            continue
        length = float(np.clip(rng.lognormal(np.log(p.side_turn_median_s * f), 1.3), 5,
                               3 * 3600))
        night = is_night(t)
        if night and rng.random() < p.prone_prob:
            add(t, length, "prone", angle_deg=float(rng.uniform(150, 180)))
        else:
            side = rng.choice(["left", "right"])
            add(t, length, side, angle_deg=float(rng.uniform(*p.side_turn_deg)))
    events.sort(key=lambda e: e["t0_s"])

    # ------------------------------------------------------------ trajectory
    tm = TemperatureModel()
    tr = Trajectory()
    heading = 0.0
    posture_t, posture_c = [0.0], [0]
    upright: list[tuple[float, float]] = []
    walk, fidget = [], []
    # the day's states (ward time): mounts, status, off-head stretches, extra event rows
    day = DayStates(draw_mount(rng, p.mount_max_deg) if p.off_head_spells else None, calib_end)

    def supine_pose(g=rng):
        return qmul(_rot("x", g.normal(0, 3)), _rot("y", g.normal(0, 2)))

    tr.hold(p.calib_still_s)  # bed calibration: supine, still; identity = reference
    tr.hold(p.nod_cycles * p.nod_period_s + 10.0)  # nod (added as a micro rotation) + rest
    day.nods.insert(0, (p.calib_still_s, p.nod_amplitude_deg * DEG, p.nod_period_s,
                        p.nod_cycles))
    rest = supine_pose()
    tr.move_to(_heading(rest, heading), 3.0)
    for e in events:
        gap = e["t0_s"] - tr.t
        if gap > 0:
            tr.hold(gap)
        kind = e["kind"]
        if kind == "off_head":  # taken off, left on the pillow or table, re-taped
            rest = day.off_head_spell(tr, p, e["t_on_s"], heading, drng, posture_t, posture_c,
                                      where=e["where"], warm_c=tm.skin_c - 1.0)
            continue
        if kind == "still_sleep":  # lying still: the trajectory holds, no fidgets
            day.quiet.append((e["t0_s"], e["t1_s"]))
            continue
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
    removed = p.removal_h is not None
    if not removed and tr.t < dur + 10:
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
    tt = np.arange(0.0, dur + 60.0, 60.0)
    tv = tm.skin_c + tm.night_delta_c * np.array([is_night(x) for x in tt], dtype=float)
    for a_s, b_s in upright:
        tv[(tt >= a_s) & (tt < b_s)] += tm.upright_delta_c
    if not day.mounts:
        day.mounts.append(draw_mount(rng, p.mount_max_deg))
    temp_tau = None
    if removed:  # taken off at the check-up; on a table until read out
        day.removal(tr, p, dur, end, drng, posture_t, posture_c)
    if day.off:  # off the head: room temperature, approached with the off-head time constant
        tau = (np.array([0.0]), np.array([tm.tau_s]))  # (a warm pillow keeps its own level)
        target = (tt, tv)
        for a_s, b_s, warm_c in day.off:
            target = set_interval(*target, a_s, b_s, tm.room_c if warm_c is None else warm_c)
            tau = set_interval(*tau, a_s, b_s, tm.off_tau_s if warm_c is None else tm.tau_s)
        (tt, tv), temp_tau = target, tau
    if day.quiet:
        fidget = without_overlap(_merge(fidget), day.quiet)
    rows = day.rows + [e for e in events if e["kind"] != "off_head"]  # spells: own rows
    if p.battery_h is not None:  # the recording stops: nothing after it is recorded
        end_rec = p.battery_h * 3600.0
        rows = [r for r in rows if r["t0_s"] < end_rec]
        rows.append({"t0_s": end_rec, "t1_s": end, "kind": "battery empty"})
        end = end_rec
    events_df = pd.DataFrame(rows, columns=["t0_s", "t1_s", "kind", "angle_deg",
                                            "heading_change_deg", "detail"])
    events_df = events_df.sort_values("t0_s", kind="stable").reset_index(drop=True)
    scene = _Scene(
        traj=tr.arrays(), duration_s=end, fs_hz=p.fs_hz, t0_epoch=t0_epoch,
        q_mount=day.mounts[0],
        micro_knots=rng.normal(size=(int(end / 0.5) + 8, 3)), micro_spacing_s=0.5,
        micro_amp_rad=(amp_t, amp_v), fidget_bouts=_merge(fidget), nod=day.nods,
        walk_bouts=_merge(walk),
        temp_target=(tt, tv), temp_model=tm,
        posture_times=(np.asarray(posture_t), np.asarray(posture_c)), events=events_df,
        kind="patient", device_id=device_id, params=asdict(p), temp_tau=temp_tau,
        mounts=np.asarray(day.mounts), vibration_bouts=day.vibration,
        vibration_g=p.table_vibration_g, physio=p.physiology(np.random.default_rng([seed, 2])),
    )
    if scene.physio is not None:
        scene.params["physiology"] = asdict(scene.physio)
    if len(day.mount_t) > 1:
        scene.mount_times = (np.asarray(day.mount_t), np.asarray(day.mount_i))
        scene.status_times = (np.asarray(day.status_t), np.asarray(day.status_c))
    if p.pre_surgery_h > 0:
        scene = prepend_pre_surgery(scene, p, drng)
    return scene


def _patient_setup(params: PatientParams | None, errors: SensorErrors | None, seed: int,
                   device_id: int) -> tuple[np.random.Generator, SensorErrors, _Scene]:
    """The generator, the sensor's errors and the scene of a patient (its draws, in order)."""
    rng = np.random.default_rng(seed)
    params = params or PatientParams()
    params.check()
    errors = errors or SensorErrors.random(rng)
    return rng, errors, _patient_scene(params, rng, device_id,
                                       np.random.default_rng([seed, 1]), seed)


def simulate_patient(
    params: PatientParams | None = None,
    errors: SensorErrors | None = None,
    *,
    seed: int = 0,
    device_id: int = 0x5B0001,
    keep_full: bool = False,
    truth_fs_hz: float = 10.0,
    gyroscope: bool = True,
) -> Simulation:
    """Simulate a patient's first 24 h (or days) after DMEK (see the module docstring).

    Parameters
    ----------
    params : PatientParams
        Timing; default 24 h at 200 Hz, worn throughout.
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
    gyroscope : bool
        False: an AX6 with its gyroscope off (the same head, only the accelerometer
        recorded; written as a 3-axis file).
    """
    rng, errors, scene = _patient_setup(params, errors, seed, device_id)
    sim = _render(scene, errors, rng, keep_full, truth_fs_hz)
    if not gyroscope:
        rec = sim.recording
        sim.recording = rec.replace(gyr_dps=None, device=dataclasses.replace(
            rec.device, gyr_range_dps=None))
    return sim


def write_patient(path: str | os.PathLike, params: PatientParams | None = None,
                  errors: SensorErrors | None = None, *, seed: int = 0,
                  device_id: int = 0x5B0001, truth_fs_hz: float = 10.0,
                  owned: str | None = None) -> tuple[Path, Path]:
    """:func:`simulate_patient` written straight to ``path`` (.cwa) and its truth beside
    it, a chunk of samples at a time: byte for byte the files of
    ``write_simulation(simulate_patient(...), path)``, without the recording in memory (33
    bytes a sample: 2.6 GB for the AX6's 79.4 M samples). Written atomically, as
    :func:`eits.simulate.write_simulation` writes (``owned``: its manifest group); the
    caller checks first that both files may be written. Returns their paths."""
    return _write_patient(path, params, errors, seed=seed, device_id=device_id,
                          truth_fs_hz=truth_fs_hz, owned=owned)[:2]


def _write_patient(path, params, errors, *, seed, device_id, truth_fs_hz=10.0,
                   owned=None) -> tuple[Path, Path, Simulation]:
    """:func:`write_patient`, and the simulation written (its truth; no recording)."""
    from eits import fsutil
    from eits.io.cwa_write import CwaWriter

    rng, errors, scene = _patient_setup(params, errors, seed, device_id)
    path = Path(path)
    with fsutil.atomic_path(path, suffix=".cwa.tmp", owned=owned) as tmp, \
            CwaWriter(tmp, _device(scene, 0)) as writer:
        sim = _render(scene, errors, rng, False, truth_fs_hz, writer=writer)
    truth = truth_path_for(path)
    with fsutil.atomic_path(truth, suffix=".tmp", owned=owned) as tmp:
        sim.truth.save(tmp)
    return path, truth, sim
