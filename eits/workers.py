"""Worker processes for independent stages and patients (``concurrent.futures``).

:func:`process_pool` is a :class:`concurrent.futures.ProcessPoolExecutor` whose workers end
with the process that made them: each watches a pipe whose write end only the caller holds,
so when the caller ends, however it ends (``kill -9`` too), the workers read end-of-file and
exit; and each closes its copies of the caller's file locks (:mod:`eits.fsutil`), so a
killed run leaves no lock held and no half-built report running on. A study builds its
patients in one; a report computes the bench recordings of its sensor in one while it
processes the patient.

:func:`cluster_executor` is the other executor a study takes: a Dask cluster's
(``distributed``, the optional extra ``cluster``), whose workers share the study folder.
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


#: What a missing optional extra ``cluster`` says (one line).
NO_CLUSTER = ("the Dask scheduler needs the optional extra 'cluster': "
              "pip install 'eits[cluster]'")


def check_can_start_pool() -> None:
    """Raise RuntimeError (one line) where :func:`process_pool` cannot start: in a daemonic
    process, which may have no children, such as a Dask worker started with
    ``distributed.worker.daemon`` true (Dask's default). A study checks its executor's
    worker with it once before any patient, so such a cluster fails the run, not each
    report."""
    if mp.current_process().daemon:
        raise RuntimeError("this worker is a daemonic process (as Dask's are by default), "
                           "which cannot start a report's worker process: start the Dask "
                           "workers with DASK_DISTRIBUTED__WORKER__DAEMON=False")


@contextlib.contextmanager
def cluster_executor(scheduler: str):
    """A :class:`concurrent.futures.Executor` on a Dask cluster, closed with the block.

    ``scheduler``: ``tcp://host:port`` (any Dask address: a running scheduler, e.g. of
    dask-jobqueue's ``SLURMCluster``) or ``local:N``, a ``distributed.LocalCluster`` of
    ``N`` single-threaded worker processes on this machine: processes, as the local pool's
    (a report's warnings filters and timings are its process's), not daemonic (a report
    starts a worker process of its own), spawned (a calling script needs its ``if
    __name__ == "__main__"`` guard), and like :func:`process_pool`'s they end with the
    caller. Tasks are submitted impure (``pure=False``): a patient submitted again is
    built again, not taken from the scheduler's memory. A malformed ``scheduler`` is a
    ValueError, missing ``distributed`` a RuntimeError (:data:`NO_CLUSTER`), one line.
    """
    kind, sep, n = scheduler.partition(":")
    local = kind == "local" and bool(sep)
    if local and (not n.isdigit() or int(n) < 1):
        raise ValueError(f"--scheduler {scheduler}: give local:N with N >= 1 workers")
    if not local and "://" not in scheduler:
        raise ValueError(f"--scheduler {scheduler}: give tcp://host:port (a running Dask "
                         "scheduler) or local:N (N worker processes here)")
    try:
        import dask
        from distributed import Client, LocalCluster
    except ImportError:
        raise RuntimeError(NO_CLUSTER) from None
    with contextlib.ExitStack() as stack:
        target = scheduler
        if local:
            stack.enter_context(dask.config.set({"distributed.worker.daemon": False}))
            target = stack.enter_context(LocalCluster(
                n_workers=int(n), threads_per_worker=1, processes=True,
                dashboard_address=None))
        client = stack.enter_context(Client(target))
        yield client.get_executor(pure=False)


@contextlib.contextmanager
def process_pool(workers: int):
    """A process pool of ``workers`` that ends with the caller (module docstring)."""
    check_can_start_pool()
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
