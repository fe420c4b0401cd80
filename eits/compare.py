"""Comparisons across models and recordings, above the pipeline: every bias model (and VQF,
Fusion) on a patient's recording, and thesis eq. 6 on the bench recordings.

Everything here runs the one chain (:func:`eits.chain.orient`) with the run's
:class:`~eits.params.PipelineParams`, so the comparison sees the same still periods,
drift parameters and orientation settings as the report's own result; only the bias model
(or the filter) differs. :mod:`eits.evaluation` keeps the metrics.

Results are cached beside the patient's processed result (:func:`comparison`) and per
bench recording (:func:`bench_scores`), keyed like :func:`eits.pipeline.cache_key`.

Size: the comparisons across models and recordings (patient models, bench eq. 6, the
thesis figures' data) share the chain calls and the cache helpers of one layer.
"""

from __future__ import annotations

import json
import os
import time
import warnings
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
import pandas as pd

from eits import chain, drift, fsutil
from eits.calibration import apply, load_calibration
from eits.config import check_id, load_registry
from eits.epochs import epoch_table, truth_epochs
from eits.evaluation import (
    errors_against_truth,
    reference_table,
    rms,
    rmse_eq6,
    sector_differences,
    truth_grid,
)
from eits.io import read_cwa
from eits.params import PipelineParams
from eits.pipeline import Processed
from eits.stationary import still_periods
from eits.store import stage_key


def _heading_window(processed: Processed) -> tuple[int, int] | None:
    """The bed calibration's samples the run's heading is referenced to (or None)."""
    hw = processed.alignment.get("heading_window")
    return (int(hw[0]), int(hw[1])) if hw else None


def _with_arrays(processed: Processed, registry=None) -> Processed:
    """``processed`` with its full-rate arrays: itself, or the same result computed again
    (``process(..., keep_arrays=True)``; an error if its inputs changed since)."""
    if processed.recording is not None and processed.gyr_uncorrected is not None:
        return processed
    from eits.pipeline import process

    full = process(processed.patient.id, registry=registry, params=processed.run_params,
                   keep_arrays=True)
    if full.key != processed.key:
        raise ValueError(f"patient {processed.patient.id}: the inputs changed since "
                         f"result {processed.key}; run the report again")
    return full


# --------------------------------------------------------------------------- patient models
def compare_models(processed: Processed, models=None, *, truth=None, vqf: str | None = "batch",
                   fusion: bool = False, bias_step: int = 2000, workers: int = 2
                   ) -> tuple[pd.DataFrame, dict, dict]:
    """Every bias model (and VQF / Fusion) on a processed patient's recording.

    ``processed`` must come from ``process(..., keep_arrays=True)`` (the full-rate
    head-frame recording and its rate before drift correction). Each model runs the chain
    with the run's parameters (``processed.params``) on the periods the run used; the
    run's own model is the run's own orientation (``processed.q_head``), not a second one.

    The drift models run with the run's orientation estimator; the other estimator of the
    toolkit (Madgwick, or the offline one) runs once on the run's drift-corrected rate
    (``processed.recording``, which the pipeline corrected in place).

    Returns
    -------
    table : DataFrame
        Per method: ``heading_rms_deg`` and ``tilt_rms_deg`` against the truth (simulated
        patients only, else NaN), ``yaw_span_deg`` (range of the unwrapped yaw: a drift
        indicator that needs no truth), ``seconds``, and the sector-histogram differences
        per window (:func:`eits.posture.windows`: the worn window, first 3 h and hours
        3-24 from the end of surgery) and form.
    series : dict
        Method -> DataFrame of errors over time (truth available) for the figures.
    biases : dict
        Model -> its bias series, every ``bias_step``-th sample (deg/s), for the figures.
    """
    return _compare(processed, models, truth=truth, vqf=vqf, fusion=fusion,
                    bias_step=bias_step, workers=workers)[:3]


def _compare(processed: Processed, models=None, *, truth=None, vqf: str | None = "batch",
             fusion: bool = False, bias_step: int = 2000, workers: int = 2,
             keep_epochs: tuple[str, ...] = ()):
    """:func:`compare_models`, plus the epoch tables of the models in ``keep_epochs``."""
    from eits.orientation.adapters import fusion_orientation, vqf_orientation

    rec = processed.recording
    if rec is None or processed.gyr_uncorrected is None:
        raise ValueError("compare_models needs process(..., keep_arrays=True)")
    p = processed.run_params
    models = list(models or drift.MODELS)
    base = rec.replace(gyr_dps=processed.gyr_uncorrected)
    n_ep = len(processed.epochs)
    window = _heading_window(processed)
    if truth is not None:
        from eits.posture import windows as posture_windows

        tru_ep = truth_epochs(truth, rec.t_s[0], n_ep, p.epoch_s)
        grid = truth_grid(rec.t_s, truth)  # once for every method
        ep = processed.posture()  # the report's own windows, from the end of surgery
        windows = {k: v for k, v in posture_windows(ep).items() if k in ep.windows[:3]}
    epochs: dict[str, pd.DataFrame] = {}
    fits = drift.period_fits(base, processed.periods, p.drift)  # once for every model

    def score(name, q, seconds, model=None):
        yaw = np.unwrap(2 * np.arctan2(q[::50, 3].astype(float), q[::50, 0].astype(float)))
        row = {"method": name, "yaw_span_deg": float(np.degrees(np.ptp(yaw))),
               "seconds": seconds, "heading_rms_deg": np.nan, "tilt_rms_deg": np.nan}
        err = None
        ept = None
        if truth is not None or model in keep_epochs:
            ept = processed.epochs if model == p.drift_model else epoch_table(rec, q,
                                                                               p.epoch_s)
        if model in keep_epochs:
            epochs[model] = ept
        if truth is not None:
            err = errors_against_truth(q, rec.t_s, truth, grid=grid)
            row.update(heading_rms_deg=rms(err.heading_err_deg),
                       tilt_rms_deg=rms(err.tilt_err_deg))
            diffs = sector_differences(ept, tru_ep, windows)
            for (w, form), v in diffs.items():
                row[f"sector_diff_{form}_{w}_pct"] = v
        return name, row, err

    def model_job(name):
        t0 = time.perf_counter()
        if name == p.drift_model and processed.q_head is not None:
            # the run's own orientation; only the bias series is evaluated again
            m = drift.fit(name, base, processed.periods, p.drift, fits=fits)
            q = processed.q_head
            t0 -= processed.timings_s.get("chain", 0.0)  # its time is the pipeline's chain
        else:
            o = chain.orient(base, processed.periods, p, model=name, heading_window=window,
                             fits=fits)
            m, q = o.model, o.q
            del o
        # the figure's bias series only ("none" has none to show: the figure leaves it out)
        dec = None if name == "none" else drift.bias_series(base, m, step=bias_step)
        label = "calibrated only" if name == "none" else name
        return (*score(label, q, time.perf_counter() - t0, name), name, dec)

    def filter_job(label, fn):
        t0 = time.perf_counter()
        q = chain.reference_heading(fn(), window)
        return (*score(label, q, time.perf_counter() - t0), None, None)

    jobs = [(model_job, (name,)) for name in models]
    # the other estimator of the toolkit, with the run's drift model (Madgwick is the
    # thesis's filter; the offline estimator the default)
    other = "madgwick" if p.orientation != "madgwick" else "offline"
    other_label = (f"Madgwick (beta {p.beta:g}), {p.drift_model}" if other == "madgwick"
                   else f"offline estimator, {p.drift_model}")
    # on the run's own corrected rate (the pipeline corrected processed.recording in place)
    jobs.append((filter_job, (other_label, lambda: chain.orientation(
        rec.acc_g, rec.gyr_dps, rec.t_s, rec.segments, p.replace(orientation=other)))))
    if vqf:
        jobs.append((filter_job, (f"VQF ({vqf})", lambda: vqf_orientation(
            base.acc_g, base.gyr_dps, base.t_s, offline=vqf == "offline"))))
    if fusion:
        jobs.append((filter_job, ("Fusion", lambda: fusion_orientation(
            base.acc_g, base.gyr_dps, base.t_s))))
    # two at a time: the compiled kernels and numpy release the GIL (rows keep their order;
    # the "seconds" of each are then wall-clock under that sharing)
    with warnings.catch_warnings(), ThreadPoolExecutor(max_workers=workers) as pool:
        warnings.simplefilter("ignore", drift.DriftWarning)
        results = [f.result() for f in [pool.submit(fn, *args) for fn, args in jobs]]
    rows, series, biases = [], {}, {}
    for label, row, err, name, dec in results:
        rows.append(row)
        if err is not None:
            series[label] = err
        if name not in (None, "none"):
            biases[name] = dec
    return pd.DataFrame(rows), series, biases, epochs


def _comparison_base(processed: Processed, truth, vqf, bias_step) -> Path | None:
    if processed.interim_dir is None:
        return None
    tag = stage_key("comparison", result=processed.key, vqf=vqf, step=bias_step,
                    truth=truth is not None)[:8]
    return processed.interim_dir / f"{processed.key}.cmp-{tag}"


def is_cached(processed: Processed, *, truth=None, vqf: str | None = None,
              bias_step: int = 2000) -> bool:
    """Whether :func:`comparison` of this result is in the cache."""
    base = _comparison_base(processed, truth, vqf, bias_step)
    return base is not None and _comparison_intact(base)


def _comparison_intact(base: Path) -> bool:
    """Whether a cached comparison is complete and unchanged since it was written: each of
    its files is in the folder's manifest with its content's SHA-256 (an edited cache is
    computed again, never shown)."""
    meta = Path(f"{base}.json")
    if not meta.exists():
        return False
    names = [meta, Path(f"{base}.npz"), *(Path(f"{base}.{i}.parquet") for i in range(3))]
    if all(fsutil.is_owned(f) for f in names):
        return True
    warnings.warn(f"the cached model comparison {meta.name} was changed after it was "
                  "written (its SHA-256 differs from the manifest); it is computed again",
                  stacklevel=3)
    return False


def comparison(processed: Processed, *, truth=None, registry=None, vqf: str | None = None,
               bias_step: int = 2000, compute: bool = True) -> dict:
    """The model comparison of a processed result, cached beside it (key + settings).

    Returns a dict: ``table``, ``series`` (method -> error DataFrame: ``t_s`` and the float32
    ``heading_err_deg``, ``tilt_err_deg``), ``biases`` (model -> decimated bias),
    ``bias_t_s`` (their times), ``alpha``, ``beta`` (thesis tables 1-2
    of the linear regression on the run's periods). Computing it needs
    ``processed.recording`` (``keep_arrays=True``); a cached one does not.
    ``truth``: a :class:`eits.simulate.Truth` or the path of its file (loaded only if the
    comparison is computed here). ``compute=False`` (a report's page: the report computed
    it before the page started) only reads; a comparison missing then is an error.
    """
    base = _comparison_base(processed, truth, vqf, bias_step)
    if base is not None and _comparison_intact(base):
        return _load_comparison(base)
    if not compute:
        raise RuntimeError(f"patient {processed.patient.id}: the comparison of result "
                           f"{processed.key} was not computed (the report computing it "
                           "failed or was stopped); run the report again")
    if isinstance(truth, str | os.PathLike):
        from eits.simulate import Truth  # (and scipy.signal) only to compute it

        truth = Truth.load(truth)
    processed = _with_arrays(processed, registry)
    p = processed.run_params
    versions = _versions(p)
    table, series, biases, epochs = _compare(
        processed, truth=truth, vqf=vqf, bias_step=bias_step,
        keep_epochs=tuple(m for m in versions.values() if m is not None))
    _first_hours_cached(processed, {label: epochs[m] for label, m in versions.items()
                                    if m is not None})
    rec = processed.recording.replace(gyr_dps=processed.gyr_uncorrected)
    lr = drift.fit("linear_regression", rec, processed.periods, processed.run_params.drift)
    alpha, beta = lr.alpha_beta()
    series = {k: v.astype(dict.fromkeys(_SERIES_COLUMNS, np.float32))
              for k, v in series.items()}  # as the cache keeps them
    out = {"table": table, "series": series, "biases": biases,
           "bias_t_s": rec.t_s[::bias_step].copy(), "alpha": alpha, "beta": beta}
    if base is not None:
        _save_comparison(base, out)
    return out


#: The error columns of a comparison's series (float32 in the cache: deg to 1e-7 relative).
_SERIES_COLUMNS = ("heading_err_deg", "tilt_err_deg")


def _save_comparison(base: Path, out: dict) -> None:
    group = "cache:" + base.name.split(".")[0]  # deleted with the result's key
    """The tables as Parquet; the bias and error series in one uncompressed ``.npz`` (the
    error series share the truth grid's times: stored once). The ``.json`` is written
    last: its presence means the files are complete."""
    frames = {"table": out["table"], "alpha": out["alpha"], "beta": out["beta"]}
    names = {}
    for i, (name, df) in enumerate(frames.items()):
        with fsutil.atomic_path(Path(f"{base}.{i}.parquet"), owned=group) as tmp:
            df.to_parquet(tmp)
        names[name] = i
    series = list(out["series"].items())
    arrays = {"bias_t_s": out["bias_t_s"], **{f"b::{k}": v for k, v in out["biases"].items()}}
    if series:
        arrays["series_t_s"] = series[0][1]["t_s"].to_numpy(np.float64)
        for i, (_, df) in enumerate(series):
            if not np.array_equal(df["t_s"].to_numpy(), arrays["series_t_s"]):
                raise ValueError("the error series of a comparison must share their times")
            for c in _SERIES_COLUMNS:
                arrays[f"s{i}::{c}"] = df[c].to_numpy(np.float32)
    with fsutil.atomic_path(Path(f"{base}.npz"), owned=group) as tmp, open(tmp, "wb") as f:
        np.savez(f, **arrays)
    fsutil.write_text(Path(f"{base}.json"), json.dumps(
        {"frames": names, "series": [name for name, _ in series]}), owned=group)


def _load_comparison(base: Path) -> dict:
    meta = json.loads(Path(f"{base}.json").read_text())
    frames = {n: pd.read_parquet(f"{base}.{i}.parquet") for n, i in meta["frames"].items()}
    with np.load(f"{base}.npz") as z:
        biases = {k[3:]: z[k] for k in z.files if k.startswith("b::")}
        t = z["bias_t_s"]
        series = {name: pd.DataFrame({"t_s": z["series_t_s"],
                                      **{c: z[f"s{i}::{c}"] for c in _SERIES_COLUMNS}})
                  for i, name in enumerate(meta.get("series", []))}
    return {"table": frames["table"], "alpha": frames["alpha"], "beta": frames["beta"],
            "series": series, "biases": biases, "bias_t_s": t}


# --------------------------------------------------------------------------- bench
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
    raw = read_cwa(b.recording, params=p.read)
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
#: Versions of a recording the thesis figures compare (label -> drift model; "raw" is the
#: uncalibrated recording, "calibrated" the calibrated one without drift correction, and
#: "default" stands for the run's ``drift_model``).
FIGURE_VERSIONS = {"raw": None, "calibrated": "none", "linear regression": "linear_regression",
                   "default": "default"}


def _versions(p: PipelineParams) -> dict:
    """:data:`FIGURE_VERSIONS` with "default" replaced by the run's drift model's name."""
    out = {}
    for label, model in FIGURE_VERSIONS.items():
        if model == "default":
            if p.drift_model in ("none", "linear_regression"):
                continue
            out[f"{p.drift_model} (this report's model)"] = p.drift_model
        else:
            out[label] = model
    return out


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


def first_hours_sectors(processed: Processed, *, hours: float | None = None) -> pd.DataFrame:
    """The first ``hours`` (default: the run's ``posture.first_hours``, the in-hospital
    window of the posture pages) after the end of surgery of a patient in each version of the
    recording (:data:`FIGURE_VERSIONS`: raw, calibrated, linear regression, the run's model),
    for the thesis figs. 14-16: per epoch and version, the tilt from supine and the
    thesis-form and gravity-form directions (columns ``"<version>|tilt_deg"``,
    ``"<version>|thesis_direction_deg"``, ``"<version>|direction_deg"``).

    The model versions are the orientations of the whole recording, with the models fitted
    on the run's still periods (the run's model is the run's own orientation: its first
    hours are those of the report's posture pages). The raw version is the uncalibrated
    recording in head coordinates (each mount as the run's), oriented up to the end of the
    window. Every version's heading is referenced to the bed calibration
    (:func:`eits.chain.reference_heading`), as the report's own posture is. Cached beside
    the processed result; :func:`comparison` computes it on the way (from the orientations
    it has), so the report computes no orientation twice.
    """
    if hours is None:
        hours = processed.run_params.posture.first_hours
    path = _first_hours_path(processed, hours)
    if path is not None and fsutil.is_owned(path, group=f"cache:{processed.key}"):
        return pd.read_parquet(path)  # as written (an edited file is computed again)
    processed = _with_arrays(processed)
    p = processed.run_params
    base = processed.recording.replace(gyr_dps=processed.gyr_uncorrected)
    window = _heading_window(processed)
    epochs = {}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", drift.DriftWarning)
        for label, model in _versions(p).items():
            if model == p.drift_model and processed.q_head is not None:
                epochs[label] = processed.epochs
            elif model is not None:
                q = chain.orient(base, processed.periods, p, model=model,
                                 heading_window=window).q
                epochs[label] = epoch_table(processed.recording, q, p.epoch_s)
    return _first_hours_cached(processed, epochs, hours)


def _first_hours_path(processed: Processed, hours: float) -> Path | None:
    return (processed.interim_dir / f"{processed.key}.first{hours:g}h.parquet"
            if processed.interim_dir is not None else None)


def _window_samples(processed: Processed, hours: float) -> tuple[int, int]:
    """Sample range of the first ``hours`` after the end of surgery."""
    t = processed.recording.t_s
    t0 = (pd.Timestamp(processed.patient.surgery_end) - pd.Timestamp(0)).total_seconds()
    s0, s1 = np.searchsorted(t, [t0, t0 + hours * 3600])
    return int(s0), max(int(s1), 1)


def _raw_head(processed: Processed, stop: int):
    """The first ``stop`` samples uncalibrated, in head coordinates: the run's calibration
    undone (``acc_raw = gain acc + offset``, ``gyr_raw = G gyr + bias``) in each mount's
    sensor frame, then turned with that mount (as the pipeline turns the calibrated
    recording). The free-living accelerometer fit's temperature terms, which the stored
    calibration does not carry, stay applied (below 1 mg over the demo's temperatures)."""
    from scipy.spatial.transform import Rotation

    rec = processed.recording.select(0, stop)
    cal = processed.calibration
    acc = rec.acc_g.copy()
    gyr = processed.gyr_uncorrected[:stop].copy()
    t = rec.t_s - processed.recording.t_s[0]
    mounts = processed.alignment.get("mounts") or [
        {"start_s": 0.0, "q_mount": processed.alignment["q_mount"]}]
    cuts = [0] + [int(np.searchsorted(t, m["start_s"])) for m in mounts[1:]] + [stop]
    g = (np.diag(np.asarray(cal.gyr_gain, np.float64)) if cal.gyr_matrix is None
         else np.asarray(cal.gyr_matrix, np.float64))
    for m, a, b in zip(mounts, cuts[:-1], cuts[1:], strict=True):
        if b <= a:
            continue
        r = Rotation.from_quat(m["q_mount"], scalar_first=True).as_matrix()
        # head = sensor R^T -> sensor = head R; raw (sensor) -> head: raw R^T
        a_m = (np.diag(cal.acc_gain) @ r.T).astype(np.float32)
        g_m = (g.T @ r.T).astype(np.float32)  # row form of R G (R^T h)
        acc[a:b] = acc[a:b] @ (r @ a_m) + (np.asarray(cal.acc_offset_g) @ r.T).astype(
            np.float32)
        gyr[a:b] = gyr[a:b] @ (r @ g_m) + (np.asarray(cal.gyr_bias_dps) @ r.T).astype(
            np.float32)
    return rec.replace(acc_g=acc, gyr_dps=gyr, history=rec.history + ("calibration undone",))


def _first_hours_cached(processed: Processed, epochs: dict, hours: float | None = None
                        ) -> pd.DataFrame:
    """The :func:`first_hours_sectors` table from the model versions' epoch tables (label
    -> :func:`eits.epochs.epoch_table` of the whole recording) and the raw version."""
    from eits.posture import direction_deg, thesis_direction_deg, tilt_deg

    if hours is None:
        hours = processed.run_params.posture.first_hours

    path = _first_hours_path(processed, hours)
    if path is not None and fsutil.is_owned(path, group=f"cache:{processed.key}"):
        return pd.read_parquet(path)  # as written (an edited file is computed again)
    p = processed.run_params
    s0, s1 = _window_samples(processed, hours)
    t_start = processed.recording.t_s[min(s0, processed.recording.n_samples - 1)]
    t_stop = t_start + hours * 3600
    cols = {}
    for label in _versions(p):
        if label in epochs:
            ept = epochs[label]
        else:  # raw: uncalibrated, oriented up to the end of the window (or of the bed
            # calibration, whose heading it is referenced to, as the model versions' and
            # the report's own orientations are)
            hw = _heading_window(processed)
            raw = _raw_head(processed, max(s1, hw[1] if hw else 0))
            q = chain.reference_heading(
                chain.orientation(raw.acc_g, raw.gyr_dps, raw.t_s, raw.segments, p), hw)
            ept = epoch_table(raw, q, p.epoch_s)
            del raw, q
        t = ept["t_s"].to_numpy()
        keep = (t >= t_start) & (t < t_stop)
        up = ept.loc[keep, ["up_x", "up_y", "up_z"]].to_numpy(np.float64)
        zr = ept.loc[keep, ["zref_x", "zref_y", "zref_z"]].to_numpy(np.float64)
        cols[f"{label}|tilt_deg"] = tilt_deg(up)
        cols[f"{label}|thesis_direction_deg"] = thesis_direction_deg(zr)
        cols[f"{label}|direction_deg"] = direction_deg(up)
    n = min(len(v) for v in cols.values())
    out = pd.DataFrame({k: v[:n] for k, v in cols.items()})
    if path is not None:
        with fsutil.atomic_path(path, owned=f"cache:{processed.key}") as tmp:
            out.to_parquet(tmp)
    return out


def versions_in(table: pd.DataFrame) -> list[str]:
    """The version labels of a :func:`first_hours_sectors` table, in order."""
    return list(dict.fromkeys(c.split("|", 1)[0] for c in table.columns))
