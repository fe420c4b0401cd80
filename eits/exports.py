"""Per-patient exports for analysis outside the toolkit (R, SPSS, Python).

:func:`write_exports` writes, into a report folder (``reports/<id>/``), the tables a
statistician needs, under fixed names (:data:`EXPORT_FILES`): the epoch table (CSV and
Parquet), the hourly table, the deviation episodes, the off-head spells, the compliance
table, the still periods the drift model used, and ``quality.json`` (the data quality of
the recording: calibration, drift-model fallbacks, warnings). Every column and key is
described in ONE data dictionary, ``docs/exports.md``.

CSV conventions (so a file loads without reading this code): UTF-8, comma separated,
a header row, decimal point ``.``, booleans 1 (true) and 0 (false), missing values empty,
date-times ``YYYY-MM-DD HH:MM:SS.ffffff`` on the sensor's local clock. The Parquet epoch table
holds the same columns with their native types (booleans, timestamps).

Every file is written atomically (:func:`eits.fsutil.atomic_path`: a temporary file in
the same folder, then :func:`os.replace`).
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import pandas as pd

from eits import fsutil, posture

__all__ = ["EXPORT_FILES", "FILES", "PERIOD_EXPORT_COLUMNS", "quality", "tables",
           "write_exports", "drift_fallbacks"]

#: Export file name -> what it holds (the section of docs/exports.md describing it).
FILES = {
    "epochs.csv": "Epoch table",
    "epochs.parquet": "Epoch table",
    "hourly.csv": "Hourly table",
    "episodes.csv": "Deviation episodes",
    "off_head.csv": "Off-head spells",
    "compliance.csv": "Compliance table",
    "periods.csv": "Still periods",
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
        "warnings_count": len(texts),
        "warnings": " | ".join(" ".join(str(w).split()) for w in texts),
    }
    return posture.json_safe(out)


def _periods(periods: pd.DataFrame) -> pd.DataFrame:
    out = pd.DataFrame(index=periods.index)
    for name, col in PERIOD_EXPORT_COLUMNS.items():
        out[name] = periods[col].to_numpy() if col in periods else np.nan
    for name in ("start", "end"):
        out[name] = pd.to_datetime(out[name], unit="s").dt.round("us")
    return out.reset_index(drop=True)


def tables(res, ep: posture.Epochs | None = None) -> dict:
    """Every export of a processed result, in memory: file name -> DataFrame (the two
    epoch files share one table) or, for ``quality.json``, a dict."""
    ep = ep if ep is not None else res.posture()
    epochs = posture.export_epochs(ep)
    comp = posture.compliance(ep)
    comp.index.name = "window"
    return {
        "epochs.csv": epochs, "epochs.parquet": epochs,
        "hourly.csv": posture.hourly(ep),
        "episodes.csv": posture.episodes(ep),
        "off_head.csv": posture.off_head(ep),
        "compliance.csv": comp.reset_index(),
        "periods.csv": _periods(res.periods),
        "quality.json": quality(res, ep),
    }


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
    """Read an export CSV back (date-time columns parsed), as a user would in pandas."""
    df = pd.read_csv(path)
    for c in time_columns:
        if c in df and not pd.api.types.is_datetime64_any_dtype(df[c]) and (
                pd.api.types.is_string_dtype(df[c]) or df[c].isna().all()):
            df[c] = pd.to_datetime(df[c], format="ISO8601")
    return df

