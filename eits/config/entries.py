"""Registry entries and ids: the dataclasses a loaded registry holds, and the id rule.

See :mod:`eits.config` for the rules every value follows.
"""


from __future__ import annotations

import os
import re
from dataclasses import dataclass, field, replace
from pathlib import Path

import pandas as pd

REPO_ROOT = Path(__file__).resolve().parent.parent.parent
#: The registry when none is named (the command line's ``EITS_REGISTRY``, read by
#: :func:`eits.config.load_registry` when it is called, points elsewhere). Data, sensor
#: files and the cache live beside it: ``<root>/data/raw``, ``/sensors``, ``/interim``.
DEFAULT_REGISTRY = REPO_ROOT / "data" / "patients.toml"

#: The pattern of patient and bench ids (see the module docstring).
ID_PATTERN = r"^[A-Za-z0-9_][A-Za-z0-9._-]{0,63}$"
#: Ids that name the toolkit's own folders of ``reports/`` (any case): never a patient's.
RESERVED_IDS = {"study": "the study page", "sensors": "the sensors' calibration pages"}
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
              "without 'Z' or an offset, e.g. \"2026-03-02T11:30:00\" (or set [study] "
              "timezone: then a time may carry its offset)")
#: Fields of :class:`PatientEntry` that are no keys of a patient's table: ``timezone`` is
#: the ``[study]`` table's, ``clock`` is set by :meth:`PatientEntry.on_device_clock`.
DERIVED_FIELDS = ("timezone", "clock")
#: The study key file (patient id -> code of the de-identified exports), beside the registry.
STUDY_KEY_FILE = "study_key.csv"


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
            "('-' and '.' not leading), 1 to 64 characters, no spaces, path separators or "
            f"other characters (pattern {ID_PATTERN}); rename it, e.g. 'p01'")
    if value.lower() in RESERVED_IDS:
        raise ConfigError(f"{kind} id {value!r} names the folder reports/{value.lower()}/ "
                          f"({RESERVED_IDS[value.lower()]}); rename it, e.g. 'p01'")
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
class StudyEntry:
    """The study, ``[study]`` (optional): how its times are written and exported.

    Attributes
    ----------
    timezone : str or None, default None
        Key ``timezone``: the IANA time zone the registry's times are written in
        (``"Europe/Amsterdam"``): the ward's wall clock, which follows daylight saving.
        None: every registry time is the device clock's own (no conversion).
    device_clock : str or None, default None
        Key ``device_clock``: the UTC offset ``"+HH:MM"`` every device clock was set to at
        configuration (a study that always configures in standard time or UTC); needs
        ``timezone``. None: the zone's offset at each recording's start.
    deidentify : bool, default False
        Key ``deidentify``: ``eits study`` also writes the de-identified export (as
        ``eits study --deidentify``).
    hour_of_day : bool, default True
        Key ``hour_of_day``: the de-identified export keeps an ``hour_of_day`` column (local
        clock hour, 0-23) in the epoch and hourly tables; false leaves it out.
    protocol : dict, default {}
        Table ``[study.protocol]`` (key ``protocol``): the settings every recording should have
        (``device``, ``fs_hz``, ``acc_range_g``, ``gyroscope``, ``gyr_range_dps``; each
        optional, :mod:`eits.config.protocol`), compared with each recording's header.
    regimen : dict, default {}
        Key ``regimen``: the prescribed positioning of every patient (``supine_days``,
        ``upright_allowance_min_per_hour``, ``within_deg``; :mod:`eits.config.regimen`);
        a patient's own ``regimen`` overrides it key by key. Empty: 24 h supine.
    """

    timezone: str | None = None
    device_clock: str | None = None
    deidentify: bool = False
    hour_of_day: bool = True
    protocol: dict = field(default_factory=dict, hash=False)
    regimen: dict = field(default_factory=dict, hash=False)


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
    night : (str, str), optional
        Key ``night``: start and end clock times of the night window, strict ``"HH:MM"``;
        None (not given): the run's ``posture.night`` (:class:`eits.posture.PostureParams`,
        the one default).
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
    device_clock : str or None, default None
        Key ``device_clock``: the UTC offset ``"+HH:MM"`` this device's clock was set to at
        configuration; needs ``[study] timezone``. None: the ``[study]`` table's
        ``device_clock``, else the zone's offset at the recording's start.
    clock_offset_s : float, default 0
        Key ``clock_offset_s``: how far the device clock was ahead of the right time, s
        (negative: behind); every registry time of the entry is moved by it onto the
        device clock, and exports show the right time.
    regimen : dict, default {}
        Key ``regimen``: the prescribed positioning, the study's ``regimen`` with this
        table's keys over it (:func:`eits.config.regimen.regimen_of` makes the
        :class:`~eits.config.regimen.Regimen`).
    timezone : str or None
        The ``[study]`` table's ``timezone`` (not a patient key): with one, the times
        above are zone-aware instants until :meth:`on_device_clock`.
    clock : DeviceClock or None
        Attribute ``clock``, set by :meth:`on_device_clock` (not a registry key): the
        device clock the times were converted to; None while they are the registry's.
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
    night: tuple[str, str] | None = None
    bed_calibration_s: tuple[float, float] | None = None
    truth: Path | None = None
    notes: str = ""
    sensor_removed: pd.Timestamp | None = None
    off_head: tuple[tuple[pd.Timestamp, pd.Timestamp], ...] = ()
    remounts: tuple[pd.Timestamp, ...] = ()
    periods_file: Path | None = None
    study: dict = field(default_factory=dict, hash=False)
    device_clock: str | None = None
    clock_offset_s: float = 0.0
    regimen: dict = field(default_factory=dict, hash=False)
    timezone: str | None = None
    clock: object = None  # DeviceClock, set by on_device_clock

    def on_device_clock(self, start_s: float) -> PatientEntry:
        """This entry with every registry time (``surgery_end``, ``sensor_removed``,
        ``off_head``, ``remounts``) as a naive time on the recording's device clock, the
        recording starting at ``start_s`` (s since 1970, device clock); ``clock`` says how
        (:class:`eits.config.clock.DeviceClock`). The entry itself when there is nothing
        to convert (no ``[study] timezone``, no ``clock_offset_s``) or it was converted."""
        from eits.config.clock import DeviceClock

        if self.clock is not None or (self.timezone is None and not self.clock_offset_s):
            return self
        clock = DeviceClock.at_start(self.timezone, self.device_clock, self.clock_offset_s,
                                     start_s)
        on = clock.to_device
        return replace(
            self, surgery_end=on(self.surgery_end),
            sensor_removed=None if self.sensor_removed is None else on(self.sensor_removed),
            off_head=tuple((on(a), on(b)) for a, b in self.off_head),
            remounts=tuple(on(t) for t in self.remounts), clock=clock)

    def local(self, device_times):
        """Device-clock times (a Timestamp or a datetime Series) as the right local times:
        zone-aware in the study zone after :meth:`on_device_clock` with a zone, shifted
        by ``clock_offset_s`` without one; unchanged when nothing was converted."""
        return device_times if self.clock is None else self.clock.to_local(device_times)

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
    study: StudyEntry = field(default_factory=StudyEntry)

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

    @property
    def key_file(self) -> Path:
        """``<root>/data/study_key.csv``: each patient id's code in the de-identified
        exports; it stays in the study folder (never in an export)."""
        return self.root / "data" / STUDY_KEY_FILE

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

    def files(self) -> list[Path]:
        """The registry file and every file it names (recordings, truth files, reviewed
        periods, cube recordings) and the study key file: what no writer of the toolkit
        ever replaces (the study run only adds codes to the key file)."""
        out = [self.path, self.key_file]
        for e in [*self.patients.values(), *self.bench.values(), *self.sensors.values()]:
            for name in ("recording", "truth", "periods_file", "cube_recording"):
                v = getattr(e, name, None)
                if isinstance(v, Path):
                    out.append(v)
        return out

    def sensor(self, device_id: int) -> SensorEntry:
        if device_id not in self.sensors:
            raise ConfigError(
                f"{self.path}: no sensor {device_id}; registered: {sorted(self.sensors)}. Add a "
                f'[sensors."{device_id}"] table with its cube_recording.'
            )
        return self.sensors[device_id]


# ---------------------------------------------------------------------------------------
# validation helpers: each raises ConfigError "<registry>: [table.id].key: problem; fix"

