"""The cube calibration recording (thesis section 3.1), simulated.

The cube is turned by hand following a protocol of :mod:`eits.calibration.protocol`
(default the thesis one, :data:`eits.calibration.THESIS_PROTOCOL`: 360 deg about z and
back, 90 deg about y and back, 90 deg about x and back; or e.g. ``"full_turns"``) with
still pauses; optionally followed by the cube resting on each of its six faces.
"""

from __future__ import annotations

import numpy as np

from eits.calibration import CUBE_PROTOCOL, THESIS_PROTOCOL, parse_protocol
from eits.orientation.quaternion import qmul
from eits.simulate.errors import DEG, SensorErrors, TemperatureModel
from eits.simulate.scene import Trajectory, _flat_scene, _render, _rot
from eits.simulate.truth import Simulation

#: The turns of the default simulated cube recording: the thesis protocol as (axis, angle)
#: pairs (the calibration's definition; kept for old callers).
CUBE_ROTATIONS = CUBE_PROTOCOL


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
    protocol=None,
    rate_jitter: float = 0.0,
) -> Simulation:
    """The cube calibration recording (thesis 3.1), turned by hand.

    Starting position: sensor z up. Each turn of ``protocol`` (default
    :data:`eits.calibration.THESIS_PROTOCOL`: 360 about z, then back; 90 about y and
    back; 90 about x and back; any value :func:`eits.calibration.parse_protocol`
    accepts, e.g. ``"full_turns"``) is a turn about the sensor axis by the declared
    angle, of uneven rate, lasting 3-8 s per 180 deg (at least 3-8 s), turned by hand: the turn
    overshoots or undershoots by ``N(0, angle_error_deg)`` (``hand_angle_deg`` in the
    events) and the hand then sets the cube down on its face or its mark, so the net
    rotation between the still pauses (5-10 s) is the nominal ``angle_deg``. With
    ``six_faces`` the cube then rests 10 s on each face, so the accelerometer sees
    +-1 g on every axis (an extension of the thesis protocol that lets the
    accelerometer be calibrated from the same recording). The events table holds the
    true angle of each turn.

    ``rate_jitter`` (0 to 0.9, default 0: one smooth stroke per turn, the output of
    earlier versions) makes the rate uneven: each turn is made in 2 to 4 strokes (as a
    hand regrasping the cube), whose angles and durations vary by up to
    ``+-rate_jitter`` relative to equal shares, with 0-0.4 s stops in between (shorter
    than any still pause).
    """
    if not 0.0 <= rate_jitter <= 0.9:
        raise ValueError(f"simulate_cube: rate_jitter must be 0 to 0.9, found {rate_jitter!r}")
    turns = [(t.axis, t.angle_deg) for t in parse_protocol(
        THESIS_PROTOCOL if protocol is None else protocol, "simulate_cube protocol")]
    rng = np.random.default_rng(seed)
    errors = errors or SensorErrors.random(rng)
    tr = Trajectory()
    events = []
    tr.hold(rng.uniform(15, 20))
    nominal = np.array([1.0, 0.0, 0.0, 0.0])
    for axis, angle in turns:
        hand_angle = angle + rng.normal(0, angle_error_deg)
        d = np.zeros(3)
        d["xyz".index(axis)] = hand_angle * DEG
        length = rng.uniform(3, 8) * max(1, round(abs(angle) / 180))
        t0 = tr.t
        if rate_jitter == 0:
            tr.move(d, length, wobble=rng.uniform(-0.08, 0.08))
        else:
            _strokes(tr, d, length, rate_jitter, rng)
        events.append({"t0_s": t0, "t1_s": tr.t, "kind": "rotation", "axis": axis,
                       "angle_deg": float(angle), "hand_angle_deg": float(hand_angle)})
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
                        TemperatureModel(room_c=23.0, skin_c=23.0),
                        {"seed": seed, "six_faces": six_faces, "rate_jitter": rate_jitter,
                         "protocol": [list(t) for t in turns]})
    return _render(scene, errors, rng, keep_full, 50.0)


def _strokes(tr: Trajectory, delta_rad: np.ndarray, length_s: float, jitter: float,
             rng: np.random.Generator) -> None:
    """One turn made in 2-4 strokes of uneven angle and duration, with short stops."""
    k = int(rng.integers(2, 5))
    share = 1 + jitter * rng.uniform(-1, 1, k)
    dur = 1 + jitter * rng.uniform(-1, 1, k)
    share, dur = share / share.sum(), dur / dur.sum() * length_s
    for i in range(k):
        tr.move(delta_rad * share[i], dur[i], wobble=rng.uniform(-0.08, 0.08))
        if i < k - 1:
            tr.hold(rng.uniform(0.0, 0.4))
