"""Calibration over a recording in chunks (eits.chunks.OnDisk): apply and the free-living
fit give, sample for sample, what they give on the whole recording."""

from __future__ import annotations

import dataclasses
import warnings

import numpy as np
import pandas as pd
import pytest

from eits.calibration import CalibrationWarning, SensorCalibration, apply, load_calibration
from eits.calibration.freeliving import (
    FreeLivingFit,
    acc_from_recording,
    calibrate_from_recording,
    start_check,
    still_windows,
)
from eits.chunks import OnDisk
from eits.io import read_cwa

#: Chunks of about 47 s and 15 min.
CHUNK_S = (47.0, 900.0)


def _disk(tmp_path, rec, chunk_s):
    disk = OnDisk.from_recording(tmp_path / f"c{chunk_s:g}", rec, int(chunk_s * rec.fs_hz))
    assert len(disk.ranges()) > 3
    return disk


@pytest.fixture(scope="module")
def raw(project):
    return read_cwa(project / "data" / "raw" / "p01.cwa")


@pytest.fixture(scope="module")
def cal(project, raw):
    return load_calibration(raw.device.device_id, project / "data" / "sensors")


@pytest.fixture(scope="module")
def bench(project):
    """The 1 h bench recording, warmed: poses over the whole sphere and a temperature term
    (as tests/calibration/test_freeliving.py makes it), so the fit is used."""
    rec = read_cwa(project / "data" / "raw" / "bench.cwa")
    temp = rec.temp_c(120.0)
    b = np.array([0.002, -0.0015, 0.0], np.float32)
    return rec.replace(acc_g=rec.acc_g + (temp[:, None] - np.float32(25.0)) * b)


@pytest.mark.parametrize("chunk_s", CHUNK_S)
def test_apply_in_chunks_equals_the_whole(raw, cal, tmp_path, chunk_s):
    matrix = dataclasses.replace(cal, gyr_matrix=((1.01, 0.002, 0.0), (0.0, 0.99, -0.003),
                                                  (0.001, 0.0, 1.0)))
    for c in (cal, matrix):
        whole = apply(raw, c)
        disk = _disk(tmp_path / str(c.gyr_matrix is None), raw, chunk_s)
        assert apply(disk, c, inplace=True) is disk
        np.testing.assert_array_equal(disk.meta.acc_g, whole.acc_g)
        np.testing.assert_array_equal(disk.meta.gyr_dps, whole.gyr_dps)
        assert disk.meta.history[-1] == whole.history[-1] == "calibrated"
    with pytest.raises(ValueError, match="in place"):
        apply(disk, cal)


@pytest.mark.parametrize("chunk_s", CHUNK_S)
def test_still_windows_in_chunks_equal_the_whole(raw, cal, tmp_path, chunk_s):
    rec = apply(raw, cal)
    disk = _disk(tmp_path, rec, chunk_s)
    whole = still_windows(rec)
    assert len(whole) > 100
    pd.testing.assert_frame_equal(still_windows(disk), whole, check_exact=True)


@pytest.mark.parametrize("chunk_s", CHUNK_S)
def test_the_free_living_fit_in_chunks_equals_the_whole(bench, tmp_path, chunk_s):
    """The windows' statistics are the whole run's to the bit, so the fit on them is too,
    and its correction (temperature terms from the whole blocks table) is per sample."""
    fit = acc_from_recording(bench)
    assert fit.ok and any(fit.temp_axes), fit.reason
    disk = _disk(tmp_path, bench, chunk_s)
    fit_c = acc_from_recording(disk)
    assert fit_c.summary() == fit.summary()
    pd.testing.assert_frame_equal(fit_c.windows, fit.windows, check_exact=True)
    for name in ("offset_g", "gain", "temp_coeff_g_per_c"):
        np.testing.assert_array_equal(getattr(fit_c, name), getattr(fit, name))
    bare = SensorCalibration(device_id=1)  # no accelerometer values: the fit is applied
    out, cal, _ = calibrate_from_recording(bench, bare, inplace=False)
    back, cal_c, _ = calibrate_from_recording(disk, bare)
    assert back is disk and cal_c == cal
    np.testing.assert_array_equal(disk.meta.acc_g, out.acc_g)
    assert disk.meta.history[-1] == "accelerometer free-living fit"


def test_the_check_in_chunks_runs_beside_changes_to_the_samples(bench, tmp_path):
    """start_check reads the windows now and fits in a second thread: changing the
    samples in place before ``finish()`` does not change the fit."""
    wrong = dataclasses.replace(SensorCalibration(device_id=bench.device.device_id),
                                acc_offset_g=(0.02, 0.0, 0.0), acc_method="given")
    rec = apply(bench, wrong)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        expected = start_check(rec, wrong)()
    disk = _disk(tmp_path, rec, 47.0)
    finish = start_check(disk, wrong)
    for _, chunk in disk.chunks(writable=True):
        chunk.acc_g[...] = 0.0
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        fit = finish()
    assert any(issubclass(w.category, CalibrationWarning) and "offset x" in str(w.message)
               for w in caught)
    assert fit.summary() == expected.summary()


def test_a_refused_fit_is_not_applied_to_chunks(raw, cal, tmp_path):
    disk = _disk(tmp_path, apply(raw, cal), 900.0)
    with pytest.raises(ValueError, match="refused"):
        FreeLivingFit(False, "too few windows").apply(disk, inplace=True)
