"""Running a study: each patient's report state, the plan, the parallel build and the
study folder published whole (:func:`run_study`)."""

from __future__ import annotations

import contextlib
import json
import os
import sys
import tempfile
import time
from concurrent.futures import ThreadPoolExecutor, as_completed
from dataclasses import asdict, dataclass, field
from pathlib import Path

import pandas as pd

from eits import fsutil
from eits.reporting import STUDY_DIR  # the study folder's name (no patient may have it)
from eits.study.settings import _MARKER, DEIDENTIFIED_FILE, OWNED, StudyParams
from eits.study.table import (
    _private,
    _read_json,
    _registry,
    deidentified_table,
    one_line,
    patients_table,
    write_table,
)


# =========================================================================== keys and state
def current_key(pid: str, *, registry=None, params=None,
                recording_sha256: str | None = None) -> str:
    """The cache key :func:`eits.pipeline.process` would compute now for patient ``pid``.

    The recording is hashed (SHA-256 of its bytes), never decoded; the rest of the key is
    :func:`eits.pipeline.cache_key` of the registry entry, the calibration file, the
    reviewed periods file, the parameters (default :class:`~eits.params.PipelineParams`,
    the report's) and the code.
    """
    from eits.params import PipelineParams
    from eits.pipeline import cache_key

    reg = _registry(registry)
    entry = reg.patient(pid)
    p = (params or PipelineParams()).for_patient(entry)
    sha = recording_sha256 or fsutil.file_sha256(entry.recording)
    return cache_key(entry, reg, p, sensors_dir=reg.sensors_dir, recording_sha256=sha)


def report_state(pid: str, reports_dir: str | os.PathLike, key: str,
                 interim_dir: str | os.PathLike | None = None) -> str:
    """"missing" (no readable ``reports/<pid>/summary.json``), "stale" (its key differs
    from ``key``, a page or export is missing or changed since the report wrote it, or the
    result ``key`` is not in the store ``interim_dir/<pid>/``) or "current"."""
    from eits import pipeline
    from eits.reporting import OWNED as REPORT

    folder = Path(reports_dir) / pid
    s = _read_json(folder / "summary.json")
    if s is None:
        return "missing"
    if s.get("key") != key or fsutil.changed_owned(folder, group=REPORT) or \
            "index.html" not in fsutil.owned_files(folder):
        return "stale"
    if interim_dir is not None and not pipeline._intact(Path(interim_dir) / pid, key):
        return "stale"
    return "current"


def _is_error(v) -> bool:
    """Whether a plan's ``error`` cell holds an error (a non-empty string; None and NaN
    are no error)."""
    return isinstance(v, str) and bool(v.strip())


def plan(registry=None, reports_dir: str | os.PathLike | None = None, *,
         failed: dict | None = None, retry_failed: bool = False, jobs: int = 2,
         run_params=None) -> pd.DataFrame:
    """Each registered patient's state: columns ``patient``, ``recording_sha256``,
    ``key`` (now), ``state`` (missing, stale, current, or "failed before" when the last
    run failed with the same key and ``retry_failed`` is off) and ``error`` (a key that
    cannot be computed, e.g. an unreadable recording, is a failure too). Recordings are
    hashed in ``jobs`` threads (hashlib releases the GIL). ``run_params``: the
    :class:`~eits.params.PipelineParams` the reports are built with (default: the
    defaults)."""
    reg = _registry(registry)
    reports_dir = Path(reports_dir) if reports_dir else reg.root / "reports"
    failed = failed or {}

    def one(pid):
        try:
            sha = fsutil.file_sha256(reg.patients[pid].recording)
            key = current_key(pid, registry=reg, params=run_params, recording_sha256=sha)
        except Exception as exc:  # noqa: BLE001 - any failure is the patient's row
            return {"patient": pid, "recording_sha256": None, "key": None, "state": "failed",
                    "error": _private(one_line(exc), reg)}
        state = report_state(pid, reports_dir, key, reg.interim_dir)
        err = None
        if state != "current" and not retry_failed and failed.get(pid, {}).get("key") == key:
            state, err = "failed before", failed[pid].get("error")
        return {"patient": pid, "recording_sha256": sha, "key": key, "state": state,
                "error": err}

    with ThreadPoolExecutor(max_workers=max(1, jobs)) as pool:
        rows = list(pool.map(one, list(reg.patients)))
    # object columns: None stays None (a string column would make it NaN, which is true)
    return pd.DataFrame(rows, columns=["patient", "recording_sha256", "key", "state", "error"],
                        dtype=object)


# =========================================================================== running
def _build_one(pid: str, out_root: str, registry_path: str, run_params: dict | None = None
               ) -> tuple[str, str | None, float, dict, bool]:
    """Worker: build one patient's report; return (pid, error or None, seconds, the
    report's stage timings, whether another process was building it: never waited for,
    the patient is left to the next study run). Plain arguments only (paths, the run
    parameters as :meth:`~eits.params.PipelineParams.to_dict`), so any executor's worker
    can take it, on this machine or another that shares the study folder."""
    import warnings
    from types import SimpleNamespace

    from eits.config import load_registry
    from eits.params import PipelineParams
    from eits.reporting import build_patient_report

    t0, times = time.perf_counter(), {}
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # the report shows them
            build_patient_report(
                pid, out_root, params=None if run_params is None else
                PipelineParams.from_dict(run_params), timings=times,
                registry=load_registry(registry_path, check_files=False))
    except fsutil.Busy as exc:  # built elsewhere now: not waited for, not a failure
        return (pid, f"{one_line(exc)}; run the study again when it ends",
                time.perf_counter() - t0, {}, True)
    except Exception as exc:  # noqa: BLE001 - reported in the table, the study goes on
        reg = SimpleNamespace(root=Path(registry_path).resolve().parent.parent)
        return pid, _private(one_line(exc), reg), time.perf_counter() - t0, {}, False
    return pid, None, time.perf_counter() - t0, times, False


@dataclass
class StudyRun:
    """What :func:`run_study` did: the plan, the patients built, failures, timings."""

    folder: Path
    plan: pd.DataFrame
    built: dict = field(default_factory=dict)      # pid -> seconds
    errors: dict = field(default_factory=dict)     # pid -> one-line error
    busy: set = field(default_factory=set)         # pids a report elsewhere was building
    timings_s: dict = field(default_factory=dict)  # stage -> seconds
    report_timings_s: dict = field(default_factory=dict)  # pid -> the report's stages
    table: pd.DataFrame | None = None
    deidentified: Path | None = None  # the de-identified export, when written


def run_study(registry=None, out_root: str | os.PathLike | None = None,
              params: StudyParams | None = None, *, run_params=None,
              progress: bool | None = None, log=None, executor=None) -> StudyRun:
    """Bring every patient's report up to date, then write ``<out_root>/study/``.

    Parameters
    ----------
    registry : Registry, optional
        Default :func:`eits.config.load_registry` (``EITS_REGISTRY``).
    out_root : path, optional
        The reports folder (default ``reports/`` of the study folder).
    params : StudyParams
    run_params : PipelineParams, optional
        The settings every patient's report is built with (``eits study --set``, the same
        names as ``eits report --set``); default the defaults. They are in each patient's
        key, so a change makes every report stale, and in the study's provenance.
    progress : bool, optional
        A tqdm bar over patients; by default only on a terminal.
    log : callable, optional
        Called with one line per finished patient (the CLI prints them).
    executor : concurrent.futures.Executor, optional
        Where the reports are built, one task per patient (``submit`` and its futures);
        default :func:`eits.workers.process_pool` of ``params.jobs`` processes. Any other,
        e.g. :func:`eits.workers.cluster_executor` (``eits study --scheduler``), must
        have its workers see the study folder at the same path and run one report per
        process (not a thread pool); it is checked once (:func:`_check_worker`) before
        any patient and left open.
        The study lock, the plan, the table, the page and publishing stay here.

    Returns
    -------
    StudyRun
    """
    from eits.config import ConfigError
    from eits.reporting import publish, run_notebook

    p = params or StudyParams()
    reg = _registry(registry)
    if STUDY_DIR in reg.patients:
        raise ConfigError(f"{reg.relative(reg.path)}: patient id '{STUDY_DIR}' is the name of "
                          "the study folder reports/study/; rename the patient")
    out_root = Path(out_root).absolute() if out_root else reg.root / "reports"
    fsutil.refuse_raw(out_root, reg.raw_dir, "report folder")
    final = out_root / STUDY_DIR
    fsutil.ensure_inside(final, out_root, "study report")
    fsutil.refuse_reserved(final, reg.root, "the study report")
    out_root.mkdir(parents=True, exist_ok=True)  # after the checks: nothing made if refused
    t0 = time.perf_counter()
    with fsutil.exclusive(out_root / f".{STUDY_DIR}.lock", "a study run"):
        _recover(out_root, reg.patients)
        # the last run's failures, as it wrote them (an edited file is not believed)
        failed = (_read_json(final / "failed.json") or {}) if fsutil.is_owned(
            final / "failed.json", group=OWNED) else {}
        pl = plan(reg, out_root, failed=failed, retry_failed=p.retry_failed, jobs=p.jobs,
                  run_params=run_params)
        run = StudyRun(folder=final, plan=pl)
        run.timings_s["plan (hash recordings)"] = time.perf_counter() - t0
        todo = pl.loc[pl.state.isin(["missing", "stale"]), "patient"].tolist()
        errors = {r.patient: r.error for r in pl.itertuples() if _is_error(r.error)}
        t1 = time.perf_counter()
        if todo:
            _build_all(todo, out_root, reg, p.jobs, run, progress, log, run_params,
                       executor)
        errors.update(run.errors)
        run.errors = errors
        run.timings_s["patient reports"] = time.perf_counter() - t1
        t2 = time.perf_counter()
        keys = dict(zip(pl.patient, pl.key, strict=True))
        fail_json = {pid: {"key": keys.get(pid), "error": err}  # busy: tried again next run
                     for pid, err in errors.items() if pid not in run.busy}
        table = patients_table(reg, out_root, errors=errors,
                               checksums=dict(zip(pl.patient, pl.recording_sha256,
                                                  strict=True)), keys=keys)
        run.table = table
        partial = Path(tempfile.mkdtemp(prefix=f".{STUDY_DIR}.partial-", dir=out_root))
        os.chmod(partial, 0o777 & ~fsutil._umask())  # mkdtemp's folder is private (0700)
        try:
            write_table(table, partial / "patients.csv", owned=OWNED)
            fsutil.write_text(partial / "failed.json",
                              json.dumps(fail_json, indent=1, allow_nan=False), owned=OWNED)
            fsutil.write_text(partial / "provenance.json",
                              json.dumps(provenance(reg, p, table, run_params), indent=1),
                              owned=OWNED)
            run.timings_s["study table"] = time.perf_counter() - t2
            if p.deidentify or reg.study.deidentify:
                t4 = time.perf_counter()
                run.deidentified = final / write_deidentified(
                    partial / DEIDENTIFIED_FILE, reg, table, keys).name
                run.timings_s["de-identified export"] = time.perf_counter() - t4
            t3 = time.perf_counter()
            run_notebook("05_study", {"study_dir": str(partial), "reports_dir": str(out_root),
                                      "registry": str(reg.path)},
                         partial / "index.html", owned=OWNED)
            run.timings_s["notebook 05_study"] = time.perf_counter() - t3
            fsutil.write_text(partial / _MARKER, "eits study report\n", owned=OWNED)
            publish(partial, final, out_root)
        except BaseException:
            fsutil.remove_owned(partial, out_root, rmdir=True)
            raise
        _recover(out_root)  # the old study folder, renamed aside by publish
    run.timings_s["total"] = time.perf_counter() - t0
    return run


#: The modification time every member of the de-identified export carries (a zip entry
#: needs one; the real one would date the export).
_ZIP_TIME = (1980, 1, 1, 0, 0, 0)


def write_deidentified(path: Path, registry, table: pd.DataFrame, keys: dict) -> Path:
    """Write the de-identified export ``path`` (a zip file, atomically, owned by the
    study run): ``patients.csv`` (:func:`~eits.study.table.deidentified_table`) and, for
    each patient whose report is current, ``<code>/<export>`` as
    :func:`eits.exports.deidentified` gives it from the stored result ``keys[pid]``.
    The codes come from the study key file (:func:`eits.config.study_key.study_codes`),
    which stays in the study folder. Every member is checked before it is written
    (:func:`eits.exports.check_deidentified`: no date, clock time, patient id or device
    serial); a ValueError names the one that is not, and no file is left."""
    import warnings
    import zipfile

    from eits import exports, pipeline
    from eits.config.study_key import study_codes

    reg = registry
    codes = study_codes(reg, list(table["patient"]))
    words = [pid for pid in reg.patients if len(pid) >= 2]
    words += [str(d) for d in reg.sensors if len(str(d)) >= 2]
    with fsutil.atomic_path(path, owned=OWNED) as tmp, zipfile.ZipFile(
            tmp, "w", compression=zipfile.ZIP_DEFLATED) as z:

        def add(name: str, t) -> None:  # checked first: a failed check leaves no file
            exports.check_deidentified(name, t, words)
            info = zipfile.ZipInfo(name, date_time=_ZIP_TIME)
            info.compress_type = zipfile.ZIP_DEFLATED
            z.writestr(info, exports.export_bytes(name.rsplit("/", 1)[-1], t))

        add("patients.csv", deidentified_table(table, codes))
        for r in table.itertuples():  # one patient in memory at a time
            if r.status != "ok":
                continue
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")  # the patient's report shows them
                res = pipeline.load(r.patient, keys[r.patient], registry=reg)
                ep = res.posture()
            dev = res.qc.get("device_id")
            if dev is not None and len(str(dev)) >= 3:
                words.append(str(dev))
            for name, t in exports.deidentified(res, ep, code=codes[r.patient],
                                                hour_of_day=reg.study.hour_of_day).items():
                add(f"{codes[r.patient]}/{name}", t)
    return path


def _recover(out_root: Path, patients=()) -> None:
    """Restore an old study folder left aside by an interrupted publish; delete the files
    (only those a study run writes) of old and unfinished temporary study folders, and
    those of the ``patients``' reports a killed study left (each under its lock)."""
    from eits.reporting.publish import _recover as recover
    from eits.reporting.publish import recover_all

    recover(out_root, STUDY_DIR)
    recover_all(out_root, patients)


def _build_all(todo, out_root: Path, reg, jobs: int, run: StudyRun, progress, log,
               run_params=None, executor=None) -> None:
    from tqdm import tqdm

    from eits.workers import process_pool

    if progress is None:
        progress = sys.stderr.isatty()
    if executor is not None:  # a cluster that cannot build a report fails here, once
        executor.submit(_check_worker).result()
    bar = tqdm(total=len(todo), desc="patients", unit="patient", disable=not progress)
    with contextlib.ExitStack() as stack:
        if executor is None:  # workers end with this process
            executor = stack.enter_context(process_pool(min(jobs, len(todo))))
        _collect(executor, todo, out_root, reg, run, bar, log, run_params)
    bar.close()


def _check_worker() -> None:
    """Run once on a given executor before any patient: RuntimeError (one line) where its
    worker cannot build reports as the local pool's do: a daemonic process
    (:func:`eits.workers.check_can_start_pool`), or a Dask worker of more than one thread.
    Two reports in one process share Python's warnings filters, so one report counts the
    other's warnings or loses its own (a 3-patient study on two threads gave one patient
    ``warnings_count`` 2, not 3)."""
    from eits.workers import check_can_start_pool

    check_can_start_pool()
    try:
        from distributed import get_worker

        threads = get_worker().state.nthreads
    except (ImportError, ValueError):  # not a Dask worker
        return
    if threads > 1:
        raise RuntimeError(f"this Dask worker runs {threads} threads, and two reports in one "
                           "process mix their warnings: start the workers with one thread "
                           "each (dask worker --nthreads 1; SLURMCluster(cores=1, processes=1))")


def _collect(pool, todo, out_root: Path, reg, run: StudyRun, bar, log, run_params=None
             ) -> None:
    """Submit every patient to the pool and record each result as it comes."""
    rp = None if run_params is None else run_params.to_dict()
    futures = [pool.submit(_build_one, pid, str(out_root), str(reg.path), rp)
               for pid in todo]
    for f in as_completed(futures):
        pid, err, sec, stages, busy = f.result()
        if busy:
            run.busy.add(pid)
        if err:
            run.errors[pid] = err
        else:
            run.built[pid] = sec
            run.report_timings_s[pid] = stages
        bar.update(1)
        bar.set_postfix_str(pid)
        if log:
            log(f"{pid}: {'FAILED: ' + err if err else 'report built'} ({sec:.0f} s)")


def provenance(registry, params: StudyParams, table: pd.DataFrame, run_params=None) -> dict:
    """The study's provenance: eits version and commit, the registry's and each input's
    SHA-256 (recordings, sensor calibration files), the study parameters and the pipeline
    parameters the reports were built with (``run_params``, before each patient's own
    registry settings)."""
    from eits import __version__
    from eits.params import PipelineParams
    from eits.reporting import git_commit

    reg, rp = registry, run_params or PipelineParams()
    inputs = {reg.relative(reg.path): fsutil.file_sha256(reg.path)}
    for r in table.itertuples():
        if isinstance(r.recording_sha256, str):
            inputs[reg.relative(reg.patients[r.patient].recording)] = r.recording_sha256
    for dev in sorted(reg.sensors):
        f = reg.sensors_dir / f"{dev}.toml"
        if f.exists():
            inputs[reg.relative(f)] = fsutil.file_sha256(f)
    return {"eits_version": __version__, "git_commit": git_commit(),
            "generated": pd.Timestamp.now().floor("s").isoformat(),
            "registry": reg.relative(reg.path), "patients": int(len(table)),
            "headline_deg": rp.posture.headline_deg,
            "inputs": inputs, "study_params": asdict(params),
            "pipeline_params": dict(rp.rows())}
