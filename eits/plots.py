"""Figures: each figure function takes data and returns a matplotlib Figure; :func:`show`
puts one on a notebook page (drawn once, :func:`png_cropped`), :func:`envelope_index`
reduces a long trace to the samples its pixel columns show.

Cost: a report's figures are laid out with fixed margins (no ``tight_layout``, which
measures every artist, except for the sector grids, whose labels sit around polar axes),
drawn once and made with the garbage collector paused (:func:`_gc_paused`).

Size: every figure of the reports, one function each, sharing the sector geometry and
time-axis helpers; split by page it would repeat them.
"""

from __future__ import annotations

import functools

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
from matplotlib.collections import PolyCollection
from matplotlib.patches import PathPatch, Wedge
from matplotlib.path import Path

from eits._numeric import runs
from eits.evaluation import rms

#: Pixel columns a time series is reduced to before it is drawn (:func:`envelope_index`):
#: two per pixel of the widest axes of the reports (12 in at 100 dpi), so every pixel
#: column holds a whole min-to-max stroke and a dense trace draws as a solid band.
TRACE_COLUMNS = 2400
#: zlib level of the figures' PNG (:func:`png_cropped`): 3 compresses a report's figures
#: in two thirds of the time of PIL's default 6, to files 3 % larger (the pixels are the
#: same: PNG is lossless).
PNG_COMPRESS_LEVEL = 3




def show(fig: plt.Figure) -> None:
    """Show a figure in a notebook once, as PNG, and close it.

    A figure left open at the end of a cell is drawn twice by the inline backend (pyplot's
    interactive redraw, then the PNG); displayed and closed here, it is drawn once: by
    :func:`png_cropped` (the PNG the inline backend would show, drawn once instead of a
    layout pass and a draw), or, when the figure reaches its own edge, by the inline
    backend itself (``bbox_inches='tight'`` grows the image to what lies outside).

    Parameters
    ----------
    fig : matplotlib.figure.Figure
        A figure of this module (or any pyplot figure); closed afterwards.
    """
    from IPython.display import Image, display

    png = png_cropped(fig)
    display(fig if png is None else Image(data=png, format="png"))
    plt.close(fig)


def png_cropped(fig: plt.Figure, pad_in: float | None = None) -> bytes | None:
    """The figure as PNG, drawn once at its own dpi and cropped to what is drawn plus
    ``pad_in`` (inches; default ``savefig.pad_inches``, 0.1 in) on each side: the image
    ``savefig(bbox_inches='tight')`` makes (the inline backend's), without its second draw.

    ``bbox_inches='tight'`` draws a figure twice: once to measure every artist's extent,
    once to render. Drawn once on the canvas, the image is cropped to its non-background
    pixels instead (the extent of the ink, a pixel or two inside the text boxes the
    layout measures: the same look). Nothing is clipped: a figure drawn up to its edge
    may go on outside it, and then this returns None (show it with ``bbox_inches=
    'tight'``), as it does for a figure without an opaque background or an Agg canvas.

    The pixels are those of ``savefig``; the file is RGB (the background is opaque, so
    every pixel is: an alpha channel would be a quarter of the data to compress, all
    255) at zlib level :data:`PNG_COMPRESS_LEVEL`.

    Parameters
    ----------
    fig : matplotlib.figure.Figure
        Any figure; left open.
    pad_in : float, optional
        White margin around the drawing, in inches.

    Returns
    -------
    bytes or None
        The PNG, or None.
    """
    import io

    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.colors import to_rgba
    from PIL import Image

    face = to_rgba(fig.get_facecolor())
    if not isinstance(fig.canvas, FigureCanvasAgg) or face[3] < 1:
        return None
    fig.canvas.draw()
    rgba = np.asarray(fig.canvas.buffer_rgba())
    h_px, w_px = rgba.shape[:2]
    background = np.round(np.multiply(face, 255)).astype(np.uint8)
    # one 32-bit word per pixel: a pixel is ink when it is not the background colour
    ink = rgba.view(np.uint32).reshape(h_px, w_px) != background.view(np.uint32)[0]
    rows, cols = np.flatnonzero(ink.any(axis=1)), np.flatnonzero(ink.any(axis=0))
    if (not len(rows) or rows[0] == 0 or cols[0] == 0 or rows[-1] == h_px - 1
            or cols[-1] == w_px - 1):  # nothing drawn, or drawn up to the edge
        return None
    pad_px = round((plt.rcParams["savefig.pad_inches"] if pad_in is None else pad_in)
                   * fig.dpi)
    drawn = rgba[rows[0]:rows[-1] + 1, cols[0]:cols[-1] + 1, :3]
    out = np.empty((drawn.shape[0] + 2 * pad_px, drawn.shape[1] + 2 * pad_px, 3), np.uint8)
    out[...] = background[:3]
    out[pad_px:pad_px + drawn.shape[0], pad_px:pad_px + drawn.shape[1]] = drawn
    buf = io.BytesIO()
    Image.fromarray(out).save(buf, format="png", dpi=(fig.dpi, fig.dpi),
                              compress_level=PNG_COMPRESS_LEVEL)
    return buf.getvalue()


def envelope_index(x_s, y, columns: int = TRACE_COLUMNS) -> np.ndarray:
    """Positions of the samples of a trace that draw it at ``columns`` pixel columns: in
    each of ``columns`` equal stretches of ``x_s`` (sorted), the samples of the smallest
    and of the largest ``y`` (the min/max envelope: every peak is kept) and the first NaN
    (so a gap in the trace stays a gap). All positions when there are few samples.

    Parameters
    ----------
    x_s : array (n,)
        Sorted abscissa (e.g. times in s).
    y : array (n,)
        The trace.
    columns : int
        Pixel columns (at least the axes' width in pixels).

    Returns
    -------
    ndarray of int
        Sorted positions into ``x_s`` and ``y``.
    """
    x = np.asarray(x_s, dtype=np.float64)
    v = np.asarray(y, dtype=np.float64)
    n = len(v)
    if n <= 2 * columns:
        return np.arange(n)
    span = x[-1] - x[0]
    col = (np.minimum(((x - x[0]) / span * columns).astype(np.int64), columns - 1)
           if span > 0 else np.zeros(n, np.int64))
    starts = np.flatnonzero(np.r_[True, col[1:] != col[:-1]])
    counts = np.diff(np.r_[starts, n])
    nan = np.isnan(v)
    keep = []
    for reduce in (np.fmin, np.fmax):
        ext = np.repeat(reduce.reduceat(v, starts), counts)
        hit = np.flatnonzero(v == ext)
        keep.append(hit[np.r_[True, col[hit[1:]] != col[hit[:-1]]]] if len(hit) else hit)
    at_nan = np.flatnonzero(nan)
    if len(at_nan):
        keep.append(at_nan[np.r_[True, col[at_nan[1:]] != col[at_nan[:-1]]]])
    return np.unique(np.concatenate(keep))


#: Margin between a figure's edge and its outermost label, in inches: tight_layout's
#: default pad (1.08 font sizes of 10 pt). The margins below are what tight_layout gives
#: the report's figures, kept as numbers: laying a figure out measures every artist (it
#: costs about as much as drawing it). The PNG is cropped to what is drawn
#: (:func:`png_cropped`), so this pad is room for a tick label a character wider, not
#: white space on the page.
_PAD_IN = 0.15
#: Height above the axes of a title of 12 pt (the default), 9 pt, 8 pt, pad included
#: (inches, as tight_layout places them); a suptitle of 12 pt above adds _SUPTITLE_IN.
_TITLE_IN = {12: 0.363, 9: 0.343, 8: 0.323}
_SUPTITLE_IN = 0.32
#: A title's height on axes without tick labels at the top (axes fraction): where
#: matplotlib puts it, given, so that drawing does not measure the axes' tick labels to
#: place it.
_TITLE_Y = 1.0
#: Below the axes: x tick labels and an x label (10 pt), pad included (inches).
_XLABEL_IN = 0.585
#: Below that, a figure legend of one row (8 pt) at the bottom (inches).
_LEGEND_IN = 0.378
#: Right of a vertical colour bar: its tick labels (up to "100") and its label (10 pt),
#: inches.
_CBAR_LABELS_IN = 0.57


def _place_axes(fig: plt.Figure, *, left_in: float, right_in: float = _PAD_IN,
               bottom_in: float = _XLABEL_IN, top_in: float = _PAD_IN,
               wspace_in: float | None = None, hspace_in: float | None = None) -> None:
    """Place a figure's grid of subplots by its margins and the gaps between its axes, in
    inches (``subplots_adjust`` takes fractions of the figure and of the mean axes).

    A fixed layout instead of ``tight_layout``: the margins of each figure of this module
    are known from its labels (the tick labels' width is the one part that depends on the
    data: each figure's margin has room for the widest the report's data give, and
    :data:`_PAD_IN` more).

    Parameters
    ----------
    fig : matplotlib.figure.Figure
        A figure whose axes are one grid (``plt.subplots``).
    left_in, right_in, bottom_in, top_in : float
        Margins (inches) between the figure's edges and the grid's axes.
    wspace_in, hspace_in : float, optional
        Gaps (inches) between the columns and between the rows of axes.
    """
    w_in, h_in = fig.get_size_inches()
    nrows, ncols = fig.axes[0].get_subplotspec().get_gridspec().get_geometry()
    gaps = {}
    if wspace_in is not None:  # wspace: the gap over the mean axes width
        axes_w_in = (w_in - left_in - right_in - (ncols - 1) * wspace_in) / ncols
        gaps["wspace"] = wspace_in / axes_w_in
    if hspace_in is not None:
        axes_h_in = (h_in - bottom_in - top_in - (nrows - 1) * hspace_in) / nrows
        gaps["hspace"] = hspace_in / axes_h_in
    fig.subplots_adjust(left=left_in / w_in, right=1 - right_in / w_in,
                        bottom=bottom_in / h_in, top=1 - top_in / h_in, **gaps)


def time_axis(t_s, t0_s: float | None = None, since: str = "the start"
              ) -> tuple[np.ndarray, str, float]:
    """Times for a figure's x axis: hours (minutes for stretches under 2 h) from ``t0_s``
    (device clock, s; default the first time), never raw seconds.

    Returns the converted times, the axis label ("hours since the end of surgery",
    "minutes from the start", ...) and the divisor used (3600 or 60 s).
    """
    t = np.asarray(t_s, dtype=np.float64)
    t0 = (float(t[0]) if len(t) else 0.0) if t0_s is None else float(t0_s)
    span = float(t[-1] - t[0]) if len(t) else 0.0
    div, unit = (3600.0, "hours") if span >= 7200 else (60.0, "minutes")
    word = "since" if since.startswith("the end") else "from"
    return (t - t0) / div, f"{unit} {word} {since}", div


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


# =========================================================================== posture figures
GRAVITY_LABELS = {0: "left ear down", 90: "chin up", 180: "right ear down", 270: "chin down"}
#: Thesis form (thesis 3.4): "The labels 'X-axis' and 'Y-axis' refer to the rotational axis",
#: so a pure rotation about y lands left or right, one about x at the top or bottom. The head
#: z axis projected on the reference xy plane, at polar angle theta from reference x: a turn
#: from supine by +a about y puts it at (sin a, 0), theta = 0; by +a about x at (0, -sin a),
#: theta = 270; the sign is the sense of the rotation.
THESIS_LABELS = {0: "Y-axis (+)", 90: "X-axis (-)", 180: "Y-axis (-)", 270: "X-axis (+)"}


def sector_labels(form: str = "gravity") -> dict:
    """The labels of a sector plot form, ``{polar angle in deg: text}`` (what
    :func:`sector_plot` draws): anatomical for "gravity", the axis of rotation for "thesis"."""
    if form not in ("gravity", "thesis"):
        raise ValueError(f"sector plot form must be 'gravity' or 'thesis', found {form!r}")
    return dict(GRAVITY_LABELS if form == "gravity" else THESIS_LABELS)


def _sector_pct(direction_deg, tilt_deg, sectors: int, rings_deg) -> np.ndarray:
    """% of the given epochs per (ring, sector) cell (:func:`eits.posture.sector_histogram`)."""
    from eits.posture import sector_histogram

    h = sector_histogram(np.asarray(direction_deg), np.asarray(tilt_deg), sectors, rings_deg)
    return 100 * h / max(h.sum(), 1)


@functools.cache
def _cell_paths(sectors: int, rings: int) -> tuple[tuple[Path, ...], ...]:
    """The cells of a sector plot in the polar axes' projected plane (x = r cos theta,
    y = r sin theta, r in rings from the centre): ``[ring][sector]``, ring ``r`` from
    radius ``r`` to ``r + 1``, sector ``k`` centred on ``k * 360 / sectors`` deg (the
    annular sectors of :class:`~matplotlib.patches.Wedge`, arcs exact). Shared by every
    plot: a patch does not change its path."""
    half_deg = 180.0 / sectors
    return tuple(tuple(Wedge((0, 0), r + 1, c - half_deg, c + half_deg, width=1).get_path()
                       for c in np.arange(sectors) * 2 * half_deg) for r in range(rings))


def _draw_sectors(ax, val: np.ndarray, vmax: float, *, form: str, rings_deg, annotate: bool,
                  labels: bool = True, fontsize: float = 7) -> None:
    """Draw one sector plot's cells on a polar axes, coloured by ``val / vmax``.

    Each cell is a patch of :func:`_cell_paths` in the axes' projected plane (angle 0 to
    the right, counter-clockwise: the polar axes' default), drawn as it is, without the
    polar transform of each patch on every draw; the cells and their percentages lie
    inside the disc and take no part in the layout. The radial limits are set here.
    """
    sectors = val.shape[1]
    width = 2 * np.pi / sectors
    theta = np.arange(sectors) * width
    radii = np.arange(len(rings_deg) + 2)
    colors = plt.get_cmap("viridis")(np.clip(val / vmax, 0, 1))
    plane = ax.transProjectionAffine + ax.transAxes
    cells = _cell_paths(sectors, len(rings_deg) + 1)
    for r in range(len(rings_deg) + 1):
        for k in range(sectors):
            cell = PathPatch(cells[r][k], facecolor=colors[r, k], edgecolor="white",
                             linewidth=0.5, transform=plane)
            cell.set_in_layout(False)
            ax.add_artist(cell)
        if annotate:
            for k in range(sectors):
                if val[r, k] >= 0.5:
                    ax.text(theta[k], radii[r] + 0.5, f"{val[r, k]:.0f}", ha="center",
                            va="center", fontsize=fontsize - 0.5, in_layout=False,
                            color="w" if val[r, k] < 0.6 * vmax else "k")
    # the ring labels lie inside the disc too (and with no labels, there are no ticks):
    # out of the layout, which then does not measure them
    ax.yaxis.set_in_layout(False)
    ax.xaxis.set_in_layout(labels)
    # tick settings before the ticks: set after, each is applied to every tick made
    ax.grid(False)
    lab = sector_labels(form)
    if labels:
        ax.tick_params(axis="x", pad=2)
        ax.set_xticks(np.radians(list(lab)), list(lab.values()), fontsize=fontsize)
        for angle, t in zip(lab, ax.get_xticklabels(), strict=True):  # outside the disc
            c = np.cos(np.radians(angle))
            t.set_horizontalalignment("left" if c > 0.5 else "right" if c < -0.5 else "center")
        ax.set_yticks(radii[1:-1], [f"{r:g} deg" for r in rings_deg], fontsize=fontsize - 1)
        ax.set_rlabel_position(60)
        for t in ax.get_yticklabels():
            t.set_bbox({"facecolor": "white", "alpha": 0.7, "lw": 0, "pad": 0.5})
    else:
        ax.set_xticks([])
        ax.set_yticks([])
    ax.set_ylim(0, radii[-1])


def sector_plot(direction_deg, tilt_deg, *, form: str = "gravity", sectors: int = 12,
                rings_deg=(30.0, 60.0, 90.0), absolute: bool = False, ax=None,
                title: str = "", vmax_pct: float | None = None,
                colorbar: bool = True) -> plt.Figure:
    """Polar sector plot (thesis 3.4): rings by tilt from supine, sectors by direction.

    Counts are normalised to the largest cell (thesis), with a colour scale; with
    ``absolute`` the cells show the % of time (printed in each cell of 0.5 % or more) on a
    scale from 0 to ``vmax_pct`` (default: the largest cell; give the same value to plots
    that are compared). ``form`` picks the labels (:func:`sector_labels`): "gravity"
    (anatomical: chin up/down, left/right ear down) or "thesis", labelled as the thesis
    does with the axis of ROTATION (section 3.4): a pure rotation about y shows at the left
    or right ('Y-axis (+)' at 0 deg, '(-)' at 180 deg), one about x at the bottom or top
    ('X-axis (+)' at 270 deg, '(-)' at 90 deg). Angle 0 is to the right, counter-clockwise.
    Sectors are centred on the axes; the rings are labelled with their tilt in deg.
    """
    pct = _sector_pct(direction_deg, tilt_deg, sectors, rings_deg)
    val = pct if absolute else pct / max(pct.max(), 1e-12)
    if ax is None:
        fig = plt.figure(figsize=(5.6, 6.0))
        ax = fig.add_subplot(projection="polar")
    else:
        fig = ax.figure
    vmax = (vmax_pct if absolute and vmax_pct else val.max()) or 1.0
    _draw_sectors(ax, val, vmax, form=form, rings_deg=rings_deg, annotate=absolute)
    if colorbar:  # below the disc: clear of the side labels
        sm = plt.cm.ScalarMappable(cmap=plt.get_cmap("viridis"), norm=plt.Normalize(0, vmax))
        fig.colorbar(sm, ax=ax, shrink=0.6, pad=0.1, orientation="horizontal", aspect=30,
                     label="% of time" if absolute else "relative to the largest sector")
    ax.set_title(title, fontsize=9, pad=14)
    return fig


def sector_max_pct(panels, sectors: int = 12, rings_deg=(30.0, 60.0, 90.0)) -> float:
    """The largest cell, in % of its panel's time, over several sector plots' panels (as
    :func:`sector_grid` takes them): give it as ``vmax_pct`` to figures that are compared."""
    return max([float(_sector_pct(p[1], p[2], sectors, rings_deg).max()) for p in panels]
               + [1e-9])


def sector_grid(panels, *, sectors: int = 12, rings_deg=(30.0, 60.0, 90.0), ncols: int = 4,
                vmax_pct: float | None = None, annotate: bool = True, labels: bool = True,
                panel_in: float = 3.3, suptitle: str = "") -> plt.Figure:
    """Sector plots side by side on ONE colour scale in % of time (the scale runs to the
    largest cell of all panels, or ``vmax_pct``), with one colour bar.

    ``panels`` is a list of ``(title, direction_deg, tilt_deg)`` or ``(title, direction_deg,
    tilt_deg, form)`` (form "gravity" by default). The scale's top is kept as
    ``fig.eits_vmax_pct``.
    """
    panels = [(*p, "gravity") if len(p) == 3 else tuple(p) for p in panels]
    pcts = [_sector_pct(d, t, sectors, rings_deg) for _, d, t, _ in panels]
    vmax = vmax_pct or max([float(p.max()) for p in pcts] + [1e-9])
    n = len(panels)
    ncols = max(1, min(ncols, n))
    nrows = -(-n // ncols)
    fig = plt.figure(figsize=(panel_in * ncols + 1.0, (panel_in + 0.35) * nrows
                              + (0.4 if suptitle else 0)))
    axes = []
    for i, ((title, _, _, form), pct) in enumerate(zip(panels, pcts, strict=True)):
        ax = fig.add_subplot(nrows, ncols, i + 1, projection="polar")
        _draw_sectors(ax, pct, vmax, form=form, rings_deg=rings_deg, annotate=annotate,
                      labels=labels, fontsize=7 if labels else 6)
        ax.set_title(title, fontsize=8, pad=12 if labels else 4)
        axes.append(ax)
    sup = fig.suptitle(suptitle, fontsize=10) if suptitle else None
    fig.tight_layout(rect=(0, 0, 0.92, 1))
    if labels and ncols > 1:  # room for the side labels, which sit outside each disc
        fig.subplots_adjust(wspace=1.3)
    w_in, h_in = fig.get_size_inches()
    cax_x_in, cax_w_in = 0.935 * w_in, 0.012 * w_in
    need_w_in = cax_x_in + cax_w_in + _CBAR_LABELS_IN + _PAD_IN
    if need_w_in > w_in:  # widen the figure for the colour bar's labels rather than draw
        # past its edge, everything staying where it is in inches (the extra white space
        # is cropped away when shown: :func:`png_cropped`)
        grid_x0_in, grid_x1_in = fig.subplotpars.left * w_in, fig.subplotpars.right * w_in
        fig.set_size_inches(need_w_in, h_in)
        fig.subplots_adjust(left=grid_x0_in / need_w_in, right=grid_x1_in / need_w_in)
        if sup is not None:
            sup.set_x(sup.get_position()[0] * w_in / need_w_in)
        w_in = need_w_in
    cax = fig.add_axes((cax_x_in / w_in, 0.2, cax_w_in / w_in, 0.6))
    sm = plt.cm.ScalarMappable(cmap=plt.get_cmap("viridis"), norm=plt.Normalize(0, vmax))
    fig.colorbar(sm, cax=cax, label="% of the window's time in the cell")
    fig.eits_vmax_pct = vmax
    return fig


def sector_pair(ep_df: pd.DataFrame, title: str = "", absolute: bool = False) -> plt.Figure:
    """The thesis form and the gravity form side by side for the same epochs (one colour
    scale in % of time)."""
    return sector_grid([
        ("thesis form (head z on the reference xy plane;\nlabels: axis of rotation)",
         ep_df["thesis_direction_deg"], ep_df["tilt_deg"], "thesis"),
        ("gravity form (tilt relative to gravity)", ep_df["direction_deg"], ep_df["tilt_deg"],
         "gravity")], ncols=2, annotate=True, suptitle=title, panel_in=4.2)


def window_title(ep, name: str, d: pd.DataFrame | None = None) -> str:
    """A sector plot's title: the window, its clock start for an hour, and its worn hours."""
    d = ep.window(name) if d is None else d
    hours = ep.hours(len(d))
    text = "all worn time" if name == "all" else name
    if name.startswith("hour ") and name[5:].isdigit():
        clock = (ep.surgery_end + pd.Timedelta(hours=int(name[5:]))).strftime("%H:%M")
        text = f"{name} ({clock})"
    amount = f"{hours * 60:.0f} min" if hours < 1.5 else f"{hours:.1f} h"
    return f"{text}: {amount} worn"


def sector_multiples(ep, windows: list[str], form: str = "gravity", ncols: int = 6, *,
                     vmax_pct: float | None = None) -> plt.Figure:
    """Small multiples of sector plots, one per window (e.g. each hour), on ONE colour scale
    in % of each window's time (a 100 % compliant hour and a 40 % one look different); give
    ``vmax_pct`` (:func:`sector_max_pct`) to share the scale with another figure."""
    col = "direction_deg" if form == "gravity" else "thesis_direction_deg"
    panels = []
    for w in windows:
        d = ep.window(w)
        panels.append((window_title(ep, w, d), d[col], d["tilt_deg"], form))
    return sector_grid(panels, sectors=ep.params.sectors, rings_deg=ep.params.rings_deg,
                       ncols=ncols, annotate=False, labels=False, panel_in=2.3,
                       vmax_pct=vmax_pct)


#: Shading of the epochs that are not counted (status of :mod:`eits.epochs`) on the timeline.
STATUS_SHADES = {"before surgery": "#bdbdbd", "off head": "#f4a261", "excluded": "#e9c46a",
                 "after removal": "#8d8d8d"}


def tilt_timeline(ep, thresholds=(15, 30, 45, 60, 90)) -> plt.Figure:
    """Tilt from supine over the recording (1 s epochs, drawn as their min/max envelope per
    pixel column, :func:`envelope_index`) against hours since the end of surgery (bottom
    axis) and clock time (top axis): tilt bands with a legend, the y range
    fitted to the data, stretches that are not counted shaded by status (before surgery, off
    head, excluded, after removal), the night shaded, upright epochs marked."""
    from matplotlib.ticker import FuncFormatter, MultipleLocator

    d = ep.df
    fig, ax = plt.subplots(figsize=(12, 4.2))
    h = d["hours_since_surgery"].to_numpy()
    tilt = d["tilt_deg"].to_numpy()
    ep_h = ep.epoch_s / 3600
    inc = d["included"].to_numpy(bool)
    counted = tilt[inc & np.isfinite(tilt)]
    top = float(min(180.0, max(35.0, np.ceil((counted.max() if len(counted) else 0) / 15 + 0.2)
                               * 15)))
    colors = plt.get_cmap("RdYlGn_r")(np.linspace(0.1, 0.9, len(thresholds) + 1))
    edges = [0.0, *[float(t) for t in thresholds], 180.0]
    for k, (lo, hi) in enumerate(zip(edges[:-1], edges[1:], strict=True)):
        if lo >= top:
            break
        name = f"< {hi:g} deg" if k == 0 else (f"> {lo:g} deg" if hi == 180 else
                                               f"{lo:g}-{hi:g} deg")
        ax.axhspan(lo, min(hi, top), color=colors[k], alpha=0.16, lw=0, label=name)
        if hi < top:
            ax.axhline(hi, color=colors[k + 1], lw=0.6)
    night = d["night"].to_numpy(bool)
    for i, (a, b) in enumerate(zip(*runs(night), strict=True)):
        ax.axvspan(h[a], h[b - 1] + ep_h, ymin=0.95, ymax=1.0, color="#8fa8cc", lw=0,
                   label=f"night ({ep.night[0]}-{ep.night[1]})" if i == 0 else None)
    status = d["status"].astype(str).to_numpy()
    for st, c in STATUS_SHADES.items():
        for i, (a, b) in enumerate(zip(*runs(status == st), strict=True)):
            ax.axvspan(h[a], h[b - 1] + ep_h, ymax=0.95, color=c, alpha=0.55, lw=0,
                       label=f"{st} (not counted)" if i == 0 else None)
    for y_deg, style in ((np.where(inc, tilt, np.nan), {"color": "k",
                                                        "label": "tilt from supine"}),
                         (np.where(inc, np.nan, np.minimum(tilt, top)), {"color": "0.45"})):
        k = envelope_index(h, y_deg)
        ax.plot(h[k], y_deg[k], lw=0.4, **style)
    up = (d["category"].to_numpy() == 4) & inc
    if up.any():
        ax.plot(h[up], np.full(up.sum(), 0.9 * top), "|", color="tab:red", ms=4,
                label="upright")
    ax.set_ylim(0, top)
    ax.set_xlim(h[0], h[-1] + ep_h)
    span = h[-1] - h[0]
    ax.xaxis.set_major_locator(MultipleLocator(2 if span > 12 else 1 if span > 3 else 0.25))
    ax.set_xlabel("hours since the end of surgery")
    ax.set_ylabel("tilt from supine (deg)")
    t0 = ep.surgery_end
    sec = ax.secondary_xaxis("top")
    sec.xaxis.set_major_locator(ax.xaxis.get_major_locator())
    sec.xaxis.set_major_formatter(FuncFormatter(
        lambda x, _pos: (t0 + pd.Timedelta(hours=float(x))).strftime("%H:%M")))
    sec.set_xlabel("clock time", fontsize=8)
    sec.tick_params(labelsize=8)
    fig.legend(loc="lower center", ncols=6, fontsize=7, frameon=False)
    # above: the clock-time axis (tick labels and label); below: the legend's 0.5 in
    _place_axes(fig, left_in=0.72, bottom_in=0.504 + _XLABEL_IN, top_in=0.504)
    return fig


def wear_cues(ep) -> plt.Figure:
    """Why a stretch was taken as off the head: the micro-motion of a living head over the
    sensor's noise floor (``R``, log scale, with the ``absent`` and ``present`` thresholds
    of :class:`eits.wear.WearParams`) and the sensor temperature, against hours since the
    end of surgery, with the off-head spells and the stretches flagged for review shaded."""
    d = ep.df
    wp = ep.params.wear
    h = d["hours_since_surgery"].to_numpy()
    ep_h = ep.epoch_s / 3600
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(12, 4.4), sharex=True)
    r = d["micro_motion"].to_numpy(np.float64)
    status = d["status"].astype(str).to_numpy()
    for ax in (a1, a2):
        for st, c in STATUS_SHADES.items():
            for i, (a, b) in enumerate(zip(*runs(status == st), strict=True)):
                ax.axvspan(h[a], h[b - 1] + ep_h, color=c, alpha=0.5, lw=0,
                           label=(f"{st}" if i == 0 and ax is a1 else None))
        for i, row in enumerate(ep.review.itertuples()):
            x0 = (row.start - ep.surgery_end).total_seconds() / 3600
            x1 = (row.end - ep.surgery_end).total_seconds() / 3600
            ax.axvspan(x0, x1, color="#6a4c93", alpha=0.25, lw=0,
                       label="flagged for review" if i == 0 and ax is a1 else None)
    if np.isfinite(r).any():
        r = np.clip(r, 0.5, 1000.0)  # the thresholds are what matters: 1000 and more is alive
        k = envelope_index(h, r)
        a1.plot(h[k], r[k], color="k", lw=0.5, label="micro-motion R (to 1000)")
        a1.set_yscale("log")
        a1.set_ylim(0.5, 1500.0)
        a1.axhline(wp.micro_absent, color="tab:red", lw=0.8, ls="--",
                   label=f"absent below {wp.micro_absent:g}")
        a1.axhline(wp.micro_present, color="tab:green", lw=0.8, ls="--",
                   label=f"a living head from {wp.micro_present:g}")
    else:
        a1.text(0.5, 0.5, "micro-motion not measured", transform=a1.transAxes, ha="center")
    a1.set_ylabel("micro-motion R")
    if "temp_c" in d:
        t = d["temp_c"].to_numpy(np.float64)
        k = envelope_index(h, t)
        a2.plot(h[k], t[k], color="tab:red", lw=0.6)
    a2.set_ylabel("temperature (degC)")
    a2.set_xlabel("hours since the end of surgery")
    a2.set_xlim(h[0], h[-1] + ep_h)
    fig.legend(loc="lower center", ncols=7, fontsize=7, frameon=False)
    _place_axes(fig, left_in=0.72, bottom_in=0.504 + _XLABEL_IN, hspace_in=0.15)
    return fig



def episode_durations(episodes: pd.DataFrame) -> plt.Figure:
    """Histogram of deviation-episode durations (min)."""
    fig, ax = plt.subplots(figsize=(6, 2.5))
    ax.hist(episodes["duration_min"], bins=20, color="tab:blue")
    ax.set_xlabel("episode duration (min)")
    ax.set_ylabel("episodes")
    _place_axes(fig, left_in=0.54, right_in=0.2)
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
