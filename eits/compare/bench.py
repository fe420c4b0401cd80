"""Thesis eq. 6 on the bench recordings of a sensor: each bias model scored against the
reference periods (in-sample and cross-validated), its figures' data; cached per bench
recording by :func:`eits.store.stage_key` (:func:`bench_scores`)."""

from __future__ import annotations

import warnings
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
import pandas as pd

from eits import chain, drift, fsutil
from eits.calibration import apply, load_calibration
from eits.compare.versions import _versions
from eits.config import check_id, load_registry
from eits.evaluation import (
    reference_table,
    rmse_eq6,
)
from eits.io import read_recording
from eits.params import PipelineParams
from eits.stationary import still_periods
from eits.store import stage_key


def benches_for(patient, registry=None) -> list[str]:
    """Ids of every registered bench recording made with the patient's sensor."""
    reg = registry or load_registry(check_files=False)
    return [b.id for b in reg.bench.values() if b.sensor == patient.sensor]


def bench_for(patient, registry=None) -> str:
    """The first of :func:`benches_for`, or ""."""
    ids = benches_for(patient, registry)
    return ids[0] if ids else ""


def _overlaps(periods: pd.DataFrame, s0: int, s1: int) -> np.ndarray:
    return (periods["stop"].to_numpy() > s0) & (periods["start"].to_numpy() < s1)


def _folds(n_ref: int, n_folds: int = 2) -> list[list[int]]:
    """Reference periods per fold of the out-of-sample scoring: every ``n_folds``-th
    period, interleaved (``[[0, 2, 4, ...], [1, 3, 5, ...]]``); one fold of one period."""
    return [list(range(f, n_ref, n_folds)) for f in range(min(n_folds, n_ref))]


def _bench_pass(recording, periods: pd.DataFrame, reference: pd.DataFrame, models, p,
                raw=None, out_of_sample: bool = True, workers: int = 2,
                figure_step: int | None = None, n_folds: int = 2):
    """Eq. 6 rows of every model (and ``raw``), and with ``figure_step`` the Euler angles of
    the figure versions (:func:`_versions`) every ``figure_step``-th sample: one
    orientation per model and version in sample, one per model and fold out of sample."""
    from eits.orientation import euler

    models = list(models)
    versions = {m: label for label, m in _versions(p).items()} if figure_step else {}
    out, eul = [], {}

    def keep_euler(model, q):
        if model in versions:
            eul[versions[model]] = euler(q[::figure_step].astype(np.float64)).astype(np.float32)

    # the yaw of every estimate is unwrapped relative to the run's own model in sample
    # (evaluation.rmse_eq6), so whole turns of drift count; that orientation is also the
    # run's model's in-sample estimate
    fits = drift.period_fits(recording, periods, p.drift)  # once for every model and fold
    anchor = chain.orient(recording, periods, p, fits=fits).q
    keep_euler(p.drift_model, anchor)
    if figure_step and (raw is None or not set(versions) - {None} <= {*models,
                                                                      p.drift_model}):
        raise ValueError("the figure versions need the raw recording and their models")
    if raw is not None:
        q = chain.orientation(raw.acc_g, raw.gyr_dps, raw.t_s, raw.segments, p)
        keep_euler(None, q)
        out.append(rmse_eq6(q, reference, anchor=anchor).assign(model="raw",
                                                                scoring="in-sample"))
        del q
    folds = _folds(len(reference), n_folds)

    def one(name):
        rows_out = []
        if name == p.drift_model:
            q = anchor
        else:
            q = chain.orient(recording, periods, p, model=name, fits=fits).q
            keep_euler(name, q)
        r = rmse_eq6(q, reference, anchor=anchor)
        del q
        label = "calibrated" if name == "none" else name
        rows_out.append(r.assign(model=label, scoring="in-sample"))
        if name == "none":  # nothing is fitted: in and out of sample are the same
            rows_out.append(r.assign(model=label, scoring="out-of-sample"))
            return rows_out
        if not out_of_sample or not folds:
            return rows_out
        rows = []
        for fold in folds:
            ref = reference.iloc[fold]
            keep = np.ones(len(periods), bool)
            for r0, r1 in zip(ref["start"], ref["stop"], strict=True):
                keep &= ~_overlaps(periods, int(r0), int(r1))
            stop = int(ref["stop"].max())
            head = recording.select(0, stop)  # orientation up to the fold's last period
            # each period's line is its own: the fold's fits are the kept rows
            qk = chain.orient(head, periods[keep], p, model=name, fit_on=recording,
                              fits=fits[keep].reset_index(drop=True)).q
            rk = rmse_eq6(qk, ref, anchor=anchor[:stop]).iloc[:-1]
            rk.index = fold
            rows.append(rk)
        oos = pd.concat(rows).sort_index()
        # pooled over all periods: sqrt of the mean square across periods (equal length)
        pooled = np.sqrt((oos[["roll_deg", "pitch_deg", "yaw_deg"]] ** 2).mean())
        oos.loc["all"] = [np.nan, *pooled, pooled.sum()]
        rows_out.append(oos.assign(model=label, scoring="out-of-sample"))
        return rows_out

    # two models at a time: the compiled kernels release the GIL (the order is kept)
    with warnings.catch_warnings(), ThreadPoolExecutor(max_workers=workers) as pool:
        warnings.simplefilter("ignore", drift.DriftWarning)
        for part in pool.map(one, models):
            out.extend(part)
    res = pd.concat(out).rename_axis("period").reset_index()
    cols = ["model", "scoring", "period", "t_start_s", "roll_deg", "pitch_deg", "yaw_deg",
            "sum_deg"]
    return res[cols], {label: eul[label] for label in _versions(p) if label in eul}


def score_models(recording, periods: pd.DataFrame, reference: pd.DataFrame, models=None, *,
                 params: PipelineParams | None = None, raw=None,
                 out_of_sample: bool = True, workers: int = 2, n_folds: int = 2
                 ) -> pd.DataFrame:
    """Thesis eq. 6 for each bias model, in sample and out of sample.

    Parameters
    ----------
    recording : Recording
        Calibrated recording (sensor frame = bench frame).
    periods : DataFrame
        Still periods (:func:`eits.stationary.still_periods`); the models are fitted on them.
    reference : DataFrame
        Reference still periods in the known starting position (``start``, ``stop``).
    params : PipelineParams, optional
        The run's parameters (drift, orientation).
    raw : Recording, optional
        The uncalibrated recording, scored as ``raw``.
    out_of_sample : bool
        Also score each reference period with a model that has not seen it (so NMNI
        does not zero it): the reference periods are split into ``n_folds`` interleaved
        folds (every second period by default); each fold is scored by the model fitted
        without the still periods that overlap any of its reference periods, oriented up
        to the fold's last period. Interleaved, a held-out period's neighbours stay in
        the fit: an interpolating model bridges the same gap as leaving out that period
        alone, at a fraction of the orientations (two per model instead of one per
        period).
    n_folds : int, default 2

    Returns
    -------
    DataFrame
        Rows: model, ``scoring`` ("in-sample" or "out-of-sample"), ``period`` (index or
        "all"), ``t_start_s``, ``roll_deg``, ``pitch_deg``, ``yaw_deg``, ``sum_deg``. Yaw is
        unwrapped relative to the run's own model fitted on all periods
        (:func:`eits.evaluation.rmse_eq6`), so a model drifting by whole turns scores them.
    """
    p = params or PipelineParams()
    scores, _ = _bench_pass(recording, periods, reference, models or drift.MODELS, p,
                            raw=raw, out_of_sample=out_of_sample, workers=workers,
                            n_folds=n_folds)
    return scores


def bench_params(p: PipelineParams) -> PipelineParams:
    """The settings a bench recording's scores and figures are computed with, and keyed by:
    the run's still periods, drift model and orientation settings, every other group at
    its default (the bench is scored in the sensor frame; the patient's epochs, posture and
    mount never reach it, so a change there keeps the bench's stored results)."""
    return PipelineParams(read=p.read, stationary=p.stationary, drift=p.drift,
                          drift_model=p.drift_model, orientation=p.orientation, beta=p.beta,
                          offline=p.offline)


def _bench_paths(bench_id: str, registry, params, sensors_dir, rate_hz: float):
    """A bench recording's entry and the cache files of its scores and figures, keyed by
    its content, calibration file, code, reference periods, the parameters that reach it
    and (the figures) their rate.

    Returns (registry, entry, params, sensors_dir, folder, scores path, figures path).
    """
    check_id(bench_id, "bench")
    reg = registry or load_registry()
    if bench_id not in reg.bench:
        raise KeyError(f"{reg.relative(reg.path)}: no bench recording '{bench_id}'; "
                       f"registered: {sorted(reg.bench)}")
    b = reg.bench[bench_id]
    p = bench_params(params or PipelineParams())
    sensors_dir = Path(sensors_dir) if sensors_dir else reg.sensors_dir
    cal_path = sensors_dir / f"{b.sensor}.toml"
    base = {"input": fsutil.file_sha256(b.recording),
            "calibration": cal_path.read_text() if cal_path.exists() else "none",
            "reference": b.reference_periods_min, "params": p.to_dict()}

    def key(what, **extra):
        return stage_key(f"bench {what}", **base, **extra)

    folder = fsutil.ensure_inside(reg.interim_dir / bench_id, reg.interim_dir, "cache")
    return (reg, b, p, sensors_dir, folder,
            folder / f"{key('scores')}.scores.parquet",
            folder / f"{key('figures', rate_hz=rate_hz)}.figures.npz")


def _bench_cached(bench_id: str, registry, params, sensors_dir, cache: bool,
                  rate_hz: float, which: int, compute: bool = True):
    """The scores (``which`` 0) or the figures (1) of a bench recording: from the cache, or
    computed (both, written atomically: two processes that compute them at once write the
    same files). ``compute=False`` (a report's page, which only reads) raises when they
    are not stored."""
    paths = _bench_paths(bench_id, registry, params, sensors_dir, rate_hz)
    path = paths[5 + which]
    load = (pd.read_parquet, _load_bench_figures)[which]
    if not cache:
        return _bench_compute(paths, False, rate_hz)[which]
    if _bench_intact(path):
        return load(path)
    if not compute:
        raise RuntimeError(f"bench recording {bench_id}: its scores are not stored (the "
                           "report computing them failed or was stopped); run the report "
                           "again")
    return _bench_compute(paths, True, rate_hz)[which]


def _bench_intact(path: Path) -> bool:
    """Whether a stored bench result is there and is what the toolkit wrote (its SHA-256
    in the folder's manifest); an edited one warns and is computed again, never shown."""
    if not path.exists():
        return False
    if fsutil.is_owned(path):
        return True
    warnings.warn(f"the stored bench result {path.name} was changed after it was written "
                  "(its SHA-256 differs from the manifest); it is computed again",
                  stacklevel=3)
    return False


def _bench_compute(paths: tuple, cache: bool, rate_hz: float) -> tuple[pd.DataFrame, dict]:
    """:func:`bench_scores` and :func:`bench_figures` of a bench recording from one
    reading and one set of orientations (each model's in-sample orientation gives both
    its eq. 6 row and, for the figure versions, its Euler angles); both cached.
    ``paths``: :func:`_bench_paths`."""
    reg, b, p, sensors_dir, folder, p_scores, p_fig = paths
    raw = read_recording(b.recording, params=p.read)
    rec = apply(raw, load_calibration(b.sensor, sensors_dir))
    ref = reference_table(rec, b.reference_periods_min)
    periods, _ = still_periods(rec, p.stationary)
    step = max(1, int(round(rec.fs_hz / rate_hz)))
    scores, eul = _bench_pass(rec, periods, ref, drift.MODELS, p, raw=raw, figure_step=step)
    scores["period"] = scores["period"].astype(str)
    del raw
    fits = drift._period_fits(rec, ref, p.drift.temp_smooth_s)
    arrays = {"t_s": rec.t_s[::step].astype(np.float64),
              "labels": np.array(list(eul)), "hours": np.float64(rec.duration_s / 3600),
              "fit_t_start_s": fits["t_start_s"].to_numpy(np.float64),
              **{f"fit_{c}": fits[c].to_numpy(np.float64) for c in
                 ("alpha_x", "alpha_y", "alpha_z", "beta_x", "beta_y", "beta_z")},
              **{f"e::{i}": e for i, e in enumerate(eul.values())}}
    if cache:
        folder.mkdir(parents=True, exist_ok=True)
        with fsutil.atomic_path(p_scores, owned="bench scores") as tmp:
            scores.to_parquet(tmp)
        with fsutil.atomic_path(p_fig, owned="bench figures") as tmp, open(tmp, "wb") as f:
            np.savez(f, **arrays)
        # earlier results of this bench recording: only what the manifest says we wrote
        fsutil.remove_owned(folder, reg.interim_dir, groups=["bench scores", "bench figures"],
                            keep=[p_scores.name, p_fig.name])
    return scores, _bench_figures(arrays)


def bench_status(bench_id: str, *, registry=None, params: PipelineParams | None = None,
                 sensors_dir=None) -> tuple[str, bool]:
    """The cache key of a bench recording's scores (content, calibration file, code,
    reference periods and the parameters that reach it: what a report that shows them
    depends on), and whether its scores and figures are both in the cache."""
    paths = _bench_paths(bench_id, registry, params, sensors_dir, 1.0)
    return paths[5].name.split(".")[0], all(fsutil.is_owned(f) for f in paths[5:7])


def bench_scores(bench_id: str, *, registry=None, params: PipelineParams | None = None,
                 sensors_dir=None, cache: bool = True, compute: bool = True
                 ) -> pd.DataFrame:
    """Thesis eq. 6 scores of every bias model on a registered bench recording
    (:func:`score_models`), with the run's parameters, cached by content and parameters
    (computed with :func:`bench_figures`: one pass gives both). ``compute=False`` (a
    report's page) only reads them."""
    return _bench_cached(bench_id, registry, params, sensors_dir, cache, 1.0, 0, compute)


# --------------------------------------------------------------------------- thesis figures


def _alpha_beta_table(fits: pd.DataFrame, which: str) -> pd.DataFrame:
    """Thesis table 1 (``which`` "alpha", deg/s) or 2 ("beta", deg/s per s): one row per
    reference period, numbered from 1, with its start in hours from the start."""
    cols = {f"{which}_{ax}": f"{which} {ax} ({'deg/s' if which == 'alpha' else 'deg/s/s'})"
            for ax in "xyz"}
    out = fits[list(cols)].rename(columns=cols)
    out.insert(0, "start (h from the start)", (fits["t_start_s"] / 3600).round(2).to_numpy())
    out.index = pd.RangeIndex(1, len(out) + 1, name="reference period")
    return out


def bench_figures(bench_id: str, *, registry=None, params: PipelineParams | None = None,
                  sensors_dir=None, cache: bool = True, rate_hz: float = 1.0,
                  compute: bool = True) -> dict:
    """What the thesis figures of a bench recording need beyond :func:`bench_scores`:
    roll, pitch and yaw over time of the raw, calibrated, linear-regression corrected and
    the run's drift model corrected recording (thesis figs. 5, 10-12), decimated to
    ``rate_hz``, and alpha and beta of the linear regression (thesis eqs. 2-4) fitted on
    each hourly reference period (thesis tables 1-2).

    Cached per bench recording (content, calibration, code, parameters, rate), atomically;
    ``compute=False`` only reads them.

    Returns
    -------
    dict
        ``t_s`` (device clock, s), ``euler`` (version -> (n, 3) float32 deg), ``alpha``,
        ``beta`` (DataFrames, one row per reference period from 1), ``hours`` (duration).
    """
    return _bench_cached(bench_id, registry, params, sensors_dir, cache, rate_hz, 1, compute)


def _load_bench_figures(path: Path) -> dict:
    with np.load(path) as z:
        return _bench_figures({k: z[k] for k in z.files})


def _bench_figures(a: dict) -> dict:
    labels = [str(x) for x in a["labels"]]
    fits = pd.DataFrame({"t_start_s": a["fit_t_start_s"],
                         **{c: a[f"fit_{c}"] for c in ("alpha_x", "alpha_y", "alpha_z",
                                                       "beta_x", "beta_y", "beta_z")}})
    return {"t_s": a["t_s"], "euler": {k: a[f"e::{i}"] for i, k in enumerate(labels)},
            "alpha": _alpha_beta_table(fits, "alpha"), "beta": _alpha_beta_table(fits, "beta"),
            "hours": float(a["hours"])}
