"""Registry times in a study time zone across both European daylight-saving changes of
2026 (Europe/Amsterdam: 29 March 02:00 -> 03:00, 25 October 03:00 -> 02:00), a device
clock known to be wrong, and exports with the offset (docs/registry.md, "Times")."""

from __future__ import annotations

import re
import warnings
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from conftest import simulated_folder

from eits import exports
from eits.config import ConfigError, load_registry
from eits.config.clock import DeviceClock

ZONE = 'timezone = "Europe/Amsterdam"'


def _seconds(t) -> float:
    return (pd.Timestamp(t) - pd.Timestamp(0)).total_seconds()


def _wear(root: Path, start: str, lines: dict, *, study: str = ZONE, spell=(2.0, 0.5)):
    """A 4 h wear whose surgery ends at ``start`` on the device clock, with an off-head
    spell ``spell`` (h after surgery, h); the registry's times replaced by ``lines``."""
    from eits.pipeline import process
    from eits.simulate import PatientParams, Truth

    p = PatientParams(duration_h=4.0, start=start, pre_surgery_h=0.5, surgery_min=20.0,
                      removal_h=4.0, fs_hz=25.0, off_head_spells=(spell,), toilet_visits=0,
                      checkup_h=3.5)
    reg = simulated_folder(root, p)
    text = reg.read_text()
    for key, value in lines.items():
        text = re.sub(rf"^{key} = .*$", f"{key} = {value}", text, flags=re.M)
        if f"\n{key} = " not in text:
            text = text.replace("\nsensor = ", f"\n{key} = {value}\nsensor = ")
    reg.write_text(f"[study]\n{study}\n{text}")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        res = process("p", registry=load_registry(reg), cache=False, progress=False)
        ep = res.posture()
    return res, ep, Truth.load(root / "data" / "raw" / "p.truth.npz"), reg


def _truth_spans(truth, status: str) -> list[tuple[float, float]]:
    st = truth.states()
    st = st[st.status == status]
    return list(zip(st.t_start_s, st.t_end_s, strict=True))


@pytest.fixture(scope="module")
def spring(tmp_path_factory):
    """Device set in winter time (+01:00) before the spring change; the ward writes the
    off-head spell (device 02:00-02:30) and the removal (device 04:00) in summer time."""
    return _wear(tmp_path_factory.mktemp("spring"), "2026-03-29 00:00:00", {
        "sensor_removed": '"2026-03-29T05:00:00"',
        "off_head": '[["2026-03-29T03:00", "2026-03-29T03:30"]]'})


@pytest.fixture(scope="module")
def autumn(tmp_path_factory):
    """Device set in summer time (+02:00) before the autumn change; the spell (device
    02:30-03:15) starts in the first 02:30 and ends in the second 02:15, written once
    with a fold and once with an offset; the removal (device 04:00) is 03:00 winter time."""
    return _wear(tmp_path_factory.mktemp("autumn"), "2026-10-25 00:00:00", {
        "sensor_removed": '"2026-10-25T03:00:00"',
        "off_head": '[[{ time = "2026-10-25T02:30", fold = 0 }, "2026-10-25T02:15:00+01:00"]]'},
        spell=(2.5, 0.75))


@pytest.mark.parametrize("case, offset_h", [("spring", 1), ("autumn", 2)])
def test_ward_times_in_the_new_local_time_land_on_the_device_clock(case, offset_h, request):
    res, ep, truth, _ = request.getfixturevalue(case)
    entry = res.patient
    assert entry.clock.utc_offset_s == offset_h * 3600  # the zone's offset at the start
    removal = _truth_spans(truth, "after removal")[0][0]
    assert abs(_seconds(entry.sensor_removed) - removal) < 1.0
    assert abs(_seconds(ep.removal) - removal) < 1.0 and ep.removal_source == "registry"
    (a, b), = entry.off_head
    (ta, tb), = _truth_spans(truth, "off head")
    assert abs(_seconds(a) - ta) < 1.0 and abs(_seconds(b) - tb) < 1.0
    spell = ep.spells[ep.spells.source == "registry"].iloc[0]
    assert abs(_seconds(spell.start) - ta) < 1.0
    # worn = surgery end to removal less the spell, in device seconds
    worn_h = (removal - _seconds(entry.surgery_end) - (tb - ta)) / 3600
    assert abs(ep.hours(ep.df["included"].sum()) - worn_h) < 0.05


def test_the_same_times_without_a_zone_stay_as_written(spring, tmp_path):
    """Without [study] timezone nothing is converted (today's behaviour): the removal
    written in summer time then lands an hour after the real one."""
    res, _, truth, reg = spring
    plain = tmp_path / "data" / "patients.toml"
    plain.parent.mkdir()
    plain.write_text(reg.read_text().replace(f"[study]\n{ZONE}\n", ""))
    entry = load_registry(plain, check_files=False).patient("p")
    assert entry.timezone is None and entry.sensor_removed.tz is None
    assert entry.on_device_clock(float(truth.t0_epoch_s)) is entry
    removal = _truth_spans(truth, "after removal")[0][0]
    assert _seconds(entry.sensor_removed) - removal == pytest.approx(3600, abs=1)


def _registry(tmp_path: Path, times: str, study: str = ZONE) -> Path:
    (tmp_path / "data" / "raw").mkdir(parents=True, exist_ok=True)
    path = tmp_path / "data" / "patients.toml"
    path.write_text(f'[study]\n{study}\n[sensors."12"]\n[patients.p01]\n'
                    f'recording = "data/raw/p01.cwa"\nsensor = 12\n{times}\n')
    return path


def _refused(tmp_path, times, *patterns, study=ZONE) -> str:
    with pytest.raises(ConfigError) as info:
        load_registry(_registry(tmp_path, times, study), check_files=False)
    msg = str(info.value)
    assert "\n" not in msg
    for pat in patterns:
        assert re.search(pat, msg), f"{pat!r} not in {msg!r}"
    return msg


def test_a_time_the_spring_night_skips_is_refused(tmp_path):
    _refused(tmp_path, 'surgery_end = "2026-03-29T01:00"\nsensor_removed = "2026-03-29T02:30"',
             r"patients\.toml: \[patients\.p01\]\.sensor_removed: '2026-03-29T02:30' does not "
             r"exist in Europe/Amsterdam", r"forward from \+01:00 to \+02:00",
             r'write "2026-03-29T03:30:00"')
    _refused(tmp_path, 'surgery_end = "2026-03-29T02:30:00+01:00"', "does not exist")
    _refused(tmp_path, 'surgery_end = "2026-03-29T00:00"\n'
                       'off_head = [["2026-03-29T02:10", "2026-03-29T03:10"]]',
             r"off_head\[0\]: '2026-03-29T02:10' does not exist")


def test_a_time_the_autumn_night_repeats_needs_a_fold_or_an_offset(tmp_path):
    _refused(tmp_path, 'surgery_end = "2026-10-25T02:30"',
             r"\[patients\.p01\]\.surgery_end: '2026-10-25T02:30' happens twice in "
             r"Europe/Amsterdam", r"fold = 0 \} for the first \(\+02:00",
             r"fold = 1 for the second \(\+01:00\)", r'"2026-10-25T02:30:00\+01:00"')

    def end(times):
        return load_registry(_registry(tmp_path, times), check_files=False).patient(
            "p01").surgery_end

    first = end('surgery_end = { time = "2026-10-25T02:30", fold = 0 }')
    second = end('surgery_end = { time = "2026-10-25T02:30", fold = 1 }')
    assert first.isoformat() == "2026-10-25T02:30:00+02:00"
    assert second.isoformat() == "2026-10-25T02:30:00+01:00"
    assert (second - first).total_seconds() == 3600
    assert end('surgery_end = "2026-10-25T02:30:00+01:00"') == second
    assert end("surgery_end = 2026-10-25T02:30:00+02:00") == first  # a TOML offset date-time
    # on a device clock set in summer time the two are an hour apart there too
    dev = DeviceClock("Europe/Amsterdam", 7200.0, 0.0)
    assert dev.to_device(first) == pd.Timestamp("2026-10-25 02:30")
    assert dev.to_device(second) == pd.Timestamp("2026-10-25 03:30")
    _refused(tmp_path, 'surgery_end = "2026-10-25T02:30:00+05:00"',
             r"\+05:00 is not the offset of Europe/Amsterdam")
    _refused(tmp_path, 'surgery_end = { time = "2026-10-24T02:30", fold = 1 }',
             "happens once", "remove it")
    _refused(tmp_path, 'surgery_end = { time = "2026-10-25T02:30+01:00", fold = 1 }',
             "an offset and a fold")
    _refused(tmp_path, 'surgery_end = { time = "2026-10-25T02:30", fold = 2 }',
             r"fold = 0 or 1")
    _refused(tmp_path, 'surgery_end = { time = "2026-10-25T02:30", fold = 1 }',
             r"surgery_end: \{ time, fold \}.*there is none", study="")
    _refused(tmp_path, 'surgery_end = "2026-10-25T02:30:00+01:00"',
             "a time-zone offset .* is refused", study="")


def test_zone_and_device_clock_errors_name_the_key(tmp_path):
    times = 'surgery_end = "2026-03-02T10:00"'
    _refused(tmp_path, times, r"\[study\]\.timezone: unknown time zone 'Europe/Amsterdm'",
             study='timezone = "Europe/Amsterdm"')
    _refused(tmp_path, times, r"\[study\]\.timezone: 'CET' is not a region's",
             study='timezone = "CET"')
    _refused(tmp_path, times, r"\[study\]\.device_clock: '\+01:00' needs the study's timezone",
             study='device_clock = "+01:00"')
    _refused(tmp_path, times, r"\[study\]\.device_clock: expected a UTC offset",
             study=f'{ZONE}\ndevice_clock = "CET"')
    _refused(tmp_path, times, r"\[study\]: unknown key\(s\) \['zone'\]", study='zone = "x"')
    _refused(tmp_path, times + '\ntimezone = "Europe/Amsterdam"',
             r"\[patients\.p01\]\.timezone: the time zone is the study's")
    _refused(tmp_path, times + '\ndevice_clock = "+01:00"',
             r"\[patients\.p01\]\.device_clock: .* needs the study's timezone", study="")
    _refused(tmp_path, times + '\nclock_offset_s = "5 min"',
             r"\[patients\.p01\]\.clock_offset_s: expected a number of seconds")


def test_the_device_clock_defaults_to_the_zones_offset_at_the_start():
    def at(start, device_clock=None, offset=0.0):
        return DeviceClock.at_start("Europe/Amsterdam", device_clock, offset,
                                    _seconds(start)).utc_offset_s

    assert at("2026-03-28 23:30") == 3600       # winter time before the spring change
    assert at("2026-03-29 03:30") == 7200       # summer time after it
    assert at("2026-10-25 02:30") == 7200       # the repeated hour: before the change
    assert at("2026-10-25 04:00") == 3600
    assert at("2026-10-25 04:00", "+02:00") == 7200  # a device_clock given wins
    assert at("2026-03-29 03:10", offset=1800) == 3600  # 02:40 right time: still winter


def test_device_clock_of_the_study_and_of_a_patient(tmp_path):
    times = 'surgery_end = "2026-10-25T12:00"'   # +01:00, i.e. 11:00 UTC
    start = _seconds("2026-10-25 09:00")

    def device_end(study, extra=""):
        reg = load_registry(_registry(tmp_path, times + extra, study), check_files=False)
        return reg.patient("p01").on_device_clock(start).surgery_end

    assert device_end(ZONE) == pd.Timestamp("2026-10-25 12:00")   # +01:00 at the start
    assert device_end(f'{ZONE}\ndevice_clock = "+00:00"') == pd.Timestamp("2026-10-25 11:00")
    assert device_end(f'{ZONE}\ndevice_clock = "+00:00"', '\ndevice_clock = "+02:00"') == \
        pd.Timestamp("2026-10-25 13:00")


@pytest.mark.parametrize("study", [ZONE, ""])
def test_clock_offset_s_moves_the_registry_times_onto_a_wrong_device_clock(tmp_path, study):
    """A device 5 min fast (clock_offset_s = 300): the ward's 10:00 is 10:05 on its clock,
    and the right time of a device 10:05 is 10:00 again (with or without a zone)."""
    times = ('surgery_end = "2026-03-02T10:00"\nsensor_removed = "2026-03-03T10:00"\n'
             'remounts = ["2026-03-02T18:00"]\nclock_offset_s = 300')
    entry = load_registry(_registry(tmp_path, times, study), check_files=False).patient("p01")
    assert entry.clock_offset_s == 300.0
    dev = entry.on_device_clock(_seconds("2026-03-02 09:00"))
    assert dev.surgery_end == pd.Timestamp("2026-03-02 10:05")
    assert dev.sensor_removed == pd.Timestamp("2026-03-03 10:05")
    assert dev.remounts == (pd.Timestamp("2026-03-02 18:05"),)
    assert dev.on_device_clock(0.0) is dev  # converted once
    right = dev.local(pd.Timestamp("2026-03-02 10:05"))
    assert right.tz_localize(None) == pd.Timestamp("2026-03-02 10:00")
    assert (right.tz is None) == (study == "")
    back = dev.local(pd.Series(pd.to_datetime(["2026-03-02 10:05", "2026-03-02 11:05"])))
    assert list(back.dt.strftime("%H:%M")) == ["10:00", "11:00"]


def _exported(res, ep, folder: Path) -> pd.DataFrame:
    exports.write_exports(res, folder, ep=ep, owned=None)
    return pd.read_csv(folder / "epochs.csv")


def test_spring_exports_show_the_skipped_hour_with_the_offset(spring, tmp_path):
    res, ep, _, _ = spring
    df = _exported(res, ep, tmp_path)
    t = df["time"]
    assert t.str.fullmatch(r"\d{4}-\d{2}-\d{2}T\d{2}:\d{2}:\d{2}\.\d{3}[+-]\d{2}:\d{2}").all()
    winter, summer = t.str.endswith("+01:00"), t.str.endswith("+02:00")
    assert (winter | summer).all() and winter.iloc[0] and summer.iloc[-1]
    k = int(np.argmax(summer.to_numpy()))  # the first epoch after the change
    assert t.iloc[k - 1][11:19] == "01:59:59" and t.iloc[k][11:19] == "03:00:00"
    assert not t.str[11:13].eq("02").any()  # no clock shows 02:xx that night
    utc = exports.read_csv(tmp_path / "epochs.csv")["time"]
    assert str(utc.dt.tz) == "UTC" and (utc.diff().dropna().dt.total_seconds()
                                         .round(6) == 1.0).all()
    hours = df["hours_since_surgery"].to_numpy()
    assert np.allclose(np.diff(hours), 1 / 3600, atol=2e-6)  # 6 decimals written
    pq = pd.read_parquet(tmp_path / "epochs.parquet")["time"]
    assert str(pq.dt.tz) == "Europe/Amsterdam"
    assert (pq.dt.tz_convert("UTC") - utc).abs().max() < pd.Timedelta(microseconds=1)
    spells = pd.read_csv(tmp_path / "off_head.csv")
    assert spells["start"].iloc[0] == "2026-03-29T03:00:00.000+02:00"  # as the ward wrote
    hourly = pd.read_csv(tmp_path / "hourly.csv")
    assert hourly.set_index("hour").loc[3, "clock"] == "04:00"  # device 03:00 = 04:00 CEST


def test_autumn_exports_show_the_repeated_hour_twice_with_two_offsets(autumn, tmp_path):
    res, ep, _, _ = autumn
    t = _exported(res, ep, tmp_path)["time"]
    at_two = t[t.str[11:13] == "02"]
    assert at_two.str.endswith("+02:00").sum() == 3600 and at_two.str.endswith(
        "+01:00").sum() == 3600
    utc = exports.read_csv(tmp_path / "epochs.csv")["time"]
    assert utc.is_monotonic_increasing and utc.is_unique
    spells = pd.read_csv(tmp_path / "off_head.csv")
    assert list(spells[["start", "end"]].iloc[0]) == ["2026-10-25T02:30:00.000+02:00",
                                                     "2026-10-25T02:15:00.000+01:00"]


def test_the_night_window_is_the_wards_clock_across_the_spring_change(tmp_path):
    """The night is matched on the local clock (after a study time zone's conversion), not
    on the device's, which stays in winter time after 02:00 that night."""
    res, ep, _, _ = _wear(tmp_path, "2026-03-29 00:00:00", {
        "sensor_removed": '"2026-03-29T05:00:00"', "night": '["01:00", "03:30"]'})
    d = ep.df
    dev = d["clock"]  # the device clock: 03:30 local is 02:30 on it
    at = lambda hm: (dev.dt.strftime("%H:%M") == hm).to_numpy()  # noqa: E731
    assert d.loc[at("02:15"), "night"].all()      # 03:15 local: night
    assert not d.loc[at("02:45"), "night"].any()  # 03:45 local: day
    assert d.loc[at("00:30"), "night"].sum() == 0  # 00:30 local: before the night
