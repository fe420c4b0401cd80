"""Compliance against the prescribed regimen (eits.config.regimen, eits.regimen): the
registry's grammar, and hours and days met on an epoch table whose answer is known."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from eits import regimen
from eits.config import ConfigError, load_registry
from eits.config.regimen import Regimen, regimen_of
from eits.posture import Epochs

SURGERY = pd.Timestamp("2026-03-02 11:00:00")
EPOCH_S = 10.0


def _epochs(hours=50.0, out_min=None, invalid=()):
    """Supine 10 s epochs for ``hours`` from the end of surgery; ``out_min[k]`` minutes at
    the start of hour k tilted 60 deg (turning: no mount change); ``invalid``: (hour, minutes) with no data at the end
    of that hour. A breathing head's micro-motion, so every valid epoch is worn."""
    n = int(hours * 3600 / EPOCH_S)
    h = np.arange(n) * EPOCH_S / 3600
    tilt = np.zeros(n)
    for k, m in (out_min or {}).items():
        tilt[(h >= k) & (h < k + m / 60)] = 60.0
    valid = np.ones(n, bool)
    for k, m in invalid:
        valid[(h >= k + 1 - m / 60) & (h < k + 1)] = False
    r = np.radians(tilt)
    t0 = (SURGERY - pd.Timestamp(0)).total_seconds()
    df = pd.DataFrame({"t_s": t0 + h * 3600, "up_x": np.zeros(n), "up_y": -np.sin(r),
                       "up_z": np.cos(r), "zref_x": 0.0, "zref_y": 0.0, "zref_z": 1.0,
                       "speed_dps": np.where(tilt > 0, 6.0, 0.2), "valid": valid,
                       "temp_c": 34.0,
                       "micro_acc_breath": 50.0, "micro_acc_pulse": 50.0})
    df.attrs["epoch_s"] = EPOCH_S
    return Epochs.from_table(df, surgery_end=SURGERY,
                             removed=SURGERY + pd.Timedelta(hours=hours), eye="left")


SUPER = Regimen(supine_days=3, upright_allowance_min_per_hour=10)


def test_hours_met_not_met_undetermined_and_not_recorded():
    ep = _epochs(out_min={0: 5, 3: 15, 6: 5}, invalid=[(6, 30), (8, 60)])
    hrs = regimen.hours_table(ep, SUPER).set_index("hour")
    assert len(hrs) == 72
    assert hrs.loc[0, "status"] == "met" and hrs.loc[0, "out_min"] == pytest.approx(5)
    assert hrs.loc[3, "status"] == "not met" and hrs.loc[3, "excess_min"] == pytest.approx(5)
    # 5 min out and 30 min unrecorded: the unrecorded half hour may have been out
    assert hrs.loc[6, "status"] == "undetermined"
    assert hrs.loc[6, "unrecorded_min"] == pytest.approx(30)
    assert hrs.loc[8, "status"] == "not recorded"
    assert (hrs.loc[50:, "status"] == "not recorded").all()  # after the recording ended
    assert (hrs.loc[[1, 2, 4, 5, 7], "status"] == "met").all()


def test_days_and_summary():
    ep = _epochs(out_min={0: 5, 3: 15, 30: 8})
    days = regimen.days_table(ep, SUPER).set_index("day")
    assert list(days.index) == [1, 2, 3]
    assert days.loc[1, "status"] == "not met" and days.loc[1, "hours_not_met"] == 1
    assert days.loc[2, "status"] == "met"  # hours 24-47, with 8 of its 10 min out at 30 h
    assert days.loc[2, "hours_met"] == 24
    # hours 48-49 recorded and met, 50-71 after the recording ended: undetermined
    assert days.loc[3, "status"] == "undetermined"
    assert days.loc[3, "hours_met"] == 2 and days.loc[3, "hours_not_recorded"] == 22
    assert days.loc[1, "recorded_h"] == pytest.approx(24)
    assert days.loc[3, "recorded_h"] == pytest.approx(2)
    assert days.loc[1, "excess_min"] == pytest.approx(5)
    assert days.loc[1, "within_30_pct"] == pytest.approx(100 * (1 - 20 / 1440))
    s = regimen.summary(ep, SUPER)
    assert s["regimen_prescribed_h"] == 72 and s["regimen_recorded_h"] == pytest.approx(50)
    assert s["regimen_excess_min"] == pytest.approx(5)
    assert s["regimen_hours_not_met"] == 1 and s["regimen_hours_not_recorded"] == 22
    assert s["regimen_days_met"] == 1 and s["regimen_days"] == 3  # day 2


def test_the_plain_default_allows_no_time_out_of_position():
    ep = _epochs(hours=24.0, out_min={2: 1})
    hrs = regimen.hours_table(ep, Regimen())
    assert len(hrs) == 24 and hrs.loc[2, "status"] == "not met"
    assert (hrs.drop(index=2)["status"] == "met").all()
    assert regimen.summary(ep)["regimen_days_met"] == 0


def _registry(tmp_path, study="", patient=""):
    (tmp_path / "data" / "raw").mkdir(parents=True, exist_ok=True)
    (tmp_path / "data" / "raw" / "a.cwa").write_bytes(b"MD")
    path = tmp_path / "data" / "patients.toml"
    path.write_text(f'[study]\n{study}\n[sensors."1"]\n\n[patients.a]\nrecording = '
                    f'"data/raw/a.cwa"\nsensor = 1\nsurgery_end = "2026-03-02T11:00:00"\n'
                    f"{patient}\n")
    return path


def test_a_patients_regimen_overrides_the_studys_key_by_key(tmp_path):
    reg = load_registry(_registry(
        tmp_path, "regimen = { supine_days = 5, upright_allowance_min_per_hour = 10 }",
        "regimen = { supine_days = 1 }"))
    r = regimen_of(reg.patient("a"))
    assert r == Regimen(supine_days=1, upright_allowance_min_per_hour=10, within_deg=30)
    assert "1 day, up to 10 min" in r.describe()


@pytest.mark.parametrize("table, match", [
    ("regimen = { days = 5 }", "unknown key"),
    ("regimen = { supine_days = 0 }", "supine_days"),
    ("regimen = { upright_allowance_min_per_hour = 60 }", "upright_allowance"),
    ("regimen = { within_deg = true }", "within_deg"),
    ("regimen = 5", "expected a table")])
def test_a_bad_regimen_is_one_line(tmp_path, table, match):
    with pytest.raises(ConfigError, match=match) as exc:
        load_registry(_registry(tmp_path, patient=table))
    assert "\n" not in str(exc.value)


def test_the_trend_figure_has_a_bar_per_day_and_readable_text():
    from eits.plots.days import regimen_trend
    from eits.plots.layout import MIN_FONT_PT, displayed_font_pt

    ep = _epochs(out_min={0: 5, 3: 15, 30: 8})
    fig = regimen_trend(ep, SUPER)
    bars = fig.axes[0].patches
    assert len(bars) == 3
    heights = [b.get_height() for b in bars]
    days = regimen.days_table(ep, SUPER)
    assert heights == pytest.approx(days["within_regimen_pct"].tolist())
    assert displayed_font_pt(fig, 1000) >= MIN_FONT_PT


def test_each_night_has_its_share_episodes_and_graft_hours():
    # surgery ends at 11:00, the night is 23:00-07:00: hours 12-19 of each day; 20 min
    # out at 13 h (night of day 1) and at 3 h (day 1, not its night)
    ep = _epochs(hours=48.0, out_min={3: 20, 13: 20})
    days = regimen.days_table(ep, SUPER).set_index("day")
    assert days.loc[1, "episodes"] == 2 and days.loc[1, "night_episodes"] == 1
    assert days.loc[2, "night_episodes"] == 0
    assert days.loc[1, "night_recorded_h"] == pytest.approx(8)
    assert days.loc[1, "night_within_regimen_pct"] == pytest.approx(100 * (1 - 20 / 480))
    # each 20 min out is one graft quadrant unsupported: the night's graft hours hold
    # the night's 20 min only
    night = days.loc[1, [c for c in days if c.startswith("night_graft_")]].sum()
    whole = days.loc[1, [c for c in days if c.startswith("graft_")]].sum()
    assert night == pytest.approx(20 / 60) and whole == pytest.approx(40 / 60)


def test_the_day_line_and_the_recorded_time_read_the_days_table():
    from eits import wording

    reg = Regimen(supine_days=4, upright_allowance_min_per_hour=10)
    ep = _epochs(hours=50.0, out_min={3: 15}, invalid=[(6, 30)])
    days = regimen.days_table(ep, reg)
    line = wording.days_line(days)
    for r in days.itertuples():
        assert f"day {r.day} met {r.hours_met}/24 h" in line.lower()
    assert "(1 not met, 1 undetermined)" in line and "day 4 met 0/24 h (24 not recorded)" in line
    s = regimen.summary(ep, reg)
    text = wording.recorded_line(s)
    assert f"{s['regimen_recorded_pct']:.0f} %" in text and "the prescribed 4 d" in text
    assert "not counted" in text
    full = regimen.summary(_epochs(hours=24.0), Regimen(supine_days=1))
    assert "not counted" not in wording.recorded_line(full)


def test_the_grid_has_a_cell_per_prescribed_hour_in_its_status_colour():
    from matplotlib.colors import to_hex

    from eits.plots.colors import REGIMEN_COLORS
    from eits.plots.days import regimen_grid
    from eits.plots.layout import MIN_FONT_PT, displayed_font_pt

    reg = Regimen(supine_days=3, upright_allowance_min_per_hour=10)
    ep = _epochs(hours=50.0, out_min={3: 15}, invalid=[(6, 30), (8, 60)])
    hrs = regimen.hours_table(ep, reg)
    fig = regimen_grid(hrs, regimen.days_table(ep, reg, hrs), reg)
    cells = fig.axes[0].patches
    assert len(cells) == len(hrs) == 72
    seen = pd.Series([to_hex(c.get_facecolor()) for c in cells]).value_counts()
    want = hrs["status"].map(lambda s: REGIMEN_COLORS[s].lower()).value_counts()
    assert seen.to_dict() == want.to_dict()
    assert [t.get_text() for t in fig.axes[0].get_yticklabels()] == ["day 1", "day 2", "day 3"]
    assert displayed_font_pt(fig, 900) >= MIN_FONT_PT


def test_page_04s_day_table_has_a_day_and_a_night_row_per_day():
    from eits import wording

    ep = _epochs(hours=50.0, out_min={3: 15})
    days = regimen.days_table(ep, SUPER)
    t = wording.day_by_day_table(days, SUPER.within_deg)
    assert list(t.index) == ["day 1", "night 1", "day 2", "night 2", "day 3", "night 3"]
    assert t.loc["day 1", "episodes (n)"] == days.loc[0, "episodes"]
    assert t.loc["day 3", "worn (h)"] == pytest.approx(2)
    assert "inferior unsupported (h)" in t  # the operated eye is known
