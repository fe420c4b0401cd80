"""One call from a patient id to everything the reports show, cached.

``process(patient_id)``: read the .cwa file -> apply the sensor calibration -> sensor-to-head
alignment from the bed calibration -> still periods -> drift-corrected gyroscope ->
head orientation (Madgwick) -> 1 s epochs of head posture. Results are cached under
``data/interim/<id>/`` and recomputed when the input file, the calibration file, the
parameters or the eits version change.

The heavy arrays are float32 and intermediate copies are released as soon as the next
step has them (a 24 h recording peaks well under 1.5 GB).
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
import time
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from eits import __version__
from eits import drift as drift_mod
from eits._numeric import epoch_posture
from eits.calibration import SensorCalibration, apply, file_sha256, load_calibration
from eits.config import PatientEntry, load_registry
from eits.frames import FrameParams, bed_alignment, to_head_frame
from eits.io import Recording, read_cwa
from eits.orientation.madgwick import madgwick_recording
from eits.stationary import StationaryParams, detect


@dataclass(frozen=True)
class PipelineParams:
    """Parameters of :func:`process`; each step's own dataclass, with documented defaults.

    Attributes
    ----------
    stationary, drift, frames : the steps' parameters.
    drift_model : str, default "temperature_interp"
        The bias model the report uses (see :mod:`eits.drift`; chosen on the simulated
        benchmarks, where it has the smallest heading error).
    beta : float, default 0.033
        Madgwick gain, rad/s (ahrs default).
    epoch_s : float, default 1.0
        Posture epoch, s.
    allow_uncalibrated : bool, default False
        Go on without a sensor calibration file (the report shows a warning).
    """

    stationary: StationaryParams = StationaryParams()
    drift: drift_mod.DriftParams = drift_mod.DriftParams()
    frames: FrameParams = FrameParams()
    drift_model: str = "temperature_interp"
    beta: float = 0.033
    epoch_s: float = 1.0
    allow_uncalibrated: bool = False

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


@dataclass
class Processed:
    """Everything a patient report shows.

    Attributes
    ----------
    patient : PatientEntry
    recording : Recording or None
        Head-frame, calibrated recording (None when loaded from the cache).
    q_head : ndarray float32 (N, 4) or None
        Head-to-reference orientation, drift-corrected (None from the cache).
    epochs : DataFrame
        One row per epoch: ``t_s`` (epoch start, device clock), ``up_x/y/z`` (unit upward
        direction in head coordinates, the gravity form), ``zref_x/y/z`` (head z axis in
        the reference frame, the thesis form), ``speed_dps`` (mean angular speed),
        ``valid`` (enough samples), ``temp_c``.
    periods : DataFrame  (still periods)
    model_table : DataFrame  (the drift model's per-period table)
    calibration : SensorCalibration
    alignment : dict
    qc : dict  (reader QC, without DataFrames: counts and lists)
    warnings : list of str
    timings_s : dict
    inputs : dict (name -> sha256)
    """

    patient: PatientEntry
    recording: Recording | None
    q_head: np.ndarray | None
    epochs: pd.DataFrame
    periods: pd.DataFrame
    model_table: pd.DataFrame
    calibration: SensorCalibration
    alignment: dict
    qc: dict
    gaps: pd.DataFrame
    skipped_blocks: pd.DataFrame
    warnings: list = field(default_factory=list)
    timings_s: dict = field(default_factory=dict)
    inputs: dict = field(default_factory=dict)
    params: dict = field(default_factory=dict)
    from_cache: bool = False
    gyr_uncorrected: np.ndarray | None = None  # head frame, calibrated (keep_arrays only)
    interim_dir: Path | None = None  # where the cache and review files of this patient go


def _quick_id(path: Path) -> str:
    st = path.stat()
    return f"{path.resolve()}:{st.st_size}:{int(st.st_mtime_ns)}"


def epoch_table(rec: Recording, q_head: np.ndarray, epoch_s: float = 1.0) -> pd.DataFrame:
    """Per-epoch posture inputs from the head orientation (see :class:`Processed`)."""
    t = rec.t_s
    n_ep = int((t[-1] - t[0]) // epoch_s) + 1
    up, zr, speed, counts = epoch_posture(q_head, rec.gyr_dps, t, float(epoch_s), n_ep)
    up /= np.maximum(np.linalg.norm(up, axis=1, keepdims=True), 1e-12)
    zr /= np.maximum(np.linalg.norm(zr, axis=1, keepdims=True), 1e-12)
    cols = {"t_s": t[0] + np.arange(n_ep) * epoch_s}
    for i, ax in enumerate("xyz"):
        cols[f"up_{ax}"] = up[:, i].astype(np.float32)
    for i, ax in enumerate("xyz"):
        cols[f"zref_{ax}"] = zr[:, i].astype(np.float32)
    cols["speed_dps"] = (speed / np.maximum(counts, 1)).astype(np.float32)
    cols["valid"] = counts >= 0.5 * epoch_s * rec.fs_hz
    first = np.searchsorted(t, t[0] + np.arange(n_ep) * epoch_s)  # first sample per epoch
    cols["temp_c"] = np.interp(first, rec.block_mid(), rec.blocks["temp_c"].to_numpy()
                               ).astype(np.float32)
    return pd.DataFrame(cols)


def _plain_qc(qc: dict) -> dict:
    return {k: v for k, v in qc.items() if not isinstance(v, pd.DataFrame)}


def process(patient_id: str, *, registry=None, params: PipelineParams | None = None,
            sensors_dir: str | os.PathLike | None = None, cache: bool = True,
            keep_arrays: bool = False, progress: bool | None = None) -> Processed:
    """Run the pipeline for one registered patient (see the module docstring).

    Parameters
    ----------
    keep_arrays : bool
        Also return the head-frame recording and the full-rate orientation (and skip the
        cache, which holds neither).
    progress : bool, optional
        tqdm progress bar; by default only on an interactive terminal (not in reports).
    """
    import sys

    from tqdm import tqdm

    reg = registry or load_registry()
    entry = reg.patient(patient_id)
    sensors_dir = Path(sensors_dir) if sensors_dir else reg.sensors_dir
    p = params or PipelineParams()
    if p.drift_model not in drift_mod.MODELS:
        raise KeyError(f"drift_model '{p.drift_model}': choose one of {drift_mod.MODELS}")
    cal_path = Path(sensors_dir) / f"{entry.sensor}.toml"
    key = hashlib.sha256(json.dumps({
        "input": _quick_id(entry.recording),
        "calibration": cal_path.read_text() if cal_path.exists() else "none",
        "params": p.to_dict(), "version": __version__,
    }, sort_keys=True, default=str).encode()).hexdigest()[:16]
    folder = reg.interim_dir / patient_id
    if cache and not keep_arrays and (folder / f"{key}.json").exists():
        out = _load(folder, key, entry)
        out.interim_dir = folder
        return out

    timings: dict[str, float] = {}
    msgs: list[str] = []
    steps = ["read", "calibrate", "align", "detect", "drift", "orientation", "epochs"]
    if progress is None:
        progress = sys.stderr.isatty()
    bar = tqdm(total=len(steps), desc=f"{patient_id}", disable=not progress, leave=False)

    def step(name):
        timings[name] = time.perf_counter()
        bar.set_postfix_str(name)

    def done(name):
        timings[name] = time.perf_counter() - timings[name]
        bar.update(1)

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        step("read")
        rec = read_cwa(entry.recording)
        done("read")
        step("calibrate")
        cal = load_calibration(entry.sensor, sensors_dir, allow_uncalibrated=p.allow_uncalibrated)
        rec = apply(rec, cal, inplace=True)
        done("calibrate")
        step("align")
        w = entry.bed_calibration_s
        q_mount, align = bed_alignment(rec, p.frames, still_s=w)
        rec = to_head_frame(rec, q_mount, inplace=True)
        done("align")
        step("detect")
        periods = detect(rec, p.stationary)
        done("detect")
        step("drift")
        model = drift_mod.fit(p.drift_model, rec, periods, p.drift)
        gyr_uncorrected = rec.gyr_dps.copy() if keep_arrays else None
        rec = drift_mod.correct(rec, model, inplace=True)
        done("drift")
        step("orientation")
        q = madgwick_recording(rec.acc_g, rec.gyr_dps, rec.t_s, rec.segments, p.beta,
                               out_dtype=np.float32)
        done("orientation")
        step("epochs")
        epochs = epoch_table(rec, q, p.epoch_s)
        done("epochs")
    bar.close()
    msgs += [str(c.message) for c in caught]
    timings["total"] = sum(timings.values())
    inputs = {entry.recording.name: file_sha256(entry.recording)}
    if cal_path.exists():
        inputs[cal_path.name] = file_sha256(cal_path)
    align["q_mount"] = [float(v) for v in q_mount]
    res = Processed(
        patient=entry, recording=rec if keep_arrays else None, q_head=q if keep_arrays else None,
        epochs=epochs, periods=periods, model_table=model.table, calibration=cal,
        alignment=align, qc=_plain_qc(rec.qc), gaps=rec.qc["gaps"],
        skipped_blocks=rec.qc["skipped_blocks"], warnings=msgs, timings_s=timings,
        inputs=inputs, params=p.to_dict(), gyr_uncorrected=gyr_uncorrected,
        interim_dir=folder,
    )
    res.qc.update(n_samples=rec.n_samples, fs_hz=rec.fs_hz, duration_s=rec.duration_s,
                  device_id=rec.device.device_id, firmware=rec.device.firmware,
                  drift_model=model.name, periods_rejected=model.coef.get("periods_rejected", 0),
                  calibrated=not cal.is_identity)
    if cache and not keep_arrays:
        _save(folder, key, res)
    return res


# --------------------------------------------------------------------------- cache
def _save(folder: Path, key: str, res: Processed) -> None:
    folder.mkdir(parents=True, exist_ok=True)
    for old in folder.glob("*"):
        if old.is_file():
            old.unlink()
    res.epochs.to_parquet(folder / f"{key}.epochs.parquet")
    res.periods.to_parquet(folder / f"{key}.periods.parquet")
    res.model_table.to_parquet(folder / f"{key}.model.parquet")
    res.gaps.to_parquet(folder / f"{key}.gaps.parquet")
    res.skipped_blocks.to_parquet(folder / f"{key}.skipped.parquet")
    meta = {"calibration": res.calibration.to_toml(), "alignment": res.alignment, "qc": res.qc,
            "warnings": res.warnings, "timings_s": res.timings_s, "inputs": res.inputs,
            "params": res.params}
    tmp = folder / f"{key}.json.partial"
    tmp.write_text(json.dumps(meta, default=_json_default, indent=1))
    os.replace(tmp, folder / f"{key}.json")


def _json_default(x):
    if isinstance(x, np.generic):
        return x.item()
    if isinstance(x, np.ndarray | tuple):
        return list(x)
    return str(x)


def _load(folder: Path, key: str, entry: PatientEntry) -> Processed:
    meta = json.loads((folder / f"{key}.json").read_text())
    return Processed(
        patient=entry, recording=None, q_head=None,
        epochs=pd.read_parquet(folder / f"{key}.epochs.parquet"),
        periods=pd.read_parquet(folder / f"{key}.periods.parquet"),
        model_table=pd.read_parquet(folder / f"{key}.model.parquet"),
        calibration=SensorCalibration.from_toml(meta["calibration"]),
        alignment=meta["alignment"], qc=meta["qc"],
        gaps=pd.read_parquet(folder / f"{key}.gaps.parquet"),
        skipped_blocks=pd.read_parquet(folder / f"{key}.skipped.parquet"),
        warnings=meta["warnings"], timings_s=meta["timings_s"], inputs=meta["inputs"],
        params=meta["params"], from_cache=True,
    )


# --------------------------------------------------------------------------- model comparison
def compare_models(processed: Processed, models=None, *, vqf: str | None = "batch",
                   fusion: bool = False, truth=None, bias_step: int = 2000,
                   workers: int = 2) -> tuple[pd.DataFrame, dict, dict]:
    """Every bias model (and VQF / Fusion) on a processed patient's recording.

    ``processed`` must come from ``process(..., keep_arrays=True)``, which keeps the
    calibrated head-frame rate before drift correction.

    Returns
    -------
    table : DataFrame
        Per method: ``heading_rms_deg`` and ``tilt_rms_deg`` against the truth (simulated
        patients only, else NaN), ``yaw_span_deg`` (range of the unwrapped yaw over the
        recording: a drift indicator that needs no truth), ``seconds``.
    series : dict
        Method -> DataFrame of errors over time (truth available) for the figures.
    biases : dict
        Model -> its bias series, every ``bias_step``-th sample (deg/s), for the figures.
    """
    from eits.evaluation import errors_against_truth, rms, sector_differences, truth_epochs
    from eits.orientation.adapters import fusion_orientation, vqf_orientation

    rec = processed.recording
    if rec is None:
        raise ValueError("compare_models needs process(..., keep_arrays=True)")
    p = PipelineParams(**{k: v for k, v in processed.params.items()
                          if k in ("drift_model", "beta", "epoch_s", "allow_uncalibrated")})
    models = list(models or drift_mod.MODELS)
    base = rec.replace(gyr_dps=processed.gyr_uncorrected)
    rows, series, biases = [], {}, {}
    n_ep = len(processed.epochs)
    if truth is not None:
        tru_ep = truth_epochs(truth, rec.t_s[0], n_ep, p.epoch_s)
        hours = (processed.epochs["t_s"].to_numpy() - rec.t_s[0]) / 3600
        windows = {"all": np.ones(n_ep, dtype=bool), "first 3 h": hours < 3,
                   "hours 3-24": (hours >= 3) & (hours < 24)}

    def score(name, q, seconds):
        yaw = np.unwrap(2 * np.arctan2(q[::50, 3].astype(float), q[::50, 0].astype(float)))
        row = {"method": name, "yaw_span_deg": float(np.degrees(np.ptp(yaw))),
               "seconds": seconds, "heading_rms_deg": np.nan, "tilt_rms_deg": np.nan}
        err = None
        if truth is not None:
            err = errors_against_truth(q, rec.t_s, truth)
            row.update(heading_rms_deg=rms(err.heading_err_deg),
                       tilt_rms_deg=rms(err.tilt_err_deg))
            diffs = sector_differences(epoch_table(rec, q, p.epoch_s), tru_ep, windows)
            for (w, form), v in diffs.items():
                row[f"sector_diff_{form}_{w}_pct"] = v
        return name, row, err

    def model_job(name):
        t0 = time.perf_counter()
        m = drift_mod.fit(name, base, processed.periods, drift_mod.DriftParams())
        gyr, bias = drift_mod.apply(base, m)
        dec = bias[::bias_step].copy()
        del bias
        q = madgwick_recording(base.acc_g, gyr, base.t_s, base.segments, p.beta,
                               out_dtype=np.float32)
        del gyr
        label = "calibrated only" if name == "none" else name
        return (*score(label, q, time.perf_counter() - t0), name, dec)

    def filter_job(label, fn):
        t0 = time.perf_counter()
        q = fn()
        return (*score(label, q, time.perf_counter() - t0), None, None)

    jobs = [(model_job, (name,)) for name in models]
    if vqf:
        jobs.append((filter_job, (f"VQF ({vqf})", lambda: vqf_orientation(
            base.acc_g, base.gyr_dps, base.t_s, offline=vqf == "offline"))))
    if fusion:
        jobs.append((filter_job, ("Fusion", lambda: fusion_orientation(
            base.acc_g, base.gyr_dps, base.t_s))))
    from concurrent.futures import ThreadPoolExecutor

    # two at a time: the compiled kernels and numpy release the GIL (rows keep their order;
    # the "seconds" of each are then wall-clock under that sharing)
    with warnings.catch_warnings(), ThreadPoolExecutor(max_workers=workers) as pool:
        warnings.simplefilter("ignore", drift_mod.DriftWarning)
        results = [f.result() for f in [pool.submit(fn, *args) for fn, args in jobs]]
    for label, row, err, name, dec in results:
        rows.append(row)
        if err is not None:
            series[label] = err
        if name not in (None, "none"):
            biases[name] = dec
    return pd.DataFrame(rows), series, biases


def bench_for(patient: PatientEntry, registry=None) -> str:
    """The id of a registered bench recording made with the patient's sensor, or ""."""
    reg = registry or load_registry(check_files=False)
    ids = [b.id for b in reg.bench.values() if b.sensor == patient.sensor]
    return ids[0] if ids else ""


def bench_scores(bench_id: str, *, registry=None, sensors_dir: str | os.PathLike | None = None,
                 cache: bool = True) -> pd.DataFrame:
    """Thesis eq. 6 scores of every bias model on a registered bench recording (see
    :func:`eits.evaluation.score_models`), cached like :func:`process`."""
    from eits.evaluation import reference_table, score_models

    reg = registry or load_registry()
    if bench_id not in reg.bench:
        raise KeyError(f"{reg.path}: no bench recording '{bench_id}'; registered: "
                       f"{sorted(reg.bench)}")
    b = reg.bench[bench_id]
    sensors_dir = Path(sensors_dir) if sensors_dir else reg.sensors_dir
    cal_path = Path(sensors_dir) / f"{b.sensor}.toml"
    key = hashlib.sha256(json.dumps({
        "input": _quick_id(b.recording), "version": __version__,
        "calibration": cal_path.read_text() if cal_path.exists() else "none",
        "reference": b.reference_periods_min}, sort_keys=True).encode()).hexdigest()[:16]
    path = reg.interim_dir / bench_id / f"{key}.scores.parquet"
    if cache and path.exists():
        return pd.read_parquet(path)
    raw = read_cwa(b.recording)
    rec = apply(raw, load_calibration(b.sensor, sensors_dir))
    ref = reference_table(rec, b.reference_periods_min)
    scores = score_models(rec, detect(rec), ref, raw=raw)
    scores["period"] = scores["period"].astype(str)
    if cache:
        path.parent.mkdir(parents=True, exist_ok=True)
        scores.to_parquet(path)
    return scores
