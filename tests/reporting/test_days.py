"""Day by day over the whole wear (issue 24): a simulated patient of 30 h whose recording
stops on day 2 of a 3-day regimen. The index answers "which days and hours met the
regimen" before its first section, page 04 shows each day, and the study table has a
column per day; unrecorded time is counted neither way."""

from __future__ import annotations

import re
import warnings

import matplotlib

matplotlib.use("Agg")

import pandas as pd  # noqa: E402
import pytest  # noqa: E402
from conftest import simulated_folder, soup  # noqa: E402

from eits import regimen  # noqa: E402

REGIMEN = "regimen = { supine_days = 3, upright_allowance_min_per_hour = 10 }"


@pytest.fixture(scope="module")
def wear(tmp_path_factory):
    """The patient processed, its index built and its page 04 run (no comparison: these
    pages read the processing only)."""
    from eits import pipeline
    from eits.config import load_registry
    from eits.reporting.index import build_index
    from eits.reporting.runner import run_notebook
    from eits.simulate import PatientParams

    root = tmp_path_factory.mktemp("days")
    path = simulated_folder(root, PatientParams(duration_h=30.0, fs_hz=25.0,
                                                start="2026-03-02 11:30:00"),
                            seed=11, entry=REGIMEN)
    reg = load_registry(path)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        res = pipeline.process("p", registry=reg)
    out = root / "reports"
    out.mkdir()
    run_notebook("04_head_posture", {"patient": "p", "key": res.key, "registry": str(path)},
                 out / "04_head_posture.html")
    index = build_index(res, res.summary(), {"Head posture": "04_head_posture.html"}, 1.0)
    ep = res.posture()
    days = regimen.days_table(ep, res.regimen())
    return {"res": res, "reg": reg, "index": index, "days": days, "out": out,
            "page04": (out / "04_head_posture.html").read_text()}


def test_the_index_answers_which_days_and_hours_met_before_its_first_section(wear):
    page = soup(wear["index"])
    block = page.find("section", class_="days")
    assert block is not None
    first = page.find("h2")
    assert first.get_text() == "Where the head pointed"
    assert block in first.find_all_previous("section")  # above the first section
    text = " ".join(block.get_text(" ").split())
    days = wear["days"]
    assert list(days["day"]) == [1, 2, 3]
    for r in days.itertuples():  # one entry per day, its hours met of 24
        assert re.search(rf"\bday {r.day} met {r.hours_met}/24 h", text, re.I), (r.day, text)
    assert days.loc[2, "hours_not_recorded"] == 24  # day 3: nothing recorded, not counted
    assert "day 3 met 0/24 h (24 not recorded)" in text
    s = wear["res"].summary()
    assert s["regimen_recorded_pct"] < 45  # 30 h of 72
    assert f"of the prescribed 3 d ({s['regimen_recorded_pct']:.0f} %)" in text
    assert "not counted" in text
    img = block.find("img")
    assert img["src"].startswith("data:image/png;base64,")
    assert "day 1 met" in img["alt"].lower() and "not recorded" in img["alt"]
    assert page.find("h2", string=re.compile("Tilt over the whole wear"))


def test_page_04_shows_every_day_and_hour_of_the_wear(wear):
    page = soup(wear["page04"])
    head = page.find(lambda t: t.name == "h2" and t.get_text().startswith("Day by day"))
    table = head.find_next("table")
    rows = [tr.find(["th", "td"]).get_text(strip=True) for tr in table.find_all("tr")[1:]]
    assert rows == ["day 1", "night 1", "day 2", "night 2", "day 3", "night 3"]
    alts = [img.get("alt", "") for img in page.find_all("img")]
    for day in (1, 2):  # the hourly sector plots: day 2's hours too, titled by day
        assert any(a.startswith(f"Day {day} of wear") for a in alts), alts
    assert not any(a.startswith("Day 3 of wear") for a in alts)  # nothing recorded
    hourly = page.find(lambda t: t.name == "h2" and t.get_text().startswith("Hour by hour"))
    cells = [tr.find_all(["th", "td"]) for tr in hourly.find_next("table").find_all("tr")]
    assert [c.get_text(strip=True) for c in cells[-1][:2]] == ["29-30", "2"]  # hour 29
    assert len(cells) - 1 == 30  # every hour worn, none cut from the middle


def test_the_study_table_has_a_column_per_day_and_the_page_a_day_table(wear):
    from eits.study import page, page_tables
    from eits.study.table import patients_table

    t = patients_table(wear["reg"], wear["out"], keys={"p": wear["res"].key})
    days = wear["days"]
    for r in days.itertuples():
        got = t.loc[0, f"day_{r.day}_within_regimen_pct"]
        if pd.isna(r.within_regimen_pct):
            assert pd.isna(got)  # day 3: nothing recorded, no share
        else:
            assert got == pytest.approx(r.within_regimen_pct)
        assert t.loc[0, f"day_{r.day}_hours_met"] == r.hours_met
    assert t.loc[0, "wear_days"] == 2
    cols = list(t.columns)
    assert cols.index("day_1_hours_met") < cols.index("day_2_within_regimen_pct")
    cohort = page.cohort_days(t)
    assert list(cohort.index) == [1, 2, 3] and list(cohort["patients"]) == [1, 1, 0]
    daily = page_tables.daily_table(t)
    assert "day 2 (%)" in daily.frame.columns and "day 2 (h met)" not in daily.frame.columns
    hours = page_tables.daily_table(t, "hours_met")
    assert hours.name == "daily_hours" and "day 2 (h met)" in hours.frame.columns
    fig = page.fig_days(t, cohort)
    assert len(fig.axes[0].get_xticklabels()) == 3
