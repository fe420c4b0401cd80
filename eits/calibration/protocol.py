"""The cube protocol as data: the sequence of turns a calibration recording follows.

A protocol is a tuple of :class:`Turn`: a turn about one sensor axis by a declared angle,
in order, with still pauses in between. The sign of a declared angle is relative: the
first turn about an axis may be made either way (its measured direction fixes the
sense of that axis for the recording), every later turn about the same axis must then
turn the way its sign says relative to the first (a turn "back" has the opposite sign).

Named protocols
---------------
``"thesis"`` (:data:`THESIS_PROTOCOL`, the default)
    Thesis section 3.1: 360 deg about z and back, 90 deg about y and back, 90 deg about
    x and back.
``"full_turns"`` (:data:`FULL_TURNS_PROTOCOL`)
    360 deg about every axis, each turned back: the thesis discussion asks that "the
    calibration values should be determined with the same angles used for every axis".

Any other sequence can be declared in the registry as a list of ``[axis, angle_deg]``
pairs (e.g. ``[["z", 360], ["z", -360], ["x", 360], ["x", -360], ["y", 360], ["y", -360]]``).
Every axis needs at least one turn (the gain and the sensitivity matrix need all three).
"""

from __future__ import annotations

import json
from dataclasses import dataclass

from eits.calibration.validate import CalibrationError


@dataclass(frozen=True)
class Turn:
    """One turn of the protocol.

    Attributes
    ----------
    axis : str
        The sensor axis turned about: "x", "y" or "z".
    angle_deg : float
        Declared angle, deg; the sign is relative to the first turn about the same axis
        (see the module docstring). Between 10 and 1080 deg in magnitude.
    """

    axis: str
    angle_deg: float

    def __post_init__(self):
        if self.axis not in ("x", "y", "z"):
            raise CalibrationError(f"turn axis must be 'x', 'y' or 'z', found {self.axis!r}")
        a = float(self.angle_deg)
        if not (10.0 <= abs(a) <= 1080.0):
            raise CalibrationError(
                f"turn angle must be 10 to 1080 deg in magnitude, found {self.angle_deg!r}")
        object.__setattr__(self, "angle_deg", a)

    def label(self, index: int) -> str:
        """``"turn 3 (y, declared +90 deg)"``, with ``index`` counted from 0."""
        return f"turn {index + 1} ({self.axis}, declared {self.angle_deg:+.0f} deg)"


#: Thesis section 3.1: 360 deg about z and back, 90 deg about y and back, 90 about x and back.
THESIS_PROTOCOL = (Turn("z", 360.0), Turn("z", -360.0), Turn("y", 90.0), Turn("y", -90.0),
                   Turn("x", 90.0), Turn("x", -90.0))
#: The same angle for every axis (thesis discussion): 360 deg about z, y and x, each back.
FULL_TURNS_PROTOCOL = (Turn("z", 360.0), Turn("z", -360.0), Turn("y", 360.0),
                       Turn("y", -360.0), Turn("x", 360.0), Turn("x", -360.0))
#: The named protocols :func:`parse_protocol` accepts.
PROTOCOLS = {"thesis": THESIS_PROTOCOL, "full_turns": FULL_TURNS_PROTOCOL}
#: Old name: the thesis sequence as (axis, angle) pairs.
CUBE_PROTOCOL = tuple((t.axis, t.angle_deg) for t in THESIS_PROTOCOL)


def parse_protocol(value, where: str = "protocol") -> tuple[Turn, ...]:
    """A protocol from a name, a sequence of ``(axis, angle_deg)`` pairs or of :class:`Turn`.

    Parameters
    ----------
    value : str or sequence
        ``"thesis"``, ``"full_turns"``, or e.g. ``[["z", 360], ["z", -360], ...]`` (also
        as JSON text, as a command line passes it).
    where : str
        Where the value came from (a registry key, a notebook parameter), for the error.

    Returns
    -------
    tuple of Turn

    Raises
    ------
    CalibrationError
        An unknown name, a malformed pair, a bad axis or angle, or an axis without a
        turn; the message names ``where``, the entry and the fix.
    """
    if isinstance(value, str) and value.strip().startswith("["):  # a list as text (CLI)
        try:
            value = json.loads(value)
        except json.JSONDecodeError as exc:
            raise CalibrationError(f"{where}: {value!r} is not a list of [axis, angle_deg] "
                                   f"pairs: {exc}") from None
    if isinstance(value, str):
        key = value.strip().lower()
        if key not in PROTOCOLS:
            raise CalibrationError(
                f"{where}: unknown protocol {value!r}; use one of {sorted(PROTOCOLS)} or a list "
                "of [axis, angle_deg] pairs like [[\"z\", 360], [\"z\", -360], ...]")
        return PROTOCOLS[key]
    try:
        items = list(value)
    except TypeError:
        raise CalibrationError(f"{where}: a protocol is a name or a list of [axis, angle_deg] "
                               f"pairs, found {value!r}") from None
    if not items:
        raise CalibrationError(f"{where}: the protocol is empty; give at least one turn about "
                               "each of x, y and z")
    turns = []
    for i, item in enumerate(items):
        if isinstance(item, Turn):
            turns.append(item)
            continue
        if isinstance(item, str) or not hasattr(item, "__len__") or len(item) != 2:
            raise CalibrationError(f"{where}: entry {i + 1} must be a pair [axis, angle_deg] "
                                   f"like [\"z\", 360], found {item!r}")
        axis, angle = item
        try:
            angle = float(angle)
        except (TypeError, ValueError):
            raise CalibrationError(f"{where}: entry {i + 1} {item!r}: the angle must be a number "
                                   "of degrees") from None
        try:
            turns.append(Turn(str(axis).lower() if isinstance(axis, str) else axis, angle))
        except CalibrationError as exc:
            raise CalibrationError(f"{where}: entry {i + 1} {item!r}: {exc}") from None
    missing = [a for a in "xyz" if not any(t.axis == a for t in turns)]
    if missing:
        raise CalibrationError(f"{where}: no turn about {', '.join(missing)}; the gains and "
                               "the sensitivity matrix need at least one turn about every axis")
    return tuple(turns)


def protocol_name(protocol) -> str:
    """The protocol's name if it is a named one (``"thesis"``, ``"full_turns"``), else "custom"."""
    turns = parse_protocol(protocol)
    for name, p in PROTOCOLS.items():
        if p == turns:
            return name
    return "custom"


def describe(protocol) -> str:
    """One line for reports: the name and the turns."""
    turns = parse_protocol(protocol)
    return (f"{protocol_name(turns)} (" + ", ".join(f"{t.axis} {t.angle_deg:+g} deg"
                                                      for t in turns) + ")")
