"""Shared by the study's tests: the study page's tables read back as its reader sees them
(:func:`check_tables`, a fixture: the page and its CSVs agree)."""

from __future__ import annotations

import re
from html.parser import HTMLParser
from pathlib import Path

import pandas as pd
import pytest

#: A header cell in snake_case (issue 27: `worn_h`, `gaps_total_s`, "calibrated 1").
SNAKE = re.compile(r"[a-z0-9]_[a-z0-9]")


class _Tables(HTMLParser):
    """The study page's tables as its reader sees them: each block (``div.st-parts``) with
    its header, body and foot rows (text, over all its parts) and the CSV it links to."""

    def __init__(self):
        super().__init__()
        self.blocks, self.tables, self.th = [], 0, []
        self._cell = self._row = self._section = None
        self._csv = False

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        cls = (a.get("class") or "").split()
        if tag == "div" and "st-parts" in cls:
            self.blocks.append({"header": None, "rows": {"tbody": [], "tfoot": []},
                                "csv": None, "parts": 0})
        elif tag == "table":
            self.tables += 1
            if self.blocks and self.blocks[-1]["csv"] is None:
                self.blocks[-1]["parts"] += 1
        elif tag in ("thead", "tbody", "tfoot"):
            self._section = tag
        elif tag == "tr":
            self._row = []
        elif tag in ("td", "th"):
            self._cell = []
        elif tag == "p" and "st-csv" in cls:
            self._csv = True
        elif tag == "a" and self._csv:
            self.blocks[-1]["csv"] = a["href"]

    def handle_endtag(self, tag):
        if tag in ("td", "th") and self._cell is not None:
            self._row.append("".join(self._cell))
            if tag == "th":
                self.th.append(self._row[-1])
            self._cell = None
        elif tag == "tr" and self._row is not None and self.blocks:
            b = self.blocks[-1]
            if self._section == "thead":
                assert b["header"] in (None, self._row), "the parts share one header"
                b["header"] = self._row
            else:
                b["rows"][self._section].append(self._row)
            self._row = None
        elif tag == "p":
            self._csv = False

    def handle_data(self, data):
        if self._cell is not None:
            self._cell.append(data)


def page_tables_of(html: str) -> _Tables:
    """The tables of a study page (:class:`_Tables`)."""
    p = _Tables()
    p.feed(html)
    return p


def _check_tables(html: str, folder: Path) -> list[str]:
    """Every table of the page has its CSV link, the CSV is in ``folder`` and holds the
    page's headers and cells (a text cell a spreadsheet would take for a formula has the
    exports' leading ``'``); no header is snake_case. Returns the CSV names."""
    p = page_tables_of(html)
    assert p.tables and p.tables == sum(b["parts"] for b in p.blocks), "a table without CSV"
    assert not [h for h in p.th if SNAKE.search(h)], "snake_case header"
    for b in p.blocks:
        assert b["csv"], b["header"]
        csv = pd.read_csv(folder / b["csv"], dtype=str, keep_default_na=False)
        assert list(csv.columns) == b["header"], b["csv"]
        shown = b["rows"]["tbody"] + b["rows"]["tfoot"]
        written = [[v[1:] if v.startswith("'") else v for v in r] for r in csv.values.tolist()]
        assert written == shown, b["csv"]
    return [b["csv"] for b in p.blocks]



@pytest.fixture
def check_tables():
    """:func:`_check_tables`: every table of a study page has its CSV, which holds the
    page's headers and cells; no header is snake_case."""
    return _check_tables
