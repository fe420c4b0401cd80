"""The bench recording of the thesis (section 3.2), simulated: 5 min still in the known
starting position every hour, handled in between."""

from __future__ import annotations

import numpy as np

from eits.orientation.quaternion import from_rotvec
from eits.simulate.errors import SensorErrors, TemperatureModel
from eits.simulate.scene import Trajectory, _flat_scene, _render
from eits.simulate.truth import Simulation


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
