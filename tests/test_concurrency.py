"""How a report shares work between processes: the bench recordings in a forked child
(:mod:`eits._child`), a cached result computed once under a lock while a second process
waits for it (:func:`eits.fsutil.exclusive` with ``wait``), a file hashed once per process,
and the ``eits`` command's memory and import settings."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import pytest

from eits import _child, fsutil


def _value(x):
    return {"pid": os.getpid(), "x": x * 2}


def _fails(msg):
    raise FileNotFoundError(msg)


def _sleeps(path):
    with fsutil.atomic_path(path) as tmp:
        tmp.write_text("partial")
        time.sleep(60)


needs_fork = pytest.mark.skipif(sys.platform == "win32", reason="fork is POSIX only")


@needs_fork
def test_child_returns_its_value_from_another_process():
    c = _child.Child(_value, 21)
    out = c.result()
    assert out["x"] == 42 and out["pid"] != os.getpid()


@needs_fork
def test_child_raises_its_exception_in_the_caller():
    c = _child.Child(_fails, "no such bench file")
    with pytest.raises(FileNotFoundError, match="no such bench file"):
        c.result()


@needs_fork
def test_stopped_child_ends_and_leaves_no_temporary_file(tmp_path):
    """Stopped (an error or Ctrl-C in the report), the child's own finally blocks run: an
    atomic output it was writing is neither published nor left as a temporary."""
    target = tmp_path / "scores.parquet"
    c = _child.Child(_sleeps, target)
    deadline = time.time() + 30
    while not any(tmp_path.iterdir()) and time.time() < deadline:
        time.sleep(0.05)
    assert any(tmp_path.iterdir())  # the temporary exists while it "writes"
    c.stop(timeout_s=10)
    assert c._proc.exitcode is not None
    assert list(tmp_path.iterdir()) == []


@needs_fork
def test_child_ignores_ctrl_c_the_caller_stops_it():
    """Ctrl-C reaches the whole process group; the child goes on until the caller stops
    it (so it cannot print a traceback of its own)."""
    c = _child.Child(time.sleep, 60)
    time.sleep(0.5)
    os.kill(c._proc.pid, signal.SIGINT)
    time.sleep(0.5)
    assert c._proc.is_alive()
    c.stop()
    assert not c._proc.is_alive()


def test_waiting_lock_lets_the_second_process_read_what_the_first_wrote(tmp_path):
    """Two processes need the same cached result: the second waits for the first's lock
    and then finds the result (it does not compute it again)."""
    lock, result = tmp_path / ".lock", tmp_path / "result.txt"
    code = ("import sys, time, pathlib; from eits import fsutil\n"
            f"with fsutil.exclusive({str(lock)!r}, 'x'):\n"
            "    print('in', flush=True); time.sleep(1.5)\n"
            f"    pathlib.Path({str(result)!r}).write_text('computed once')\n")
    p = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
    assert p.stdout.readline().strip() == "in"
    t0 = time.perf_counter()
    with fsutil.exclusive(lock, "x", wait=True):
        waited = time.perf_counter() - t0
        assert result.read_text() == "computed once"
    p.wait(timeout=30)
    assert waited > 0.5  # it did wait for the other process
    with fsutil.exclusive(lock, "x"):  # without wait a second holder is refused at once
        with pytest.raises(fsutil.SafetyError):
            with fsutil.exclusive(lock, "x"):
                pass


def test_file_hash_follows_an_edit_that_keeps_size_and_mtime(tmp_path):
    """Inside a run the hash is remembered, keyed by the file's stat: an edit in place that
    keeps the size and sets the modification time back is still seen (ctime)."""
    f = tmp_path / "rec.cwa"
    f.write_bytes(b"a" * 100_000)
    with fsutil.hashes_remembered():
        _test_edit_seen(f)
    assert fsutil._SHA256_SEEN is None  # nothing is remembered after the run


def _test_edit_seen(f):
    h1 = fsutil.file_sha256(f)
    assert fsutil.file_sha256(f) == h1 and len(fsutil._SHA256_SEEN) == 1  # remembered
    st = os.stat(f)
    time.sleep(0.01)
    with open(f, "r+b") as fh:
        fh.seek(5000)
        fh.write(b"b")
    os.utime(f, ns=(st.st_atime_ns, st.st_mtime_ns))
    assert os.stat(f).st_size == st.st_size and os.stat(f).st_mtime_ns == st.st_mtime_ns
    h2 = fsutil.file_sha256(f)
    assert h2 != h1
    import hashlib

    assert h2 == hashlib.sha256(f.read_bytes()).hexdigest()


def test_eits_command_starts_without_the_heavy_libraries():
    """``eits check-id`` and the start of every command import no simulator, scipy or numba
    (the command starts in ~0.1 s instead of 1.2 s; make calls it per report)."""
    code = ("import sys; from eits.cli import build_parser; build_parser(); "
            "print(' '.join(m for m in ('scipy', 'numba', 'eits.simulate', 'pandas', "
            "'eits.io') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=60, check=True).stdout.strip()
    assert out == ""


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="glibc's mallopt")
def test_reuse_freed_memory_takes_effect_and_keeps_values():
    code = ("import numpy as np; from eits._numeric import reuse_freed_memory\n"
            "ok = reuse_freed_memory()\n"
            "a = np.arange(50_000_000, dtype=np.float32); s = float(a[::1000].sum()); del a\n"
            "b = np.ones(50_000_000, dtype=np.float32)\n"
            "print(ok, s == float(np.arange(0, 50_000_000, 1000, dtype=np.float32).sum()), "
            "b.sum() == 50_000_000)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=120, check=True).stdout.split()
    assert out[1:] == ["True", "True"]
    import platform

    if platform.libc_ver()[0] == "glibc":
        assert out[0] == "True"


def _raise_cwa(path):
    from eits.io import CwaFormatError

    raise CwaFormatError(path, 512, "block checksum mismatch")


def _exit_143():
    raise SystemExit(143)


@needs_fork
def test_child_errors_reach_the_caller_as_errors_it_can_print():
    """A reader error crosses the pipe as itself (one line naming the file); an exit of
    the child (SIGTERM) is a RuntimeError in the caller, not an exit of the caller."""
    from eits.io import CwaFormatError

    with pytest.raises(CwaFormatError, match=r"bench\.cwa at byte offset 512: block"):
        _child.Child(_raise_cwa, "bench.cwa").result()
    with pytest.raises(RuntimeError, match="background process was stopped"):
        _child.Child(_exit_143).result()


@needs_fork
def test_a_killed_report_leaves_no_lock_held_by_its_child(tmp_path):
    """The child closes its copies of the caller's locks and ends with the caller, so the
    next run of a killed report is not refused as "already running"."""
    lock = tmp_path / ".p.lock"
    code = ("import time; from eits import fsutil, _child\n"
            f"with fsutil.exclusive({str(lock)!r}, 'x'):\n"
            "    c = _child.Child(time.sleep, 60)\n"
            "    print(c._proc.pid, flush=True); time.sleep(60)\n")
    p = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
    child_pid = int(p.stdout.readline())
    with pytest.raises(fsutil.SafetyError):
        with fsutil.exclusive(lock, "x"):
            pass
    p.kill()
    p.wait()
    deadline = time.time() + 10
    while True:
        try:
            with fsutil.exclusive(lock, "x"):
                break
        except fsutil.SafetyError:
            assert time.time() < deadline, "the lock is still held after the report died"
            time.sleep(0.1)
    if sys.platform.startswith("linux"):  # PR_SET_PDEATHSIG: the child ended too
        assert _ended(child_pid, timeout_s=10)


def _ended(pid: int, timeout_s: float) -> bool:
    """Whether the process ``pid`` has ended (gone, or a zombie nobody reaped yet)."""
    deadline = time.time() + timeout_s
    while time.time() < deadline:
        try:
            with open(f"/proc/{pid}/stat") as f:
                state = f.read().rsplit(")", 1)[1].split()[0]
        except FileNotFoundError:
            return True
        if state in ("Z", "X"):
            return True
        time.sleep(0.1)
    return False


def test_a_page_that_only_reads_never_computes_the_comparison(tmp_path):
    """Page 03 in a report waits for the report's comparison and reads it; when the report
    failed or was stopped it says so at once instead of computing the 24 h comparison again
    (and keeping the stopped report waiting for it)."""
    from types import SimpleNamespace

    from eits import compare

    res = SimpleNamespace(interim_dir=tmp_path, key="0123456789abcdef",
                          patient=SimpleNamespace(id="p01"))
    with pytest.raises(RuntimeError, match="was not computed"):
        compare.comparison(res, truth="truth.npz", compute=False)
    assert (tmp_path / ".comparison.lock").exists()  # it waited for the lock first
