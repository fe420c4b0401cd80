"""Patient, bench and sensor registry (``data/patients.toml``), validated on load.

Every entry is checked when the registry loads and nothing is coerced: an unknown key,
a missing required key, a value of the wrong type, a bad id, a bad time or a missing
file gives one :class:`ConfigError` naming the registry file, the entry, the key, the
value and the fix. Every key, its type, unit and default is documented in
``docs/registry.md`` and in the docstrings of :class:`SensorEntry`,
:class:`PatientEntry` and :class:`BenchEntry`.

Ids
---
Patient and bench ids name folders (``data/interim/<id>/``, ``reports/<id>/``), so
they follow one pattern, :data:`ID_PATTERN` = ``^[A-Za-z0-9_-][A-Za-z0-9._-]{0,63}$``:
1 to 64 ASCII letters, digits, ``-``, ``_`` and ``.``, not starting with ``.``; no
spaces, no path separators, no other characters (so never ``.``, ``..`` or
``../raw``). Patient and bench ids must differ from each other. Sensor ids are the
device ids of the ``.cwa`` header (``eits info file.cwa``): decimal integers, written
as quoted table keys (``[sensors."5963777"]``). :func:`check_id` applies the rule to
an id given on the command line.

Times
-----
Clock times are the sensor's local clock, without a time zone: ISO 8601
``YYYY-MM-DDTHH:MM[:SS]`` strings (``"2026-03-02T11:30:00"``) or TOML local
date-times (``2026-03-02T11:30:00`` unquoted). Day-first or month-first dates
(``"02/03/2026"``) and time-zone offsets (``Z``, ``+01:00``) are refused.

Paths
-----
Paths in the registry are relative to the registry's root (the folder above
``data/``, :attr:`Registry.root`); :meth:`Registry.relative` gives the form to show
in reports and metadata, never an absolute path.
"""

from __future__ import annotations

import datetime as dt
import json
import math
import os
import re
import tomllib
from dataclasses import dataclass, field, fields
from pathlib import Path

import pandas as pd

REPO_ROOT = Path(__file__).resolve().parent.parent
#: The registry; ``EITS_REGISTRY`` points elsewhere (tests, a study folder). Data, sensor
#: files and the cache live beside it: ``<root>/data/raw``, ``/sensors``, ``/interim``.
DEFAULT_REGISTRY = Path(os.environ.get("EITS_REGISTRY", REPO_ROOT / "data" / "patients.toml"))

#: The pattern of patient and bench ids (see the module docstring).
ID_PATTERN = r"^[A-Za-z0-9_-][A-Za-z0-9._-]{0,63}$"
#: The pattern of sensor (device) ids: a decimal integer.
SENSOR_ID_PATTERN = r"^[0-9]{1,10}$"
_ID_RE = re.compile(ID_PATTERN[1:-1])
_SENSOR_RE = re.compile(SENSOR_ID_PATTERN[1:-1])
_COVARIATE_RE = re.compile(r"[A-Za-z_][A-Za-z0-9_]{0,63}")
_CLOCK_RE = re.compile(r"([01][0-9]|2[0-3]):[0-5][0-9]")
_DATETIME_RE = re.compile(
    r"(\d{4})-(\d{2})-(\d{2})[T ](\d{2}):(\d{2})(?::(\d{2})(?:\.(\d{1,9}))?)?")
_ZONE_RE = re.compile(r"\d{4}-\d{2}-\d{2}[T ]\d{2}:\d{2}(?::\d{2}(?:\.\d+)?)?"
                      r"\s*(?:[Zz]|[+-]\d{2}(?::?\d{2})?|UTC|GMT)")
_AGE_BAND_RE = re.compile(r"(\d{1,3})-(\d{1,3})|(\d{1,3})\+")

#: Named cube calibration protocols: (axis, angle_deg) turns in the order recorded. The
#: thesis protocol (sec. 3.1): a full turn about z and back, then a quarter turn about y
#: and back and about x and back. ``full_turns``: a full turn about each axis and back.
#: (``eits.calibration.protocol`` defines the same names.)
CUBE_PROTOCOLS: dict[str, tuple[tuple[str, float], ...]] = {
    "thesis": (("z", 360.0), ("z", -360.0), ("y", 90.0), ("y", -90.0),
               ("x", 90.0), ("x", -90.0)),
    "full_turns": (("z", 360.0), ("z", -360.0), ("y", 360.0), ("y", -360.0),
                   ("x", 360.0), ("x", -360.0)),
}
#: The sensor is assumed removed this long after the end of surgery when the registry
#: gives no ``sensor_removed`` (the 24 h check-up).
DEFAULT_WEAR_H = 24.0

_ISO_HINT = ("write an ISO 8601 local clock time YYYY-MM-DDTHH:MM[:SS], e.g. "
             "\"2026-03-02T11:30:00\" (or a TOML local date-time); day-first or month-first "
             "dates like \"02/03/2026\" are refused")
_ZONE_HINT = ("the sensor clock is local time without a zone; write the local clock time "
              "without 'Z' or an offset, e.g. \"2026-03-02T11:30:00\"")


class ConfigError(ValueError):
    """The registry (or a sensor file) is wrong: the message names the key and the fix."""


def check_id(value: str, kind: str = "patient") -> str:
    """Check an id against the registry's id rule and return it.

    Parameters
    ----------
    value : str
        The id, e.g. from the command line or a registry table key.
    kind : {"patient", "bench", "sensor"}
        Patient and bench ids must match :data:`ID_PATTERN` (1-64 ASCII letters,
        digits, ``-``, ``_``, ``.``; no leading ``.``; so no path separators, spaces,
        ``.`` or ``..``). Sensor ids are device ids: decimal digits only (an int is
        accepted too and returned as its decimal string).

    Returns
    -------
    str
        ``value`` unchanged (for a sensor given as int, its decimal string).

    Raises
    ------
    ConfigError
        Naming the id, the rule and the fix.
    """
    if kind not in ("patient", "bench", "sensor"):
        raise ValueError(f"check_id: kind must be 'patient', 'bench' or 'sensor', not {kind!r}")
    if kind == "sensor":
        if isinstance(value, int) and not isinstance(value, bool) and value >= 0:
            value = str(value)
        if not isinstance(value, str) or not _SENSOR_RE.fullmatch(value):
            raise ConfigError(
                f"sensor id {value!r}: a sensor id is the device id of the .cwa header, a "
                "decimal integer like \"5963777\" (digits only; `eits info file.cwa` prints it)")
        return value
    if not isinstance(value, str) or not _ID_RE.fullmatch(value):
        raise ConfigError(
            f"{kind} id {value!r}: ids may only contain letters, digits, '-', '_' and '.' "
            "(not leading), 1 to 64 characters, no spaces, path separators or other "
            f"characters (pattern {ID_PATTERN}); rename it, e.g. 'p01'")
    return value


@dataclass(frozen=True)
class SensorEntry:
    """A sensor, ``[sensors."<device id>"]``.

    Attributes
    ----------
    device_id : int
        Device id from the .cwa header (the table key, decimal digits).
    cube_recording : Path or None, default None
        Key ``cube_recording``: the cube calibration recording of this sensor.
    notes : str, default ""
        Key ``notes``: free text.
    cube_protocol : tuple of (str, float) or None, default None
        Key ``cube_protocol``: the turns of the cube recording, in order, as
        ``(axis, angle_deg)`` with axis ``"x"``, ``"y"`` or ``"z"`` and a nonzero angle
        in degrees (sign: right hand about the axis). Written either as a name of
        :data:`CUBE_PROTOCOLS` (``"thesis"``, ``"full_turns"``) or as a list of
        ``["z", 360]`` pairs. None: not given (the calibration step's default).
    """

    device_id: int
    cube_recording: Path | None = None
    notes: str = ""
    cube_protocol: tuple[tuple[str, float], ...] | None = None


@dataclass(frozen=True)
class PatientEntry:
    """A patient, ``[patients.<id>]`` (pseudonymised id only).

    Attributes
    ----------
    id : str
        Pseudonymised id (the table key, :data:`ID_PATTERN`), also the report folder name.
    recording : Path
        Key ``recording`` (required): the raw .cwa file.
    sensor : int
        Key ``sensor`` (required): device id of the sensor used (an integer, or a string
        of decimal digits); it needs a ``[sensors."<id>"]`` table.
    surgery_end : pd.Timestamp
        Key ``surgery_end`` (required): local clock time at the end of surgery (ISO 8601,
        no zone).
    operated_eye : str or None, default None
        Key ``operated_eye``: ``"left"`` or ``"right"``.
    night : (str, str), default ("23:00", "07:00")
        Key ``night``: start and end clock times of the night window, strict ``"HH:MM"``.
    bed_calibration_s : (float, float) or None, default None
        Key ``bed_calibration_s``: [start, end] of the supine bed calibration, s from the
        start of the recording, 0 <= start < end. None: found automatically.
    truth : Path or None, default None
        Key ``truth``: ground-truth file of a simulated patient (None for real patients).
    notes : str, default ""
        Key ``notes``: free text (a string).
    sensor_removed : pd.Timestamp or None, default None
        Key ``sensor_removed``: local clock time the sensor came off, after
        ``surgery_end``. None: ``surgery_end`` + 24 h (see :attr:`removed`).
    off_head : tuple of (pd.Timestamp, pd.Timestamp), default ()
        Key ``off_head``: [[start, end], ...] local clock times the sensor was known to
        be off the head (e.g. from the nursing record); start < end, no overlaps;
        stored sorted.
    remounts : tuple of pd.Timestamp, default ()
        Key ``remounts``: local clock times the sensor was re-taped; stored sorted.
    periods_file : Path or None, default None
        Key ``periods_file``: a reviewed still-periods CSV (columns ``t_start_s``,
        ``t_end_s``); not inside ``data/interim/`` (the cache) or ``data/raw/``.
    study : dict, default {}
        Table ``[patients.<id>.study]``, the study variables, only the keys given:
        ``graft_detachment`` (bool), ``rebubbling`` (bool), ``outcome_notes`` (str),
        ``age_band`` (str, ``"60-69"`` or ``"90+"``), ``sex`` (``"F"``, ``"M"``, ``"X"``),
        ``eye`` (``"left"``/``"right"``, equal to ``operated_eye`` when both are given),
        ``covariates`` (dict of name -> bool, int, float or str; names are letters,
        digits and ``_``, not starting with a digit).
    """

    id: str
    recording: Path
    sensor: int
    surgery_end: pd.Timestamp
    operated_eye: str | None = None
    night: tuple[str, str] = ("23:00", "07:00")
    bed_calibration_s: tuple[float, float] | None = None
    truth: Path | None = None
    notes: str = ""
    sensor_removed: pd.Timestamp | None = None
    off_head: tuple[tuple[pd.Timestamp, pd.Timestamp], ...] = ()
    remounts: tuple[pd.Timestamp, ...] = ()
    periods_file: Path | None = None
    study: dict = field(default_factory=dict, hash=False)

    @property
    def removed(self) -> pd.Timestamp:
        """Local clock time the sensor came off: ``sensor_removed``, else surgery_end + 24 h."""
        if self.sensor_removed is not None:
            return self.sensor_removed
        return self.surgery_end + pd.Timedelta(hours=DEFAULT_WEAR_H)

    @property
    def removed_is_default(self) -> bool:
        """True when :attr:`removed` is the default (no ``sensor_removed`` in the registry)."""
        return self.sensor_removed is None


@dataclass(frozen=True)
class BenchEntry:
    """A bench recording, ``[bench.<id>]``, with reference still periods in the known
    starting position.

    Attributes
    ----------
    id : str
        The table key (:data:`ID_PATTERN`), unique among patient and bench ids.
    recording : Path
        Key ``recording`` (required): the raw .cwa file.
    sensor : int
        Key ``sensor`` (required): device id.
    reference_periods_min : tuple of (float, float), default ()
        Key ``reference_periods_min``: [[start, end], ...] in minutes from the start.
    truth : Path or None, default None
        Key ``truth``: ground truth of a simulated recording.
    notes : str, default ""
        Key ``notes``: free text.
    """

    id: str
    recording: Path
    sensor: int
    reference_periods_min: tuple[tuple[float, float], ...] = ()
    truth: Path | None = None
    notes: str = ""


@dataclass
class Registry:
    """All entries of a registry file."""

    path: Path
    sensors: dict[int, SensorEntry] = field(default_factory=dict)
    patients: dict[str, PatientEntry] = field(default_factory=dict)
    bench: dict[str, BenchEntry] = field(default_factory=dict)

    @property
    def root(self) -> Path:
        """The folder that holds ``data/`` (paths in the registry are relative to it)."""
        return Path(self.path).resolve().parent.parent

    @property
    def sensors_dir(self) -> Path:
        return self.root / "data" / "sensors"

    @property
    def interim_dir(self) -> Path:
        return self.root / "data" / "interim"

    @property
    def raw_dir(self) -> Path:
        """``<root>/data/raw``: the raw recordings (never written)."""
        return self.root / "data" / "raw"

    def relative(self, path: str | os.PathLike) -> str:
        """``path`` as shown in reports and metadata: relative to :attr:`root`, posix form.

        A relative ``path`` is taken relative to the root. A path outside the root is
        shown as ``"<outside study folder>/<file name>"``, never as an absolute path.
        """
        p = Path(path)
        root = self.root
        p = p if p.is_absolute() else root / p
        for cand, base in ((Path(os.path.abspath(p)), Path(os.path.abspath(root))),
                           (p.resolve(), root)):
            if cand.is_relative_to(base):
                return cand.relative_to(base).as_posix()
        return f"<outside study folder>/{p.name}"

    def patient(self, pid: str) -> PatientEntry:
        """The patient ``pid``; a ConfigError names the id rule if ``pid`` breaks it
        (:func:`check_id`) and lists the registered ids if it is unknown."""
        check_id(pid, "patient")
        if pid not in self.patients:
            raise ConfigError(
                f"{self.path}: no patient '{pid}'; registered: {sorted(self.patients)}. Add a "
                f"[patients.{pid}] table."
            )
        return self.patients[pid]

    def sensor(self, device_id: int) -> SensorEntry:
        if device_id not in self.sensors:
            raise ConfigError(
                f"{self.path}: no sensor {device_id}; registered: {sorted(self.sensors)}. Add a "
                f'[sensors."{device_id}"] table with its cube_recording.'
            )
        return self.sensors[device_id]


# ---------------------------------------------------------------------------------------
# validation helpers: each raises ConfigError "<registry>: [table.id].key: problem; fix"

def _key(k) -> str:
    """A table key as written in TOML (quoted unless bare)."""
    return k if isinstance(k, str) and re.fullmatch(r"[A-Za-z0-9_-]+", k) else json.dumps(k)


def _allowed(cls) -> set[str]:
    return {f.name for f in fields(cls)} - {"id", "device_id"}


def _check(where: str, table, cls, required: set[str]) -> None:
    if not isinstance(table, dict):
        raise ConfigError(f"{where}: expected a table of keys, found {table!r}")
    unknown = set(table) - _allowed(cls)
    if unknown:
        raise ConfigError(
            f"{where}: unknown key(s) {sorted(unknown)}; allowed: {sorted(_allowed(cls))}"
        )
    missing = required - set(table)
    if missing:
        raise ConfigError(f"{where}: missing key(s) {sorted(missing)}; add them (every key is "
                          "described in docs/registry.md)")


def _is_num(v) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)


def _str(where: str, key: str, value) -> str:
    if not isinstance(value, str):
        raise ConfigError(f"{where}.{key}: expected a string, found {value!r}; write it in "
                          f"quotes, e.g. {key} = \"{value}\"")
    return value


def _path(where: str, key: str, value, root: Path, check: bool) -> Path:
    if not isinstance(value, str) or not value or "\x00" in value:
        raise ConfigError(f"{where}.{key}: expected a file path (a string), found {value!r}; "
                          f"write it relative to the study folder, e.g. {key} = "
                          "\"data/raw/p01.cwa\"")
    p = Path(value)
    p = p if p.is_absolute() else root / p
    if check and not p.exists():
        hint = ("run `make demo-data` to generate it" if "demo" in p.name
                else "put the file there or correct the path")
        raise ConfigError(f"{where}.{key}: file {p} does not exist; {hint}")
    return p


def _time(where: str, key: str, value) -> pd.Timestamp:
    """A local clock time: ISO 8601 string or TOML local date-time, never a zone."""
    bad = f"{where}.{key}: not a date-time ({value!r}); "
    if isinstance(value, dt.datetime):
        if value.tzinfo is not None:
            raise ConfigError(f"{where}.{key}: a time-zone offset ({value.isoformat()}) is "
                              f"refused; {_ZONE_HINT}")
        return pd.Timestamp(value)
    if isinstance(value, dt.date | dt.time):
        raise ConfigError(bad + "a date and a clock time are both needed; " + _ISO_HINT)
    if not isinstance(value, str):
        raise ConfigError(bad + _ISO_HINT)
    s = value.strip()
    if _ZONE_RE.fullmatch(s):
        raise ConfigError(f"{where}.{key}: a time-zone offset ({value!r}) is refused; "
                          f"{_ZONE_HINT}")
    m = _DATETIME_RE.fullmatch(s)
    if not m:
        raise ConfigError(bad + _ISO_HINT)
    y, mo, d, h, mi, sec, frac = m.groups()
    try:
        ts = dt.datetime(int(y), int(mo), int(d), int(h), int(mi), int(sec or 0))
    except ValueError as exc:
        raise ConfigError(bad + f"{exc}; " + _ISO_HINT) from exc
    out = pd.Timestamp(ts)
    if frac:
        out += pd.Timedelta(int(frac.ljust(9, "0")), unit="ns")
    return out


def _times(where: str, key: str, value) -> list[pd.Timestamp]:
    if not isinstance(value, list):
        raise ConfigError(f"{where}.{key}: expected a list of local clock times, found "
                          f"{value!r}; e.g. {key} = [\"2026-03-02T15:00:00\"]")
    return [_time(where, f"{key}[{i}]", v) for i, v in enumerate(value)]


def _clock(where: str, key: str, value) -> tuple[str, str]:
    ok = (isinstance(value, list | tuple) and len(value) == 2
          and all(isinstance(v, str) and _CLOCK_RE.fullmatch(v) for v in value))
    if not ok:
        raise ConfigError(f"{where}.{key}: expected two clock times \"HH:MM\" (24 h, two "
                          f"digits each) like [\"23:00\", \"07:00\"], found {value!r}")
    if value[0] == value[1]:
        raise ConfigError(f"{where}.{key}: start and end are both {value[0]!r}; the night "
                          "window needs two different clock times, e.g. [\"23:00\", \"07:00\"]")
    return (value[0], value[1])


def _device(where: str, value) -> int:
    """A device id: an int >= 0 (not a bool or float) or a string of decimal digits."""
    if isinstance(value, bool) or not (
            (isinstance(value, int) and value >= 0)
            or (isinstance(value, str) and _SENSOR_RE.fullmatch(value))):
        raise ConfigError(
            f"{where}: sensor must be a device id, an integer like 5963777 or a string of "
            f"decimal digits, found {value!r}; `eits info file.cwa` prints the device id"
        )
    return int(value)


def _interval(where: str, key: str, value, unit: str) -> tuple[float, float]:
    ok = (isinstance(value, list) and len(value) == 2 and all(_is_num(v) for v in value)
          and 0 <= value[0] < value[1])
    if not ok:
        raise ConfigError(f"{where}.{key}: expected [start, end] in {unit} with "
                          f"0 <= start < end, found {value!r}; e.g. {key} = [60, 120]")
    return (float(value[0]), float(value[1]))


def _cube_protocol(where: str, value) -> tuple[tuple[str, float], ...]:
    key = f"{where}.cube_protocol"
    if isinstance(value, str):
        if value not in CUBE_PROTOCOLS:
            raise ConfigError(f"{key}: unknown protocol {value!r}; use one of "
                              f"{sorted(CUBE_PROTOCOLS)} or a list of [axis, angle_deg] pairs "
                              "like [[\"z\", 360], [\"z\", -360]]")
        return CUBE_PROTOCOLS[value]
    if not isinstance(value, list) or not value:
        raise ConfigError(f"{key}: expected a protocol name {sorted(CUBE_PROTOCOLS)} or a "
                          f"non-empty list of [axis, angle_deg] pairs, found {value!r}")
    out = []
    for i, turn in enumerate(value):
        if not (isinstance(turn, list) and len(turn) == 2 and turn[0] in ("x", "y", "z")
                and _is_num(turn[1]) and turn[1] != 0):
            raise ConfigError(f"{key}[{i}]: expected [axis, angle_deg] with axis \"x\", \"y\" "
                              f"or \"z\" and a nonzero angle in degrees, found {turn!r}; e.g. "
                              "[\"z\", 360]")
        out.append((turn[0], float(turn[1])))
    return tuple(out)


def _study(where: str, table, operated_eye: str | None) -> dict:
    where = f"{where}.study"
    kinds = {"graft_detachment": bool, "rebubbling": bool, "outcome_notes": str,
             "age_band": str, "sex": str, "eye": str, "covariates": dict}
    if not isinstance(table, dict):
        raise ConfigError(f"{where}: expected a table [patients.<id>.study], found {table!r}")
    unknown = set(table) - set(kinds)
    if unknown:
        raise ConfigError(f"{where}: unknown key(s) {sorted(unknown)}; allowed: {sorted(kinds)}")
    for k, v in table.items():
        if not isinstance(v, kinds[k]):
            raise ConfigError(f"{where}.{k}: expected {kinds[k].__name__} "
                              f"({'true or false' if kinds[k] is bool else 'see docs/registry.md'}"
                              f"), found {v!r}")
    if "age_band" in table:
        m = _AGE_BAND_RE.fullmatch(table["age_band"])
        if not m or (m.group(1) and int(m.group(1)) >= int(m.group(2))):
            raise ConfigError(f"{where}.age_band: expected a band like \"60-69\" or \"90+\", "
                              f"found {table['age_band']!r}")
    if "sex" in table and table["sex"] not in ("F", "M", "X"):
        raise ConfigError(f"{where}.sex: expected \"F\", \"M\" or \"X\", found {table['sex']!r}")
    if "eye" in table:
        if table["eye"] not in ("left", "right"):
            raise ConfigError(f"{where}.eye: expected \"left\" or \"right\", found "
                              f"{table['eye']!r}")
        if operated_eye is not None and table["eye"] != operated_eye:
            raise ConfigError(f"{where}.eye: {table['eye']!r} disagrees with operated_eye = "
                              f"{operated_eye!r}; correct one of them")
    out = dict(table)
    if "covariates" in table:
        cov = {}
        for name, v in table["covariates"].items():
            if not _COVARIATE_RE.fullmatch(name):
                raise ConfigError(f"{where}.covariates: name {name!r} must be letters, digits "
                                  "and '_', not starting with a digit (at most 64)")
            if isinstance(v, float) and not math.isfinite(v):
                raise ConfigError(f"{where}.covariates.{name}: {v!r} is not a value; give a "
                                  "number or leave the covariate out")
            if not isinstance(v, bool | int | float | str):
                raise ConfigError(f"{where}.covariates.{name}: expected a bool, int, float or "
                                  f"string, found {v!r}")
            cov[name] = v
        out["covariates"] = cov
    return out


def _patient(path: Path, root: Path, pid, t, check_files: bool) -> PatientEntry:
    where = f"{path}: [patients.{_key(pid)}]"
    try:
        check_id(pid, "patient")
    except ConfigError as exc:
        raise ConfigError(f"{where}: {exc}") from None
    _check(where, t, PatientEntry, {"recording", "sensor", "surgery_end"})
    eye = t.get("operated_eye")
    if eye is not None and eye not in ("left", "right"):
        raise ConfigError(f"{where}.operated_eye: expected \"left\" or \"right\", found {eye!r}")
    surgery_end = _time(where, "surgery_end", t["surgery_end"])
    removed = None
    if "sensor_removed" in t:
        removed = _time(where, "sensor_removed", t["sensor_removed"])
        if removed <= surgery_end:
            raise ConfigError(f"{where}.sensor_removed: {t['sensor_removed']!r} is not after "
                              f"surgery_end ({surgery_end.isoformat()}); correct either time")
    off = t.get("off_head", [])
    if not isinstance(off, list):
        raise ConfigError(f"{where}.off_head: expected a list of [start, end] local clock "
                          f"times, found {off!r}")
    off_head = []
    for i, iv in enumerate(off):
        if not (isinstance(iv, list) and len(iv) == 2):
            raise ConfigError(f"{where}.off_head[{i}]: expected [start, end] local clock times, "
                              f"found {iv!r}; e.g. [\"2026-03-02T15:00\", \"2026-03-02T15:20\"]")
        a, b = (_time(where, f"off_head[{i}]", v) for v in iv)
        if not a < b:
            raise ConfigError(f"{where}.off_head[{i}]: start {iv[0]!r} is not before end "
                              f"{iv[1]!r}")
        off_head.append((a, b))
    off_head.sort()
    for (a0, b0), (a1, b1) in zip(off_head, off_head[1:], strict=False):
        if a1 < b0:
            raise ConfigError(f"{where}.off_head: [{a0.isoformat()}, {b0.isoformat()}] and "
                              f"[{a1.isoformat()}, {b1.isoformat()}] overlap; merge them")
    remounts = sorted(_times(where, "remounts", t.get("remounts", [])))
    periods_file = None
    if "periods_file" in t:
        periods_file = _path(where, "periods_file", t["periods_file"], root, check_files)
        real = periods_file.resolve()
        for folder, what in (("interim", "the cache folder, which is deleted and rewritten"),
                             ("raw", "the raw-data folder, which is never written")):
            if real.is_relative_to((root / "data" / folder).resolve()):
                raise ConfigError(
                    f"{where}.periods_file: {t['periods_file']!r} lies in data/{folder}/, "
                    f"{what}; copy the reviewed CSV elsewhere, e.g. data/reviewed/{pid}.csv")
        if periods_file.suffix.lower() != ".csv":
            raise ConfigError(f"{where}.periods_file: {t['periods_file']!r} is not a .csv file; "
                              "give the reviewed still-periods CSV")
    bc = t.get("bed_calibration_s")
    return PatientEntry(
        id=pid, recording=_path(where, "recording", t["recording"], root, check_files),
        sensor=_device(f"{where}.sensor", t["sensor"]),
        surgery_end=surgery_end, operated_eye=eye,
        night=_clock(where, "night", t.get("night", ["23:00", "07:00"])),
        bed_calibration_s=(_interval(where, "bed_calibration_s", bc, "seconds from the start")
                           if bc is not None else None),
        truth=_path(where, "truth", t["truth"], root, check_files) if "truth" in t else None,
        notes=_str(where, "notes", t.get("notes", "")),
        sensor_removed=removed, off_head=tuple(off_head), remounts=tuple(remounts),
        periods_file=periods_file, study=_study(where, t.get("study", {}), eye),
    )


def _bench(path: Path, root: Path, bid, t, check_files: bool) -> BenchEntry:
    where = f"{path}: [bench.{_key(bid)}]"
    try:
        check_id(bid, "bench")
    except ConfigError as exc:
        raise ConfigError(f"{where}: {exc}") from None
    _check(where, t, BenchEntry, {"recording", "sensor"})
    periods = t.get("reference_periods_min", [])
    if not isinstance(periods, list) or not all(
            isinstance(p, list) and len(p) == 2 and all(_is_num(v) for v in p) and p[0] < p[1]
            for p in periods):
        raise ConfigError(f"{where}.reference_periods_min: expected [[start, end], ...] in "
                          f"minutes from the start, found {periods!r}")
    return BenchEntry(
        id=bid, recording=_path(where, "recording", t["recording"], root, check_files),
        sensor=_device(f"{where}.sensor", t["sensor"]),
        reference_periods_min=tuple(tuple(p) for p in periods),
        truth=_path(where, "truth", t["truth"], root, check_files) if "truth" in t else None,
        notes=_str(where, "notes", t.get("notes", "")),
    )


def load_registry(path: str | Path | None = None, *, check_files: bool = True) -> Registry:
    """Read and validate a registry file (default ``data/patients.toml``).

    Parameters
    ----------
    path : str or Path, optional
        The registry; default ``EITS_REGISTRY`` or ``data/patients.toml``.
    check_files : bool, default True
        Also check that every recording, truth and periods file exists.

    Raises
    ------
    ConfigError
        On the first problem, naming the file, the entry, the key, the value and the fix.
    """
    path = Path(path) if path else Path(os.environ.get("EITS_REGISTRY", DEFAULT_REGISTRY))
    if not path.exists():
        raise ConfigError(f"registry {path} does not exist; copy the demo data/patients.toml")
    try:
        raw = tomllib.loads(path.read_text(encoding="utf-8"))
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise ConfigError(f"{path}: not valid TOML: {exc}") from exc
    root = path.resolve().parent.parent
    unknown = set(raw) - {"sensors", "patients", "bench"}
    if unknown:
        raise ConfigError(f"{path}: unknown table(s) {sorted(unknown)}; allowed: sensors, "
                          "patients, bench")
    for name in ("sensors", "patients", "bench"):
        if not isinstance(raw.get(name, {}), dict):
            raise ConfigError(f"{path}: {name} must be tables like [{name}.<id>], found "
                              f"{name} = {raw[name]!r}")
    reg = Registry(path=path)
    for key, t in raw.get("sensors", {}).items():
        where = f"{path}: [sensors.{_key(key)}]"
        try:
            check_id(key, "sensor")
        except ConfigError as exc:
            raise ConfigError(f"{where}: {exc}") from None
        _check(where, t, SensorEntry, set())
        dev = int(key)
        if dev in reg.sensors:
            raise ConfigError(f"{where}: device {dev} is registered twice; keep one table")
        cube = t.get("cube_recording")
        reg.sensors[dev] = SensorEntry(
            device_id=dev, notes=_str(where, "notes", t.get("notes", "")),
            cube_recording=(_path(where, "cube_recording", cube, root, False)
                            if cube is not None else None),
            cube_protocol=(_cube_protocol(where, t["cube_protocol"])
                           if "cube_protocol" in t else None),
        )
    for pid, t in raw.get("patients", {}).items():
        reg.patients[pid] = _patient(path, root, pid, t, check_files)
    for bid, t in raw.get("bench", {}).items():
        if bid in reg.patients:
            raise ConfigError(f"{path}: [bench.{_key(bid)}]: id {bid!r} is also a patient id; "
                              "both use data/interim/<id>/, so rename one of them")
        reg.bench[bid] = _bench(path, root, bid, t, check_files)
    for entry in [*reg.patients.values(), *reg.bench.values()]:
        if entry.sensor not in reg.sensors:
            raise ConfigError(f"{path}: {entry.id} uses sensor {entry.sensor}, which has no "
                              f'[sensors."{entry.sensor}"] table')
    return reg
