"""Owned by the calibration engineer from here on.

The cube calibration recording of the thesis (section 3.1), simulated.

The cube is turned by hand following :data:`eits.calibration.CUBE_PROTOCOL` (360 deg
about z and back, 90 deg about y and back, 90 deg about x and back) with still pauses;
optionally followed by the cube resting on each of its six faces.
"""

from __future__ import annotations

import numpy as np

from eits.calibration import CUBE_PROTOCOL
from eits.orientation.quaternion import qmul
from eits.simulate.errors import DEG, SensorErrors, TemperatureModel
from eits.simulate.scene import Trajectory, _flat_scene, _render, _rot
from eits.simulate.truth import Simulation

#: The turns of the simulated cube recording: the calibration's protocol (one definition).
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
) -> Simulation:
    """The cube calibration recording (thesis 3.1), turned by hand.

    Starting position: sensor z up. Each of :data:`CUBE_ROTATIONS` (that is
    :data:`eits.calibration.CUBE_PROTOCOL`) is a turn about the sensor axis (so 360
    about z, then back; 90 about y and back; 90 about x and back), of uneven rate,
    lasting 3-8 s (16 s for 360), turned by hand: the turn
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
