"""The study's protocol ([study.protocol], eits.config.protocol): a recording's header
against the settings the study set its sensors to (issue 25)."""

from __future__ import annotations

import warnings

import pytest
from conftest import simulated_folder

from eits.config import ConfigError, load_registry
from eits.config.protocol import check_protocol, protocol_mismatches
from eits.io import DeviceInfo

AX6 = DeviceInfo(device_id=1, session_id=0, hardware_type=0x64, hardware="AX6", firmware=55,
                 fs_nominal_hz=100.0, acc_range_g=8.0, gyr_range_dps=2000.0)


def test_a_header_that_agrees_says_nothing_and_each_difference_is_named():
    p = {"device": "ax6", "fs_hz": 100, "acc_range_g": 8, "gyroscope": True,
         "gyr_range_dps": 2000}
    assert protocol_mismatches(p, AX6, True) == []
    assert protocol_mismatches({}, AX6, True) == []
    wrong = DeviceInfo(device_id=1, session_id=0, hardware_type=0, hardware="AX3",
                       firmware=45, fs_nominal_hz=25.0, acc_range_g=2.0, gyr_range_dps=None)
    got = protocol_mismatches(p, wrong, False)
    assert got == ["device AX3, protocol ax6", "sample rate 25 Hz, protocol 100 Hz",
                   "accelerometer range +-2 g, protocol +-8 g", "gyroscope off, protocol on"]


@pytest.mark.parametrize("table, match", [
    ({"fs": 100}, "unknown key"), ({"fs_hz": -1}, "fs_hz: expected"),
    ({"gyroscope": "yes"}, "gyroscope: expected"), ({"acc_range_g": float("nan")}, "expected"),
    ([1, 2], "expected a table"),
])
def test_a_bad_protocol_is_one_line(table, match):
    with pytest.raises(ConfigError, match=match):
        check_protocol("[study.protocol]", table)


def test_a_recording_set_otherwise_is_processed_with_a_warning_and_a_quality_flag(tmp_path):
    """A 25 Hz day against a 100 Hz protocol: the report is made, the warning names the
    difference, quality.json and the study's quality table carry it."""
    import pandas as pd

    from eits.exports import quality
    from eits.pipeline import process
    from eits.simulate import PatientParams
    from eits.study.table import quality_overview

    p = PatientParams(duration_h=1.0, start="2026-03-02 14:00:00", pre_surgery_h=0.1,
                      surgery_min=5.0, removal_h=1.0, fs_hz=25.0)
    reg_path = simulated_folder(tmp_path, p)
    reg_path.write_text("[study.protocol]\nfs_hz = 100\ndevice = \"AX6\"\n"
                        + reg_path.read_text())
    reg = load_registry(reg_path)
    assert reg.study.protocol == {"fs_hz": 100, "device": "AX6"}
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        res = process("p", registry=reg, cache=False, progress=False)
    said = [str(w.message) for w in caught] + res.warnings
    assert any("differ from the study's protocol: sample rate 25 Hz, protocol 100 Hz" in m
               for m in said)
    q = quality(res)
    assert q["protocol_mismatch"] == "sample rate 25 Hz, protocol 100 Hz"
    row = pd.DataFrame([{"patient": "p", "status": "ok", "worn_h": 20.0, "calibrated": True,
                         "protocol_mismatch": q["protocol_mismatch"]}])
    ov = quality_overview(row)
    assert ov["level"].iloc[0] == "check" and "differ from the protocol" in ov["issues"].iloc[0]
