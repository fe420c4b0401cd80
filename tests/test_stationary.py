"""Still-period detection against the simulated truth; reviewed CSV round trip."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from eits.io import DeviceInfo, Recording
from eits.simulate import PatientParams, simulate_patient
from eits.stationary import StationaryParams, detect, read_periods, write_periods


@pytest.fixture(scope="module")
def sim():
    return simulate_patient(PatientParams(duration_h=0.75, checkup_h=0.3), seed=8)


def test_detected_periods_are_truly_still(sim):
    rec, truth = sim.recording, sim.truth
    periods = detect(rec)
    assert len(periods) >= 3
    still = np.zeros(rec.n_samples, dtype=bool)
    for r in truth.still.itertuples():
        still[r.start : r.stop] = True
    det = np.zeros(rec.n_samples, dtype=bool)
    for r in periods.itertuples():
        det[r.start : r.stop] = True
    precision = (det & still).sum() / det.sum()
    recall = (det & still).sum() / still.sum()
    assert precision > 0.97 and recall > 0.9
    # mean gyro of a period is the bias there
    p = periods.iloc[np.argmax(periods.duration_s)]
    sl = slice(int(p.start), int(p.stop))
    bias = truth.bias_at(rec.t_s[sl]).mean(axis=0)
    np.testing.assert_allclose(p[["gyr_x_dps", "gyr_y_dps", "gyr_z_dps"]].astype(float), bias,
                               atol=0.02)
    assert np.isclose(np.linalg.norm(p[["grav_x", "grav_y", "grav_z"]].astype(float)), 1)


def test_short_pauses_found_as_well_as_long_ones():
    fs = 200.0
    rng = np.random.default_rng(0)
    pattern = [("move", 5), ("still", 2.0), ("move", 3), ("still", 5.0), ("move", 4),
               ("still", 60.0), ("move", 2), ("still", 1.0), ("move", 2)]
    gyr, truth = [], []
    for kind, dur in pattern:
        n = int(dur * fs)
        g = rng.normal(0, 0.1, (n, 3)) + [0.4, -0.3, 0.2]  # noise + zero bias
        if kind == "move":
            g += 20 * np.sin(np.arange(n) / fs * 2 * np.pi)[:, None]
        gyr.append(g)
        truth.append((kind, dur))
    gyr = np.vstack(gyr).astype(np.float32)
    n = len(gyr)
    acc = np.tile(np.float32([0, 0, 1]), (n, 1)) + rng.normal(0, 0.002, (n, 3)).astype(np.float32)
    dev = DeviceInfo(1, 1, 0x64, "AX6", 56, fs, 8.0, 1000.0)
    blocks = pd.DataFrame({"sample_start": [0], "sample_count": [n], "temp_c": [30.0]})
    segs = pd.DataFrame({"start": [0], "stop": [n], "t_start_s": [0.0], "t_end_s": [n / fs],
                         "n_samples": [n], "fs_hz": [fs]})
    rec = Recording(np.arange(n) / fs, acc, gyr, blocks, segs, dev)
    periods = detect(rec, StationaryParams(min_duration_s=1.5))
    assert len(periods) == 3  # the 2 s, 5 s and 60 s pauses; not the 1 s one
    np.testing.assert_allclose(periods.duration_s, [2.0, 5.0, 60.0], atol=1.0)
    np.testing.assert_allclose(periods[["gyr_x_dps", "gyr_y_dps", "gyr_z_dps"]].iloc[2],
                               [0.4, -0.3, 0.2], atol=0.01)


def test_deterministic_and_csv_round_trip(sim, tmp_path):
    a = detect(sim.recording)
    b = detect(sim.recording)
    assert a.equals(b)
    path = tmp_path / "periods.csv"
    write_periods(a, path)
    back = read_periods(path, sim.recording)
    np.testing.assert_array_equal(back.start, a.start)
    np.testing.assert_array_equal(back.stop, a.stop)
    # a hand-edited file with times only works too
    path.write_text("t_start_s,t_end_s\n"
                    f"{a.t_start_s.iloc[0]},{a.t_end_s.iloc[0]}\n")
    assert len(read_periods(path, sim.recording)) == 1
    path.write_text("t_start_s,t_end_s\n1.0,2.0\n")
    with pytest.raises(ValueError, match="row 2 is empty or outside"):
        read_periods(path, sim.recording)


@pytest.fixture(scope="module")
def p01(project):
    """The project's p01 as the pipeline sees it before the still periods: read and
    calibrated (its sensor's cube calibration)."""
    import warnings

    from eits.calibration import apply, load_calibration
    from eits.io import read_cwa

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        rec = read_cwa(project / "data" / "raw" / "p01.cwa")
        return apply(rec, load_calibration(rec.device.device_id, project / "data" / "sensors"))


@pytest.mark.parametrize("chunk_s", [47.0, 900.0])
def test_chunked_on_disk_equals_whole(p01, tmp_path, chunk_s):
    """Detection, selection, the neighbour test, trimming and a reviewed file's periods
    over chunks on disk of 47 s and 15 min are the whole recording's to the last bit
    (the same kernels on the same samples), periods across chunk edges included; with and
    without a gyroscope."""
    from eits.chunks import OnDisk
    from eits.stationary import consistent, refine, still_periods

    src = OnDisk.from_recording(tmp_path / "r", p01, int(chunk_s * p01.fs_hz))
    found = detect(p01)
    edges = np.array([k0 for k0, _ in src.ranges()[1:]])
    spans = ((found.start.to_numpy()[:, None] < edges) & (found.stop.to_numpy()[:, None] > edges))
    assert spans.any(axis=1).sum() >= 1
    pd.testing.assert_frame_equal(detect(src), found, check_exact=True)
    a, b = still_periods(src), still_periods(p01)
    pd.testing.assert_frame_equal(a[0], b[0], check_exact=True)
    assert a[1] == b[1]
    np.testing.assert_array_equal(consistent(src, found), consistent(p01, found))
    pd.testing.assert_frame_equal(refine(src, found), refine(p01, found), check_exact=True)
    path = tmp_path / "periods.csv"
    write_periods(found, path)
    pd.testing.assert_frame_equal(read_periods(path, src), read_periods(path, p01),
                                  check_exact=True)
    acc_only = p01.replace(gyr_dps=None)
    src = OnDisk.from_recording(tmp_path / "a", acc_only, int(chunk_s * p01.fs_hz))
    pd.testing.assert_frame_equal(still_periods(src)[0], still_periods(acc_only)[0],
                                  check_exact=True)
