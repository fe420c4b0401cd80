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
they follow one pattern, :data:`ID_PATTERN` = ``^[A-Za-z0-9_][A-Za-z0-9._-]{0,63}$``:
1 to 64 ASCII letters, digits, ``-``, ``_`` and ``.``, not starting with ``.``; no
spaces, no path separators, no other characters (so never ``.``, ``..`` or
``../raw``). Patient and bench ids must differ from each other. Sensor ids are the
device ids of the ``.cwa`` header (``eits info file.cwa``): decimal integers, written
as quoted table keys (``[sensors."5963777"]``). :func:`check_id` applies the rule to
an id given on the command line.

Times
-----
Clock times are ISO 8601 ``YYYY-MM-DDTHH:MM[:SS]`` strings (``"2026-03-02T11:30:00"``)
or TOML local date-times (``2026-03-02T11:30:00`` unquoted); day-first or month-first
dates (``"02/03/2026"``) are refused. Without a ``[study] timezone`` they are the
sensor's local clock, and a time-zone offset (``Z``, ``+01:00``) is refused. With one
(``"Europe/Amsterdam"``) they are the ward's wall clock in that zone, resolved at load
to one instant each (:mod:`eits.config.clock`: a time the zone skips is refused, one it
shows twice needs ``{ time = "...", fold = 0 or 1 }`` or an offset) and converted to
the device clock when the recording's start is known
(:meth:`PatientEntry.on_device_clock`). ``clock_offset_s`` corrects a device clock
known to be wrong. docs/registry.md, "Times", has the rules and an example.

Paths
-----
Paths in the registry are relative to the registry's root (the folder above
``data/``, :attr:`Registry.root`); :meth:`Registry.relative` gives the form to show
in reports and metadata, never an absolute path.
"""

from eits.config.entries import (
    CUBE_PROTOCOLS,
    DEFAULT_REGISTRY,
    DEFAULT_WEAR_H,
    DERIVED_FIELDS,
    ID_PATTERN,
    REPO_ROOT,
    SENSOR_ID_PATTERN,
    BenchEntry,
    ConfigError,
    PatientEntry,
    Registry,
    SensorEntry,
    StudyEntry,
    check_id,
)
from eits.config.load import load_registry, output_rules

__all__ = ["CUBE_PROTOCOLS", "DEFAULT_REGISTRY", "DEFAULT_WEAR_H", "DERIVED_FIELDS",
           "ID_PATTERN", "REPO_ROOT", "SENSOR_ID_PATTERN", "BenchEntry", "ConfigError",
           "PatientEntry", "Registry", "SensorEntry", "StudyEntry", "check_id",
           "load_registry", "output_rules"]
