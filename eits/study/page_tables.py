"""The study page's tables as a paper's supplement prints them (issue 27): headers with
their units (:data:`~eits.study.settings.LABELS`, one mapping), numbers formatted once,
each patient table closed by the cohort's median [IQR] and n, Table 1 of the cohort's
characteristics overall and by outcome group, the provenance; each table written beside
the page as ``<name>.csv`` with the cells the page shows (:func:`write_tables`).

A table is a :class:`PageTable` of text cells; :func:`table_html` renders it (Jinja2,
autoescaped) narrow enough for a 1366 px laptop and an A4 page: text wraps, long tables
are split into side-by-side parts, nothing scrolls."""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from eits.study.settings import LABELS, OWNED

#: The range sign of "median [p25-p75]" (an en dash: no minus sign can be read into it).
DASH = "\u2013"
MEDIAN_IQR = "median [IQR]"
N_ROW = "n"

#: The tables' style, on screen and in print (the print stylesheet they go with is the
#: patient pages', :func:`eits.reporting.print_css`): text wraps, numbers align right,
#: the cohort's rows are set off, the parts of a split table sit side by side and wrap
#: below each other when the page is narrow.
CSS = """.st-parts{display:flex;flex-wrap:wrap;gap:.4em 1.6em;align-items:flex-start}
.st-parts table.st{border-collapse:collapse;table-layout:auto;margin:.3em 0;font-size:12px;
width:auto}
.st-parts table.st th,.st-parts table.st td{padding:.2em .45em;border-bottom:1px solid #ddd;
text-align:left;vertical-align:top;white-space:normal;max-width:none;line-height:1.3}
.st-parts table.st thead th{background:#f3f3f3;font-weight:600;vertical-align:bottom}
.st-parts table.st .num{text-align:right;font-variant-numeric:tabular-nums}
.st-parts table.st td.num{white-space:nowrap}
.st-parts table.st tbody tr:nth-child(odd),.st-parts table.st tbody tr:hover{background:none}
.st-parts table.st tfoot td{font-weight:600;background:#fafafa}
.st-parts table.st tfoot tr:first-child td{border-top:2px solid #888}
.st-parts table.st td.long{min-width:14em;max-width:30em;overflow-wrap:anywhere}
.st-parts table.st span.nw{white-space:nowrap!important}
.st-parts table.st td.any{overflow-wrap:anywhere;max-width:40em}
p.st-csv{font-size:.85em;margin:.1em 0 1.2em;color:#555}
@media print{.st-parts table.st{font-size:7.5pt}.st-parts table.st td.long{min-width:10em}
.st-parts table.st td.any{max-width:none}.st-parts{gap:0 1em}p.st-csv{margin-bottom:.8em}
.st-parts.split{flex-wrap:nowrap}.st-parts.split>table.st{flex:1 1 0;min-width:0}}"""


@dataclass(frozen=True)
class PageTable:
    """One table of the study page.

    ``frame`` holds the cells as the page prints them (text; headers with units); its last
    ``foot`` rows are the cohort's summary (median [IQR], n); ``parts`` splits the other
    rows into that many side-by-side blocks (a long, narrow table); ``links`` (column ->
    one href or None per row) makes cells links; ``num`` columns align right; ``long``
    columns are wrapped text, ``anywhere`` columns break anywhere (checksums)."""

    name: str
    title: str
    frame: pd.DataFrame
    foot: int = 0
    parts: int = 1
    links: dict = field(default_factory=dict)
    num: tuple = ()
    long: tuple = ()
    anywhere: tuple = ()

    @property
    def csv(self) -> str:
        """The file the table is written to, beside the page."""
        return f"{self.name}.csv"


# =========================================================================== formatting
def _missing(v) -> bool:
    return v is None or v is pd.NA or (isinstance(v, float | np.floating) and np.isnan(v))


def _num(v: float, digits: int, half: bool = False) -> str:
    """``v`` with ``digits`` decimals; with ``half`` a whole number's median of n.5 keeps
    its half (``7.5``, not ``8``)."""
    v = float(v)
    if half and digits == 0 and not v.is_integer():
        return f"{v:.1f}"
    return f"{v:.{digits}f}"


def cell(v, kind) -> str:
    """One value as the page prints it: ``kind`` a number of decimals, ``"yes/no"`` (a flag,
    1 / 0 as ``patients.csv`` writes it) or ``"text"``; empty when missing."""
    if _missing(v):
        return ""
    if kind == "yes/no":
        return "yes" if str(v).strip().lower() in ("1", "1.0", "true") else "no"
    if kind == "text":
        if isinstance(v, float | np.floating) and float(v).is_integer():
            return str(int(v))
        return str(v)
    try:
        return _num(float(v), kind)
    except (TypeError, ValueError):  # a text in a number column: shown as it is
        return str(v)


def median_iqr(values, digits: int = 1) -> str:
    """``"median [p25-p75]"`` of the finite ``values`` (pandas' linear quantiles), "" when
    there are none."""
    v = pd.to_numeric(pd.Series(values, dtype=object), errors="coerce").dropna()
    if not len(v):
        return ""
    q = [_num(x, digits, half=True) for x in v.quantile([0.25, 0.5, 0.75]).to_numpy(float)]
    return f"{q[1]} [{q[0]}{DASH}{q[2]}]"


def _clock(h: float) -> str:
    """Hours after midnight as ``HH:MM``."""
    m = int(round(h * 60)) % (24 * 60)
    return f"{m // 60:02d}:{m % 60:02d}"


def clock_median_iqr(hours) -> str:
    """``"HH:MM [HH:MM-HH:MM]"``: the median and quartiles of clock times given as hours
    after midnight (daytime surgery: no wrap at midnight is attempted)."""
    v = pd.to_numeric(pd.Series(hours, dtype=object), errors="coerce").dropna()
    if not len(v):
        return ""
    q = v.quantile([0.25, 0.5, 0.75]).to_numpy(float)
    return f"{_clock(q[1])} [{_clock(q[0])}{DASH}{_clock(q[2])}]"


def _short_method(v) -> str:
    """A calibration method's name, without its details (``"cube: bias from ..."`` ->
    ``"cube"``); the whole text is in ``patients.csv``."""
    if _missing(v):
        return ""
    return str(v).split(":")[0].split(" over ")[0].strip()


# =========================================================================== tables
def patient_table(table: pd.DataFrame, columns, name: str, title: str, *,
                  summary: pd.Series | None = None, labels: dict | None = None) -> PageTable:
    """The ``columns`` of ``table`` (one row per patient) under their :data:`LABELS` (and
    ``labels``, the same form, for columns made per run), the patient linked to its
    report, closed by the cohort's median [IQR] and n of each number column over the rows
    where ``summary`` is true (default: the patients with a report)."""
    lab = {**LABELS, **(labels or {})}
    cols = [c for c in columns if c in table]
    frame = pd.DataFrame({lab[c][0]: [cell(v, lab[c][1]) for v in table[c]]
                          for c in cols})
    if summary is None:
        summary = table["status"] == "ok" if "status" in table else pd.Series(True, table.index)
    numbers = [c for c in cols if isinstance(lab[c][1], int)]
    med = {lab[c][0]: median_iqr(table.loc[summary.to_numpy(), c], lab[c][1])
           for c in numbers}
    n = {lab[c][0]: str(int(pd.to_numeric(table.loc[summary.to_numpy(), c],
                                             errors="coerce").notna().sum()))
         for c in numbers}
    first = lab[cols[0]][0]
    foot = pd.DataFrame([{h: "" for h in frame.columns} | {first: MEDIAN_IQR} | med,
                         {h: "" for h in frame.columns} | {first: N_ROW} | n],
                        columns=frame.columns)
    links = {}
    if "report" in table and cols[0] == "patient":
        links[first] = [r if isinstance(r, str) and r else None for r in table["report"]]
        links[first] += [None, None]
    return PageTable(name, title, pd.concat([frame, foot], ignore_index=True), foot=2,
                     links=links, num=tuple(lab[c][0] for c in numbers),
                     long=tuple(lab[c][0] for c in cols if c == "issues"))


#: The columns of the page's patient tables, each a table that fits a laptop and A4.
QUALITY_SHOWN = ("patient", "level", "issues", "worn_h", "hours_recorded", "off_head_h",
                 "gaps", "gaps_total_s", "skipped_blocks", "clipped_samples", "fault_min",
                 "wear_review_min")
CALIBRATION_SHOWN = ("patient", "calibrated", "gyroscope", "calibration_gyr_method",
                     "calibration_acc_method", "drift_model", "drift_fallbacks",
                     "warnings_count", "protocol_mismatch")
COMPLIANCE_SHOWN = ("patient", "status", "compliance_all_pct", "compliance_first_pct",
                    "compliance_rest_pct", "compliance_day_pct", "compliance_night_pct",
                    "study_graft_detachment", "study_rebubbling")
MOVEMENT_SHOWN = ("patient", "episodes", "episodes_total_min", "episodes_longest_min",
                  "episodes_longest_hours_since_surgery", "upright_min", "tilt_median_deg",
                  "position_shifts_per_h", "worn_h", "off_head_h")


def quality_table(quality: pd.DataFrame) -> PageTable:
    """The data-quality overview (:func:`~eits.study.table.quality_overview`, worst first);
    the cohort's rows over the recordings with a report."""
    return patient_table(quality, QUALITY_SHOWN, "quality", "Data quality, worst first",
                         summary=quality["level"] != "failed")


def calibration_table(table: pd.DataFrame) -> PageTable:
    """Each recording's sensor calibration, drift model and warnings (the methods by name;
    ``patients.csv`` has their whole text); a protocol column only when one differs."""
    t = table.copy()
    for c in ("calibration_gyr_method", "calibration_acc_method"):
        if c in t:
            t[c] = t[c].map(_short_method)
    cols = [c for c in CALIBRATION_SHOWN if c != "protocol_mismatch"
            or (c in t and t[c].map(lambda v: isinstance(v, str) and bool(v)).any())]
    return patient_table(t, cols, "calibration", "Calibration and drift model")


def compliance_table(table: pd.DataFrame) -> PageTable:
    return patient_table(table, COMPLIANCE_SHOWN, "compliance", "Compliance per window")


def movement_table(table: pd.DataFrame) -> PageTable:
    return patient_table(table, MOVEMENT_SHOWN, "movement", "Episodes and movement")


#: The day-by-day tables of the study page, by :data:`~eits.study.settings.DAY_COLUMNS`
#: measure: (table name and CSV, title, header of day k). Two tables, not one with two
#: columns a day: five days of both run off a laptop's screen.
DAILY_TABLES = {"within_regimen_pct": ("daily", "Within the regimen's angle day by day, % of "
                                       "each day's recorded time", "day {k} (%)"),
                "hours_met": ("daily_hours", "Prescribed hours met day by day (n)",
                              "day {k} (h met)")}


def daily_table(table: pd.DataFrame, measure: str = "within_regimen_pct") -> PageTable:
    """Each patient day by day: the days recorded, prescribed and met, then one column a
    day of wear of ``measure``: the % of its recorded time within the regimen's angle, or
    its prescribed hours met (``patients.csv`` ``day_<k>_...``,
    :data:`~eits.study.settings.DAY_COLUMNS`; :data:`DAILY_TABLES`)."""
    from eits.study.settings import DAY_COLUMNS, WEAR_DAYS, day_of_column

    name, title, header = DAILY_TABLES[measure]
    per_day = sorted((c for c in table.columns if day_of_column(c)
                      and day_of_column(c)[1] == measure), key=lambda c: day_of_column(c)[0])
    digits = DAY_COLUMNS[measure][1]
    labels = {c: (header.format(k=day_of_column(c)[0]), digits) for c in per_day}
    return patient_table(table, ["patient", WEAR_DAYS, "regimen_days", "regimen_days_met",
                                 *per_day], name, title, labels=labels)


#: How Table 1 names the registry's values of ``sex``.
SEX = {"F": "female", "M": "male", "X": "X"}
NOT_RECORDED = "not recorded"


def characteristics_table(chars: pd.DataFrame, table: pd.DataFrame,
                          outcome: str = "graft_detachment") -> PageTable:
    """Table 1: the characteristics (:func:`eits.study.page.characteristics`) of the
    patients with a report, all of them and by outcome group (:func:`~eits.study.page.
    groups`): n, n (%) of each age band, sex and operated eye ("not recorded" when the
    registry has none), median [IQR] of the clock time the surgery ended and of the worn
    time. Columns: characteristic, category, one per group headed with its n."""
    from eits.study.page import groups

    cohorts = [(f"all (n = {len(chars)})", chars)]
    for g, d in groups(table, outcome):
        cohorts.append((f"{g} (n = {len(d)})", chars[chars["patient"].isin(d["patient"])]))
    rows = [["patients, n", "", *(str(len(c)) for _, c in cohorts)]]
    for col, label, names in (("age band", "age band, n (%)", {}),
                              ("sex", "sex, n (%)", SEX),
                              ("eye", "operated eye, n (%)", {})):
        values = chars[col].map(lambda v, names=names: NOT_RECORDED if _missing(v) or v == ""
                                else names.get(v, str(v)))
        cats = sorted(set(values) - {NOT_RECORDED}) + (
            [NOT_RECORDED] if NOT_RECORDED in set(values) else [])
        for i, cat in enumerate(cats):
            cells = []
            for _, c in cohorts:
                k = int((values[c.index] == cat).sum())
                cells.append(f"{k} ({100 * k / len(c):.0f} %)" if len(c) else "0")
            rows.append([label if i == 0 else "", cat, *cells])
    rows.append(["end of surgery, clock time, median [IQR]", "",
                 *(clock_median_iqr(c["surgery_clock_h"]) for _, c in cohorts)])
    rows.append(["worn time (h), median [IQR]", "",
                 *(median_iqr(c["worn_h"], 1) for _, c in cohorts)])
    header = ["characteristic", "category", *(name for name, _ in cohorts)]
    return PageTable("characteristics", "The cohort (Table 1)",
                     pd.DataFrame(rows, columns=header), num=tuple(header[2:]))


def hourly_table(hourly: pd.DataFrame) -> PageTable:
    """The cohort hour by hour (:func:`~eits.study.page.cohort_hourly`): each hour with
    patients, their number and the median [IQR] of the hour's compliance; split in two
    side by side beyond 12 hours."""
    h = hourly[hourly["patients"] > 0]
    frame = pd.DataFrame({
        "hour after surgery": [f"{k}{DASH}{k + 1}" for k in h.index],
        "patients (n)": [str(int(n)) for n in h["patients"]],
        "median (%)": [cell(v, 1) for v in h["median (%)"]],
        "IQR (%)": [f"{cell(a, 1)}{DASH}{cell(b, 1)}" if not _missing(a) else ""
                    for a, b in zip(h["p25 (%)"], h["p75 (%)"], strict=True)]})
    return PageTable("hourly", "Compliance hour by hour", frame,
                     parts=2 if len(frame) > 12 else 1,
                     num=("patients (n)", "median (%)", "IQR (%)"))


def outcome_table(table: pd.DataFrame, outcome: str = "graft_detachment") -> PageTable:
    """Compliance by outcome group (descriptive): each group's n and the median [IQR] of
    the whole-window and the first-3-h compliance, then the same over all patients with a
    report."""
    from eits.study.page import groups

    whole, first = "whole worn window (%), median [IQR]", "first 3 h (%), median [IQR]"
    ok = table[table["status"] == "ok"]
    rows = [{"group": g, "patients (n)": str(len(d)),
             whole: median_iqr(d["compliance_all_pct"]),
             first: median_iqr(d["compliance_first_pct"])}
            for g, d in groups(table, outcome)]
    rows.append({"group": "all patients with a report", "patients (n)": str(len(ok)),
                 whole: median_iqr(ok.get("compliance_all_pct", [])),
                 first: median_iqr(ok.get("compliance_first_pct", []))})
    return PageTable("outcome", "Compliance by outcome",
                     pd.DataFrame(rows, columns=["group", "patients (n)", whole, first]),
                     foot=1, num=("patients (n)", whole, first))


def provenance_table(prov: dict) -> PageTable:
    """The study's provenance (:func:`~eits.study.run.provenance`): version, commit, when,
    the registry, the study parameters and the SHA-256 of every input."""
    rows = [("eits version", prov.get("eits_version")), ("git commit", prov.get("git_commit")),
            ("generated", prov.get("generated")), ("registry", prov.get("registry"))]
    rows += [(f"study parameter {k}", v) for k, v in prov.get("study_params", {}).items()]
    rows += [(f"SHA-256 of {k}", v) for k, v in prov.get("inputs", {}).items()]
    frame = pd.DataFrame([(a, cell(b, "text")) for a, b in rows], columns=["item", "value"])
    return PageTable("provenance", "Provenance", frame, anywhere=("item", "value"))


def parameters_table(prov: dict) -> PageTable:
    """The pipeline parameters every report was built with, in three parts."""
    frame = pd.DataFrame([(k, cell(v, "text")) for k, v in
                          prov.get("pipeline_params", {}).items()],
                         columns=["parameter", "value"])
    return PageTable("parameters", "Pipeline parameters", frame, parts=3,
                     anywhere=("parameter", "value"))


def page_tables(c) -> dict[str, PageTable]:
    """Every table of the study page, by name (their CSV files are
    :data:`~eits.study.settings.TABLE_FILES`, in this order, with
    :data:`~eits.study.settings.DAILY_TABLE_FILES` after the hourly one for more than one
    day of wear), from the cohort ``c``
    (:func:`eits.study.page.load_cohort`)."""
    t = c.table
    out = [characteristics_table(c.characteristics, t, c.params.outcome),
           quality_table(c.quality), calibration_table(t), compliance_table(t),
           movement_table(t), hourly_table(c.hourly), outcome_table(t, c.params.outcome),
           provenance_table(c.provenance), parameters_table(c.provenance)]
    if len(c.days):  # more than one day of wear (DAILY_TABLE_FILES)
        out[6:6] = [daily_table(t, m) for m in DAILY_TABLES]
    return {p.name: p for p in out}


# =========================================================================== output
def write_tables(tables: dict[str, PageTable], folder: str | os.PathLike,
                 owned: str | None = OWNED) -> list[Path]:
    """Write each table as ``folder/<name>.csv`` (atomically, recorded in the folder's
    manifest as ``owned``), the cells and headers the page shows, in the export
    conventions of :mod:`eits.exports` (a text a spreadsheet would take for a formula
    starts with ``'``)."""
    from eits.study.table import write_table

    return [write_table(t.frame, Path(folder) / t.csv, owned=owned) for t in tables.values()]


def table_html(t: PageTable) -> str:
    """The table as HTML (every cell escaped), its parts side by side, the cohort's rows
    in its foot, and the link to its CSV beside the page."""
    header = list(t.frame.columns)
    rows = []
    for i, r in enumerate(t.frame.itertuples(index=False)):
        # a number cell breaks only between its words ("7.6" / "[6.6-8.0]")
        rows.append([{"text": v, "words": v.split(" ") if h in t.num else [v],
                      "href": (t.links.get(h) or [None] * (i + 1))[i],
                      "cls": " ".join(k for k, cols in (("num", t.num), ("long", t.long),
                                                        ("any", t.anywhere)) if h in cols)}
                     for h, v in zip(header, r, strict=True)])
    body, foot = rows[:len(rows) - t.foot], rows[len(rows) - t.foot:]
    size = -(-len(body) // max(t.parts, 1)) or 1
    parts = [body[k:k + size] for k in range(0, len(body), size)] or [[]]
    return _template().render(t=t, header=[(h, "num" if h in t.num else "") for h in header],
                              parts=parts, foot=foot)


def _template():
    import jinja2

    env = _ENV.get("env")
    if env is None:
        env = _ENV["env"] = jinja2.Environment(
            loader=jinja2.PackageLoader("eits.study", "templates"), autoescape=True,
            undefined=jinja2.StrictUndefined, trim_blocks=True, lstrip_blocks=True)
    return env.get_template("table.html.j2")


_ENV: dict = {}
