"""Scratch folders: removed by their run, and by the next run when a killed run left one."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap

from eits import fsutil


def _killed_run_leaves(parent) -> str:
    """A process that makes a scratch folder with a file in it, then is killed (SIGKILL:
    no cleanup runs); the folder's path."""
    code = textwrap.dedent(f"""
        import os, signal, sys
        from eits import fsutil
        s = fsutil.ScratchFolder({str(parent)!r}, ".chunks-")
        os.mkdir(os.path.join(s.name, "recording"))
        open(os.path.join(s.name, "recording", "t_s.npy"), "wb").write(b"x" * 100)
        open(os.path.join(s.name, "q_head.npy"), "wb").write(b"x" * 100)
        print(s.name, flush=True)
        os.kill(os.getpid(), signal.SIGKILL)
    """)
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert out.returncode == -signal.SIGKILL, out.stderr
    return out.stdout.strip()


def test_a_killed_runs_scratch_is_swept_and_a_live_one_kept(tmp_path):
    left = _killed_run_leaves(tmp_path)
    assert os.path.isfile(os.path.join(left, "recording", "t_s.npy"))
    live = fsutil.ScratchFolder(tmp_path, ".compare-")
    assert fsutil.sweep_scratch(tmp_path) == [tmp_path / os.path.basename(left)]
    assert not os.path.exists(left) and os.path.isdir(live.name)
    live.cleanup()
    assert not os.path.exists(live.name)
    live.cleanup()  # once only


def test_what_is_not_a_scratch_folder_is_left_alone(tmp_path):
    mine = tmp_path / ".chunks-person"  # a person's folder of that name: no .alive
    mine.mkdir()
    (mine / "notes.txt").write_text("keep")
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    (elsewhere / fsutil.SCRATCH_LOCK).write_text("")
    (tmp_path / ".chunks-link").symlink_to(elsewhere)  # a symlink to a free lock
    fake = tmp_path / ".compare-fake"  # .alive a symlink
    fake.mkdir()
    (fake / fsutil.SCRATCH_LOCK).symlink_to(elsewhere / fsutil.SCRATCH_LOCK)
    other = tmp_path / "results"  # another name, with a free .alive
    other.mkdir()
    (other / fsutil.SCRATCH_LOCK).write_text("")
    kept = _killed_run_leaves(tmp_path)  # a killed run's folder with a person's file in it
    with open(os.path.join(kept, "recording", "notes.txt"), "w") as f:
        f.write("keep")
    assert fsutil.sweep_scratch(tmp_path) == []
    assert open(os.path.join(kept, "recording", "notes.txt")).read() == "keep"
    assert os.path.isfile(os.path.join(kept, "q_head.npy"))  # nothing of it deleted
    assert (mine / "notes.txt").read_text() == "keep" and elsewhere.is_dir()
    assert fake.is_dir() and other.is_dir()
    assert fsutil.sweep_scratch(tmp_path / "missing") == []


def test_the_next_process_sweeps_what_a_killed_one_left(project):
    """``process`` of a patient removes the scratch folder a killed run of it left."""
    from eits.pipeline import PipelineParams, process

    folder = project / "data" / "interim" / "p01"
    folder.mkdir(parents=True, exist_ok=True)
    left = _killed_run_leaves(folder)
    process("p01", params=PipelineParams(array_rate_hz=2.5), progress=False)
    assert not os.path.exists(left)
    assert not [d for d in folder.iterdir() if d.name.startswith(fsutil.SCRATCH_PREFIXES)]


def test_a_sweep_is_best_effort(tmp_path, monkeypatch):
    """A folder that cannot be removed (another run swept it first, a file system that
    refuses) is skipped, never an error of the run that sweeps."""
    left = _killed_run_leaves(tmp_path)
    real_unlink = os.unlink

    def refuse(path, *a, **k):
        if str(path).endswith(".npy"):
            raise FileNotFoundError(path)
        return real_unlink(path, *a, **k)

    monkeypatch.setattr(os, "unlink", refuse)
    monkeypatch.setattr(type(tmp_path), "unlink", lambda self, missing_ok=False: refuse(self))
    assert fsutil.sweep_scratch(tmp_path) == []  # (no exception)
    monkeypatch.undo()
    assert fsutil.sweep_scratch(tmp_path) == [tmp_path / os.path.basename(left)]


def test_a_scratch_folder_that_cannot_be_locked_leaves_nothing(tmp_path, monkeypatch):
    import fcntl

    def no_locks(fd, op):
        raise OSError(37, "No locks available")

    monkeypatch.setattr(fcntl, "flock", no_locks)
    try:
        fsutil.ScratchFolder(tmp_path, ".chunks-")
    except OSError as exc:
        assert exc.errno == 37
    else:
        raise AssertionError("no error")
    assert list(tmp_path.iterdir()) == []
