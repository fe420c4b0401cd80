"""Words and tables for the reader of a report: one vocabulary for postures, sentences that
read a figure, and tables with human headers and units.

One vocabulary (used by every page):

- **direction of tilt** (gravity form, :func:`eits.posture.direction_deg`), in four
  quarters centred on the head axes: *left ear down*, *chin up* (head tilted back),
  *right ear down*, *chin down* (head tilted forward, as when sitting up) — the labels of
  the gravity sector plot (:data:`eits.plots.GRAVITY_LABELS`);
- **posture categories** (:data:`eits.posture.CATEGORIES`), named by :data:`CATEGORY_NAMES`
  and defined once by :data:`CATEGORY_DEFINITIONS`;
- **graft quadrants** are named with the direction of tilt that leaves them unsupported
  (:func:`graft_table`): the inferior graft loses the bubble when the chin goes down.

Nothing here computes a posture figure: the numbers come from :mod:`eits.posture`.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from eits import posture

#: The four directions of tilt (gravity form), polar angle of the quarter's centre -> name.
DIRECTIONS = dict(zip((0, 90, 180, -90), posture.DIRECTIONS, strict=True))

#: Display names of :data:`eits.posture.CATEGORIES`.
CATEGORY_NAMES = {
    "supine": "supine (face up)",
    "left side": "left ear down (lying on the left side)",
    "right side": "right ear down (lying on the right side)",
    "prone": "prone (face down)",
    "upright": "upright (sitting or standing; chin down on the sector plots)",
    "head down": "head down (top of the head lowest)",
}

#: What each category means, from the upward direction ``u`` in head coordinates
#: (:func:`eits.posture.categories`; docs/conventions.md).
CATEGORY_DEFINITIONS = {
    "supine": "the forehead's axis is the head axis closest to vertical and points up: a "
              "tilt from supine up to about 45 deg (55 deg for a tilt between two axes)",
    "left side": "the ear axis is closest to vertical, left ear lowest",
    "right side": "the ear axis is closest to vertical, right ear lowest",
    "prone": "the forehead's axis is closest to vertical and points down",
    "upright": "the top of the head points within about 45 deg of straight up (u_y > "
               "upright_cos)",
    "head down": "the top-of-head axis is closest to vertical, top of the head lowest",
}


def direction_names(direction_deg) -> np.ndarray:
    """The quarter (:data:`DIRECTIONS`, :func:`eits.posture.direction_quarter`) each
    gravity-form direction of tilt falls in."""
    return np.asarray(posture.DIRECTIONS, dtype=object)[posture.direction_quarter(
        direction_deg)]


def _pct_text(x: float) -> str:
    return f"{x:.0f} %" if x >= 1 else f"{x:.1f} %"


def sector_reading(ep: posture.Epochs, window: str = "all", *, share: bool = True) -> str:
    """One sentence reading the sector plot of a window: the share of time within the
    headline angle of supine and where the head pointed for most of the rest, e.g. "The
    head was within 30 deg of supine 84 % of the worn time; most of the rest (12 % of the
    time) it was tilted left ear down, then chin down (3 %).". Without ``share`` (a page
    that shows the share in a table) only the rest is read: "Beyond 30 deg the head was
    mostly tilted left ear down (12 % of the time), ..."."""
    d = ep.window(window)
    lim = ep.params.headline_deg
    if not len(d):
        return f"No worn time in the window {window!r}: nothing to read."
    tilt = d["tilt_deg"].to_numpy()
    within = 100 * float(np.mean(tilt < lim))
    rest = tilt >= lim
    if share:
        text = f"The head was within {lim:g} deg of supine {_pct_text(within)} of the worn time"
        if not rest.any():
            return text + "; it never tilted further."
    elif not rest.any():
        return f"The head never tilted beyond {lim:g} deg."
    names = direction_names(d["direction_deg"].to_numpy()[rest])
    counts = pd.Series(names).value_counts()
    pct = 100 * counts / len(tilt)
    first = counts.index[0]
    if share:
        text += (f"; most of the rest ({_pct_text(pct.iloc[0])} of the time) it was tilted "
                 f"{first}")
    else:
        text = (f"Beyond {lim:g} deg the head was mostly tilted {first} "
                f"({_pct_text(pct.iloc[0])} of the time)")
    if len(counts) > 1 and counts.iloc[1] >= 0.25 * counts.iloc[0]:
        text += f", then {counts.index[1]} ({_pct_text(pct.iloc[1])})"
    big = int((tilt >= 90).sum())
    if big:
        text += f"; beyond 90 deg {_pct_text(100 * big / len(tilt))} of the time"
    return text + "."


def graft_table(ep: posture.Epochs, window: str = "all", *, eye: str | None = None,
                supported_row: bool = True) -> pd.DataFrame | None:
    """The graft-support table of the operated eye (:func:`eits.posture.graft_time`) for a
    reader: each graft quadrant, the direction of tilt that leaves it unsupported by the
    bubble, and the time; None when the operated eye is unknown. ``supported_row`` adds the
    time the whole graft is supported (tilt below ``graft_min_tilt_deg``)."""
    g = posture.graft_time(ep, window)
    if g is None:
        return None
    eye = eye or _eye_of(ep)
    nasal_ear = "left ear down" if eye == "right" else "right ear down"
    temporal_ear = "right ear down" if eye == "right" else "left ear down"
    when = {"superior": "chin up (head tilted back)",
            "nasal": f"{nasal_ear} (towards the nose)",
            "inferior": "chin down (sitting up, head forward)",
            "temporal": f"{temporal_ear} (away from the nose)"}
    rows = []
    for (_name, r), q in zip(g.iterrows(), [*posture.QUADRANTS, None], strict=True):
        if q is None:
            if not supported_row:  # the "within 15 deg" figure, shown elsewhere on the page
                continue
            rows.append((f"whole graft supported (tilt < {ep.params.graft_min_tilt_deg:g} "
                         "deg)", "near supine", r["hours"], r["%"]))
        else:
            rows.append((f"{q} graft unsupported", when[q], r["hours"], r["%"]))
    return pd.DataFrame(rows, columns=["graft quadrant", "when the head is tilted",
                                       "time (h)", "% of worn time"]).round(
        {"time (h)": 2, "% of worn time": 1}).set_index("graft quadrant")


def _eye_of(ep: posture.Epochs) -> str | None:
    """The operated eye, recovered from the quadrant column (left and right differ in
    where "nasal" is)."""
    d = ep.df
    if "graft_quadrant" not in d:
        return None
    sel = (d["tilt_deg"] >= ep.params.graft_min_tilt_deg).to_numpy()
    if not sel.any():
        return None
    up = d.loc[sel, ["up_x", "up_y", "up_z"]].to_numpy(np.float64)[:200]
    q = d.loc[sel, "graft_quadrant"].to_numpy()[:200]
    right = posture.graft_quadrant(up, "right")
    return "right" if np.array_equal(right, q) else "left"


def category_table(ep: posture.Epochs, window: str = "all") -> pd.DataFrame:
    """Time per posture category with its name and definition (:data:`CATEGORY_NAMES`,
    :data:`CATEGORY_DEFINITIONS`)."""
    c = posture.category_time(ep, window)
    return pd.DataFrame({
        "posture": [CATEGORY_NAMES[k] for k in c.index],
        "defined as": [CATEGORY_DEFINITIONS[k].replace(
            "upright_cos", f"{ep.params.upright_cos:g}") for k in c.index],
        "time (h)": c["hours"].round(2).to_numpy(),
        "% of worn time": c["%"].round(1).to_numpy()}).set_index("posture")


def episodes_table(ep: posture.Epochs, longest: int | None = None) -> pd.DataFrame:
    """Deviation episodes (:func:`eits.posture.episodes`) for a reader, indexed by their
    ``episode`` id (the number ``episodes.csv`` gives them): clock time, hours since
    surgery, duration, the largest tilt and where the head mostly pointed; the
    ``longest`` ones first when given (else in time order), each keeping its id."""
    eps = posture.episodes(ep)
    out = pd.DataFrame({
        "start (clock)": pd.to_datetime(eps["start"]).dt.strftime("%d %b %H:%M:%S"),
        "hours since surgery": eps["hours_since_surgery"].astype(float).round(2),
        "duration (min)": eps["duration_min"].astype(float).round(1),
        "largest tilt (deg)": eps["max_tilt_deg"].astype(float).round(0),
        "head mostly": eps["direction"]}).set_index(eps["episode"].rename("episode"))
    if longest is not None:
        out = out.sort_values("duration (min)", ascending=False, kind="stable").head(longest)
    return out


def compliance_table(ep: posture.Epochs) -> pd.DataFrame:
    """% of worn time within each angle of supine per window, and the window's worn hours."""
    c = posture.compliance(ep)
    names = {posture.within_column(t): f"within {t:g} deg (% of time)"
             for t in ep.params.thresholds_deg}
    c = c.rename(columns={**names, "worn_h": "worn time (h)"})
    return c.round(1).rename_axis("window")


def hourly_table(ep: posture.Epochs) -> pd.DataFrame:
    """The hour-by-hour table (:func:`eits.posture.hourly`) with human headers: hours since
    surgery as "0-1", "1-2", ..., the day of wear (when there is more than one), the
    clock time, flags as "yes" or blank, and the
    minutes inside the night window (an hour at the night's edge counts its part)."""
    hr = posture.hourly(ep)
    if not len(hr):
        return pd.DataFrame()
    out = pd.DataFrame({"hours since surgery": [f"{k}-{k + 1}" for k in hr["hour"]],
                        "clock": hr["clock"], "worn (min)": hr["worn_min"].round(0)})
    if hr["day"].nunique() > 1:  # the whole wear: say which day each hour is of
        out.insert(1, "day of wear", hr["day"])
    for t in ep.params.thresholds_deg:
        out[f"within {t:g} deg (%)"] = hr[posture.within_column(t)].round(0)
    out["out of tolerance (min)"] = hr["out_of_tolerance_min"].round(1)
    out["upright (min)"] = hr["upright_min"].round(1)
    out[f"> {ep.params.upright_flag_min:g} min upright"] = np.where(hr["upright_flag"], "yes",
                                                                    "")
    out["position shifts"] = hr["position_shifts"]
    out["night (min)"] = hr["night_min"].round(0)
    return out.set_index("hours since surgery")


def _when(ts) -> str:
    return "unknown" if ts is None or pd.isna(ts) else pd.Timestamp(ts).strftime(
        "%Y-%m-%d %H:%M")


def patient_facts(entry, ep: posture.Epochs) -> list[tuple[str, str]]:
    """(item, value) rows a clinician checks first: simulated or not, the operated eye,
    the end of surgery, the removal (the registry's, detected, or the default), worn time."""
    removal = {"registry": "from the registry (sensor_removed)",
               "detected": "detected (the sensor lay still off the head to the end)",
               "default": "NOT in the registry: assumed at the end of surgery + 24 h"
               }.get(ep.removal_source, ep.removal_source)
    worn = ep.hours(int(ep.df["included"].sum()))
    return [
        ("recording", "SIMULATED (eits.simulate), not patient data" if is_simulated(entry)
         else "patient recording"),
        ("operated eye", getattr(entry, "operated_eye", None) or "not in the registry"),
        ("end of surgery", _when(ep.surgery_end)),
        ("sensor removed", f"{_when(ep.removal)}, {removal}"),
        ("worn time counted", f"{worn:.1f} h"),
    ]


def is_simulated(entry) -> bool:
    """Whether a registry entry is a simulated recording (it names a ground-truth file)."""
    return bool(getattr(entry, "truth", None))


def simulated_note(entry) -> str:
    """The sentence every page of a simulated recording shows ("" for patient data)."""
    if not is_simulated(entry):
        return ""
    return ("SIMULATED recording: made by eits.simulate with a known ground truth; these "
            "are not patient data.")


def model_table(table: pd.DataFrame) -> pd.DataFrame:
    """The model comparison (:func:`eits.compare.comparison` ``table``) with human headers
    and units; columns that are empty (no ground truth) are left out. "sector diff." is the
    share of time the model's sector plot puts in another cell than the truth's."""
    names = {"heading_rms_deg": "heading error, RMS (deg)",
             "tilt_rms_deg": "tilt error, RMS (deg)",
             "yaw_span_deg": "range of yaw (deg)", "seconds": "run time (s)"}
    out = table.set_index("method").rename_axis("method")
    cols = {}
    for c in out.columns:
        if c in names:
            cols[c] = names[c]
        elif c.startswith("sector_diff_") and c.endswith("_pct"):
            form, window = c[len("sector_diff_"):-len("_pct")].split("_", 1)
            cols[c] = f"sector diff. {form}, {window} (%)"
    out = out.rename(columns=cols)[list(cols.values())]
    return out.dropna(axis=1, how="all").round(2)


def pooled_scores(scores: pd.DataFrame) -> pd.DataFrame:
    """Thesis eq. 6 pooled over a bench recording's reference periods, per model, in and
    out of sample (:func:`eits.compare.bench_scores`)."""
    pooled = scores[scores.period.astype(str) == "all"].pivot(index="model", columns="scoring",
                                                              values="sum_deg")
    order = list(dict.fromkeys(scores["model"]))
    pooled = pooled.reindex([m for m in order if m in pooled.index])
    return pooled.rename(columns=lambda c: f"RMSE roll + pitch + yaw, {c} (deg)").round(3)


def period_alpha_beta(alpha: pd.DataFrame, beta: pd.DataFrame, periods: pd.DataFrame, *,
                      t0_s: float, surgery_end_s: float, first: int | None = 12
                      ) -> pd.DataFrame:
    """Thesis tables 1-2 on a patient: alpha (deg/s) and beta (deg/s per s) of the linear
    regression per still period and axis (thesis eqs. 2-4), for the periods that start
    after the end of surgery only (the ones before are on the table or in the bed before
    the sensor was on the head), numbered from 1, with their start in hours since the end
    of surgery and the bias each period measured.

    ``alpha`` and ``beta`` are :meth:`eits.drift.DriftModel.alpha_beta` of a fit on
    ``periods`` (one row each, in order; device clock ``t_start_s``, ``t_end_s``); ``t0_s``
    is the recording's first sample, the origin of the regression's time t. alpha is the
    line's value at t = 0 (eq. 2 ``b = alpha + beta t``, eq. 3 ``alpha = b_bar - beta
    t_bar``), i.e. each period's bias taken back to the start of the recording; the bias
    at the period is ``b_bar = alpha + beta t_bar`` at its mid-time ``t_bar``.
    """
    if not len(alpha) == len(beta) == len(periods):
        raise ValueError(f"alpha, beta and the periods differ in length ({len(alpha)}, "
                         f"{len(beta)}, {len(periods)}): they must be one fit's rows")
    start_s = periods["t_start_s"].to_numpy(np.float64)
    mid_s = 0.5 * (start_s + periods["t_end_s"].to_numpy(np.float64)) - t0_s
    after = start_s >= surgery_end_s
    a = alpha.to_numpy(np.float64)[after]
    b = beta.to_numpy(np.float64)[after]
    out = pd.DataFrame({"start (h since the end of surgery)":
                        np.round((start_s[after] - surgery_end_s) / 3600, 2)})
    for i, ax in enumerate("xyz"):
        out[f"alpha {ax} (deg/s)"] = a[:, i]
    for i, ax in enumerate("xyz"):
        out[f"beta {ax} (deg/s/s)"] = b[:, i]
    for i, ax in enumerate("xyz"):
        out[f"bias {ax} at the period (deg/s)"] = a[:, i] + b[:, i] * mid_s[after]
    out.index = pd.RangeIndex(1, len(out) + 1, name="still period after surgery")
    return out.head(first) if first else out


def calibrated_worse_note(scores: pd.DataFrame, scoring: str = "in-sample") -> str:
    """Why the calibrated recording scores worse than the raw one on thesis eq. 6, in
    Markdown, with the pooled scores of :func:`eits.compare.bench_scores`; empty when it
    does not (the note is shown only when it happens)."""
    pooled = scores[(scores.period.astype(str) == "all") & (scores.scoring == scoring)]
    pooled = pooled.set_index("model")
    if not {"raw", "calibrated"} <= set(pooled.index):
        return ""
    raw, cal = pooled.loc["raw"], pooled.loc["calibrated"]
    if not cal["sum_deg"] > raw["sum_deg"]:
        return ""
    worst = max(("roll", "pitch", "yaw"),
                key=lambda a: cal[f"{a}_deg"] - raw[f"{a}_deg"])
    return (f"**Calibrated scores worse than raw here** ({cal['sum_deg']:.1f} deg against "
            f"{raw['sum_deg']:.1f} deg, {scoring}, pooled), almost all of it in {worst} "
            f"({cal[f'{worst}_deg']:.1f} against {raw[f'{worst}_deg']:.1f} deg). Eq. 6 "
            "reads the angle at the reference periods, and yaw there is the integral of "
            "every bias error since the start: gravity corrects roll and pitch, nothing "
            "corrects yaw. The calibration subtracts the gyroscope bias measured on the "
            "cube, at another time and temperature; on this recording the bias differs "
            "from it, and what is left after subtracting (this recording's bias minus the "
            "cube's) can be larger than the raw bias itself, or of the other sign: 0.01 "
            "deg/s left over is 36 deg an hour. A calibration does not correct drift; the "
            "drift models, fitted on this recording's own still periods, score far below "
            "both. The zoomed reference period in the figure above shows the angle each "
            "version has left at the last reference period.")


def benches_side_by_side(tables: dict[str, pd.DataFrame]) -> pd.DataFrame:
    """Thesis table 1 or 2 across bench recordings: per reference period (rows) each axis
    with one column per recording, side by side (``tables``: bench id -> the ``alpha`` or
    ``beta`` table of :func:`eits.compare.bench_figures`)."""
    parts = {b: t.drop(columns=[c for c in t.columns if c.startswith("start")])
             for b, t in tables.items()}
    if not parts:
        return pd.DataFrame()
    out = pd.concat(parts, axis=1)
    cols = sorted(out.columns, key=lambda bc: (bc[1], list(parts).index(bc[0])))
    out = out[cols]
    out.columns = [f"{c} [{b}]" for b, c in out.columns]
    return out


#: The still-period settings (:class:`eits.stationary.StationaryParams`) in words, with
#: their units: name -> (words, unit).
_STATIONARY_WORDS = {
    "window_s": ("detection window", "s"),
    "gyr_std_threshold_dps": ("largest gyroscope scatter in a window", "deg/s"),
    "acc_std_threshold_g": ("largest accelerometer scatter in a window", "g"),
    "gyr_abs_threshold_dps": ("largest mean rate in a window", "deg/s"),
    "min_duration_s": ("shortest still stretch detected", "s"),
    "min_period_s": ("shortest period used", "s"),
    "outlier_dps": ("largest departure from the neighbours' bias", "deg/s"),
    "outlier_neighbours": ("neighbours compared on each side", ""),
    "refine_dps": ("largest departure from the period's own bias (trimming)", "deg/s"),
    "refine_window_s": ("trimming window", "s"),
    "temp_smooth_s": ("temperature smoothing", "s"),
}


def stationary_settings(params: dict) -> dict:
    """The still-period settings of a run (``res.params["stationary"]``) as a page shows
    them: each in words with its unit (``"detection window": "0.5 s"``); a setting not
    known here keeps its name."""
    out = {}
    for k, v in params.items():
        words, unit = _STATIONARY_WORDS.get(k, (k, ""))
        out[words] = f"{v:g} {unit}".strip() if isinstance(v, int | float) else str(v)
    return out


# =========================================================================== day by day
def _d_h(hours: float) -> str:
    """Hours as days and hours: "3 d 10 h", "5 d", "10 h"."""
    total = int(round(float(hours)))
    d, h = divmod(total, 24)
    return " ".join(p for p in (f"{d} d" if d else "", f"{h} h" if h or not d else "") if p)


def days_line(days: pd.DataFrame) -> str:
    """The regimen day by day in one line (:func:`eits.regimen.days_table` rows): "Day 1
    met 22/24 h (2 not met); day 2 met 24/24 h; day 3 met 10/24 h (14 not recorded)"; a day
    after the prescription reads "day 4 not prescribed"."""
    parts = []
    for r in days.itertuples():
        if not r.prescribed_h > 0:
            parts.append(f"day {r.day} not prescribed")
            continue
        rest = [f"{n} {s}" for n, s in ((r.hours_not_met, "not met"),
                                        (r.hours_undetermined, "undetermined"),
                                        (r.hours_not_recorded, "not recorded")) if n]
        parts.append(f"day {r.day} met {r.hours_met}/{int(round(r.prescribed_h))} h"
                     + (f" ({', '.join(rest)})" if rest else ""))
    text = "; ".join(parts)
    return text[:1].upper() + text[1:] + "." if text else ""


def recorded_line(summary: dict) -> str:
    """How much of the prescribed time was recorded (:func:`eits.regimen.summary` keys):
    "Recorded 3 d 10 h of the prescribed 5 d (69 %); the rest is not counted, as met or not
    met." (the second half only when some of it was not recorded)."""
    rec, pres = summary["regimen_recorded_h"], summary["regimen_prescribed_h"]
    pct = summary["regimen_recorded_pct"]
    text = f"Recorded {_d_h(rec)} of the prescribed {_d_h(pres)} ({pct:.0f} %)"
    return text + ("; the rest is not counted, as met or not met." if pct < 99.95 else ".")


def day_by_day_table(days: pd.DataFrame, within_deg: float = 30.0) -> pd.DataFrame:
    """Each day of wear and its night (:func:`eits.regimen.days_table`) for a reader: worn
    hours, % within the regimen's angle (``within_deg``; once when it is 30 deg) and
    within 30 deg, hours within 30 deg, deviation episodes, and the hours each graft
    quadrant was unsupported (left out without the operated eye). Rows "day k" and
    "night k" (the night epochs of day k)."""
    rows = []
    for r in days.to_dict("records"):
        for label, pre in ((f"day {r['day']}", ""), (f"night {r['day']}", "night_")):
            worn = r[f"{pre}recorded_h"]
            row = {"": label, "worn (h)": round(worn, 1)}
            if within_deg != 30.0:
                row[f"within {within_deg:g} deg (%)"] = round(r[f"{pre}within_regimen_pct"], 1)
            w30 = r[f"{pre}within_30_pct"]
            row["within 30 deg (%)"] = round(w30, 1)
            row["within 30 deg (h)"] = round(w30 * worn / 100, 1) if np.isfinite(w30) else np.nan
            row["episodes (n)"] = r[f"{pre}episodes"]
            for q in posture.QUADRANTS:
                row[f"{q} unsupported (h)"] = round(r[f"{pre}graft_{q}_unsupported_h"], 2)
            rows.append(row)
    out = pd.DataFrame(rows).set_index("")
    return out.dropna(axis=1, how="all").rename_axis("day of wear")
