"""Posture geometry and figures on known inputs."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from eits import posture
from eits.orientation import from_rotvec, qconj, rotate


def up_of(rotvec_deg):
    """Upward direction in head coordinates for a head rotated from supine."""
    q = from_rotvec(np.radians(np.atleast_2d(rotvec_deg)))
    return rotate(qconj(q), [0, 0, 1.0])


def test_tilt_direction_and_thesis_form_agree_for_pure_rotations():
    for rv, direction, label in [([0, 60, 0], 0, "left ear down"), ([0, -60, 0], 180, "right"),
                                 ([40, 0, 0], -90, "chin down"), ([-40, 0, 0], 90, "chin up")]:
        up = up_of(rv)
        q = from_rotvec(np.radians(np.atleast_2d(rv)))
        zref = rotate(q, [0, 0, 1.0])
        assert posture.tilt_deg(up)[0] == pytest.approx(np.linalg.norm(rv)), label
        d = posture.direction_deg(up)[0]
        assert np.isclose((d - direction + 180) % 360 - 180, 0, atol=1e-9), label
        assert np.isclose((posture.thesis_direction_deg(zref)[0] - d + 180) % 360 - 180, 0,
                          atol=1e-9), label


def test_direction_range_is_half_open():
    d = posture.direction_deg(np.array([[1.0, 0.0, 0.0], [1.0, -0.0, 0.0], [0.0, 1.0, 0.0]]))
    assert d.tolist() == [180.0, 180.0, -90.0]


def test_gravity_form_ignores_heading_thesis_form_does_not():
    tilt = from_rotvec(np.radians([[0, 50, 0]]))
    heading = from_rotvec(np.radians([[0, 0, 90]]))
    from eits.orientation import qmul

    q = qmul(heading, tilt)  # the same tilt after the bed was turned by 90 deg
    up = rotate(qconj(q), [0, 0, 1.0])
    assert posture.direction_deg(up)[0] == pytest.approx(0, abs=1e-9)
    assert posture.thesis_direction_deg(rotate(q, [0, 0, 1.0]))[0] == pytest.approx(90, abs=1e-9)


def test_categories():
    ups = np.vstack([up_of(v) for v in ([0, 0, 0], [0, 80, 0], [0, -80, 0], [0, 175, 0],
                                        [90, 0, 0], [-100, 0, 0])])
    assert [posture.CATEGORIES[c] for c in posture.categories(ups)] == \
        ["supine", "left side", "right side", "prone", "upright", "head down"]


def test_graft_quadrant_depends_on_the_eye():
    chin_down = up_of([40, 0, 0])  # sitting up: the bubble goes superior, inferior unsupported
    left_down = up_of([0, 60, 0])
    q = posture.QUADRANTS
    assert q[posture.graft_quadrant(chin_down, "right")[0]] == "inferior"
    assert q[posture.graft_quadrant(chin_down, "left")[0]] == "inferior"
    # left ear down: the patient's left is lowest: nasal for the right eye, temporal for the left
    assert q[posture.graft_quadrant(left_down, "right")[0]] == "nasal"
    assert q[posture.graft_quadrant(left_down, "left")[0]] == "temporal"


def test_sectors_are_centred_on_the_axes():
    h = posture.sector_histogram(np.array([0.0, 89.0, 91.0, 180.0, -15.1, 14.9]),
                                 np.array([10.0, 45, 70, 120, 5, 5]))
    assert h.shape == (4, 12)
    assert h[0, 0] == 2 and h[0, 11] == 1  # 14.9 in sector 0, -15.1 in the last
    assert h[1, 3] == 1 and h[2, 3] == 1 and h[3, 6] == 1
    assert posture.histogram_difference(h, h) == 0
    other = np.zeros_like(h)
    other[0, 0] = h.sum()
    assert posture.histogram_difference(h, other) == pytest.approx(4 / 6)


def synthetic_table(hours=24, start="2026-03-02 11:30:00"):
    """A worn day: supine with breathing-sized micro-motion at skin temperature."""
    n = int(hours * 3600)
    rng = np.random.default_rng(1)
    up = np.tile([0.0, 0.0, 1.0], (n, 1))
    up[3600:3600 + 1200] = up_of([90, 0, 0])[0]  # 20 min upright in hour 1
    up[7200:7200 + 90] = up_of([0, 45, 0])[0]  # a 90 s turn to the left
    up[7400:7400 + 30] = up_of([0, 45, 0])[0]  # a 30 s one (not an episode)
    t0 = (pd.Timestamp(start) - pd.Timestamp("1970-01-01")).total_seconds()
    df = pd.DataFrame({"t_s": t0 + np.arange(n), "up_x": up[:, 0], "up_y": up[:, 1],
                       "up_z": up[:, 2], "zref_x": -up[:, 0], "zref_y": -up[:, 1],
                       "zref_z": up[:, 2], "speed_dps": np.abs(rng.normal(0.4, 0.2, n)),
                       "valid": True, "temp_c": 33.0})
    return df


def synthetic_epochs(hours=24, start="2026-03-02 11:30:00", table=None, **kw):
    df = synthetic_table(hours, start) if table is None else table
    kw.setdefault("removed", pd.Timestamp(start) + pd.Timedelta(hours=24))
    return posture.Epochs.from_table(df, start, eye="right", **kw)


def test_the_rest_window_is_named_by_what_it_covers():
    """The window after the first hours runs to the removal: 'hours 3-24' for a day's
    wear as in the thesis, 'hours 3-50' when the sensor came off at 50 h (not a name that
    says 24 h over two days)."""
    start = "2026-03-02 11:30:00"
    two = synthetic_epochs(hours=52, removed=pd.Timestamp(start) + pd.Timedelta(hours=50))
    assert two.rest_window == "hours 3-50"
    comp = posture.compliance(two)
    assert "hours 3-50" in comp.index and "hours 3-24" not in comp.index
    rest = posture.windows(two)["hours 3-50"]
    h = two.df["hours_since_surgery"].to_numpy()
    assert rest.sum() > 0 and h[rest].max() > 49 and h[rest].min() >= 3
    assert posture.summary(two)["compliance_rest_pct"] == comp.loc["hours 3-50",
                                                                   "within_30_deg_pct"]
    assert synthetic_epochs().rest_window == "hours 3-24"


def test_compliance_episodes_hourly_and_summary():
    ep = synthetic_epochs()
    comp = posture.compliance(ep)
    total_out = 1200 + 90 + 30
    assert comp.loc["all", "within_30_deg_pct"] == pytest.approx(100 * (1 - total_out / 86400))
    assert comp.loc["first 3 h", "within_30_deg_pct"] == pytest.approx(
        100 * (1 - total_out / 10800))
    assert comp.loc["hours 3-24", "within_30_deg_pct"] == 100
    eps = posture.episodes(ep)
    assert len(eps) == 2 and eps.duration_min.tolist() == [20.0, 1.5]
    hr = posture.hourly(ep)
    assert hr.loc[1, "upright_min"] == 20 and hr.loc[1, "upright_flag"]
    assert not hr.loc[0, "upright_flag"]
    s = posture.summary(ep)
    assert s["episodes"] == 2 and s["upright_hours_flagged"] == 1
    assert s["compliance_night_pct"] == 100  # 23:00-07:00 all supine
    cat = posture.category_time(ep)
    assert cat.loc["upright", "hours"] == pytest.approx(1200 / 3600)
    g = posture.graft_time(ep)
    assert g.loc["inferior unsupported", "hours"] == pytest.approx(1200 / 3600)
    assert g.loc["nasal unsupported", "hours"] == pytest.approx(120 / 3600)


def test_the_hourly_night_is_the_night_window():
    # surgery ends at 11:30: the hours since surgery straddle 23:00 and 07:00
    ep = synthetic_epochs()
    hr = posture.hourly(ep).set_index("hour")
    night_h = posture.compliance(ep).loc["night", "worn_h"]
    assert night_h == pytest.approx(8.0)
    assert hr["night_min"].sum() / 60 == pytest.approx(night_h)
    assert hr.loc[[11, 19], "night_min"].tolist() == [30.0, 30.0]  # the edges, in part
    assert (hr.loc[12:18, "night_min"] == 60).all() and hr.loc[20, "night_min"] == 0


def test_episodes_are_numbered_by_start_with_their_direction():
    eps = posture.episodes(synthetic_epochs())
    assert eps["episode"].tolist() == [1, 2]
    # 20 min upright (chin down on the sector plots), then the turn to the left
    assert eps["direction"].tolist() == ["chin down", "left ear down"]


def test_off_head_and_immobility():
    df = synthetic_table(hours=2)
    df.loc[:1799, "temp_c"] = 23.0  # 30 min still at room temperature
    df.loc[:1799, "speed_dps"] = 0.15  # gyroscope noise only
    ep = synthetic_epochs(table=df)
    oh = posture.off_head(ep)
    assert len(oh) == 1 and oh.duration_min.iloc[0] == pytest.approx(30, abs=0.5)
    assert oh.source.iloc[0] == "detected" and "cold" in oh.reason.iloc[0]
    assert not ep.df.included[:1800].any() and ep.df.included[1810:].all()  # edge within 10 s
    imm = posture.immobility_bouts(ep)
    assert imm.duration_min.iloc[0] == pytest.approx(30, abs=0.2)  # worn, supine, still, until upright
    assert posture.movement(ep)["position_shifts_per_h"] > 0
