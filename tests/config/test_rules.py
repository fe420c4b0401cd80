"""Registry rules: ids, strict types, ISO local times, the new patient/sensor keys, paths.

Each rule gets a bad registry in tmp_path; the ConfigError must name the key (and the
file and the fix where the rule says so).
"""

from __future__ import annotations

import re
from pathlib import Path

import pandas as pd
import pytest

from eits.config import CUBE_PROTOCOLS, ConfigError, check_id, load_registry

SENSOR = '[sensors."12"]\ncube_recording = "data/raw/cube.cwa"\n'
PATIENT = """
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
    path.write_text(text, encoding="utf-8")
    return path


def patient(tmp_path: Path, extra: str = "", study: str = "", sensor: str = SENSOR):
    text = sensor + PATIENT + extra + ("\n[patients.p01.study]\n" + study if study else "")
    return load_registry(write(tmp_path, text)).patient("p01")


def fails(tmp_path: Path, text: str, *patterns: str) -> str:
    with pytest.raises(ConfigError) as info:
        load_registry(write(tmp_path, text))
    msg = str(info.value)
    for pat in patterns:
        assert re.search(pat, msg), f"{pat!r} not in {msg!r}"
    return msg


# ---------------------------------------------------------------------------- ids

@pytest.mark.parametrize("bad", ["../x", "../raw", "a/b", "a\\b", ".", "..", ".hidden", "",
                                 "p 01", "pé", "p01\n", "x" * 65, "/abs", "p01;rm", "-p01",
                                 "--force"])
def test_check_id_refuses_unsafe_ids(bad):
    with pytest.raises(ConfigError, match=r"patient id .*ids may only contain letters, digits"):
        check_id(bad)


@pytest.mark.parametrize("good", ["p01", "P-01_a.b", "demo-bench", "1", "x" * 64, "_p"])
def test_check_id_accepts_and_returns(good):
    assert check_id(good) == good
    assert check_id(good, "bench") == good


def test_check_id_message_and_kinds():
    with pytest.raises(ConfigError) as info:
        check_id("../x")
    assert str(info.value).startswith(
        "patient id '../x': ids may only contain letters, digits, '-', '_' and '.' ('-' and '.' "
        "not leading)")
    with pytest.raises(ConfigError, match=r"^bench id 'a/b'"):
        check_id("a/b", "bench")
    assert check_id("5963777", "sensor") == "5963777"
    assert check_id(5963777, "sensor") == "5963777"
    for bad in ("59x", "-1", "1.5", "", "../1"):
        with pytest.raises(ConfigError, match=r"sensor id .*decimal integer"):
            check_id(bad, "sensor")
    with pytest.raises(ValueError, match="kind"):
        check_id("p01", "patients")


@pytest.mark.parametrize("key", ['"../raw"', '"a b"', '"."', '".."', '"p/01"', '"pé"'])
def test_registry_refuses_bad_patient_id(tmp_path, key):
    text = SENSOR + PATIENT.replace("[patients.p01]", f"[patients.{key}]")
    fails(tmp_path, text, r"patients\.toml", r"\[patients\.", r"ids may only contain")


def test_registry_refuses_bad_bench_and_sensor_ids(tmp_path):
    bench = '\n[bench."../b"]\nrecording = "data/raw/p01.cwa"\nsensor = 12\n'
    fails(tmp_path, SENSOR + bench, r'\[bench\."\.\./b"\]', r"bench id '\.\./b'")
    fails(tmp_path, '[sensors."abc"]\n', r'\[sensors\.abc\]', r"sensor id 'abc'.*decimal")
    fails(tmp_path, '[sensors."1.5"]\n', r"sensor id '1\.5'")
    fails(tmp_path, '[sensors."12"]\n[sensors."012"]\n', r"device 12 is registered twice")


def test_patient_and_bench_ids_must_differ(tmp_path):
    bench = '\n[bench.p01]\nrecording = "data/raw/p01.cwa"\nsensor = 12\n'
    fails(tmp_path, SENSOR + PATIENT + bench, r"\[bench\.p01\].*also a patient id")


# ---------------------------------------------------------------------------- types

@pytest.mark.parametrize("value", ["5963777.9", "true", '"abc"', '"12.0"', "-12", '"1e3"',
                                   "[12]"])
def test_sensor_value_never_coerced(tmp_path, value):
    fails(tmp_path, SENSOR + PATIENT.replace("sensor = 12", f"sensor = {value}"),
          r"\[patients\.p01\]\.sensor: sensor must be a device id", re.escape("found"))


def test_sensor_as_digit_string_is_accepted(tmp_path):
    reg = load_registry(write(tmp_path, SENSOR + PATIENT.replace("sensor = 12",
                                                                 'sensor = "12"')))
    assert reg.patient("p01").sensor == 12


@pytest.mark.parametrize("value", ["12345", "true", '"02/03/2026 10:00"', '"2-3-2026"',
                                   '"03/02/2026"', '"2026-03-02"', "2026-03-02",
                                   '"2026-3-2T10:00"', '"2026-13-02T10:00"', '"yesterday"',
                                   '"2026-03-02T25:00"', "10:15:00"])
def test_surgery_end_iso_only(tmp_path, value):
    text = SENSOR + PATIENT.replace('surgery_end = "2026-01-05T10:15:00"',
                                    f"surgery_end = {value}")
    fails(tmp_path, text, r"patients\.toml", r"\[patients\.p01\]\.surgery_end: not a date-time",
          r"ISO 8601", r"YYYY-MM-DDTHH:MM\[:SS\]")


@pytest.mark.parametrize("value", ['"2026-03-02T10:00:00+01:00"', '"2026-03-02T10:00Z"',
                                   "2026-03-02T10:00:00+01:00", "2026-03-02T10:00:00Z",
                                   '"2026-03-02T10:00:00-0500"'])
def test_surgery_end_zone_refused(tmp_path, value):
    text = SENSOR + PATIENT.replace('surgery_end = "2026-01-05T10:15:00"',
                                    f"surgery_end = {value}")
    fails(tmp_path, text, r"surgery_end: a time-zone offset",
          r"the sensor clock is local time without a zone; write the local clock time")


@pytest.mark.parametrize("value, expected", [
    ('"2026-03-02T10:00"', "2026-03-02 10:00:00"),
    ('"2026-03-02T10:00:05"', "2026-03-02 10:00:05"),
    ('"2026-03-02 10:00:05.25"', "2026-03-02 10:00:05.25"),
    ("2026-03-02T10:00:05", "2026-03-02 10:00:05"),  # TOML local date-time
])
def test_surgery_end_accepted_forms(tmp_path, value, expected):
    text = SENSOR + PATIENT.replace('surgery_end = "2026-01-05T10:15:00"',
                                    f"surgery_end = {value}")
    p = load_registry(write(tmp_path, text)).patient("p01")
    assert p.surgery_end == pd.Timestamp(expected) and p.surgery_end.tz is None


@pytest.mark.parametrize("value", ['["23", "07:00"]', '["23:00"]', '["7:00", "23:00"]',
                                   '["24:00", "07:00"]', '["23:60", "07:00"]', '"23:00-07:00"',
                                   '[23, 7]', '["23:00", "07:00:00"]', '["23:00", "23:00"]'])
def test_night_strict(tmp_path, value):
    fails(tmp_path, SENSOR + PATIENT + f"night = {value}\n", r"\[patients\.p01\]\.night:",
          r"HH:MM|two different")


@pytest.mark.parametrize("value", ['"Left"', '"both"', "true", "1"])
def test_operated_eye_strict(tmp_path, value):
    text = SENSOR + PATIENT.replace('operated_eye = "left"', f"operated_eye = {value}")
    fails(tmp_path, text, r"\[patients\.p01\]\.operated_eye: expected \"left\" or \"right\"")


@pytest.mark.parametrize("value", ["5", "true", "[1]"])
def test_notes_must_be_string(tmp_path, value):
    fails(tmp_path, SENSOR + PATIENT + f"notes = {value}\n", r"\[patients\.p01\]\.notes: "
          r"expected a string")
    fails(tmp_path, SENSOR + f"notes = {value}\n", r"\[sensors\.12\]\.notes: expected a string")


@pytest.mark.parametrize("value", ["[10]", "[20, 10]", "[-1, 10]", "[5, 5]", '["0", "60"]',
                                   "[true, 60]", "[0, nan]", "60"])
def test_bed_calibration_s(tmp_path, value):
    fails(tmp_path, SENSOR + PATIENT + f"bed_calibration_s = {value}\n",
          r"\[patients\.p01\]\.bed_calibration_s: expected \[start, end\] in seconds",
          r"0 <= start < end")


def test_bed_calibration_s_good(tmp_path):
    assert patient(tmp_path, "bed_calibration_s = [0, 90.5]\n").bed_calibration_s == (0.0, 90.5)


def test_reference_periods_min_types(tmp_path):
    bench = '\n[bench.b1]\nrecording = "data/raw/p01.cwa"\nsensor = 12\n'
    fails(tmp_path, SENSOR + bench + 'reference_periods_min = [["0", "5"]]\n',
          r"\[bench\.b1\]\.reference_periods_min: expected")


def test_toml_and_table_shape_errors(tmp_path):
    fails(tmp_path, "[patients.p01\n", r"not valid TOML")
    fails(tmp_path, "patients = 5\n", r"patients must be tables")
    fails(tmp_path, SENSOR + "[patients]\np01 = 5\n", r"\[patients\.p01\]: expected a table")


# ---------------------------------------------------------------------------- new keys

def test_removed_default_and_given(tmp_path):
    p = patient(tmp_path)
    assert p.removed == pd.Timestamp("2026-01-06T10:15:00") and p.removed_is_default
    p = patient(tmp_path, 'sensor_removed = "2026-01-06T09:00"\n')
    assert p.removed == pd.Timestamp("2026-01-06T09:00") and not p.removed_is_default


@pytest.mark.parametrize("value", ['"2026-01-05T10:15:00"', '"2026-01-04T10:00"',
                                   '"06/01/2026 09:00"', '"2026-01-06T09:00+01:00"'])
def test_sensor_removed_errors(tmp_path, value):
    fails(tmp_path, SENSOR + PATIENT + f"sensor_removed = {value}\n",
          r"\[patients\.p01\]\.sensor_removed: ")


def test_off_head_and_remounts(tmp_path):
    p = patient(tmp_path, 'off_head = [["2026-01-05T20:00", "2026-01-05T20:30"], '
                          '["2026-01-05T15:00", "2026-01-05T15:20"]]\n'
                          'remounts = ["2026-01-05T20:30", "2026-01-05T15:20"]\n')
    assert p.off_head == ((pd.Timestamp("2026-01-05T15:00"), pd.Timestamp("2026-01-05T15:20")),
                          (pd.Timestamp("2026-01-05T20:00"), pd.Timestamp("2026-01-05T20:30")))
    assert p.remounts == (pd.Timestamp("2026-01-05T15:20"), pd.Timestamp("2026-01-05T20:30"))
    assert patient(tmp_path).off_head == () and patient(tmp_path).remounts == ()


@pytest.mark.parametrize("value, pattern", [
    ('[["2026-01-05T16:00", "2026-01-05T15:00"]]', r"off_head\[0\]: start .* is not before end"),
    ('[["2026-01-05T15:00", "2026-01-05T15:00"]]', r"off_head\[0\]: start"),
    ('[["2026-01-05T15:00", "2026-01-05T16:00"], ["2026-01-05T15:30", "2026-01-05T17:00"]]',
     r"off_head: .* overlap"),
    ('[["2026-01-05T15:00"]]', r"off_head\[0\]: expected \[start, end\]"),
    ('["2026-01-05T15:00", "2026-01-05T16:00"]', r"off_head\[0\]: expected \[start, end\]"),
    ('[["05/01/2026 15:00", "2026-01-05T16:00"]]', r"off_head\[0\]: not a date-time"),
    ('[["2026-01-05T15:00Z", "2026-01-05T16:00"]]', r"off_head\[0\]: a time-zone offset"),
    ('"2026-01-05T15:00"', r"off_head: expected a list"),
])
def test_off_head_errors(tmp_path, value, pattern):
    fails(tmp_path, SENSOR + PATIENT + f"off_head = {value}\n", r"\[patients\.p01\]", pattern)


@pytest.mark.parametrize("value, pattern", [
    ('"2026-01-05T15:00"', r"remounts: expected a list"),
    ('["2026-01-05T15:00", 5]', r"remounts\[1\]: not a date-time"),
    ('["2026-01-05T15:00+02:00"]', r"remounts\[0\]: a time-zone offset"),
])
def test_remounts_errors(tmp_path, value, pattern):
    fails(tmp_path, SENSOR + PATIENT + f"remounts = {value}\n", pattern)


def test_periods_file(tmp_path):
    (tmp_path / "data" / "reviewed").mkdir(parents=True)
    (tmp_path / "data" / "reviewed" / "p01.csv").write_text("t_start_s,t_end_s\n")
    p = patient(tmp_path, 'periods_file = "data/reviewed/p01.csv"\n')
    assert p.periods_file == tmp_path / "data" / "reviewed" / "p01.csv"
    assert patient(tmp_path).periods_file is None


@pytest.mark.parametrize("value, pattern", [
    ('"data/interim/p01/periods.csv"', r"lies in data/interim/"),
    ('"data/raw/periods.csv"', r"lies in data/raw/"),
    ('"data/reviewed/../interim/p01.csv"', r"lies in data/interim/"),
    ('"data/reviewed/p01.txt"', r"not a \.csv file"),
    ('"data/reviewed/missing.csv"', r"does not exist"),
    ("5", r"expected a file path"),
])
def test_periods_file_errors(tmp_path, value, pattern):
    for folder in ("interim/p01", "reviewed", "raw"):
        (tmp_path / "data" / folder).mkdir(parents=True, exist_ok=True)
    for f in ("interim/p01/periods.csv", "raw/periods.csv", "interim/p01.csv",
              "reviewed/p01.txt"):
        (tmp_path / "data" / f).write_text("t_start_s,t_end_s\n")
    fails(tmp_path, SENSOR + PATIENT + f"periods_file = {value}\n",
          r"\[patients\.p01\]\.periods_file: ", pattern)


def test_periods_file_in_a_report_or_written_by_the_toolkit_is_refused(tmp_path):
    """Fourth hostile pass: a periods_file naming a report's export was deleted by eits
    clean, or replaced by the next report (the reviewer's edit moved aside)."""
    from eits import fsutil

    (tmp_path / "reports" / "p1").mkdir(parents=True)
    (tmp_path / "reports" / "p1" / "periods.csv").write_text("t_start_s,t_end_s\n")
    fails(tmp_path, SENSOR + PATIENT + 'periods_file = "reports/p1/periods.csv"\n',
          r"lies in reports/")
    out = tmp_path / "elsewhere" / "p1"  # a report written with --out
    out.mkdir(parents=True)
    fsutil.write_text(out / "periods.csv", "t_start_s,t_end_s\n", owned="report")
    (out / "periods.csv").write_text("t_start_s,t_end_s\n1,2\n")  # edited since
    fails(tmp_path, SENSOR + PATIENT + f'periods_file = "{out / "periods.csv"}"\n',
          r"a file the toolkit wrote")


def test_periods_file_symlink_into_interim_refused(tmp_path):
    (tmp_path / "data" / "interim").mkdir(parents=True)
    (tmp_path / "data" / "interim" / "x.csv").write_text("t_start_s,t_end_s\n")
    (tmp_path / "data" / "link.csv").symlink_to(tmp_path / "data" / "interim" / "x.csv")
    fails(tmp_path, SENSOR + PATIENT + 'periods_file = "data/link.csv"\n', r"data/interim/")


STUDY = """graft_detachment = true
rebubbling = false
outcome_notes = "small peripheral detachment"
age_band = "60-69"
sex = "F"
eye = "left"

[patients.p01.study.covariates]
iop_mmhg = 14.5
pseudophakic = true
visits = 2
surgeon = "A"
"""


def test_study_table(tmp_path):
    s = patient(tmp_path, study=STUDY).study
    assert s["graft_detachment"] is True and s["rebubbling"] is False
    assert s["age_band"] == "60-69" and s["sex"] == "F" and s["eye"] == "left"
    assert s["covariates"] == {"iop_mmhg": 14.5, "pseudophakic": True, "visits": 2,
                               "surgeon": "A"}
    assert patient(tmp_path).study == {}
    assert patient(tmp_path, study='age_band = "90+"\n').study == {"age_band": "90+"}


@pytest.mark.parametrize("line, pattern", [
    ("graft_detachment = 1", r"study\.graft_detachment: expected bool"),
    ('rebubbling = "no"', r"study\.rebubbling: expected bool"),
    ("outcome_notes = 3", r"study\.outcome_notes: expected str"),
    ('age_band = "sixties"', r"study\.age_band: expected a band like \"60-69\""),
    ('age_band = "69-60"', r"study\.age_band"),
    ("age_band = 65", r"study\.age_band: expected str"),
    ('sex = "female"', r"study\.sex: expected \"F\", \"M\" or \"X\""),
    ('eye = "OD"', r"study\.eye: expected \"left\" or \"right\""),
    ('eye = "right"', r"study\.eye: 'right' disagrees with operated_eye = 'left'"),
    ('detached = true', r"study: unknown key\(s\) \['detached'\]"),
    ("covariates = 5", r"study\.covariates: expected dict"),
    ("covariates = {x = [1, 2]}", r"study\.covariates\.x: expected a bool, int, float"),
    ("covariates = {x = nan}", r"study\.covariates\.x: nan is not a value"),
    ('covariates = {"2x" = 1}', r"study\.covariates: name '2x'"),
    ("covariates = {d = 2026-01-05}", r"study\.covariates\.d: expected"),
])
def test_study_errors(tmp_path, line, pattern):
    fails(tmp_path, SENSOR + PATIENT + "\n[patients.p01.study]\n" + line + "\n",
          r"\[patients\.p01\]\.study", pattern)


def test_study_eye_without_operated_eye(tmp_path):
    text = SENSOR + PATIENT.replace('operated_eye = "left"\n', "") + (
        '\n[patients.p01.study]\neye = "right"\n')
    assert load_registry(write(tmp_path, text)).patient("p01").study == {"eye": "right"}


def test_cube_protocol_names_and_lists(tmp_path):
    reg = load_registry(write(tmp_path, SENSOR + 'cube_protocol = "thesis"\n'))
    assert reg.sensors[12].cube_protocol == (("z", 360.0), ("z", -360.0), ("y", 90.0),
                                             ("y", -90.0), ("x", 90.0), ("x", -90.0))
    reg = load_registry(write(tmp_path, SENSOR + 'cube_protocol = "full_turns"\n'))
    assert reg.sensors[12].cube_protocol == CUBE_PROTOCOLS["full_turns"]
    assert [a for a, _ in CUBE_PROTOCOLS["full_turns"]] == ["z", "z", "y", "y", "x", "x"]
    assert all(abs(d) == 360 for _, d in CUBE_PROTOCOLS["full_turns"])
    reg = load_registry(write(tmp_path, SENSOR + 'cube_protocol = [["x", 180], ["y", -90.5]]\n'))
    assert reg.sensors[12].cube_protocol == (("x", 180.0), ("y", -90.5))
    assert load_registry(write(tmp_path, SENSOR)).sensors[12].cube_protocol is None


@pytest.mark.parametrize("value, pattern", [
    ('"thesys"', r"unknown protocol 'thesys'"),
    ("[]", r"non-empty list"),
    ('[["w", 90]]', r"cube_protocol\[0\]: expected \[axis, angle_deg\]"),
    ('[["x", 0]]', r"cube_protocol\[0\]: .*nonzero"),
    ('[["x", "90"]]', r"cube_protocol\[0\]"),
    ('[["x", true]]', r"cube_protocol\[0\]"),
    ('[["x", 90], ["y"]]', r"cube_protocol\[1\]"),
    ("360", r"expected a protocol name"),
])
def test_cube_protocol_errors(tmp_path, value, pattern):
    fails(tmp_path, SENSOR + f"cube_protocol = {value}\n", r"\[sensors\.12\]\.cube_protocol",
          pattern)


# ---------------------------------------------------------------------------- paths

def test_relative_paths_never_absolute(tmp_path):
    reg = load_registry(write(tmp_path, SENSOR + PATIENT))
    p = reg.patient("p01")
    assert reg.relative(p.recording) == "data/raw/p01.cwa"
    assert reg.relative("data/interim/p01") == "data/interim/p01"
    assert reg.relative(tmp_path / "data" / "x" / ".." / "raw") == "data/raw"
    outside = tmp_path.parent / "elsewhere" / "secret_name.cwa"
    assert reg.relative(outside) == "<outside study folder>/secret_name.cwa"
    assert str(tmp_path) not in reg.relative(outside)
    assert reg.relative(tmp_path / "data" / ".." / ".." / "up.csv") == (
        "<outside study folder>/up.csv")


def test_registry_patient_lookup_checks_the_id(tmp_path):
    reg = load_registry(write(tmp_path, SENSOR + PATIENT))
    with pytest.raises(ConfigError, match=r"patient id '\.\./raw': ids may only contain"):
        reg.patient("../raw")
    with pytest.raises(ConfigError, match=r"no patient 'p02'"):
        reg.patient("p02")


def test_missing_required_key_names_it(tmp_path):
    fails(tmp_path, SENSOR + PATIENT.replace('surgery_end = "2026-01-05T10:15:00"\n', ""),
          r"\[patients\.p01\]: missing key\(s\) \['surgery_end'\]; add them")
