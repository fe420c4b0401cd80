"""Notebooks run under papermill on small simulated inputs; their HTML is offline."""

from __future__ import annotations

import re

import pytest

from eits.reporting import ReportError, make_offline, run_notebook
from eits.simulate import simulate_cube, write_simulation


def assert_offline(html: str) -> None:
    assert "<script" not in html.lower()
    assert not re.search(r"(?:src|href)\s*=\s*[\"']?(?:https?:)?//", html, re.I)
    assert "data:image/png;base64" in html


def test_calibration_notebook(tmp_path):
    cube, _ = write_simulation(simulate_cube(seed=3, device_id=4242), tmp_path / "cube.cwa")
    out = tmp_path / "cal.html"
    run_notebook("01_sensor_calibration", {"sensor": str(cube), "save": False}, out)
    html = out.read_text()
    assert_offline(html)
    for text in ("Sensor calibration", "Calibration values", "gyroscope gain", "4242",
                 "eits version", "input sha256"):
        assert text in html
    assert "Traceback" not in html
    from eits.reporting import print_css

    # ours, not only nbconvert's own "@media print" (which keeps no heading with its figure)
    assert print_css() in html
    from conftest import assert_titled_in_a_language_with_alt_text

    assert_titled_in_a_language_with_alt_text(html, "sensor cube", "sensor calibration")


def test_failing_notebook_names_the_cell_and_writes_nothing(tmp_path):
    out = tmp_path / "bad.html"
    with pytest.raises(ReportError, match=r"01_sensor_calibration.py failed in cell \d+ "
                                          r"\(CalibrationError: cube recording .*missing.cwa"):
        run_notebook("01_sensor_calibration", {"sensor": str(tmp_path / "missing.cwa"),
                                               "save": False}, out)
    assert not out.exists() and not list(tmp_path.glob("*.partial"))


def test_make_offline_strips_network_resources():
    html = ('<script src="https://cdn.x/require.js"></script><script>import("https://a")'
            '</script><link rel="stylesheet" href="https://fonts.x/css"><p>ok</p>')
    out = make_offline(html)
    assert out.count("<p>ok</p>") == 1
    assert "<script" not in out and "<link" not in out and "https://" not in out
    assert 'http-equiv="Content-Security-Policy"' in out and "script-src 'none'" in out


def test_every_page_runs_top_to_bottom_with_its_defaults(tmp_path, monkeypatch):
    """A page opened by hand in Jupyter (its defaults: patient "demo", no key, the default
    registry) processes the demo itself and runs to the end (issue 23). The demo here is
    short (1 h worn, a 2 h bench) in a study folder of the repository's layout."""
    import warnings

    from eits.calibration import run_calibration
    from eits.config import load_registry
    from eits.simulate import make_demo

    raw = tmp_path / "data" / "raw"
    make_demo(raw, hours=1.0, bench_hours=2, bench2_hours=0)
    reg = tmp_path / "data" / "patients.toml"
    reg.write_text('''[sensors."5963777"]
cube_recording = "data/raw/demo_cube.cwa"

[patients.demo]
recording = "data/raw/demo.cwa"
sensor = 5963777
surgery_end = "2026-03-02T11:30:00"
sensor_removed = "2026-03-02T12:30:00"
operated_eye = "right"
truth = "data/raw/demo.truth.npz"

[bench.demo-bench]
recording = "data/raw/demo_bench.cwa"
sensor = 5963777
reference_periods_min = [[0, 5], [60, 65]]
''')
    monkeypatch.setenv("EITS_REGISTRY", str(reg))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        run_calibration(5963777, save=True, registry=load_registry(reg))
    for name in ("02_stationary_periods", "03_drift_correction", "04_head_posture"):
        out = tmp_path / f"{name}.html"
        run_notebook(name, {}, out)  # nothing set: the notebook's own defaults
        html = out.read_text()
        assert "Traceback" not in html and "demo" in html, name
        assert_offline(html)
