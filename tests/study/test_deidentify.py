"""The de-identified export (``eits study --deidentify``, docs/exports.md "De-identified
export"): a study whose recording's annotation names the patient, with a study time
zone, one patient across the autumn change and one whose recording is broken."""

from __future__ import annotations

import io
import os
import re
import zipfile
from pathlib import Path

import pandas as pd
import pytest
from conftest import simulated_folder

from eits import exports
from eits.config import load_registry
from eits.study import run as study_run
from eits.study import table

DEVICE = 7318264
NAME = "Jan Jansen"
BIRTH = "1950-02-03"
IDS = ("EITS-017", "EITS-018")
#: What no exported file may hold: a calendar date, a clock time, the device serial, the
#: annotation, a patient id or a file of the study folder.
FORBIDDEN = {
    "date": re.compile(rb"\d{4}-\d{2}-\d{2}|\b\d{1,2}/\d{1,2}/\d{2,4}\b"),
    "clock time": re.compile(rb"\b\d{1,2}:\d{2}\b"),
    "device serial": re.compile(rb"(?<!\d)" + str(DEVICE).encode() + rb"(?!\d)"),
    "annotation": re.compile(rb"Jansen|" + BIRTH.encode()),
    "patient id": re.compile(rb"EITS-01[78]"),
    "file name": re.compile(rb"\.cwa|data/raw|patients\.toml"),
    "free text": re.compile(rb"Pieterse"),
}


@pytest.fixture(scope="module")
def deid(tmp_path_factory):
    """The study folder after `eits study --deidentify` (the CLI), and the zip's members."""
    from eits.cli import main
    from eits.simulate import PatientParams

    root = tmp_path_factory.mktemp("deid")
    p = PatientParams(duration_h=4.0, start="2026-10-25 00:00:00", pre_surgery_h=0.3,
                      surgery_min=10.0, removal_h=4.0, fs_hz=25.0, toilet_visits=0,
                      checkup_h=3.5)

    def name_it(rec):  # what an OmGui user types into the metadata
        rec.device.annotations.update({"_sc": NAME, "_se": BIRTH})

    reg = simulated_folder(root, p, device=DEVICE, mutate=name_it)
    (root / "data" / "raw" / "bad.cwa").write_bytes(b"not a cwa file " * 100)
    # the device was set in summer time: its 04:00 is 03:00 on the ward after the change
    text = reg.read_text().replace("[patients.p]", f"[patients.{IDS[0]}]").replace(
        'sensor_removed = "2026-10-25T04:00:00"', 'sensor_removed = "2026-10-25T03:00:00"')
    reg.write_text('[study]\ntimezone = "Europe/Amsterdam"\n' + text + f"""
[patients.{IDS[1]}]
recording = "data/raw/bad.cwa"
sensor = {DEVICE}
surgery_end = "2026-10-26T10:00:00"

[patients.{IDS[1]}.study]
graft_detachment = true
outcome_notes = "seen by Dr Pieterse on 2026-11-02 at 10:30"
""")
    old = os.environ.get("EITS_REGISTRY")
    os.environ["EITS_REGISTRY"] = str(reg)
    try:
        assert main(["study", "--deidentify", "--no-progress", "-j", "1"]) == 0
        path = root / "reports" / "study" / "deidentified.zip"
        with zipfile.ZipFile(path) as z:
            members = {i.filename: z.read(i) for i in z.infolist()}
            times = {i.date_time for i in z.infolist()}
        yield root, load_registry(reg), members, times
    finally:
        if old is None:
            os.environ.pop("EITS_REGISTRY")
        else:
            os.environ["EITS_REGISTRY"] = old


def _key(root: Path) -> dict:
    return pd.read_csv(root / "data" / "study_key.csv").set_index("patient")["code"].to_dict()


def test_the_export_holds_the_study_table_and_each_patients_files(deid):
    root, _, members, times = deid
    codes = _key(root)
    assert set(codes) == set(IDS) and all(re.fullmatch(r"S-[A-Z]{6}", c) for c in
                                          codes.values())
    ok = codes[IDS[0]]
    assert set(members) == {"patients.csv", *(f"{ok}/{n}" for n in exports.EXPORT_FILES)}
    assert times == {(1980, 1, 1, 0, 0, 0)}  # not the day it was written
    pts = pd.read_csv(io.BytesIO(members["patients.csv"]))
    assert list(pts["patient"]) == sorted(codes.values())
    assert pts.set_index("patient").loc[codes[IDS[1]], "status"] == "failed"
    assert not set(table.DEIDENTIFIED_DROPPED) & set(pts.columns)
    row = pts.set_index("patient").loc[ok]
    assert row["removal_hours_since_surgery"] == pytest.approx(4.0, abs=1e-3)
    epochs = pd.read_csv(io.BytesIO(members[f"{ok}/epochs.csv"]))
    assert "time" not in epochs and {"hours_since_surgery", "hour_of_day"} <= set(epochs)
    # the local hour across the autumn change: 02 twice (summer, then winter time)
    worn = epochs[epochs["hours_since_surgery"].between(0.01, 3.99)]
    sizes = worn.groupby("hour_of_day").size()
    assert list(sizes.index) == [0, 1, 2] and abs(sizes[2] - 2 * sizes[1]) < 80
    hourly = pd.read_csv(io.BytesIO(members[f"{ok}/hourly.csv"]))
    assert "clock" not in hourly and "hour_of_day" in hourly
    quality = pd.read_json(io.BytesIO(members[f"{ok}/quality.json"]), typ="series")
    assert quality["patient"] == ok and "device_id" not in quality and "warnings" not in quality
    assert not (root / "reports" / "study" / "study_key.csv").exists()


def test_no_exported_file_holds_a_date_clock_time_serial_id_or_annotation(deid):
    _, _, members, _ = deid
    for name, data in members.items():
        texts = [name.encode(), data]
        if name.endswith(".parquet"):
            df = pd.read_parquet(io.BytesIO(data))
            texts.append(df.to_csv(index=False).encode())
            assert not any(pd.api.types.is_datetime64_any_dtype(df[c]) for c in df)
        for what, pattern in FORBIDDEN.items():
            for text in texts:
                m = pattern.search(text)
                assert m is None, f"{name} holds a {what}: {m.group(0)!r}"


def test_the_annotation_reaches_no_report_or_cache_file(deid):
    root, *_ = deid
    hits = [p for folder in ("reports", "data/interim") for p in (root / folder).rglob("*")
            if p.is_file() and p.suffix != ".zip" and NAME.encode() in p.read_bytes()]
    assert hits == []


def test_eits_info_shows_the_annotation_only_when_asked(deid, capsys):
    from eits.cli import main

    root, *_ = deid
    cwa = str(root / "data" / "raw" / "p.cwa")
    assert main(["info", cwa]) == 0
    out = capsys.readouterr().out
    assert NAME not in out and "not shown" in out and "--annotations" in out
    assert main(["info", cwa, "--annotations"]) == 0
    assert NAME in capsys.readouterr().out


def test_codes_stay_and_the_hour_of_day_can_be_left_out(deid, tmp_path):
    root, reg, _, _ = deid
    codes = _key(root)
    text = reg.path.read_text().replace('[study]\n', '[study]\nhour_of_day = false\n')
    reg.path.write_text(text)
    try:
        reg2 = load_registry(reg.path, check_files=False)
        pl = study_run.plan(reg2)
        tab = table.read_table(root / "reports" / "study" / "patients.csv")
        out = study_run.write_deidentified(tmp_path / "again.zip", reg2, tab,
                                           dict(zip(pl.patient, pl.key, strict=True)))
    finally:
        reg.path.write_text(text.replace("hour_of_day = false\n", ""))
    assert _key(root) == codes  # a code never changes
    with zipfile.ZipFile(out) as z:
        for name in ("epochs.csv", "hourly.csv"):
            cols = pd.read_csv(io.BytesIO(z.read(f"{codes[IDS[0]]}/{name}"))).columns
            assert "hour_of_day" not in cols


def test_a_covariate_holding_a_date_stops_the_export():
    df = pd.DataFrame({"patient": ["S-ABCDEF"], "cov_seen": ["2026-03-02"]})
    with pytest.raises(ValueError, match=r"de-identified patients\.csv holds a calendar date"):
        exports.check_deidentified("patients.csv", df)
    with pytest.raises(ValueError, match=r"holds the identifier 'EITS-017'"):
        exports.check_deidentified("x.csv", pd.DataFrame({"note": ["about EITS-017"]}),
                                   ["EITS-017"])
    exports.check_deidentified("x.csv", pd.DataFrame({"n": [7318264.5], "t": ["worn"]}),
                               [str(DEVICE)])  # a number is no serial; text is checked


def test_the_registry_setting_writes_it_and_a_run_without_it_leaves_none(deid):
    """[study] deidentify = true does what --deidentify does; a later run without either
    deletes the old zip with the old study folder's files (no stale export stays)."""
    from eits import study

    root, reg, _, _ = deid
    text = reg.path.read_text()
    zipped = root / "reports" / "study" / "deidentified.zip"
    try:
        reg.path.write_text(text.replace("[study]\n", "[study]\ndeidentify = true\n"))
        zipped.unlink()
        run = study.run_study(load_registry(reg.path, check_files=False), progress=False)
        assert run.deidentified == zipped and zipped.exists() and not run.built
    finally:
        reg.path.write_text(text)
    study.run_study(load_registry(reg.path, check_files=False), progress=False)
    assert not zipped.exists()


@pytest.mark.parametrize("value", ["2 April 2026", "20260401", "1950/04/01", "01 Apr 1950",
                                   "14h53", 5963777, 1775055180, "March 3, 2026",
                                   "3 mei 2026"])
def test_every_way_of_writing_a_date_time_or_serial_in_a_covariate_is_refused(value):
    """Fifth hostile pass: year-first dates with '/', compact dates, month names, '14h53',
    a serial or a Unix time given as a number all went into patients.csv."""
    df = pd.DataFrame({"patient": ["S-ABCDEF"], "cov_x": [value]})
    with pytest.raises(ValueError, match="holds"):
        exports.check_deidentified("patients.csv", df, ["5963777"])
    exports.check_deidentified("patients.csv", df.assign(cov_x=["70-79"]), ["5963777"])
