"""What every figure shares: :func:`show` puts a figure on a notebook page (drawn once,
:func:`png_cropped`), :func:`envelope_index` reduces a long trace to the samples its pixel
columns show, and fixed margins (no ``tight_layout``, which measures every artist) place
the axes; :func:`time_axis` labels hours since an event."""

from __future__ import annotations

import matplotlib
import matplotlib.pyplot as plt
import numpy as np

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
    alt = {"alt": alt_text(fig)}  # the page's <img alt> (eits.reporting.display)
    if png is None:
        display(fig, metadata={"image/png": alt})
    else:
        display(Image(data=png, format="png", metadata=alt))
    plt.close(fig)


#: Panel titles an alternative text names before it counts the rest (:func:`alt_text`).
ALT_TITLES = 6


def alt_text(fig: plt.Figure) -> str:
    """The text alternative of a figure's image (the ``alt`` of its ``<img>`` on a page):
    its suptitle, else its panels' titles (the first :data:`ALT_TITLES`, then how many
    more), else each panel's y label against its x label; "figure" when it has none.
    Made from the figure itself, so every page's images say what they show without a
    string written per notebook (nbconvert would write "No description has been provided
    for this image")."""

    def clean(text) -> str:
        return " ".join(str(text or "").replace("$", "").split())

    sup = clean(fig.get_suptitle())
    if sup:
        return sup
    titles = []
    for ax in fig.axes:
        t = "; ".join(x for x in (clean(ax.get_title(loc)) for loc in ("left", "center",
                                                                        "right")) if x)
        if t and t not in titles:
            titles.append(t)
    if titles:
        more = len(titles) - ALT_TITLES
        return "; ".join(titles[:ALT_TITLES]) + (f"; and {more} more panels" if more > 0
                                                  else "")
    labels = [" against ".join(x for x in (clean(ax.get_ylabel()), clean(ax.get_xlabel()))
                               if x) for ax in fig.axes]
    return "; ".join(dict.fromkeys(x for x in labels if x)) or "figure"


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


#: The smallest text of a figure, in points at the size it is displayed (issue 27): a
#: figure shown at its own size (100 dpi, one image pixel a CSS pixel) shows its text at
#: dpi / 96 of its size in points.
MIN_FONT_PT = 8.0
#: Width (CSS px) of the column a notebook page shows its figures in at a 1366 px window
#: (nbconvert's lab template; measured on a screenshot): a wider figure is shrunk to it.
NOTEBOOK_COLUMN_PX = 1300


def displayed_font_pt(fig: plt.Figure, display_px: float | None = None) -> float:
    """The smallest text of ``fig`` in points as displayed: each visible text's size times
    the figure's display scale, ``display_px`` CSS px for the image's width (default: the
    notebook pages', its own pixel width up to :data:`NOTEBOOK_COLUMN_PX`). The image is
    the one :func:`show` puts on a page (cropped, :func:`png_cropped`): 1 pt of the figure
    is ``dpi / 72`` image px, shown at ``display_px / width_px`` CSS px a pixel, 0.75 pt a
    CSS px."""
    png = png_cropped(fig)
    if png is None:
        width_px = fig.get_size_inches()[0] * fig.dpi
    else:
        import io

        from PIL import Image

        width_px = Image.open(io.BytesIO(png)).width
    shown_px = min(width_px, NOTEBOOK_COLUMN_PX) if display_px is None else display_px
    scale = fig.dpi / 72 * shown_px / width_px * 0.75
    sizes = [t.get_fontsize() for t in fig.findobj(matplotlib.text.Text)
             if t.get_visible() and t.get_text().strip()]
    return min(sizes, default=float("inf")) * scale
