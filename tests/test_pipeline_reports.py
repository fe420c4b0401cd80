"""The pipeline and the patient report on a short simulated patient in a temporary project."""

from __future__ import annotations

import json
import os
import re
import warnings

import numpy as np
import pytest

from eits.calibration import estimate_from_cube
from eits.config import ConfigError, load_registry
from eits.io import read_cwa
from eits.simulate import (
    PatientParams,
    SensorErrors,
    simulate_bench,
    simulate_cube,
    simulate_patient,
    write_simulation,
)

DEVICE = 4321


@pytest.fixture(scope="module")
def project(tmp_path_factory):
    root = tmp_path_factory.mktemp("project")
    raw = root / "data" / "raw"
    e = SensorErrors.random(np.random.default_rng(5))
    write_simulation(simulate_cube(e, seed=1, device_id=DEVICE), raw / "cube.cwa")
    write_simulation(simulate_bench(e, hours=1, seed=2, device_id=DEVICE), raw / "bench.cwa")
    p = PatientParams(duration_h=1.0, start="2026-03-02 22:40:00", checkup_h=0.4,
                      toilet_visits=0, side_turns_per_h_day=4, side_turns_per_h_night=4)
    write_simulation(simulate_patient(p, e, seed=3, device_id=DEVICE), raw / "p01.cwa")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        estimate_from_cube(read_cwa(raw / "cube.cwa")).calibration.save(root / "data" / "sensors")
    (root / "data" / "patients.toml").write_text(f"""
[sensors."{DEVICE}"]
cube_recording = "data/raw/cube.cwa"

[patients.p01]
recording = "data/raw/p01.cwa"
sensor = {DEVICE}
surgery_end = "2026-03-02T22:40:00"
operated_eye = "left"
truth = "data/raw/p01.truth.npz"

[bench.b01]
recording = "data/raw/bench.cwa"
sensor = {DEVICE}
reference_periods_min = [[0, 5], [60, 65]]
""")
    old = os.environ.get("EITS_REGISTRY")
    os.environ["EITS_REGISTRY"] = str(root / "data" / "patients.toml")
    yield root
    if old is None:
        os.environ.pop("EITS_REGISTRY")
    else:
        os.environ["EITS_REGISTRY"] = old


def offline(html: str) -> bool:
    return ("<script" not in html.lower()
            and not re.search(r"(?:src|href)\s*=\s*[\"']?(?:https?:)?//", html, re.I))


def test_process_and_cache(project):
    from eits.pipeline import PipelineParams, process

    res = process("p01", progress=False)
    assert not res.from_cache and abs(len(res.epochs) - 3600) <= 5
    assert res.alignment["method"] == "gravity + nod"
    assert res.qc["calibrated"] and res.qc["drift_model"] == "temperature_interp"
    again = process("p01", progress=False)
    assert again.from_cache
    np.testing.assert_allclose(again.epochs.up_z, res.epochs.up_z)
    other = process("p01", params=PipelineParams(drift_model="nmni"), progress=False)
    assert not other.from_cache and other.qc["drift_model"] == "nmni"
    assert (project / "data" / "interim" / "p01").is_dir()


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
                 "eits version", "input sha256: p01.cwa", "04_head_posture.html"):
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
    assert "p01" in index and "22:40" not in json.dumps(summary)  # pseudonymised id only


def test_failed_report_leaves_nothing_complete(project, monkeypatch):
    from eits import reporting

    good = reporting.build_patient_report("p01", project / "reports2")
    assert (good / "index.html").exists()

    def boom(name, params, out, **kw):
        raise reporting.ReportError(f"notebook {name}.py failed in cell 3 (ValueError: x)")

    monkeypatch.setattr(reporting, "run_notebook", boom)
    with pytest.raises(reporting.ReportError, match="failed in cell 3"):
        reporting.build_patient_report("p01", project / "reports2")
    assert not (project / "reports2" / "p01").exists()
    assert not list((project / "reports2").glob(".*partial"))
