"""Worker processes for independent stages and patients (``concurrent.futures``).

:func:`process_pool` is a :class:`concurrent.futures.ProcessPoolExecutor` whose workers end
with the process that made them: each watches a pipe whose write end only the caller holds,
so when the caller ends, however it ends (``kill -9`` too), the workers read end-of-file and
exit; and each closes its copies of the caller's file locks (:mod:`eits.fsutil`), so a
killed run leaves no lock held and no half-built report running on. A study builds its
patients in one; a report computes the bench recordings of its sensor in one while it
processes the patient.
"""

from __future__ import annotations

import contextlib
import multiprocessing as mp
import os
import threading
from concurrent.futures import ProcessPoolExecutor

from eits import fsutil


def _init(alive_r: int, alive_w: int) -> None:
    fsutil.close_inherited_locks()
    try:
        os.close(alive_w)
    except OSError:  # spawn: not inherited
        pass

    def watch():
        try:
            while os.read(alive_r, 1):
                pass
        except OSError:
            pass
        os._exit(1)

    threading.Thread(target=watch, name="eits-parent", daemon=True).start()


@contextlib.contextmanager
def process_pool(workers: int):
    """A process pool of ``workers`` that ends with the caller (module docstring)."""
    # fork: a worker needs nothing of the caller's state, and spawn would re-run a calling
    # script that lacks an `if __name__ == "__main__"` guard
    ctx = mp.get_context("fork" if "fork" in mp.get_all_start_methods() else "spawn")
    alive_r, alive_w = os.pipe()
    fds = {alive_r, alive_w}
    try:
        with ProcessPoolExecutor(max_workers=max(1, workers), mp_context=ctx,
                                 initializer=_init, initargs=(alive_r, alive_w)) as pool:
            try:
                yield pool
            except BaseException:  # an error or Ctrl-C: the workers end now, unfinished
                os.close(alive_w)
                fds.discard(alive_w)
                raise
    finally:
        for fd in fds:
            os.close(fd)
