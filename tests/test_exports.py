"""Per-patient exports (eits.exports): fixed files, atomic writes, one data dictionary."""

from __future__ import annotations

import json
import re
import warnings
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from eits import exports, fsutil, pipeline, posture

DOCS = Path(__file__).resolve().parent.parent / "docs"


def documented(section: str) -> list[str]:
    """Backticked first-column names of the tables of one '## ' section of exports.md."""
    text = (DOCS / "exports.md").read_text(encoding="utf-8")
    parts = [p for p in re.split(r"^## ", text, flags=re.M) if p.startswith(section)]
    assert len(parts) == 1, f"docs/exports.md: no single section '## {section}'"
    return re.findall(r"^\| `([^`]+)` \|", parts[0], flags=re.M)


def undocumented(columns, names, thresholds=(15, 30, 45, 60, 90)) -> list[str]:
    expanded = set(names) | {n.replace("_T_", f"_{t:g}_") for n in names if "_T_" in n
                             for t in thresholds}
    return [c for c in columns if c not in expanded]


@pytest.fixture(scope="module")
def written(project, tmp_path_factory):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        res = pipeline.process("p01")
        ep = res.posture()
    folder = tmp_path_factory.mktemp("report")
    files = exports.write_exports(res, folder, ep=ep)
    return res, ep, folder, files


def test_writes_exactly_the_fixed_files(written):
    res, ep, folder, files = written
    assert [f.name for f in files] == list(exports.EXPORT_FILES)
    assert sorted(p.name for p in folder.iterdir()) == sorted(  # no temporary file
        [*exports.EXPORT_FILES, fsutil.MANIFEST, ".eits-manifest.lock"])
    assert set(fsutil.owned_files(folder)) == set(exports.EXPORT_FILES)  # each one recorded


def test_every_column_of_every_file_is_documented(written):
    _, _, folder, _ = written
    for name, section in exports.FILES.items():
        path = folder / name
        if name.endswith(".json"):
            cols = list(json.loads(path.read_text()))
        elif name.endswith(".parquet"):
            cols = list(pd.read_parquet(path).columns)
        else:
            cols = list(pd.read_csv(path).columns)
        assert cols or name in ("episodes.csv", "off_head.csv"), name
        missing = undocumented(cols, documented(section))
        assert not missing, f"docs/exports.md '{section}' lacks {missing} of {name}"
    files = documented("Files")
    assert set(exports.EXPORT_FILES) <= set(files)


def test_epoch_csv_and_parquet_hold_the_epochs(written):
    res, ep, folder, _ = written
    csv = exports.read_csv(folder / "epochs.csv")
    pq = pd.read_parquet(folder / "epochs.parquet")
    ref = posture.export_epochs(ep)
    assert len(csv) == len(pq) == len(res.epochs) == len(ref)
    assert list(csv.columns) == list(pq.columns) == list(posture.EXPORT_COLUMNS)
    assert set(csv["included"].unique()) <= {0, 1}  # booleans as 1/0 for SPSS
    assert pq["included"].dtype == bool
    assert (csv["included"].astype(bool).to_numpy() == ep.df["included"].to_numpy()).all()
    assert int(csv["included"].sum()) == int(ep.df["included"].sum())
    # times survive (to the millisecond they are given in), tilt to 1e-6 deg
    dt = (csv["time"] - ref["time"]).abs().dt.total_seconds()
    assert dt.max() < 1e-6
    np.testing.assert_allclose(csv["tilt_from_supine_deg"], ref["tilt_from_supine_deg"],
                               atol=1e-6)
    assert set(csv["status"]) <= {"before surgery", "worn", "off head", "excluded",
                                  "after removal"}
    assert csv["graft_quadrant"].dropna().isin(posture.QUADRANTS).all()


def test_tables_agree_with_the_summary(written):
    res, ep, folder, _ = written
    s = res.summary()
    hr = exports.read_csv(folder / "hourly.csv")
    eps = exports.read_csv(folder / "episodes.csv")
    comp = pd.read_csv(folder / "compliance.csv").set_index("window")
    assert len(eps) == s["episodes"]
    assert eps["duration_min"].sum() == pytest.approx(s["episodes_total_min"], abs=1e-4)
    assert int(hr["upright_flag"].sum()) == s["upright_hours_flagged"]
    assert comp.loc["all", "within_30_deg_pct"] == pytest.approx(s["compliance_all_pct"],
                                                                 abs=1e-4)
    assert comp.loc["all", "worn_h"] == pytest.approx(s["worn_h"], abs=1e-4)
    per = exports.read_csv(folder / "periods.csv")
    assert len(per) == len(res.periods)
    np.testing.assert_allclose(per["duration_s"], res.periods["duration_s"], atol=1e-5)
    assert (per["end"] >= per["start"]).all()


#: The one naming of every export column (docs/exports.md): snake_case, the unit last.
SNAKE_CASE = re.compile(r"[a-z][a-z0-9]*(?:_[a-z0-9]+)*")


def test_every_export_names_its_columns_the_one_way(written):
    res, ep, _, _ = written
    for kind, files in (("export", exports.tables(res, ep)),
                        ("de-identified", exports.deidentified(res, ep, code="S-ABCDEF"))):
        for name, table in files.items():
            cols = list(table) if isinstance(table, dict) else list(table.columns)
            bad = [c for c in cols if not SNAKE_CASE.fullmatch(str(c))]
            assert not bad, f"{kind} {name}: {bad}"


def test_written_times_are_to_the_millisecond(written):
    _, _, folder, _ = written
    stamp = r"\d{4}-\d\d-\d\d[ T]\d\d:\d\d:\d\d\.\d{3}(?:[+-]\d\d:\d\d)?"
    seen = 0
    for name, cols in exports.TIME_COLUMNS.items():
        raw = pd.read_csv(folder / name, dtype=str, keep_default_na=False)
        for c in cols:
            text = raw[c][raw[c] != ""]
            seen += len(text)
            bad = text[~text.str.fullmatch(stamp)]
            assert not len(bad), f"{name} {c}: {bad.iloc[0]!r}"
    assert seen > 0
    t = pd.read_parquet(folder / "epochs.parquet")["time"]
    assert ((t - t.dt.floor("ms")) == pd.Timedelta(0)).all()


def test_graft_quadrant_is_blank_below_its_tilt_and_adds_up_to_the_report(written):
    _, ep, folder, _ = written
    e = exports.read_csv(folder / "epochs.csv")
    low = e["tilt_from_supine_deg"] < ep.params.graft_min_tilt_deg
    assert low.any() and e.loc[low, "graft_quadrant"].isna().all()
    assert e.loc[~low, "graft_quadrant"].notna().any()
    g = posture.graft_time(ep)  # what the index's and page 04's graft tables show
    counted = e[e["included"] == 1]
    for q in posture.QUADRANTS:
        hours = (counted["graft_quadrant"] == q).sum() * ep.epoch_s / 3600
        assert hours == pytest.approx(g.loc[f"{q} unsupported", "hours"], abs=1e-9), q


def test_episodes_carry_their_id_and_direction(written):
    _, ep, folder, _ = written
    eps = exports.read_csv(folder / "episodes.csv")
    assert len(eps) > 1
    assert eps["episode"].tolist() == list(range(1, len(eps) + 1))
    assert eps["start"].is_monotonic_increasing  # numbered in order of start
    assert eps["direction"].isin(posture.DIRECTIONS).all()


def test_quality_json(written):
    res, ep, folder, _ = written
    q = json.loads((folder / "quality.json").read_text())
    assert q["patient"] == "p01" and q["key"] == res.key
    assert q["calibrated"] is True
    assert q["calibration_gyr_method"] == res.calibration.gyr_method
    assert q["drift_model"] == res.qc["drift_model"]
    assert q["warnings_count"] == len(res.warnings) + len(ep.warnings)
    assert q["blocks_skipped"] == res.qc["n_blocks_skipped"]


def test_drift_fallbacks_counts_the_drift_warnings_only():
    w = ["data/raw/a.cwa: temperature_interp: no still period in the first 1 h (first at "
         "70 min); the bias before it is taken from that first period",
         "data/raw/a.cwa: temperature_interp: the still periods span only 0.10 deg C",
         "worn window: removal assumed at surgery end + 24 h"]
    assert exports.drift_fallbacks(w, "temperature_interp") == 2
    assert exports.drift_fallbacks(w, "temperature_interp (fallback: none)") == 2
    assert exports.drift_fallbacks(w, "nmni") == 0
    assert exports.drift_fallbacks([], "") == 0


def test_a_failed_write_leaves_the_previous_files(written, tmp_path, monkeypatch):
    res, ep, folder, _ = written
    exports.write_exports(res, tmp_path, ep=ep)
    before = {p.name: p.read_bytes() for p in tmp_path.iterdir()}

    def boom(*a, **k):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(pd.DataFrame, "to_parquet", boom)
    with pytest.raises(OSError):
        exports.write_exports(res, tmp_path, ep=ep)
    after = {p.name: p.read_bytes() for p in tmp_path.iterdir()}
    assert after == before  # no temp file left, nothing half written
