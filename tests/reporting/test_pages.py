"""Report pages a clinician reads: the index (sector plot, graft table, longest deviations,
facts), "simulated" on every page of a simulated recording, no absolute path, a print
stylesheet; the figures' shared colour scales, the fitted timeline and one legend for the
eq. 6 panels; the wording helpers."""

from __future__ import annotations

import re

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402
import pytest  # noqa: E402
from conftest import assert_titled_in_a_language_with_alt_text, soup  # noqa: E402

from eits import plots, posture, wording  # noqa: E402

PAGES = ("index", "02_stationary_periods", "03_drift_correction", "04_head_posture")
#: The report's own timings (``build_patient_report(timings=)``) of the fixture's run.
TIMINGS: dict = {}


@pytest.fixture(scope="module")
def report(project):
    from eits.reporting import build_patient_report

    out = build_patient_report("p01", project / "reports-pages", timings=TIMINGS)
    return out, {p: (out / f"{p}.html").read_text() for p in PAGES}


def test_every_page_names_the_patient_and_itself_has_a_language_and_alt_text(report):
    from eits.reporting import TITLES

    _, pages = report
    for name, html in pages.items():
        assert_titled_in_a_language_with_alt_text(
            html, "p01", TITLES.get(name, "report index"))


def test_no_table_has_a_second_header_row_for_its_index(report):
    _, pages = report
    for name, html in pages.items():
        for head in soup(html).find_all("thead"):
            rows = head.find_all("tr")
            assert len(rows) == 1, (name, [r.get_text(" ", strip=True) for r in rows])


def _episode_rows(table) -> dict[int, tuple[str, float]]:
    """episode id -> (start clock text, duration in min) of an episode table."""
    head = [c.get_text(strip=True) for c in table.find("tr").find_all(["th", "td"])]
    start, dur = head.index("start (clock)"), head.index("duration (min)")
    out = {}
    for tr in table.find_all("tr")[1:]:
        cells = [c.get_text(strip=True) for c in tr.find_all(["th", "td"])]
        if cells[0].isdigit():  # (not a header row)
            out[int(cells[0])] = (cells[start], float(cells[dur]))
    return out


def test_an_episode_has_one_id_on_the_index_page_04_and_in_episodes_csv(report):
    out, pages = report
    def table_after(html, heading):
        h = soup(html).find(lambda t: t.name in ("h2", "h3") and heading in t.get_text())
        return h.find_next("table")

    index = _episode_rows(table_after(pages["index"], "When it strayed"))
    page4 = _episode_rows(table_after(pages["04_head_posture"], "Deviation episodes"))
    assert len(index) > 1 and set(index) <= set(page4)
    assert list(index) != sorted(index)  # the index lists the longest, not the first
    for k, (start, dur) in index.items():
        assert page4[k] == (start, dur), k
    csv = pd.read_csv(out / "episodes.csv").set_index("episode")
    assert set(csv.index) == set(page4)
    for k, (start, dur) in index.items():
        assert pd.Timestamp(csv.loc[k, "start"]).strftime("%d %b %H:%M:%S") == start, k
        assert round(csv.loc[k, "duration_min"], 1) == dur, k


def test_graft_quadrants_of_epochs_csv_add_up_to_the_index(report):
    out, pages = report
    e = pd.read_csv(out / "epochs.csv")
    counted = e[e["included"] == 1]
    rows = {}
    for tr in soup(pages["index"]).find(string=re.compile("graft unsupported")).find_parent(
            "table").find_all("tr")[1:]:
        cells = [c.get_text(strip=True) for c in tr.find_all(["th", "td"])]
        rows[cells[0]] = float(cells[2])
    for q in ("superior", "nasal", "inferior", "temporal"):
        hours = (counted["graft_quadrant"] == q).sum() / 3600  # 1 s epochs
        assert round(hours, 2) == pytest.approx(rows[f"{q} graft unsupported"]), q


def test_the_index_summary_json_and_eits_report_give_one_run_time(report):
    import json

    out, pages = report
    s = json.loads((out / "summary.json").read_text())
    shown = soup(pages["index"]).find("th", string="report run time").find_next("td")
    assert shown.get_text(strip=True) == f"{s['report_s']:.1f} s"
    assert TIMINGS["total"] == pytest.approx(s["report_s"], abs=1e-9)


@pytest.fixture(scope="module")
def p01(project):
    from eits import pipeline

    res = pipeline.process("p01")
    return res, res.posture()


def test_index_has_the_sector_plot_graft_table_and_deviations(report):
    _, pages = report
    index = pages["index"]
    assert re.search(r'<img alt="sector plot[^"]*" src="data:image/png;base64,', index)
    for text in ("Where the head pointed", "Graft support, left eye", "graft quadrant",
                 "superior graft unsupported", "when the head is tilted", "When it strayed",
                 "hours since surgery", "largest tilt (deg)", "end of surgery",
                 "sensor removed", "operated eye", "../sensors/4321.html",
                 "Tilt over 24 hours", "Provenance"):
        assert text in index, text
    text = re.sub(r"data:image/png;base64,[A-Za-z0-9+/=]+", "", index)
    assert not re.search(r">\s*(True|False)\s*<", text)  # no True/False cells
    assert "[0, 0, 0]" not in text
    # p01 has no sensor_removed: the page says where the removal time comes from
    assert re.search(r"NOT in the registry: assumed at the end of surgery \+ 24 h|detected",
                     text)


def test_a_one_day_report_keeps_its_sections_and_has_no_day_rows(report):
    _, pages = report
    index, page04 = soup(pages["index"]), soup(pages["04_head_posture"])
    assert index.find("section", class_="days") is None  # one day: the headline says it
    for h in ("Compliance: % of worn time within each angle of supine", "Tilt over the wear",
              "Sector plots (gravity form)", "Hour by hour", "Graft support"):
        assert page04.find(lambda t, h=h: t.name == "h2" and t.get_text().startswith(h)), h
    assert "One day of wear" in page04.get_text()
    alts = [img.get("alt", "") for img in page04.find_all("img")]
    assert not any(a.startswith("Day 1 of wear") for a in alts)  # no day titles for one


def test_every_page_of_a_simulated_recording_says_simulated(report):
    _, pages = report
    for name, html in pages.items():
        assert "SIMULATED recording" in html, name
    assert "(simulated)" in pages["index"]


def test_no_absolute_path_and_a_print_stylesheet_on_every_page(report, project):
    from eits.reporting import REPO_ROOT, print_css

    _, pages = report
    for name, html in pages.items():
        assert str(project) not in html, name
        assert str(REPO_ROOT) not in html, name
        assert print_css() in html, name


def test_page_03_has_the_thesis_figures_and_page_04_the_gravity_form(report):
    _, pages = report
    p03, p04 = pages["03_drift_correction"], pages["04_head_posture"]
    for text in ("thesis figs. 14-16", "Bench recording <code>b01</code>", "Table 1 (b01)",
                 "Table 2 (b01)", "thesis figs. 5, 10-12", "reference period"):
        assert text in p03, text
    # the thesis form's sector plots are on page 03 only: page 04's are the gravity form's
    assert "thesis form" in p03 and "Sector plots (gravity form)" in p04
    assert p04.count("data:image/png") > 3
    assert "supine (face up)" in p04 and "defined as" in p04


def test_rmse_legend_lists_exactly_the_plotted_models():
    models = ["raw", "calibrated", "linear_regression", "linear_interp", "nmni", "temperature",
              "temperature_interp"]
    rows = []
    for m in models:
        for scoring in ("in-sample", "out-of-sample"):
            if m == "raw" and scoring == "out-of-sample":
                continue  # the raw recording is scored in sample only (7 vs 6 models)
            for k in range(3):
                rows.append({"model": m, "scoring": scoring, "period": str(k),
                             "t_start_s": 3600.0 * k, "sum_deg": 1.0 + k + len(m)})
    fig = plots.rmse_vs_time(pd.DataFrame(rows))
    drawn = {}
    for ax in fig.axes:
        for line in ax.get_lines():
            drawn.setdefault(line.get_label(), set()).add(matplotlib.colors.to_hex(
                line.get_color()))
    assert len(fig.legends) == 1 and all(ax.get_legend() is None for ax in fig.axes)
    leg = fig.legends[0]
    labels = [t.get_text() for t in leg.get_texts()]
    assert labels == models and set(drawn) == set(models)
    for text, handle in zip(labels, leg.legend_handles, strict=True):
        assert drawn[text] == {matplotlib.colors.to_hex(handle.get_color())}, text
    plt.close(fig)


def test_sector_grid_shares_one_colour_scale():
    # panel A: every epoch in one cell (100 %); panel B: split over two cells (50 % each),
    # beyond the central cell (30 deg), which is not on the colour scale
    a_dir, a_tilt = np.zeros(100), np.full(100, 45.0)
    b_dir, b_tilt = np.r_[np.zeros(50), np.full(50, 90.0)], np.full(100, 45.0)
    fig = plots.sector_grid([("A", a_dir, a_tilt), ("B", b_dir, b_tilt)], ncols=2)
    assert fig.eits_vmax_pct == pytest.approx(100.0)
    cmap = plt.get_cmap("viridis")
    polar = [ax for ax in fig.axes if ax.name == "polar"]
    colours_b = {tuple(np.round(p.get_facecolor(), 6)) for p in polar[1].patches}
    assert tuple(np.round(cmap(0.5), 6)) in colours_b
    assert tuple(np.round(cmap(1.0), 6)) not in colours_b  # B is not scaled to its own max
    titles = [ax.get_title() for ax in polar]
    assert titles == ["A", "B"]
    plt.close(fig)


def test_sector_multiples_titles_and_scale(p01):
    _, ep = p01
    from eits.posture import sector_histogram, windows

    hours = [w for w in windows(ep, hours=True) if w.startswith("hour ")]
    fig = plots.sector_multiples(ep, hours)
    # the scale's top: the largest cell beyond the central one (30 deg) of any hour
    top = max(100 * sector_histogram(ep.window(w)["direction_deg"], ep.window(w)["tilt_deg"]
                                     )[1:].max() / max(len(ep.window(w)), 1) for w in hours)
    assert fig.eits_vmax_pct == pytest.approx(top)
    titles = [ax.get_title() for ax in fig.axes if ax.name == "polar"]
    assert titles[0].startswith("hour 0 (22:40)") and "worn" in titles[0]
    plt.close(fig)


def test_timeline_fits_the_data_and_labels_bands_and_statuses(p01):
    _, ep = p01
    fig = plots.tilt_timeline(ep)
    ax = fig.axes[0]
    tilt = ep.df.loc[ep.df["included"], "tilt_deg"]
    lo, hi = ax.get_ylim()
    assert lo == 0 and tilt.max() <= hi <= max(35.0, tilt.max() + 20)
    labels = [t.get_text() for t in fig.legends[0].get_texts()]
    assert "< 15 deg" in labels and "15-30 deg" in labels
    assert "tilt from supine" in labels
    assert ax.get_xlabel() == "hours since the end of surgery"
    plt.close(fig)


def test_time_axis_never_shows_seconds():
    h, label, div = plots.time_axis(np.array([1000.0, 1000.0 + 86400]), 1000.0 - 3600,
                                    "the end of surgery")
    assert label == "hours since the end of surgery" and div == 3600
    assert h.tolist() == [1.0, 25.0]
    m, label, _ = plots.time_axis(np.array([0.0, 600.0]))
    assert label == "minutes from the start" and m.tolist() == [0.0, 10.0]


def test_sector_reading_matches_the_figures(p01):
    _, ep = p01
    from eits.posture import compliance

    text = wording.sector_reading(ep)
    pct = compliance(ep).loc["all", "within_30_deg_pct"]
    assert f"within 30 deg of supine {pct:.0f} %" in text or \
        f"within 30 deg of supine {pct:.1f} %" in text
    assert text.endswith(".")


def test_graft_table_names_the_tilt_for_each_eye(p01):
    _, ep = p01
    left = wording.graft_table(ep, eye="left")
    assert left.loc["nasal graft unsupported", "when the head is tilted"].startswith(
        "right ear down")
    assert left.loc["inferior graft unsupported", "when the head is tilted"].startswith(
        "chin down")
    assert left["% of worn time"].sum() == pytest.approx(100.0, abs=0.3)
    assert list(left.columns) == ["when the head is tilted", "time (h)", "% of worn time"]


def test_hourly_and_episode_tables_have_human_cells(p01):
    _, ep = p01
    hr = wording.hourly_table(ep)
    assert hr.index[0] == "0-1" and hr.index.name == "hours since surgery"
    assert hr["night (min)"].between(0, 60).all()
    assert not any(hr[c].dtype == bool for c in hr.columns)
    eps = wording.episodes_table(ep, longest=3)
    assert len(eps) <= 3 and eps.index.name == "episode"
    assert list(eps["duration (min)"]) == sorted(eps["duration (min)"], reverse=True)
    ids = posture.episodes(ep).set_index("episode")["duration_min"].round(1)
    assert (ids.loc[eps.index] == eps["duration (min)"]).all()  # each keeps its id


def test_simulated_note_only_for_simulated_entries():
    class Entry:
        truth = None

    assert wording.simulated_note(Entry()) == "" and not wording.is_simulated(Entry())
    Entry.truth = "data/raw/x.truth.npz"
    assert "SIMULATED" in wording.simulated_note(Entry())


def test_benches_side_by_side_pairs_the_same_axis():
    a = pd.DataFrame({"start (h from the start)": [0, 1], "alpha x (deg/s)": [1.0, 2.0],
                      "alpha y (deg/s)": [3.0, 4.0]}, index=pd.RangeIndex(1, 3))
    b = a.iloc[:1] * 10
    out = wording.benches_side_by_side({"b7": a, "b8": b})
    assert list(out.columns) == ["alpha x (deg/s) [b7]", "alpha x (deg/s) [b8]",
                                 "alpha y (deg/s) [b7]", "alpha y (deg/s) [b8]"]
    assert np.isnan(out.loc[2, "alpha x (deg/s) [b8]"])


def test_bench_figures_cached_and_per_reference_period(project):
    from eits import compare

    f = compare.bench_figures("b01")
    assert list(f["euler"])[:3] == ["raw", "calibrated", "linear regression"]
    n = len(f["t_s"])
    assert all(e.shape == (n, 3) for e in f["euler"].values())
    assert np.nanmax(np.abs(np.diff(f["t_s"]))) == pytest.approx(1.0, abs=0.05)  # 1 Hz
    assert list(f["alpha"].index) == [1, 2] and f["alpha"].index.name == "reference period"
    again = compare.bench_figures("b01")
    pd.testing.assert_frame_equal(f["alpha"], again["alpha"])


def test_page_04_reads_the_rest_without_repeating_the_share(p01):
    _, ep = p01
    text = wording.sector_reading(ep, share=False)
    assert text.startswith(("Beyond 30 deg the head was mostly tilted", "The head never"))
    assert "within 30 deg of supine" not in text
    g = wording.graft_table(ep, eye="left", supported_row=False)
    assert list(g.index) == [f"{q} graft unsupported" for q in
                             ("superior", "nasal", "inferior", "temporal")]
