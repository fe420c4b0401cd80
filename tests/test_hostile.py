"""What a hostile user tries (issue 28): writers over raw data and registries, script from
data in the pages, a person's files in the toolkit's folders, an edited cache, FIFOs and
devices as inputs, memory errors, and the messages of odd arguments."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from html.parser import HTMLParser

import numpy as np
import pandas as pd
import pytest

from eits import fsutil
from eits.cli import main

HOSTILE = "x<img src=x onerror=alert(11)>.cwa"


class _Tags(HTMLParser):
    """Every start tag of a page with its attributes, as a browser would parse them."""

    def __init__(self):
        super().__init__(convert_charrefs=True)
        self.tags: list[tuple[str, dict]] = []

    def handle_starttag(self, tag, attrs):
        self.tags.append((tag, dict(attrs)))


def live_script(page: str) -> list[str]:
    """What in ``page`` could run script: script/frame/object tags, event handlers,
    script URLs, images from anywhere but a data: URI."""
    p = _Tags()
    p.feed(page)
    bad = []
    for tag, attrs in p.tags:
        if tag in ("script", "iframe", "object", "embed", "frame", "base", "form", "svg"):
            bad.append(tag)
        for k, v in attrs.items():
            v = (v or "").strip().lower()
            if k.startswith("on") or "javascript:" in v or k == "srcdoc":
                bad.append(f"{tag} {k}={v}")
            if tag == "img" and k == "src" and not v.startswith("data:image/"):
                bad.append(f"img src={v}")
            if tag == "a" and k == "href" and v.startswith("data:"):
                bad.append(f"a href={v}")
    return bad


def has_csp(page: str) -> bool:
    p = _Tags()
    p.feed(page)
    return any(t == "meta" and a.get("http-equiv", "").lower() == "content-security-policy"
               and "script-src 'none'" in a.get("content", "") for t, a in p.tags)


# =========================================================================== sanitiser
@pytest.mark.parametrize("payload", [
    "<scr<script>/</script>ipt>alert(1)</script>",
    '<a href="javascript:alert(1)">x</a>', '<a href=" JaVaScRiPt:alert(1)">x</a>',
    '<iframe srcdoc="<script>alert(1)</script>"></iframe>',
    "<img src=x onerror=alert(11)>", "<svg onload=alert(1)>",
    '<a href="data:text/html,<script>alert(1)</script>">d</a>',
    '<math><mtext><table><mglyph><style><img src=x onerror=alert(1)>',
    '<meta http-equiv="refresh" content="0;url=javascript:alert(1)">',
    '<object data="x"></object><embed src="x">', '<form><button formaction="javascript:1">',
])
def test_make_offline_leaves_nothing_that_runs(payload):
    from eits.reporting import make_offline

    page = ("<!DOCTYPE html><html><head><title>t</title><style>p{color:red}</style>"
            '<script src="https://cdn.example/x.js"></script></head><body class="jp-Notebook">'
            f'<p>before</p>{payload}<img src="data:image/png;base64,iVBORw0KGgo="><p>after</p>'
            "</body></html>")
    out = make_offline(page)
    assert live_script(out) == [], out
    assert "<script" not in out.lower() and "alert(1)</script>" not in out
    assert has_csp(out) and "<style>p{color:red}</style>" in out  # the page's own style
    assert "before" in out  # (an unclosed payload may take what follows it)


def test_markdown_and_code_escaping():
    from eits import safehtml

    md = safehtml.md(f"{HOSTILE} [a](javascript:x) **b** `c`")
    assert "<" not in md and "\\[a\\](" in md and "\\*\\*b" in md and "\\`c" in md
    assert safehtml.md("1. x") == "1\\. x" and safehtml.md("# h") == "\\# h"
    assert safehtml.code("a`b<i>") == "<code>a`b&lt;i&gt;</code>"
    assert "&lt;img" in safehtml.warnings_html([HOSTILE])


# =========================================================================== pages
@pytest.fixture(scope="module")
def hostile(project, tmp_path_factory):
    """A registry beside the project's with patient hx: a copy of p01 named HOSTILE with one
    bad block (the reader's warning quotes the name), and a reviewed periods file whose
    name has a backtick and a tag."""
    from eits.config import load_registry
    from eits.pipeline import process

    raw = project / "data" / "raw"
    data = bytearray((raw / "p01.cwa").read_bytes())
    off = 1024 + 512 * 40 + 30  # a data block's samples: its checksum fails
    data[off:off + 8] = bytes(8) if data[off:off + 8] != bytes(8) else b"\xff" * 8
    (raw / HOSTILE).write_bytes(bytes(data))
    periods = process("p01", progress=False).periods
    reviewed = project / "data" / "reviewed"
    reviewed.mkdir(exist_ok=True)
    pname = "p`x<img src=x onerror=alert(12)>`.csv"
    periods[["t_start_s", "t_end_s"]].iloc[2:-2].to_csv(reviewed / pname, index=False,
                                                      float_format="%.6f")
    text = (project / "data" / "patients.toml").read_text()
    reg_path = project / "data" / "patients_hostile.toml"
    reg_path.write_text(text + f'''
[patients.hx]
recording = "data/raw/{HOSTILE}"
sensor = 4321
surgery_end = "2026-03-02T22:40:00"
operated_eye = "left"
periods_file = "data/reviewed/{pname}"
notes = "<script>alert(3)</script>"
''')
    return load_registry(reg_path)


def test_pages_from_a_hostile_file_name_carry_no_live_tag(project, hostile, monkeypatch):
    from eits.reporting import build_patient_report

    monkeypatch.setenv("EITS_REGISTRY", str(hostile.path))  # the pages' kernels read it
    out = build_patient_report("hx", project / "reports-hostile", registry=hostile)
    pages = {p.name: p.read_text() for p in out.glob("*.html")}
    assert len(pages) == 4
    for name, page in pages.items():
        assert live_script(page) == [], name
        assert has_csp(page), name
    # the name and the reader's warning are shown, as text
    warned = [n for n, p in pages.items() if "checksum" in p and "x&lt;img src=x" in p]
    assert {"02_stationary_periods.html", "03_drift_correction.html",
            "04_head_posture.html", "index.html"} <= set(warned)
    assert "p`x&lt;img src=x onerror=alert(12)&gt;`.csv" in pages["02_stationary_periods.html"]


# =========================================================================== ownership
PERSON_INTERIM = {"reviewed_periods.csv": "t_start_s,t_end_s\n", "my_notes_for_p01.txt": "mine",
                  "abcdefghijklmnop.json": '{"mine": 1}', "0123456789abcdef.epochs.parquet": "x",
                  ".lock": "", "periods_for_review.csv.bak": "mine"}
PERSON_REPORT = {"01_review_notes.html": "<p>mine</p>", "99_second_opinion.html": "<p>2nd</p>",
                 "patients.csv": "a,b\n", "failed.json": "{}", "provenance.json": "{}",
                 ".eits-study": "mine", "notes.txt": "mine", "quality.json.orig": "{}"}


def test_a_persons_files_survive_every_report(project):
    from eits.params import PipelineParams
    from eits.reporting import build_patient_report

    interim = project / "data" / "interim" / "p01"
    reports = project / "reports-owned"
    build_patient_report("p01", reports)
    for folder, files in ((interim, PERSON_INTERIM), (reports / "p01", PERSON_REPORT)):
        for name, text in files.items():
            (folder / name).write_text(text)
    keys_before = {f.name for f in interim.glob("*.json") if not f.name.startswith(".")}
    build_patient_report("p01", reports, force=True)  # the report published again
    build_patient_report("p01", reports, params=PipelineParams(drift_model="nmni"))  # new key
    for folder, files in ((interim, PERSON_INTERIM), (reports / "p01", PERSON_REPORT)):
        for name, text in files.items():
            assert (folder / name).read_text() == text, (folder, name)
    for name in PERSON_INTERIM:  # (the shared project's cache folder as the others expect it)
        (interim / name).unlink()
    # the earlier keys' files went (the manifest listed them); all that is left of ours is
    # in the manifest, all the rest is the person's
    owned = fsutil.owned_files(interim)
    rest = {n for n in os.listdir(interim) if n not in owned} - set(PERSON_INTERIM)
    assert rest <= {fsutil.MANIFEST, ".eits-manifest.lock", ".comparison.lock"}, rest
    assert len({e["group"] for e in owned.values() if e["group"].startswith("cache:")}) == 1
    assert not (keys_before - {"abcdefghijklmnop.json"}) & set(os.listdir(interim))
    assert not list(reports.glob(".p01.*-*"))  # no temporary folder left
    assert (reports / "p01" / "index.html").exists()


def test_an_edited_cache_is_computed_again_never_used(project):
    from eits.pipeline import load, process

    res = process("p01", progress=False)
    f = project / "data" / "interim" / "p01" / f"{res.key}.epochs.parquet"
    edited = pd.read_parquet(f)
    edited["up_z"] = -edited["up_z"]  # the head now face down
    edited.to_parquet(f)
    with pytest.raises(RuntimeError, match="changed after it was written"):
        load("p01", res.key)
    with pytest.warns(UserWarning, match="changed after it was written"):
        again = process("p01", progress=False)
    assert not again.from_cache and again.key == res.key
    np.testing.assert_array_equal(again.epochs["up_z"], res.epochs["up_z"])
    assert load("p01", res.key).from_cache  # the rewritten cache is whole again


def test_a_report_missing_a_page_is_not_current(project):
    from eits.reporting import build_patient_report

    reports = project / "reports-current"
    out = build_patient_report("p01", reports)
    t = (out / "04_head_posture.html").stat().st_mtime_ns
    build_patient_report("p01", reports)
    assert (out / "04_head_posture.html").stat().st_mtime_ns == t  # current: kept
    (out / "04_head_posture.html").unlink()
    (out / "index.html").write_text("edited")
    build_patient_report("p01", reports)
    assert (out / "04_head_posture.html").exists()
    assert "EITS head-posture report" in (out / "index.html").read_text()
    assert (out / "kept-index.html").read_text() == "edited"  # the edit is not lost


def test_recover_never_moves_a_symlink_into_place(project, tmp_path):
    from eits.reporting.publish import _recover

    out = tmp_path / "reports"
    out.mkdir()
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    (out / ".p01.old-abc").symlink_to(elsewhere)
    _recover(out, "p01")
    assert not (out / "p01").exists() and (out / ".p01.old-abc").is_symlink()


def test_a_dangling_lock_symlink_creates_nothing(tmp_path):
    target = tmp_path / "somewhere" / "created"
    (tmp_path / "somewhere").mkdir()
    (tmp_path / ".p01.lock").symlink_to(target)
    with pytest.raises(fsutil.SafetyError, match="symlink"):
        with fsutil.exclusive(tmp_path / ".p01.lock", "a report of patient p01"):
            pass
    assert not target.exists()


# =========================================================================== writers
def test_simulate_never_replaces_raw_data_a_registered_file_or_an_existing_one(
        project, tmp_path, capsys):
    raw = project / "data" / "raw"
    rec = raw / "p01.cwa"
    before = fsutil.file_sha256(rec)
    args = ["--hours", "0.01", "--fs", "25", "--set", "off_head_spells=[]"]
    for out, said in ((rec, "registered"), (raw / "new.cwa", "raw-data folder"),
                      (project / "data" / "patients.toml", ".cwa file name")):
        assert main(["simulate", "patient", str(out), *args]) == 2
        err = capsys.readouterr().err
        assert said in err and err.count("\n") == 1, err
    assert main(["simulate", "patient", str(rec), *args, "--force"]) == 2  # never, --force too
    assert "registered" in capsys.readouterr().err
    other = tmp_path / "other" / "data" / "raw" / "x.cwa"  # any data/raw folder
    assert main(["simulate", "patient", str(other), *args]) == 2
    assert "raw-data folder" in capsys.readouterr().err
    mine = tmp_path / "sim.cwa"
    mine.write_text("a person's file")
    assert main(["simulate", "patient", str(mine), *args]) == 2
    assert "--force" in capsys.readouterr().err and mine.read_text() == "a person's file"
    assert main(["simulate", "patient", str(mine), *args, "--force"]) == 0
    assert fsutil.file_sha256(rec) == before and not (raw / "new.cwa").exists()
    assert not other.exists()


def test_demo_rewrites_its_own_files_never_a_foreign_one(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("EITS_REGISTRY", str(tmp_path / "none.toml"))
    raw = tmp_path / "data" / "raw"
    argv = ["demo", "--study", "1", "--hours", "0.1", "--seed", "3", "--raw-dir", str(raw),
            "--no-multi-day", "--registry", str(tmp_path / "data" / "study.toml")]
    assert main(argv) == 0
    first = fsutil.file_sha256(raw / "study" / "s01.cwa")
    assert main([*argv[:6], "4", *argv[7:]]) == 0  # the demo's own files: rewritten
    assert fsutil.file_sha256(raw / "study" / "s01.cwa") != first
    (raw / "study" / "s01.cwa").write_bytes(b"a person's recording")  # now foreign
    assert main(argv) == 2
    assert "raw-data folder" in capsys.readouterr().err
    assert main([*argv, "--force"]) == 2  # raw data: never
    assert (raw / "study" / "s01.cwa").read_bytes() == b"a person's recording"
    reg = tmp_path / "data" / "patients.toml"
    reg.write_text("# the study's registry\n")
    assert main([*argv[:-1], str(reg)]) == 2
    assert "registry" in capsys.readouterr().err and reg.read_text() == "# the study's registry\n"
    assert main(["demo", "--hours", "0.01", "--raw-dir", str(tmp_path / "d")]) == 2
    assert not (tmp_path / "d").exists()  # refused before anything was written
    assert main(["demo", "--raw-dir", ""]) == 2


@pytest.mark.parametrize("argv, said", [
    (["simulate", "patient", "o.cwa", "--hours", "1e308"], "--hours 1e+308"),
    (["simulate", "patient", "o.cwa", "--hours", "0.05", "--set", "fs_rel_error=-1"],
     "fs_rel_error"),
    (["simulate", "cube", "o.cwa", "--device-id", "-1"], "--device-id -1"),
    (["report", "study"], "names the folder reports/study/"),
    (["report", "--", "-p01"], "not leading"),
])
def test_odd_arguments_are_one_line(argv, said, tmp_path, monkeypatch, project, capsys):
    monkeypatch.chdir(tmp_path)
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert said in err and err.count("\n") == 1 and "Traceback" not in err, err
    assert not list(tmp_path.iterdir())


# =========================================================================== inputs
def test_fifo_and_devices_are_one_line_errors_not_a_hang(project, tmp_path):
    fifo = tmp_path / "periods.csv"
    os.mkfifo(fifo)
    reg = project / "data" / "patients_fifo.toml"
    reg.write_text((project / "data" / "patients.toml").read_text().replace(
        'surgery_end = "2026-03-02T22:40:00"',
        f'surgery_end = "2026-03-02T22:40:00"\nperiods_file = "{fifo}"'))
    env = {**os.environ}
    for registry, args, said in ((str(reg), ["report", "p01"], "not a regular file"),
                                 ("/dev/zero", ["study"], "not a regular file"),
                                 (str(reg), ["info", "/dev/zero"], "a device")):
        env["EITS_REGISTRY"] = registry
        t0 = time.time()
        p = subprocess.run([sys.executable, "-m", "eits.cli", *args], capture_output=True,
                           text=True, timeout=120, env=env)
        assert p.returncode == 2 and said in p.stderr and p.stderr.count("\n") == 1, p.stderr
        assert time.time() - t0 < 60


def test_registry_with_a_bom_or_deep_nesting_is_one_clear_error(project, tmp_path):
    from eits.config import ConfigError, load_registry

    f = tmp_path / "data" / "patients.toml"
    f.parent.mkdir()
    f.write_bytes(b"\xef\xbb\xbf" + (project / "data" / "patients.toml").read_bytes())
    assert "p01" in load_registry(f, check_files=False).patients  # a BOM is no error
    f.write_text("x = " + "[" * 5000 + "]" * 5000 + "\n")
    with pytest.raises(ConfigError, match="nested too deeply"):
        load_registry(f)


def test_memory_error_is_one_line_naming_the_recording(project, monkeypatch, capsys):
    from numpy._core._exceptions import _ArrayMemoryError

    from eits import pipeline

    def short(*a, **k):
        raise _ArrayMemoryError((200_000_000, 3), np.dtype(np.float32))

    monkeypatch.setattr(pipeline, "read_recording", short)  # the whole read
    monkeypatch.setattr(pipeline, "read_on_disk", short)  # and the chunked one
    monkeypatch.setattr(pipeline, "is_cached", lambda *a, **k: False)  # computed now
    assert main(["report", "p01", "--out", str(project / "reports-mem")]) == 2
    err = capsys.readouterr().err
    assert "data/raw/p01.cwa" in err and "2.24 GiB" in err and err.count("\n") == 1, err


def test_privacy_of_the_freeliving_reason(project):
    from eits.pipeline import process

    res = process("p01", progress=False)
    text = json.dumps(res.qc)
    assert str(project) not in text and os.path.expanduser("~") + os.sep not in text


def test_os_errors_name_the_output_not_its_temporary_file(tmp_path, monkeypatch):
    import errno

    def full(src, dst):
        raise OSError(errno.ENOSPC, "No space left on device", src)

    monkeypatch.setattr(os, "replace", full)
    with pytest.raises(OSError) as info:
        fsutil.write_text(tmp_path / "out.txt", "x")
    assert info.value.filename == str(tmp_path / "out.txt")


def test_outcome_notes_that_look_like_formulas_are_text_in_csv(tmp_path):
    from eits import exports

    df = pd.DataFrame({"study_outcome_notes": ["=HYPERLINK(\"x\")", "+1", "plain", None],
                       "compliance_all_pct": [-3.0, 1.0, 2.0, 3.0]})
    exports._write_csv(df, tmp_path / "t.csv")
    back = pd.read_csv(tmp_path / "t.csv")
    assert list(back["study_outcome_notes"][:3]) == ["'=HYPERLINK(\"x\")", "'+1", "plain"]
    assert back["compliance_all_pct"][0] == -3.0  # numbers stay numbers


def test_import_of_the_page_libraries_before_threads(tmp_path):
    """The index's first pyplot figure and the page threads' imports of IPython raced
    (AttributeError: partially initialized module 'IPython'): the report imports them in
    its own thread first, so the threads find them whole."""
    code = ("import sys\nfrom eits.reporting.build import _import_page_libraries\n"
            "_import_page_libraries()\nimport IPython, matplotlib.pyplot\n"
            "assert hasattr(sys.modules['IPython'], 'get_ipython')\n"
            "assert 'papermill' in sys.modules and 'nbconvert' in sys.modules\nprint('ok')")
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                       timeout=120)
    assert p.stdout.strip() == "ok", p.stderr



# ------------------------------------------------- the second hostile pass (issue 28)
def test_pages_never_move_the_working_folder_and_get_absolute_paths(project, tmp_path,
                                                                     monkeypatch):
    """papermill's ``cwd`` chdirs the whole process and three pages run at once, which left
    a report in the repository's folder and sent a relative --out or EITS_REGISTRY to
    another study's files: no cwd, and every path the pages get is absolute."""
    import papermill

    from eits import reporting

    seen = []
    real = papermill.execute_notebook

    def spy(*args, **kwargs):
        seen.append((kwargs.get("cwd"), dict(kwargs.get("parameters") or {})))
        return real(*args, **kwargs)

    monkeypatch.setattr(papermill, "execute_notebook", spy)
    monkeypatch.chdir(tmp_path)
    moves, real_chdir = [], os.chdir
    monkeypatch.setattr(os, "chdir", lambda p: (moves.append(p), real_chdir(p))[1])
    out = reporting.build_patient_report("p01", "rel-reports", force=True)
    # papermill's reads and writes of a path chdir the process to a folder it keeps
    # globally; with three pages in threads one restore left the repository's folder
    # (seen in CI): no page reads or writes a path through papermill, nothing moves
    assert moves == [] and os.getcwd() == str(tmp_path)
    assert out == tmp_path / "rel-reports" / "p01" and (out / "index.html").exists()
    assert len(seen) == 3 and all(cwd is None for cwd, _ in seen)
    assert all(os.path.isabs(p["registry"]) for _, p in seen)


def test_a_report_folder_never_replaces_the_data_folders(project, tmp_path):
    root = project
    for folder in (root / "data" / "raw", root / "data", root, root / "data" / "sensors",
                   root / "data" / "raw" / "x", root / "data" / "interim"):
        with pytest.raises(fsutil.SafetyError, match="never"):
            fsutil.refuse_reserved(folder, root, "report")
    other = tmp_path / "other" / "data"
    (other / "raw").mkdir(parents=True)
    with pytest.raises(fsutil.SafetyError, match="data/raw"):
        fsutil.refuse_reserved(other, root, "report")  # another study's data folder
    fsutil.refuse_reserved(root / "reports" / "p01", root, "report")  # fine
    for name in ("raw", "cwa-copies"):  # a patient 'raw' with --out <other study>/data
        target = tmp_path / "other" / "data" / name
        target.mkdir(exist_ok=True)
        (target / "x1.CWA").write_bytes(b"MD")
        with pytest.raises(fsutil.SafetyError, match="data/raw|did not write|data folder"):
            fsutil.refuse_reserved(target, root, "report")


def test_notebook_out_never_replaces_the_registry_or_a_foreign_file(project, tmp_path,
                                                                    capsys):
    reg = project / "data" / "patients.toml"
    before = reg.read_bytes()
    assert main(["notebook", "01_sensor_calibration", "-p", "sensor=4321",
                 "--out", str(reg)]) == 2
    assert "registered" in capsys.readouterr().err and reg.read_bytes() == before
    mine = tmp_path / "notes.html"
    mine.write_text("a person's page")
    assert main(["notebook", "01_sensor_calibration", "-p", "sensor=4321",
                 "--out", str(mine)]) == 2
    assert "--force" in capsys.readouterr().err and mine.read_text() == "a person's page"


def test_a_symlink_into_raw_data_is_raw_data(project, tmp_path, capsys, monkeypatch):
    """Another study's raw data, reached through a link, with no registry of that study in
    force: still raw data (the check reads the resolved path)."""
    monkeypatch.setenv("EITS_REGISTRY", str(tmp_path / "none.toml"))
    raw = project / "data" / "raw"
    link = tmp_path / "lnk"
    link.symlink_to(raw)
    before = fsutil.file_sha256(raw / "p01.cwa")
    args = ["--hours", "0.01", "--fs", "25", "--set", "off_head_spells=[]"]
    for target in (link / "p01.cwa", link / "new.cwa"):
        assert main(["simulate", "patient", str(target), *args, "--force"]) == 2
        assert "raw" in capsys.readouterr().err
    assert fsutil.file_sha256(raw / "p01.cwa") == before and not (raw / "new.cwa").exists()


def test_force_never_replaces_a_fifo_or_device(tmp_path, capsys):
    fifo = tmp_path / "pipe"
    os.mkfifo(fifo)
    src = __import__("conftest").real_file("ax3_testfile.cwa")
    assert main(["convert", str(src), str(fifo), "--format", "csv", "--force"]) == 2
    assert "FIFO" in capsys.readouterr().err
    assert fifo.exists() and not fifo.is_file()


def test_the_study_registry_target_must_be_a_registry(tmp_path, monkeypatch, capsys):
    """--registry pointing at a recording eits demo wrote (it is owned) is refused: only a
    registry make_study wrote is replaced."""
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("EITS_REGISTRY", str(tmp_path / "none.toml"))
    raw = tmp_path / "data" / "raw"
    argv = ["demo", "--study", "1", "--hours", "0.1", "--seed", "3", "--raw-dir", str(raw),
            "--no-multi-day", "--registry"]
    assert main([*argv, str(tmp_path / "data" / "study.toml")]) == 0
    cube = raw / "demo_cube.cwa"
    before = fsutil.file_sha256(cube)
    assert main([*argv, str(cube)]) == 2
    assert ".toml" in capsys.readouterr().err and fsutil.file_sha256(cube) == before
    # a simulated recording that is not a demo file by its name is not the demo's to rewrite
    assert not __import__("eits.simulate.demo", fromlist=["x"])._legacy_demo(
        raw / "study" / "s01.cwa")


def test_eits_clean_deletes_only_what_the_toolkit_wrote(project, tmp_path, monkeypatch):
    from eits.reporting import build_patient_report

    out = build_patient_report("p01")
    mine = out / "my_notes_p1.txt"
    mine.write_text("keep me")
    (project / "reports" / "study").mkdir(exist_ok=True)
    second = project / "reports" / "study" / "second_opinion.html"
    second.write_text("keep me too")
    assert main(["clean"]) == 0
    assert mine.read_text() == "keep me" and second.read_text() == "keep me too"
    assert not (out / "index.html").exists()  # the toolkit's own page is gone
    makefile = (__import__("pathlib").Path(__file__).parent.parent / "Makefile").read_text()
    recipe = makefile.split("\nclean:")[1].split("\n\n")[0].splitlines()[1:]
    removed = [w for ln in recipe if ln.strip().startswith("rm -rf") for w in ln.split()[2:]]
    assert "eits clean" in "\n".join(recipe) and "reports" not in removed  # make clean


def test_an_edited_bench_result_is_computed_again_never_shown(project):
    from eits import compare

    scores = compare.bench_scores("b01")
    path = next((project / "data" / "interim" / "b01").glob("*.scores.parquet"))
    forged = scores.copy()
    forged[forged.select_dtypes("number").columns] = 123.456
    forged.to_parquet(path)
    with pytest.warns(UserWarning, match="changed after it was written"):
        again = compare.bench_scores("b01")
    num = again.select_dtypes("number")
    assert not (num == 123.456).all().all()


def test_demo_rewrites_its_files_that_the_registry_in_force_names(tmp_path, monkeypatch):
    """`make demo-data` with the repository's registry in force (it names the demo files):
    the demo's own files are rewritten, as they were before any check existed."""
    from eits.simulate import make_demo

    raw = tmp_path / "data" / "raw"
    make_demo(raw, hours=0.1, bench_hours=1, bench2_hours=0, pre_surgery_h=0.05,
              after_removal_h=0.0)
    (tmp_path / "data" / "patients.toml").write_text(
        '[sensors."5963777"]\ncube_recording = "data/raw/demo_cube.cwa"\n\n[patients.demo]\n'
        'recording = "data/raw/demo.cwa"\nsensor = 5963777\n'
        'surgery_end = "2026-03-02T11:30:00"\n')
    monkeypatch.setenv("EITS_REGISTRY", str(tmp_path / "data" / "patients.toml"))
    before = fsutil.file_sha256(raw / "demo.cwa")
    make_demo(raw, hours=0.12, bench_hours=1, bench2_hours=0, pre_surgery_h=0.05,
              after_removal_h=0.0)
    assert fsutil.file_sha256(raw / "demo.cwa") != before


def test_a_patient_named_raw_never_reports_into_another_studys_raw_folder(project, tmp_path,
                                                                         monkeypatch, capsys):
    """Third hostile pass: ``eits report raw --out <other study>/data`` published the report
    in place of the other study's data/raw, its recordings moved into it."""
    reg = tmp_path / "mine" / "data" / "patients.toml"
    reg.parent.mkdir(parents=True)
    src = (project / "data" / "patients.toml").read_text()
    raw = project / "data" / "raw"
    reg.write_text(src.replace("[patients.p01]", "[patients.raw]")
                   .replace('"data/raw/', f'"{raw}/'))
    other = tmp_path / "other" / "data"
    (other / "raw").mkdir(parents=True)
    (other / "raw" / "o1.cwa").write_bytes(b"MD" + bytes(510))
    before = sorted(str(p) for p in (tmp_path / "other").rglob("*"))
    monkeypatch.setenv("EITS_REGISTRY", str(reg))
    assert main(["report", "raw", "--out", str(other)]) == 2
    err = capsys.readouterr().err
    assert "data/raw" in err and err.count("\n") == 1
    assert sorted(str(p) for p in (tmp_path / "other").rglob("*")) == before


def test_eits_clean_keeps_a_copied_report_and_a_running_one(project, capsys):
    """Third hostile pass: a copy of a report folder (its manifest copied with it) was
    emptied by ``eits clean``, and a report being built lost its files under it."""
    import shutil

    from eits.reporting import build_patient_report

    out = build_patient_report("p01")
    copy = out.parent / "p01-before-review"
    shutil.copytree(out, copy)
    names = sorted(p.name for p in copy.iterdir())
    with fsutil.exclusive(out.parent / ".p01.lock", "a report of patient p01"):
        assert main(["clean"]) == 0  # p01's report runs: left alone
    assert "left alone while they run: p01" in capsys.readouterr().out
    assert (out / "index.html").exists()
    assert main(["clean"]) == 0
    assert not (out / "index.html").exists()
    assert sorted(p.name for p in copy.iterdir()) == names  # a person's copy: all kept
    shutil.rmtree(copy)


def test_recovering_patient_a_never_touches_patient_a_partial_x(tmp_path):
    """Third hostile pass: ``.a.partial-*`` also matched the running folders of the valid
    id ``a.partial-x``, whose files the recovery of ``a`` deleted."""
    from eits.reporting.publish import _recover

    out = tmp_path / "reports"
    theirs = out / ".a.partial-x.partial-abcd1234"
    mine = out / ".a.partial-efgh5678"
    for d in (theirs, mine):
        d.mkdir(parents=True)
        fsutil.write_text(d / "index.html", "<p>page</p>", owned="report")
    _recover(out, "a")
    assert (theirs / "index.html").exists()
    assert not (mine / "index.html").exists()


def test_a_broken_registry_never_lifts_the_protection_of_raw_data(tmp_path, monkeypatch,
                                                                  capsys):
    """Third hostile pass: with a registry that does not parse (a typo while it is edited)
    the writers lost every rule but the data/raw-on-the-path one."""
    from eits.config import output_rules

    reg = tmp_path / "study" / "patients.toml"
    (tmp_path / "study" / "raw").mkdir(parents=True)
    reg.write_text("[patients.p1\\nrecording = ")  # does not parse
    monkeypatch.setenv("EITS_REGISTRY", str(reg))
    rules = output_rules()
    assert rules["protected"] == (reg,) and rules["raw_dirs"] == (tmp_path / "study" / "raw",)
    before = reg.read_bytes()
    assert main(["simulate", "patient", str(tmp_path / "study" / "raw" / "x.cwa"),
                 "--hours", "0.01"]) == 2
    assert main(["convert", str(reg), str(reg)]) == 2
    assert reg.read_bytes() == before and not (tmp_path / "study" / "raw" / "x.cwa").exists()


def test_an_edited_first_hours_table_is_computed_again(project):
    """Third hostile pass: the first-hours table was read back whatever its content."""
    from eits import compare
    from eits.pipeline import process

    res = process("p01", progress=False)
    table = compare.first_hours_sectors(res)
    path = compare.first_hours._first_hours_path(res, res.run_params.posture.first_hours)
    edited = table.copy()
    edited.iloc[:, 0] = 99.0
    edited.to_parquet(path)
    again = compare.first_hours_sectors(res)
    pd.testing.assert_frame_equal(again, table)


# ------------------------------------------------- the fourth hostile pass (issue 28)
def test_a_report_never_goes_into_another_studys_data_folders(project, tmp_path):
    """M1: --out <other study>/data/interim, /data/sensors or /data was accepted (and a
    matching id replaced that study's cache folder)."""
    other = tmp_path / "other" / "data"
    for sub in ("raw", "interim", "sensors"):
        (other / sub).mkdir(parents=True)
    for target in (other / "interim" / "p01", other / "sensors" / "p01", other / "p01",
                   other):
        with pytest.raises(fsutil.SafetyError, match="data folder|data/raw"):
            fsutil.refuse_reserved(target, project, "report")
    fsutil.refuse_reserved(tmp_path / "other" / "reports" / "p01", project, "report")


def test_no_writer_replaces_a_registry_even_with_force(project, tmp_path, capsys):
    """M2: eits convert ... <other study>/data/patients.toml --force replaced it; with a
    broken registry in force, --force replaced files it protects."""
    other = tmp_path / "other" / "data" / "patients.toml"
    other.parent.mkdir(parents=True)
    other.write_text('[patients.x]\nrecording = "data/raw/x.cwa"\n')
    before = other.read_bytes()
    src = str(project / "data" / "raw" / "p01.cwa")
    assert main(["convert", src, str(other), "--force", "--format", "csv"]) == 2
    assert "registry" in capsys.readouterr().err and other.read_bytes() == before
    broken = other.with_name("typo.toml")
    broken.write_text("[sensors.\n")  # a registry mid-edit: still one
    assert fsutil.looks_like_registry(broken) and not fsutil.looks_like_registry(src)
    mine = tmp_path / "mine.csv"
    mine.write_text("mine")
    with pytest.raises(fsutil.SafetyError, match="does not parse"):
        fsutil.check_output(mine, "convert OUT", force=True, registry_broken=True)
    assert mine.read_text() == "mine"


def test_a_hand_edited_calibration_is_never_replaced_silently(tmp_path):
    """M3: saving a calibration replaced a hand-edited data/sensors/<id>.toml."""
    from eits.calibration import estimate_from_cube
    from eits.io import read_cwa
    from eits.simulate import SensorErrors, simulate_cube, write_simulation

    write_simulation(simulate_cube(SensorErrors.random(np.random.default_rng(3)), seed=4,
                                   device_id=77), tmp_path / "cube.cwa")
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        cal = estimate_from_cube(read_cwa(tmp_path / "cube.cwa")).calibration
    path = cal.save(tmp_path / "sensors")
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # ours, unchanged: replaced without a word
        assert cal.save(tmp_path / "sensors") == path
    path.write_text(path.read_text() + "# checked by hand\n")
    with pytest.warns(UserWarning, match="did not write, or edited since, is kept as"):
        cal.save(tmp_path / "sensors")
    kept = list(path.parent.glob("77.toml.kept-*"))
    assert len(kept) == 1 and kept[0].read_text().endswith("# checked by hand\n")
    assert not path.read_text().endswith("# checked by hand\n")
    assert fsutil.is_owned(path, group="calibration")


@pytest.mark.parametrize("pid", ["sensors", "Study", "SENSORS"])
def test_the_toolkits_own_folder_names_are_no_ids(pid):
    """M4: a patient 'sensors' took over reports/sensors/ (the calibration pages)."""
    from eits.config import ConfigError, check_id

    with pytest.raises(ConfigError, match="names the folder reports/"):
        check_id(pid)


def test_a_registry_time_outside_2000_2099_is_one_line(tmp_path):
    """M5: surgery_end 1700-01-01 crashed 30 s later with an int64 overflow."""
    from eits.config import ConfigError, load_registry

    reg = tmp_path / "data" / "patients.toml"
    reg.parent.mkdir(parents=True)
    for year in ("1700", "9999"):
        reg.write_text(f'[patients.p1]\nrecording = "data/raw/p1.cwa"\nsensor = 1\n'
                       f'surgery_end = "{year}-01-01T00:00:00"\n')
        with pytest.raises(ConfigError, match="outside 2000-2099"):
            load_registry(reg, check_files=False)


def test_a_page_another_command_wrote_makes_the_report_stale(project, tmp_path):
    """L1: a notebook page written with --force over reports/p01/index.html left the report
    'current' for good."""
    from eits.reporting import build_patient_report
    from eits.reporting.publish import is_current

    out = build_patient_report("p01", tmp_path / "reports")
    key = (out / ".eits-report").read_text().split("report ", 1)[1].split()[0]
    assert is_current(out, key)
    fsutil.write_text(out / "index.html", "<p>another page</p>", owned="notebook page")
    assert not is_current(out, key)


def test_the_study_and_clean_remove_what_killed_reports_left(project, tmp_path, capsys):
    """L5: after kill -9 of a study, .<id>.partial-* folders stayed for good."""
    reports = project / "reports"
    reports.mkdir(exist_ok=True)
    left = reports / ".p01.partial-abcd1234"
    left.mkdir()
    fsutil.write_text(left / "index.html", "<p>half</p>", owned="report")
    assert main(["clean"]) == 0
    assert not left.exists()


# ------------------------------------------------- the fifth hostile pass (issue 28)
def test_a_fifo_as_the_sensor_calibration_is_one_line_never_a_hang(tmp_path):
    """M1: a FIFO at data/sensors/<id>.toml hung eits report and eits study."""
    import os

    from eits.calibration import load_calibration

    sensors = tmp_path / "sensors"
    sensors.mkdir()
    os.mkfifo(sensors / "77.toml")
    with pytest.raises(fsutil.SafetyError, match="FIFO"):
        load_calibration(77, sensors)


def test_no_writer_touches_a_studys_sensor_files_or_key_file(tmp_path):
    """M3: eits convert ... data/sensors/<id>.toml --force and ... data/study_key.csv
    --force replaced a calibration and another study's key file."""
    data = tmp_path / "other" / "data"
    (data / "sensors").mkdir(parents=True)
    for f, match in ((data / "sensors" / "5963777.toml", "sensor calibrations"),
                     (data / "sensors" / "new.cwa", "sensor calibrations"),
                     (data / "study_key.csv", "key file")):
        if f.suffix != ".cwa":
            f.write_text("mine")
        with pytest.raises(fsutil.SafetyError, match=match):
            fsutil.check_output(f, "convert OUT", force=True)


def test_two_runs_never_hand_out_two_codes_for_one_patient(tmp_path):
    """M4: two studies assigning codes at once each kept their own; the second is refused
    while the first holds the key file's lock, and then reads the first's codes."""
    from types import SimpleNamespace

    from eits.config.study_key import study_codes

    reg = SimpleNamespace(key_file=tmp_path / "data" / "study_key.csv", root=tmp_path,
                          relative=lambda p: str(p))
    reg.key_file.parent.mkdir(parents=True)
    lock = reg.key_file.with_name(".study_key.csv.lock")
    with fsutil.exclusive(lock, "a run assigning study codes"):
        with pytest.raises(fsutil.Busy):
            study_codes(reg, ["s01"])
    first = study_codes(reg, ["s01", "s02"])
    assert study_codes(reg, ["s02", "s01"]) == {"s02": first["s02"], "s01": first["s01"]}
