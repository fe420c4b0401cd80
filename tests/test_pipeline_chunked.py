"""The pipeline with its orientation and epochs in chunks (``chunk.chunk_h``, issue 24)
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
    return _run()


@pytest.mark.parametrize("chunk_h", [0.013, 0.25])
def test_chunked_orientation_and_epochs_equal_the_whole_run(project, whole, chunk_h):
    """Chunks of 47 s (boundaries inside movements, the bed calibration's heading window
    across them) and of 15 min, on the 1 h simulated patient."""
    res = _run(PipelineParams.from_dict({"chunk.chunk_h": chunk_h}))
    pd.testing.assert_frame_equal(res.epochs, whole.epochs)
    assert set(res.arrays) == set(whole.arrays)
    for k, v in whole.arrays.items():
        np.testing.assert_array_equal(res.arrays[k], v, err_msg=k)
    assert res.summary() == whole.summary()
    # the orientation's scratch file is gone from the cache folder
    assert not list((project / "data" / "interim" / "p01").glob(".chunks-*"))


def test_chunks_need_the_offline_estimator():
    with pytest.raises(ValueError, match="orientation = offline"):
        PipelineParams.from_dict({"chunk.chunk_h": 1.0, "orientation": "madgwick"})


def test_the_chunked_path_keeps_the_orientation_on_disk(project, monkeypatch):
    """The setting takes the chunked path: the orientation goes to a .npy file (and not to
    memory), which the epochs read."""
    from eits import ondisk

    made = []
    create = ondisk.NpyFile.create.__func__

    def spy(cls, path, shape, dtype):
        made.append((path, shape))
        return create(cls, path, shape, dtype)

    monkeypatch.setattr(ondisk.NpyFile, "create", classmethod(spy))
    res = _run(PipelineParams.from_dict({"chunk.chunk_h": 0.1}))
    assert len(made) == 1 and made[0][1] == (res.qc["n_samples"], 4)
