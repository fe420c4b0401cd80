"""What the study page shows: the cohort read back from ``reports/study/`` and the
patients' reports (:func:`load_cohort`), its figures and its tables as HTML (notebook 05)."""

from __future__ import annotations

import os
from dataclasses import dataclass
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


def outcome_groups(table: pd.DataFrame, outcome: str = "graft_detachment") -> pd.DataFrame:
    """Compliance by outcome group (descriptive, no test): for each value of
    ``study_<outcome>`` (or ``cov_<name>``; "not recorded" when empty) among patients with
    a report, the number of patients and the median, 25th and 75th percentile of the
    whole-window and the first-3-h compliance."""
    col = outcome if outcome.startswith("cov_") else f"study_{outcome}"
    ok = table[table["status"] == "ok"]
    columns = ["group", "patients"] + [f"{n}: {q} (%)" for n in ("all", "first 3 h")
                                       for q in ("median", "p25", "p75")]
    if col not in ok or not len(ok):
        return pd.DataFrame(columns=columns)
    groups = ok[col].map(lambda v: _group_name(v, outcome))
    rows = []
    for g, d in ok.groupby(groups, sort=True):
        row = {"group": g, "patients": len(d)}
        for c, name in (("compliance_all_pct", "all"), ("compliance_first_pct", "first 3 h")):
            v = pd.to_numeric(d[c], errors="coerce").dropna()
            row[f"{name}: median (%)"] = float(v.median()) if len(v) else np.nan
            row[f"{name}: p25 (%)"] = float(v.quantile(0.25)) if len(v) else np.nan
            row[f"{name}: p75 (%)"] = float(v.quantile(0.75)) if len(v) else np.nan
        rows.append(row)
    return pd.DataFrame(rows, columns=columns)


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
                  headline_deg=headline, simulated=simulated_text(reg))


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
    fig, ax = plt.subplots(figsize=(8, 0.3 * len(ok) + 1.5))
    y = np.arange(len(ok))
    ax.barh(y - 0.2, ok["all"], height=0.4, label="whole worn window", color="#3b75af")
    ax.barh(y + 0.2, ok["first"], height=0.4, label="first 3 h", color="#ef8636")
    ax.set_yticks(y, ok["patient"])
    ax.set_xlim(0, 100)
    ax.set_xlabel(f"% of worn time within {headline_deg:g} deg of supine")
    ax.legend(loc="lower right", fontsize=8)
    ax.set_title("Compliance per patient (sorted)")
    fig.tight_layout()
    return fig


def fig_hourly(hourly: pd.DataFrame, headline_deg: float = 30.0):
    """The cohort's hourly compliance: median over patients and the interquartile band."""
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(8, 3.2))
    h = hourly.index.to_numpy() + 0.5
    ax.fill_between(h, hourly["p25 (%)"], hourly["p75 (%)"], alpha=0.3, color="#3b75af",
                    label="interquartile range", step=None)
    ax.plot(h, hourly["median (%)"], "o-", color="#3b75af", label="median")
    ax.set_xlim(0, len(hourly))
    ax.set_ylim(0, 100)
    ax.set_xlabel("hours since the end of surgery")
    ax.set_ylabel(f"% within {headline_deg:g} deg")
    ax.legend(fontsize=8, loc="lower left")
    ax.set_title("Cohort compliance per hour")
    fig.tight_layout()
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

    groups = outcome_groups(table, outcome)
    col = outcome if outcome.startswith("cov_") else f"study_{outcome}"
    ok = table[table["status"] == "ok"]
    fig, axes = plt.subplots(1, 2, figsize=(8, 3.2), sharey=True)
    for ax, (c, name) in zip(axes, (("compliance_all_pct", "whole worn window"),
                                    ("compliance_first_pct", "first 3 h")), strict=True):
        labels, data = [], []
        for g in groups.itertuples():
            sel = ok[col].map(lambda v, g=g.group: _group_name(v, outcome) == g)
            v = pd.to_numeric(ok.loc[sel, c], errors="coerce").dropna().to_numpy()
            labels.append(f"{g.group}\n(n = {g.patients})")
            data.append(v)
        if data:
            ax.boxplot(data, tick_labels=labels, showfliers=False)
            for i, v in enumerate(data):
                ax.plot(np.full(len(v), i + 1) + np.linspace(-0.08, 0.08, len(v)), v, "o",
                        color="k", alpha=0.6, ms=4)
        ax.set_title(name, fontsize=9)
        ax.set_ylim(0, 100)
    axes[0].set_ylabel("% within the headline angle")
    fig.suptitle(f"Compliance by {outcome.replace('_', ' ')}")
    fig.tight_layout()
    return fig


#: Readable names of the two groups of a yes/no outcome (issue 27: the figure said
#: "False / True"); another outcome's groups are its values.
_YES_NO = {"graft_detachment": ("attached", "detached"),
           "rebubbling": ("not rebubbled", "rebubbled")}


def _group_name(v, outcome: str) -> str:
    if v is None or (isinstance(v, float) and np.isnan(v)):
        return "not recorded"
    if isinstance(v, bool | np.bool_) or (v in (0, 1) and outcome in _YES_NO):
        no, yes = _YES_NO.get(outcome, ("no", "yes"))
        return yes if bool(v) else no
    return str(v)


# =========================================================================== page pieces
def counts_text(table: pd.DataFrame) -> str:
    """"N patients: k with a report, m failed." for the page."""
    ok = int((table["status"] == "ok").sum())
    return f"**{len(table)} patients**: {ok} with a report, {len(table) - ok} failed."


#: The study table's columns the page shows (all of them are in patients.csv).
PAGE_COLUMNS = ("patient", "status", "error", "report", "compliance_all_pct",
                "compliance_first_pct", "compliance_rest_pct", "compliance_day_pct",
                "compliance_night_pct", "episodes", "episodes_total_min",
                "episodes_longest_min", "episodes_longest_hours_since_surgery", "upright_min",
                "tilt_median_deg", "position_shifts_per_h", "worn_h", "off_head_h",
                "study_graft_detachment", "study_rebubbling")


def table_html(table: pd.DataFrame, columns=PAGE_COLUMNS) -> str:
    """The study table's main columns as HTML, each patient's report a link (values
    rounded to 0.1)."""
    from eits.safehtml import esc

    shown = table[[c for c in columns if c in table]].copy().round(1)
    for c in shown.columns:  # every text from data escaped here, where it is rendered
        if shown[c].dtype == object or pd.api.types.is_string_dtype(shown[c].dtype):
            shown[c] = shown[c].map(lambda v: esc(v) if isinstance(v, str) else v)
    shown["report"] = [f'<a href="{r}">report</a>' if isinstance(r, str) else ""
                       for r in shown["report"]]  # (escaped above)
    return shown.set_index("patient").to_html(escape=False, na_rep="")


def hourly_shown(hourly: pd.DataFrame) -> pd.DataFrame:
    """The cohort's hourly table for the page: the hours with patients, as columns."""
    return hourly[hourly["patients"] > 0].round(1).T


def quality_shown(quality: pd.DataFrame) -> pd.DataFrame:
    """The data-quality overview for the page: methods cut to their first words."""
    q = quality.set_index("patient").copy()
    if "calibration_gyr_method" in q:
        q["calibration_gyr_method"] = q["calibration_gyr_method"].map(
            lambda v: str(v).split(":")[0][:24] if isinstance(v, str) else v)
    return q.round(2)


def provenance_html(prov: dict) -> str:
    """The provenance table (:func:`provenance_table`) as HTML, every row shown."""
    return provenance_table(prov).to_html()


def provenance_table(prov: dict) -> pd.DataFrame:
    """The provenance (:func:`provenance`) as an item/value table for the page."""
    rows = [("eits version", prov.get("eits_version")), ("git commit", prov.get("git_commit")),
            ("generated", prov.get("generated")), ("registry", prov.get("registry"))]
    rows += [(f"study parameter: {k}", v) for k, v in prov.get("study_params", {}).items()]
    rows += [(f"input sha256: {k}", v) for k, v in prov.get("inputs", {}).items()]
    rows += [(f"pipeline parameter: {k}", v)
             for k, v in prov.get("pipeline_params", {}).items()]
    return pd.DataFrame(rows, columns=["item", "value"]).set_index("item")


def simulated_html(text: str) -> str:
    """The simulated-study sentence as the patient pages show theirs (escaped, boxed)."""
    import html

    return (f'<div style="background:#e8f0fe;border-left:.4em solid #3d5a80;padding:.5em .8em;'
            f'margin:.5em 0;font-weight:bold">{html.escape(text)}</div>')
