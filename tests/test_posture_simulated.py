"""The worn window on simulated days through the real chain (align, still periods, drift,
Madgwick, epochs): off-head spells found, edges within 2 min, no false spell."""

from __future__ import annotations

import dataclasses
import warnings

import numpy as np
import pandas as pd
import pytest

from eits import drift, posture
from eits.epochs import epoch_table, truth_epochs
from eits.frames import FrameParams, bed_alignment, to_head_frame
from eits.orientation.madgwick import madgwick_recording
from eits.simulate import PatientParams, simulate_patient
from eits.stationary import detect

HAS_DAY = {"pre_surgery_h", "removal_h", "off_head_spells"} <= {
    f.name for f in dataclasses.fields(PatientParams)}


def chain_epochs(params, seed):
    sim = simulate_patient(params, seed=seed)
    rec = sim.recording
    pre_s = getattr(params, "pre_surgery_h", 0.0) * 3600
    q_mount, _ = bed_alignment(rec, FrameParams(), still_s=(pre_s + 2, pre_s + 40),
                               nod_s=(pre_s + 45, pre_s + 60))
    rec = to_head_frame(rec, q_mount)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        rec = drift.correct(rec, drift.fit("temperature_interp", rec, detect(rec)))
    q = madgwick_recording(rec.acc_g, rec.gyr_dps, rec.t_s, rec.segments, 0.033,
                           out_dtype=np.float32)
    df = epoch_table(rec, q, 1.0)
    tr = truth_epochs(sim.truth, df["t_s"].iloc[0], len(df))
    return df, tr


def runs(mask):
    m = np.concatenate([[0], mask.astype(int), [0]])
    e = np.flatnonzero(np.diff(m))
    return list(zip(e[::2], e[1::2], strict=True))


@pytest.mark.skipif(not HAS_DAY, reason="the simulator has no pre-surgery/removal/off-head days")
def test_simulated_day_spells_edges_and_windows():
    p = PatientParams(duration_h=3, fs_hz=50.0, pre_surgery_h=0.5, removal_h=3.0,
                      after_removal_h=0.5, off_head_spells=((1.0, 0.25), (2.0, 1 / 6)))
    df, tr = chain_epochs(p, seed=3)
    surgery_end = pd.Timestamp(p.start)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # registry removal: no assumption to warn about
        ep = posture.Epochs.from_table(df, surgery_end,
                                       removed=surgery_end + pd.Timedelta(hours=3))
    true = tr["true_status"].to_numpy()
    ours = ep.df["status"].astype(str).to_numpy()
    assert (ours == true).mean() > 0.99
    spells = posture.off_head(ep)
    clock = ep.df["clock"]
    true_spells = runs(true == "off head")
    assert len(true_spells) == 2 and len(spells) == 2
    for (a, b), sp in zip(true_spells, spells.itertuples(), strict=True):
        assert abs((sp.start - clock.iloc[a]).total_seconds()) <= 120
        assert abs((sp.end - clock.iloc[b - 1]).total_seconds()) <= 120
    for name in ("before surgery", "after removal"):
        assert (ours == name).sum() == pytest.approx((true == name).sum(), abs=120)
    w = posture.windows(ep)
    assert (w["first 3 h"] & (true != "worn")).sum() < 120  # edges only
    assert not (w["first 3 h"] & (true == "before surgery")).any()


def test_ordinary_worn_day_has_no_false_spell():
    df, tr = chain_epochs(PatientParams(duration_h=3, fs_hz=50.0), seed=4)
    ep = posture.Epochs.from_table(df, pd.Timestamp(PatientParams().start),
                                   removed=pd.Timestamp(PatientParams().start)
                                   + pd.Timedelta(hours=24))
    assert len(posture.off_head(ep)) == 0
    assert ep.df["included"].mean() > 0.99
