"""The pipeline and the patient report on a short simulated patient in a temporary project."""

from __future__ import annotations

import json
import re

import numpy as np
import pytest
from conftest import DEVICE

from eits.config import ConfigError, load_registry


def offline(html: str) -> bool:
    return ("<script" not in html.lower()
            and not re.search(r"(?:src|href)\s*=\s*[\"']?(?:https?:)?//", html, re.I))


def test_process_and_cache(project):
    from eits.pipeline import PipelineParams, process

    fresh = PipelineParams(array_rate_hz=5.0)  # a key no other test has cached
    res = process("p01", params=fresh, progress=False)
    assert not res.from_cache and abs(len(res.epochs) - 3600) <= 5
    assert res.alignment["method"] == "gravity + nod"
    assert res.qc["calibrated"] and res.qc["drift_model"] == "temperature_interp"
    again = process("p01", params=fresh, progress=False)
    assert again.from_cache and again.key == res.key
    np.testing.assert_allclose(again.epochs.up_z, res.epochs.up_z)
    other = process("p01", params=PipelineParams(drift_model="nmni", array_rate_hz=5.0),
                    progress=False)
    assert not other.from_cache and other.qc["drift_model"] == "nmni"
    assert (project / "data" / "interim" / "p01").is_dir()


def test_one_hash_for_is_cached_and_process(project):
    """A caller's hash of the recording replaces the pipeline's (same key); without the
    cache the recording is hashed while it is read, to the same key."""
    from eits import fsutil
    from eits.pipeline import PipelineParams, is_cached, process

    fresh = PipelineParams(array_rate_hz=4.0)
    sha = fsutil.file_sha256(load_registry().patient("p01").recording)
    assert not is_cached("p01", params=fresh, recording_sha256=sha)
    res = process("p01", params=fresh, progress=False, recording_sha256=sha)
    assert is_cached("p01", params=fresh, recording_sha256=sha) and is_cached("p01",
                                                                              params=fresh)
    assert process("p01", params=fresh, cache=False, progress=False).key == res.key
    assert process("p01", params=fresh, progress=False, recording_sha256=sha).from_cache


def test_uncalibrated_sensor_is_an_error_or_a_warning(project, tmp_path):
    from eits.calibration import CalibrationError
    from eits.pipeline import PipelineParams, process

    with pytest.raises(CalibrationError, match=f"make calibration SENSOR={DEVICE}"):
        process("p01", sensors_dir=tmp_path, cache=False, progress=False)
    res = process("p01", sensors_dir=tmp_path, cache=False, progress=False,
                  params=PipelineParams(allow_uncalibrated=True))
    assert not res.qc["calibrated"] and any("UNCALIBRATED" in w for w in res.warnings)


def test_registry_error_names_key(project):
    with pytest.raises(ConfigError, match=r"no patient 'p99'; registered: \['p01'\]"):
        load_registry().patient("p99")


def test_patient_report(project):
    from eits.reporting import build_patient_report

    out = build_patient_report("p01", project / "reports")
    index = (out / "index.html").read_text()
    assert offline(index)
    for text in ("within 30 deg of supine", "first 3 h", "deviation episodes", "skipped blocks",
                 "eits version", "input sha256: data/raw/p01.cwa", "04_head_posture.html"):
        assert text in index
    summary = json.loads((out / "summary.json").read_text())
    assert f"{summary['compliance_all_pct']:.1f} %" in index
    for nb, texts in {"02_stationary_periods": ("Still periods", "still periods"),
                      "03_drift_correction": ("Gyroscope drift correction", "temperature_interp",
                                              "out-of-sample"),
                      "04_head_posture": ("Head posture after DMEK", "Sector plots",
                                          "Graft support")}.items():
        html = (out / f"{nb}.html").read_text()
        assert offline(html), nb
        assert "data:image/png;base64" in html and "Traceback" not in html, nb
        for t in texts:
            assert t in html, (nb, t)
    assert "p01" in index  # the pseudonymised id


def test_failed_report_leaves_nothing_complete(project, monkeypatch):
    from eits import reporting

    good = reporting.build_patient_report("p01", project / "reports2")
    assert (good / "index.html").exists()

    def boom(name, params, out, **kw):
        raise reporting.ReportError(f"notebook {name}.py failed in cell 3 (ValueError: x)")

    before = {f.name: f.read_bytes() for f in good.iterdir()}
    monkeypatch.setattr(reporting.build, "run_notebook", boom)  # where the report calls it
    # nothing changed: the published report is current and kept without running a page
    times = {}
    assert reporting.build_patient_report("p01", project / "reports2", timings=times) == good
    assert "report is current" in times
    with pytest.raises(reporting.ReportError, match="failed in cell 3"):
        reporting.build_patient_report("p01", project / "reports2", force=True)
    # the previous complete report is untouched; no temporary folder is left
    assert {f.name: f.read_bytes() for f in good.iterdir()} == before
    assert not list((project / "reports2").glob(".p01.partial-*"))
    assert not list((project / "reports2").glob(".p01.old-*"))


def test_non_default_parameters_reach_every_page(project):

    from eits import compare
    from eits.params import PipelineParams
    from eits.pipeline import process
    from eits.reporting import build_patient_report
    from eits.simulate import Truth

    p = PipelineParams.from_dict({"drift.temp_smooth_s": 30.0, "stationary.outlier_dps": 0.02})
    out = build_patient_report("p01", project / "reports-params", params=p)
    key = json.loads((out / "summary.json").read_text())["key"]
    res = process("p01", params=p, progress=False)
    default = process("p01", progress=False)
    assert res.from_cache and res.key == key != default.key
    for page in ("index.html", "02_stationary_periods.html", "03_drift_correction.html",
                 "04_head_posture.html"):
        assert key in (out / page).read_text(), page  # every page read this one result
    assert re.search(r"drift\.temp_smooth_s</th><td>30<", (out / "index.html").read_text())
    # the comparison of page 03 ran the chain with these parameters, not the defaults
    truth = Truth.load(res.patient.truth)
    mine = compare.comparison(res, truth=truth)["table"].set_index("method")
    full = process("p01", params=p, keep_arrays=True, progress=False)
    from eits import chain

    o = chain.orient(full.recording.meta, full.periods, p)
    np.testing.assert_allclose(o.q, full.q_head.read(0, len(full.q_head)), atol=1e-6)
    # (the page's model = the run's; its orientation on disk: the run is chunked)
    theirs = compare.comparison(process("p01", keep_arrays=True, progress=False),
                                truth=truth)["table"].set_index("method")
    cols = ["heading_rms_deg", "tilt_rms_deg"]
    assert not np.allclose(mine.loc["temperature_interp", cols].astype(float),
                           theirs.loc["temperature_interp", cols].astype(float))


def test_no_usable_still_period_still_makes_every_page_and_export(project):
    """No still period at all: the fallback model is named on the first screen, and every
    page and export is made (nothing raises on the empty tables)."""
    from eits.params import PipelineParams
    from eits.reporting import build_patient_report

    p = PipelineParams.from_dict({"stationary.min_period_s": 1e9})
    out = build_patient_report("p01", project / "reports-noperiods", params=p)
    index = (out / "index.html").read_text()
    first = index[:index.index("Where the head pointed")]
    assert "fallback: none" in index and "no still period" in first
    for page in ("02_stationary_periods.html", "03_drift_correction.html",
                 "04_head_posture.html"):
        html = (out / page).read_text()
        assert "Traceback" not in html and "no still period" in html, page
    periods = (out / "periods.csv").read_text().splitlines()
    assert len(periods) == 1 and "t_start_s" in periods[0]  # the header, no row
    for name in ("epochs.csv", "hourly.csv", "episodes.csv", "off_head.csv", "compliance.csv",
                 "quality.json", "summary.json"):
        assert (out / name).stat().st_size > 0, name
    assert json.loads((out / "quality.json").read_text())["drift_model"].endswith(
        "(fallback: none)")


def _killed():
    import os
    import signal

    os.kill(os.getpid(), signal.SIGKILL)


def test_a_killed_worker_of_the_report_is_one_clear_error():
    """A stage of the report runs in a worker process of its own; one killed there (the
    system out of memory) is a ReportError that says so, not a pool's traceback."""
    from eits.reporting import ReportError
    from eits.reporting.build import _in_worker

    with pytest.raises(ReportError, match="killed"):
        _in_worker(_killed)


def test_the_report_processes_and_compares_in_a_worker_process(project, monkeypatch, tmp_path):
    """One heavy process at a time (issue 24): the processing at full rate and the model
    comparison run in a worker process that ends with them; the report's own process only
    reads the stored result (it held 630-750 MB of a 24 h result's leftovers before)."""
    import os

    from eits import compare, pipeline
    from eits.params import PipelineParams
    from eits.reporting import build_patient_report

    log = tmp_path / "pids.txt"
    real_process, real_comparison = pipeline.process, compare.comparison

    def note(what):
        with open(log, "a") as f:
            f.write(f"{what} {os.getpid()}\n")

    def process(*args, **kw):
        note(f"process-{bool(kw.get('keep_arrays'))}")
        return real_process(*args, **kw)

    def comparison(*args, **kw):
        note("comparison")
        return real_comparison(*args, **kw)

    monkeypatch.setattr(pipeline, "process", process)
    monkeypatch.setattr(compare, "comparison", comparison)
    build_patient_report("p01", project / "reports-worker",
                         params=PipelineParams(array_rate_hz=4.0))  # (not cached)
    seen = [line.split() for line in log.read_text().splitlines()]
    me = str(os.getpid())
    full = {pid for what, pid in seen if what in ("process-True", "comparison")}
    assert len(full) == 1 and me not in full  # one worker, not this process
    assert ["process-False", me] in seen  # the stored result, read here


def test_a_page_after_a_code_change_is_told_so(project, monkeypatch):
    """A page that finds no stored comparison because the package's code changed after
    its result was computed (a source file edited while a report ran) says so in one
    line, not that the comparison failed; the result itself is still read."""
    from eits import compare, pipeline
    from eits.compare import patient as compare_patient
    from eits.pipeline import PipelineParams, process

    res = process("p01", params=PipelineParams(array_rate_hz=3.0), progress=False)
    assert res.code == pipeline.code_hash()
    stored = pipeline.load("p01", res.key)
    assert stored.code == res.code
    with pytest.raises(RuntimeError, match="was not computed"):  # same code: not computed
        compare.comparison(stored, compute=False)
    monkeypatch.setattr(compare_patient, "code_hash", lambda root=None: "0123456789abcdef")
    with pytest.raises(RuntimeError, match=rf"result {res.key} was computed by other code "
                       r".*now 0123456789abcdef.*run the report again"):
        compare.comparison(stored, compute=False)
