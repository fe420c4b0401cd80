"""The simulated study, the demo's registry entries, atomic writes and the simulate CLI."""

from __future__ import annotations

import tomllib
import warnings
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from eits.cli import main
from eits.config import PatientEntry, load_registry
from eits.io import read_cwa
from eits.simulate import PatientParams, Truth, make_demo, make_study, simulate_patient
from eits.simulate.demo import DEMO_DEVICE_ID, demo_patient_params
from eits.simulate.truth import write_simulation

REPO = Path(__file__).resolve().parents[2]
N = 3


@pytest.fixture(scope="module")
def study(tmp_path_factory):
    raw = tmp_path_factory.mktemp("study") / "data" / "raw"
    registry = make_study(raw, N, seed=1, hours=0.5, fs_hz=25.0)
    return raw, registry


def test_writes_n_recordings_with_truth_and_the_demo_cube(study):
    raw, registry = study
    assert registry == raw.parent / "study" / "patients.toml"
    for i in range(1, N + 1):
        assert (raw / "study" / f"s{i:02d}.cwa").stat().st_size > 100_000
        assert (raw / "study" / f"s{i:02d}.truth.npz").exists()
    assert (raw / "demo_cube.cwa").exists()
    assert not [p for p in raw.rglob("*") if p.name.endswith(".tmp")]
    table = pd.read_csv(raw / "study" / "study_truth.csv")
    assert list(table.id) == [f"s{i:02d}" for i in range(1, N + 1)]
    # detachment is more likely with lower realised early compliance
    t = table.sort_values("early_compliance_true")
    assert t.detachment_prob.is_monotonic_decreasing
    assert t.detachment_prob.iloc[0] > t.detachment_prob.iloc[-1]


def test_registry_text_and_parse(study):
    raw, registry = study
    text = registry.read_text()
    raw_toml = tomllib.loads(text)
    assert list(raw_toml["sensors"]) == [str(DEMO_DEVICE_ID)]
    cube = raw_toml["sensors"][str(DEMO_DEVICE_ID)]["cube_recording"]
    assert (registry.resolve().parent.parent / cube).resolve() == (raw / "demo_cube.cwa").resolve()
    for pid, p in raw_toml["patients"].items():
        s = p["study"]
        assert set(s) == {"graft_detachment", "rebubbling", "age_band", "sex", "eye"}
        assert isinstance(s["graft_detachment"], bool) and isinstance(s["rebubbling"], bool)
        assert not (s["rebubbling"] and not s["graft_detachment"])
        assert f'[patients.{pid}.study]' in text
    for key in ("graft_detachment", "rebubbling"):
        assert all(line in (f"{key} = true", f"{key} = false")
                   for line in text.splitlines() if line.startswith(key))
    if "study" not in PatientEntry.__dataclass_fields__:
        pytest.skip("eits.config does not parse [patients.<id>.study] yet")
    reg = load_registry(registry)
    assert sorted(reg.patients) == [f"s{i:02d}" for i in range(1, N + 1)]
    for entry in reg.patients.values():
        truth = Truth.load(entry.truth)
        pre_s = truth.params["pre_surgery_h"] * 3600
        assert pd.Timestamp(truth.params["start"]) == entry.surgery_end
        assert (entry.surgery_end - pd.Timestamp("1970-01-01")).total_seconds() == pytest.approx(
            truth.t0_epoch_s + pre_s, abs=1e-3)
        assert entry.removed == entry.surgery_end + pd.Timedelta(hours=0.5)
        assert entry.study["eye"] == entry.operated_eye
        assert entry.study["sex"] in ("F", "M") and entry.study["age_band"][2] == "-"
        # the bed calibration window lies in the truth's first still window after surgery
        lo, hi = entry.bed_calibration_s
        assert pre_s <= lo < hi <= pre_s + truth.params["calib_still_s"]


def test_some_patients_come_off_the_head(study):
    raw, _ = study
    states = [set(Truth.load(raw / "study" / f"s{i:02d}.truth.npz").states().status)
              for i in range(1, N + 1)]
    assert any("off head" in s for s in states)
    assert all({"before surgery", "worn", "after removal"} <= s for s in states)


def test_corrupt_stretch_is_skipped_by_the_reader(study):
    raw, _ = study
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        bad = read_cwa(raw / "study" / f"s{N:02d}.cwa")
        good = read_cwa(raw / "study" / "s01.cwa")
    skipped = bad.qc["skipped_blocks"]
    assert len(skipped) == 5
    assert set(skipped.reason) == {"zeroed block", "checksum"}
    assert len(good.qc["skipped_blocks"]) == 0
    ev = Truth.load(raw / "study" / f"s{N:02d}.truth.npz").events
    assert (ev.kind == "corrupt_blocks").sum() == 1
    assert len(bad.segments) == 2  # a gap where the blocks were


def test_demo_registry_matches_the_simulated_demo():
    reg = tomllib.loads((REPO / "data" / "patients.toml").read_text())
    demo = reg["patients"]["demo"]
    p = demo_patient_params()
    assert pd.Timestamp(demo["surgery_end"]) == pd.Timestamp(p.start)
    if "sensor_removed" in demo:
        assert pd.Timestamp(demo["sensor_removed"]) == pd.Timestamp(p.start) + pd.Timedelta(
            hours=p.removal_h)
    lo, hi = demo["bed_calibration_s"]
    assert p.pre_surgery_h * 3600 <= lo < hi <= p.pre_surgery_h * 3600 + p.calib_still_s
    bench = reg["bench"]["demo-bench-8h"]
    assert bench["recording"] == "data/raw/demo_bench2.cwa"
    assert bench["reference_periods_min"] == [[60 * h, 60 * h + 5] for h in range(9)]


def test_make_demo_writes_both_bench_recordings(tmp_path):
    out = make_demo(tmp_path, hours=0.1, bench_hours=1, bench2_hours=1, pre_surgery_h=0.05,
                    after_removal_h=0.02)
    names = sorted(Path(p).name for p in out)
    assert names == sorted(["demo_cube.cwa", "demo_cube.truth.npz", "demo_bench.cwa",
                            "demo_bench.truth.npz", "demo_bench2.cwa", "demo_bench2.truth.npz",
                            "demo.cwa", "demo.truth.npz"])
    b1, b2 = (Truth.load(tmp_path / f"{n}.truth.npz") for n in ("demo_bench", "demo_bench2"))
    assert b1.errors == b2.errors  # the same sensor
    assert not np.array_equal(b1.t_s[:10], b2.t_s[:10])
    st = Truth.load(tmp_path / "demo.truth.npz").states()
    assert st.status.iloc[0] == "before surgery" and st.status.iloc[-1] == "after removal"


def test_interrupted_write_keeps_the_old_files(tmp_path):
    sim = simulate_patient(PatientParams(duration_h=0.05, fs_hz=25.0, checkup_h=0.02), seed=1)
    cwa, truth = write_simulation(sim, tmp_path / "p.cwa")
    before = cwa.read_bytes(), truth.read_bytes()

    def interrupt(_tmp):
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        write_simulation(sim, tmp_path / "p.cwa", damage=interrupt)
    assert (cwa.read_bytes(), truth.read_bytes()) == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["p.cwa", "p.truth.npz"]


@pytest.mark.parametrize("argv, text", [
    (["simulate", "patient", "--fs", "0"], "--fs 0"),
    (["simulate", "patient", "--fs", "10"], "--fs 10: not a .cwa sample rate"),
    (["simulate", "patient", "x.cwa", "--set", "side_turns_per_h_day=abc"],
     "--set side_turns_per_h_day=abc: side_turns_per_h_day takes a number"),
    (["simulate", "patient", "x.cwa", "--set", "unknown=1"],
     "--set unknown=1: 'unknown' is not a PatientParams or SensorErrors field"),
    (["simulate", "patient", "x.cwa", "--set", "gyr_bias_dps=[1,2]"], "a list of 3 numbers"),
    (["simulate", "patient", "x.cwa", "--set", "nod_cycles=1.5"], "nod_cycles takes a whole"),
    (["simulate", "patient", "x.cwa", "--start", "02/03/2026"], "--start 02/03/2026"),
    (["simulate", "cube", "x.cwa", "--set", "prone_prob=0.1"], "simulate patient` only"),
    (["simulate", "bench", "x.cwa", "--hours", "0.5"], "--hours 0.5"),
    (["simulate", "patient", "x.cwa", "--set", "off_head_spells=[[0.01,0.1]]", "--hours",
      "0.5"], "off_head_spells"),
    (["demo", "--study", "0"], "--study 0"),
])
def test_cli_errors_are_one_line(argv, text, capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert text in err and "\n" not in err and "Traceback" not in err
    assert not list(tmp_path.rglob("*.cwa"))


def test_cli_study_defaults_to_data_raw_and_simulate_to_data_simulated(tmp_path, monkeypatch,
                                                                       capsys):
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("EITS_REGISTRY", str(tmp_path / "none.toml"))
    assert main(["demo", "--study", "1", "--hours", "0.1", "--seed", "3", "--no-multi-day"]) == 0
    assert (tmp_path / "data" / "raw" / "study" / "s01.cwa").exists()
    assert (tmp_path / "data" / "study" / "patients.toml").exists()
    assert main(["simulate", "patient", "--hours", "0.05", "--fs", "25",
                 "--set", "off_head_spells=[]"]) == 0
    assert (tmp_path / "data" / "simulated" / "sim_patient_0.cwa").exists()
    assert (tmp_path / "data" / "simulated" / "sim_patient_0.truth.npz").exists()
    assert not (tmp_path / "data" / "raw" / "sim_patient_0.cwa").exists()


def test_registry_beside_data_reuses_the_repository_layout(tmp_path):
    """A registry at <root>/data/<name>.toml has the usual root: paths start with data/raw."""
    raw = tmp_path / "data" / "raw"
    reg = make_study(raw, 1, seed=2, hours=0.1, fs_hz=25.0, registry=tmp_path / "data" / "s.toml")
    t = tomllib.loads(reg.read_text())
    assert t["patients"]["s01"]["recording"] == "data/raw/study/s01.cwa"
    assert t["sensors"][str(DEMO_DEVICE_ID)]["cube_recording"] == "data/raw/demo_cube.cwa"


def test_truth_files_without_day_states_still_load(tmp_path):
    sim = simulate_patient(PatientParams(duration_h=0.05, fs_hz=25.0, checkup_h=0.02), seed=1)
    _, path = write_simulation(sim, tmp_path / "p.cwa")
    with np.load(path) as z:
        old = {k: z[k] for k in z.files if k not in ("status", "mount_index", "mounts",
                                                       "t0_epoch_s")}
    with open(tmp_path / "old.truth.npz", "wb") as f:
        np.savez_compressed(f, **old)
    back = Truth.load(tmp_path / "old.truth.npz")
    assert set(back.states().status) == {"worn"}
    np.testing.assert_allclose(back.mounts[0], sim.truth.q_mount)
    assert back.t0_epoch_s == pytest.approx(sim.truth.t0_epoch_s)


def test_the_demo_study_holds_every_case_of_a_living_head(tmp_path):
    """s01 re-taped after a pillow spell the registry does not list, s02 still sleep, s03
    a warm pillow, s04 the bedside table, s05 a recording that starts on the head."""
    import pandas as pd

    from eits.simulate import make_study

    reg = make_study(tmp_path / "raw", 5, seed=4, hours=3.0, fs_hz=25.0,
                     registry=tmp_path / "data" / "s.toml")
    truth = pd.read_csv(tmp_path / "raw" / "study" / "study_truth.csv").set_index("id")
    assert truth.loc["s01", "off_head_places"].startswith("pillow")
    assert truth.loc["s01", "noted_in_registry"] == 0
    assert "[patients.s01]" in reg.read_text() and "off_head" not in reg.read_text().split(
        "[patients.s01]")[1].split("[patients.s02]")[0]
    assert isinstance(truth.loc["s02", "still_sleep_h"], str)
    assert truth.loc["s03", "off_head_places"].startswith("warm pillow")
    assert truth.loc["s04", "off_head_places"].startswith("table")
    assert bool(truth.loc["s05", "starts_on_head"])
