"""Micro-motion of a living head against the sensor's own noise floor (eits.micromotion)."""

from __future__ import annotations

import numpy as np
import pytest

from eits.io import read_cwa
from eits.micromotion import MicroMotionParams, micro_motion
from eits.wear import WearParams

BROAD = __import__("pathlib").Path(__file__).parent.parent.parent / "shared" / "data" / \
    "broad-dev" / "03_undisturbed_slow_rotation_C.cwa"
AX6_DENSITY = 0.007  # deg/s/sqrt(Hz): the noise of a sample is this times sqrt(fs)


def _signals(seconds, fs, amp_deg=0.0, f_hz=0.25, seed=0):
    rng = np.random.default_rng(seed)
    n = int(seconds * fs)
    t = np.arange(n) / fs
    gyr = rng.normal(0, AX6_DENSITY * np.sqrt(fs), (n, 3)) + [0.3, -0.2, 0.1]  # and bias
    acc = rng.normal(0, 0.00018 * np.sqrt(fs), (n, 3)) + [0.0, 0.0, 1.0]
    # a nod about x: angle amp sin(2 pi f t), rate its derivative; gravity tilts with it
    ang = np.radians(amp_deg) * np.sin(2 * np.pi * f_hz * t)
    gyr[:, 0] += amp_deg * 2 * np.pi * f_hz * np.cos(2 * np.pi * f_hz * t)
    acc[:, 1] += np.sin(ang)
    return t, gyr, acc


def _median_r(t, gyr, acc, fs, key="micro_gyr_breath"):
    ep = t[0] + np.arange(int(t[-1] - t[0]))
    return float(np.nanmedian(micro_motion(t, gyr, acc, fs, ep)[key]))


@pytest.mark.parametrize("fs", [25.0, 50.0, 100.0, 200.0, 400.0])
def test_noise_alone_is_absent_and_a_faint_breath_is_present(fs):
    wp = WearParams()
    quiet = _median_r(*_signals(600, fs), fs)
    faint = _median_r(*_signals(600, fs, amp_deg=0.02, f_hz=0.15, seed=1), fs)
    assert quiet < wp.micro_absent < wp.micro_present < faint


def test_independent_of_the_mount():
    t, gyr, acc = _signals(300, 100.0, amp_deg=0.05)
    from scipy.spatial.transform import Rotation

    r = Rotation.from_euler("xyz", [30, -50, 70], degrees=True).as_matrix()
    ep = t[0] + np.arange(300)
    a = micro_motion(t, gyr, acc, 100.0, ep)
    b = micro_motion(t, gyr @ r.T, acc @ r.T, 100.0, ep)
    for k in a:
        np.testing.assert_allclose(a[k], b[k], rtol=1e-4)


def test_a_real_sensor_at_rest_shows_no_micro_motion():
    """The first rest of a real BROAD trial (IMU on a table, 200 Hz): noise only."""
    if not BROAD.exists():
        pytest.skip("../shared/data/broad-dev is not beside the repository")
    rec = read_cwa(BROAD)
    n = int(28 * rec.fs_hz)  # the rest before the movement
    ep = rec.t_s[0] + np.arange(28)
    r = micro_motion(rec.t_s[:n], rec.gyr_dps[:n], rec.acc_g[:n], rec.fs_hz, ep,
                     MicroMotionParams(window_s=25.0, hop_s=1.0))
    assert np.nanmax(r["micro_gyr_breath"]) < WearParams().micro_absent


def test_short_input_and_no_gyroscope_give_nan_not_an_error():
    t, gyr, acc = _signals(30, 50.0)
    out = micro_motion(t, gyr, acc, 50.0, t[0] + np.arange(30))
    assert all(np.isnan(v).all() for v in out.values())
    t, gyr, acc = _signals(200, 50.0, amp_deg=0.1)
    out = micro_motion(t, None, acc, 50.0, t[0] + np.arange(200))
    assert np.isnan(out["micro_gyr_breath"]).all()
    assert np.nanmedian(out["micro_acc_breath"]) > WearParams().micro_present


@pytest.mark.parametrize("chunk_s", [47.0, 900.0])
def test_chunked_on_disk_equals_whole(project, tmp_path, chunk_s):
    """The micro-motion of p01 (calibrated, as the pipeline takes it) over chunks on disk
    of 47 s and 15 min is the whole recording's to the last bit: each block mean is the
    same sum of the same samples, so the decimated series and its spectra are too."""
    import warnings

    from eits.calibration import apply, load_calibration
    from eits.chunks import OnDisk
    from eits.epochs import epoch_starts
    from eits.micromotion import micro_motion_chunks

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        rec = read_cwa(project / "data" / "raw" / "p01.cwa")
        rec = apply(rec, load_calibration(rec.device.device_id, project / "data" / "sensors"))
    ep = epoch_starts(rec, 1.0)
    src = OnDisk.from_recording(tmp_path / "r", rec, int(chunk_s * rec.fs_hz))
    assert len(src.ranges()) > 3
    for gyro in (True, False):
        whole = micro_motion(rec.t_s, rec.gyr_dps if gyro else None, rec.acc_g, rec.fs_hz, ep)
        chunked = micro_motion_chunks(src if gyro else OnDisk.from_recording(
            tmp_path / "a", rec.replace(gyr_dps=None), src.chunk_samples), ep)
        assert np.isfinite(whole["micro_acc_breath"]).mean() > 0.9
        for k in whole:
            np.testing.assert_array_equal(chunked[k], whole[k])
