"""The one chain: heading referenced to the bed calibration."""

from __future__ import annotations

import numpy as np
import pytest

from eits.chain import reference_heading
from eits.orientation import from_rotvec
from eits.orientation.quaternion import qconj, qmul, rotate


def test_heading_is_zero_over_the_window_and_tilt_unchanged():
    rng = np.random.default_rng(0)
    n = 2000
    tilt = from_rotvec(rng.normal(0, 0.2, (n, 3)) * [1, 1, 0])
    turn = from_rotvec(np.tile([0.0, 0.0, np.radians(70.0)], (n, 1)))  # the table's heading
    q = qmul(turn, tilt).astype(np.float32)
    up_before = rotate(qconj(q.astype(np.float64)), np.array([0.0, 0.0, 1.0]))
    out = reference_heading(q.copy(), (100, 400))
    w = out[100:400].astype(np.float64)
    h = np.degrees(np.angle(np.mean(np.exp(1j * 2 * np.arctan2(w[:, 3], w[:, 0])))))
    assert h == pytest.approx(0.0, abs=1e-3)
    up_after = rotate(qconj(out.astype(np.float64)), np.array([0.0, 0.0, 1.0]))
    np.testing.assert_allclose(up_after, up_before, atol=1e-5)  # the gravity form is the same
    # without a window (no bed calibration found) the orientation is returned as it is
    np.testing.assert_array_equal(reference_heading(q.copy(), None), q)
    assert abs(np.degrees(2 * np.arctan2(q[0, 3], q[0, 0]))) > 60  # which had a heading


@pytest.fixture(scope="module")
def p01(project):
    import warnings

    from eits.pipeline import process

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        res = process("p01", keep_arrays=True, cache=False, progress=False)
    return res


@pytest.mark.parametrize("chunk_s", [47, 900])
def test_orient_on_disk_chunks_is_the_whole_chain(p01, tmp_path, chunk_s):
    """The chain on the 1 h test patient's head-frame recording on disk, in chunks of 47 s
    (edges inside movements and inside the bed calibration's heading window) and 15 min:
    the drift model fitted on the file, each chunk's rate corrected as the estimator reads
    it, the orientation into a file: the whole in-memory chain's quaternions to the last
    bit, and the recording's rate on disk left uncorrected."""
    from eits.chain import orient
    from eits.chunks import OnDisk
    from eits.ondisk import NpyFile

    rec = p01.recording.meta
    hw = tuple(p01.alignment["heading_window"])
    src = OnDisk.from_recording(tmp_path / "rec", rec, int(chunk_s * rec.fs_hz))
    for name in ("temperature_interp", "nmni", "linear_regression"):
        whole = orient(rec, p01.periods, p01.run_params, model=name, heading_window=hw)
        out = NpyFile.create(tmp_path / f"{name}.npy", (rec.n_samples, 4), np.float32)
        o = orient(src, p01.periods, p01.run_params, model=name, heading_window=hw, out=out)
        assert o.q is out and o.model.name == whole.model.name
        np.testing.assert_array_equal(out.read(0, rec.n_samples), whole.q, err_msg=name)
    np.testing.assert_array_equal(np.load(tmp_path / "rec" / "gyr_dps.npy"), rec.gyr_dps)
    with pytest.raises(ValueError, match="give out"):
        orient(src, p01.periods, p01.run_params)
