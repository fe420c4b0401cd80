"""docs/registry.md stays true to eits.config: its example loads, every key is documented,
and nothing in docs/ points outside the repository."""

from __future__ import annotations

import re
from dataclasses import fields
from pathlib import Path

import pandas as pd
import pytest

from eits.config import (
    DERIVED_FIELDS,
    BenchEntry,
    PatientEntry,
    SensorEntry,
    StudyEntry,
    load_registry,
)

DOCS = Path(__file__).resolve().parents[2] / "docs"
pytestmark = pytest.mark.skipif(not (DOCS / "registry.md").exists(), reason="no docs/registry.md")


def registry_doc() -> str:
    return (DOCS / "registry.md").read_text(encoding="utf-8")


def test_registry_example_loads(tmp_path):
    block = re.search(r"```toml\n(.*?)```", registry_doc(), re.S).group(1)
    path = tmp_path / "data" / "patients.toml"
    path.parent.mkdir()
    path.write_text(block, encoding="utf-8")
    reg = load_registry(path, check_files=False)
    p = reg.patient("p01")
    assert reg.study.timezone == "Europe/Amsterdam"
    assert p.removed == pd.Timestamp("2026-03-03T10:45", tz="Europe/Amsterdam")
    assert not p.removed_is_default
    assert p.study["covariates"]["pseudophakic"] is True
    assert reg.sensors[5963777].cube_protocol[0] == ("z", 360.0)
    assert reg.relative(p.periods_file) == "data/reviewed/p01_periods.csv"


@pytest.mark.parametrize("cls", [SensorEntry, PatientEntry, BenchEntry, StudyEntry])
def test_every_key_documented(cls):
    doc = registry_doc()
    keys = {f.name for f in fields(cls)} - {"id", "device_id", "study"}
    derived = set(DERIVED_FIELDS) if cls is PatientEntry else set()
    missing = [k for k in keys - derived if f"| `{k}` |" not in doc]
    assert not missing, f"docs/registry.md lacks a table row for {missing}"
    for k in keys:
        assert f"``{k}``" in cls.__doc__, f"{cls.__name__} docstring does not document {k}"


def test_study_keys_documented():
    doc = registry_doc()
    for k in ("graft_detachment", "rebubbling", "outcome_notes", "age_band", "sex", "eye",
              "covariates"):
        assert f"| `{k}` |" in doc and f"``{k}``" in PatientEntry.__doc__


def test_docs_stay_inside_the_repository():
    for page in DOCS.glob("*.md"):
        text = page.read_text(encoding="utf-8")
        assert "../shared" not in text and "/work/" not in text, page.name
        for target in re.findall(r"\]\(([^)#]+)\)", text):
            if "://" in target:
                continue
            resolved = (page.parent / target).resolve()
            assert resolved.is_relative_to(DOCS.parent), f"{page.name} links outside: {target}"
