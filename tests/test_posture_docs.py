"""Every summary key and every exported column is documented (docs/summary.md, docs/exports.md)."""

from __future__ import annotations

import re
import sys
from pathlib import Path

import pytest

from eits import posture

sys.path.insert(0, str(Path(__file__).parent))
from test_posture_wear import day, epochs_of  # noqa: E402

DOCS = Path(__file__).resolve().parent.parent / "docs"


def documented(path: Path, section: str | None = None) -> list[str]:
    """Names in the first column (backticked) of the tables of a file or of one section."""
    text = path.read_text(encoding="utf-8")
    if section is not None:
        parts = re.split(r"^## ", text, flags=re.M)
        hits = [p for p in parts if p.startswith(section)]
        assert hits, f"{path.name}: no section '## {section}'"
        text = hits[0]
    return re.findall(r"^\| `([^`]+)` \|", text, flags=re.M)


@pytest.fixture(scope="module")
def ep():
    df, _ = day()
    return epochs_of(df)


def test_summary_keys_are_exactly_the_documented_ones(ep):
    keys = documented(DOCS / "summary.md", "Keys")
    assert len(keys) == len(set(keys)), "a key is documented twice"
    from eits import regimen

    assert set(keys) == set(posture.summary(ep)) | set(regimen.summary(ep))


def _undocumented(columns, names, thresholds) -> list[str]:
    """Columns not among ``names``; a name with "_T_" stands for each threshold."""
    expanded = set(names) | {n.replace("_T_", f"_{t:g}_".replace(".", "p")) for n in names
                             if "_T_" in n for t in thresholds}
    return [c for c in columns if c not in expanded]


@pytest.mark.parametrize("section, table", [
    ("Epoch table", lambda ep: posture.export_epochs(ep)),
    ("Hourly table", lambda ep: posture.hourly(ep)),
    ("Deviation episodes", lambda ep: posture.episodes(ep)),
    ("Off-head spells", lambda ep: posture.off_head(ep)),
    ("Compliance table", lambda ep: posture.compliance(ep)),
])
def test_every_exported_column_is_documented(ep, section, table):
    names = documented(DOCS / "exports.md", section)
    cols = list(table(ep).columns)
    assert cols, section
    missing = _undocumented(cols, names, ep.params.thresholds_deg)
    assert not missing, f"docs/exports.md '{section}' lacks {missing}"
