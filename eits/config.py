"""Patient, bench and sensor registry (``data/patients.toml``), validated on load.

Every entry is checked: an unknown key, a missing required key, a bad time or a
missing file gives one :class:`ConfigError` naming the entry, the key and the fix.
Paths in the registry are relative to the registry's repository root (the folder
above ``data/``).
"""

from __future__ import annotations

import os
import tomllib
from dataclasses import dataclass, field, fields
from pathlib import Path

import pandas as pd

REPO_ROOT = Path(__file__).resolve().parent.parent
#: The registry; ``EITS_REGISTRY`` points elsewhere (tests, a study folder). Data, sensor
#: files and the cache live beside it: ``<root>/data/raw``, ``/sensors``, ``/interim``.
DEFAULT_REGISTRY = Path(os.environ.get("EITS_REGISTRY", REPO_ROOT / "data" / "patients.toml"))


class ConfigError(ValueError):
    """The registry (or a sensor file) is wrong: the message names the key and the fix."""


@dataclass(frozen=True)
class SensorEntry:
    """A sensor: its device id (from the .cwa header) and its cube calibration recording."""

    device_id: int
    cube_recording: Path | None = None
    notes: str = ""


@dataclass(frozen=True)
class PatientEntry:
    """A patient (pseudonymised id only).

    Attributes
    ----------
    id : pseudonymised id, also the report folder name.
    recording : the raw .cwa file.
    sensor : device id of the sensor used.
    surgery_end : local clock time at the end of surgery.
    operated_eye : "left" or "right" (or None if not given).
    night : (start, end) clock times of the night window, "HH:MM".
    bed_calibration_s : optional (start, end) of the bed calibration, s from the start.
    truth : ground-truth file of a simulated patient (None for real patients).
    notes : free text.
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


@dataclass(frozen=True)
class BenchEntry:
    """A bench recording with reference still periods in the known starting position."""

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
        return self.path.resolve().parent.parent

    @property
    def sensors_dir(self) -> Path:
        return self.root / "data" / "sensors"

    @property
    def interim_dir(self) -> Path:
        return self.root / "data" / "interim"

    def patient(self, pid: str) -> PatientEntry:
        """The patient ``pid``; a ConfigError lists the registered ids if it is unknown."""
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


def _allowed(cls) -> set[str]:
    return {f.name for f in fields(cls)} - {"id"}


def _check(where: str, table: dict, cls, required: set[str]) -> None:
    if not isinstance(table, dict):
        raise ConfigError(f"{where}: expected a table of keys, found {table!r}")
    unknown = set(table) - _allowed(cls)
    if unknown:
        raise ConfigError(
            f"{where}: unknown key(s) {sorted(unknown)}; allowed: {sorted(_allowed(cls))}"
        )
    missing = required - set(table)
    if missing:
        raise ConfigError(f"{where}: missing key(s) {sorted(missing)}")


def _path(where: str, key: str, value, root: Path, check: bool) -> Path:
    if not isinstance(value, str) or not value:
        raise ConfigError(f"{where}.{key}: expected a file path, found {value!r}")
    p = Path(value)
    p = p if p.is_absolute() else root / p
    if check and not p.exists():
        hint = ("run `make demo-data` to generate it" if "demo" in p.name
                else "put the file there or correct the path")
        raise ConfigError(f"{where}.{key}: file {p} does not exist; {hint}")
    return p


def _time(where: str, key: str, value) -> pd.Timestamp:
    try:
        ts = pd.Timestamp(value)
    except (ValueError, TypeError) as exc:
        raise ConfigError(f"{where}.{key}: not a date-time ({value!r}); use "
                          "YYYY-MM-DDTHH:MM:SS") from exc
    if pd.isna(ts):
        raise ConfigError(f"{where}.{key}: empty date-time")
    return ts


def _clock(where: str, key: str, value) -> tuple[str, str]:
    ok = isinstance(value, list | tuple) and len(value) == 2
    if ok:
        try:
            for v in value:
                h, m = (int(x) for x in str(v).split(":"))
                ok &= 0 <= h < 24 and 0 <= m < 60
        except ValueError:
            ok = False
    if not ok:
        raise ConfigError(f"{where}.{key}: expected two clock times like [\"23:00\", \"07:00\"], "
                          f"found {value!r}")
    return (str(value[0]), str(value[1]))


def _device(where: str, value) -> int:
    try:
        return int(value)
    except (TypeError, ValueError) as exc:
        raise ConfigError(
            f"{where}: sensor must be a device id (integer), found {value!r}"
        ) from exc


def load_registry(path: str | Path | None = None, *, check_files: bool = True) -> Registry:
    """Read and validate a registry file (default ``data/patients.toml``)."""
    path = Path(path) if path else Path(os.environ.get("EITS_REGISTRY", DEFAULT_REGISTRY))
    if not path.exists():
        raise ConfigError(f"registry {path} does not exist; copy the demo data/patients.toml")
    try:
        raw = tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{path}: not valid TOML: {exc}") from exc
    root = path.resolve().parent.parent
    unknown = set(raw) - {"sensors", "patients", "bench"}
    if unknown:
        raise ConfigError(f"{path}: unknown table(s) {sorted(unknown)}; allowed: sensors, "
                          "patients, bench")
    reg = Registry(path=path)
    for key, t in raw.get("sensors", {}).items():
        where = f"{path}: [sensors.{key}]"
        _check(where, t, SensorEntry, set())
        dev = _device(where, key)
        cube = t.get("cube_recording")
        reg.sensors[dev] = SensorEntry(
            device_id=dev, notes=str(t.get("notes", "")),
            cube_recording=_path(where, "cube_recording", cube, root, False) if cube else None,
        )
    for pid, t in raw.get("patients", {}).items():
        where = f"{path}: [patients.{pid}]"
        _check(where, t, PatientEntry, {"recording", "sensor", "surgery_end"})
        eye = t.get("operated_eye")
        if eye not in (None, "left", "right"):
            raise ConfigError(
                f"{where}.operated_eye: expected \"left\" or \"right\", found {eye!r}"
            )
        bc = t.get("bed_calibration_s")
        if bc is not None and not (isinstance(bc, list) and len(bc) == 2 and bc[0] < bc[1]):
            raise ConfigError(f"{where}.bed_calibration_s: expected [start, end] in seconds")
        reg.patients[pid] = PatientEntry(
            id=pid, recording=_path(where, "recording", t["recording"], root, check_files),
            sensor=_device(f"{where}.sensor", t["sensor"]),
            surgery_end=_time(where, "surgery_end", t["surgery_end"]), operated_eye=eye,
            night=_clock(where, "night", t.get("night", ["23:00", "07:00"])),
            bed_calibration_s=tuple(bc) if bc else None,
            truth=_path(where, "truth", t["truth"], root, check_files) if "truth" in t else None,
            notes=str(t.get("notes", "")),
        )
    for bid, t in raw.get("bench", {}).items():
        where = f"{path}: [bench.{bid}]"
        _check(where, t, BenchEntry, {"recording", "sensor"})
        periods = t.get("reference_periods_min", [])
        if not all(isinstance(p, list) and len(p) == 2 and p[0] < p[1] for p in periods):
            raise ConfigError(f"{where}.reference_periods_min: expected [[start, end], ...] in "
                              "minutes from the start")
        reg.bench[bid] = BenchEntry(
            id=bid, recording=_path(where, "recording", t["recording"], root, check_files),
            sensor=_device(f"{where}.sensor", t["sensor"]),
            reference_periods_min=tuple(tuple(p) for p in periods),
            truth=_path(where, "truth", t["truth"], root, check_files) if "truth" in t else None,
            notes=str(t.get("notes", "")),
        )
    for entry in [*reg.patients.values(), *reg.bench.values()]:
        if entry.sensor not in reg.sensors:
            raise ConfigError(f"{path}: {entry.id} uses sensor {entry.sensor}, which has no "
                              f'[sensors."{entry.sensor}"] table')
    return reg
