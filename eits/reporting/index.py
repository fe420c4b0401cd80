"""The patient index page (``reports/<id>/index.html``): the four questions a reader
brings answered from the stored result, with its CSS, print stylesheet and table helpers
(the notebook pages share :func:`page_header` and :func:`print_css`)."""

from __future__ import annotations

import datetime as _dt

import numpy as np
import pandas as pd

from eits import __version__
from eits.reporting.runner import _PRINT_CSS, Shown, git_commit, page_title

# =========================================================================== patient reports
PATIENT_NOTEBOOKS = ("02_stationary_periods", "03_drift_correction", "04_head_posture")
#: The page that shows the model comparison and the bench recordings.
DRIFT_PAGE = "03_drift_correction"
TITLES = {"02_stationary_periods": "Still periods", "03_drift_correction": "Drift correction",
          "04_head_posture": "Head posture"}
#: The pages that need a gyroscope: the still periods serve its bias model, page 03 the
#: drift, eq. 6, the heading and the thesis form.
GYRO_PAGES = ("02_stationary_periods", "03_drift_correction")
#: What the index says in their place for a recording without one.
NO_GYRO_PAGES = ("Still periods and drift correction: not made, because this recording has no "
                 "gyroscope (the drift model, thesis eq. 6, the heading and the thesis form "
                 "need one); the gravity form on this page and on Head posture needs only the "
                 "accelerometer.")


def report_pages(res) -> tuple[str, ...]:
    """The notebook pages of a patient's report: all of :data:`PATIENT_NOTEBOOKS`, or,
    for a recording without a gyroscope, those that do not need one."""
    if res.has_gyroscope:
        return PATIENT_NOTEBOOKS
    return tuple(n for n in PATIENT_NOTEBOOKS if n not in GYRO_PAGES)

_CSS = """body{font-family:sans-serif;max-width:62em;margin:2em auto;color:#222;line-height:1.35}
table{border-collapse:collapse;margin:.4em 0}td,th{padding:.25em .8em;
border-bottom:1px solid #ddd;text-align:left;vertical-align:top}th{background:#f3f3f3}
td.num{text-align:right}.warn{background:#fff3cd;padding:.5em;margin:.3em 0}
.sim{background:#e8f0fe;border-left:.4em solid #3d5a80;padding:.5em .8em;margin:.5em 0;
font-weight:bold}.big{font-size:1.6em;font-weight:bold}.read{font-size:1.1em;margin:.4em 0}
.two{display:flex;gap:1.5em;align-items:flex-start;flex-wrap:wrap}.small{font-size:.85em;
color:#555}.prov td,.prov th{font-size:.72em;padding:.1em .4em}
""" + _PRINT_CSS


def page_header(entry) -> str:
    """The HTML a notebook page shows first: the print style and, for a simulated
    recording, the "SIMULATED" note (:func:`eits.wording.simulated_note`)."""
    import html

    from eits.wording import simulated_note

    note = simulated_note(entry)
    return (f"<style>{_PRINT_CSS}\n.sim{{background:#e8f0fe;border-left:.4em solid #3d5a80;"
            f"padding:.5em .8em;margin:.5em 0;font-weight:bold}}</style>"
            + (f'<div class="sim">{html.escape(note)}</div>' if note else ""))


def _table(rows, *, header=None, cls: str = "") -> str:
    """An HTML table of (item, value, ...) rows (escaped); ``header`` names the columns. A
    DataFrame is shown with its index as the first column."""
    import html

    if isinstance(rows, pd.DataFrame):
        df = rows
        header = [df.index.name or "", *map(str, df.columns)]
        rows = [(i, *r) for i, r in zip(df.index, df.itertuples(index=False), strict=True)]
    c = f' class="{cls}"' if cls else ""
    head = ("<tr>" + "".join(f"<th>{html.escape(str(h))}</th>" for h in header) + "</tr>"
            if header else "")

    def cell(v, first):
        if isinstance(v, bool | np.bool_) or str(v) in ("True", "False"):
            v = "yes" if str(v) == "True" else "no"
        if first:
            return f"<th>{html.escape(str(v))}</th>"
        num = header is not None and isinstance(v, int | float | np.integer | np.floating)
        text = f"{v:g}" if isinstance(v, float | np.floating) else str(v)
        return f'<td class="num">{html.escape(text)}</td>' if num else \
            f"<td>{html.escape(text)}</td>"

    body = "".join("<tr>" + "".join(cell(v, i == 0) for i, v in enumerate(r)) + "</tr>"
                   for r in rows)
    return f"<table{c}>{head}{body}</table>"


def html_table(rows, header=None) -> str:
    """(item, value, ...) rows or a DataFrame as a plain HTML table (for notebook pages)."""
    return _table(rows, header=header)


def _png(fig, dpi: int = 90) -> str:
    """A figure as an embedded PNG data URI (the figure is closed)."""
    import base64
    import io

    import matplotlib.pyplot as plt

    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi, bbox_inches="tight")
    plt.close(fig)
    return "data:image/png;base64," + base64.b64encode(buf.getvalue()).decode()


def _short(sha: str) -> str:
    return sha[:16] if isinstance(sha, str) and len(sha) > 16 else str(sha)


def build_index(res, summary: dict, links: dict[str, str], run_s: float, *,
                sensor_report: str | None = None, top_episodes: int = 8) -> str:
    """The report's index.html, the page a clinician opens (read in a minute).

    From the top: the patient facts (simulated or not, operated eye, end of surgery, the
    removal and where it comes from), the headline figure, for more than one day of wear
    which days and hours met the regimen (:func:`_by_day`), warnings; where the head
    pointed (the gravity-form sector plot in % of worn time, a sentence reading it, the
    graft-support table of the operated eye); when it strayed (the longest deviation
    episodes); the timeline of the whole wear; the compliance figures and data quality;
    links to every page and to the sensor's calibration report; a short provenance.

    Parameters
    ----------
    res : Processed
    summary : dict  (:meth:`eits.pipeline.Processed.summary`)
    links : dict  page title -> file name (relative to the index)
    run_s : float  the report's run time, s (the one ``summary.json`` and ``eits report``
        give)
    sensor_report : str, optional
        Link to the sensor's calibration report (default ``../sensors/<device id>.html``,
        written by ``make calibration``).
    top_episodes : int
        How many of the longest deviation episodes to list.
    """

    from eits import plots, wording

    ep = res.posture()
    s = Shown(summary)
    entry = res.patient
    facts = wording.patient_facts(entry, ep)
    sim = wording.simulated_note(entry)
    d_all = ep.window("all")
    sector_img = _png(plots.sector_plot(
        d_all["direction_deg"], d_all["tilt_deg"], absolute=True, sectors=ep.params.sectors,
        rings_deg=ep.params.rings_deg, title=plots.window_title(ep, "all", d_all)))
    reading = wording.sector_reading(ep)
    graft = wording.graft_table(ep, eye=getattr(entry, "operated_eye", None))
    eps = wording.episodes_table(ep, longest=top_episodes)
    timeline = _png(plots.tilt_timeline(ep), dpi=80)
    from eits import regimen as rg

    reg = res.regimen()
    hours = rg.hours_table(ep, reg)
    days = rg.days_table(ep, reg, hours)
    regimen_line, days_html, trend = _regimen_parts(reg, days, ep, summary)
    by_day = _by_day(reg, hours, days, summary) if len(days) > 1 else None
    head = [
        (f"within {s['headline_deg']:g} deg of supine, all", f"{s['compliance_all_pct']:.1f} %"),
        (ep.first_window, f"{s['compliance_first_pct']:.1f} %"),
        (ep.rest_window, f"{s['compliance_rest_pct']:.1f} %"),
        ("day / night", f"{s['compliance_day_pct']:.1f} % / {s['compliance_night_pct']:.1f} %"),
        ("deviation episodes (>= 1 min)", f"{s['episodes']}, {s['episodes_total_min']:.0f} min "
                                          f"in total, longest {s['episodes_longest_min']:.1f} min"),
        ("hours with > 10 min upright", s["upright_hours_flagged"]),
        ("median tilt", f"{s['tilt_median_deg']:.1f} deg"),
        ("position shifts per hour", f"{s['position_shifts_per_h']:.1f}"),
    ]
    qc = res.qc
    clipped_acc = sum(qc.get("clipped_acc") or [0])
    clipped_gyr = sum(qc.get("clipped_gyr") or [0])
    quality = [
        ("recorded", f"{s['hours_recorded']:.1f} h at {qc.get('fs_hz', 0):.2f} Hz"),
        ("worn and counted", f"{s['worn_h']:.1f} h (before surgery {s['before_surgery_h']:.1f} h,"
                             f" after removal {s['after_removal_h']:.1f} h, off the head "
                             f"{s['off_head_h']:.1f} h, excluded {s['excluded_h']:.2f} h)"),
        ("gaps", f"{len(res.gaps)} ({res.gaps['duration_s'].clip(lower=0).sum():.1f} s)"),
        ("skipped blocks", qc.get("n_blocks_skipped", 0)),
        ("clipped samples (acc / gyro)", f"{clipped_acc} / {clipped_gyr}"),
        ("sensor faults (excluded)", summary.get("faults") or "none"),
        ("counted as worn, for review", f"{s['wear_review_min']:.0f} min in "
                                        f"{s['wear_review_stretches']} stretch(es)"),
        ("probably off the head", f"{s['off_head_min']:.0f} min in {s['off_head_spells']} "
                                  "spell(s)"),
        ("sensor calibration", "applied" if qc.get("calibrated") else "NONE"),
        ("drift model", qc.get("drift_model")),
    ]
    device = qc.get("device_id") or entry.sensor
    sensor_report = sensor_report or f"../sensors/{device}.html"
    sensor_link = (f"Sensor {device}: calibration report", sensor_report)
    if not res.has_gyroscope:
        quality[4] = ("clipped samples (acc)", f"{clipped_acc} (no gyroscope)")
        from eits.pipeline import NO_GYRO_CALIBRATION

        if res.calibration.notes == NO_GYRO_CALIBRATION:  # no calibration file
            sensor_link = (f"Sensor {device}: no cube calibration (accelerometer only; "
                           "calibrated from the recording's own still windows where they "
                           "cover the sphere)", None)
    prov = [("eits version", __version__), ("git commit", git_commit()),
            ("processed result (cache key)", res.key), ("report run time", f"{run_s:.1f} s"),
            ("generated", _dt.datetime.now().replace(microsecond=0).isoformat())]
    prov += [(f"input sha256: {k}", _short(v)) for k, v in res.inputs.items()]
    rows = res.run_params.rows()
    third = -(-len(rows) // 3)
    title = f"EITS head-posture report: {entry.id}" + (" (simulated)" if sim else "")
    from markupsafe import Markup

    from eits.safehtml import sanitise_page

    page = _template("index.html.j2").render(
        title=title, page_title=page_title("Report index", f"patient {entry.id}"),
        css=Markup(_CSS), sim=sim, facts=Markup(_table(facts)), s=s,
        warnings=[*res.warnings, *ep.warnings], reading=reading, sector_img=sector_img,
        eye=str(getattr(entry, "operated_eye", None) or "unknown"),
        graft=Markup(_table(graft)) if graft is not None else None,
        n_episodes=len(eps), episodes=Markup(_table(eps)), timeline=timeline,
        headline=Markup(_table(head)), quality=Markup(_table(quality)),
        regimen_line=regimen_line, days=Markup(days_html), trend=trend, by_day=by_day,
        timeline_title=("Tilt over 24 hours" if len(days) <= 1 else "Tilt over the whole "
                        f"wear ({int((days['recorded_h'] > 0).sum())} days recorded)"),
        links=[*links.items(), sensor_link,
               *([] if res.has_gyroscope else [(NO_GYRO_PAGES, None)])],
        provenance=Markup(_table(prov, cls="prov")),
        parameters=[Markup(_table(rows[k:k + third], header=["parameter", "value"],
                                  cls="prov")) for k in range(0, len(rows), third)])
    return sanitise_page(page)


def _by_day(reg, hours: pd.DataFrame, days: pd.DataFrame, summary: dict) -> dict:
    """The first screen's answer for more than one day, "which days and hours met the
    regimen": the per-day line (:func:`eits.wording.days_line`), how much of the
    prescribed time was recorded (:func:`eits.wording.recorded_line`) and the day x hour
    grid (:func:`eits.plots.days.regimen_grid`) with its text alternative."""
    from eits import wording
    from eits.plots.days import regimen_grid

    line = wording.days_line(days)
    return {"regimen": reg.describe(), "line": line,
            "recorded": wording.recorded_line(summary),
            "grid": _png(regimen_grid(hours, days, reg), dpi=96),
            "alt": "grid of the prescribed hours, one row per day of wear, each hour met, "
                   f"not met, undetermined or not recorded: {line}"}


def _regimen_parts(reg, days: pd.DataFrame, ep, summary: dict) -> tuple[str, str, str | None]:
    """The index's regimen section: one line against the prescription ``reg``, a table of
    each day (``days``, :func:`eits.regimen.days_table`) and, for more than one day, the
    trend figure (:func:`eits.plots.days.regimen_trend`)."""
    from eits.plots.days import regimen_trend

    s = Shown(summary)
    partly = int(summary["regimen_hours_undetermined"] + summary["regimen_hours_not_recorded"])
    line = (f"Prescribed: {reg.describe()}. {s['regimen_hours_met']} of "
            f"{int(round(reg.prescribed_h))} prescribed hours met, {s['regimen_hours_not_met']} "
            f"not met, {partly} not fully recorded ({s['regimen_recorded_pct']:.0f} % of the "
            f"prescribed time recorded); {s['regimen_excess_min']:.0f} min out of position "
            "beyond the allowance. Unrecorded time is counted neither way.")
    nbsp = "\u00a0"  # "day 1" and "not met" kept on one line each in a narrow column
    shown = pd.DataFrame({
        "status": [str(v).replace(" ", nbsp) for v in days["status"]],
        "recorded (h)": days["recorded_h"].round(1).to_numpy(),
        "hours met / not met": [f"{a} / {b}" for a, b in zip(days["hours_met"],
                                                             days["hours_not_met"], strict=True)],
        f"within {reg.within_deg:g} deg (%)": days["within_regimen_pct"].round(1).to_numpy(),
        "beyond the allowance (min)": days["excess_min"].round(0).to_numpy(),
        "night within 30 deg (%)": days["night_within_30_pct"].round(1).to_numpy(),
        "episodes": days["episodes"].to_numpy()},
        index=pd.Index([f"day{nbsp}{d}" for d in days["day"]], name="day"))
    trend = _png(regimen_trend(ep, reg, days), dpi=80) if len(days) > 1 else None
    return line, _table(shown.astype(object).fillna("n/a")), trend


def _template(name: str):
    """A page template of ``eits/reporting/templates`` (Jinja2, every value escaped unless
    it is markup the code made, e.g. a table of :func:`_table`)."""
    import jinja2

    env = _ENV.get("env")
    if env is None:
        env = _ENV["env"] = jinja2.Environment(
            loader=jinja2.PackageLoader("eits.reporting", "templates"),
            autoescape=True, undefined=jinja2.StrictUndefined, keep_trailing_newline=True)
        env.filters["num"] = lambda v, spec: format(v, spec)  # n/a for None (Shown)
    return env.get_template(name)


_ENV: dict = {}
