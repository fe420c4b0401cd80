"""The off-head rule on its cues (eits.wear): stillness alone never excludes."""

from __future__ import annotations

import warnings

import numpy as np
import pandas as pd
import pytest

from eits.wear import WearParams, WearWarning, wear_status

SURGERY = pd.Timestamp("2026-03-02 21:00:00")
REMOVAL = SURGERY + pd.Timedelta(hours=6)


def table(micro=None, temp=None, still=(2.0, 4.0), up=(0.0, 0.0, 1.0)):
    """6 h of 1 s epochs after surgery, moving except a still stretch ``still`` (hours);
    ``micro``/``temp``: the micro-motion R and temperature in that stretch (None: a living
    head's R of 40, skin 33.5 degC)."""
    rng = np.random.default_rng(0)
    n = 6 * 3600
    h = np.arange(n) / 3600
    s = (h >= still[0]) & (h < still[1])
    speed = np.where(s, 0.3 + rng.normal(0, 0.002, n), np.abs(rng.normal(3, 1.5, n)))
    r = np.full(n, 40.0)
    t = np.full(n, 33.5)
    if micro is not None:
        r[s] = micro
    if temp is not None:
        t[s] = temp
    u = np.tile([0.0, 0.0, 1.0], (n, 1))
    u[s] = np.asarray(up) / np.linalg.norm(up)
    df = pd.DataFrame({"t_s": (SURGERY - pd.Timestamp(0)).total_seconds() + np.arange(n),
                       "up_x": u[:, 0], "up_y": u[:, 1], "up_z": u[:, 2], "speed_dps": speed,
                       "valid": True, "temp_c": t, "micro_gyr_breath": r,
                       "micro_gyr_pulse": r / 4})
    df.attrs["epoch_s"] = 1.0
    return df


def status(df, **kw):
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        wr = wear_status(df, SURGERY, removed=REMOVAL, **kw)
    return wr, [str(c.message) for c in caught if issubclass(c.category, WearWarning)]


def test_still_supine_sleep_with_breathing_is_worn_and_not_flagged():
    wr, msgs = status(table(micro=12.0))  # 2 h still, faint breathing, skin temperature
    assert (wr.status == "worn").all() and not len(wr.spells) and not len(wr.review)
    assert not msgs


def test_no_micro_motion_is_off_the_head_even_warm():
    wr, _ = status(table(micro=2.0))  # a warm pillow: skin temperature, noise only
    off = wr.status == "off head"
    assert off.sum() == pytest.approx(2 * 3600, abs=120)
    assert len(wr.spells) == 1 and "no micro-motion" in wr.spells.reason.iloc[0]


def test_weak_micro_motion_needs_a_second_cue():
    wr, msgs = status(table(micro=5.0))  # weak, warm, head up: counted, flagged
    assert (wr.status == "worn").all()
    assert len(wr.review) == 1 and wr.review.duration_min.iloc[0] == pytest.approx(120, abs=2)
    assert any("mixed evidence" in m for m in msgs)
    wr, _ = status(table(micro=5.0, temp=24.0))  # weak and cold: off the head
    assert (wr.status == "off head").sum() > 7000 and "cold" in wr.spells.reason.iloc[0]
    wr, _ = status(table(micro=5.0, up=(0.0, -1.0, 0.2)))  # weak and head down
    assert "head down" in wr.spells.reason.iloc[0]


def test_a_living_head_that_reads_cold_is_worn_but_flagged():
    wr, _ = status(table(micro=40.0, temp=24.0))
    assert (wr.status == "worn").all() and "living head" in wr.review.reason.iloc[0]


def test_a_single_noisy_window_does_not_split_a_spell():
    df = table(micro=2.0)
    i = int(3 * 3600)
    df.loc[i:i + 14, "micro_gyr_breath"] = 9.0  # one 15 s window over the threshold
    wr, _ = status(df)
    assert len(wr.spells) == 1


def test_the_registry_settles_a_flagged_stretch():
    a, b = SURGERY + pd.Timedelta(hours=2), SURGERY + pd.Timedelta(hours=4)
    wr, msgs = status(table(micro=5.0), off_head=[(a, b)])
    assert not len(wr.review) and not any("mixed evidence" in m for m in msgs)
    assert list(wr.spells.source) == ["registry"]


def test_without_micro_motion_columns_long_stillness_is_flagged_not_excluded():
    df = table().drop(columns=["micro_gyr_breath", "micro_gyr_pulse"])
    wr, _ = status(df)
    assert (wr.status == "worn").all() and len(wr.review) == 1
    assert "not measured" in wr.review.reason.iloc[0]
    assert WearParams().review_unmeasured_s <= 2 * 3600
