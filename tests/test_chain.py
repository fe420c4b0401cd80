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
