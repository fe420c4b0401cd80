"""One call run in a forked child process beside the caller (a report's bench recordings).

A report computes its patient and the bench recordings of the patient's sensor at the same
time. The bench does not depend on the patient, so it runs in a process of its own from the
start: it uses the core the 24 h processing leaves idle, and its warnings (Python's warning
filters are global to a process) never reach the patient's result.

:class:`Child` forks, runs ``fn(*args)`` there and hands back its value or its exception.
The child ignores Ctrl-C (the terminal sends it to the whole process group): the caller
stops it (:meth:`Child.stop`), and the child's own ``finally`` blocks then remove their
temporary files (a SIGTERM ends it by ``SystemExit``). Without ``fork`` (Windows) the call
runs in a thread of the caller instead.
"""

from __future__ import annotations

import multiprocessing as mp
import os
import pickle
import signal
import sys
import threading


def _portable(exc: BaseException) -> Exception:
    """What the caller raises for the child's exception: the exception itself if it
    survives pickling, else a RuntimeError with its type and message. An exit or an
    interrupt of the child (SIGTERM, a stray Ctrl-C) is an error of the report in the
    caller, not an exit of the caller."""
    if not isinstance(exc, Exception):
        return RuntimeError(f"the report's background process was stopped "
                            f"({type(exc).__name__}); run the report again")
    try:
        pickle.loads(pickle.dumps(exc))
        return exc
    except Exception:  # noqa: BLE001 - any pickling failure: the type and message only
        return RuntimeError(f"{type(exc).__name__}: {exc}")


def _run(conn, fn, args, parent: int) -> None:  # pragma: no cover - the child
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(143))
    _end_with_parent()
    if os.getppid() != parent:  # the caller died before the line above: end now
        os._exit(143)
    from eits import fsutil

    fsutil.close_inherited_locks()  # the caller's locks stay the caller's
    try:
        out = ("ok", fn(*args))
    except BaseException as exc:  # handed to the caller, who raises it
        out = ("error", _portable(exc))
    try:
        conn.send(out)
    except Exception as exc:  # noqa: BLE001 - a return value that does not pickle
        conn.send(("error", RuntimeError(f"the background result does not pickle: {exc}")))
    conn.close()


def _end_with_parent() -> None:  # pragma: no cover - runs in the child
    """Linux: the child gets SIGTERM when the process that forked it dies (a killed
    report leaves no orphan computing on)."""
    if not sys.platform.startswith("linux"):
        return
    import ctypes

    try:
        ctypes.CDLL("libc.so.6").prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        pass


class Child:
    """``fn(*args)`` in a forked child process, started at once.

    Parameters
    ----------
    fn : callable
        Called in the child; its return value must pickle.
    args : tuple
    """

    def __init__(self, fn, *args):
        self._thread_out: list = []
        if "fork" not in mp.get_all_start_methods():  # pragma: no cover - Windows
            self._proc = None
            self._thread = threading.Thread(target=self._in_thread, args=(fn, args),
                                            daemon=True)
            self._thread.start()
            return
        ctx = mp.get_context("fork")
        self._conn, send = ctx.Pipe(duplex=False)
        self._proc = ctx.Process(target=_run, args=(send, fn, args, os.getpid()),
                                 daemon=True)
        self._proc.start()
        send.close()

    def _in_thread(self, fn, args):  # pragma: no cover - Windows
        try:
            self._thread_out.append(("ok", fn(*args)))
        except BaseException as exc:
            self._thread_out.append(("error", exc))

    def result(self):
        """Wait for the child; its return value, or raise its exception."""
        if self._proc is None:  # pragma: no cover - Windows
            self._thread.join()
            status, value = self._thread_out[0]
        else:
            try:
                status, value = self._conn.recv()
            except (EOFError, OSError, pickle.UnpicklingError, TypeError):
                self._proc.join()
                raise RuntimeError(f"a background process of this report ended (exit code "
                                   f"{self._proc.exitcode}) before its result; run again"
                                   ) from None
            finally:
                self._conn.close()
            self._proc.join()
        if status == "error":
            raise value
        return value

    def stop(self, timeout_s: float = 10.0) -> None:
        """End the child if it still runs (SIGTERM, then SIGKILL after ``timeout_s``)."""
        if self._proc is None or self._proc.exitcode is not None:
            return
        self._proc.terminate()
        self._proc.join(timeout_s)
        if self._proc.exitcode is None:
            self._proc.kill()
            self._proc.join()
