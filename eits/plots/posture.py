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
from eits.plots.layout import _XLABEL_IN, _place_axes, envelope_index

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


def _clinical(form: str) -> bool:
    """Whether a form is drawn in the clinical layout: the gravity form is (the time within
    the first ring is ONE central cell, directions only from there outwards: at a few
    degrees of tilt the direction is noise); the thesis form keeps the thesis's 12 inner
    wedges (page 03)."""
    sector_labels(form)  # (checks the form)
    return form == "gravity"


def _coloured_pct(pct: np.ndarray, form: str) -> np.ndarray:
    """The cells a form colours: all of them, or beyond the central cell (clinical form:
    the central cell shows its percentage, not a colour)."""
    return pct[1:] if _clinical(form) else pct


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


#: Fill of the central cell of the clinical form (the time within the first ring): outside
#: the colour scale, which then spreads over the time beyond it.
CENTRE_FACE = "#d9eedd"
#: Text sizes of the sector plots (pt at the figure's size): every text at least
#: :data:`~eits.plots.layout.MIN_FONT_PT`, the central percentage large.
_SECTOR_PT = {"label": 8.0, "cell": 8.0, "title": 9.0, "centre": 15.0, "centre_small": 11.0}
#: The two-line direction labels of the clinical form (they sit beside the disc).
_SIDE_BREAK = {"left ear down": "left ear\ndown", "right ear down": "right ear\ndown"}


def _draw_sectors(ax, pct: np.ndarray, vmax: float, *, form: str, rings_deg,
                  annotate: bool, labels: bool = True, ruler: bool = True,
                  centre_pt: float = _SECTOR_PT["centre"]) -> None:
    """Draw one sector plot's cells on a polar axes, coloured by ``pct / vmax`` (% of time).

    Clinical form (:func:`_clinical`): the first ring is one central cell holding its
    percentage in large type; the wedges start at the first ring. Thesis form: every ring
    in ``sectors`` wedges. With ``annotate`` each coloured cell of 0.5 % or more shows its
    %. With ``labels`` the four directions are named outside the disc; with ``ruler`` the
    ring edges are read on a scale below it (tilt from supine in deg), never over a cell.

    Each cell is a patch of :func:`_cell_paths` in the axes' projected plane (angle 0 to
    the right, counter-clockwise), drawn as it is, without the polar transform of each
    patch on every draw.
    """
    clinical = _clinical(form)
    sectors = pct.shape[1]
    n_rings = len(rings_deg) + 1
    theta = np.arange(sectors) * 2 * np.pi / sectors
    colors = plt.get_cmap("viridis")(np.clip(pct / (vmax or 1.0), 0, 1))
    plane = ax.transProjectionAffine + ax.transAxes
    cells = _cell_paths(sectors, n_rings)
    for r in range(1 if clinical else 0, n_rings):
        for k in range(sectors):
            cell = PathPatch(cells[r][k], facecolor=colors[r, k], edgecolor="white",
                             linewidth=0.6, transform=plane)
            cell.set_in_layout(False)
            ax.add_artist(cell)
            if annotate and pct[r, k] >= 0.5 and r > 0:  # (the thesis's inner wedges are
                # too narrow for a number: their colour says it)
                ax.text(theta[k], r + 0.5, f"{pct[r, k]:.0f}", ha="center", va="center",
                        fontsize=_SECTOR_PT["cell"], in_layout=False,
                        color="w" if pct[r, k] < 0.6 * vmax else "k")
    if clinical:
        centre = PathPatch(Path.circle((0, 0), 1.0), facecolor=CENTRE_FACE,
                           edgecolor="white", linewidth=0.6, transform=plane)
        centre.set_in_layout(False)
        ax.add_artist(centre)
        ax.text(0, 0, f"{pct[0].sum():.0f} %", ha="center", va="center", fontsize=centre_pt,
                fontweight="bold", transform=plane, in_layout=False, gid="centre-pct")
    ax.yaxis.set_in_layout(False)
    ax.xaxis.set_in_layout(labels)
    # tick settings before the ticks: set after, each is applied to every tick made
    ax.grid(False)
    ax.set_yticks([])
    lab = sector_labels(form)
    if labels:
        ax.tick_params(axis="x", pad=2)
        text = [_SIDE_BREAK.get(v, v) if clinical else v for v in lab.values()]
        ax.set_xticks(np.radians(list(lab)), text, fontsize=_SECTOR_PT["label"])
        for angle, t in zip(lab, ax.get_xticklabels(), strict=True):  # outside the disc
            c = np.cos(np.radians(angle))
            t.set_horizontalalignment("left" if c > 0.5 else "right" if c < -0.5 else "center")
    else:
        ax.set_xticks([])
    ax.set_ylim(0, n_rings)
    if ruler:
        _ring_ruler(ax, rings_deg, below_r=1.45 if labels else 0.35)


def _ring_ruler(ax, rings_deg, below_r: float) -> None:
    """The rings' tilt edges on a scale under the disc (``below_r`` ring widths below its
    edge), from the centre (0 deg) to the edge (180 deg): the ring labels, outside every
    cell."""
    plane = ax.transProjectionAffine + ax.transAxes
    n_rings = len(rings_deg) + 1
    y = -(n_rings + below_r)
    ax.plot([0, n_rings], [y, y], color="0.3", lw=0.8, transform=plane, clip_on=False)
    edges = [0.0, *[float(r) for r in rings_deg], 180.0]
    for x, deg in enumerate(edges):
        ax.plot([x, x], [y, y + 0.18], color="0.3", lw=0.8, transform=plane, clip_on=False)
        ax.text(x, y - 0.12, f"{deg:g}", ha="center", va="top", transform=plane,
                clip_on=False, fontsize=_SECTOR_PT["label"])
    ax.text(-0.3, y, "ring edges,\ntilt (deg)", ha="right", va="center", transform=plane,
            clip_on=False, fontsize=_SECTOR_PT["label"], linespacing=1.0)


def sector_caption(form: str = "gravity", rings_deg=(30.0, 60.0, 90.0), *,
                   of: str = "the worn time", relative: bool = False,
                   numbers: bool = True) -> str:
    """The words beside a sector plot: what its centre, rings, wedges, colours and (with
    ``numbers``) the numbers in its cells mean."""
    r = [f"{x:g}" for x in rings_deg]
    rings = ", ".join(f"{a}-{b}" for a, b in zip(r[:-1], r[1:], strict=True)) + f", > {r[-1]}"
    scale = ("colour: relative to the largest cell" if relative else
             f"{'numbers and colour' if numbers else 'colour'}: % of {of} in the cell"
             + (" (numbers from 30 deg outwards)" if numbers else ""))
    if _clinical(form):
        return (f"Centre: within {r[0]} deg of supine (tilt), % of {of}. Rings beyond: "
                f"{rings} deg. Wedges: the direction of tilt, named by the lowest side of "
                f"the head. {'Numbers and colour' if numbers else 'Colour'}: % of {of} in "
                "the cell.")
    return (f"Thesis form (eq. 7): rings by tilt from supine (< {r[0]}, {rings} deg), "
            "12 wedges by the direction of the head z axis on the reference plane, "
            f"labelled by the axis of rotation; {scale}.")


def _caption(fig, x_in: float, top_in: float, width_in: float, text: str) -> float:
    """Draw ``text`` wrapped to ``width_in`` at ``x_in`` from the left, ``top_in`` from the
    top (inches); returns its height in inches."""
    import textwrap

    w_in, h_in = fig.get_size_inches()
    pt = _SECTOR_PT["label"]
    chars = max(12, int(width_in * 72 / (0.55 * pt)))  # DejaVu Sans: ~0.55 em a character
    lines = textwrap.wrap(text, chars)
    fig.text(x_in / w_in, 1 - top_in / h_in, "\n".join(lines), ha="left", va="top",
             fontsize=pt, linespacing=1.25)
    return len(lines) * pt * 1.25 / 72


def _colorbar(fig, x_in: float, y_in: float, width_in: float, vmax: float, label: str):
    """A horizontal colour bar from 0 to ``vmax`` at (x_in, y_in) from the bottom left."""
    w_in, h_in = fig.get_size_inches()
    cax = fig.add_axes((x_in / w_in, y_in / h_in, width_in / w_in, 0.12 / h_in))
    sm = plt.cm.ScalarMappable(cmap=plt.get_cmap("viridis"), norm=plt.Normalize(0, vmax))
    cb = fig.colorbar(sm, cax=cax, orientation="horizontal")
    cb.ax.tick_params(labelsize=_SECTOR_PT["label"])
    cb.set_label(label, fontsize=_SECTOR_PT["label"])
    return cb


#: Layout of one sector panel (inches): the side labels' room, above (a title line and
#: the top label), below (the bottom label and the ring scale), and the caption column.
_SIDE_IN = {True: 0.7, False: 0.08}
_TOP_IN = {True: 0.42, False: 0.08}
_BOTTOM_IN = {(True, True): 0.78, (True, False): 0.30, (False, True): 0.45,
              (False, False): 0.08}
_TITLE_LINE_IN = 0.17
_CAPTION_IN = 1.9


def _panel_size_in(disc_in: float, labels: bool, ruler: bool, title_lines: int
                   ) -> tuple[float, float]:
    return (disc_in + 2 * _SIDE_IN[labels],
            disc_in + _TOP_IN[labels] + _TITLE_LINE_IN * title_lines
            + _BOTTOM_IN[(labels, ruler)])


def sector_plot(direction_deg, tilt_deg, *, form: str = "gravity", sectors: int = 12,
                rings_deg=(30.0, 60.0, 90.0), absolute: bool = False, ax=None,
                title: str = "", vmax_pct: float | None = None,
                colorbar: bool = True, of: str = "the worn time") -> plt.Figure:
    """Polar sector plot (thesis 3.4): rings by tilt from supine, sectors by direction,
    with its caption and colour bar beside it.

    ``form`` "gravity" (the default, anatomical labels: chin up/down, left/right ear down)
    is drawn in the clinical form: the time within the first ring (30 deg) is ONE central
    cell with its percentage, the direction only from there outwards (at a few degrees of
    tilt the direction is noise), the ring edges on a scale below the disc. "thesis" keeps
    the thesis's 12 wedges in every ring, labelled as the thesis does with the
    axis of ROTATION (section 3.4): a pure rotation about y shows at the left or right
    ('Y-axis (+)' at 0 deg, '(-)' at 180 deg), one about x at the bottom or top ('X-axis
    (+)' at 270 deg, '(-)' at 90 deg). Angle 0 is to the right, counter-clockwise.

    Colour: the % of time of each cell on a scale from 0 to ``vmax_pct`` (default: the
    largest coloured cell; give the same value to plots that are compared); without
    ``absolute`` the thesis form's colours are normalised to its largest cell (thesis).
    Numbers (% of ``of``) in each coloured cell of 0.5 % or more with ``absolute``.
    """
    pct = _sector_pct(direction_deg, tilt_deg, sectors, rings_deg)
    coloured = _coloured_pct(pct, form)
    relative = not absolute and not _clinical(form)
    vmax = (vmax_pct if vmax_pct and not relative else float(coloured.max())) or 1.0
    if ax is not None:
        _draw_sectors(ax, pct, vmax, form=form, rings_deg=rings_deg,
                      annotate=absolute or _clinical(form))
        ax.set_title(title, fontsize=_SECTOR_PT["title"], pad=14)
        return ax.figure
    disc_in = 2.4
    lines = title.count("\n") + 1 if title else 0
    pw_in, ph_in = _panel_size_in(disc_in, True, True, lines)
    fig = plt.figure(figsize=(pw_in + _CAPTION_IN + 0.1, ph_in))
    w_in, h_in = fig.get_size_inches()
    ax = fig.add_axes((_SIDE_IN[True] / w_in, _BOTTOM_IN[(True, True)] / h_in,
                       disc_in / w_in, disc_in / h_in), projection="polar")
    _draw_sectors(ax, pct, vmax, form=form, rings_deg=rings_deg,
                  annotate=absolute or _clinical(form))
    if title:
        ax.set_title(title, fontsize=_SECTOR_PT["title"], pad=16)
    x_in = pw_in + 0.05
    cap_h = _caption(fig, x_in, 0.3, _CAPTION_IN - 0.1,
                     sector_caption(form, rings_deg, of=of, relative=relative))
    if colorbar:
        _colorbar(fig, x_in, max(0.45, h_in - 0.3 - cap_h - 0.75), _CAPTION_IN - 0.3, vmax,
                  "relative to the largest cell" if relative else "% of time in the cell")
    fig.eits_vmax_pct = vmax
    return fig


def sector_max_pct(panels, sectors: int = 12, rings_deg=(30.0, 60.0, 90.0)) -> float:
    """The largest coloured cell (:func:`_coloured_pct`: beyond the centre in the clinical
    form), in % of its panel's time, over several sector plots' panels (as
    :func:`sector_grid` takes them): give it as ``vmax_pct`` to figures that are compared."""
    panels = [(*p, "gravity") if len(p) == 3 else tuple(p) for p in panels]
    return max([float(_coloured_pct(_sector_pct(p[1], p[2], sectors, rings_deg), p[3]).max())
                for p in panels] + [1e-9])


def sector_grid(panels, *, sectors: int = 12, rings_deg=(30.0, 60.0, 90.0), ncols: int = 4,
                vmax_pct: float | None = None, annotate: bool = True, labels: bool = True,
                panel_in: float = 2.2, suptitle: str = "", caption: str | None = None,
                of: str = "the window's worn time") -> plt.Figure:
    """Sector plots side by side on ONE colour scale in % of time (the scale runs to the
    largest coloured cell of all panels, or ``vmax_pct``), with the caption and one colour
    bar in a column at the right.

    ``panels`` is a list of ``(title, direction_deg, tilt_deg)`` or ``(title, direction_deg,
    tilt_deg, form)`` (form "gravity", the clinical form, by default: :func:`sector_plot`).
    ``panel_in`` is each disc's diameter (inches); the panels are laid out in inches, with
    no empty band between the rows. The scale's top is kept as ``fig.eits_vmax_pct``.
    """
    panels = [(*p, "gravity") if len(p) == 3 else tuple(p) for p in panels]
    pcts = [_sector_pct(d, t, sectors, rings_deg) for _, d, t, _ in panels]
    vmax = vmax_pct or max([float(_coloured_pct(p, f).max())
                            for p, (*_, f) in zip(pcts, panels, strict=True)] + [1e-9])
    n = len(panels)
    ncols = max(1, min(ncols, n))
    nrows = -(-n // ncols)
    lines = max([p[0].count("\n") + 1 for p in panels if p[0]] + [0])
    pw_in, ph_in = _panel_size_in(panel_in, labels, labels, lines)
    sup_in = 0.35 if suptitle else 0.0
    w_in = ncols * pw_in + _CAPTION_IN + 0.15
    h_in = max(nrows * ph_in + sup_in, 2.4)
    fig = plt.figure(figsize=(w_in, h_in))
    centre_pt = _SECTOR_PT["centre"] if panel_in >= 2.5 else _SECTOR_PT["centre_small"]
    for i, ((title, _, _, form), pct) in enumerate(zip(panels, pcts, strict=True)):
        row, col = divmod(i, ncols)
        x0_in = col * pw_in + _SIDE_IN[labels]
        y0_in = h_in - sup_in - (row + 1) * ph_in + _BOTTOM_IN[(labels, labels)]
        ax = fig.add_subplot(projection="polar")
        ax.set_position((x0_in / w_in, y0_in / h_in, panel_in / w_in, panel_in / h_in))
        _draw_sectors(ax, pct, vmax, form=form, rings_deg=rings_deg, annotate=annotate,
                      labels=labels, ruler=labels, centre_pt=centre_pt)
        ax.set_title(title, fontsize=_SECTOR_PT["title"], pad=16 if labels else 3)
    if suptitle:
        fig.suptitle(suptitle, fontsize=10, x=ncols * pw_in / 2 / w_in,
                     y=1 - 0.08 / h_in, va="top")
    forms = {f for *_, f in panels}
    text = caption if caption is not None else " ".join(
        ("Gravity form: " if len(forms) > 1 and f == "gravity" else "")
        + sector_caption(f, rings_deg, of=of, numbers=annotate)
        for f in sorted(forms, reverse=True))
    x_in = ncols * pw_in + 0.1
    cap_h = _caption(fig, x_in, sup_in + 0.3, _CAPTION_IN - 0.15, text)
    _colorbar(fig, x_in, max(0.45, h_in - sup_in - 0.3 - cap_h - 0.75), _CAPTION_IN - 0.35,
              vmax, "% of time in the cell")
    fig.eits_vmax_pct = vmax
    return fig


def sector_pair(ep_df: pd.DataFrame, title: str = "", absolute: bool = False) -> plt.Figure:
    """The thesis form and the gravity form side by side for the same epochs (one colour
    scale in % of time)."""
    return sector_grid([
        ("thesis form (head z on the reference\nxy plane; labels: axis of rotation)",
         ep_df["thesis_direction_deg"], ep_df["tilt_deg"], "thesis"),
        ("gravity form (tilt relative\nto gravity)", ep_df["direction_deg"],
         ep_df["tilt_deg"], "gravity")], ncols=2, annotate=True, suptitle=title,
        panel_in=2.6)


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
                     vmax_pct: float | None = None, suptitle: str = "") -> plt.Figure:
    """Small multiples of sector plots, one per window (e.g. each hour), on ONE colour scale
    in % of each window's time (a 100 % compliant hour and a 40 % one look different); give
    ``vmax_pct`` (:func:`sector_max_pct`) to share the scale with another figure."""
    col = "direction_deg" if form == "gravity" else "thesis_direction_deg"
    panels = []
    for w in windows:
        d = ep.window(w)
        panels.append((window_title(ep, w, d), d[col], d["tilt_deg"], form))
    where = ("Chin up at the top, chin down at the bottom, right ear down to the left, left "
             "ear down to the right." if form == "gravity" else
             "X-axis (-) at the top, Y-axis (+) to the right (axis of rotation).")
    return sector_grid(panels, sectors=ep.params.sectors, rings_deg=ep.params.rings_deg,
                       ncols=ncols, annotate=False, labels=False, panel_in=2.3,
                       vmax_pct=vmax_pct, suptitle=suptitle, caption=f"{where} "
                       + sector_caption(form, ep.params.rings_deg, of="the hour's worn time",
                                        numbers=False))


def hour_sector_days(ep, form: str = "gravity", *, per_figure: int = 12, ncols: int = 4):
    """The hourly sector plots of the whole wear (:func:`sector_multiples`), day by day
    (:func:`eits.posture.hours_by_day`): each day's hours in figures of ``per_figure``
    (12 fit a printed page), ALL on one colour scale, the largest coloured cell of every
    hour of the wear (:func:`sector_max_pct`), so that day 1 and day 5 compare. With more
    than one day each day's first figure is titled with the day. Yields the figures in
    order (one open at a time)."""
    from eits.posture import hours_by_day

    col = "direction_deg" if form == "gravity" else "thesis_direction_deg"
    by_day = hours_by_day(ep)
    every = [w for hours in by_day.values() for w in hours]
    top = sector_max_pct([(w, ep.window(w)[col], ep.window(w)["tilt_deg"], form)
                          for w in every], ep.params.sectors, ep.params.rings_deg)
    for day, hours in by_day.items():
        for i in range(0, len(hours), per_figure):
            part = hours[i:i + per_figure]
            start = (ep.surgery_end + pd.Timedelta(hours=int(part[0][5:])))
            title = (f"Day {day} of wear: hours {part[0][5:]}-{int(part[-1][5:]) + 1} since "
                     f"the end of surgery, from {start:%d %b %H:%M}"
                     if len(by_day) > 1 else "")
            yield sector_multiples(ep, part, form, ncols, vmax_pct=top, suptitle=title)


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
    ax.xaxis.set_major_locator(MultipleLocator(6 if span > 60 else 4 if span > 30 else 2
                                               if span > 12 else 1 if span > 3 else 0.25))
    ax.set_xlabel("hours since the end of surgery")
    ax.set_ylabel("tilt from supine (deg)")
    t0 = ep.surgery_end
    sec = ax.secondary_xaxis("top")
    sec.xaxis.set_major_locator(ax.xaxis.get_major_locator())
    sec.xaxis.set_major_formatter(FuncFormatter(
        lambda x, _pos: (t0 + pd.Timedelta(hours=float(x))).strftime("%H:%M")))
    # 9.5 pt: the index shows this figure at 80 dpi over the page's width (0.87 of its size)
    sec.set_xlabel("clock time", fontsize=9.5)
    sec.tick_params(labelsize=9.5)
    fig.legend(loc="lower center", ncols=6, fontsize=9.5, frameon=False)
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
    fig.legend(loc="lower center", ncols=5, fontsize=8, frameon=False)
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
