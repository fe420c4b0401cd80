"""Clocks: the study's time zone, each registry time resolved in it, and the device clock.

The ward writes wall-clock times in the study zone (``[study] timezone``, an IANA name);
the device clock keeps the time it was set to at configuration, a fixed UTC offset that
does not change with daylight saving. :func:`in_zone` resolves a written wall-clock time
to one instant (a time that does not exist, 02:30 on the spring night, is refused; one
that exists twice, 02:30 on the autumn night, is refused unless the entry says which:
``fold`` or an explicit offset, as in PEP 495). :class:`DeviceClock` maps those instants
onto the naive device clock once the recording's start is known, and device times back
to local time for exports. docs/registry.md, "Times", gives the rules.
"""

from __future__ import annotations

import datetime as dt
import re
from dataclasses import dataclass
from zoneinfo import ZoneInfo, ZoneInfoNotFoundError

import pandas as pd

from eits.config.entries import ConfigError

_UTC = dt.UTC
_OFFSET_RE = re.compile(r"([+-])(\d{2}):(\d{2})")


def offset_text(seconds: float) -> str:
    """A UTC offset as ``+HH:MM`` (3600 -> ``"+01:00"``)."""
    s = int(round(seconds))
    sign = "-" if s < 0 else "+"
    h, m = divmod(abs(s) // 60, 60)
    return f"{sign}{h:02d}:{m:02d}"


def zone(where: str, value) -> ZoneInfo:
    """The IANA time zone ``value`` (``"Europe/Amsterdam"``), from the system's zone data
    or the ``tzdata`` package."""
    hint = ("give the IANA name of the region whose clocks the ward shows, like "
            "\"Europe/Amsterdam\", not an offset or an abbreviation like \"CET\"")
    if not isinstance(value, str) or not value or value != value.strip() or (
            "/" not in value and value != "UTC"):
        raise ConfigError(f"{where}: {value!r} is not a region's time-zone name; {hint}")
    try:
        return ZoneInfo(value)
    except (ZoneInfoNotFoundError, ValueError, OSError):
        raise ConfigError(f"{where}: unknown time zone {value!r}; {hint} (the names are "
                          "those of the tz database, installed with the tzdata package)"
                          ) from None


def utc_offset(where: str, value) -> str:
    """A fixed UTC offset written ``"+HH:MM"``, checked and returned as written."""
    m = _OFFSET_RE.fullmatch(value) if isinstance(value, str) else None
    if not m or int(m.group(2)) > 14 or int(m.group(3)) >= 60:
        raise ConfigError(f"{where}: expected a UTC offset \"+HH:MM\" (the offset the device "
                          f"clock was set to, e.g. \"+01:00\" for Central European standard "
                          f"time, \"+00:00\" for UTC), found {value!r}")
    return value


def offset_seconds(text: str) -> float:
    """``"+01:30"`` -> 5400.0."""
    m = _OFFSET_RE.fullmatch(text)
    s = 3600 * int(m.group(2)) + 60 * int(m.group(3))
    return float(-s if m.group(1) == "-" else s)


def _exists(naive: dt.datetime, z: ZoneInfo, fold: int) -> bool:
    d = naive.replace(tzinfo=z, fold=fold)
    return d.astimezone(_UTC).astimezone(z).replace(tzinfo=None) == naive


def in_zone(where: str, text, naive: dt.datetime, z: ZoneInfo, *, fold: int | None = None,
            offset_s: float | None = None) -> pd.Timestamp:
    """The instant a wall-clock time ``naive`` of zone ``z`` names, as a zone-aware
    Timestamp.

    A time the zone skips (the clocks go forward) is refused. A time the zone shows twice
    (the clocks go back) is refused unless ``fold`` (0: the first, before the change; 1:
    the second) or ``offset_s`` (the written UTC offset, which must be one of the two)
    says which. An offset must be the zone's own at that time; ``fold`` is only for a
    time shown twice. Each refusal is one ConfigError naming ``where``, ``text`` and the
    fix.
    """
    o0 = naive.replace(tzinfo=z, fold=0).utcoffset()
    o1 = naive.replace(tzinfo=z, fold=1).utcoffset()
    day, hm = f"{naive:%Y-%m-%d}", f"{naive:%H:%M}"
    if not _exists(naive, z, 0) and not _exists(naive, z, 1):
        later = naive + (max(o0, o1) - min(o0, o1))
        raise ConfigError(
            f"{where}: {text!r} does not exist in {z.key}: the clocks went forward from "
            f"{offset_text(min(o0, o1).total_seconds())} to "
            f"{offset_text(max(o0, o1).total_seconds())} that night, so no clock showed {hm} "
            f"on {day}; a clock not yet put forward showed {hm} at {later:%H:%M} new time: "
            f"write \"{later:%Y-%m-%dT%H:%M:%S}\", or correct the time")
    twice = o0 != o1
    if fold is not None and not twice:
        raise ConfigError(f"{where}: {text!r} happens once in {z.key}; fold is only for a "
                          "time the clocks show twice (the night they go back): remove it")
    if offset_s is not None:
        offsets = {0: o0.total_seconds(), 1: o1.total_seconds()}
        hits = [f for f, o in offsets.items() if o == offset_s]
        if not hits:
            ours = " or ".join(sorted({offset_text(o) for o in offsets.values()}))
            raise ConfigError(f"{where}: {text!r}: {offset_text(offset_s)} is not the offset "
                              f"of {z.key} at {day} {hm} (it is {ours}); correct the offset, "
                              "or write the wall-clock time without one")
        fold = hits[0]
    elif twice and fold is None:
        raise ConfigError(
            f"{where}: {text!r} happens twice in {z.key} (the clocks went back that night); "
            f"say which: {{ time = \"{naive:%Y-%m-%dT%H:%M:%S}\", fold = 0 }} for the first "
            f"({offset_text(o0.total_seconds())}, before the change) or fold = 1 for the "
            f"second ({offset_text(o1.total_seconds())}), or write the offset, e.g. "
            f"\"{naive:%Y-%m-%dT%H:%M:%S}{offset_text(o1.total_seconds())}\"")
    return pd.Timestamp(naive.replace(tzinfo=z, fold=fold or 0))


@dataclass(frozen=True)
class DeviceClock:
    """How a recording's device clock relates to the registry's times.

    Attributes
    ----------
    timezone : str or None
        The study zone the registry's times are written in; None: they are the device
        clock's own times (no conversion but ``clock_offset_s``).
    utc_offset_s : float or None
        The fixed UTC offset the device clock was set to at configuration, s (3600 for
        +01:00); None without a zone.
    clock_offset_s : float
        How far the device clock was ahead of the right time, s (negative: behind).

    A registry instant ``t`` is, on the device clock, ``t`` in UTC + ``utc_offset_s`` +
    ``clock_offset_s`` (without a zone: ``t`` + ``clock_offset_s``).
    """

    timezone: str | None = None
    utc_offset_s: float | None = None
    clock_offset_s: float = 0.0

    @classmethod
    def at_start(cls, timezone: str | None, device_clock: str | None, clock_offset_s: float,
                 start_s: float) -> DeviceClock:
        """The device clock of a recording that starts at ``start_s`` (s since 1970 on the
        device clock): ``device_clock`` ("+HH:MM") when given, else the zone's offset at
        the start (the device shows the local time it was set to; a start in the hour
        the clocks go back is taken as before the change, fold 0)."""
        if timezone is None:
            return cls(None, None, float(clock_offset_s))
        if device_clock is not None:
            off = offset_seconds(device_clock)
        else:
            right = (pd.Timestamp(start_s, unit="s")
                     - pd.Timedelta(seconds=clock_offset_s)).floor("s")
            local = right.to_pydatetime().replace(tzinfo=ZoneInfo(timezone), fold=0)
            off = local.utcoffset().total_seconds()
        return cls(timezone, float(off), float(clock_offset_s))

    @property
    def _shift(self) -> pd.Timedelta:
        return pd.Timedelta(seconds=(self.utc_offset_s or 0.0) + self.clock_offset_s)

    def to_device(self, t) -> pd.Timestamp:
        """A registry time (zone-aware with a zone, naive without) on the device clock."""
        t = pd.Timestamp(t)
        if self.timezone is None:
            return t + pd.Timedelta(seconds=self.clock_offset_s)
        return t.tz_convert("UTC").tz_localize(None) + self._shift

    def to_local(self, times):
        """Device-clock times (a naive Timestamp or datetime Series) as the right local
        times: zone-aware in the study zone, or naive without a zone."""
        shifted = times - self._shift
        if self.timezone is None:
            return shifted
        if isinstance(shifted, pd.Series):
            return shifted.dt.tz_localize("UTC").dt.tz_convert(self.timezone)
        return pd.Timestamp(shifted).tz_localize("UTC").tz_convert(self.timezone)
