"""The offline estimator over chunks with its state carried equals the whole-recording run
(issue 24, bounded memory): several chunk sizes, a chunk boundary at the fastest
movement, a gap, bad samples on a boundary, and the orientation kept on disk."""

from __future__ import annotations

import numpy as np
import pytest

from eits.io.recording import segments_from_time
from eits.ondisk import NpyFile
from eits.orientation import OfflineParams, offline_orientation
from eits.orientation.offline import offline_chunked

#: The stated tolerance of the chunked run against the whole one (quaternion components;
#: the float32 output's step near 1 is 6e-8). Measured: 0 (the same bits).
TOL = 1e-6


@pytest.fixture(scope="module")
def day():
    """2 h of a simulated patient at 100 Hz (the first hours after surgery: the bed
    calibration, lying, the check-up's movement), with a 30 s gap after 1 h and bad
    samples, the drift left uncorrected (the estimator takes any rate)."""
    from eits.simulate import PatientParams, simulate_patient

    sim = simulate_patient(PatientParams(duration_h=2.0, fs_hz=100.0, checkup_h=1.5), seed=7)
    r = sim.recording
    keep = np.ones(r.n_samples, bool)
    gap = int(np.searchsorted(r.t_s, r.t_s[0] + 3600.0))
    keep[gap:gap + 3000] = False  # 30 s missing: a second segment
    t, acc, gyr = r.t_s[keep], r.acc_g[keep].copy(), r.gyr_dps[keep].copy()
    segments, _ = segments_from_time(t, 100.0)
    assert len(segments) == 2
    return t, acc, gyr, segments


def _chunked(t, acc, gyr, segments, chunk, out=None, params=None):
    out = np.empty((len(t), 4), np.float32) if out is None else out
    offline_chunked(lambda k0, k1: (acc[k0:k1], gyr[k0:k1], t[k0:k1]), len(t), out,
                    segments, params, chunk_samples=chunk)
    return out


def test_chunks_equal_the_whole_recording(day):
    t, acc, gyr, segments = day
    whole = offline_orientation(acc, gyr, t, segments)
    speed = np.linalg.norm(gyr, axis=1)
    fastest = int(np.argmax(speed[: int(segments["stop"][0])]))
    assert speed[fastest] > 20.0  # the boundary below falls inside a movement
    for chunk in (fastest, 7919, 100_000, 10 * 3600 * 100):
        q = _chunked(t, acc, gyr, segments, chunk)
        assert np.abs(q - whole).max() <= TOL, chunk


def test_bad_samples_on_a_chunk_boundary(day):
    """A NaN gyroscope and a NaN accelerometer on the first samples of a chunk (not
    integrated, weight 0: the carried state must skip them as the whole run does), with
    gating on."""
    t, acc, gyr, segments = day
    n, chunk = 200_000, 5000
    t, acc, gyr = t[:n], acc[:n].copy(), gyr[:n].copy()
    gyr[chunk] = np.nan
    acc[2 * chunk] = np.nan
    acc[2 * chunk + 1] = 0.0
    p = OfflineParams(gate_g=0.2)
    whole = offline_orientation(acc, gyr, t, params=p)
    assert np.abs(_chunked(t, acc, gyr, None, chunk, params=p) - whole).max() <= TOL


def test_chunks_shorter_than_the_start_window(day):
    """Chunks of 37 samples, fewer than the 10 tau of the forward start state and than
    the first still_s of the tilt: the start reads its own window."""
    t, acc, gyr, _ = day
    n = 6000
    whole = offline_orientation(acc[:n], gyr[:n], t[:n])
    assert np.abs(_chunked(t[:n], acc[:n], gyr[:n], None, 37) - whole).max() <= TOL


def test_orientation_kept_on_disk(day, tmp_path):
    """The output as a .npy file mapped one window at a time: the same result, readable
    with np.load."""
    t, acc, gyr, segments = day
    whole = offline_orientation(acc, gyr, t, segments)
    store = NpyFile.create(tmp_path / "q.npy", (len(t), 4), np.float32)
    _chunked(t, acc, gyr, segments, 50_000, out=store)
    assert np.abs(np.load(tmp_path / "q.npy", mmap_mode="r") - whole).max() <= TOL
