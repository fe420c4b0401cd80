"""Sensor faults (eits.faults): a dead axis, a stuck gyroscope, clipping and impossible
temperatures are found, their epochs excluded with the reason, shown in QC."""

from __future__ import annotations

import warnings

import numpy as np
import pandas as pd
import pytest
from conftest import simulated_folder

from eits.faults import FAULTS, describe, find_faults

START = "2026-03-02 14:00:00"


def _day():
    from eits.simulate import PatientParams

    return PatientParams(duration_h=3.0, start=START, pre_surgery_h=0.2, surgery_min=10.0,
                         removal_h=3.0, fs_hz=50.0, breath_amp_deg=0.1)


@pytest.fixture(scope="module")
def faulty(tmp_path_factory):
    """An hour of a dead accelerometer x axis, 10 min of a gyroscope stuck at zero, two
    minutes of impossible temperatures."""
    from eits.config import load_registry
    from eits.pipeline import process

    def mutate(rec):
        t = rec.t_s - rec.t_s[0]
        h = 3600 * 0.2  # the end of surgery, s from the start
        rec.acc_g[(t >= h + 3600) & (t < h + 7200), 0] = 0.0
        rec.gyr_dps[(t >= h + 8000) & (t < h + 8600)] = 0.0
        mid = rec.block_mid() / rec.fs_hz
        rec.blocks.loc[(mid >= h + 9000) & (mid < h + 9120), "temp_c"] = 120.0

    root = tmp_path_factory.mktemp("faults")
    reg = load_registry(simulated_folder(root, _day(), mutate=mutate))
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        res = process("p", registry=reg, cache=False, progress=False)
        ep = res.posture()
    return res, ep, [str(c.message) for c in caught] + res.warnings


def test_each_fault_is_found_and_its_epochs_excluded(faulty):
    res, ep, msgs = faulty
    d = ep.df
    h = d["hours_since_surgery"].to_numpy()
    dead = (h >= 1.0 + 1 / 60) & (h < 2.0 - 1 / 60)
    assert (d.loc[dead, "status"] == "excluded").all()
    assert ((d["fault"].to_numpy() & 1) > 0)[dead].all()
    stuck = (h >= 8000 / 3600 + 0.01) & (h < 8600 / 3600 - 0.01)
    assert (d.loc[stuck, "status"] == "excluded").all()
    s = res.summary()
    assert s["fault_min"] == pytest.approx(60 + 10 + 2, abs=3)
    for name in ("accelerometer stuck", "gyroscope stuck", "temperature out of range"):
        assert name in s["faults"] and any(name in m for m in msgs)
    # no false mount change from the dead axis, and no still period on the stuck gyroscope
    assert not any("mount changed" in m for m in msgs)
    t0 = float(d["t_s"].iloc[0]) - 3600 * float(h[0])
    p = res.periods
    assert not ((p["t_end_s"] > t0 + 8000) & (p["t_start_s"] < t0 + 8600)).any()
    assert res.qc["periods"].get("faulty", 0) >= 1
    # the drift model never saw 120 degC
    assert res.model_table["temp_c"].max() < 60


def test_the_exported_epochs_name_the_fault(faulty):
    from eits.posture import export_epochs

    _, ep, _ = faulty
    out = export_epochs(ep)
    assert "accelerometer stuck or dead" in set(out["sensor_fault"])
    assert (out.loc[out["sensor_fault"] != "", "status"] == "excluded").all()


def test_clipping_and_a_clean_recording():
    from eits.simulate import PatientParams, simulate_patient

    sim = simulate_patient(PatientParams(duration_h=0.3, fs_hz=25.0), seed=1)
    rec = sim.recording
    assert not len(find_faults(rec).stretches)  # a working sensor: nothing
    rec.gyr_dps[100:103, 2] = rec.device.gyr_range_dps  # full scale
    f = find_faults(rec)
    assert list(f.stretches["bits"]) == [8] and f.stretches["start"].iloc[0] == 100
    bits = f.epoch_bits(rec.t_s, rec.t_s[0] + np.arange(int(rec.duration_s)))
    assert describe(bits, 1.0) == {FAULTS[8]: pytest.approx(1 / 60)}
    assert pd.Series(bits).astype(bool).sum() == 1


@pytest.fixture(scope="module")
def read_back(tmp_path_factory):
    """A 3 h day at 50 Hz written as a .cwa and read back (quantised like a real file)."""
    from eits.io import read_cwa
    from eits.simulate import simulate_patient, write_simulation

    path = tmp_path_factory.mktemp("rb") / "p.cwa"
    write_simulation(simulate_patient(_day(), seed=2), path)
    return read_cwa(path)


def _toggle(n):
    return (np.arange(n) % 2).astype(np.float32)


@pytest.mark.parametrize("case, bit", [
    ("accelerometer x dead, flickering by a count", 1),
    ("accelerometer x reading 3 mg of noise", 1),
    ("whole accelerometer frozen, flickering by a count", 1),
    ("gyroscope dead, flickering by a count", 2),
])
def test_a_dead_channel_that_flickers_or_reads_noise_is_found(read_back, case, bit):
    """A dead axis need not read an exact constant (issue 28's second hostile pass)."""
    rec = read_back.replace(acc_g=read_back.acc_g.copy(), gyr_dps=read_back.gyr_dps.copy())
    t = rec.t_s - rec.t_s[0]
    sel = (t >= 3600 * 1.2) & (t < 3600 * 1.7)  # 30 min, worn
    if case.startswith("accelerometer x reading"):  # through the turns to a side
        sel = (t >= 3600 * 0.5) & (t < 3600 * 3.0)
    n = int(sel.sum())
    lsb_g, lsb_dps = 1 / 4096, rec.device.gyr_range_dps / 32768
    rng = np.random.default_rng(0)
    if case.startswith("accelerometer x dead"):
        rec.acc_g[sel, 0] = lsb_g * _toggle(n)
    elif case.startswith("accelerometer x reading"):
        rec.acc_g[sel, 0] = rng.normal(0, 0.003, n)
    elif case.startswith("whole accelerometer"):
        rec.acc_g[sel] = rec.acc_g[sel][0] + lsb_g * _toggle(n)[:, None]
    else:
        rec.gyr_dps[sel] = lsb_dps * _toggle(n)[:, None]
    st = find_faults(rec).stretches
    bits = np.zeros(rec.n_samples, np.int8)
    for a, b, x in st.itertuples(index=False):
        bits[a:b] |= x
    where = sel.copy()
    if case.startswith("accelerometer x reading"):
        # an axis reading noise about zero looks like a horizontal one: it shows where
        # gravity has a part along it (which is where it changes the tilt), at rest
        gx = pd.Series(read_back.acc_g[:, 0]).rolling(500, center=True).mean().abs()
        where &= (gx > 0.4).to_numpy()
        assert where.sum() > 0.05 * sel.sum()
    assert ((bits[where] & bit) > 0).mean() > 0.8, case  # most of the fault found
    assert ((bits[~sel] & bit) > 0).mean() < 0.01, case  # and nearly nothing else


def test_real_recordings_show_no_fault_but_their_clipping(real):
    from eits.io import read_cwa

    for name in ("ax3_sample.cwa", "ax3_testfile.cwa", "ax6_sample.cwa"):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            assert not len(find_faults(read_cwa(real(name))).stretches), name


@pytest.mark.parametrize("dead", [True, False])
def test_a_dead_axis_is_found_while_the_head_moves(read_back, dead):
    """Third hostile pass: the magnitude test held only at rest, so an axis reading noise
    went unseen while the head moved. Half an hour of a head nodding by 6 deg at 0.5 Hz
    with the x axis near vertical (0.8 g along it): with x dead (3 mg of noise) nearly all
    of it is found; with x working, none of it (motion alone is not a fault)."""
    rec = read_back.replace(acc_g=read_back.acc_g.copy(), gyr_dps=read_back.gyr_dps.copy())
    t = rec.t_s - rec.t_s[0]
    sel = (t >= 3600 * 1.2) & (t < 3600 * 1.7)
    n = int(sel.sum())
    rng = np.random.default_rng(1)
    nod = np.radians(6.0) * np.sin(2 * np.pi * 0.5 * t[sel]) + np.arcsin(0.8)
    g = np.stack([np.sin(nod), np.zeros(n), np.cos(nod)], axis=1)
    g += rng.normal(0, 0.003, (n, 3))
    if dead:
        g[:, 0] = rng.normal(0, 0.003, n)
    rec.acc_g[sel] = g.astype(rec.acc_g.dtype)
    st = find_faults(rec).stretches
    bits = np.zeros(rec.n_samples, np.int8)
    for a, b, x in st.itertuples(index=False):
        bits[a:b] |= x
    assert (np.std(g[:, 2]) > 0.05)  # the head moves: no window of it is still
    found = ((bits[sel] & 1) > 0).mean()
    assert found > 0.9 if dead else found == 0
    assert ((bits[~sel] & 1) > 0).mean() < 0.01


def test_a_breathing_head_spread_over_two_axes_is_not_a_stuck_one():
    """Two hours at 100 Hz of a still head whose breathing nod (0.55 deg/s at 0.38 Hz) a
    mount spreads over gyroscope x and z, the third axis showing only its noise: nothing
    is stuck. The old floor (the median axis's plain scatter, breathing included: 0.26
    deg/s) took y's 0.07 deg/s of noise for a stuck axis. A dead y axis (a constant for 10 min) in
    the same recording is still found, and only there."""
    from eits.faults import _stuck

    fs, w = 100.0, 1000
    rng = np.random.default_rng(7)
    n = int(2 * 3600 * fs)
    t = np.arange(n) / fs
    breath = 0.55 * np.sin(2 * np.pi * 0.38 * t)
    gyr = rng.normal(0.0, 0.07, (n, 3))
    gyr[:, 0] += breath * np.cos(np.radians(40))
    gyr[:, 2] += breath * np.sin(np.radians(40))
    assert not _stuck(gyr, w, 0.35, 0.5, 0.05).any()
    dead = gyr.copy()
    dead[300_000:360_000, 1] = 0.12  # windows 300-359
    bad = _stuck(dead, w, 0.35, 0.5, 0.05)
    assert bad[300:360].all() and bad.sum() == 60


@pytest.mark.parametrize("chunk_s", [47.0, 900.0])
def test_chunked_on_disk_equals_whole(project, tmp_path, chunk_s):
    """The faults of p01 (raw, as the pipeline finds them) from chunks on disk of 47 s and
    15 min are the whole recording's to the last bit: a stuck gyroscope over many chunks,
    clipping across a chunk's edge (joined into one stretch) and a hot block."""
    from eits.chunks import OnDisk
    from eits.io import read_cwa

    rec = read_cwa(project / "data" / "raw" / "p01.cwa")
    rec.gyr_dps[200_000:300_000] = 0.0
    w = int(round(10.0 * rec.fs_hz))  # the stuck test's window
    n = int(round(chunk_s * rec.fs_hz)) // w * w  # a chunk's edge
    rec.acc_g[n - 5:n + 7, 1] = rec.device.acc_range_g
    rec.blocks.loc[40, "temp_c"] = 99.0
    whole = find_faults(rec).stretches
    src = OnDisk.from_recording(tmp_path / "r", rec, int(chunk_s * rec.fs_hz))
    assert len(src.ranges(align=w)) > 3
    chunked = find_faults(src).stretches
    pd.testing.assert_frame_equal(chunked, whole, check_exact=True)
    assert set(whole["bits"]) == {2, 4, 16}
    assert ((whole["start"] == n - 5) & (whole["stop"] == n + 7)).any()  # one stretch
