"""Registry validation: one clear error naming the key and the fix."""

from __future__ import annotations

from pathlib import Path

import pytest

from eits.config import DEFAULT_REGISTRY, ConfigError, load_registry

GOOD = """
[sensors."12"]
cube_recording = "data/raw/cube.cwa"

[patients.p01]
recording = "data/raw/p01.cwa"
sensor = 12
surgery_end = "2026-01-05T10:15:00"
operated_eye = "left"
"""


def write(tmp_path: Path, text: str) -> Path:
    (tmp_path / "data" / "raw").mkdir(parents=True, exist_ok=True)
    (tmp_path / "data" / "raw" / "p01.cwa").write_bytes(b"")
    path = tmp_path / "data" / "patients.toml"
    path.write_text(text)
    return path


def test_committed_demo_registry_is_valid():
    reg = load_registry(DEFAULT_REGISTRY, check_files=False)
    assert "demo" in reg.patients and reg.patients["demo"].sensor in reg.sensors
    assert len(reg.bench["demo-bench"].reference_periods_min) == 8


def test_good_registry(tmp_path):
    reg = load_registry(write(tmp_path, GOOD))
    p = reg.patient("p01")
    assert p.operated_eye == "left" and p.night is None  # not given: the run's own
    from eits.params import PipelineParams

    assert PipelineParams().for_patient(p).posture.night == ("23:00", "07:00")
    assert p.recording == tmp_path / "data" / "raw" / "p01.cwa"


@pytest.mark.parametrize(
    "edit, message",
    [
        (("operated_eye", 'operated_ey = "left"'), r"\[patients.p01\]: unknown key\(s\) \['operated_ey'\]"),
        (('surgery_end = "2026-01-05T10:15:00"', 'surgery_end = "yesterday"'), r"surgery_end: not a date-time"),
        (('recording = "data/raw/p01.cwa"', 'recording = "data/raw/p02.cwa"'), r"p02.cwa does not exist"),
        (("sensor = 12", "sensor = 13"), r"p01 uses sensor 13, which has no"),
        (('operated_eye = "left"', 'operated_eye = "both"'), r"operated_eye: expected"),
    ],
)
def test_registry_errors_name_key_and_fix(tmp_path, edit, message):
    old, new = edit
    text = GOOD.replace(f"{old} = \"left\"" if old == "operated_eye" else old, new)
    with pytest.raises(ConfigError, match=message):
        load_registry(write(tmp_path, text))


def test_unknown_patient_lists_registered(tmp_path):
    reg = load_registry(write(tmp_path, GOOD))
    with pytest.raises(ConfigError, match=r"no patient 'p99'; registered: \['p01'\]"):
        reg.patient("p99")
