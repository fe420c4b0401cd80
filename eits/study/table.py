"""The study table: one row per patient from its stored result, its exports and its
registry ``study`` table (:func:`patients_table`), and the data-quality overview."""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import pandas as pd

from eits import exports
from eits.study.settings import (
    DAY_COLUMNS,
    OUTCOME_KEYS,
    QUALITY_COLUMNS,
    SUMMARY_COLUMNS,
    WEAR_DAYS,
    StudyParams,
    day_column,
    day_of_column,
)


def _registry(registry=None):
    """The registry given (loaded, or its path), else the default one; files are not
    checked on load (a missing recording is that patient's error, not the study's)."""
    from eits.config import load_registry

    if registry is not None and not isinstance(registry, (str, os.PathLike)):
        return registry
    return load_registry(registry or None, check_files=False)


def _read_json(path: Path) -> dict | None:
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None


def one_line(exc: BaseException) -> str:
    """An error as one line: its type and message, whitespace collapsed."""
    msg = " ".join(str(exc).split())
    return f"{type(exc).__name__}: {msg}" if msg else type(exc).__name__


# =========================================================================== the table
def _stored(pid: str, key: str | None, registry):
    """A patient's processed result ``key`` from the store (``data/interim/<pid>/``),
    its files checked against the manifest (:func:`eits.pipeline.load`)."""
    from eits import pipeline

    if not key:
        raise FileNotFoundError(f"{pid}: no processed result; run `eits report {pid}`")
    return pipeline.load(pid, key, registry=registry)


def _patient_exports(res, ep=None) -> dict:
    """``quality``, ``hourly`` and ``episodes`` of a processed result (the tables of its
    report's exports, :func:`eits.exports.tables`, computed from the store)."""
    from eits import posture

    ep = ep if ep is not None else res.posture()
    return {"quality": exports.quality(res, ep), "hourly": posture.hourly(ep),
            "episodes": posture.episodes(ep)}


def patient_row(pid: str, reports_dir: Path, registry, key: str | None = None) -> dict:
    """One patient's row of the study table (see :data:`SUMMARY_COLUMNS`,
    :data:`QUALITY_COLUMNS`) from its processed result ``key`` in the store, never from a
    page's output (an edited ``summary.json`` cannot reach the study); raises if the
    report or the result is missing. ``key`` defaults to the key of the report's
    ``summary.json``."""
    folder = reports_dir / pid
    if key is None:
        s = _read_json(folder / "summary.json")
        if s is None:
            raise FileNotFoundError(f"{pid}: no report ({registry.relative(folder)}/"
                                    "summary.json)")
        key = s.get("key")
    from eits import posture, regimen

    res = _stored(pid, key, registry)
    ep = res.posture()
    s = res.summary()
    ex = _patient_exports(res, ep)
    row = {c: s.get(c) for c in SUMMARY_COLUMNS}
    local = res.patient.local  # the right local time (a study time zone, clock_offset_s)
    if getattr(res.patient, "clock", None) is not None:
        row["surgery_end"] = local(pd.Timestamp(ep.surgery_end)).isoformat()
        row["removal_time"] = (local(pd.Timestamp(ep.removal)).isoformat()
                               if ep.removal is not None else None)
    row["removal_hours_since_surgery"] = (
        (ep.removal - ep.surgery_end).total_seconds() / 3600 if ep.removal is not None
        else None)
    eps = ex["episodes"]
    if len(eps):
        i = int(eps["duration_min"].to_numpy().argmax())
        # rounded on the device clock: an aware time rounds in wall time, which fails in
        # the hour the clocks repeat
        row["episodes_longest_start"] = local(pd.Timestamp(eps["start"].iloc[i]).round(
            "ms")).isoformat()
        row["episodes_longest_hours_since_surgery"] = float(eps["hours_since_surgery"].iloc[i])
    else:
        row["episodes_longest_start"] = None
        row["episodes_longest_hours_since_surgery"] = None
    hr = ex["hourly"]
    row["upright_min"] = float(hr["upright_min"].sum()) if len(hr) else 0.0
    q = ex["quality"] or {}
    row.update({c: q.get(c) for c in QUALITY_COLUMNS})
    row.update(day_values(regimen.days_table(ep, res.regimen())))
    row["key"] = key
    return {k: posture.json_safe(v) for k, v in row.items()}


def day_values(days: pd.DataFrame) -> dict:
    """A patient's per-day columns (:data:`~eits.study.settings.DAY_COLUMNS`, one set per
    day of :func:`eits.regimen.days_table`) and its days with recorded time
    (``wear_days``)."""
    out = {WEAR_DAYS: int((days["recorded_h"] > 0).sum())}
    for r in days.to_dict("records"):
        for name in DAY_COLUMNS:
            out[day_column(int(r["day"]), name)] = r[name]
    return out


#: The first columns of the study table, in order (the rest follow).
LEAD_COLUMNS = ("patient", "status", "error", "report")


def patients_table(registry=None, reports_dir: str | os.PathLike | None = None, *,
                   errors: dict | None = None, checksums: dict | None = None,
                   keys: dict | None = None) -> pd.DataFrame:
    """One row per registered patient (columns in docs/exports.md, "Study table").

    ``errors`` (patient -> one-line error) marks patients whose report failed: their row
    holds the error and the outcomes only. ``checksums`` (patient -> recording SHA-256)
    fills ``recording_sha256``. ``keys`` (patient -> the processed result's key, the
    plan's) says which stored result each row is read from (default: the key of each
    report's ``summary.json``).
    """
    reg = _registry(registry)
    reports_dir = Path(reports_dir) if reports_dir else reg.root / "reports"
    errors = errors or {}
    rows = []
    for pid, entry in reg.patients.items():
        row = {"patient": pid, "status": "ok", "error": None,
               "report": f"../{pid}/index.html"}
        if pid in errors:
            row.update(status="failed", error=errors[pid], report=None)
        else:
            try:
                row.update(patient_row(pid, reports_dir, reg, (keys or {}).get(pid)))
            except Exception as exc:  # noqa: BLE001 - an unreadable report is a failed row
                row.update(status="failed", error=_private(one_line(exc), reg), report=None)
        row["recording_sha256"] = (checksums or {}).get(pid)
        study = entry.study or {}
        for k in OUTCOME_KEYS:
            row[f"study_{k}"] = study.get(k)
        for k, v in (study.get("covariates") or {}).items():
            row[f"cov_{k}"] = v
        rows.append(row)
    per_day = sorted({c for r in rows for c in r if day_of_column(c)},
                     key=lambda c: (day_of_column(c)[0], list(DAY_COLUMNS).index(
                         day_of_column(c)[1])))
    cols = [*LEAD_COLUMNS, *SUMMARY_COLUMNS, "removal_hours_since_surgery",
            "episodes_longest_start", "episodes_longest_hours_since_surgery", "upright_min",
            WEAR_DAYS, *per_day, *QUALITY_COLUMNS, "key",
            "recording_sha256", *(f"study_{k}" for k in OUTCOME_KEYS)]
    extra = sorted({c for r in rows for c in r} - set(cols))
    return _typed_columns(pd.DataFrame(rows, columns=[*cols, *extra]))


def _typed_columns(df: pd.DataFrame) -> pd.DataFrame:
    """Counts stay whole numbers and flags booleans when some rows are empty (nullable
    dtypes), so the CSV writes 3, not 3.000000."""
    for c in df.columns:
        vals = [v for v in df[c] if v is not None and not (isinstance(v, float) and np.isnan(v))]
        if vals and all(isinstance(v, bool | np.bool_) for v in vals):
            df[c] = df[c].astype("boolean")
        elif vals and all(isinstance(v, int | np.integer) and not isinstance(v, bool)
                          for v in vals):
            df[c] = df[c].astype("Int64")
    return df


def write_table(table: pd.DataFrame, path: Path, owned: str | None = None) -> Path:
    """Write the study table as CSV (the export conventions of :mod:`eits.exports`: text a
    spreadsheet would take for a formula starts with ``'``)."""
    exports._write_csv(table, path, owned=owned)
    return path


#: Columns of ``patients.csv`` a de-identified export leaves out: links, errors, keys and
#: checksums (they name files and ids), calendar dates and clock times, free text.
DEIDENTIFIED_DROPPED = ("report", "error", "key", "recording_sha256", "surgery_end",
                        "removal_time", "episodes_longest_start", "study_outcome_notes")


def deidentified_table(table: pd.DataFrame, codes: dict) -> pd.DataFrame:
    """The study table for use outside the hospital: each patient as its code
    (``codes``: id -> code, :func:`eits.config.study_key.study_codes`), in the codes'
    order, without :data:`DEIDENTIFIED_DROPPED` (times stay as hours since surgery)."""
    out = table.drop(columns=[c for c in DEIDENTIFIED_DROPPED if c in table])
    out["patient"] = out["patient"].map(codes)
    return out.sort_values("patient", kind="stable").reset_index(drop=True)


def _private(msg: str, reg) -> str:
    """A message with the study folder's path as ``.`` and the home folder as ``~``
    (privacy: an absolute path names the machine's user)."""
    root = str(reg.root)
    msg = msg.replace(root + os.sep, "").replace(root, ".")
    home = os.path.expanduser("~")
    if home not in ("", "/", "~"):
        msg = msg.replace(home + os.sep, "~" + os.sep).replace(home, "~")
    return msg


def read_table(path: str | os.PathLike) -> pd.DataFrame:
    """Read ``patients.csv`` back (booleans as 1/0, empty = missing)."""
    return pd.read_csv(path, keep_default_na=True)


# =========================================================================== data quality
_LEVELS = ("ok", "check", "bad", "failed")


def quality_overview(table: pd.DataFrame, params: StudyParams | None = None) -> pd.DataFrame:
    """Every recording's data quality on one table, worst first.

    Each issue scores points: a failed report 100; worn time below ``min_worn_h``, no
    sensor calibration, or a drift model that fell back to no correction 10 each ("bad");
    skipped blocks, clipped samples, gaps beyond ``max_gaps_s``, off-head time beyond
    ``max_off_head_h``, an assumed removal time, drift-model fallbacks, unregistered
    mount changes, settings that differ from ``[study.protocol]``, warnings and stretches
    counted as worn on mixed evidence (for review) 1 each ("check"). Columns:
    ``patient``, ``level`` (ok, check, bad, failed), ``score``, ``issues`` (text) and the
    figures they rest on.
    """
    p = params or StudyParams()
    out = []

    def num(r, c, default=0.0):
        v = r.get(c)
        return default if v is None or (isinstance(v, float) and np.isnan(v)) else v

    for r in table.to_dict("records"):
        issues, score = [], 0
        if r.get("status") != "ok":
            issues.append(f"report failed: {r.get('error')}")
            score += 100
        else:
            bad = [(num(r, "worn_h") < p.min_worn_h, f"only {num(r, 'worn_h'):.1f} h worn"),
                   (not num(r, "calibrated", True), "sensor NOT calibrated"),
                   ("fallback: none" in str(r.get("drift_model") or ""),
                    "drift model fell back to no correction")]
            check = [
                (num(r, "skipped_blocks") > 0, f"{num(r, 'skipped_blocks'):.0f} blocks skipped"),
                (num(r, "clipped_samples") > 0,
                 f"{num(r, 'clipped_samples'):.0f} clipped samples"),
                (num(r, "gaps_total_s") > p.max_gaps_s,
                 f"{num(r, 'gaps'):.0f} gaps, {num(r, 'gaps_total_s'):.0f} s"),
                (num(r, "off_head_h") > p.max_off_head_h,
                 f"{num(r, 'off_head_h'):.1f} h off the head"),
                (r.get("removal_source") == "default", "removal time assumed (surgery + 24 h)"),
                (num(r, "drift_fallbacks") > 0,
                 f"{num(r, 'drift_fallbacks'):.0f} drift-model fallbacks"),
                (num(r, "warnings_count") > 0, f"{num(r, 'warnings_count'):.0f} warnings"),
                (num(r, "fault_min") > 0,
                 f"sensor faults excluded: {r.get('faults') or ''}"),
                (isinstance(r.get("protocol_mismatch"), str) and bool(r["protocol_mismatch"]),
                 f"settings differ from the protocol: {r.get('protocol_mismatch')}"),
                (num(r, "wear_review_stretches") > 0,
                 f"{num(r, 'wear_review_min'):.0f} min counted as worn on mixed evidence "
                 "(review)"),
            ]
            for hit, text in bad:
                if hit:
                    issues.append(text)
                    score += 10
            for hit, text in check:
                if hit:
                    issues.append(text)
                    score += 1
        level = ("failed" if score >= 100 else "bad" if score >= 10 else
                 "check" if score else "ok")
        out.append({"patient": r["patient"], "level": level, "score": score,
                    "issues": "; ".join(issues) or "none",
                    "worn_h": r.get("worn_h"), "hours_recorded": r.get("hours_recorded"),
                    "gaps": r.get("gaps"), "gaps_total_s": r.get("gaps_total_s"),
                    "skipped_blocks": r.get("skipped_blocks"),
                    "clipped_samples": r.get("clipped_samples"),
                    "off_head_h": r.get("off_head_h"), "calibrated": r.get("calibrated"),
                    "calibration_gyr_method": r.get("calibration_gyr_method"),
                    "drift_model": r.get("drift_model"),
                    "drift_fallbacks": r.get("drift_fallbacks"),
                    "warnings_count": r.get("warnings_count"),
                    "wear_review_min": r.get("wear_review_min"),
                    "fault_min": r.get("fault_min")})
    df = pd.DataFrame(out, columns=["patient", "level", "score", "issues", *_QUALITY_FIGURES])
    if len(df):
        df = df.sort_values(["score", "patient"], ascending=[False, True], kind="stable")
    return df.reset_index(drop=True)


_QUALITY_FIGURES = ("worn_h", "hours_recorded", "gaps", "gaps_total_s", "skipped_blocks",
                    "clipped_samples", "off_head_h", "calibrated", "calibration_gyr_method",
                    "drift_model", "drift_fallbacks", "warnings_count", "wear_review_min",
                    "fault_min")
