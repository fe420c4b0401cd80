"""Every bias model (and VQF, Fusion) on a patient's recording, through the one chain
(:func:`eits.chain.orient`) with the run's settings: only the bias model differs. Cached
beside the processed result (:func:`comparison`)."""

from __future__ import annotations

import json
import os
import time
import warnings
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
import pandas as pd

from eits import chain, drift, fsutil, ondisk
from eits.chunks import chunk_ranges
from eits.compare.first_hours import (
    _first_hours_cached,
    first_hours_epochs,
    first_hours_times,
)
from eits.compare.versions import (
    _base,
    _chunk_samples,
    _heading_window,
    _Scratch,
    _versions,
    _with_arrays,
)
from eits.epochs import epoch_table, truth_epochs
from eits.evaluation import scores_against_truth, sector_differences, truth_samples
from eits.ondisk import NpyFile
from eits.pipeline import Processed
from eits.store import code_hash, stage_key


def compare_models(processed: Processed, models=None, *, truth=None, vqf: str | None = "batch",
                   fusion: bool = False, bias_step: int = 2000, workers: int = 2
                   ) -> tuple[pd.DataFrame, dict, dict]:
    """Every bias model (and VQF / Fusion) on a processed patient's recording.

    ``processed`` must hold the full-rate head-frame recording and its rate before drift
    correction: from ``process(..., keep_arrays=True)`` (whole, in memory), or the
    chunked pipeline's (``recording`` an ``eits.chunks.OnDisk`` never drift-corrected,
    ``q_head`` an ``eits.ondisk.NpyFile``), which is compared in bounded memory: each
    orientation into a scratch file (deleted once scored), read a chunk at a time. Each
    model runs the chain with the run's parameters (``processed.params``) on the periods
    the run used; the run's own model is the run's own orientation (``processed.q_head``),
    not a second one.

    The drift models run with the run's orientation estimator; the other estimator of the
    toolkit (Madgwick, or the offline one) runs once on the run's drift-corrected rate.
    In chunks every filter runs chunk by chunk with its state carried: Madgwick
    (:func:`eits.orientation.adapters.madgwick_chunked`, the run's correction applied on
    the fly), VQF's causal filter (its ``offline`` batch needs the whole arrays: the
    table's label says which ran) and Fusion.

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


def _rows(q, every: int = 1, at: np.ndarray | None = None, chunk: int | None = None):
    """Rows of an orientation (array or :class:`eits.ondisk.NpyFile`): every ``every``-th,
    or those at the indices ``at``; a file read a chunk (aligned to ``every``) at a time."""
    if not isinstance(q, NpyFile):
        return q[::every] if at is None else q[at]
    if at is not None:  # the rows of each chunk, in the order of at
        order = np.argsort(at, kind="stable")
        rows = np.empty((len(at), 4), q.dtype)
        sorted_at = at[order]
        for k0, k1 in chunk_ranges(len(q), chunk or len(q)):
            i0, i1 = np.searchsorted(sorted_at, [k0, k1])
            if i1 > i0:
                with q.window(k0, k1, writable=False) as w:
                    rows[order[i0:i1]] = w[sorted_at[i0:i1] - k0]
        return rows
    parts = []
    for k0, k1 in chunk_ranges(len(q), chunk or len(q), align=every):
        with q.window(k0, k1, writable=False) as w:
            parts.append(np.array(w[::every]))
    return np.concatenate(parts) if parts else np.zeros((0, 4), q.dtype)


def _compare(processed: Processed, models=None, *, truth=None, vqf: str | None = "batch",
             fusion: bool = False, bias_step: int = 2000, workers: int = 2,
             keep_epochs: tuple[str, ...] = (), series_rows: int | None = None):
    """:func:`compare_models`, plus the first hours of the epoch tables of the models in
    ``keep_epochs`` (:func:`~eits.compare.first_hours.first_hours_epochs`) and
    the still periods' fits every model started from (:func:`eits.drift.period_fits`).
    ``series_rows``: keep every k-th row of each error series, at most this many, float32
    (as the cache stores them; the scores are of every row)."""
    src = _base(processed)
    with _Scratch(processed, src) as scratch:
        return _compare_in(processed, src, scratch, models, truth=truth, vqf=vqf,
                           fusion=fusion, bias_step=bias_step, workers=workers,
                           keep_epochs=keep_epochs, series_rows=series_rows)


def _compare_in(processed: Processed, src, scratch: _Scratch, models, *, truth, vqf,
                fusion, bias_step, workers, keep_epochs, series_rows=None):
    from eits.orientation.adapters import (
        _fs,
        fusion_chunked,
        madgwick_chunked,
        vqf_chunked,
        vqf_orientation,
    )
    from eits.orientation.offline import offline_chunked

    p = processed.run_params
    meta = src.meta  # the whole recording (arrays: whole, or maps of the files)
    chunk = _chunk_samples(processed, src)
    models = list(models or drift.MODELS)
    n_ep = len(processed.epochs)
    window = _heading_window(processed)
    if truth is not None:
        from eits.posture import windows as posture_windows

        tru_ep = truth_epochs(truth, meta.t_s[0], n_ep, p.epoch_s)
        k_truth = truth_samples(src, truth)  # once for every method
        every = max(1, -(-len(k_truth) // int(series_rows))) if series_rows else 1
        if series_rows:  # (kept: the series' times, one array for every method)
            series_t_s = np.array(truth.t_s[::every], np.float64)
        ep = processed.posture()  # the report's own windows, from the end of surgery
        windows = {k: v for k, v in posture_windows(ep).items() if k in ep.windows[:3]}
    epochs: dict[str, pd.DataFrame] = {}
    first_window = first_hours_times(processed) if keep_epochs else None
    fits = drift.period_fits(src, processed.periods, p.drift)  # once for every model

    def score(name, q, seconds, model=None):
        yaw_q = _rows(q, 50, chunk=chunk)
        yaw = np.unwrap(2 * np.arctan2(yaw_q[:, 3].astype(float), yaw_q[:, 0].astype(float)))
        row = {"method": name, "yaw_span_deg": float(np.degrees(np.ptp(yaw))),
               "seconds": seconds, "heading_rms_deg": np.nan, "tilt_rms_deg": np.nan}
        err = None
        ept = None
        if truth is not None or model in keep_epochs:
            # (the rate's speed column: of the rate before correction; nothing here reads it)
            ept = processed.epochs if model == p.drift_model else epoch_table(
                src if scratch.on_disk else meta, q, p.epoch_s, chunk_samples=chunk)
        if model in keep_epochs:  # (what the first hours' figures draw of it)
            epochs[model] = first_hours_epochs(ept, first_window)
        if truth is not None:  # on the truth grid, a slice of the truth at a time
            scores, err = scores_against_truth(
                lambda at: _rows(q, at=at, chunk=chunk), k_truth, truth, keep_every=every)
            row.update(scores)
            diffs = sector_differences(ept, tru_ep, windows)
            for (w, form), v in diffs.items():
                row[f"sector_diff_{form}_{w}_pct"] = v
            if series_rows:  # only what is kept: 8 methods x days of 10 Hz add up
                # (the times: one array for every method, as the cache stores them)
                err = pd.DataFrame({"t_s": series_t_s, **{
                    c: err[c].to_numpy().astype(np.float32) for c in _SERIES_COLUMNS}},
                    copy=False)
        return name, row, err

    def model_job(name):
        t0 = time.perf_counter()
        own = name == p.drift_model and processed.q_head is not None
        if own:
            # the run's own orientation; only the bias series is evaluated again
            m = drift.fit(name, src, processed.periods, p.drift, fits=fits)
            q = processed.q_head
            t0 -= processed.timings_s.get("chain", 0.0)  # its time is the pipeline's chain
        elif scratch.on_disk:
            o = chain.orient(src, processed.periods, p, model=name, heading_window=window,
                             fits=fits, out=scratch.new(name, np.float32))
            m, q = o.model, o.q
        else:
            o = chain.orient(meta, processed.periods, p, model=name, heading_window=window,
                             fits=fits)
            m, q = o.model, o.q
            del o
        # the figure's bias series only ("none" has none to show: the figure leaves it out)
        dec = None if name == "none" else drift.bias_series(src, m, step=bias_step)
        label = "calibrated only" if name == "none" else name
        out = (*score(label, q, time.perf_counter() - t0, name), name, dec)
        if not own:
            scratch.done(q)
        return out

    def filter_job(label, fn):
        t0 = time.perf_counter()
        q = chain.reference_heading(fn(), window, chunk)
        out = (*score(label, q, time.perf_counter() - t0), None, None)
        scratch.done(q)
        return out

    def causal(run):  # a causal filter chunk by chunk on the rate before correction
        def fn():
            q = scratch.new(run.__name__, np.float64)
            run(src.read, src.n_samples, q, _fs(meta.t_s), chunk)
            return q
        return fn

    jobs = [(model_job, (name,)) for name in models]
    # the other estimator of the toolkit, with the run's drift model (Madgwick is the
    # thesis's filter; the offline estimator the default)
    other = "madgwick" if p.orientation != "madgwick" else "offline"
    other_label = (f"Madgwick (beta {p.beta:g}), {p.drift_model}" if other == "madgwick"
                   else f"offline estimator, {p.drift_model}")
    run_model = drift.fit(p.drift_model, src, processed.periods, p.drift, fits=fits)
    if not scratch.on_disk:  # the whole rate corrected by the run's model (one copy)
        jobs.append((filter_job, (other_label, lambda: chain.orientation(
            meta.acc_g, drift.corrected_rate(meta, run_model), meta.t_s, meta.segments,
            p.replace(orientation=other)))))
    else:  # the run's model's correction on the fly, the state carried over the chunks

        def other_chunked():
            q = scratch.new(other, np.float32)
            read = drift.corrected_read(src, run_model)
            if other == "madgwick":
                madgwick_chunked(read, src.n_samples, q, meta.segments, p.beta, chunk)
            else:
                offline_chunked(read, src.n_samples, q, meta.segments, p.offline,
                                chunk_samples=chunk)
            return q

        jobs.append((filter_job, (other_label, other_chunked)))
    if vqf and not scratch.on_disk:  # whole arrays: one call (no copy of the output)
        jobs.append((filter_job, (f"VQF ({vqf})", lambda: vqf_orientation(
            meta.acc_g, meta.gyr_dps, meta.t_s, offline=vqf == "offline"))))
    elif vqf:
        # the causal batch; asked for the offline one in chunks: the causal one, said so
        label = "VQF (batch)" if vqf != "offline" else \
            "VQF (batch: the offline batch needs the whole recording)"
        jobs.append((filter_job, (label, causal(vqf_chunked))))
    if fusion:
        jobs.append((filter_job, ("Fusion", causal(fusion_chunked))))
    # two at a time: the compiled kernels and numpy release the GIL (rows keep their order;
    # the "seconds" of each are then wall-clock under that sharing); one at a time in this
    # thread (a thread of its own would take its own heap of what it frees)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", drift.DriftWarning)
        if workers > 1:
            with ThreadPoolExecutor(max_workers=workers) as pool:
                results = [f.result() for f in [pool.submit(fn, *a) for fn, a in jobs]]
        else:
            results = [fn(*a) for fn, a in jobs]
    rows, series, biases = [], {}, {}
    for label, row, err, name, dec in results:
        rows.append(row)
        if err is not None:
            series[label] = err
        if name not in (None, "none"):
            biases[name] = dec
    return pd.DataFrame(rows), series, biases, epochs, fits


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


def _changed_code(processed: Processed) -> None:
    """A page that finds no stored comparison of its result, because the package's code
    changed after the result was computed (a source file edited while a report ran: the
    comparison's key holds the code, so the page's key is not the report's), is told that,
    in one line, not that the comparison failed."""
    now = code_hash()
    if processed.code is not None and processed.code != now:
        raise RuntimeError(f"patient {processed.patient.id}: result {processed.key} was "
                           f"computed by other code of the package ({processed.code}, now "
                           f"{now}: a source file changed since); run the report again")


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
        _changed_code(processed)
        raise RuntimeError(f"patient {processed.patient.id}: the comparison of result "
                           f"{processed.key} was not computed (the report computing it "
                           "failed or was stopped); run the report again")
    # two models at once, but one at a time past two days of wear (ondisk.LONG_WEAR_H)
    long_wear = ondisk.long_wear(processed.qc.get("duration_s", 0.0))
    if isinstance(truth, str | os.PathLike):
        from eits.simulate import Truth  # (and scipy.signal) only to compute it

        # past two days the truth's orientation stays in its file, read a slice at a
        # time (125 MB at 9 days on its 10 Hz grid); two models at once read it whole
        truth = Truth.load(truth, rows_on_disk=long_wear)
    processed = _with_arrays(processed, registry)
    p = processed.run_params
    versions = _versions(p)
    table, series, biases, epochs, fits = _compare(
        processed, truth=truth, vqf=vqf, bias_step=bias_step,
        keep_epochs=tuple(m for m in versions.values() if m is not None),
        series_rows=p.array_max_rows,  # what page 03 loads does not grow with the wear
        workers=1 if long_wear else 2)
    _first_hours_cached(processed, {label: epochs[m] for label, m in versions.items()
                                    if m is not None})
    src = _base(processed)
    lr = drift.fit("linear_regression", src, processed.periods, processed.run_params.drift,
                   fits=fits)  # (the periods' lines of _compare, not fitted again)
    alpha, beta = lr.alpha_beta()
    out = {"table": table, "series": series, "biases": biases,
           "bias_t_s": np.concatenate([np.array(c.t_s[::bias_step]) for _, c in
                                       src.chunks(align=bias_step)]),
           "alpha": alpha, "beta": beta}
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
