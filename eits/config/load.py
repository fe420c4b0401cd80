"""Reading and validating a registry file (:func:`load_registry`): one rule per value."""

from __future__ import annotations

import datetime as dt
import json
import math
import os
import re
import tomllib
from dataclasses import fields
from pathlib import Path

import pandas as pd

from eits.config.entries import (
    _AGE_BAND_RE,
    _CLOCK_RE,
    _COVARIATE_RE,
    _DATETIME_RE,
    _ISO_HINT,
    _SENSOR_RE,
    _ZONE_HINT,
    _ZONE_RE,
    CUBE_PROTOCOLS,
    DEFAULT_REGISTRY,
    DERIVED_FIELDS,
    BenchEntry,
    ConfigError,
    PatientEntry,
    Registry,
    SensorEntry,
    StudyEntry,
    check_id,
)


def _key(k) -> str:
    """A table key as written in TOML (quoted unless bare)."""
    return k if isinstance(k, str) and re.fullmatch(r"[A-Za-z0-9_-]+", k) else json.dumps(k)


def _allowed(cls) -> set[str]:
    derived = DERIVED_FIELDS if cls is PatientEntry else ()
    return {f.name for f in fields(cls)} - {"id", "device_id", *derived}


def _check(where: str, table, cls, required: set[str]) -> None:
    if not isinstance(table, dict):
        raise ConfigError(f"{where}: expected a table of keys, found {table!r}")
    unknown = set(table) - _allowed(cls)
    if "timezone" in unknown and cls is not StudyEntry:
        raise ConfigError(f"{where}.timezone: the time zone is the study's; write it once in "
                          "the [study] table, timezone = \"Europe/Amsterdam\"")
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
    if p.exists() and not p.is_file():  # a FIFO or a device would hang every read
        raise ConfigError(f"{where}.{key}: {p} is not a regular file (a folder, FIFO or "
                          "device); give the path of a file")
    return p


_OFFSET_SUFFIX_RE = re.compile(r"(.*?)\s*(?:([Zz])|([+-])(\d{2}):?(\d{2})?)")


def _wall_time(where: str, key: str, value, offsets: bool
               ) -> tuple[dt.datetime, pd.Timedelta, float | None]:
    """A written clock time as (naive whole-second datetime, sub-second part, UTC offset
    in s or None); an offset only where ``offsets`` allows one (a study time zone)."""
    bad = f"{where}.{key}: not a date-time ({value!r}); "
    if isinstance(value, dt.datetime):
        off = value.utcoffset()
        if off is not None and not offsets:
            raise ConfigError(f"{where}.{key}: a time-zone offset ({value.isoformat()}) is "
                              f"refused; {_ZONE_HINT}")
        naive = value.replace(tzinfo=None)
        _in_range(where, key, naive)
        return (naive.replace(microsecond=0), pd.Timedelta(microseconds=naive.microsecond),
                None if off is None else off.total_seconds())
    if isinstance(value, dt.date | dt.time):
        raise ConfigError(bad + "a date and a clock time are both needed; " + _ISO_HINT)
    if not isinstance(value, str):
        raise ConfigError(bad + _ISO_HINT)
    s, off = value.strip(), None
    if _ZONE_RE.fullmatch(s):
        m = _OFFSET_SUFFIX_RE.fullmatch(s)
        if not offsets:
            raise ConfigError(f"{where}.{key}: a time-zone offset ({value!r}) is refused; "
                              f"{_ZONE_HINT}")
        if m is None:
            raise ConfigError(f"{where}.{key}: write the offset as +HH:MM (or Z), e.g. "
                              f"\"2026-10-25T02:30:00+01:00\", found {value!r}")
        s, z, sign, hh, mm = m.groups()
        off = 0.0 if z else (1 if sign == "+" else -1) * (3600.0 * int(hh) + 60 * int(mm or 0))
    m = _DATETIME_RE.fullmatch(s)
    if not m:
        raise ConfigError(bad + _ISO_HINT)
    y, mo, d, h, mi, sec, frac = m.groups()
    try:
        ts = dt.datetime(int(y), int(mo), int(d), int(h), int(mi), int(sec or 0))
    except ValueError as exc:
        raise ConfigError(bad + f"{exc}; " + _ISO_HINT) from exc
    _in_range(where, key, ts)
    return ts, pd.Timedelta(int(frac.ljust(9, "0")) if frac else 0, unit="ns"), off


#: Registry times outside these years are typing errors (and beyond pandas' int64 span,
#: 1677-2262, arithmetic would overflow): AX3/AX6 clocks run 2000-2063.
_YEARS = (2000, 2100)


def _in_range(where: str, key: str, ts: dt.datetime) -> None:
    if not _YEARS[0] <= ts.year < _YEARS[1]:
        raise ConfigError(f"{where}.{key}: {ts.isoformat()} is outside {_YEARS[0]}-"
                          f"{_YEARS[1] - 1}; correct the year")


def _time(where: str, key: str, value, zone=None) -> pd.Timestamp:
    """A clock time: ISO 8601 string or TOML local date-time. Without a study ``zone``,
    the device's local clock, never with a zone (a naive Timestamp). With one, a wall-clock
    time of the zone resolved to one instant (:func:`eits.config.clock.in_zone`; a
    zone-aware Timestamp): an offset may be written, or ``{ time = "...", fold = 0 }``."""
    fold = None
    if isinstance(value, dict):
        if zone is None:
            raise ConfigError(f"{where}.{key}: {{ time, fold }} is for a time that happens "
                              "twice in the [study] timezone, and there is none; write the "
                              "time as a string, e.g. \"2026-03-02T11:30:00\"")
        if set(value) != {"time", "fold"} or not (
                isinstance(value["fold"], int) and not isinstance(value["fold"], bool)
                and value["fold"] in (0, 1)):
            raise ConfigError(f"{where}.{key}: expected {{ time = \"YYYY-MM-DDTHH:MM\", "
                              f"fold = 0 or 1 }} (fold 0: the first of a time shown twice, "
                              f"1: the second), found {value!r}")
        fold, value = value["fold"], value["time"]
    naive, frac, off = _wall_time(where, key, value, offsets=zone is not None)
    if fold is not None and off is not None:
        raise ConfigError(f"{where}.{key}: {value!r} has an offset and a fold; either says "
                          "which of a time shown twice is meant: give one of them")
    if zone is None:
        return pd.Timestamp(naive) + frac
    from eits.config.clock import in_zone

    return in_zone(f"{where}.{key}", value, naive, zone, fold=fold, offset_s=off) + frac


def _times(where: str, key: str, value, zone=None) -> list[pd.Timestamp]:
    if not isinstance(value, list):
        raise ConfigError(f"{where}.{key}: expected a list of local clock times, found "
                          f"{value!r}; e.g. {key} = [\"2026-03-02T15:00:00\"]")
    return [_time(where, f"{key}[{i}]", v, zone) for i, v in enumerate(value)]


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


def _study_settings(path: Path, t) -> StudyEntry:
    """The ``[study]`` table."""
    from eits.config import clock

    where = f"{path}: [study]"
    _check(where, t, StudyEntry, set())
    tz = t.get("timezone")
    if tz is not None:
        clock.zone(f"{where}.timezone", tz)
    dev = t.get("device_clock")
    if dev is not None:
        if tz is None:
            raise ConfigError(f"{where}.device_clock: {dev!r} needs the study's timezone (the "
                              "zone the registry's times are written in); add timezone = "
                              "\"Europe/Amsterdam\" or remove device_clock")
        clock.utc_offset(f"{where}.device_clock", dev)
    for k in ("deidentify", "hour_of_day"):
        if k in t and not isinstance(t[k], bool):
            raise ConfigError(f"{where}.{k}: expected true or false, found {t[k]!r}")
    from eits.config.protocol import check_protocol
    from eits.config.regimen import check_regimen

    protocol = check_protocol(f"{where}.protocol", t["protocol"]) if "protocol" in t else {}
    regimen = check_regimen(f"{where}.regimen", t["regimen"]) if "regimen" in t else {}
    return StudyEntry(timezone=tz, device_clock=dev, deidentify=t.get("deidentify", False),
                      hour_of_day=t.get("hour_of_day", True), protocol=protocol,
                      regimen=regimen)


def _device_clock(where: str, t, study: StudyEntry) -> tuple[str | None, float]:
    """A patient's ``device_clock`` (its own or the study's) and ``clock_offset_s``."""
    from eits.config import clock

    dev = study.device_clock
    if "device_clock" in t:
        if study.timezone is None:
            raise ConfigError(f"{where}.device_clock: {t['device_clock']!r} needs the "
                              "study's timezone (the zone the registry's times are written "
                              "in); add [study] timezone = \"Europe/Amsterdam\" or remove "
                              "device_clock")
        dev = clock.utc_offset(f"{where}.device_clock", t["device_clock"])
    off = t.get("clock_offset_s", 0.0)
    if not _is_num(off):
        raise ConfigError(f"{where}.clock_offset_s: expected a number of seconds (how far "
                          f"the device clock was ahead of the right time, negative when "
                          f"behind), found {off!r}; e.g. clock_offset_s = 300")
    return dev, float(off)


def _patient(path: Path, root: Path, pid, t, check_files: bool,
             study: StudyEntry | None = None) -> PatientEntry:
    where = f"{path}: [patients.{_key(pid)}]"
    try:
        check_id(pid, "patient")
    except ConfigError as exc:
        raise ConfigError(f"{where}: {exc}") from None
    _check(where, t, PatientEntry, {"recording", "sensor", "surgery_end"})
    study = study or StudyEntry()
    eye = t.get("operated_eye")
    if eye is not None and eye not in ("left", "right"):
        raise ConfigError(f"{where}.operated_eye: expected \"left\" or \"right\", found {eye!r}")
    device_clock, clock_offset_s = _device_clock(where, t, study)
    zone = None
    if study.timezone is not None:
        from eits.config.clock import zone as _zone

        zone = _zone(f"{path}: [study].timezone", study.timezone)
    surgery_end = _time(where, "surgery_end", t["surgery_end"], zone)
    removed = None
    if "sensor_removed" in t:
        removed = _time(where, "sensor_removed", t["sensor_removed"], zone)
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
        a, b = (_time(where, f"off_head[{i}]", v, zone) for v in iv)
        if not a < b:
            raise ConfigError(f"{where}.off_head[{i}]: start {iv[0]!r} is not before end "
                              f"{iv[1]!r}")
        off_head.append((a, b))
    off_head.sort()
    for (a0, b0), (a1, b1) in zip(off_head, off_head[1:], strict=False):
        if a1 < b0:
            raise ConfigError(f"{where}.off_head: [{a0.isoformat()}, {b0.isoformat()}] and "
                              f"[{a1.isoformat()}, {b1.isoformat()}] overlap; merge them")
    remounts = sorted(_times(where, "remounts", t.get("remounts", []), zone))
    periods_file = None
    if "periods_file" in t:
        periods_file = _path(where, "periods_file", t["periods_file"], root, check_files)
        real = periods_file.resolve()
        for folder, what in ((("data", "interim"), "the cache folder, which is deleted and "
                                                    "rewritten"),
                             (("data", "raw"), "the raw-data folder, which is never written"),
                             (("reports",), "the reports folder, whose files are replaced by "
                                            "every run")):
            if real.is_relative_to(root.joinpath(*folder).resolve()):
                raise ConfigError(
                    f"{where}.periods_file: {t['periods_file']!r} lies in {'/'.join(folder)}/, "
                    f"{what}; copy the reviewed CSV elsewhere, e.g. data/reviewed/{pid}.csv")
        from eits import fsutil

        if real.name in fsutil.owned_files(real.parent):  # an export, wherever it lies
            raise ConfigError(
                f"{where}.periods_file: {t['periods_file']!r} is a file the toolkit wrote (its "
                "folder's manifest lists it) and replaces on the next run; copy the reviewed "
                f"CSV elsewhere, e.g. data/reviewed/{pid}.csv")
        if periods_file.suffix.lower() != ".csv":
            raise ConfigError(f"{where}.periods_file: {t['periods_file']!r} is not a .csv file; "
                              "give the reviewed still-periods CSV")
    bc = t.get("bed_calibration_s")
    from eits.config.regimen import check_regimen

    regimen = {**study.regimen, **(check_regimen(f"{where}.regimen", t["regimen"])
                                   if "regimen" in t else {})}
    return PatientEntry(
        id=pid, recording=_path(where, "recording", t["recording"], root, check_files),
        sensor=_device(f"{where}.sensor", t["sensor"]),
        surgery_end=surgery_end, operated_eye=eye,
        night=_clock(where, "night", t["night"]) if "night" in t else None,
        bed_calibration_s=(_interval(where, "bed_calibration_s", bc, "seconds from the start")
                           if bc is not None else None),
        truth=_path(where, "truth", t["truth"], root, check_files) if "truth" in t else None,
        notes=_str(where, "notes", t.get("notes", "")),
        sensor_removed=removed, off_head=tuple(off_head), remounts=tuple(remounts),
        periods_file=periods_file, study=_study(where, t.get("study", {}), eye),
        device_clock=device_clock, clock_offset_s=clock_offset_s, regimen=regimen,
        timezone=study.timezone,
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
    # absolute at once: the study folder is fixed by the registry, not by where a later
    # step happens to run
    path = (Path(path) if path else Path(os.environ.get("EITS_REGISTRY", DEFAULT_REGISTRY))
            ).absolute()
    if not path.exists():
        raise ConfigError(f"registry {path} does not exist; copy the demo data/patients.toml")
    if not path.is_file():  # /dev/zero or a FIFO would never end (or hang) the read
        raise ConfigError(f"registry {path} is not a regular file (a folder, FIFO or "
                          "device); point EITS_REGISTRY at a patients.toml file")
    try:  # utf-8-sig: a byte-order mark that an editor added is not a TOML error
        raw = tomllib.loads(path.read_text(encoding="utf-8-sig"))
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise ConfigError(f"{path}: not valid TOML: {exc}") from None
    except RecursionError:
        raise ConfigError(f"{path}: not valid TOML for a registry: arrays or tables nested "
                          "too deeply; a registry needs at most a few levels") from None
    root = path.resolve().parent.parent
    unknown = set(raw) - {"sensors", "patients", "bench", "study"}
    if unknown:
        raise ConfigError(f"{path}: unknown table(s) {sorted(unknown)}; allowed: study, "
                          "sensors, patients, bench")
    for name in ("study", "sensors", "patients", "bench"):
        if not isinstance(raw.get(name, {}), dict):
            raise ConfigError(f"{path}: {name} must be tables like [{name}.<id>], found "
                              f"{name} = {raw[name]!r}")
    reg = Registry(path=path, study=_study_settings(path, raw.get("study", {})))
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
    folded: dict[str, str] = {}  # ids are folder names: p01 and P01 share one elsewhere
    for kind, table in (("patients", raw.get("patients", {})), ("bench", raw.get("bench", {}))):
        for i in table:
            other = folded.setdefault(str(i).casefold(), str(i))
            if other != str(i):
                raise ConfigError(f"{path}: [{kind}.{_key(i)}]: id {i!r} differs from {other!r} "
                                  "only in case; on a case-insensitive disk both would use one "
                                  "folder, so rename one of them")
    for pid, t in raw.get("patients", {}).items():
        reg.patients[pid] = _patient(path, root, pid, t, check_files, reg.study)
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


def output_rules(registry=None) -> dict:
    """What a command that creates files must not write (keywords of
    :func:`eits.fsutil.check_output`): ``protected``, the registry and every file it
    names, and ``raw_dirs``, its raw-data folder; with a registry that cannot be read (a
    typo while it is edited), the registry file itself and the ``data/raw`` beside it, so
    a broken registry never lifts the protection of what it stands for (the ``data/raw``
    folders on an output's path are refused all the same)."""
    if registry is not None and not isinstance(registry, (str, os.PathLike)):
        reg = registry
    else:
        try:
            reg = load_registry(registry, check_files=False)
        except (ConfigError, OSError):
            path = Path(registry or os.environ.get("EITS_REGISTRY", DEFAULT_REGISTRY))
            path = path.absolute()
            return {"protected": (path,), "raw_dirs": (path.parent / "raw",),
                    "registry_broken": path.exists()}
    return {"protected": tuple(reg.files()), "raw_dirs": (reg.raw_dir,),
            "registry_broken": False}
