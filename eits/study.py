"""The study level: every registered patient in one table, one data-quality page and
cohort figures (``eits study``, notebook 05).

:func:`run_study` brings every patient's report up to date and writes ``reports/study/``:

1. For each registered patient, :func:`report_state` compares the key in its
   ``reports/<id>/summary.json`` with :func:`current_key`, the cache key the pipeline would
   compute now (:func:`eits.pipeline.cache_key`: the recording's SHA-256, the registry
   entry, the calibration file, the reviewed periods file, the parameters and the code),
   found by hashing the recording without decoding it. A report is *missing*, *stale* (the
   keys differ) or *current*.
2. Missing and stale reports are built in parallel over patients
   (:func:`eits.reporting.build_patient_report` in a process pool of ``jobs`` processes).
   A patient whose report fails is recorded with its error (one line) and its key in
   ``reports/study/failed.json``; it is not retried until its key changes (or with
   ``retry_failed``), so a second run with nothing changed reprocesses nothing.
3. :func:`patients_table` builds one row per patient from its ``summary.json``, its
   exports (``quality.json``, ``hourly.csv``, ``episodes.csv``; :mod:`eits.exports`) and
   its registry ``study`` table (the outcomes); a failed patient is a row with its error.
   The table is written to ``patients.csv``; notebook 05 (parameterised, no logic) reads
   it with :func:`load_cohort` and draws the data-quality overview (:func:`quality_overview`,
   GGIR's data-quality report as the model), the cohort figures and the provenance.
4. The study folder is assembled in a temporary folder and published whole
   (:func:`eits.reporting.publish`).

Every column of ``patients.csv`` is in ``docs/exports.md`` ("Study table").

Size: the study level is one layer in one module (its command line is apart, in
:mod:`eits.cli_study`): the report states, the parallel build, the table and the
quality and cohort summaries read the same per-patient rows and keep one column contract
(``docs/exports.md``); split, each part would import the others' row helpers.
"""

from __future__ import annotations

import json
import os
import sys
import tempfile
import time
from concurrent.futures import ThreadPoolExecutor, as_completed
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from eits import exports, fsutil
from eits.reporting import STUDY_DIR  # the study folder's name (no patient may have it)

__all__ = ["StudyParams", "Cohort", "current_key", "report_state", "plan", "run_study",
           "patients_table", "quality_overview", "cohort_hourly", "outcome_groups",
           "load_cohort", "provenance", "STUDY_FILES", "STUDY_DIR"]

#: Files a study run writes into ``reports/study/``, each recorded in the folder's manifest
#: (group :data:`OWNED`); only those are ever replaced or deleted.
STUDY_FILES = ("index.html", "patients.csv", "failed.json", "provenance.json",
               ".eits-study")
OWNED = "study"
_MARKER = ".eits-study"

#: Columns of ``patients.csv`` copied from each patient's ``summary.json`` (same name).
SUMMARY_COLUMNS = (
    "compliance_all_pct", "compliance_first_pct", "compliance_rest_pct",
    "compliance_day_pct", "compliance_night_pct", "episodes", "episodes_total_min",
    "episodes_longest_min", "upright_hours_flagged", "tilt_median_deg",
    "speed_median_dps", "speed_p95_dps", "position_shifts_per_h", "immobility_bouts",
    "immobility_total_h", "hours_recorded", "worn_h", "off_head_h", "off_head_spells",
    "off_head_spells_registry", "excluded_h", "mount_changes", "fault_min", "faults",
    "wear_review_stretches",
    "wear_review_min", "gaps", "gaps_total_s",
    "skipped_blocks", "clipped_samples", "surgery_end", "removal_time", "removal_source",
)
#: Columns of ``patients.csv`` copied from each patient's ``quality.json`` (same name).
QUALITY_COLUMNS = ("calibrated", "calibration_gyr_method", "calibration_acc_method",
                   "drift_model", "drift_fallbacks", "warnings_count")
#: Outcome keys of the registry's ``[patients.<id>.study]`` table, as ``study_<key>``.
OUTCOME_KEYS = ("graft_detachment", "rebubbling", "outcome_notes", "age_band", "sex", "eye")


@dataclass(frozen=True)
class StudyParams:
    """Parameters of a study run and its data-quality flags.

    Attributes
    ----------
    jobs : int, default 2
        Patients processed at once (processes, not threads).
    retry_failed : bool, default False
        Build again the reports of patients that failed with the same key before.
    cohort_hours : int, default 24
        Hours since surgery shown in the cohort's hourly compliance figure.
    outcome : str, default "graft_detachment"
        Registry study key that groups patients in the compliance-by-outcome figure.
    min_worn_h : float, default 12
        Less worn time than this is a severe data-quality issue, h.
    max_off_head_h : float, default 1
        More off-head time than this is a data-quality issue, h.
    max_gaps_s : float, default 60
        More time in gaps than this is a data-quality issue, s.
    """

    jobs: int = 2
    retry_failed: bool = False
    cohort_hours: int = 24
    outcome: str = "graft_detachment"
    min_worn_h: float = 12.0
    max_off_head_h: float = 1.0
    max_gaps_s: float = 60.0

    def __post_init__(self):
        if isinstance(self.jobs, bool) or not isinstance(self.jobs, int) or self.jobs < 1:
            raise ValueError(f"StudyParams.jobs = {self.jobs!r}: give a whole number >= 1")
        if self.outcome not in OUTCOME_KEYS and not self.outcome.startswith("cov_"):
            raise ValueError(f"StudyParams.outcome = {self.outcome!r}: choose one of "
                             f"{list(OUTCOME_KEYS)} or cov_<covariate>")


# =========================================================================== keys and state
def _registry(registry=None):
    """The registry given, else the default one; files are not checked on load (a missing
    recording is that patient's error, not the study's)."""
    from eits.config import load_registry

    return registry or load_registry(check_files=False)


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


def _read_json(path: Path) -> dict | None:
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None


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
         failed: dict | None = None, retry_failed: bool = False, jobs: int = 2
         ) -> pd.DataFrame:
    """Each registered patient's state: columns ``patient``, ``recording_sha256``,
    ``key`` (now), ``state`` (missing, stale, current, or "failed before" when the last
    run failed with the same key and ``retry_failed`` is off) and ``error`` (a key that
    cannot be computed, e.g. an unreadable recording, is a failure too). Recordings are
    hashed in ``jobs`` threads (hashlib releases the GIL)."""
    reg = _registry(registry)
    reports_dir = Path(reports_dir) if reports_dir else reg.root / "reports"
    failed = failed or {}

    def one(pid):
        try:
            sha = fsutil.file_sha256(reg.patients[pid].recording)
            key = current_key(pid, registry=reg, recording_sha256=sha)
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


def one_line(exc: BaseException) -> str:
    """An error as one line: its type and message, whitespace collapsed."""
    msg = " ".join(str(exc).split())
    return f"{type(exc).__name__}: {msg}" if msg else type(exc).__name__


# =========================================================================== running
def _build_one(pid: str, out_root: str, registry_path: str
               ) -> tuple[str, str | None, float, dict, bool]:
    """Worker: build one patient's report; return (pid, error or None, seconds, the
    report's stage timings, whether another process was building it: never waited for,
    the patient is left to the next study run)."""
    import warnings
    from types import SimpleNamespace

    from eits.config import load_registry
    from eits.reporting import build_patient_report

    t0 = time.perf_counter()
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # the report shows them
            build_patient_report(pid, out_root,
                                 registry=load_registry(registry_path, check_files=False))
    except fsutil.Busy as exc:  # built elsewhere now: not waited for, not a failure
        return (pid, f"{one_line(exc)}; run the study again when it ends",
                time.perf_counter() - t0, {}, True)
    except Exception as exc:  # noqa: BLE001 - reported in the table, the study goes on
        reg = SimpleNamespace(root=Path(registry_path).resolve().parent.parent)
        return pid, _private(one_line(exc), reg), time.perf_counter() - t0, {}, False
    return (pid, None, time.perf_counter() - t0,
            dict(getattr(build_patient_report, "last_timings", {})), False)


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


def run_study(registry=None, out_root: str | os.PathLike | None = None,
              params: StudyParams | None = None, *, progress: bool | None = None,
              log=None) -> StudyRun:
    """Bring every patient's report up to date, then write ``<out_root>/study/``.

    Parameters
    ----------
    registry : Registry, optional
        Default :func:`eits.config.load_registry` (``EITS_REGISTRY``).
    out_root : path, optional
        The reports folder (default ``reports/`` of the study folder).
    params : StudyParams
    progress : bool, optional
        A tqdm bar over patients; by default only on a terminal.
    log : callable, optional
        Called with one line per finished patient (the CLI prints them).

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
        _recover(out_root)
        failed = _read_json(final / "failed.json") or {}
        pl = plan(reg, out_root, failed=failed, retry_failed=p.retry_failed, jobs=p.jobs)
        run = StudyRun(folder=final, plan=pl)
        run.timings_s["plan (hash recordings)"] = time.perf_counter() - t0
        todo = pl.loc[pl.state.isin(["missing", "stale"]), "patient"].tolist()
        errors = {r.patient: r.error for r in pl.itertuples() if _is_error(r.error)}
        t1 = time.perf_counter()
        if todo:
            _build_all(todo, out_root, reg, p.jobs, run, progress, log)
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
                              json.dumps(provenance(reg, p, table), indent=1), owned=OWNED)
            run.timings_s["study table"] = time.perf_counter() - t2
            t3 = time.perf_counter()
            run_notebook("05_study", {"study_dir": str(partial), "reports_dir": str(out_root)},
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


def _recover(out_root: Path) -> None:
    """Restore an old study folder left aside by an interrupted publish; delete the files
    (only those a study run writes) of old and unfinished temporary study folders."""
    from eits.reporting import _recover as recover

    recover(out_root, STUDY_DIR)


def _build_all(todo, out_root: Path, reg, jobs: int, run: StudyRun, progress, log) -> None:
    from tqdm import tqdm

    from eits.workers import process_pool

    if progress is None:
        progress = sys.stderr.isatty()
    bar = tqdm(total=len(todo), desc="patients", unit="patient", disable=not progress)
    with process_pool(min(jobs, len(todo))) as pool:  # workers end with this process
        _collect(pool, todo, out_root, reg, run, bar, log)
    bar.close()


def _collect(pool, todo, out_root: Path, reg, run: StudyRun, bar, log) -> None:
    """Submit every patient to the pool and record each result as it comes."""
    futures = [pool.submit(_build_one, pid, str(out_root), str(reg.path)) for pid in todo]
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


# =========================================================================== the table
def _stored(pid: str, key: str | None, registry):
    """A patient's processed result ``key`` from the store (``data/interim/<pid>/``),
    its files checked against the manifest (:func:`eits.pipeline.load`)."""
    from eits import pipeline

    if not key:
        raise FileNotFoundError(f"{pid}: no processed result; run `eits report {pid}`")
    return pipeline.load(pid, key, registry=registry)


def _patient_exports(res, ep=None) -> dict:
    """``quality``, ``hourly`` and ``episodes`` of a processed result (the tables of its
    report's exports, :func:`eits.exports.tables`, computed from the store)."""
    from eits import posture

    ep = ep if ep is not None else res.posture()
    return {"quality": exports.quality(res, ep), "hourly": posture.hourly(ep),
            "episodes": posture.episodes(ep)}


def patient_row(pid: str, reports_dir: Path, registry, key: str | None = None) -> dict:
    """One patient's row of the study table (see :data:`SUMMARY_COLUMNS`,
    :data:`QUALITY_COLUMNS`) from its processed result ``key`` in the store, never from a
    page's output (an edited ``summary.json`` cannot reach the study); raises if the
    report or the result is missing. ``key`` defaults to the key of the report's
    ``summary.json``."""
    folder = reports_dir / pid
    if key is None:
        s = _read_json(folder / "summary.json")
        if s is None:
            raise FileNotFoundError(f"{pid}: no report ({registry.relative(folder)}/"
                                    "summary.json)")
        key = s.get("key")
    from eits import posture

    res = _stored(pid, key, registry)
    ep = res.posture()
    s = posture.summary(ep, res.qc, gaps=res.gaps)
    ex = _patient_exports(res, ep)
    row = {c: s.get(c) for c in SUMMARY_COLUMNS}
    eps = ex["episodes"]
    if len(eps):
        i = int(eps["duration_min"].to_numpy().argmax())
        row["episodes_longest_start"] = pd.Timestamp(eps["start"].iloc[i]).round(
            "ms").isoformat()
        row["episodes_longest_hours_since_surgery"] = float(eps["hours_since_surgery"].iloc[i])
    else:
        row["episodes_longest_start"] = None
        row["episodes_longest_hours_since_surgery"] = None
    hr = ex["hourly"]
    row["upright_min"] = float(hr["minutes upright"].sum()) if len(hr) else 0.0
    q = ex["quality"] or {}
    row.update({c: q.get(c) for c in QUALITY_COLUMNS})
    row["key"] = key
    return {k: posture.json_safe(v) for k, v in row.items()}


#: The first columns of the study table, in order (the rest follow).
LEAD_COLUMNS = ("patient", "status", "error", "report")


def patients_table(registry=None, reports_dir: str | os.PathLike | None = None, *,
                   errors: dict | None = None, checksums: dict | None = None,
                   keys: dict | None = None) -> pd.DataFrame:
    """One row per registered patient (columns in docs/exports.md, "Study table").

    ``errors`` (patient -> one-line error) marks patients whose report failed: their row
    holds the error and the outcomes only. ``checksums`` (patient -> recording SHA-256)
    fills ``recording_sha256``. ``keys`` (patient -> the processed result's key, the
    plan's) says which stored result each row is read from (default: the key of each
    report's ``summary.json``).
    """
    reg = _registry(registry)
    reports_dir = Path(reports_dir) if reports_dir else reg.root / "reports"
    errors = errors or {}
    rows = []
    for pid, entry in reg.patients.items():
        row = {"patient": pid, "status": "ok", "error": None,
               "report": f"../{pid}/index.html"}
        if pid in errors:
            row.update(status="failed", error=errors[pid], report=None)
        else:
            try:
                row.update(patient_row(pid, reports_dir, reg, (keys or {}).get(pid)))
            except Exception as exc:  # noqa: BLE001 - an unreadable report is a failed row
                row.update(status="failed", error=_private(one_line(exc), reg), report=None)
        row["recording_sha256"] = (checksums or {}).get(pid)
        study = entry.study or {}
        for k in OUTCOME_KEYS:
            row[f"study_{k}"] = study.get(k)
        for k, v in (study.get("covariates") or {}).items():
            row[f"cov_{k}"] = v
        rows.append(row)
    cols = [*LEAD_COLUMNS, *SUMMARY_COLUMNS, "episodes_longest_start",
            "episodes_longest_hours_since_surgery", "upright_min", *QUALITY_COLUMNS, "key",
            "recording_sha256", *(f"study_{k}" for k in OUTCOME_KEYS)]
    extra = sorted({c for r in rows for c in r} - set(cols))
    return _typed_columns(pd.DataFrame(rows, columns=[*cols, *extra]))


def _typed_columns(df: pd.DataFrame) -> pd.DataFrame:
    """Counts stay whole numbers and flags booleans when some rows are empty (nullable
    dtypes), so the CSV writes 3, not 3.000000."""
    for c in df.columns:
        vals = [v for v in df[c] if v is not None and not (isinstance(v, float) and np.isnan(v))]
        if vals and all(isinstance(v, bool | np.bool_) for v in vals):
            df[c] = df[c].astype("boolean")
        elif vals and all(isinstance(v, int | np.integer) and not isinstance(v, bool)
                          for v in vals):
            df[c] = df[c].astype("Int64")
    return df


def write_table(table: pd.DataFrame, path: Path, owned: str | None = None) -> Path:
    """Write the study table as CSV (the export conventions of :mod:`eits.exports`: text a
    spreadsheet would take for a formula starts with ``'``)."""
    exports._write_csv(table, path, owned=owned)
    return path


def _private(msg: str, reg) -> str:
    """A message with the study folder's path as ``.`` and the home folder as ``~``
    (privacy: an absolute path names the machine's user)."""
    root = str(reg.root)
    msg = msg.replace(root + os.sep, "").replace(root, ".")
    home = os.path.expanduser("~")
    if home not in ("", "/", "~"):
        msg = msg.replace(home + os.sep, "~" + os.sep).replace(home, "~")
    return msg


def read_table(path: str | os.PathLike) -> pd.DataFrame:
    """Read ``patients.csv`` back (booleans as 1/0, empty = missing)."""
    return pd.read_csv(path, keep_default_na=True)


# =========================================================================== data quality
_LEVELS = ("ok", "check", "bad", "failed")


def quality_overview(table: pd.DataFrame, params: StudyParams | None = None) -> pd.DataFrame:
    """Every recording's data quality on one table, worst first.

    Each issue scores points: a failed report 100; worn time below ``min_worn_h``, no
    sensor calibration, or a drift model that fell back to no correction 10 each ("bad");
    skipped blocks, clipped samples, gaps beyond ``max_gaps_s``, off-head time beyond
    ``max_off_head_h``, an assumed removal time, drift-model fallbacks, unregistered
    mount changes, warnings and stretches counted as worn on mixed evidence (for review)
    1 each ("check"). Columns: ``patient``, ``level``
    (ok, check, bad, failed), ``score``, ``issues`` (text) and the figures they rest on.
    """
    p = params or StudyParams()
    out = []

    def num(r, c, default=0.0):
        v = r.get(c)
        return default if v is None or (isinstance(v, float) and np.isnan(v)) else v

    for r in table.to_dict("records"):
        issues, score = [], 0
        if r.get("status") != "ok":
            issues.append(f"report failed: {r.get('error')}")
            score += 100
        else:
            bad = [(num(r, "worn_h") < p.min_worn_h, f"only {num(r, 'worn_h'):.1f} h worn"),
                   (not num(r, "calibrated", True), "sensor NOT calibrated"),
                   ("fallback: none" in str(r.get("drift_model") or ""),
                    "drift model fell back to no correction")]
            check = [
                (num(r, "skipped_blocks") > 0, f"{num(r, 'skipped_blocks'):.0f} blocks skipped"),
                (num(r, "clipped_samples") > 0,
                 f"{num(r, 'clipped_samples'):.0f} clipped samples"),
                (num(r, "gaps_total_s") > p.max_gaps_s,
                 f"{num(r, 'gaps'):.0f} gaps, {num(r, 'gaps_total_s'):.0f} s"),
                (num(r, "off_head_h") > p.max_off_head_h,
                 f"{num(r, 'off_head_h'):.1f} h off the head"),
                (r.get("removal_source") == "default", "removal time assumed (surgery + 24 h)"),
                (num(r, "drift_fallbacks") > 0,
                 f"{num(r, 'drift_fallbacks'):.0f} drift-model fallbacks"),
                (num(r, "warnings_count") > 0, f"{num(r, 'warnings_count'):.0f} warnings"),
                (num(r, "fault_min") > 0,
                 f"sensor faults excluded: {r.get('faults') or ''}"),
                (num(r, "wear_review_stretches") > 0,
                 f"{num(r, 'wear_review_min'):.0f} min counted as worn on mixed evidence "
                 "(review)"),
            ]
            for hit, text in bad:
                if hit:
                    issues.append(text)
                    score += 10
            for hit, text in check:
                if hit:
                    issues.append(text)
                    score += 1
        level = ("failed" if score >= 100 else "bad" if score >= 10 else
                 "check" if score else "ok")
        out.append({"patient": r["patient"], "level": level, "score": score,
                    "issues": "; ".join(issues) or "none",
                    "worn_h": r.get("worn_h"), "hours_recorded": r.get("hours_recorded"),
                    "gaps": r.get("gaps"), "gaps_total_s": r.get("gaps_total_s"),
                    "skipped_blocks": r.get("skipped_blocks"),
                    "clipped_samples": r.get("clipped_samples"),
                    "off_head_h": r.get("off_head_h"), "calibrated": r.get("calibrated"),
                    "calibration_gyr_method": r.get("calibration_gyr_method"),
                    "drift_model": r.get("drift_model"),
                    "drift_fallbacks": r.get("drift_fallbacks"),
                    "warnings_count": r.get("warnings_count"),
                    "wear_review_min": r.get("wear_review_min"),
                    "fault_min": r.get("fault_min")})
    df = pd.DataFrame(out, columns=["patient", "level", "score", "issues", *_QUALITY_FIGURES])
    if len(df):
        df = df.sort_values(["score", "patient"], ascending=[False, True], kind="stable")
    return df.reset_index(drop=True)


_QUALITY_FIGURES = ("worn_h", "hours_recorded", "gaps", "gaps_total_s", "skipped_blocks",
                    "clipped_samples", "off_head_h", "calibrated", "calibration_gyr_method",
                    "drift_model", "drift_fallbacks", "warnings_count", "wear_review_min",
                    "fault_min")


# =========================================================================== cohort figures
def cohort_hourly(hourlies: dict[str, pd.DataFrame], headline_deg: float = 30.0,
                  hours: int = 24) -> pd.DataFrame:
    """The cohort's compliance per hour since surgery: over the patients with included
    time in hour k, the median and the 25th and 75th percentiles of their
    ``within <headline> deg (%)``, and their number. Index: hour 0 .. ``hours`` - 1."""
    col = f"within {headline_deg:g} deg (%)"
    frame = pd.DataFrame({pid: h.set_index("hour")[col] for pid, h in hourlies.items()
                          if len(h)}, index=pd.RangeIndex(hours, name="hour"))
    vals = frame.to_numpy(float)
    n = np.isfinite(vals).sum(axis=1)
    with np.errstate(all="ignore"):
        import warnings

        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)  # hours with no patient
            q = np.nanpercentile(vals, [25, 50, 75], axis=1) if vals.size else np.full(
                (3, hours), np.nan)
    return pd.DataFrame({"median (%)": q[1], "p25 (%)": q[0], "p75 (%)": q[2],
                         "patients": n}, index=frame.index)


def outcome_groups(table: pd.DataFrame, outcome: str = "graft_detachment") -> pd.DataFrame:
    """Compliance by outcome group (descriptive, no test): for each value of
    ``study_<outcome>`` (or ``cov_<name>``; "not recorded" when empty) among patients with
    a report, the number of patients and the median, 25th and 75th percentile of the
    whole-window and the first-3-h compliance."""
    col = outcome if outcome.startswith("cov_") else f"study_{outcome}"
    ok = table[table["status"] == "ok"]
    columns = ["group", "patients"] + [f"{n}: {q} (%)" for n in ("all", "first 3 h")
                                       for q in ("median", "p25", "p75")]
    if col not in ok or not len(ok):
        return pd.DataFrame(columns=columns)
    groups = ok[col].map(lambda v: _group_name(v, outcome))
    rows = []
    for g, d in ok.groupby(groups, sort=True):
        row = {"group": g, "patients": len(d)}
        for c, name in (("compliance_all_pct", "all"), ("compliance_first_pct", "first 3 h")):
            v = pd.to_numeric(d[c], errors="coerce").dropna()
            row[f"{name}: median (%)"] = float(v.median()) if len(v) else np.nan
            row[f"{name}: p25 (%)"] = float(v.quantile(0.25)) if len(v) else np.nan
            row[f"{name}: p75 (%)"] = float(v.quantile(0.75)) if len(v) else np.nan
        rows.append(row)
    return pd.DataFrame(rows, columns=columns)


@dataclass
class Cohort:
    """What the study page shows (:func:`load_cohort`)."""

    table: pd.DataFrame
    quality: pd.DataFrame
    hourly: pd.DataFrame
    sectors: pd.DataFrame
    outcome: pd.DataFrame
    provenance: dict
    params: StudyParams
    headline_deg: float = 30.0


def load_cohort(study_dir: str | os.PathLike, reports_dir: str | os.PathLike,
                registry=None) -> Cohort:
    """Everything the study page shows, from ``patients.csv`` and ``provenance.json`` in
    ``study_dir`` and each patient's processed result in the store (by the key of its
    row; ``reports_dir`` is kept for the notebook's parameters)."""
    study_dir, reports_dir = Path(study_dir), Path(reports_dir)
    reg = _registry(registry)
    table = read_table(study_dir / "patients.csv")
    prov = _read_json(study_dir / "provenance.json") or {}
    p = StudyParams(**prov.get("study_params", {}))
    headline = float(prov.get("headline_deg", 30.0))
    from eits import posture

    hourlies, sectors = {}, []
    for r in table[table["status"] == "ok"].itertuples():  # from the store, by the row's key
        ep = _stored(r.patient, r.key, reg).posture()
        hourlies[r.patient] = posture.hourly(ep)
        d = posture.export_epochs(ep)
        d = d[d["included"].astype(bool)]
        sectors.append(pd.DataFrame({"direction_deg": d["direction of tilt (deg)"].to_numpy(
            float), "tilt_deg": d["tilt from supine (deg)"].to_numpy(float)}))
    sec = pd.concat(sectors, ignore_index=True) if sectors else pd.DataFrame(
        {"direction_deg": [], "tilt_deg": []})
    return Cohort(table=table, quality=quality_overview(table, p),
                  hourly=cohort_hourly(hourlies, headline, p.cohort_hours), sectors=sec,
                  outcome=outcome_groups(table, p.outcome), provenance=prov, params=p,
                  headline_deg=headline)


def provenance(registry, params: StudyParams, table: pd.DataFrame) -> dict:
    """The study's provenance: eits version and commit, the registry's and each input's
    SHA-256 (recordings, sensor calibration files), the pipeline and study parameters."""
    from eits import __version__
    from eits.params import PipelineParams
    from eits.reporting import git_commit

    reg = registry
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
            "headline_deg": PipelineParams().posture.headline_deg,
            "inputs": inputs, "study_params": asdict(params),
            "pipeline_params": dict(PipelineParams().rows())}


# =========================================================================== figures
def fig_compliance(table: pd.DataFrame, headline_deg: float = 30.0):
    """Compliance per patient (whole worn window), sorted, with the first-3-h figure
    beside each bar."""
    import matplotlib.pyplot as plt

    ok = table[table["status"] == "ok"].copy()
    ok["all"] = pd.to_numeric(ok["compliance_all_pct"], errors="coerce")
    ok["first"] = pd.to_numeric(ok["compliance_first_pct"], errors="coerce")
    ok = ok.sort_values("all", na_position="first")
    fig, ax = plt.subplots(figsize=(8, 0.3 * len(ok) + 1.5))
    y = np.arange(len(ok))
    ax.barh(y - 0.2, ok["all"], height=0.4, label="whole worn window", color="#3b75af")
    ax.barh(y + 0.2, ok["first"], height=0.4, label="first 3 h", color="#ef8636")
    ax.set_yticks(y, ok["patient"])
    ax.set_xlim(0, 100)
    ax.set_xlabel(f"% of worn time within {headline_deg:g} deg of supine")
    ax.legend(loc="lower right", fontsize=8)
    ax.set_title("Compliance per patient (sorted)")
    fig.tight_layout()
    return fig


def fig_hourly(hourly: pd.DataFrame, headline_deg: float = 30.0):
    """The cohort's hourly compliance: median over patients and the interquartile band."""
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(8, 3.2))
    h = hourly.index.to_numpy() + 0.5
    ax.fill_between(h, hourly["p25 (%)"], hourly["p75 (%)"], alpha=0.3, color="#3b75af",
                    label="interquartile range", step=None)
    ax.plot(h, hourly["median (%)"], "o-", color="#3b75af", label="median")
    ax.set_xlim(0, len(hourly))
    ax.set_ylim(0, 100)
    ax.set_xlabel("hours since the end of surgery")
    ax.set_ylabel(f"% within {headline_deg:g} deg")
    ax.legend(fontsize=8, loc="lower left")
    ax.set_title("Cohort compliance per hour")
    fig.tight_layout()
    return fig


def fig_sector(sectors: pd.DataFrame):
    """The cohort's time per ring x sector (gravity form, % of the pooled included time;
    :func:`eits.plots.sector_plot`)."""
    from eits import plots

    return plots.sector_plot(sectors["direction_deg"], sectors["tilt_deg"], absolute=True,
                             title="cohort, gravity form, % of time (all patients pooled)")


def fig_outcome(table: pd.DataFrame, outcome: str = "graft_detachment"):
    """Compliance (whole window and first 3 h) of each patient by outcome group, with the
    number of patients of each group in its label (descriptive, no test)."""
    import matplotlib.pyplot as plt

    groups = outcome_groups(table, outcome)
    col = outcome if outcome.startswith("cov_") else f"study_{outcome}"
    ok = table[table["status"] == "ok"]
    fig, axes = plt.subplots(1, 2, figsize=(8, 3.2), sharey=True)
    for ax, (c, name) in zip(axes, (("compliance_all_pct", "whole worn window"),
                                    ("compliance_first_pct", "first 3 h")), strict=True):
        labels, data = [], []
        for g in groups.itertuples():
            sel = ok[col].map(lambda v, g=g.group: _group_name(v, outcome) == g)
            v = pd.to_numeric(ok.loc[sel, c], errors="coerce").dropna().to_numpy()
            labels.append(f"{g.group}\n(n = {g.patients})")
            data.append(v)
        if data:
            ax.boxplot(data, tick_labels=labels, showfliers=False)
            for i, v in enumerate(data):
                ax.plot(np.full(len(v), i + 1) + np.linspace(-0.08, 0.08, len(v)), v, "o",
                        color="k", alpha=0.6, ms=4)
        ax.set_title(name, fontsize=9)
        ax.set_ylim(0, 100)
    axes[0].set_ylabel("% within the headline angle")
    fig.suptitle(f"Compliance by {outcome.replace('_', ' ')}")
    fig.tight_layout()
    return fig


def _group_name(v, outcome: str) -> str:
    if v is None or (isinstance(v, float) and np.isnan(v)):
        return "not recorded"
    if isinstance(v, bool | np.bool_) or (v in (0, 1) and outcome in ("graft_detachment",
                                                                       "rebubbling")):
        return str(bool(v))
    return str(v)


# =========================================================================== page pieces
def counts_text(table: pd.DataFrame) -> str:
    """"N patients: k with a report, m failed." for the page."""
    ok = int((table["status"] == "ok").sum())
    return f"**{len(table)} patients**: {ok} with a report, {len(table) - ok} failed."


#: The study table's columns the page shows (all of them are in patients.csv).
PAGE_COLUMNS = ("patient", "status", "error", "report", "compliance_all_pct",
                "compliance_first_pct", "compliance_rest_pct", "compliance_day_pct",
                "compliance_night_pct", "episodes", "episodes_total_min",
                "episodes_longest_min", "episodes_longest_hours_since_surgery", "upright_min",
                "tilt_median_deg", "position_shifts_per_h", "worn_h", "off_head_h",
                "study_graft_detachment", "study_rebubbling")


def table_html(table: pd.DataFrame, columns=PAGE_COLUMNS) -> str:
    """The study table's main columns as HTML, each patient's report a link (values
    rounded to 0.1)."""
    from eits.safehtml import esc

    shown = table[[c for c in columns if c in table]].copy().round(1)
    for c in shown.columns:  # every text from data escaped here, where it is rendered
        if shown[c].dtype == object or pd.api.types.is_string_dtype(shown[c].dtype):
            shown[c] = shown[c].map(lambda v: esc(v) if isinstance(v, str) else v)
    shown["report"] = [f'<a href="{r}">report</a>' if isinstance(r, str) else ""
                       for r in shown["report"]]  # (escaped above)
    return shown.set_index("patient").to_html(escape=False, na_rep="")


def hourly_shown(hourly: pd.DataFrame) -> pd.DataFrame:
    """The cohort's hourly table for the page: the hours with patients, as columns."""
    return hourly[hourly["patients"] > 0].round(1).T


def quality_shown(quality: pd.DataFrame) -> pd.DataFrame:
    """The data-quality overview for the page: methods cut to their first words."""
    q = quality.set_index("patient").copy()
    if "calibration_gyr_method" in q:
        q["calibration_gyr_method"] = q["calibration_gyr_method"].map(
            lambda v: str(v).split(":")[0][:24] if isinstance(v, str) else v)
    return q.round(2)


def provenance_html(prov: dict) -> str:
    """The provenance table (:func:`provenance_table`) as HTML, every row shown."""
    return provenance_table(prov).to_html()


def provenance_table(prov: dict) -> pd.DataFrame:
    """The provenance (:func:`provenance`) as an item/value table for the page."""
    rows = [("eits version", prov.get("eits_version")), ("git commit", prov.get("git_commit")),
            ("generated", prov.get("generated")), ("registry", prov.get("registry"))]
    rows += [(f"study parameter: {k}", v) for k, v in prov.get("study_params", {}).items()]
    rows += [(f"input sha256: {k}", v) for k, v in prov.get("inputs", {}).items()]
    rows += [(f"pipeline parameter: {k}", v)
             for k, v in prov.get("pipeline_params", {}).items()]
    return pd.DataFrame(rows, columns=["item", "value"]).set_index("item")
