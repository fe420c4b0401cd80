"""What the toolkit promises about data: no command deletes or writes what it does not own,
an interrupted or concurrent run leaves complete outputs, the cache key follows content,
errors are one line (README, "What the toolkit promises")."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pandas as pd
import pytest

from eits import fsutil
from eits.cli import main


def run_cli(*args) -> tuple[int, str]:
    """Run ``eits`` in a child process; (exit status, stderr)."""
    p = subprocess.run([sys.executable, "-m", "eits.cli", *args], capture_output=True,
                       text=True, timeout=300, env={**os.environ})
    return p.returncode, p.stderr


# --------------------------------------------------------------------------- destroying data
@pytest.mark.parametrize("bad", ["../x", ".", "", "..", "a/b", "p 1", "über"])
def test_report_with_a_bad_id_touches_nothing(project, bad, capsys):
    reports = project / "reports"
    (reports / "p01").mkdir(parents=True, exist_ok=True)
    (reports / "p01" / "keep.txt").write_text("x")
    sibling = project / "x"
    sibling.mkdir(exist_ok=True)
    (sibling / "file").write_text("precious")
    before = sorted(str(p) for p in project.rglob("*"))
    assert main(["report", bad]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err and "letters, digits" in err
    assert sorted(str(p) for p in project.rglob("*")) == before


def test_unknown_patient_is_refused_before_anything_is_written(project, capsys):
    before = sorted(str(p) for p in project.rglob("*"))
    assert main(["report", "p99"]) == 2
    assert "no patient 'p99'" in capsys.readouterr().err
    assert sorted(str(p) for p in project.rglob("*")) == before


def test_remove_owned_deletes_only_what_the_manifest_lists_unchanged(tmp_path):
    root = tmp_path / "interim"
    folder = root / "p1"
    folder.mkdir(parents=True)
    fsutil.write_text(folder / "0123456789abcdef.json", "{}", owned="cache:0123456789abcdef")
    fsutil.write_text(folder / "fedcba9876543210.json", "{}", owned="cache:fedcba9876543210")
    (folder / "abcdefghijklmnop.json").write_text("a person's file, a 16-character stem")
    (folder / "notes.txt").write_text("a person's file")
    (folder / "sub").mkdir()
    (folder / "fedcba9876543210.json").write_text('{"edited": 1}')  # ours, edited since
    manifest = json.loads((folder / fsutil.MANIFEST).read_text())
    assert set(manifest["files"]) == {"0123456789abcdef.json", "fedcba9876543210.json"}
    removed = fsutil.remove_owned(folder, root, rmdir=True)
    assert [p.name for p in removed] == ["0123456789abcdef.json"]
    assert sorted(p.name for p in folder.iterdir()) == [
        "abcdefghijklmnop.json", "fedcba9876543210.json", "notes.txt", "sub"]
    assert (folder / "fedcba9876543210.json").read_text() == '{"edited": 1}'
    assert fsutil.owned_files(folder) == {}  # the edited file is no longer ours
    for outside in (root, tmp_path, root / ".." / "elsewhere"):
        with pytest.raises(fsutil.SafetyError, match="not inside"):
            fsutil.remove_owned(outside, root)
    link = root / "link"
    link.symlink_to(tmp_path)  # a symlink out of the owned folder is followed and refused
    with pytest.raises(fsutil.SafetyError):
        fsutil.remove_owned(link, root)


def test_cache_rebuild_keeps_files_it_did_not_write(project):
    from eits.params import PipelineParams
    from eits.pipeline import process

    folder = project / "data" / "interim" / "p01"
    process("p01", progress=False)
    (folder / "my_notes.txt").write_text("kept")
    review = folder / "periods_for_review.csv"
    edited = review.read_text() + "\n"  # a reviewer edits the file in place
    review.write_text(edited)
    res = process("p01", params=PipelineParams(drift_model="nmni"), progress=False)
    assert (folder / "my_notes.txt").read_text() == "kept"
    assert review.read_text() == edited
    assert any("periods_for_review.csv was edited" in w for w in res.warnings)
    assert len(list(folder.glob("????????????????.json"))) == 1  # only the newest key


def test_convert_refuses_to_overwrite_raw_or_input(project, tmp_path, capsys):
    src = project / "data" / "raw" / "p01.cwa"
    size = src.stat().st_size
    assert main(["convert", str(src), str(src), "--format", "csv"]) == 2
    assert "is the input file" in capsys.readouterr().err
    assert main(["convert", str(src), str(project / "data" / "raw" / "p01.parquet")]) == 2
    assert "raw-data folder" in capsys.readouterr().err
    out = tmp_path / "p01.parquet"
    out.write_text("old")
    assert main(["convert", str(src), str(out)]) == 2
    assert "--force" in capsys.readouterr().err and out.read_text() == "old"
    assert main(["convert", str(src), str(out), "--force"]) == 0
    assert len(pd.read_parquet(out)) > 1000 and src.stat().st_size == size
    assert not list((project / "data" / "raw").glob("*.parquet"))


def test_interrupted_convert_leaves_the_old_file(project, tmp_path, monkeypatch):
    src = project / "data" / "raw" / "p01.cwa"
    out = tmp_path / "old.csv"
    out.write_text("old complete file")

    def interrupted(self, path, **kw):
        Path(path).write_text("partial")
        raise KeyboardInterrupt

    monkeypatch.setattr(pd.DataFrame, "to_csv", interrupted)
    assert main(["convert", str(src), str(out), "--force"]) == 130
    assert out.read_text() == "old complete file"
    assert [p.name for p in tmp_path.iterdir()] == ["old.csv"]  # no temporary file left


def test_second_run_of_a_patient_is_refused_while_one_runs(project):
    from eits.reporting import build_patient_report

    reports = project / "reports-lock"
    reports.mkdir()
    with fsutil.exclusive(reports / ".p01.lock", "a report of patient p01"):
        with pytest.raises(fsutil.SafetyError, match="already running"):
            build_patient_report("p01", reports)
    assert not (reports / "p01").exists()


def test_lock_is_released_by_a_killed_process(tmp_path):
    lock = tmp_path / ".p.lock"
    code = ("import sys, time; from eits import fsutil\n"
            f"with fsutil.exclusive({str(lock)!r}, 'x'):\n    print('in', flush=True); "
            "time.sleep(60)")
    p = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
    assert p.stdout.readline().strip() == "in"
    with pytest.raises(fsutil.SafetyError):
        with fsutil.exclusive(lock, "x"):
            pass
    p.kill()
    p.wait()
    with fsutil.exclusive(lock, "x"):
        pass


def test_atomic_path_keeps_the_old_file_on_any_error(tmp_path):
    f = tmp_path / "a.txt"
    f.write_text("old")
    with pytest.raises(KeyboardInterrupt), fsutil.atomic_path(f) as tmp:
        tmp.write_text("half")
        raise KeyboardInterrupt
    assert f.read_text() == "old" and [p.name for p in tmp_path.iterdir()] == ["a.txt"]


# --------------------------------------------------------------------------- cache key
def test_cache_key_follows_content_entry_and_code(project, tmp_path):
    from eits.config import load_registry
    from eits.pipeline import cache_key, code_hash

    reg = load_registry()
    entry = reg.patient("p01")
    kw = {"sensors_dir": reg.sensors_dir}
    from eits.params import PipelineParams

    p = PipelineParams()
    rec = entry.recording
    k0 = cache_key(entry, reg, p, recording_sha256=fsutil.file_sha256(rec), **kw)
    # same size and mtime, one byte of sample data changed: a different key
    copy = tmp_path / "copy.cwa"
    shutil.copy2(rec, copy)
    data = bytearray(copy.read_bytes())
    data[1024 + 512 * 5 + 100] ^= 0xFF
    copy.write_bytes(bytes(data))
    st = rec.stat()
    os.utime(copy, ns=(st.st_atime_ns, st.st_mtime_ns))
    assert copy.stat().st_size == st.st_size
    assert cache_key(entry, reg, p, recording_sha256=fsutil.file_sha256(copy), **kw) != k0
    import dataclasses

    moved = dataclasses.replace(entry, bed_calibration_s=(1.0, 40.0))
    assert cache_key(moved, reg, p, recording_sha256=fsutil.file_sha256(rec), **kw) != k0
    later = dataclasses.replace(entry, surgery_end=entry.surgery_end + pd.Timedelta("1min"))
    assert cache_key(later, reg, p, recording_sha256=fsutil.file_sha256(rec), **kw) != k0
    notes = dataclasses.replace(entry, notes="other words")  # notes change no result
    assert cache_key(notes, reg, p, recording_sha256=fsutil.file_sha256(rec), **kw) == k0
    assert cache_key(entry, reg, p.replace(**{"drift.temp_smooth_s": 30.0}),
                     recording_sha256=fsutil.file_sha256(rec), **kw) != k0
    # any change to the package's source is a new code hash (not only __version__)
    pkg = tmp_path / "eits"
    shutil.copytree(Path(__import__("eits").__file__).parent, pkg,
                    ignore=shutil.ignore_patterns("__pycache__"))
    h0 = code_hash(pkg)
    (pkg / "drift.py").write_text((pkg / "drift.py").read_text() + "\n# a change\n")
    code_hash.cache_clear()
    assert code_hash(pkg) != h0 and code_hash() != code_hash(pkg)


def test_bed_calibration_window_outside_the_recording_is_an_error(project, tmp_path):
    from eits.config import ConfigError, load_registry
    from eits.pipeline import process

    text = (project / "data" / "patients.toml").read_text()
    reg_path = project / "data" / "patients_bc.toml"
    reg_path.write_text(text.replace('surgery_end = "2026-03-02T22:40:00"',
                                     'surgery_end = "2026-03-02T22:40:00"\n'
                                     'bed_calibration_s = [9000, 9040]'))
    with pytest.raises(ConfigError, match=r"bed_calibration_s \[9000(\.0)?, 9040(\.0)?\] ends "
                                          "after the recording"):
        process("p01", registry=load_registry(reg_path), cache=False, progress=False)


# --------------------------------------------------------------------------- notebooks
def test_undeclared_notebook_parameter_is_an_error(project, tmp_path, capsys):
    out = tmp_path / "x.html"
    assert main(["notebook", "04_head_posture", "-p", "patinet=p01", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "no parameter(s) patinet" in err and "patient" in err and not out.exists()
    assert main(["notebook", "../tests/x", "--out", str(out)]) == 2
    assert "no notebook" in capsys.readouterr().err


def test_one_coercer_for_settings_and_notebook_parameters():
    """``eits._strict.typed`` is the one coercer (issue 23): command-line text read as the
    default's type, never a silent change, no NaN or inf (third hostile pass: ``--set
    epoch_s=NaN`` went through)."""
    from eits._strict import typed
    from eits.params import PipelineParams

    assert typed("save", "False", True) is False and typed("save", "true", False) is True
    assert typed("sensor", "0042", "5963777") == "0042"  # strings stay strings
    assert typed("sensor", "4321", 5963777) == 4321 and typed("x", "2", 1.5) == 2.0
    assert typed("night", '["22:00", "06:00"]', ("23:00", "07:00")) == ("22:00", "06:00")
    for name, value, default, match in (("save", "maybe", True, "True or False"),
                                        ("n", "2.5", 3, "expected int"),
                                        ("n", True, 3, "expected int"),
                                        ("x", "NaN", 1.0, "finite"),
                                        ("x", float("inf"), 1.0, "finite")):
        with pytest.raises(ValueError, match=match):
            typed(name, value, default)
    for item in ("epoch_s=NaN", "stationary.outlier_dps=Infinity"):
        with pytest.raises(ValueError, match="finite"):
            PipelineParams.from_assignments([item])


def test_a_bad_notebook_parameter_is_a_report_error():
    from eits.reporting import ReportError, run_notebook

    with pytest.raises(ReportError, match="True or False"):
        run_notebook("01_sensor_calibration", {"save": "maybe"}, "/nonexistent/x.html")


# --------------------------------------------------------------------------- errors
def test_cli_errors_are_one_line(tmp_path):
    cases = [
        (["info", str(tmp_path / "missing.cwa")], "missing.cwa"),
        (["info", str(tmp_path)], str(tmp_path)),
    ]
    for args, named in cases:
        rc, err = run_cli(*args)
        assert rc == 2, (args, err)
        assert err.count("\n") == 1 and "Traceback" not in err and named in err, (args, err)


def test_disk_full_is_one_line(project, tmp_path, monkeypatch, capsys):
    import errno

    def full(*a, **k):
        raise OSError(errno.ENOSPC, "No space left on device", str(tmp_path / "o.parquet"))

    monkeypatch.setattr(pd.DataFrame, "to_parquet", full)
    src = project / "data" / "raw" / "p01.cwa"
    assert main(["convert", str(src), str(tmp_path / "o.parquet")]) == 2
    err = capsys.readouterr().err
    assert "disk is full" in err and err.count("\n") == 1
    assert not list(tmp_path.iterdir())


def test_broken_pipe_is_not_an_error(project):
    src = project / "data" / "raw" / "p01.cwa"
    p = subprocess.run(f"{sys.executable} -m eits.cli info {src} | head -1", shell=True,
                       capture_output=True, text=True, timeout=120)
    assert p.stdout.startswith("file") and "Traceback" not in p.stderr
    assert "BrokenPipe" not in p.stderr


def test_debug_shows_the_traceback():
    p = subprocess.run([sys.executable, "-m", "eits.cli", "--debug", "report", "../x"],
                       capture_output=True, text=True, timeout=120)
    assert p.returncode != 0 and "Traceback" in p.stderr


# --------------------------------------------------------------------------- privacy, JSON
def test_report_pages_carry_no_absolute_paths_and_valid_json(project):
    from eits.reporting import build_patient_report

    out = build_patient_report("p01", project / "reports-privacy")
    old = os.umask(0o022)
    os.umask(old)
    assert out.stat().st_mode & 0o777 == 0o777 & ~old  # readable like any folder, not 0700
    for page in out.glob("*.html"):
        html = page.read_text()
        assert str(project) not in html, page.name
        assert os.path.expanduser("~") + "/" not in html or str(Path.home()) == "/", page.name

    def no_nan(x):
        raise AssertionError(f"summary.json holds {x}")

    s = json.loads((out / "summary.json").read_text(), parse_constant=no_nan)
    key = s["key"]
    for page in out.glob("0*.html"):
        assert key in page.read_text(), page.name  # every page names the one result it shows
    assert key in (out / "index.html").read_text()


def test_atomic_outputs_get_ordinary_permissions(tmp_path):
    old = os.umask(0o022)
    try:
        f = fsutil.write_text(tmp_path / "new.txt", "x")
        assert f.stat().st_mode & 0o777 == 0o644  # not mkstemp's private 0600
        os.chmod(f, 0o640)
        fsutil.write_text(f, "y")  # a replaced file keeps its mode
        assert f.stat().st_mode & 0o777 == 0o640
    finally:
        os.umask(old)


# --------------------------------------------------------------------------- reviewed periods
def test_reviewed_periods_file_is_used_and_never_rewritten(project, tmp_path):
    from eits.config import load_registry
    from eits.pipeline import process

    base = process("p01", progress=False)
    reviewed_dir = project / "data" / "reviewed"
    reviewed_dir.mkdir(exist_ok=True)
    reviewed = reviewed_dir / "p01_periods.csv"
    keep = base.periods.iloc[::2][["t_start_s", "t_end_s"]]  # a reviewer dropped every other
    keep.to_csv(reviewed, index=False, float_format="%.6f")
    text = reviewed.read_bytes()
    reg_path = project / "data" / "patients_reviewed.toml"
    reg_path.write_text((project / "data" / "patients.toml").read_text().replace(
        'surgery_end = "2026-03-02T22:40:00"',
        'surgery_end = "2026-03-02T22:40:00"\nperiods_file = "data/reviewed/p01_periods.csv"'))
    reg = load_registry(reg_path)
    res = process("p01", registry=reg, progress=False)
    assert len(res.periods) == len(keep) and res.key != base.key
    assert res.qc["periods"]["reviewed_file"] == "data/reviewed/p01_periods.csv"
    assert "data/reviewed/p01_periods.csv" in res.inputs
    again = process("p01", registry=reg, progress=False)
    assert again.from_cache and reviewed.read_bytes() == text
    reviewed.write_text(keep.iloc[:3].to_csv(index=False))  # the reviewer edits again
    assert process("p01", registry=reg, progress=False).key != res.key  # content is the key


def test_reviewed_periods_are_validated(project, tmp_path):
    from eits.io import read_cwa
    from eits.stationary import read_periods

    rec = read_cwa(project / "data" / "raw" / "p01.cwa")
    t = rec.t_s
    f = tmp_path / "p.csv"
    f.write_text(f"t_start_s,t_end_s\n{t[100]},{t[5000]}\n{t[4000]},{t[9000]}\n")
    with pytest.raises(ValueError, match="rows 2 and 3 overlap"):
        read_periods(f, rec)
    f.write_text(f"t_start_s,t_end_s\n{t[100]},{t[-1] + 3600}\n")
    with pytest.raises(ValueError, match="outside the recording"):
        read_periods(f, rec)
    f.write_text(f"t_start_s,t_end_s\n{t[500]},{t[100]}\n")
    with pytest.raises(ValueError, match="must be after"):
        read_periods(f, rec)


@pytest.mark.parametrize("times, msg", [(["1.0", "1.0", "1.0"], "does not increase"),
                                        (["1.0", "nan", "3.0"], "row 2: the time is empty"),
                                        (["1.0", "", "3.0"], "row 2: the time is empty")])
def test_csv_with_bad_times_is_one_clear_error(tmp_path, times, msg, capsys):
    from eits.io import CwaFormatError
    from eits.io.omgui import read_omgui_csv

    f = tmp_path / "x.csv"
    f.write_text("".join(f"{t},0,0,1\n" for t in times))
    with pytest.raises(CwaFormatError, match=msg):
        read_omgui_csv(f)


def test_output_that_is_a_folder_or_in_a_missing_place_is_one_line(project, tmp_path, capsys):
    src = project / "data" / "raw" / "p01.cwa"
    assert main(["convert", str(src), str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "is a folder" in err and err.count("\n") == 1
    assert main(["info", str(tmp_path / "nowhere" / "x.cwa")]) == 2
    err = capsys.readouterr().err
    assert "x.cwa" in err and err.count("\n") == 1 and "Traceback" not in err
