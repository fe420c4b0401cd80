"""The model comparison in chunks (issue 24): the chunked pipeline's recording on disk,
never drift-corrected, and its orientation in a file give the whole comparison's table,
error series, bias series and epoch tables."""

from __future__ import annotations

import dataclasses
import warnings

import numpy as np
import pandas as pd
import pytest

from eits.chunks import OnDisk
from eits.compare.patient import _compare
from eits.ondisk import NpyFile
from eits.orientation.adapters import (
    _fs,
    fusion_chunked,
    fusion_orientation,
    madgwick_chunked,
    vqf_chunked,
    vqf_orientation,
)
from eits.orientation.madgwick import madgwick_recording
from eits.params import PipelineParams
from eits.pipeline import process


@pytest.fixture(scope="module")
def p01(project):
    from eits.simulate import Truth

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        res = process("p01", keep_arrays=True, cache=False, progress=False,
                      params=PipelineParams.from_dict({"chunk.chunk_h": 0.0}))  # whole
    return res, Truth.load(project / "data" / "raw" / "p01.truth.npz")


def _on_disk(res, folder, chunk_samples):
    """``res`` as the chunked pipeline hands it over: the head-frame recording on disk with
    its rate before drift correction, the orientation in a file."""
    src = OnDisk.from_recording(folder / "rec", res.recording.meta, chunk_samples)
    q = NpyFile.create(folder / "q_head.npy", res.q_head.shape, np.float32)
    with q.window(0, len(q)) as w:
        w[...] = res.q_head
    return dataclasses.replace(res, recording=src, q_head=q)


@pytest.mark.parametrize("chunk_s", [47, 900])
def test_the_comparison_in_chunks_is_the_whole_comparison(p01, tmp_path, chunk_s):
    """Chunks of 47 s and 15 min on the 1 h test patient: every row of the table but the
    run time (heading and tilt errors against the truth, yaw span, sector differences),
    the error series, the bias series and the kept epoch tables (their first hours) equal
    the whole comparison's to the last bit (Madgwick's and VQF's filters run chunk by
    chunk)."""
    res, truth = p01
    kw = {"truth": truth, "vqf": "batch", "keep_epochs": ("none", "linear_regression")}
    whole = _compare(res, **kw)
    chunked = _on_disk(res, tmp_path, int(chunk_s * res.recording.fs_hz))
    table, series, biases, epochs, fits = _compare(chunked, **kw)
    pd.testing.assert_frame_equal(table.drop(columns="seconds"),
                                  whole[0].drop(columns="seconds"))
    assert {"VQF (batch)", "Madgwick (beta 0.033), temperature_interp"} <= set(table["method"])
    assert series.keys() == whole[1].keys()
    for k, v in series.items():
        pd.testing.assert_frame_equal(v, whole[1][k])
    assert biases.keys() == whole[2].keys()
    for k, v in biases.items():
        np.testing.assert_array_equal(v, whole[2][k], err_msg=k)
    for k, v in epochs.items():  # (their first hours: the figures' columns)
        assert len(v) and "speed_dps" not in v and "t_s" in v
        pd.testing.assert_frame_equal(v, whole[3][k])
    pd.testing.assert_frame_equal(fits, whole[4])
    # the scratch orientations are gone, the recording on disk still uncorrected
    assert sorted(p.name for p in tmp_path.iterdir()) == ["q_head.npy", "rec"]
    np.testing.assert_array_equal(np.load(tmp_path / "rec" / "gyr_dps.npy"),
                                  res.recording.meta.gyr_dps)


def test_vqf_offline_asked_in_chunks_says_it_ran_the_causal_filter(p01, tmp_path):
    res, _ = p01
    chunked = _on_disk(res, tmp_path, 100_000)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        table = _compare(chunked, models=["none"], vqf="offline")[0]
    assert list(table["method"])[-1] == \
        "VQF (batch: the offline batch needs the whole recording)"


@pytest.mark.parametrize("run", ["vqf", "fusion"])
def test_causal_filters_chunk_by_chunk_are_one_call(p01, tmp_path, run):
    """VQF's and Fusion's filter objects carry their state across chunks (777 samples,
    into a file): the quaternions of one call on the whole arrays, to the last bit."""
    r = p01[0].recording.select(0, 6000)
    whole = (vqf_orientation if run == "vqf" else fusion_orientation)(r.acc_g, r.gyr_dps,
                                                                     r.t_s)
    out = NpyFile.create(tmp_path / "q.npy", (r.n_samples, 4), np.float64)
    (vqf_chunked if run == "vqf" else fusion_chunked)(
        lambda k0, k1: (r.acc_g[k0:k1], r.gyr_dps[k0:k1], r.t_s[k0:k1]), r.n_samples, out,
        _fs(r.t_s), 777)
    np.testing.assert_array_equal(out.read(0, r.n_samples), whole)


def test_comparison_and_first_hours_in_chunks_are_the_whole_ones(p01, tmp_path):
    """What the report stores: the comparison (table, bias series and their times, the
    thesis tables 1-2) and the first-hours table (every version's tilt and directions;
    the raw version read as a bounded stretch) from the recording on disk, 15 min
    chunks."""
    from eits.compare import comparison, first_hours_sectors

    res = dataclasses.replace(p01[0], interim_dir=None)  # (computed, not cached)
    chunked = _on_disk(res, tmp_path, int(900 * res.recording.fs_hz))
    pd.testing.assert_frame_equal(first_hours_sectors(chunked), first_hours_sectors(res))
    mine, theirs = comparison(chunked), comparison(res)
    pd.testing.assert_frame_equal(mine["table"].drop(columns="seconds"),
                                  theirs["table"].drop(columns="seconds"))
    for k in ("alpha", "beta"):
        pd.testing.assert_frame_equal(mine[k], theirs[k])
    np.testing.assert_array_equal(mine["bias_t_s"], theirs["bias_t_s"])
    assert mine["biases"].keys() == theirs["biases"].keys()


def test_madgwick_chunk_by_chunk_is_the_whole_run(p01, tmp_path):
    """Madgwick over chunks of 777 samples, three segments (restarts inside and at a
    chunk's edge): the float64 state carried from each chunk's last sample gives
    madgwick_recording's quaternions to the last bit."""
    r = p01[0].recording.select(0, 9000)
    seg = pd.DataFrame({"start": [0, 3108, 5000], "stop": [3108, 5000, 9000]})
    whole = madgwick_recording(r.acc_g, r.gyr_dps, r.t_s, seg, 0.033)
    out = NpyFile.create(tmp_path / "q.npy", (r.n_samples, 4), np.float32)
    madgwick_chunked(lambda k0, k1: (r.acc_g[k0:k1], r.gyr_dps[k0:k1], r.t_s[k0:k1]),
                     r.n_samples, out, seg, 0.033, 777)
    np.testing.assert_array_equal(out.read(0, r.n_samples), whole)


def test_a_madgwick_run_in_chunks_compares_the_offline_estimator_too(project, tmp_path):
    """A run oriented by Madgwick: the comparison's other estimator is the offline one,
    on disk as in memory, the same rows."""
    mk = {"orientation": "madgwick"}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        whole = process("p01", keep_arrays=True, cache=False, progress=False,
                        params=PipelineParams.from_dict({**mk, "chunk.chunk_h": 0.0}))
        chunked = process("p01", keep_arrays=True, cache=False, progress=False,
                          params=PipelineParams.from_dict({**mk, "chunk.chunk_h": 0.05}))
        a = _compare(whole, vqf=None)[0]
        b = _compare(chunked, vqf=None)[0]
    assert "offline estimator, temperature_interp" in set(a["method"])
    pd.testing.assert_frame_equal(b.drop(columns="seconds"), a.drop(columns="seconds"))
    chunked.release_arrays()
    assert not list(chunked.interim_dir.glob(".chunks-*"))


def test_the_stored_error_series_have_at_most_array_max_rows(p01):
    """What page 03 loads does not grow with the wear: the stored series keep every k-th
    row past ``array_max_rows``; the scores are of every row."""
    from eits.compare import comparison

    res, truth = p01
    capped = dataclasses.replace(res, params={**res.params, "array_max_rows": 5000},
                                 interim_dir=None)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        out = comparison(capped, truth=truth)
        full = _compare(res, truth=truth, vqf=None)
    for name, s in out["series"].items():
        assert 2500 < len(s) <= 5000
        every = -(-len(full[1][name]) // 5000)
        np.testing.assert_array_equal(s["t_s"], full[1][name]["t_s"].to_numpy()[::every])
    pd.testing.assert_frame_equal(out["table"].drop(columns="seconds"),
                                  full[0].drop(columns="seconds"))
