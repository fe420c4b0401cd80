"""The mounts over a recording in chunks (eits.frames on eits.chunks.OnDisk): the same
bed calibrations, re-tapings and head-frame samples as on the whole recording."""

from __future__ import annotations

import warnings

import numpy as np
import pandas as pd
import pytest
from test_frames_remount import ERR, angle_deg, day

from eits.calibration import apply, estimate_from_cube, load_calibration
from eits.chunks import OnDisk
from eits.frames import (
    RemountParams,
    bed_alignment,
    mount_stretches,
    to_head_frame,
    to_head_frame_stretches,
)
from eits.io import read_cwa
from eits.simulate import simulate_cube, simulate_patient
from eits.simulate.truth import write_simulation

#: Chunks of about 47 s and 15 min (the 47 s ones cut the bed calibration and the nod).
CHUNK_S = (47.0, 900.0)


@pytest.fixture(scope="module")
def p01(project):
    rec = read_cwa(project / "data" / "raw" / "p01.cwa")
    return apply(rec, load_calibration(rec.device.device_id, project / "data" / "sensors"))


@pytest.fixture(scope="module")
def retaped(tmp_path_factory):
    """Re-taped patients (as tests/test_frames_remount.py makes them): with a bed
    calibration after the re-taping and without one; the time of the re-taping."""
    d = tmp_path_factory.mktemp("retaped")
    write_simulation(simulate_cube(ERR, seed=2), d / "cube.cwa")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        cal = estimate_from_cube(read_cwa(d / "cube.cwa")).calibration
    out = {}
    for bed, seed in ((True, 7), (False, 8)):
        sim = simulate_patient(day(bed), ERR, seed=seed)
        write_simulation(sim, d / f"p{seed}.cwa")
        rec = apply(read_cwa(d / f"p{seed}.cwa"), cal)
        st = sim.truth.states()
        t = st[(st.status == "worn") & (st["mount"] == 1)].t_start_s.iloc[0]
        out[bed] = rec, float(t - rec.t_s[0])
    return out


def _disk(tmp_path, rec, chunk_s):
    return OnDisk.from_recording(tmp_path / f"c{chunk_s:g}", rec, int(chunk_s * rec.fs_hz))


def _same(a: list, b: list, atol: float = 0.0, atol_deg: float = 0.0):
    """Two lists of mount stretches: the same methods and times; q within ``atol`` and the
    info's numbers (angles, deg) within ``atol_deg`` (bitwise with 0)."""
    assert [m.method for m in a] == [m.method for m in b]
    for x, y in zip(a, b, strict=True):
        assert (x.start_s, x.stop_s, x.certain) == (y.start_s, y.stop_s, y.certain)
        np.testing.assert_allclose(x.q_mount, y.q_mount, rtol=0, atol=atol)
        assert x.info.keys() == y.info.keys()
        for k, v in x.info.items():
            if isinstance(v, str) or v is None:
                assert v == y.info[k], k
            else:
                np.testing.assert_allclose(v, y.info[k], rtol=0, atol=atol_deg, err_msg=k)


@pytest.mark.parametrize("chunk_s", CHUNK_S)
def test_p01_mounts_and_head_frame_in_chunks_equal_the_whole(p01, tmp_path, chunk_s):
    disk = _disk(tmp_path, p01, chunk_s)
    assert len(disk.ranges()) > 3
    q, info = bed_alignment(p01)
    q_c, info_c = bed_alignment(disk)
    np.testing.assert_array_equal(q_c, q)
    assert info_c == info
    whole = mount_stretches(p01, [], surgery_s=0.0)
    chunked = mount_stretches(disk, [], surgery_s=0.0)
    _same(chunked, whole)
    head = to_head_frame_stretches(p01, whole, inplace=False)
    assert to_head_frame_stretches(disk, chunked) is disk
    np.testing.assert_array_equal(disk.meta.acc_g, head.acc_g)
    np.testing.assert_array_equal(disk.meta.gyr_dps, head.gyr_dps)
    assert disk.meta.history[-1] == head.history[-1] == "head frame"
    with pytest.raises(ValueError, match="in place"):
        to_head_frame(disk, q, inplace=False)
    one = _disk(tmp_path / "one", p01, chunk_s)
    to_head_frame(one, q, inplace=True)
    np.testing.assert_array_equal(one.meta.gyr_dps, to_head_frame(p01, q).gyr_dps)


@pytest.mark.parametrize("chunk_s", CHUNK_S)
def test_a_retaped_patient_in_chunks_equals_the_whole(retaped, tmp_path, chunk_s):
    """Each re-taping's bed calibration is searched in bounded stretches: the same mounts
    to the bit; the stretch edge falls inside a chunk, whose rows take each side's mount."""
    rec, remount_s = retaped[True]
    whole = mount_stretches(rec, [remount_s + 50.0])
    disk = _disk(tmp_path, rec, chunk_s)
    chunked = mount_stretches(disk, [remount_s + 50.0])
    assert [m.method for m in whole] == ["bed calibration"] * 2
    _same(chunked, whole)
    head = to_head_frame_stretches(rec, whole, inplace=False)
    to_head_frame_stretches(disk, chunked)
    edge = int(np.searchsorted(rec.t_s - rec.t_s[0], whole[1].start_s))
    assert edge % int(chunk_s * rec.fs_hz) != 0  # the edge is inside a chunk
    np.testing.assert_array_equal(disk.meta.acc_g, head.acc_g)
    np.testing.assert_array_equal(disk.meta.gyr_dps, head.gyr_dps)


@pytest.mark.parametrize("chunk_s", CHUNK_S)
def test_an_estimated_mount_in_chunks_equals_the_whole(retaped, tmp_path, chunk_s):
    """Without a bed calibration the stretch's still periods are found a chunk at a time and
    joined at the chunks' edges: the same periods (a gyroscope decides each window on its
    own), their directions summed in float64 pieces, within 1e-15 of the one-pass mean:
    q within 1e-12, and the angles within 1e-9 deg (a spread of 0.001 deg is an arccos
    near 1, which turns 1e-16 into 3e-11 deg)."""
    rec, remount_s = retaped[False]
    whole = mount_stretches(rec, [remount_s], worn_end_s=remount_s + 1500.0)
    disk = _disk(tmp_path, rec, chunk_s)
    chunked = mount_stretches(disk, [remount_s], worn_end_s=remount_s + 1500.0)
    assert whole[1].method == "estimated from the stretch"
    assert chunked[1].info["still_periods"] == whole[1].info["still_periods"]
    _same(chunked, whole, atol=1e-12, atol_deg=1e-9)


def test_a_gap_before_the_searched_stretch_changes_nothing(retaped):
    """The whole recording's gaps count from its sample 0: a search over a later stretch
    read them as its own, so a gap early in the day cut that stretch's still window."""
    rec, remount_s = retaped[True]
    q, info = bed_alignment(rec, search_from_s=remount_s - 30.0)
    k0 = int(np.searchsorted(rec.t_s - rec.t_s[0], remount_s - 30.0))
    i0, i1 = np.searchsorted(rec.t_s - rec.t_s[0], info["still_window_s"])
    early = (i0 + i1) // 2 - k0  # the still window's middle, counted from k0
    assert 0 < early < k0
    gap = pd.DataFrame({"t_start_s": [rec.t_s[early]], "duration_s": [0.5],
                        "after_sample": [early], "reason": ["test"]})
    q_gap, info_gap = bed_alignment(rec.replace(qc={**rec.qc, "gaps": gap}),
                                    search_from_s=remount_s - 30.0)
    assert info_gap["still_window_s"] == info["still_window_s"]
    np.testing.assert_array_equal(q_gap, q)


def test_an_estimated_mount_without_a_gyroscope_in_chunks(retaped, tmp_path):
    """Without a gyroscope detect's noise floor (a percentile of the searched windows) and
    gravity's turn at a chunk's edge are each chunk's own, so the joined periods may differ
    from the whole stretch's: the mount within 0.01 deg (on this patient equal to 1e-9)."""
    rec, remount_s = retaped[False]
    rec = rec.replace(gyr_dps=None)
    first = tuple(mount_stretches(rec, [])[0].info["still_window_s"])
    # the first mount from its window, none tried after the re-taping: the estimate
    kw = dict(bed_calibration_s=first, remount_params=RemountParams(max_candidates=0))
    whole = mount_stretches(rec, [remount_s], **kw)
    chunked = mount_stretches(_disk(tmp_path, rec, 47.0), [remount_s], **kw)
    assert [m.method for m in chunked] == [m.method for m in whole]
    assert whole[1].method == "estimated from the stretch"
    assert abs(chunked[1].info["still_periods"] - whole[1].info["still_periods"]) <= 1
    assert angle_deg(chunked[1].q_mount, whole[1].q_mount) < 0.01


@pytest.mark.parametrize("off_h", [1.0, -1.0])
def test_a_clock_off_by_an_hour_in_chunks_finds_the_same_calibration(tmp_path, off_h):
    """The first bed calibration searched an hour after the registered end of surgery, or
    before it (first_bed_calibration's wider searches): the same window and mount."""
    from eits.frames import FrameParams, first_bed_calibration
    from eits.simulate import PatientParams

    p = PatientParams(duration_h=2.0, start="2026-03-29 01:30:00", pre_surgery_h=1.5,
                      surgery_min=40.0, removal_h=2.0, fs_hz=50.0)  # tests/test_frames_clock
    write_simulation(simulate_patient(p, ERR, seed=4), tmp_path / "p.cwa")
    rec = read_cwa(tmp_path / "p.cwa")
    registered_s = 1.5 * 3600.0 + off_h * 3600.0  # the ward's time, an hour off
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        q, info = first_bed_calibration(rec, FrameParams(), RemountParams(), registered_s)
        q_c, info_c = first_bed_calibration(_disk(tmp_path, rec, 47.0), FrameParams(),
                                            RemountParams(), registered_s)
    assert abs(info["still_window_s"][0] - 1.5 * 3600.0) < 120.0  # the real calibration
    assert "clock_check" in info
    np.testing.assert_array_equal(q_c, q)
    assert info_c == info
