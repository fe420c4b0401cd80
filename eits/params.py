"""The parameters of one run: every step's parameter dataclass in one object.

:class:`PipelineParams` is passed to every step and to every comparison
(:mod:`eits.chain`, :mod:`eits.pipeline`, :mod:`eits.compare`), so a parameter set for a
run reaches all of them. :meth:`PipelineParams.from_dict` builds it from a nested mapping
(``{"drift": {"outlier_dps": 0.05}, "drift_model": "nmni"}``) or dotted keys
(``{"drift.outlier_dps": 0.05}``); a misspelt name raises :class:`KeyError` naming it and
the known names, as vqf's parameter handling does. The night window comes from the
patient's registry entry (:meth:`PipelineParams.for_patient`).
"""

from __future__ import annotations

import dataclasses
import math
import typing
from dataclasses import dataclass, fields, is_dataclass

from eits._strict import typed
from eits.calibration.freeliving import FreeLivingParams
from eits.drift import MODELS, DriftParams
from eits.faults import FaultParams
from eits.frames import FrameParams, RemountParams
from eits.io.cwa import ReadParams
from eits.micromotion import MicroMotionParams
from eits.ondisk import ChunkParams
from eits.orientation.offline import OfflineParams
from eits.posture import PostureParams
from eits.stationary import StationaryParams

ORIENTATION_METHODS = ("madgwick", "offline")


@dataclass(frozen=True)
class PipelineParams:
    """Parameters of a run (see the module docstring).

    Attributes
    ----------
    read, faults, freeliving, frames, remount, stationary, drift, offline, micromotion,
    posture, chunk : each step's parameter dataclass, with its documented defaults: the
        reader's tolerances (:class:`eits.io.cwa.ReadParams`), the sensor faults, the
        accelerometer from the recording (:class:`eits.calibration.freeliving.
        FreeLivingParams`), the bed calibration and the re-tapings' mounts, the still
        periods, the drift models, the default orientation estimator
        (:class:`eits.orientation.offline.OfflineParams`), the micro-motion and the posture
        figures with the worn window (``posture.wear``), and the chunks of the steps that
        run in chunks (:class:`eits.ondisk.ChunkParams`; 0 h: the whole recording in memory).
    drift_model : str, default "temperature_interp"
        The bias model the report uses (see :mod:`eits.drift`; chosen on the simulated
        benchmarks, where it has the smallest heading error).
    orientation : str, default "offline"
        Orientation estimator: "offline" (forward-backward, :mod:`eits.orientation.offline`;
        on the four BROAD trials with optical truth inclination 0.256 deg and heading
        2.11 deg RMSE against VQF offline's 0.257 / 2.12 and Madgwick's 0.99 / 2.21, and on
        simulated patients a third of Madgwick's tilt error) or "madgwick" (the thesis's
        filter, gain ``beta``).
    beta : float, default 0.033
        Madgwick gain, rad/s (ahrs default).
    epoch_s : float, default 1.0
        Posture epoch, s.
    allow_uncalibrated : bool, default False
        Go on without a sensor calibration file (the report shows a warning).
    array_rate_hz : float, default 10.0
        Rate of the signals kept in the cache for the report's figures, Hz (the figures
        span hours; 10 Hz is finer than any plot shows).
    array_max_rows : int, default 1000000
        At most this many rows of those signals (27.8 h at 10 Hz), and of the model
        comparison's stored error series: a longer recording keeps them at a lower rate,
        so what a page loads does not grow with the wear (a figure of days is a few
        thousand pixels wide).
    gravity_step_s : float, default 0.25
        Without a gyroscope (an AX3): an epoch's angular speed is how fast gravity's
        direction turns between consecutive means over this long, s
        (:func:`eits.epochs.gravity_speed_dps`; shorter steps see quicker motion, and more of
        the accelerometer's noise).
    """

    read: ReadParams = ReadParams()
    faults: FaultParams = FaultParams()
    freeliving: FreeLivingParams = FreeLivingParams()
    frames: FrameParams = FrameParams()
    remount: RemountParams = RemountParams()
    stationary: StationaryParams = StationaryParams()
    drift: DriftParams = DriftParams()
    offline: OfflineParams = OfflineParams()
    micromotion: MicroMotionParams = MicroMotionParams()
    posture: PostureParams = PostureParams()
    chunk: ChunkParams = ChunkParams()
    drift_model: str = "temperature_interp"
    orientation: str = "offline"
    beta: float = 0.033
    epoch_s: float = 1.0
    allow_uncalibrated: bool = False
    array_rate_hz: float = 10.0
    array_max_rows: int = 1_000_000
    gravity_step_s: float = 0.25

    def __post_init__(self):
        if self.drift_model not in MODELS:
            raise KeyError(f"drift_model '{self.drift_model}': choose one of "
                           f"{', '.join(MODELS)}")
        if self.orientation not in ORIENTATION_METHODS:
            raise KeyError(f"orientation '{self.orientation}': choose one of "
                           f"{', '.join(ORIENTATION_METHODS)}")
        if not 0.1 <= self.epoch_s <= 3600:
            raise ValueError(f"epoch_s = {self.epoch_s!r}: an epoch is 0.1 to 3600 s")
        if not self.array_max_rows >= 1000:
            raise ValueError(f"array_max_rows = {self.array_max_rows!r}: must be at least 1000")
        if not 0 < self.array_rate_hz <= 1000:
            raise ValueError(f"array_rate_hz = {self.array_rate_hz!r}: must be > 0 and at most "
                             "1000 Hz")
        for name, v in _numeric_leaves(self):  # one rule for every number of the tree
            if not math.isfinite(v):
                raise ValueError(f"{name} = {v!r}: must be a finite number")
            if v < 0 and name not in SIGNED:
                raise ValueError(f"{name} = {v!r}: must not be negative")
            if v == 0 and name.endswith(POSITIVE_SUFFIXES):
                raise ValueError(f"{name} = {v!r}: a window, rate or duration must be > 0")

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, d: dict | None) -> PipelineParams:
        """Build from a nested or dotted mapping; unknown names raise KeyError."""
        return _build(cls, _nest(d or {}), "PipelineParams")

    @classmethod
    def from_assignments(cls, items) -> PipelineParams | None:
        """From ``NAME=VALUE`` texts (``eits report --set``, ``eits study --set``, ``make
        report SET=...``): a dotted name, a value read as JSON, else as text; None for
        none. A malformed item raises ValueError, an unknown name KeyError."""
        import json

        d = {}
        for item in items:
            key, sep, value = str(item).partition("=")
            if not sep or not key:
                raise ValueError(f"--set {item}: expected NAME=VALUE")
            try:
                d[key] = json.loads(value)
            except json.JSONDecodeError:
                d[key] = value
        return cls.from_dict(d) if d else None

    def replace(self, **changes) -> PipelineParams:
        """A copy with ``changes`` (nested dicts or dotted keys as in :meth:`from_dict`)."""
        return _build(type(self), _merge(self.to_dict(), _nest(changes)), "PipelineParams")

    def for_patient(self, entry) -> PipelineParams:
        """These parameters with the patient's night window (registry ``night``)."""
        night = tuple(getattr(entry, "night", None) or self.posture.night)
        return dataclasses.replace(self, posture=dataclasses.replace(self.posture, night=night))

    def rows(self) -> list[tuple[str, str]]:
        """(name, value) rows, dotted names, for the provenance table."""
        out = []

        def walk(prefix, obj):
            for f in fields(obj):
                v = getattr(obj, f.name)
                if is_dataclass(v):
                    walk(f"{prefix}{f.name}.", v)
                else:
                    out.append((f"{prefix}{f.name}", _fmt(v)))
        walk("", self)
        return out


#: Settings that may be negative (a temperature, a direction's component); every other
#: number of the tree is >= 0 (a threshold, a count, a time), and those whose names end
#: in :data:`POSITIVE_SUFFIXES` (windows, rates) > 0 (a smoothing or search of 0 s is off).
SIGNED = frozenset({"faults.temp_range_c", "posture.wear.head_down_up_y"})
POSITIVE_SUFFIXES = ("window_s", "_hz", "hop_s")


def _numeric_leaves(obj, prefix: str = ""):
    """(dotted name, number) of every numeric setting below ``obj`` (tuples item by item;
    flags are not numbers)."""
    for f in fields(obj):
        v = getattr(obj, f.name)
        name = f"{prefix}{f.name}"
        if is_dataclass(v):
            yield from _numeric_leaves(v, f"{name}.")
        for x in (v if isinstance(v, tuple) else (v,)):
            if isinstance(x, int | float) and not isinstance(x, bool):
                yield name, float(x)


def _fmt(v) -> str:
    if isinstance(v, float):
        return f"{v:g}"
    if isinstance(v, tuple | list):
        return ", ".join(_fmt(x) for x in v)
    return str(v)


def _nest(d: dict) -> dict:
    out: dict = {}
    for k, v in d.items():
        parts = str(k).split(".")
        cur = out
        for p in parts[:-1]:
            cur = cur.setdefault(p, {})
            if not isinstance(cur, dict):
                raise KeyError(f"parameter '{k}': '{p}' is not a group of parameters")
        if isinstance(v, dict) and isinstance(cur.get(parts[-1]), dict):
            cur[parts[-1]].update(v)
        else:
            cur[parts[-1]] = v
    return out


def _merge(base: dict, changes: dict) -> dict:
    out = dict(base)
    for k, v in changes.items():
        if isinstance(v, dict) and isinstance(out.get(k), dict):
            out[k] = _merge(out[k], v)
        else:
            out[k] = v
    return out


def _build(cls, d: dict, where: str):
    hints = typing.get_type_hints(cls)
    names = {f.name for f in fields(cls)}
    bad = set(d) - names
    if bad:
        raise KeyError(f"{where}: unknown parameter(s) {sorted(bad)}; known: {sorted(names)}")
    kwargs = {}
    for f in fields(cls):
        if f.name not in d:
            continue
        v, hint = d[f.name], hints[f.name]
        if is_dataclass(hint):
            if not isinstance(v, dict):
                if isinstance(v, hint):
                    kwargs[f.name] = v
                    continue
                raise KeyError(f"{where}.{f.name}: expected a group of parameters, found {v!r}")
            v = _build(hint, v, f"{where}.{f.name}")
        else:
            v = typed(f"{where}.{f.name}", v, getattr(cls, f.name, None))
        kwargs[f.name] = v
    return cls(**kwargs)
