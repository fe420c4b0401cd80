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
    expanded = set(names) | {n.replace(" T ", f" {t:g} ") for n in names if " T " in n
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
    # times survive to the microsecond, tilt to 1e-6 deg
    dt = (csv["time"] - ref["time"]).abs().dt.total_seconds()
    assert dt.max() < 1e-6
    np.testing.assert_allclose(csv["tilt from supine (deg)"], ref["tilt from supine (deg)"],
                               atol=1e-6)
    assert set(csv["status"]) <= {"before surgery", "worn", "off head", "excluded",
                                  "after removal"}
    assert csv["graft quadrant"].dropna().isin(posture.QUADRANTS).all()


def test_tables_agree_with_the_summary(written):
    res, ep, folder, _ = written
    s = res.summary()
    hr = exports.read_csv(folder / "hourly.csv")
    eps = exports.read_csv(folder / "episodes.csv")
    comp = pd.read_csv(folder / "compliance.csv").set_index("window")
    assert len(eps) == s["episodes"]
    assert eps["duration_min"].sum() == pytest.approx(s["episodes_total_min"], abs=1e-4)
    assert int(hr["flag upright"].sum()) == s["upright_hours_flagged"]
    assert comp.loc["all", "within 30 deg (%)"] == pytest.approx(s["compliance_all_pct"],
                                                                 abs=1e-4)
    assert comp.loc["all", "hours"] == pytest.approx(s["worn_h"], abs=1e-4)
    per = exports.read_csv(folder / "periods.csv")
    assert len(per) == len(res.periods)
    np.testing.assert_allclose(per["duration_s"], res.periods["duration_s"], atol=1e-5)
    assert (per["end"] >= per["start"]).all()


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
