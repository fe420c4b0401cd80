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
