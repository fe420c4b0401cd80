"""The thesis's first-hours sector figures: each figure version's tilt and direction
over the first hours after surgery (:func:`first_hours_sectors`), cached beside the
processed result."""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np
import pandas as pd

from eits import chain, drift, fsutil
from eits._numeric import matmul3_add_inplace
from eits.compare.versions import (
    _base,
    _chunk_samples,
    _heading_window,
    _Scratch,
    _versions,
    _with_arrays,
)
from eits.epochs import epoch_table
from eits.pipeline import Processed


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
    src = _base(processed)
    chunk = _chunk_samples(processed, src)
    window = _heading_window(processed)
    epochs = {}
    with warnings.catch_warnings(), _Scratch(processed, src) as scratch:
        warnings.simplefilter("ignore", drift.DriftWarning)
        for label, model in _versions(p).items():
            if model == p.drift_model and processed.q_head is not None:
                epochs[label] = processed.epochs
            elif model is not None:  # (the whole recording in memory, or to a file)
                q = chain.orient(src if scratch.on_disk else src.meta, processed.periods, p,
                                 model=model, heading_window=window,
                                 out=scratch.new(model, np.float32) if scratch.on_disk
                                 else None).q
                epochs[label] = epoch_table(src if scratch.on_disk else src.meta, q, p.epoch_s,
                                            chunk_samples=chunk)
                scratch.done(q)
    return _first_hours_cached(processed, epochs, hours)


def _first_hours_path(processed: Processed, hours: float) -> Path | None:
    return (processed.interim_dir / f"{processed.key}.first{hours:g}h.parquet"
            if processed.interim_dir is not None else None)


def _window_samples(processed: Processed, hours: float) -> tuple[int, int]:
    """Sample range of the first ``hours`` after the end of surgery."""
    t = _base(processed).meta.t_s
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

    src = _base(processed)
    rec = src.select(0, stop)  # (the first hours: a bounded stretch)
    cal = processed.calibration
    acc = rec.acc_g.copy()
    gyr = rec.gyr_dps.copy()
    t = rec.t_s - src.meta.t_s[0]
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
        # x @ (R M) + o R^T in float64, rounded to float32, in place (one compiled pass:
        # numpy's float64 matmul of the float32 rows made a float64 copy and started BLAS
        # threads, 2 s of the comparison's CPU under load)
        for x, mat, off in ((acc, a_m, cal.acc_offset_g), (gyr, g_m, cal.gyr_bias_dps)):
            matmul3_add_inplace(x[a:b], np.ascontiguousarray(r @ mat), np.asarray(
                (np.asarray(off) @ r.T).astype(np.float32), np.float64))
    return rec.replace(acc_g=acc, gyr_dps=gyr, history=rec.history + ("calibration undone",))


def first_hours_times(processed: Processed, hours: float | None = None
                      ) -> tuple[float, float]:
    """Start and end (s, device clock) of the first ``hours`` (default: the run's
    ``posture.first_hours``) after the end of surgery: from the first sample at or after
    it, as :func:`first_hours_sectors` counts them."""
    if hours is None:
        hours = processed.run_params.posture.first_hours
    s0, _ = _window_samples(processed, hours)
    meta = _base(processed).meta
    t_start = meta.t_s[min(s0, meta.n_samples - 1)]
    return t_start, t_start + hours * 3600


def first_hours_epochs(ept: pd.DataFrame, window: tuple[float, float]) -> pd.DataFrame:
    """The rows of an epoch table in ``window`` (:func:`first_hours_times`) and the
    columns :func:`first_hours_sectors` draws (``t_s``, ``up_*``, ``zref_*``): what the
    comparison keeps of each version's table of the whole wear (days of epochs)."""
    t = ept["t_s"].to_numpy()
    keep = (t >= window[0]) & (t < window[1])
    return ept.loc[keep, ["t_s", "up_x", "up_y", "up_z", "zref_x", "zref_y", "zref_z"]]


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
    window = first_hours_times(processed, hours)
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
        ept = first_hours_epochs(ept, window)
        up = ept[["up_x", "up_y", "up_z"]].to_numpy(np.float64)
        zr = ept[["zref_x", "zref_y", "zref_z"]].to_numpy(np.float64)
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
