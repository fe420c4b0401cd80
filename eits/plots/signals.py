"""Figures of signals and models: still periods over the gyroscope, the calibration's
residuals, the drift models' bias, errors and RMSE over time, Euler panels and the bench
scores (pages 01-03)."""

from __future__ import annotations

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
from matplotlib.collections import PolyCollection

from eits.evaluation import rms
from eits.plots.colors import AXIS_COLORS, MODEL_COLORS, model_color
from eits.plots.layout import (
    _LEGEND_IN,
    _PAD_IN,
    _SUPTITLE_IN,
    _TITLE_IN,
    _TITLE_Y,
    _XLABEL_IN,
    TRACE_COLUMNS,
    _place_axes,
    envelope_index,
    time_axis,
)


def periods_over_gyro(rec, periods: pd.DataFrame, rotations: pd.DataFrame | None =
                      None, *, columns: int = TRACE_COLUMNS, title: str = "",
                      t0_s: float | None = None, since: str = "the start",
                      moves: str = "", first_s: float | None = None,
                      bin_s: float | None = None) -> plt.Figure:
    """Gyroscope per axis with the still periods shaded (and protocol rotations labelled).

    ``rec`` is a Recording or anything with ``t_s``, ``gyr_dps`` and ``n_samples`` (the
    cached :class:`eits.pipeline.Signals`). Each axis is drawn as its min/max envelope at
    ``columns`` pixel columns (:func:`envelope_index`: every peak is kept). The time axis
    is in hours (minutes for less than 2 h) from ``t0_s`` (device clock, s; default the
    first sample), described by ``since`` (e.g. "the end of surgery"): :func:`time_axis`.
    The protocol's turns are labelled "turn k" (from 1, as the turns table numbers them);
    with ``moves`` (e.g. "face") every other motion between two still periods (a peak
    over 20 deg/s) is labelled "<moves> k" too, so that no large peak is left unnamed.
    ``first_s`` draws only the first that many seconds (a zoom in which a dense trace is
    read as a line, not a solid band). ``bin_s`` draws each axis as its mean over bins of
    that many seconds, over a light band from the bin's minimum to its maximum: at the
    full rate the sensor's noise fills every pixel column, the mean shows the rate.
    """
    fig, ax = plt.subplots(figsize=(11, 3.8))
    if first_s is not None:
        from types import SimpleNamespace

        n = int(np.searchsorted(rec.t_s, rec.t_s[0] + first_s, side="right"))
        rec = SimpleNamespace(t_s=np.asarray(rec.t_s[:n]), gyr_dps=np.asarray(rec.gyr_dps[:n]),
                              n_samples=n)
    z = float(rec.t_s[0]) if t0_s is None else float(t0_s)
    _, xlabel, div = time_axis(rec.t_s, z, since)
    t_s = np.asarray(rec.t_s, dtype=np.float64)
    if bin_s:
        b = np.floor((t_s - t_s[0]) / bin_s).astype(np.int64)
        starts = np.flatnonzero(np.r_[True, b[1:] != b[:-1]])
        t_bin = (t_s[0] + (b[starts] + 0.5) * bin_s - z) / div
    for i, (axis, c) in enumerate(AXIS_COLORS.items()):
        if bin_s:
            g = np.asarray(rec.gyr_dps[:, i], dtype=np.float64)
            mean = np.add.reduceat(g, starts) / np.diff(np.r_[starts, len(g)])
            ax.fill_between(t_bin, np.minimum.reduceat(g, starts),
                            np.maximum.reduceat(g, starts), color=c, alpha=0.2, lw=0,
                            zorder=2)
            ax.plot(t_bin, mean, lw=1.0, color=c, label=f"gyr {axis} ({bin_s:g} s mean)")
            continue
        k = envelope_index(t_s, rec.gyr_dps[:, i], columns)
        ax.plot((t_s[k] - z) / div, rec.gyr_dps[k, i], lw=0.6, color=c, label=f"gyr {axis}")
    t_first, t_end = rec.t_s[0], rec.t_s[-1]
    start_s = periods["t_start_s"].to_numpy(np.float64)
    end_s = periods["t_end_s"].to_numpy(np.float64)
    shown = (end_s >= t_first) & (start_s <= t_end)  # only the stretch shown
    if shown.any():  # one collection, behind the traces, full height (axes coordinates)
        x0 = (np.maximum(start_s[shown], t_first) - z) / div
        x1 = (np.minimum(end_s[shown], t_end) - z) / div
        ax.add_collection(PolyCollection(
            [((a, 0), (a, 1), (b, 1), (b, 0)) for a, b in zip(x0, x1, strict=True)],
            facecolors="0.85", edgecolors="none", linewidths=0, label="still period",
            transform=ax.get_xaxis_transform(), zorder=1), autolim=False)
    ax.set_xlim((t_first - z) / div, (t_end - z) / div)
    top = ax.get_ylim()[1]
    turn_mid_s = []
    if rotations is not None:
        for k, r in enumerate(rotations.itertuples(), start=1):
            turn_mid_s.append(0.5 * (r.t_start_s + r.t_end_s))
            ax.annotate(f"turn {k}\n{r.nominal_deg:+.0f} {r.axis}", ((turn_mid_s[-1] - z) / div,
                        top), ha="center", va="top", fontsize=8)
    if moves and len(start_s) > 1:
        gyr_abs = np.abs(np.asarray(rec.gyr_dps, dtype=np.float64)).max(axis=1)
        n = 0
        for a_s, b_s in zip(end_s[:-1], start_s[1:], strict=True):
            if any(a_s <= m <= b_s for m in turn_mid_s):
                continue
            i0, i1 = np.searchsorted(t_s, [a_s, b_s])
            if i1 > i0 and gyr_abs[i0:i1].max() > 20.0:
                n += 1
                ax.annotate(f"{moves} {n}", ((0.5 * (a_s + b_s) - z) / div, top), ha="center",
                            va="top", fontsize=8, color="0.35")
    ax.set_xlabel(xlabel)
    ax.set_ylabel("angular rate (deg/s)")
    ax.set_title(title or "gyroscope; still periods shaded", y=_TITLE_Y)
    ax.legend(loc="lower right", fontsize=8, ncols=4)
    _place_axes(fig, left_in=0.79, top_in=_TITLE_IN[12])
    return fig


def acc_norm_residuals(poses: pd.DataFrame, offset_g, gain) -> plt.Figure:
    """|a| - 1 g of the still windows before and after accelerometer calibration (mg)."""
    a = poses[["ax", "ay", "az"]].to_numpy()
    before = 1000 * (np.linalg.norm(a, axis=1) - 1)
    after = 1000 * (np.linalg.norm((a - np.asarray(offset_g)) / np.asarray(gain), axis=1) - 1)
    fig, ax = plt.subplots(figsize=(7, 3))
    ax.plot(before, ".", ms=3, color=MODEL_COLORS["raw"],
            label=f"raw (rms {np.sqrt(np.mean(before**2)):.2f} mg)")
    ax.plot(after, ".", ms=3, color=MODEL_COLORS["none"],
            label=f"calibrated (rms {np.sqrt(np.mean(after**2)):.2f} mg)")
    ax.axhline(0, color="k", lw=0.5)
    ax.set_xlabel("still window (1 s)")
    ax.set_ylabel("|a| - 1 g (mg)")
    ax.legend(fontsize=8)
    fig.tight_layout()
    return fig


def rotation_angles(rotations: pd.DataFrame) -> plt.Figure:
    """Integrated angle minus nominal for each protocol rotation, raw and calibrated."""
    fig, ax = plt.subplots(figsize=(7, 3))
    x = np.arange(len(rotations))
    ax.bar(x - 0.2, rotations["error_before_deg"], 0.4, color=MODEL_COLORS["raw"],
           label="raw gyro")
    ax.bar(x + 0.2, rotations["error_after_deg"], 0.4, color=MODEL_COLORS["none"],
           label="calibrated")
    ax.set_xticks(x, [f"{r.nominal_deg:+.0f} {r.axis}" for r in rotations.itertuples()])
    ax.axhline(0, color="k", lw=0.5)
    ax.set_ylabel("integrated - nominal (deg)")
    ax.legend(fontsize=8)
    fig.tight_layout()
    return fig


def period_durations(periods: pd.DataFrame) -> plt.Figure:
    """Histogram of still-period durations (log bins)."""
    fig, ax = plt.subplots(figsize=(7, 3))
    d = periods["duration_s"].to_numpy()
    if len(d):
        bins = np.logspace(np.log10(max(d.min(), 0.5)), np.log10(d.max() * 1.01), 30)
        ax.hist(d, bins=bins, color="tab:blue")
        ax.set_xscale("log")
    ax.set_xlabel("still period duration (s)")
    ax.set_ylabel("periods")
    _place_axes(fig, left_in=0.63, bottom_in=0.61)  # x tick labels 10^k: taller than digits
    return fig


def bias_models(t_s: np.ndarray, biases: dict[str, np.ndarray], *, step: int = 2000,
                t0_s: float | None = None, since: str = "the start",
                columns: int = TRACE_COLUMNS) -> plt.Figure:
    """Bias series of several models per axis over the recording (deg/s against hours
    from ``t0_s``, :func:`time_axis`), every ``step``-th sample, each drawn as its min/max
    envelope at ``columns`` pixel columns (:func:`envelope_index`)."""
    fig, axes = plt.subplots(3, 1, figsize=(11, 7), sharex=True)
    z = float(t_s[0]) if t0_s is None else float(t0_s)
    _, xlabel, div = time_axis(t_s, z, since)
    t_step_s = np.asarray(t_s[::step], dtype=np.float64)
    for name, b in biases.items():
        for i, ax in enumerate(axes):
            k = envelope_index(t_step_s, b[::step, i], columns)
            ax.plot((t_step_s[k] - z) / div, b[::step, i][k], lw=0.8, label=name,
                    color=model_color(name))
    for i, ax in enumerate(axes):
        ax.set_ylabel(f"bias {'xyz'[i]} (deg/s)")
    axes[0].legend(fontsize=8, ncols=4)
    axes[-1].set_xlabel(xlabel)
    _place_axes(fig, left_in=0.88, hspace_in=0.2)
    return fig


def error_over_time(series: dict[str, pd.DataFrame], column: str = "heading_err_deg",
                    columns: int = TRACE_COLUMNS, max_rms_deg: float = 30.0, *,
                    t0_s: float | None = None, since: str = "the start") -> plt.Figure:
    """Error against truth over time for several methods (deg against hours from ``t0_s``),
    each drawn as its min/max envelope at ``columns`` pixel columns
    (:func:`envelope_index`: every peak is kept).

    Methods whose RMS error exceeds ``max_rms_deg`` are left out (their error wraps around
    +-180 deg and hides the others); the title says which.
    """
    fig, ax = plt.subplots(figsize=(11, 3.5))
    left_out = [k for k, e in series.items() if rms(e[column]) > max_rms_deg]
    if left_out:
        ax.set_title(f"left out (RMS > {max_rms_deg:g} deg): {', '.join(left_out)}", fontsize=8,
                     y=_TITLE_Y)
    xlabel = "hours"
    for name, e in series.items():
        if name in left_out:
            continue
        t = e.t_s.to_numpy()
        z = float(t[0]) if t0_s is None else float(t0_s)
        _, xlabel, div = time_axis(t, z, since)
        err_deg = e[column].to_numpy()
        k = envelope_index(t, err_deg, columns)
        ax.plot((t[k] - z) / div, err_deg[k], lw=0.7, label=name, color=model_color(name))
    ax.set_xlabel(xlabel)
    ax.set_ylabel(column.replace("_err_deg", " error (deg)"))
    ax.legend(fontsize=8, ncols=4)
    _place_axes(fig, left_in=0.75, right_in=0.17, top_in=_TITLE_IN[8] if left_out else _PAD_IN)
    return fig


def model_colors(models) -> dict:
    """The colour of each model name (:func:`~eits.plots.colors.model_color`: one fixed
    colour per model on every page)."""
    return {m: model_color(m) for m in models}


def _one_y_range(axes) -> None:
    """Give a row of axes the y range of all their data, autoscaled as ``sharey`` would,
    with y tick labels only on the first: the look of shared axes without the cost of
    laying out shared axes."""
    data = [ax.dataLim.frozen() for ax in axes]
    for ax in axes:
        for bbox in data:
            ax.update_datalim(bbox.get_points(), updatex=False)
        ax.autoscale_view()
    for ax in axes[1:]:
        ax.label_outer()


def rmse_vs_time(scores: pd.DataFrame, title: str = "") -> plt.Figure:
    """Summed eq. 6 RMSE per reference period against hours from the start (thesis fig. 13),
    in sample and out of sample. Both panels draw the same list of models in the same
    colours, and ONE legend (the figure's) lists exactly that list."""
    from matplotlib.lines import Line2D

    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2))
    per = scores[scores.period.astype(str) != "all"]
    models = list(dict.fromkeys(per["model"]))
    colors = model_colors(models)
    for ax, scoring in zip(axes, ("in-sample", "out-of-sample"), strict=True):
        sub = per[per.scoring == scoring]
        for name in models:
            g = sub[sub.model == name]
            if len(g):
                ax.plot(g.t_start_s / 3600, g.sum_deg, "o-", ms=3, color=colors[name],
                        label=name)
        ax.set_yscale("log")
        ax.set_title(scoring, y=_TITLE_Y)
        ax.set_xlabel("hours from the start")
    _one_y_range(axes)
    axes[0].set_ylabel("RMSE roll + pitch + yaw (deg)")
    handles = [Line2D([], [], color=colors[m], marker="o", ms=3, label=m) for m in models]
    fig.legend(handles=handles, loc="lower center", ncols=min(len(models), 7), fontsize=8,
               frameon=False)
    if title:
        fig.suptitle(title)
    _place_axes(fig, left_in=0.78, bottom_in=_LEGEND_IN + _XLABEL_IN, wspace_in=0.2,
                top_in=_TITLE_IN[12] + (_SUPTITLE_IN if title else 0))
    return fig


def _unwrapped_deg(angle_deg: np.ndarray) -> np.ndarray:
    """An angle (deg) without its 360-degree jumps along time (NaN kept as gaps)."""
    a = np.asarray(angle_deg, dtype=np.float64)
    out = np.full_like(a, np.nan)
    ok = np.isfinite(a)
    out[ok] = np.unwrap(a[ok], period=360.0)
    return out


def _broken_at_wraps(angle_deg: np.ndarray) -> np.ndarray:
    """An angle (deg) with a gap (NaN) where it wraps between -180 and 180 deg, so a line
    through it draws no vertical stroke there."""
    a = np.asarray(angle_deg, dtype=np.float64).copy()
    a[1:][np.abs(np.diff(a)) > 180.0] = np.nan
    return a


def euler_panels(t_s: np.ndarray, series: dict[str, np.ndarray], *, title: str = "",
                 t0_s: float | None = None, since: str = "the start",
                 reference_start_h=None, reference_min: float = 5.0) -> plt.Figure:
    """Roll, pitch and yaw (deg, rows) over time for several versions of one recording
    (e.g. raw, calibrated, corrected; one line each, in its model's colour
    (:func:`~eits.plots.colors.model_color`)), as thesis figs. 5 and 10-12.

    Left: the whole recording, yaw unwrapped (:func:`_unwrapped_deg`), so its drift is a
    slope and a growing gap between the versions, not the thesis's saw tooth of jumps
    between -180 and 180 deg (the whole turns of the protocol stay as steps of 360 deg);
    roll and pitch, which gravity keeps from drifting, as they are, the line broken where
    they wrap. Right, with ``reference_start_h``
    (the reference periods' starts, hours from the first sample): the last reference
    period zoomed (``reference_min`` minutes and a minute either side), where the sensor
    is back in its starting position and every angle should read 0 deg: what is left
    there is each version's drift (angles brought into -180..180 deg, the window's own
    y range).
    """
    from eits.plots.colors import model_color

    if reference_start_h is not None:
        reference_start_h = np.asarray(reference_start_h, dtype=np.float64)
    zoom = reference_start_h is not None and len(reference_start_h) > 0
    fig, axes = plt.subplots(3, 2 if zoom else 1, figsize=(12, 7.2), squeeze=False,
                             width_ratios=[2.2, 1] if zoom else None)
    t = np.asarray(t_s, dtype=np.float64)
    h, xlabel, div = time_axis(t, t0_s, since)
    if zoom:
        start_s = float(t[0]) + 3600 * float(np.asarray(reference_start_h)[-1])
        z0_s, z1_s = start_s - 90, start_s + 60 * (reference_min + 1)
        inz = (t >= z0_s) & (t <= z1_s)
        zm = (t[inz] - start_s) / 60
    for name, e in series.items():
        c = model_color(name)
        for i in range(3):
            y = _unwrapped_deg(e[:, i]) if i == 2 else _broken_at_wraps(e[:, i])
            k = envelope_index(t, y)
            axes[i, 0].plot(h[k], y[k], lw=0.8, color=c, label=name)
            if zoom and inz.any():
                yz = _unwrapped_deg(e[inz, i])
                yz -= 360 * np.round(np.nanmedian(yz) / 360)  # into -180..180 deg
                axes[i, 1].plot(zm, yz, lw=1.0, color=c)
    for i, ang in enumerate(("roll", "pitch", "yaw")):
        axes[i, 0].set_ylabel(f"{ang} (deg)")
        if i < 2:
            axes[i, 0].tick_params(labelbottom=False)
            if zoom:
                axes[i, 1].tick_params(labelbottom=False)
        if zoom:
            axes[i, 1].axhline(0, color="0.5", lw=0.6, ls=":")
            axes[i, 1].axvspan(0, reference_min, color="0.9", lw=0, zorder=0)
    axes[0, 0].set_title("the whole recording (yaw unwrapped)", fontsize=9, y=_TITLE_Y)
    axes[-1, 0].set_xlabel(xlabel)
    if zoom:
        axes[0, 1].set_title(f"last reference period (hour {reference_start_h[-1]:.0f}), "
                             "should read 0", fontsize=9, y=_TITLE_Y)
        axes[-1, 1].set_xlabel("minutes from its start")
    fig.legend(*axes[0, 0].get_legend_handles_labels(), loc="lower center",
               ncols=min(len(series), 4), fontsize=9, frameon=False)
    if title:
        fig.suptitle(title)
    _place_axes(fig, left_in=0.84, bottom_in=_LEGEND_IN + _XLABEL_IN, wspace_in=0.75,
                hspace_in=0.2, top_in=_TITLE_IN[9] + (_SUPTITLE_IN if title else 0))
    return fig


def rmse_benches(scores: dict[str, pd.DataFrame], scoring: str = "in-sample") -> plt.Figure:
    """Thesis fig. 13 for several bench recordings side by side (one panel per recording,
    ``scores``: bench id -> :func:`eits.compare.bench_scores`), one colour per model across
    the panels and one legend listing exactly the models drawn."""
    from matplotlib.lines import Line2D

    n = max(1, len(scores))
    fig, axes = plt.subplots(1, n, figsize=(5.5 * n, 4.2), squeeze=False)
    models = list(dict.fromkeys(m for s in scores.values() for m in s["model"]))
    colors = model_colors(models)
    drawn = []
    for ax, (bench, sc) in zip(axes[0], scores.items(), strict=False):
        per = sc[(sc.period.astype(str) != "all") & (sc.scoring == scoring)]
        for name in models:
            g = per[per.model == name]
            if len(g):
                ax.plot(g.t_start_s / 3600, g.sum_deg, "o-", ms=3, color=colors[name],
                        label=name)
                drawn.append(name)
        ax.set_yscale("log")
        ax.set_title(f"{bench} ({scoring})", fontsize=9, y=_TITLE_Y)
        ax.set_xlabel("hours from the start")
    _one_y_range(axes[0])
    axes[0, 0].set_ylabel("RMSE roll + pitch + yaw (deg)")
    shown = [m for m in models if m in drawn]
    fig.legend(handles=[Line2D([], [], color=colors[m], marker="o", ms=3, label=m)
                        for m in shown], loc="lower center", ncols=min(len(shown), 7),
               fontsize=8, frameon=False)
    _place_axes(fig, left_in=0.78, bottom_in=_LEGEND_IN + _XLABEL_IN, wspace_in=0.2,
                top_in=_TITLE_IN[9])
    return fig
