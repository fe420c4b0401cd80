"""A patient's report (``eits report``): compute, then render. The patient's result, the
model comparison and the bench recordings of its sensor are computed (or found in the
store) first; then the pages render from the stored results in parallel and only read;
the folder is published whole."""

from __future__ import annotations

import os
import tempfile
import time
from pathlib import Path

from eits.reporting.index import PATIENT_NOTEBOOKS, TITLES, build_index, report_pages
from eits.reporting.publish import (
    MARKER,
    OWNED,
    STUDY_DIR,
    _json_safe,
    _recover,
    is_current,
    publish,
)
from eits.reporting.runner import ReportError, notebook_path, run_notebook


def _import_page_libraries() -> None:
    """Import what the page threads and the index's figures import (IPython through
    papermill and nbconvert, pyplot), here in the calling thread and before the threads
    start: two threads importing IPython at once see it half initialised
    (``AttributeError: partially initialized module 'IPython'``), as pyplot looks at a
    loaded IPython when it makes its first figure."""
    import IPython  # noqa: F401
    import jupytext  # noqa: F401
    import matplotlib.pyplot  # noqa: F401
    import nbconvert  # noqa: F401
    import nbformat  # noqa: F401
    import papermill  # noqa: F401
    from nbconvert import HTMLExporter  # noqa: F401


def report_key(res, bench_keys=()) -> str:
    """What a published report depends on beyond the processed result's key (which holds
    the inputs, parameters and the package's code): the notebooks' sources and the bench
    recordings' results it shows (``bench_keys``: :func:`eits.compare.bench_status` keys,
    so a changed bench recording, calibration or reference period makes it stale)."""
    from eits.fsutil import file_sha256
    from eits.store import stage_key

    return stage_key("report", result=res.key, benches=list(bench_keys),
                     notebooks=[file_sha256(notebook_path(n)) for n in PATIENT_NOTEBOOKS])


def _cpu_s() -> float:
    """CPU time (user + system, s) of this process and of its children that have ended
    (the page kernels, the bench worker): a report's figure that load on a shared machine
    inflates less than its wall-clock time."""
    import resource

    return sum(r.ru_utime + r.ru_stime for r in (resource.getrusage(resource.RUSAGE_SELF),
                                                 resource.getrusage(resource.RUSAGE_CHILDREN)))


def _bench_all(bench_ids, registry_path: str, params) -> dict[str, float]:
    """Scores and figures of each bench recording (stored); their times (the report's
    breakdown). Runs in a worker process of the report (:mod:`eits.workers`)."""
    from eits import compare
    from eits.config import load_registry

    registry = load_registry(registry_path, check_files=False)
    times = {}
    for b in bench_ids:
        t0 = time.perf_counter()
        compare.bench_scores(b, registry=registry, params=params)
        compare.bench_figures(b, registry=registry, params=params)
        times[f"bench {b} (worker process)"] = time.perf_counter() - t0
    return times


def _in_worker(fn, *args, meanwhile=None):
    """``fn(*args)`` in a worker process of its own (:func:`eits.workers.process_pool`),
    which ends when it returns: the memory it took goes with it. Its errors are raised
    here; a worker killed (the system out of memory) is one line that says so.
    ``meanwhile``: called here while the worker runs, once it has been forked (a fork
    never copies an import half done by another thread)."""
    from concurrent.futures.process import BrokenProcessPool

    from eits import workers

    with workers.process_pool(1) as pool:
        try:
            future = pool.submit(fn, *args)  # (the worker is forked here)
            if meanwhile is not None:
                meanwhile()
            return future.result()
        except BrokenProcessPool:
            raise ReportError(f"the worker process of the report's {fn.__name__.strip('_')} "
                              "was killed (out of memory?); no report written") from None


def _compute(patient_id: str, registry, params, truth, sha: str) -> dict[str, float]:
    """The patient's processing and its model comparison, stored (what the pages read);
    their times. Runs in a worker process of the report (:func:`_in_worker`): the result
    at full rate (``keep_arrays``: the comparison runs every model on it) never reaches
    the report's own process."""
    from eits import compare, pipeline

    t0 = time.perf_counter()
    res = pipeline.process(patient_id, registry=registry, params=params, keep_arrays=True,
                           recording_sha256=sha)
    times = {"processing": time.perf_counter() - t0}
    t0 = time.perf_counter()
    if res.has_gyroscope:
        compare.comparison(res, truth=truth, registry=registry)
        compare.first_hours_sectors(res)  # (and the first 3 h)
    times["comparison"] = time.perf_counter() - t0
    res.release_arrays()  # the recording's files on disk deleted
    return times


def _long_wear(res) -> bool:
    """Whether the pages render one at a time, the index's figures and the exports after
    them (:data:`eits.ondisk.LONG_WEAR_H`)."""
    from eits.ondisk import long_wear

    return long_wear(res.qc.get("duration_s", 0.0))


def _page_kernels(res, shown) -> int:
    """How many pages render at once (:func:`_long_wear`)."""
    return 1 if _long_wear(res) else max(1, len(shown))


def build_patient_report(patient_id: str, out_root: str | os.PathLike | None = None,
                         *, registry=None, params=None,
                         force: bool = False, timings: dict | None = None) -> Path:
    """Process a patient once and write ``<out_root>/<id>/``: notebooks 02-04 and an index.

    The id is checked (:func:`eits.config.check_id`) and looked up in the registry before
    anything is written. One run per patient at a time (a lock). The pipeline and the model
    comparison run once, here; every page reads that one cached result by its key. The
    report is assembled in a temporary folder of its own and published only when every
    page succeeded (:func:`publish`): a failure or Ctrl-C leaves the previous report as it
    was. A published report of the same processed result, code and notebooks is current:
    it is kept as it is unless ``force`` (``eits report --force``).
    ``params`` (:class:`eits.params.PipelineParams`) reach every step and page: the
    pages read the result of exactly these parameters by its key. Raises
    :class:`ReportError` naming the failing cell; a report of the same patient running
    in another process, with :class:`eits.fsutil.Busy` (never waited for).
    ``timings``: a dict the report fills with its stages' seconds (``total`` the run
    time that the index and ``summary.json`` show).
    """
    import json
    from concurrent.futures import ThreadPoolExecutor

    from eits import compare, exports, fsutil, pipeline
    from eits.config import check_id, load_registry

    t0, cpu0 = time.perf_counter(), _cpu_s()
    check_id(patient_id, "patient")
    if patient_id == STUDY_DIR:
        raise ReportError(f"'{STUDY_DIR}' is the study folder reports/{STUDY_DIR}/, not a "
                          "patient: run `eits study` for it")
    # another patient's missing file does not stop this one's report (the study's rows)
    reg = registry or load_registry(check_files=False)
    entry = reg.patient(patient_id)  # an unknown id stops here, before anything is touched
    for key in ("recording", "periods_file", "truth"):
        f = getattr(entry, key, None)
        if f is not None and not Path(f).is_file():
            from eits.config import ConfigError

            raise ConfigError(f"{reg.relative(reg.path)}: [patients.{patient_id}].{key}: "
                              f"file {reg.relative(f)} does not exist or is not a file")
    out_root = Path(out_root).absolute() if out_root else reg.root / "reports"
    fsutil.refuse_raw(out_root, reg.root / "data" / "raw", "report folder")
    final = out_root / patient_id
    fsutil.ensure_inside(final, out_root, "report")
    fsutil.refuse_reserved(final, reg.root, f"the report of {patient_id}")
    out_root.mkdir(parents=True, exist_ok=True)  # after the checks: nothing made if refused
    times: dict[str, float] = timings if timings is not None else {}
    with fsutil.exclusive(out_root / f".{patient_id}.lock", f"a report of patient {patient_id}"), \
            fsutil.hashes_remembered():
        _recover(out_root, patient_id)
        partial = Path(tempfile.mkdtemp(prefix=f".{patient_id}.partial-", dir=out_root))
        os.chmod(partial, 0o777 & ~fsutil._umask())  # mkdtemp's folder is private (0700)
        try:
            from eits.params import PipelineParams

            run_params = (params or PipelineParams()).for_patient(entry)
            bench_ids = compare.benches_for(entry, reg)
            status = {b: compare.bench_status(b, registry=reg, params=run_params)
                      for b in bench_ids}
            bench_keys = [key for key, _ in status.values()]
            todo = [b for b, (_, cached) in status.items() if not cached]
            truth = entry.truth or None  # its file: loaded only to compute the comparison
            sha = fsutil.file_sha256(entry.recording)
            res = None
            if pipeline.is_cached(patient_id, registry=reg, params=params,
                                  recording_sha256=sha):
                res = pipeline.process(patient_id, registry=reg, params=params,
                                       recording_sha256=sha)
            if res is not None and not force and is_current(
                    final, report_key(res, bench_keys), pages=report_pages(res)):
                # nothing changed: the published report is of this very result and code,
                # and whole
                fsutil.remove_owned(partial, out_root, rmdir=True)
                times["processing"] = times["total"] = time.perf_counter() - t0
                times["report is current"] = 0.0
                return final
            # compute, then render, one heavy process at a time: each stage that holds
            # a recording at full rate runs alone in a worker process that ends with it
            # (its arrays, and what its allocator keeps of them, leave with it; this
            # process holds only the stored results the pages and the index read). The
            # sensor's bench recordings first (page 03 shows them), then the processing
            # and the comparison, then the three pages at once
            if todo:
                times.update(_in_worker(_bench_all, todo, str(reg.path), run_params,
                                        meanwhile=_import_page_libraries))
            if res is None or (res.has_gyroscope  # else nothing to compare
                               and not compare.is_cached(res, truth=truth)):
                times.update(_in_worker(_compute, patient_id, reg, params, truth, sha,
                                        meanwhile=_import_page_libraries))
                res = pipeline.process(patient_id, registry=reg, params=params,
                                       recording_sha256=sha)  # (stored: read)
            else:
                times["processing"] = time.perf_counter() - t0
            # the page libraries (6 s of imports) are imported while the first worker
            # runs; here (no worker ran: a cached result) before the page threads, which
            # would race importing them; a second call finds them imported
            _import_page_libraries()
            nb_params = {"patient": patient_id, "key": res.key, "registry": str(reg.path)}
            shown = report_pages(res)  # without a gyroscope: no pages 02 and 03
            parts: dict[str, dict] = {n: {} for n in shown}

            def index_inputs():  # the index's figures and the exports (R, SPSS)
                ep = res.posture()
                exports.write_exports(res, partial, ep=ep, owned=OWNED)
                return res.summary()  # (of ep: posture() is computed once)

            with ThreadPoolExecutor(max_workers=_page_kernels(res, shown)) as pages:
                futures = {name: pages.submit(run_notebook, name, nb_params,
                                              partial / f"{name}.html",
                                              timings=parts[name], owned=OWNED)
                           for name in shown}
                # while the pages run; past LONG_WEAR_H after them (the epochs of
                # days in this process and a page's kernel at once: 1.6 GB at 9 days)
                summary = None if _long_wear(res) else index_inputs()
                links = {TITLES[n]: f"{n}.html" for n in shown}
                for name in shown:
                    futures[name].result()
                    times[f"notebook {name} (cells)"] = parts[name]["execute_s"]
                    times[f"notebook {name} (HTML export)"] = parts[name]["html_s"]
            if summary is None:
                summary = index_inputs()
            rkey = report_key(res, bench_keys)
            # the report's run time, measured once: the index, summary.json and `eits
            # report` ("total") give this number (writing the index and publishing follow)
            run_s = time.perf_counter() - t0
            index = build_index(res, summary, links, run_s)
            fsutil.write_text(partial / "index.html", index, owned=OWNED)
            fsutil.write_text(partial / "summary.json", json.dumps(_json_safe(
                {"patient": patient_id, "key": res.key, **summary,
                 "processing_s": times["processing"], "report_s": run_s}),
                indent=1, allow_nan=False), owned=OWNED)
            fsutil.write_text(partial / MARKER, f"eits report of {patient_id}, key {res.key}, "
                                                f"report {rkey}\n", owned=OWNED)
            publish(partial, final, out_root)
        except BaseException:
            fsutil.remove_owned(partial, out_root, rmdir=True)
            raise
    times["index and publishing (after the run time)"] = time.perf_counter() - t0 - run_s
    times["total"] = run_s
    times["CPU of every process (pages, bench worker)"] = _cpu_s() - cpu0
    return final
