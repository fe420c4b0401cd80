"""Shared fixtures: the real recordings and small simulated ones."""

from __future__ import annotations

import os
import warnings
from pathlib import Path

import numpy as np
import pytest

HERE = Path(__file__).parent
TEST_DATA = HERE / "data"
EXTERNAL = HERE.parent.parent / "shared" / "data" / "external"


def real_file(name: str) -> Path:
    """A real recording: the copy in tests/data, else ../shared/data/external; skip if neither."""
    for folder in (TEST_DATA, EXTERNAL):
        if (folder / name).exists():
            return folder / name
    pytest.skip(f"{name} is in neither tests/data nor ../shared/data/external")


@pytest.fixture
def real():
    return real_file


DEVICE = 4321


@pytest.fixture(scope="session")
def project(tmp_path_factory):
    """A temporary study folder: a 1 h simulated patient p01, its sensor's cube and a
    1 h bench recording, the calibration, and a registry (EITS_REGISTRY points to it)."""
    from eits.calibration import estimate_from_cube
    from eits.io import read_cwa
    from eits.simulate import (
        PatientParams,
        SensorErrors,
        simulate_bench,
        simulate_cube,
        simulate_patient,
        write_simulation,
    )

    root = tmp_path_factory.mktemp("project")
    raw = root / "data" / "raw"
    e = SensorErrors.random(np.random.default_rng(5))
    write_simulation(simulate_cube(e, seed=1, device_id=DEVICE), raw / "cube.cwa")
    write_simulation(simulate_bench(e, hours=1, seed=2, device_id=DEVICE), raw / "bench.cwa")
    p = PatientParams(duration_h=1.0, start="2026-03-02 22:40:00", checkup_h=0.4,
                      toilet_visits=0, side_turns_per_h_day=4, side_turns_per_h_night=4)
    write_simulation(simulate_patient(p, e, seed=3, device_id=DEVICE), raw / "p01.cwa")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        estimate_from_cube(read_cwa(raw / "cube.cwa")).calibration.save(root / "data" / "sensors")
    (root / "data" / "patients.toml").write_text(f"""
[sensors."{DEVICE}"]
cube_recording = "data/raw/cube.cwa"

[patients.p01]
recording = "data/raw/p01.cwa"
sensor = {DEVICE}
surgery_end = "2026-03-02T22:40:00"
operated_eye = "left"
truth = "data/raw/p01.truth.npz"

[bench.b01]
recording = "data/raw/bench.cwa"
sensor = {DEVICE}
reference_periods_min = [[0, 5], [60, 65]]
""")
    old = os.environ.get("EITS_REGISTRY")
    os.environ["EITS_REGISTRY"] = str(root / "data" / "patients.toml")
    yield root
    if old is None:
        os.environ.pop("EITS_REGISTRY")
    else:
        os.environ["EITS_REGISTRY"] = old




def simulated_folder(root: Path, params, *, seed: int = 9, device: int = 4323,
                     mutate=None, entry: str = "", surgery_end=None) -> Path:
    """A study folder in ``root``: a cube and the calibration of sensor ``device``, one
    simulated patient ``p`` (``params``: a PatientParams, surgery end = its ``start``
    unless ``surgery_end`` is given, removal at ``removal_h``), its recording changed by ``mutate(recording)`` before it is
    written (a sensor fault, say); ``entry`` adds lines to the patient's entry. Returns
    the registry path."""
    import pandas as pd

    from eits.calibration import estimate_from_cube
    from eits.io import read_cwa
    from eits.simulate import SensorErrors, simulate_cube, simulate_patient, write_simulation

    raw = root / "data" / "raw"
    e = SensorErrors.random(np.random.default_rng(seed + 1))
    write_simulation(simulate_cube(e, seed=seed + 2, device_id=device), raw / "cube.cwa")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        estimate_from_cube(read_cwa(raw / "cube.cwa")).calibration.save(root / "data" / "sensors")
    sim = simulate_patient(params, e, seed=seed, device_id=device)
    if mutate is not None:
        mutate(sim.recording)
    write_simulation(sim, raw / "p.cwa")
    end = pd.Timestamp(params.start) + pd.Timedelta(hours=params.removal_h or params.duration_h)
    start = pd.Timestamp(surgery_end or params.start)
    reg = root / "data" / "patients.toml"
    reg.write_text(f"""
[sensors."{device}"]
cube_recording = "data/raw/cube.cwa"

[patients.p]
recording = "data/raw/p.cwa"
sensor = {device}
surgery_end = "{start.isoformat()}"
sensor_removed = "{end.isoformat()}"
operated_eye = "right"
truth = "data/raw/p.truth.npz"
{entry}
""")
    return reg


def soup(html: str):
    from bs4 import BeautifulSoup

    return BeautifulSoup(html, "html.parser")


def assert_titled_in_a_language_with_alt_text(html: str, *names: str) -> None:
    """The page's <title> holds each of ``names`` (the page and whom it is about), the
    page has a language, and every image a text alternative of its own."""
    page = soup(html)
    title = page.title.get_text() if page.title else ""
    for name in names:
        assert name.lower() in title.lower(), (name, title)
    assert page.html.get("lang") == "en"
    assert "No description has been provided" not in html
    images = page.find_all("img")
    assert images and all(img.get("alt", "").strip() not in ("", "figure")
                          for img in images), [img.get("alt") for img in images]
