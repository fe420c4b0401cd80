"""Figures of head posture: sector plots (gravity and thesis forms) and their grids, the
tilt timeline with its status bands, the wear cues and episode durations (page 04 and the
index)."""

from __future__ import annotations

import functools

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
from matplotlib.patches import PathPatch, Wedge
from matplotlib.path import Path

from eits._numeric import runs
from eits.plots.layout import _CBAR_LABELS_IN, _PAD_IN, _XLABEL_IN, _place_axes, envelope_index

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
