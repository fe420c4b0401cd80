"""The epoch length (eits.epochs.epoch_length): the table's own, measured, or given; never
a guessed 1 s (issue 23: silent 1.0 fallbacks)."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from eits.epochs import epoch_length


def test_the_epoch_length_is_the_tables_own_or_measured_or_given():
    df = pd.DataFrame({"t_s": [0.0, 5.0, 10.0]})
    assert epoch_length(df) == 5.0  # measured from t_s
    df.attrs["epoch_s"] = 5.0
    assert epoch_length(df, 5.0) == 5.0
    with pytest.raises(ValueError, match="5 s epochs, but epoch_s=1"):
        epoch_length(df, 1.0)
    one = pd.DataFrame({"t_s": [0.0]})
    assert epoch_length(one, 30.0) == 30.0
    with pytest.raises(ValueError, match="without its epoch length"):
        epoch_length(one)  # no guess


@pytest.fixture(scope="module")
def oriented(project):
    """p01 processed with its full-rate head-frame recording and orientation."""
    import warnings

    from eits.params import PipelineParams
    from eits.pipeline import process

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return process("p01", cache=False, keep_arrays=True, progress=False,
                       params=PipelineParams.from_dict({"chunk.chunk_h": 0.0}))


@pytest.mark.parametrize("chunk_samples", [9_400, 180_000])
def test_epoch_tables_in_chunks_are_the_whole_ones(oriented, tmp_path, chunk_samples):
    """On disk, chunks of 47 s and 15 min (edges inside epochs): every table equal to the
    last bit, since each epoch's samples meet the same kernel in one chunk."""
    import numpy as np

    from eits.chunks import OnDisk
    from eits.epochs import epoch_table, gravity_table, sensor_table
    from eits.ondisk import NpyFile

    whole = oriented.corrected()
    rec, q = whole.select(0, whole.n_samples), oriented.q_head
    src = OnDisk.from_recording(tmp_path / "r", rec, chunk_samples)
    qf = NpyFile.create(tmp_path / "q.npy", q.shape, q.dtype)
    with qf.window(0, len(q)) as w:
        w[...] = q
    pd.testing.assert_frame_equal(epoch_table(src, qf, 1.0), epoch_table(rec, q, 1.0))
    pd.testing.assert_frame_equal(epoch_table(src, q, 2.0), epoch_table(rec, q, 2.0))
    mounts = [(0.0, np.array([1.0, 0.0, 0.0, 0.0])), (1234.5, np.array([0.6, 0.0, 0.8, 0.0]))]
    pd.testing.assert_frame_equal(sensor_table(src, 1.0, mounts), sensor_table(rec, 1.0, mounts))
    acc_only = rec.replace(gyr_dps=None)
    src3 = OnDisk.from_recording(tmp_path / "a", acc_only, chunk_samples)
    pd.testing.assert_frame_equal(gravity_table(src3, 1.0), gravity_table(acc_only, 1.0))
    pd.testing.assert_frame_equal(sensor_table(src3, 5.0, mounts[:1]),
                                  sensor_table(acc_only, 5.0, mounts[:1]))


def test_truth_epochs_a_slice_of_rows_at_a_time_are_the_one_pass_ones(project, monkeypatch):
    """Slices of 124 rows (TRUTH_ROWS // 8, each ending where an epoch does; each slice's
    sums added over its own epochs): the same table as one slice."""
    from eits import epochs
    from eits.simulate import Truth

    truth = Truth.load(project / "data" / "raw" / "p01.truth.npz")
    t0, n = float(truth.t_s[0]) - 7.3, int((truth.t_s[-1] - truth.t_s[0]) // 1.0) + 3
    whole = epochs.truth_epochs(truth, t0, n, 1.0)
    monkeypatch.setattr(epochs, "TRUTH_ROWS", 997)
    assert len(epochs._epoch_slices(np.floor(truth.t_s - t0).astype(np.int64), 124)) > 200
    pd.testing.assert_frame_equal(epochs.truth_epochs(truth, t0, n, 1.0), whole)
