"""Figures of signals and models: still periods over the gyroscope, the calibration's
residuals, the drift models' bias, errors and RMSE over time, Euler panels and the bench
scores (pages 01-03)."""

from __future__ import annotations

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
from matplotlib.collections import PolyCollection

from eits.evaluation import rms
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
                      t0_s: float | None = None, since: str = "the start") -> plt.Figure:
    """Gyroscope per axis with the still periods shaded (and protocol rotations labelled).

    ``rec`` is a Recording or anything with ``t_s``, ``gyr_dps`` and ``n_samples`` (the
    cached :class:`eits.pipeline.Signals`). Each axis is drawn as its min/max envelope at
    ``columns`` pixel columns (:func:`envelope_index`: every peak is kept). The time axis
    is in hours (minutes for less than 2 h) from ``t0_s`` (device clock, s; default the
    first sample), described by ``since`` (e.g. "the end of surgery"): :func:`time_axis`.
    """
    fig, ax = plt.subplots(figsize=(11, 3.8))
    z = float(rec.t_s[0]) if t0_s is None else float(t0_s)
    _, xlabel, div = time_axis(rec.t_s, z, since)
    t_s = np.asarray(rec.t_s, dtype=np.float64)
    for i, (axis, c) in enumerate(zip("xyz", ("tab:blue", "tab:red", "tab:green"), strict=True)):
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
    if rotations is not None:
        for r in rotations.itertuples():
            x = (0.5 * (r.t_start_s + r.t_end_s) - z) / div
            ax.annotate(f"{r.nominal_deg:+.0f} {r.axis}", (x, ax.get_ylim()[1]), ha="center",
                        va="top", fontsize=8)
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
    ax.plot(before, ".", ms=3, label=f"raw (rms {np.sqrt(np.mean(before**2)):.2f} mg)")
    ax.plot(after, ".", ms=3, label=f"calibrated (rms {np.sqrt(np.mean(after**2)):.2f} mg)")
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
    ax.bar(x - 0.2, rotations["error_before_deg"], 0.4, label="raw gyro")
    ax.bar(x + 0.2, rotations["error_after_deg"], 0.4, label="calibrated")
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
            ax.plot((t_step_s[k] - z) / div, b[::step, i][k], lw=0.8, label=name)
    for i, ax in enumerate(axes):
        ax.set_ylabel(f"bias {'xyz'[i]} (deg/s)")
    axes[0].legend(fontsize=7, ncols=4)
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
        ax.plot((t[k] - z) / div, err_deg[k], lw=0.7, label=name)
    ax.set_xlabel(xlabel)
    ax.set_ylabel(column.replace("_err_deg", " error (deg)"))
    ax.legend(fontsize=7, ncols=4)
    _place_axes(fig, left_in=0.75, right_in=0.17, top_in=_TITLE_IN[8] if left_out else _PAD_IN)
    return fig


def model_colors(models) -> dict:
    """One colour per model name (tab10 in the given order), shared by every panel."""
    cmap = plt.get_cmap("tab10")
    return {m: cmap(i % 10) for i, m in enumerate(models)}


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


def euler_panels(t_s: np.ndarray, series: dict[str, np.ndarray], *, title: str = "",
                 t0_s: float | None = None, since: str = "the start") -> plt.Figure:
    """Roll, pitch and yaw (deg, rows) over time for several versions of one recording
    (columns: e.g. raw, calibrated, corrected), as thesis figs. 5 and 10-12; the angles wrap
    at +-180 deg as the thesis shows them (dots, so a wrap draws no vertical line).

    Every panel draws the same times over the same angle range, so the axes need not be
    shared (laying out shared axes is costly); tick labels only at the left and the
    bottom, as shared axes have them.
    """
    n = len(series)
    fig, axes = plt.subplots(3, n, figsize=(3.2 * n + 1, 6.2), squeeze=False)
    h, xlabel, _ = time_axis(t_s, t0_s, since)
    for j, (name, e) in enumerate(series.items()):
        for i, ang in enumerate(("roll", "pitch", "yaw")):
            ax = axes[i, j]
            ax.plot(h, e[:, i], ".", ms=0.6, color="tab:blue")
            ax.set_ylim(-185, 185)
            ax.set_yticks([-180, -90, 0, 90, 180])
            if j == 0:
                ax.set_ylabel(f"{ang} (deg)")
            if i == 0:
                ax.set_title(name, fontsize=9, y=_TITLE_Y)
            ax.label_outer()
        axes[-1, j].set_xlabel(xlabel, fontsize=8)
    if title:
        fig.suptitle(title)
    _place_axes(fig, left_in=0.84, bottom_in=0.56, wspace_in=0.2, hspace_in=0.25,
                top_in=_TITLE_IN[9] + (_SUPTITLE_IN if title else 0))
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
