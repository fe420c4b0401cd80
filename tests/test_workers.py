"""How work is shared between processes: a pool whose workers end with their caller
(:mod:`eits.workers`), the report's lock (:func:`eits.fsutil.exclusive`), a file hashed
once per process, and the ``eits`` command's light start."""

from __future__ import annotations

import os
import subprocess
import sys
import time

import pytest

from eits import fsutil, workers


def _value(x):
    return {"pid": os.getpid(), "x": x * 2}


def _fails(msg):
    raise FileNotFoundError(msg)


needs_fork = pytest.mark.skipif(sys.platform == "win32", reason="fork is POSIX only")


def test_a_pool_worker_returns_values_and_exceptions():
    with workers.process_pool(1) as pool:
        out = pool.submit(_value, 21).result()
        assert out["x"] == 42 and out["pid"] != os.getpid()
        from eits.io import CwaFormatError  # a reader error reaches the caller as itself

        with pytest.raises(CwaFormatError, match=r"bench\.cwa at byte offset 512: block"):
            pool.submit(_raise_cwa, "bench.cwa").result()


def test_an_error_in_the_caller_ends_the_workers_at_once():
    t0 = time.perf_counter()
    with pytest.raises(KeyError), workers.process_pool(1) as pool:
        pool.submit(time.sleep, 60)
        time.sleep(0.5)
        raise KeyError("boom")
    assert time.perf_counter() - t0 < 20  # not the minute the task asked for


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


def _raise_cwa(path):
    from eits.io import CwaFormatError

    raise CwaFormatError(path, 512, "block checksum mismatch")


@needs_fork
def test_a_killed_report_leaves_no_lock_and_no_worker(tmp_path):
    """Pool workers close their copies of the caller's locks and end with the caller (a
    pipe only the caller writes), so the next run of a killed report is not refused as
    "already running" and no worker goes on computing."""
    lock = tmp_path / ".p.lock"
    code = ("import os, time; from eits import fsutil, workers\n"
            f"with fsutil.exclusive({str(lock)!r}, 'x'), workers.process_pool(1) as pool:\n"
            "    f = pool.submit(os.getpid); print(f.result(), flush=True)\n"
            "    pool.submit(time.sleep, 60); time.sleep(60)\n")
    p = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
    worker_pid = int(p.stdout.readline())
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
    assert _ended(worker_pid, timeout_s=10)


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
    """Page 03 in a report reads the comparison the report stored before the page
    started; when it is missing (the report failed) it says so at once, waiting for
    nothing and computing nothing."""
    from types import SimpleNamespace

    from eits import compare

    res = SimpleNamespace(interim_dir=tmp_path, key="0123456789abcdef", code=None,
                          patient=SimpleNamespace(id="p01"))
    t0 = time.perf_counter()
    with pytest.raises(RuntimeError, match="was not computed"):
        compare.comparison(res, truth="truth.npz", compute=False)
    assert time.perf_counter() - t0 < 5 and not list(tmp_path.glob("*.lock"))


def test_the_cluster_executor_says_in_one_line_what_is_wrong(monkeypatch):
    """``eits study --scheduler`` (issue 24): a malformed address or a missing extra is one
    line naming the fix, before any cluster is started."""
    for bad in ("local:0", "local:two", "local", "host:8786"):
        with pytest.raises(ValueError, match=rf"^--scheduler {bad}: give "), \
                workers.cluster_executor(bad):
            pass
    monkeypatch.setitem(sys.modules, "distributed", None)  # the extra not installed
    with pytest.raises(RuntimeError) as err, workers.cluster_executor("local:1"):
        pass
    assert str(err.value) == workers.NO_CLUSTER
    assert "pip install 'eits[cluster]'" in str(err.value) and "\n" not in str(err.value)
