"""A recording that starts on a breathing head, with an off-head spell and a re-taping the
registry does not list: still periods on the head, the spell and the new mount found."""

from __future__ import annotations

import warnings

import numpy as np
import pandas as pd
import pytest
from conftest import simulated_folder
from scipy.spatial.transform import Rotation

SURGERY = "2026-03-02 20:00:00"


@pytest.fixture(scope="module")
def living(tmp_path_factory):
    from eits.config import load_registry
    from eits.pipeline import process
    from eits.simulate import PatientParams, Truth

    root = tmp_path_factory.mktemp("living")
    p = PatientParams(duration_h=3.0, start=SURGERY, pre_surgery_h=0.3, surgery_min=30.0,
                      removal_h=3.0, off_head_spells=((1.2, 0.5, "warm pillow"),),
                      remount_bed_calibration=False, breath_amp_deg=0.15, breath_hz=0.25)
    reg = load_registry(simulated_folder(root, p, seed=9, device=4322))
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        res = process("p", registry=reg, cache=False, progress=False)
        ep = res.posture()
    truth = Truth.load(root / "data" / "raw" / "p.truth.npz")
    return res, ep, truth, [str(c.message) for c in caught]


def test_still_periods_are_found_on_the_breathing_head(living):
    res, _, truth, _ = living
    assert truth.mount_index[0] == 0  # taped on before the recording started: no table
    mid = 0.5 * (res.periods["t_start_s"] + res.periods["t_end_s"]).to_numpy()
    on_head = truth.status_at(mid) == "worn"
    assert on_head.sum() >= 10
    assert res.periods["duration_s"].to_numpy()[on_head].sum() > 1800


def test_the_unlisted_spell_is_found_and_starts_a_new_mount(living):
    res, ep, truth, msgs = living
    st = truth.states()
    off = st[st.status == "off head"].iloc[0]
    t_off = pd.Timestamp(off.t_start_s, unit="s"), pd.Timestamp(off.t_end_s, unit="s")
    spells = ep.spells[ep.spells.source == "detected"]
    assert len(spells) == 1
    sp = spells.iloc[0]
    # off-head time counted as worn: at most 5 min of the 30 min spell
    missed = (max(sp.start, t_off[0]) - t_off[0]) + (t_off[1] - min(sp.end, t_off[1]))
    assert missed <= pd.Timedelta(minutes=5)
    mounts = res.alignment["mounts"]
    assert len(mounts) == 2 and res.alignment["remounts_after_spells_s"]
    t0 = float(truth.t0_epoch_s)
    assert abs(mounts[1]["start_s"] - (off.t_end_s - t0)) < 600
    # no bed calibration after it: the mount is estimated from the dominant still posture
    # taken as supine, so its head z axis (what tilt from supine depends on) is off by the
    # head's own tilt in that posture (the simulator draws 3 and 2 deg sd about x and y)
    assert mounts[1]["method"] == "estimated from the stretch"
    z = [Rotation.from_quat(q, scalar_first=True).inv().apply([0, 0, 1.0])
         for q in (mounts[1]["q_mount"], truth.mounts[1])]
    assert np.degrees(np.arccos(np.clip(z[0] @ z[1], -1, 1))) < 6.0
    assert any("after a detected off-head spell" in m for m in res.warnings)
