"""How a page's kernel shows a table and a figure: the one place every page's outputs
are rendered (:func:`install`, run at kernel start by
:func:`eits.reporting.runner.run_notebook`).

- A DataFrame (or its Styler, ``df.style``) is shown with ONE header row: pandas puts a
  named index in a second header row of its own, which reads as a broken header; the
  index's name goes to the top-left cell instead (:func:`frame_html`).
- A figure's image carries its alternative text (:func:`eits.plots.layout.alt_text`: its
  title) in the output's metadata, ``{"image/png": {"alt": ...}}``, which the page
  template writes into the ``<img>`` (``templates/page.html.j2``). :func:`eits.plots.show`
  gives the same metadata to the figures it shows itself.
"""

from __future__ import annotations

import pandas as pd


def one_header(df: pd.DataFrame) -> pd.DataFrame:
    """``df`` with a single-level named index's name moved to the columns' name, so that
    pandas writes it in the header row's first cell (no second header row); other frames
    as they are. A columns' own name (a pivot's ``scoring``) gives way: the header cells
    name the columns themselves, the corner names the rows."""
    if df.index.nlevels == 1 and df.index.name is not None and df.columns.nlevels == 1:
        return df.rename_axis(index=None, columns=df.index.name)
    return df


def frame_html(table) -> str | None:
    """A DataFrame's or a Styler's (``df.style``) HTML on a page, pandas' own (with
    pandas' display options, the Styler's formats), with one header row
    (:func:`one_header`)."""
    if isinstance(table, pd.DataFrame):
        return one_header(table)._repr_html_()
    data = one_header(table.data)
    if data is not table.data:  # the same cells, names moved: the formats still apply
        import copy

        table = copy.copy(table)
        table.data, table.index, table.columns = data, data.index, data.columns
    return table._repr_html_()


def figure_metadata(fig) -> tuple[dict, dict]:
    """The metadata every displayed figure's PNG gets: its alternative text."""
    from eits.plots.layout import alt_text

    return {}, {"image/png": {"alt": alt_text(fig)}}


def install(shell=None) -> None:
    """Register :func:`frame_html` and :func:`figure_metadata` with the running IPython
    (the kernel of a page). A figure the inline backend shows at the end of a cell goes
    through IPython's display formatters too, so this covers it; the PNG itself stays the
    inline backend's."""
    from IPython import get_ipython

    shell = shell or get_ipython()
    if shell is None:
        return
    fmt = shell.display_formatter
    html = fmt.formatters["text/html"]
    html.for_type(pd.DataFrame, frame_html)
    html.for_type_by_name("pandas.io.formats.style", "Styler", frame_html)
    fmt.mimebundle_formatter.for_type_by_name("matplotlib.figure", "Figure", figure_metadata)


#: The kernel's startup line (IPython's ``exec_lines``) that installs this module.
STARTUP = "import eits.reporting.display as _d; _d.install(); del _d"
