"""Per-patient exports for analysis outside the toolkit (R, SPSS, Python).

:func:`write_exports` writes, into a report folder (``reports/<id>/``), the tables a
statistician needs, under fixed names (:data:`EXPORT_FILES`): the epoch table (CSV and
Parquet), the hourly table, the deviation episodes, the off-head spells, the compliance
table, the still periods the drift model used, and ``quality.json`` (the data quality of
the recording: calibration, drift-model fallbacks, warnings). Every column and key is
described in ONE data dictionary, ``docs/exports.md``.

CSV conventions (so a file loads without reading this code): UTF-8, comma separated,
a header row, column names in snake_case with the unit last (``tilt_from_supine_deg``),
decimal point ``.``, booleans 1 (true) and 0 (false), missing values empty, date-times
to the millisecond, ``YYYY-MM-DD HH:MM:SS.fff`` on the sensor's local clock (sample
times are float seconds since 1970: their last microseconds are rounding, not
information); with a study time zone (registry ``[study] timezone``) the right local
time in ISO 8601 with its offset, ``YYYY-MM-DDTHH:MM:SS.fff+HH:MM``, so the hour the
clocks change is neither lost nor doubled. The Parquet epoch table holds the same
columns with their native types (booleans, timestamps to the millisecond, zone-aware
with a study time zone).

:func:`deidentified` gives the same tables for a statistician outside the hospital: times
as hours since the end of surgery, no calendar date, clock time, device serial, file
name or free text (docs/exports.md, "De-identified export"); :func:`check_deidentified`
refuses a file that still holds one.

Every file is written atomically (:func:`eits.fsutil.atomic_path`: a temporary file in
the same folder, then :func:`os.replace`).
"""

from __future__ import annotations

import io
import json
import os
import re
from pathlib import Path

import numpy as np
import pandas as pd

from eits import fsutil, posture, regimen

__all__ = ["EXPORT_FILES", "FILES", "PERIOD_EXPORT_COLUMNS", "quality", "tables",
           "write_exports", "drift_fallbacks", "deidentified", "check_deidentified",
           "export_bytes"]

#: Export file name -> what it holds (the section of docs/exports.md describing it).
FILES = {
    "epochs.csv": "Epoch table",
    "epochs.parquet": "Epoch table",
    "hourly.csv": "Hourly table",
    "episodes.csv": "Deviation episodes",
    "off_head.csv": "Off-head spells",
    "compliance.csv": "Compliance table",
    "periods.csv": "Still periods",
    "daily.csv": "Daily table",
    "quality.json": "Data quality",
}
#: fnmatch patterns of the files :func:`write_exports` writes (a report run owns them).
EXPORT_FILES = tuple(FILES)

#: Still-period export column -> source column of the periods table
#: (:func:`eits.stationary.still_periods`).
PERIOD_EXPORT_COLUMNS = {
    "start": "t_start_s", "end": "t_end_s", "duration_s": "duration_s",
    "t_start_s": "t_start_s", "t_end_s": "t_end_s",
    "gyr_x_dps": "gyr_x_dps", "gyr_y_dps": "gyr_y_dps", "gyr_z_dps": "gyr_z_dps",
    "temp_c": "temp_c", "grav_x": "grav_x", "grav_y": "grav_y", "grav_z": "grav_z",
}


def drift_fallbacks(warnings: list[str], drift_model: str) -> int:
    """Number of drift-model fallback warnings among ``warnings``.

    :mod:`eits.drift` words each fallback ``"<recording>: <model>: ..."`` (no still
    period, none in the first hour, too small a temperature range), so a warning holding
    ``": <model>: "`` (the model's name before any ``" (fallback"`` suffix) is one.
    """
    base = str(drift_model or "").split(" (fallback")[0]
    if not base:
        return 0
    return sum(f": {base}: " in str(w) for w in warnings)


def quality(res, ep: posture.Epochs | None = None) -> dict:
    """The data quality of a processed result as a flat JSON-safe dict (keys in
    docs/exports.md, section "Data quality").

    Parameters
    ----------
    res : eits.pipeline.Processed
    ep : Epochs, optional
        ``res.posture()`` when already computed (its worn-window warnings are counted).
    """
    ep = ep if ep is not None else res.posture()
    qc = res.qc
    cal = res.calibration
    texts = [*res.warnings, *ep.warnings]
    model = qc.get("drift_model")
    periods = qc.get("periods") or {}
    out = {
        "patient": res.patient.id,
        "key": res.key,
        "device_id": qc.get("device_id"),
        "firmware": qc.get("firmware"),
        "fs_hz": qc.get("fs_hz"),
        "n_samples": qc.get("n_samples"),
        "duration_h": qc["duration_s"] / 3600 if qc.get("duration_s") is not None else None,
        "calibrated": bool(qc.get("calibrated", not cal.is_identity)),
        "calibration_gyr_method": cal.gyr_method,
        "calibration_acc_method": cal.acc_method,
        "calibration_protocol": cal.protocol,
        "calibration_date": cal.date,
        "drift_model": model,
        "drift_model_requested": res.params.get("drift_model"),
        "drift_fallback_none": bool(model and "(fallback: none)" in str(model)),
        "drift_fallbacks": drift_fallbacks(texts, res.params.get("drift_model") or model),
        "orientation": qc.get("orientation"),
        "periods_used": periods.get("used", int(len(res.periods))),
        "periods_reviewed_file": periods.get("reviewed_file"),
        "blocks_in_file": qc.get("n_blocks_in_file"),
        "blocks_skipped": qc.get("n_blocks_skipped"),
        "truncated_bytes": qc.get("truncated_bytes"),
        "clipped_acc": sum(qc.get("clipped_acc") or [0]) if "clipped_acc" in qc else None,
        "clipped_gyr": sum(qc.get("clipped_gyr") or [0]) if "clipped_gyr" in qc else None,
        "protocol_mismatch": qc.get("protocol_mismatch"),
        "warnings_count": len(texts),
        "warnings": " | ".join(" ".join(str(w).split()) for w in texts),
    }
    return posture.json_safe(out)


def _periods(periods: pd.DataFrame) -> pd.DataFrame:
    out = pd.DataFrame(index=periods.index)
    for name, col in PERIOD_EXPORT_COLUMNS.items():
        out[name] = periods[col].to_numpy() if col in periods else np.nan
    for name in ("start", "end"):
        out[name] = pd.to_datetime(out[name], unit="s")
    return out.reset_index(drop=True)


#: The date-time columns of each export (device clock in memory, right local time written).
TIME_COLUMNS = {"epochs.csv": ("time",), "episodes.csv": ("start",),
                "off_head.csv": ("start", "end"), "periods.csv": ("start", "end"),
                "daily.csv": ("start",)}
#: The precision of every exported date-time.
TIME_RESOLUTION = "ms"


def _device_tables(res, ep: posture.Epochs) -> dict:
    """The exports with every date-time on the device clock, to the millisecond
    (:data:`TIME_RESOLUTION`)."""
    epochs = posture.export_epochs(ep)
    comp = posture.compliance(ep)
    comp.index.name = "window"
    out = {
        "epochs.csv": epochs, "epochs.parquet": epochs,
        "hourly.csv": posture.hourly(ep),
        "episodes.csv": posture.episodes(ep),
        "off_head.csv": posture.off_head(ep),
        "compliance.csv": comp.reset_index(),
        "periods.csv": _periods(res.periods),
        "daily.csv": regimen.days_table(ep, res.regimen()),
        "quality.json": quality(res, ep),
    }
    for name, cols in TIME_COLUMNS.items():
        for c in cols:
            out[name][c] = pd.to_datetime(out[name][c]).dt.round(TIME_RESOLUTION)
    return out


def _first_clock(ep: posture.Epochs) -> pd.Series:
    """Device-clock time of the first included epoch of each hour since surgery (the
    hourly table's ``clock``), indexed by the hour."""
    d = ep.df[ep.df["included"]]
    return d["clock"].groupby(np.floor(d["hours_since_surgery"]).astype(int)).first()


def tables(res, ep: posture.Epochs | None = None) -> dict:
    """Every export of a processed result, in memory: file name -> DataFrame (the two
    epoch files share one table) or, for ``quality.json``, a dict. Date-times are the
    right local time (:meth:`eits.config.PatientEntry.local`: zone-aware with a study time
    zone, corrected by ``clock_offset_s``); the device clock's own when the registry gives
    neither."""
    ep = ep if ep is not None else res.posture()
    out = _device_tables(res, ep)
    entry = res.patient
    if getattr(entry, "clock", None) is None:
        return out
    for name, cols in TIME_COLUMNS.items():
        df = out[name]
        for c in cols:
            df[c] = entry.local(pd.to_datetime(df[c]))
    hr = out["hourly.csv"]
    if len(hr):
        first = entry.local(_first_clock(ep))
        hr["clock"] = first.reindex(hr["hour"].to_numpy()).dt.strftime("%H:%M").to_numpy()
    return out


# =========================================================================== de-identified
#: ``quality.json`` keys a de-identified export leaves out (ids, serial, dates, file
#: names, free text) and the one it adds instead of the reviewed file's name.
DEIDENTIFIED_DROPPED_QUALITY = ("key", "device_id", "calibration_date",
                                "periods_reviewed_file", "warnings")


def _hours_since(times, surgery_end: pd.Timestamp) -> np.ndarray:
    """Device-clock times as hours since the end of surgery."""
    t = pd.to_datetime(pd.Series(times))
    return ((t - surgery_end).dt.total_seconds() / 3600).to_numpy(np.float64)


def deidentified(res, ep: posture.Epochs | None = None, *, code: str,
                 hour_of_day: bool = True) -> dict:
    """The exports of :func:`tables` for use outside the hospital (docs/exports.md,
    "De-identified export"): every date-time as hours since the end of surgery, no
    calendar date or clock time (with ``hour_of_day`` the local clock hour 0-23 stays, as
    ``hour_of_day`` in the epoch and hourly tables), the patient as ``code``, no cache key,
    device serial, calibration date, file name or warning text.
    """
    ep = ep if ep is not None else res.posture()
    out = _device_tables(res, ep)
    t0 = pd.Timestamp(ep.surgery_end)
    entry = res.patient

    def local_hour(times) -> np.ndarray:
        local = entry.local(pd.to_datetime(pd.Series(times)))
        return local.dt.hour.to_numpy(np.int8)

    epochs = out["epochs.csv"].drop(columns=["time"])
    if hour_of_day:
        at = epochs.columns.get_loc("hours_since_surgery") + 1
        epochs.insert(at, "hour_of_day", local_hour(ep.df["clock"].to_numpy()))
    hr = out["hourly.csv"].drop(columns=["clock"], errors="ignore")
    if hour_of_day:
        first = _first_clock(ep).reindex(hr["hour"].to_numpy()) if len(hr) else []
        hr.insert(1 if len(hr.columns) else 0, "hour_of_day",
                  local_hour(np.asarray(first, dtype="datetime64[ns]")))
    spells = out["off_head.csv"]
    spells = pd.DataFrame({"start_hours_since_surgery": _hours_since(spells["start"], t0),
                           "end_hours_since_surgery": _hours_since(spells["end"], t0),
                           **{c: spells[c].to_numpy() for c in ("duration_min", "source",
                                                                 "reason")}})
    periods = out["periods.csv"]
    periods = pd.DataFrame({"start_hours_since_surgery": _hours_since(periods["start"], t0),
                            "end_hours_since_surgery": _hours_since(periods["end"], t0),
                            **{c: periods[c].to_numpy() for c in periods.columns
                               if c not in ("start", "end", "t_start_s", "t_end_s")}})
    q = {k: v for k, v in out["quality.json"].items() if k not in DEIDENTIFIED_DROPPED_QUALITY}
    q["patient"] = code
    q["periods_reviewed"] = out["quality.json"].get("periods_reviewed_file") is not None
    return {"epochs.csv": epochs, "epochs.parquet": epochs, "hourly.csv": hr,
            "episodes.csv": out["episodes.csv"].drop(columns=["start"]),
            "off_head.csv": spells, "compliance.csv": out["compliance.csv"],
            "periods.csv": periods, "daily.csv": out["daily.csv"].drop(columns=["start"]),
            "quality.json": q}


_MONTHS = (r"(?:jan|feb|m[aä]r|mrt|apr|ma[iy]|mei|jun|jul|aug|sep|o[ck]t|nov|de[cz])"
           r"[a-zäé]*\.?")
#: What no de-identified file may hold: a calendar date (year first or last, with '-',
#: '/' or '.', or a month's name in English, Dutch or German) or a clock time.
_IDENTIFYING = {
    "a calendar date": re.compile(
        r"\b\d{4}[/.-]\d{1,2}[/.-]\d{1,2}\b|\b\d{1,2}[/.-]\d{1,2}[/.-]\d{2,4}\b"
        rf"|\b\d{{1,2}}\.?\s*{_MONTHS}\s*(?:\d{{2,4}})?\b|\b{_MONTHS}\s+\d{{1,2}},?\s+\d{{2,4}}\b",
        re.IGNORECASE),
    "a clock time": re.compile(r"\b\d{1,2}:\d{2}\b|\b\d{1,2}h\d{2}\b"),
}
#: A number that is a date written without separators (YYYYMMDD) or a Unix time (s or
#: ms, 1998-2039): in a value the registry gave (a covariate), it identifies.
_COMPACT_DATE = re.compile(r"(?:19|20)\d{2}(?:0[1-9]|1[0-2])(?:0[1-9]|[12]\d|3[01])")


def _registry_value_identifies(v, words: set[str]) -> str | None:
    """Why a value the registry gave (a covariate or study column) identifies, or None:
    a compact date, a Unix time, or an id or serial, whether text or number."""
    if isinstance(v, bool) or v is None or (isinstance(v, float) and not np.isfinite(v)):
        return None
    if isinstance(v, int | float | np.integer | np.floating):
        x = float(v)
        text = f"{int(x)}" if x.is_integer() else f"{x:g}"
        if 9e8 <= abs(x) <= 2.2e9 or 9e11 <= abs(x) <= 2.2e12:
            return f"a Unix time ({text})"
    else:
        text = str(v).strip()
    if _COMPACT_DATE.fullmatch(text):
        return f"a calendar date ({text!r})"
    if text in words:
        return f"the identifier {text!r}"
    return None


def _strings(table) -> list[str]:
    """The column names and text cells of a table (keys and text values of a dict)."""
    if isinstance(table, dict):
        return [str(k) for k in table] + [v for v in table.values() if isinstance(v, str)]
    out = [str(c) for c in table.columns]
    for c in table.columns:
        if table[c].dtype == object or pd.api.types.is_string_dtype(table[c].dtype):
            out += [v for v in table[c].dropna().unique() if isinstance(v, str)]
    return out


def check_deidentified(name: str, table, words=()) -> None:
    """Raise ValueError naming ``name`` if a de-identified export file (a DataFrame, or
    the dict of ``quality.json``) holds a calendar date or a clock time anywhere in its
    written form, or one of ``words`` (the study's patient ids, device serials, annotation
    texts) as a whole word in a column name or a text cell."""
    text = export_bytes(name.replace(".parquet", ".csv"), table).decode("utf-8")
    for what, pattern in _IDENTIFYING.items():
        m = pattern.search(text)
        if m:
            raise ValueError(f"de-identified {name} holds {what} ({m.group(0)!r}); nothing "
                             "identifying may leave in it: remove the registry value that "
                             "carries it (a covariate, say)")
    words_set = {str(w).strip() for w in words} - {""}
    if isinstance(table, pd.DataFrame):  # what the registry gave, number or text
        for c in [c for c in table.columns if str(c).startswith(("cov_", "study_"))]:
            for v in table[c].dropna().unique():
                why = _registry_value_identifies(v, words_set)
                if why:
                    raise ValueError(f"de-identified {name} holds {why} in {c}; nothing "
                                     "identifying may leave in it: remove or recode that "
                                     "registry value")
    cells = _strings(table)
    for w in words_set:
        word = re.compile(rf"(?<![\w.-]){re.escape(w)}(?![\w-]|\.\w)")
        if any(word.search(c) for c in cells):
            raise ValueError(f"de-identified {name} holds the identifier {w!r}; nothing "
                             "identifying may leave in it")


def export_bytes(name: str, table) -> bytes:
    """One export file's content (the conventions of :func:`write_exports`)."""
    if name.endswith(".json"):
        return json.dumps(table, indent=1, allow_nan=False).encode("utf-8")
    if name.endswith(".parquet"):
        df = table.copy()
        df.attrs = {}
        buf = io.BytesIO()
        df.to_parquet(buf, index=False)
        return buf.getvalue()
    return _for_csv(table).to_csv(index=False, float_format="%.6f", date_format=_TIME_FMT,
                                  lineterminator="\n").encode("utf-8")


#: A text cell starting with one of these is a formula to a spreadsheet (CSV injection).
_FORMULA_START = ("=", "+", "-", "@", "\t", "\r")


def as_text_cell(v):
    """A text value a spreadsheet shows as text: one starting with ``= + - @``, a tab or a
    carriage return gets a leading ``'`` (OWASP's advice for CSV files); other values as
    they are."""
    if isinstance(v, str) and v.startswith(_FORMULA_START):
        return "'" + v
    return v


def _for_csv(df: pd.DataFrame) -> pd.DataFrame:
    """Booleans as 1/0 (SPSS reads them as numbers); text that a spreadsheet would take
    for a formula prefixed with ``'`` (:func:`as_text_cell`); everything else unchanged."""
    out = df.copy()
    for c in out.columns:
        if isinstance(out[c].dtype, pd.DatetimeTZDtype):  # ISO 8601 with the offset
            tz = out[c].dt.tz  # rounded on the instants (a wall time may be ambiguous)
            ms = out[c].dt.tz_convert("UTC").dt.round(TIME_RESOLUTION).dt.tz_convert(tz)
            iso = ms.dt.strftime("%Y-%m-%dT%H:%M:%S.%f%z")
            out[c] = iso.str.slice(0, -8) + iso.str.slice(-5, -2) + ":" + iso.str.slice(-2)
            continue
        if pd.api.types.is_datetime64_dtype(out[c].dtype):  # to the millisecond
            out[c] = out[c].dt.round(TIME_RESOLUTION).dt.strftime(_TIME_FMT).str.slice(0, -3)
            continue
        if (out[c].dtype == object or pd.api.types.is_string_dtype(out[c].dtype)) and \
                out[c].map(lambda v: isinstance(v, str) and v.startswith(_FORMULA_START)).any():
            out[c] = out[c].map(as_text_cell)
        if out[c].dtype == bool:
            out[c] = out[c].astype(np.int8)
        elif isinstance(out[c].dtype, pd.BooleanDtype):
            out[c] = out[c].astype("Int8")
        elif out[c].dtype == object and len(out[c]) and out[c].map(
                lambda v: isinstance(v, bool | np.bool_)).all():
            out[c] = out[c].astype(np.int8)
    return out


_TIME_FMT = "%Y-%m-%d %H:%M:%S.%f"


def _write_csv(df: pd.DataFrame, path: Path, owned: str | None = None) -> None:
    with fsutil.atomic_path(path, owned=owned) as tmp:
        _for_csv(df).to_csv(tmp, index=False, float_format="%.6f", date_format=_TIME_FMT,
                            lineterminator="\n")


def write_exports(res, folder: str | os.PathLike, *, ep: posture.Epochs | None = None,
                  owned: str | None = "report") -> list[Path]:
    """Write a patient's exports into ``folder`` (atomically, fixed names).

    Parameters
    ----------
    res : eits.pipeline.Processed
        The processed result the report shows.
    folder : path
        The report folder being assembled (``reports/<id>/`` or its temporary twin);
        created if needed.
    ep : Epochs, optional
        ``res.posture()`` if the caller has it (saves recomputing the worn window).

    Returns
    -------
    list of Path
        The files written, in :data:`EXPORT_FILES` order.
    """
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    written = []
    for name, table in tables(res, ep).items():
        path = folder / name
        if name.endswith(".json"):
            fsutil.write_text(path, json.dumps(table, indent=1, allow_nan=False),
                              owned=owned)
        elif name.endswith(".parquet"):
            df = table.copy()
            df.attrs = {}
            with fsutil.atomic_path(path, owned=owned) as tmp:
                df.to_parquet(tmp, index=False)
        else:
            _write_csv(table, path, owned=owned)
        written.append(path)
    return written


def read_csv(path: str | os.PathLike, time_columns=("time", "start", "end")) -> pd.DataFrame:
    """Read an export CSV back (date-time columns parsed), as a user would in pandas; times
    written with their offset come back as UTC (``tz_convert`` gives local time)."""
    df = pd.read_csv(path)
    for c in time_columns:
        if c in df and not pd.api.types.is_datetime64_any_dtype(df[c]) and (
                pd.api.types.is_string_dtype(df[c]) or df[c].isna().all()):
            aware = df[c].dropna().astype(str).str.contains(r"[+-]\d{2}:\d{2}$").any()
            df[c] = pd.to_datetime(df[c], format="ISO8601", utc=bool(aware))
    return df

