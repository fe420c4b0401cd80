"""The pipeline with its recording, orientation and epochs in chunks (``chunk.chunk_h``,
gives the whole run's result: the epoch table, the figures' arrays and the summary."""

from __future__ import annotations

import warnings

import numpy as np
import pandas as pd
import pytest

from eits.params import PipelineParams
from eits.pipeline import process


def _run(params=None):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return process("p01", params=params, cache=False, progress=False)


@pytest.fixture(scope="module")
def whole(project):
    return _run(PipelineParams.from_dict({"chunk.chunk_h": 0.0}))


@pytest.mark.parametrize("chunk_h", [0.013, 0.25])
def test_chunked_orientation_and_epochs_equal_the_whole_run(project, whole, chunk_h):
    """Chunks of 47 s (boundaries inside movements, the bed calibration's heading window
    across them) and of 15 min, on the 1 h simulated patient."""
    folder = project / "data" / "interim" / "p01"
    before = set(folder.glob(".chunks-*"))  # (a result kept with its arrays elsewhere)
    res = _run(PipelineParams.from_dict({"chunk.chunk_h": chunk_h}))
    pd.testing.assert_frame_equal(res.epochs, whole.epochs)
    assert set(res.arrays) == set(whole.arrays)
    for k, v in whole.arrays.items():
        np.testing.assert_array_equal(res.arrays[k], v, err_msg=k)
    assert res.summary() == whole.summary()
    # the recording's and orientation's scratch files are gone from the cache folder
    assert set(folder.glob(".chunks-*")) <= before


def test_madgwick_in_chunks_is_the_whole_run(project):
    """Madgwick's filter too runs chunk by chunk with its state carried: the same epochs."""
    mk = {"orientation": "madgwick"}
    whole = _run(PipelineParams.from_dict({**mk, "chunk.chunk_h": 0.0}))
    res = _run(PipelineParams.from_dict({**mk, "chunk.chunk_h": 0.013}))
    pd.testing.assert_frame_equal(res.epochs, whole.epochs)
    np.testing.assert_array_equal(res.arrays["q_head"], whole.arrays["q_head"])


def test_chunked_is_the_default(project):
    assert PipelineParams().chunk.chunk_h > 0


def test_the_chunked_path_keeps_the_recording_and_orientation_on_disk(project, monkeypatch):
    """The setting takes the chunked path: the samples and the orientation go to .npy
    files (and not to memory), which the steps read a chunk at a time."""
    from eits import ondisk

    made = []
    create = ondisk.NpyFile.create.__func__

    def spy(cls, path, shape, dtype):
        made.append((path, shape))
        return create(cls, path, shape, dtype)

    monkeypatch.setattr(ondisk.NpyFile, "create", classmethod(spy))
    res = _run(PipelineParams.from_dict({"chunk.chunk_h": 0.1}))
    n = res.qc["n_samples"]
    assert sorted((p.name, shape) for p, shape in made) == [
        ("acc_g.npy", (n, 3)), ("gyr_dps.npy", (n, 3)), ("q_head.npy", (n, 4)),
        ("t_s.npy", (n,))]


def test_the_figures_signals_have_at_most_array_max_rows(project):
    """A recording longer than the rows allow keeps its figures' signals at a lower rate
    (the reduced rows still each the mean of consecutive samples); a stored result reads
    each array only when a page asks for it."""
    from eits.pipeline import StoredArrays, load

    res = _run(PipelineParams.from_dict({"array_max_rows": 5000}))
    rows = len(res.arrays["t_s"])
    assert 4000 < rows <= 5000
    assert len(res.arrays["gyr_dps"]) == len(res.arrays["q_head"]) == rows
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        saved = process("p01", progress=False)
    stored = load("p01", saved.key)
    assert isinstance(stored.arrays, StoredArrays) and not stored.arrays._read
    np.testing.assert_array_equal(stored.arrays["t_s"], saved.arrays["t_s"])
    assert set(stored.arrays._read) == {"t_s"}
