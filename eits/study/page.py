"""What the study page shows: the cohort read back from ``reports/study/`` and the
patients' reports (:func:`load_cohort`) and its figures (notebook 05; its tables are
:mod:`eits.study.page_tables`)."""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from eits.study.settings import StudyParams
from eits.study.table import _read_json, _registry, _stored, quality_overview, read_table


# =========================================================================== cohort figures
def cohort_hourly(hourlies: dict[str, pd.DataFrame], headline_deg: float = 30.0,
                  hours: int = 24) -> pd.DataFrame:
    """The cohort's compliance per hour since surgery: over the patients with included
    time in hour k, the median and the 25th and 75th percentiles of their
    ``within_<headline>_deg_pct``, and their number. Index: hour 0 .. ``hours`` - 1."""
    from eits.posture import within_column

    col = within_column(headline_deg)
    frame = pd.DataFrame({pid: h.set_index("hour")[col] for pid, h in hourlies.items()
                          if len(h)}, index=pd.RangeIndex(hours, name="hour"))
    vals = frame.to_numpy(float)
    n = np.isfinite(vals).sum(axis=1)
    with np.errstate(all="ignore"):
        import warnings

        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)  # hours with no patient
            q = np.nanpercentile(vals, [25, 50, 75], axis=1) if vals.size else np.full(
                (3, hours), np.nan)
    return pd.DataFrame({"median (%)": q[1], "p25 (%)": q[0], "p75 (%)": q[2],
                         "patients": n}, index=frame.index)


def day_matrix(table: pd.DataFrame, name: str = "within_regimen_pct") -> pd.DataFrame:
    """One row per patient with a report, one column per day of wear (1, 2, ...): the
    per-day column ``name`` of ``patients.csv`` (:data:`~eits.study.settings.DAY_COLUMNS`);
    empty (no column) when no patient has a day column."""
    from eits.study.settings import day_of_column

    ok = table[table["status"] == "ok"] if "status" in table else table
    cols = {day_of_column(c)[0]: c for c in table.columns
            if day_of_column(c) and day_of_column(c)[1] == name}
    return pd.DataFrame({k: pd.to_numeric(ok[cols[k]], errors="coerce").to_numpy(float)
                         for k in sorted(cols)}, index=ok["patient"].to_numpy())


def cohort_days(table: pd.DataFrame) -> pd.DataFrame:
    """The cohort's compliance per day of wear (``day_<k>_within_regimen_pct`` of
    ``patients.csv``): over the patients with recorded time in day k, the median, 25th
    and 75th percentiles and their number; index: day 1 .. N. Empty (no rows) unless some
    patient has more than one day: a one-day cohort has nothing to show per day."""
    m = day_matrix(table)
    columns = ["median (%)", "p25 (%)", "p75 (%)", "patients"]
    if m.shape[1] < 2 or not np.isfinite(m.iloc[:, 1:].to_numpy()).any():
        return pd.DataFrame(columns=columns, index=pd.RangeIndex(0, name="day"))
    vals = m.to_numpy(float)
    n = np.isfinite(vals).sum(axis=0)
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # a day with no patient
        q = np.nanpercentile(vals, [25, 50, 75], axis=0)
    return pd.DataFrame({"median (%)": q[1], "p25 (%)": q[0], "p75 (%)": q[2],
                         "patients": n}, index=pd.Index(m.columns, name="day"))


def outcome_groups(table: pd.DataFrame, outcome: str = "graft_detachment") -> pd.DataFrame:
    """Compliance by outcome group (descriptive, no test): for each value of
    ``study_<outcome>`` (or ``cov_<name>``), named by its meaning ("graft detached: yes",
    :func:`group_name`), among patients with a report, the number of patients and the
    median, 25th and 75th percentile of the whole-window and the first-3-h compliance."""
    columns = ["group", "patients"] + [f"{n}: {q} (%)" for n in ("all", "first 3 h")
                                       for q in ("median", "p25", "p75")]
    rows = []
    for g, d in groups(table, outcome):
        row = {"group": g, "patients": len(d)}
        for c, name in (("compliance_all_pct", "all"), ("compliance_first_pct", "first 3 h")):
            v = pd.to_numeric(d[c], errors="coerce").dropna()
            row[f"{name}: median (%)"] = float(v.median()) if len(v) else np.nan
            row[f"{name}: p25 (%)"] = float(v.quantile(0.25)) if len(v) else np.nan
            row[f"{name}: p75 (%)"] = float(v.quantile(0.75)) if len(v) else np.nan
        rows.append(row)
    return pd.DataFrame(rows, columns=columns)


def outcome_column(outcome: str) -> str:
    """The column of ``patients.csv`` that holds ``outcome``."""
    return outcome if outcome.startswith("cov_") else f"study_{outcome}"


def groups(table: pd.DataFrame, outcome: str = "graft_detachment"
           ) -> list[tuple[str, pd.DataFrame]]:
    """The patients with a report, by outcome group (:func:`group_name`), in the order of
    the groups' names ("...: no", "...: not recorded", "...: yes"); ``[]`` when the
    outcome is not in the table."""
    col = outcome_column(outcome)
    ok = table[table["status"] == "ok"]
    if col not in ok or not len(ok):
        return []
    names = ok[col].map(lambda v: group_name(v, outcome))
    return list(ok.groupby(names, sort=True))


def characteristics(table: pd.DataFrame, operated_eye: dict | None = None) -> pd.DataFrame:
    """Each patient with a report as Table 1 counts it: ``age band``, ``sex``, ``eye`` (the
    registry study ``eye``, else the entry's ``operated_eye`` from ``operated_eye``,
    patient -> eye), ``surgery_clock_h`` (the local clock time the surgery ended, h after
    midnight, from ``surgery_end``) and ``worn_h``."""
    ok = table[table["status"] == "ok"]
    eyes = operated_eye or {}

    def get(r, c):
        v = r.get(c)
        return None if v is None or (isinstance(v, float) and np.isnan(v)) else v

    def clock_h(v):
        if not isinstance(v, str) or not v:
            return np.nan
        t = pd.Timestamp(v)  # local wall time as written (with its offset, if any)
        return t.hour + t.minute / 60 + t.second / 3600

    rows = [{"patient": r["patient"], "age band": get(r, "study_age_band"),
             "sex": get(r, "study_sex"),
             "eye": get(r, "study_eye") or eyes.get(r["patient"]),
             "surgery_clock_h": clock_h(r.get("surgery_end")),
             "worn_h": pd.to_numeric(get(r, "worn_h"), errors="coerce")}
            for r in ok.to_dict("records")]
    return pd.DataFrame(rows, columns=["patient", "age band", "sex", "eye",
                                       "surgery_clock_h", "worn_h"])


@dataclass
class Cohort:
    """What the study page shows (:func:`load_cohort`)."""

    table: pd.DataFrame
    quality: pd.DataFrame
    hourly: pd.DataFrame
    sectors: pd.DataFrame
    outcome: pd.DataFrame
    provenance: dict
    params: StudyParams
    headline_deg: float = 30.0
    simulated: str = ""  # the page's first sentence when recordings are simulated
    characteristics: pd.DataFrame = field(default_factory=pd.DataFrame)  # Table 1's
    days: pd.DataFrame = field(default_factory=pd.DataFrame)  # per day (cohort_days)


def load_cohort(study_dir: str | os.PathLike, reports_dir: str | os.PathLike,
                registry=None) -> Cohort:
    """Everything the study page shows, from ``patients.csv`` and ``provenance.json`` in
    ``study_dir`` and each patient's processed result in the store (by the key of its
    row; ``reports_dir`` is kept for the notebook's parameters)."""
    study_dir, reports_dir = Path(study_dir), Path(reports_dir)
    reg = _registry(registry)
    table = read_table(study_dir / "patients.csv")
    prov = _read_json(study_dir / "provenance.json") or {}
    p = StudyParams(**prov.get("study_params", {}))
    headline = float(prov.get("headline_deg", 30.0))
    from eits import posture

    hourlies, sectors = {}, []
    for r in table[table["status"] == "ok"].itertuples():  # from the store, by the row's key
        ep = _stored(r.patient, r.key, reg).posture()
        hourlies[r.patient] = posture.hourly(ep)
        d = posture.export_epochs(ep)
        d = d[d["included"].astype(bool)]
        sectors.append(pd.DataFrame({"direction_deg": d["direction_of_tilt_deg"].to_numpy(
            float), "tilt_deg": d["tilt_from_supine_deg"].to_numpy(float)}))
    sec = pd.concat(sectors, ignore_index=True) if sectors else pd.DataFrame(
        {"direction_deg": [], "tilt_deg": []})
    return Cohort(table=table, quality=quality_overview(table, p),
                  hourly=cohort_hourly(hourlies, headline, p.cohort_hours), sectors=sec,
                  outcome=outcome_groups(table, p.outcome), provenance=prov, params=p,
                  headline_deg=headline, simulated=simulated_text(reg),
                  characteristics=characteristics(
                      table, {pid: e.operated_eye for pid, e in reg.patients.items()}),
                  days=cohort_days(table))


def simulated_text(registry) -> str:
    """The study page's first sentence when its recordings are simulated (the registry
    names a ground truth for them, :func:`eits.wording.is_simulated`); "" for a study of
    patient data only. Issue 27: nothing said "simulated" on the demo study."""
    from eits.wording import is_simulated

    ids = [pid for pid, e in registry.patients.items() if is_simulated(e)]
    n = len(registry.patients)
    if not ids:
        return ""
    which = "all" if len(ids) == n else f"{len(ids)} of {n}"
    return (f"SIMULATED: {which} recordings of this study are made by eits.simulate with a "
            "known ground truth; they are not patient data.")


# =========================================================================== figures
def fig_compliance(table: pd.DataFrame, headline_deg: float = 30.0):
    """Compliance per patient (whole worn window), sorted, with the first-3-h figure
    beside each bar."""
    import matplotlib.pyplot as plt

    ok = table[table["status"] == "ok"].copy()
    ok["all"] = pd.to_numeric(ok["compliance_all_pct"], errors="coerce")
    ok["first"] = pd.to_numeric(ok["compliance_first_pct"], errors="coerce")
    ok = ok.sort_values("all", na_position="first")
    fig, ax = plt.subplots(figsize=(8, 0.3 * len(ok) + 1.9), layout="constrained")
    y = np.arange(len(ok))
    ax.barh(y - 0.2, ok["all"], height=0.4, label="whole worn window", color="#3b75af")
    ax.barh(y + 0.2, ok["first"], height=0.4, label="first 3 h", color="#ef8636")
    ax.set_yticks(y, ok["patient"])
    ax.set_xlim(0, 100)
    ax.set_xlabel(f"% of worn time within {headline_deg:g} deg of supine")
    # above the axes: inside them it hid a patient's bar (issue 27)
    ax.legend(loc="lower left", bbox_to_anchor=(0, 1.0), ncol=2, fontsize=8, frameon=False)
    fig.suptitle("Compliance per patient (sorted)", fontsize=11)
    return fig


def fig_hourly(hourly: pd.DataFrame, headline_deg: float = 30.0):
    """The cohort's hourly compliance: median over patients and the interquartile band."""
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(8, 3.4), layout="constrained")
    h = hourly.index.to_numpy() + 0.5
    ax.fill_between(h, hourly["p25 (%)"], hourly["p75 (%)"], alpha=0.3, color="#3b75af",
                    label="interquartile range", step=None)
    ax.plot(h, hourly["median (%)"], "o-", color="#3b75af", label="median")
    ax.set_xlim(0, len(hourly))
    ax.set_ylim(0, 100)
    ax.set_xlabel("hours since the end of surgery")
    ax.set_ylabel(f"% within {headline_deg:g} deg")
    ax.legend(loc="lower left", bbox_to_anchor=(0, 1.0), ncol=2, fontsize=8, frameon=False)
    fig.suptitle("Cohort compliance per hour", fontsize=11)
    return fig


def fig_days(table: pd.DataFrame, days: pd.DataFrame):
    """The cohort day by day: each patient's % of the day's recorded time within the
    regimen's angle (a thin grey line, ``patients.csv`` ``day_<k>_within_regimen_pct``),
    the median over patients and the interquartile band (``days``,
    :func:`cohort_days`), the number of patients of each day under its label."""
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(8, 3.4), layout="constrained")
    m = day_matrix(table)
    x = days.index.to_numpy()
    for pid, row in m.iterrows():
        ax.plot(m.columns, row.to_numpy(float), "-", color="0.6", lw=0.8, alpha=0.7,
                label="one patient" if pid == m.index[0] else None)
    ax.fill_between(x, days["p25 (%)"], days["p75 (%)"], alpha=0.3, color="#3b75af",
                    label="interquartile range")
    ax.plot(x, days["median (%)"], "o-", color="#3b75af", label="median")
    ax.set_xticks(x, [f"day {k}\n(n = {n})" for k, n in zip(x, days["patients"],
                                                              strict=True)])
    ax.set_xlim(x[0] - 0.3, x[-1] + 0.3)
    ax.set_ylim(0, 100)
    ax.set_ylabel("% of the day's recorded time\nwithin the regimen's angle")
    ax.legend(loc="lower left", bbox_to_anchor=(0, 1.0), ncol=3, fontsize=8, frameon=False)
    fig.suptitle("Cohort compliance per day of wear", fontsize=11)
    return fig


def fig_sector(sectors: pd.DataFrame):
    """The cohort's time per ring x sector (gravity form, % of the pooled included time;
    :func:`eits.plots.sector_plot`)."""
    from eits import plots

    return plots.sector_plot(sectors["direction_deg"], sectors["tilt_deg"], absolute=True,
                             title="cohort, gravity form, % of time (all patients pooled)")


def fig_outcome(table: pd.DataFrame, outcome: str = "graft_detachment"):
    """Compliance (whole window and first 3 h) of each patient by outcome group, with the
    number of patients of each group in its label (descriptive, no test)."""
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(8, 3.4), sharey=True)
    for ax, (c, name) in zip(axes, (("compliance_all_pct", "whole worn window"),
                                    ("compliance_first_pct", "first 3 h")), strict=True):
        labels, data = [], []
        for g, d in groups(table, outcome):
            labels.append(f"{g}\n(n = {len(d)})".replace(": ", ":\n", 1))
            data.append(pd.to_numeric(d[c], errors="coerce").dropna().to_numpy())
        if data:
            ax.boxplot(data, tick_labels=labels, showfliers=False)
            for i, v in enumerate(data):
                ax.plot(np.full(len(v), i + 1) + np.linspace(-0.08, 0.08, len(v)), v, "o",
                        color="k", alpha=0.6, ms=4)
        ax.set_title(name, fontsize=9)
        ax.set_ylim(0, 100)
    axes[0].set_ylabel("% within the headline angle")
    fig.suptitle(f"Compliance by {outcome.removeprefix('cov_').replace('_', ' ')}")
    fig.tight_layout()
    return fig


def group_name(v, outcome: str) -> str:
    """An outcome group named by its meaning: ``"<outcome>: yes"`` / ``"no"`` for a flag
    (``True``, or 1 / 0 as ``patients.csv`` writes it for a registry flag),
    ``"<outcome>: <value>"`` otherwise and ``"<outcome>: not recorded"`` when empty; the
    outcome reads as :data:`~eits.study.settings.OUTCOME_LABELS` has it (issue 27: the
    figure said "False / True", then "attached / detached")."""
    from eits.study.settings import OUTCOME_LABELS

    key = outcome.removeprefix("cov_")
    label = OUTCOME_LABELS.get(key, key.replace("_", " "))
    if v is None or (isinstance(v, float) and np.isnan(v)):
        return f"{label}: not recorded"
    if isinstance(v, bool | np.bool_) or (outcome in ("graft_detachment", "rebubbling")
                                          and v in (0, 1)):
        return f"{label}: {'yes' if bool(v) else 'no'}"
    if isinstance(v, float) and v.is_integer():
        v = int(v)
    return f"{label}: {v}"


# =========================================================================== page pieces
def counts_text(table: pd.DataFrame) -> str:
    """"N patients: k with a report, m failed." for the page."""
    ok = int((table["status"] == "ok").sum())
    return f"**{len(table)} patients**: {ok} with a report, {len(table) - ok} failed."


def header_html(simulated: str = "") -> str:
    """What the study page shows first: its style, the patient pages' print stylesheet
    (:func:`eits.reporting.print_css`, one source) and the tables' own
    (:data:`~eits.study.page_tables.CSS`), then the simulated note, if any (issue 27:
    printed, the page cut its tables and lost the provenance's values)."""
    from eits.reporting import print_css
    from eits.study.page_tables import CSS

    return (f"<style>{print_css()}\n{CSS}</style>"
            + (simulated_html(simulated) if simulated else ""))


def simulated_html(text: str) -> str:
    """The simulated-study sentence as the patient pages show theirs (escaped, boxed)."""
    import html

    return (f'<div style="background:#e8f0fe;border-left:.4em solid #3d5a80;padding:.5em .8em;'
            f'margin:.5em 0;font-weight:bold">{html.escape(text)}</div>')
