"""One call from a patient id to everything the reports show, computed once and cached.

``process(patient_id)``: read the .cwa file -> apply the sensor calibration -> sensor-to-head
alignment from the bed calibration -> still periods (detected, or the reviewed file of the
registry) -> the chain (:func:`eits.chain.orient`: drift model, correction, orientation)
-> epochs of head posture. The result, with the reduced-rate signals the report's figures
need, is cached under ``data/interim/<id>/<key>.*``; every report page reads that one
result (:func:`load`), so a report is built from exactly one processed result, whose key
every page shows.

The cache key (:func:`cache_key`) changes whenever the result could: the recording's
content (SHA-256), the patient's registry entry (every key that affects results), the
calibration file's content, the reviewed periods file's content, the run's parameters and
the code (a hash of the package's source files).

The heavy arrays are float32 and intermediate copies are released as soon as the next
step has them (a 24 h, 200 Hz recording peaks at 1.3 GB); independent work runs on two
cores (see :func:`process`).

Size: the one chain of a patient and its cache (key, save, load) belong together: the
cache must write exactly what ``process`` returns; the steps themselves live in their
modules.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import os
import sys
import time
import warnings
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from eits import chain, drift, fsutil
from eits._numeric import SinceStart, background
from eits.calibration import SensorCalibration, apply, load_calibration
from eits.calibration.freeliving import acc_uncalibrated, calibrate_from_recording, start_check
from eits.chunks import Chunks, InMemory, read_on_disk
from eits.config import ConfigError, PatientEntry, check_id, load_registry
from eits.epochs import epoch_length, epoch_starts, epoch_table, gravity_table, sensor_table
from eits.faults import FAULTS, Faults, find_faults
from eits.frames import mount_stretches, stretch_starts, to_head_frame_stretches
from eits.io import Recording, read_recording
from eits.micromotion import micro_motion_chunks
from eits.ondisk import NpyFile, windowed
from eits.params import PipelineParams
from eits.stationary import read_periods, still_periods, write_periods
from eits.store import code_hash, stage_key
from eits.wear import wear_status

__all__ = ["PipelineParams", "Processed", "Signals", "process", "load", "cache_key",
           "code_hash"]

#: The detected periods written for review into a patient's cache folder. Every file the
#: pipeline writes there is in the folder's manifest (:func:`eits.fsutil.record_owned`):
#: the files of a key in group ``cache:<key>``, this one in ``review``; only those are
#: ever replaced or deleted.
REVIEW_FILE = "periods_for_review.csv"
#: The calibration notes and the drift model's name of a recording without a gyroscope.
NO_GYRO_CALIBRATION = ("no gyroscope (accelerometer only): no cube calibration; the "
                       "accelerometer is calibrated from the recording's own still windows")
NO_GYRO_MODEL = "none (no gyroscope)"
#: The files of one key's result (``<key>.<name>``), the ``.json`` last.
KEY_FILES = ("epochs.parquet", "periods.parquet", "model.parquet", "gaps.parquet",
             "skipped.parquet", "arrays.npz", "json")


@dataclass
class Processed:
    """Everything a patient report shows.

    Attributes
    ----------
    patient : PatientEntry
    key : str
        The cache key of this result (every report page shows it).
    recording : eits.chunks.Chunks or None
        The head-frame, calibrated recording, its rate before drift correction
        (``keep_arrays`` only; on disk when the run is chunked).
    q_head : ndarray float32 (N, 4), eits.ondisk.NpyFile or None
        Head-to-reference orientation (``keep_arrays`` only).
    drift_model : eits.drift.DriftModel or None
        The fitted bias model (``keep_arrays`` only; :meth:`corrected`).
    epochs : DataFrame
        One row per epoch: ``t_s`` (epoch start, device clock), ``up_x/y/z`` (unit upward
        direction in head coordinates, the gravity form), ``zref_x/y/z`` (head z axis in
        the reference frame, the thesis form), ``speed_dps`` (mean angular speed),
        ``valid`` (enough samples), ``temp_c``.
    periods : DataFrame
        The still periods the drift model used (:func:`eits.stationary.still_periods`, or
        the reviewed file).
    model_table : DataFrame  (the drift model's per-period table)
    arrays : dict of ndarray
        Reduced-rate signals for the figures (``params.array_rate_hz``): ``t_s``,
        ``gyr_dps`` (head frame, calibrated, before drift correction), ``bias_dps`` (the
        model's bias), ``q_head``; and ``first_t_s``, ``first_gyr_dps``: the first 10
        minutes at the full rate.
    calibration : SensorCalibration
    alignment : dict
    qc : dict  (reader QC counts, and the pipeline's own)
    gaps, skipped_blocks : DataFrame  (reader QC tables)
    warnings : list of str
    timings_s : dict
    inputs : dict  (file name relative to the study folder -> sha256)
    params : dict  (the run's :class:`~eits.params.PipelineParams` as a dict)
    """

    patient: PatientEntry
    key: str
    epochs: pd.DataFrame
    periods: pd.DataFrame
    model_table: pd.DataFrame
    calibration: SensorCalibration
    alignment: dict
    qc: dict
    gaps: pd.DataFrame
    skipped_blocks: pd.DataFrame
    arrays: dict = field(default_factory=dict)
    warnings: list = field(default_factory=list)
    timings_s: dict = field(default_factory=dict)
    inputs: dict = field(default_factory=dict)
    params: dict = field(default_factory=dict)
    from_cache: bool = False
    recording: Chunks | None = None
    q_head: np.ndarray | NpyFile | None = None
    drift_model: drift.DriftModel | None = None
    scratch: fsutil.ScratchFolder | None = field(default=None, repr=False, compare=False)
    interim_dir: Path | None = None
    code: str | None = None  # the package's code that computed it (store.code_hash)
    registry: object = None  # the registry it was read with (:func:`result`), not stored
    _posture: object = field(default=None, repr=False, compare=False)  # posture(), once

    def corrected(self) -> Chunks:
        """The head-frame recording with its rate drift-corrected by the run's model, a
        chunk at a time (``keep_arrays`` only; ``.select(0, n)`` for it whole in memory)."""
        if self.recording is None or self.drift_model is None:
            raise ValueError("corrected() needs process(..., keep_arrays=True)")
        return drift.corrected_chunks(self.recording, self.drift_model)

    def release_arrays(self) -> None:
        """Let go of the full-rate recording and orientation (``keep_arrays``), and delete
        their files on disk when the run was chunked."""
        self.recording = self.q_head = self.drift_model = None
        if self.scratch is not None:
            self.scratch.cleanup()
            self.scratch = None

    @property
    def has_gyroscope(self) -> bool:
        """Whether the recording has a gyroscope (an AX3 has none: then only the gravity
        form exists; no drift model, thesis form or heading)."""
        return bool(self.qc.get("gyroscope", True))

    @property
    def run_params(self) -> PipelineParams:
        """The run's parameters as the dataclass."""
        return PipelineParams.from_dict(self.params)

    def posture(self):
        """The epochs with posture and the worn window (:class:`eits.posture.Epochs`), from
        the patient's entry (surgery end, removal, off-head windows, night, eye) and the
        run's posture parameters. Computed once per result: the index, the summary, the
        exports and the comparison read the same one (treat it as read-only)."""
        from eits.posture import Epochs

        if self._posture is None:
            self._posture = Epochs.from_table(
                self.epochs, entry=self.patient,
                params=self.run_params.for_patient(self.patient).posture)
        return self._posture

    def summary(self) -> dict:
        """The headline figures (:func:`eits.posture.summary`) and the compliance against
        the patient's prescribed regimen (:func:`eits.regimen.summary`); keys in
        docs/summary.md."""
        from eits import regimen
        from eits.config.regimen import regimen_of
        from eits.posture import json_safe, summary

        ep = self.posture()
        return {**summary(ep, self.qc, gaps=self.gaps),
                **json_safe(regimen.summary(ep, regimen_of(self.patient)))}

    def regimen(self):
        """The patient's prescribed regimen (:class:`eits.config.regimen.Regimen`)."""
        from eits.config.regimen import regimen_of

        return regimen_of(self.patient)

    def signals(self) -> dict[str, Signals]:
        """The cached head-frame rate for figures: ``all`` (reduced rate) and ``first`` (the
        first 10 minutes at the full rate), before drift correction."""
        a = self.arrays
        if not self.has_gyroscope:
            raise ValueError(f"patient {self.patient.id}: the recording has no gyroscope, so "
                             "there is no rate to show")
        return {"all": Signals(a["t_s"], a["gyr_dps"]),
                "first": Signals(a["first_t_s"], a["first_gyr_dps"])}


@dataclass
class Signals:
    """Times (s, device clock) and head-frame rate (deg/s) of a stretch, for figures."""

    t_s: np.ndarray
    gyr_dps: np.ndarray

    @property
    def n_samples(self) -> int:
        return len(self.t_s)


# --------------------------------------------------------------------------- cache key
def _entry_for_key(entry: PatientEntry, reg) -> dict:
    """The registry entry's keys that can change a result (not notes or study outcomes)."""
    d = {}
    for f in dataclasses.fields(entry):
        if f.name in ("notes", "study", "truth", "id"):
            continue
        v = getattr(entry, f.name)
        d[f.name] = reg.relative(v) if isinstance(v, Path) else v
    return d


def cache_key(entry: PatientEntry, reg, params: PipelineParams, *,
              sensors_dir: Path, recording_sha256: str) -> str:
    """The cache key of a patient's result (see the module docstring)."""
    cal_path = sensors_dir / f"{entry.sensor}.toml"
    periods_file = getattr(entry, "periods_file", None)
    return stage_key(
        "process", recording=recording_sha256, entry=_entry_for_key(entry, reg),
        calibration=(fsutil.regular_file(cal_path, "sensor calibration").read_text()
                     if cal_path.exists() else "none"),
        periods_file=fsutil.file_sha256(periods_file) if periods_file else "none",
        protocol=getattr(getattr(reg, "study", None), "protocol", None) or {},
        params=params.to_dict())


def _plain_qc(qc: dict) -> dict:
    return {k: v for k, v in qc.items() if not isinstance(v, pd.DataFrame)}


def _reduced(x: np.ndarray, step: int) -> np.ndarray:
    """Means over consecutive groups of ``step`` rows (float32), for figures (in chunks:
    no full-rate temporary)."""
    m = len(x) // step
    out = np.empty((m, x.shape[1]), np.float32)
    rows = max(1, (1 << 20) // step)
    for a in range(0, m, rows):
        b = min(m, a + rows)
        out[a:b] = x[a * step:b * step].reshape(b - a, step, x.shape[1]).mean(axis=1,
                                                                               dtype=np.float64)
    return out


def _reduced_chunks(src: Chunks, field: str, step: int) -> tuple[np.ndarray, np.ndarray]:
    """The sample times of every ``step``-th sample (each group's centre) and the means of
    ``field`` over the groups (:func:`_reduced`), a chunk of whole groups at a time (the
    same groups, so the same means)."""
    n = (src.n_samples // step) * step
    t_parts, x_parts = [], []
    for _, c in src.chunks(align=step, stop=n):
        t_parts.append(c.t_s[::step] + 0.5 * (step - 1) / src.fs_hz)
        x_parts.append(_reduced(getattr(c, field), step))
    if not t_parts:
        return np.zeros(0), np.zeros((0, 3), np.float32)
    return np.concatenate(t_parts), np.concatenate(x_parts)


def _first_minutes(src: Chunks, field: str) -> tuple[np.ndarray, np.ndarray]:
    """The first 10 minutes of ``field`` at the full rate, with their times."""
    rec = src.meta
    first = int(np.searchsorted(rec.t_s, rec.t_s[0] + 600.0))
    head = src.select(0, max(first, 1))
    return np.array(head.t_s[:first]), np.array(getattr(head, field)[:first])


def _array_step(src: Chunks, p: PipelineParams) -> int:
    """Samples per row of the figures' signals: ``p.array_rate_hz``, lowered so that there
    are at most ``p.array_max_rows`` rows."""
    step = max(1, int(round(src.fs_hz / p.array_rate_hz)))
    return max(step, -(-src.n_samples // int(p.array_max_rows)))


def _arrays_before(src: Chunks, step: int) -> dict:
    """The figures' signals of the rate before drift correction (no full-rate copy)."""
    t, gyr = _reduced_chunks(src, "gyr_dps", step)
    first_t, first_gyr = _first_minutes(src, "gyr_dps")
    return {"t_s": t, "gyr_dps": gyr, "first_t_s": first_t, "first_gyr_dps": first_gyr,
            "_step": step}


def _arrays_gravity(src: Chunks, step: int) -> dict:
    """The figures' signals of a recording without a gyroscope: the head-frame
    accelerometer (g) at the reduced rate and its first 10 minutes at the full rate."""
    t, acc = _reduced_chunks(src, "acc_g", step)
    first_t, first_acc = _first_minutes(src, "acc_g")
    return {"t_s": t, "acc_g": acc, "first_t_s": first_t, "first_acc_g": first_acc}


def _arrays_after(arrays: dict, corrected: Chunks, q) -> dict:
    """Add the model's bias (before - after, reduced; ``corrected``: the chunks with their
    rate drift-corrected) and the reduced orientation (``q`` in memory, or an
    :class:`eits.ondisk.NpyFile` read a chunk at a time)."""
    step = arrays.pop("_step")
    n = len(arrays["t_s"]) * step
    arrays["bias_dps"] = arrays["gyr_dps"] - _reduced_chunks(corrected, "gyr_dps", step)[1]
    qw = windowed(q)
    parts = []
    for k0, k1 in corrected.ranges(align=step, stop=n):
        with qw.window(k0, k1, writable=False) as w:
            parts.append(np.array(w[::step], np.float32))
    arrays["q_head"] = np.concatenate(parts) if parts else np.zeros((0, 4), np.float32)
    return arrays


# --------------------------------------------------------------------------- process
def process(patient_id: str, *, registry=None, params: PipelineParams | None = None,
            sensors_dir: str | os.PathLike | None = None, cache: bool = True,
            keep_arrays: bool = False, progress: bool | None = None,
            recording_sha256: str | None = None) -> Processed:
    """Run the pipeline for one registered patient (see the module docstring).

    Parameters
    ----------
    params : PipelineParams, optional
        The run's parameters (default: the documented defaults); the night window comes
        from the registry entry.
    cache : bool
        Read the cached result when its key matches, and save a new one.
    keep_arrays : bool
        Also return the full-rate head-frame recording, orientation and uncorrected rate
        (computed, never read from the cache; the result is still saved to it).
    progress : bool, optional
        tqdm progress bar; by default only on an interactive terminal (not in reports).
    recording_sha256 : str, optional
        :func:`eits.fsutil.file_sha256` of the recording, when the caller has just taken
        it (a report asks :func:`is_cached` first): the file is then not hashed again. It
        goes into the cache key as given (a wrong value gives a wrong key).

    Notes
    -----
    The recording is hashed first only when the cache may answer (``cache`` without
    ``keep_arrays``, no ``recording_sha256``); otherwise it is hashed in a second thread
    while it is read (``timings_s["hash"]`` is then the time waited for it afterwards).
    Steps whose work is independent run two at a time on two cores (compiled kernels and
    hashing release the GIL): the halves of the reader's decode, the accelerometer check of
    :func:`eits.calibration.freeliving.start_check` beside the alignment and the still
    periods, the figures' arrays beside the still periods and the epoch table.
    """
    check_id(patient_id, "patient")
    reg = registry or load_registry()
    entry = reg.patient(patient_id)
    sensors_dir = Path(sensors_dir) if sensors_dir else reg.sensors_dir
    p = (params or PipelineParams()).for_patient(entry)
    folder = fsutil.ensure_inside(reg.interim_dir / patient_id, reg.interim_dir, "cache")
    t_hash = time.perf_counter()
    rec_sha = recording_sha256
    if not rec_sha and cache and not keep_arrays:  # the key decides whether to compute
        rec_sha = fsutil.file_sha256(entry.recording)
    t_hash = time.perf_counter() - t_hash
    if rec_sha:
        key = cache_key(entry, reg, p, sensors_dir=sensors_dir, recording_sha256=rec_sha)
        if cache and not keep_arrays and _intact(folder, key, warn=True):
            out = _load(folder, key, entry)
            out.interim_dir = folder
            return out
    try:
        return _compute(patient_id, reg, entry, p, sensors_dir, folder, cache=cache,
                        keep_arrays=keep_arrays, progress=progress, rec_sha=rec_sha,
                        t_hash=t_hash)
    except fsutil.OutOfMemory:
        raise
    except MemoryError as exc:  # one line naming the recording and the memory asked for
        raise fsutil.out_of_memory(reg.relative(entry.recording), exc) from None


def _compute(patient_id: str, reg, entry: PatientEntry, p: PipelineParams, sensors_dir: Path,
             folder: Path, *, cache: bool, keep_arrays: bool, progress: bool | None,
             rec_sha: str | None, t_hash: float) -> Processed:
    """The steps of :func:`process` (its result is not in the cache, or not asked for).

    Without ``rec_sha`` the recording is hashed in a second thread while it is read (the
    hash releases the GIL; ``timings_s["hash"]`` is then the time waited for it after
    the read).
    """
    from tqdm import tqdm

    wait_hash = None if rec_sha else background(fsutil.file_sha256, entry.recording)
    timings: dict[str, float] = {"hash": t_hash}
    steps = ["read", "calibrate", "align", "periods", "chain", "epochs"]
    if progress is None:
        progress = sys.stderr.isatty()
    bar = tqdm(total=len(steps), desc=f"{patient_id}", disable=not progress, leave=False)

    def step(name):
        timings[name] = time.perf_counter()
        bar.set_postfix_str(name)

    def done(name):
        timings[name] = time.perf_counter() - timings[name]
        bar.update(1)

    cal_path = sensors_dir / f"{entry.sensor}.toml"
    scratch = None  # the recording's files on disk (chunked), kept with keep_arrays
    with warnings.catch_warnings(record=True) as caught, contextlib.ExitStack() as stack:
        warnings.simplefilter("always")
        # a library's notices (an unclosed event loop of papermill's in this process, a
        # deprecation) are not the recording's: only the steps' own warnings are kept
        for noise in (ResourceWarning, DeprecationWarning, PendingDeprecationWarning,
                      FutureWarning):
            warnings.simplefilter("ignore", noise)
        step("read")
        try:
            if p.chunk.chunk_h > 0:  # the samples in .npy files beside the cache
                folder.mkdir(parents=True, exist_ok=True)
                fsutil.sweep_scratch(folder)  # what a killed run of this patient left
                scratch = fsutil.ScratchFolder(folder, ".chunks-")
                if not keep_arrays:
                    stack.callback(scratch.cleanup)
                src = read_on_disk(entry.recording, Path(scratch.name) / "recording",
                                   params=p.read)
                src.chunk_samples = p.chunk.samples(src.fs_hz)
            else:  # the whole recording in memory, as one chunk
                whole = read_recording(entry.recording, params=p.read)
                src = InMemory(whole, max(1, whole.n_samples))
                del whole
        finally:
            if wait_hash is not None:
                t_wait = time.perf_counter()
                rec_sha = wait_hash()
                timings["hash"] += time.perf_counter() - t_wait
        rec = src.meta  # the whole recording (its arrays: maps of the files when chunked)
        key = cache_key(entry, reg, p, sensors_dir=sensors_dir, recording_sha256=rec_sha)
        entry = entry.on_device_clock(float(rec.t_s[0]))  # the registry's times, device clock
        protocol = getattr(getattr(reg, "study", None), "protocol", None) or {}
        if protocol:  # the recording's settings against the study's
            from eits.config.protocol import protocol_mismatches

            differ = protocol_mismatches(protocol, rec.device, rec.gyr_dps is not None)
            rec.qc["protocol_mismatch"] = "; ".join(differ)
            if differ:
                warnings.warn(f"{rec.source or 'recording'}: the recording's settings differ "
                              f"from the study's protocol: {'; '.join(differ)}", stacklevel=2)
        faults = _find_faults(src, p)
        done("read")
        step("calibrate")
        gyro = src.has_gyroscope
        if not gyro and not cal_path.exists():  # an AX3: its accelerometer from the recording
            cal = SensorCalibration(device_id=int(entry.sensor), notes=NO_GYRO_CALIBRATION)
        else:
            cal = load_calibration(entry.sensor, sensors_dir,
                                   allow_uncalibrated=p.allow_uncalibrated)
        src = apply(src, cal, inplace=True)
        # the accelerometer from the recording's own still windows when the cube gave no
        # values (thesis protocol); else the cube's values are checked against them, in a
        # second thread beside the next steps (joined after the still periods)
        finish_check = None
        if acc_uncalibrated(cal):
            src, cal, acc_fit = calibrate_from_recording(src, cal, p.freeliving)
        else:
            finish_check, n_warned = start_check(src, cal, p.freeliving), len(caught)
        rec = src.meta
        done("calibrate")
        step("align")
        w = entry.bed_calibration_s
        if w is not None and w[1] > rec.duration_s:
            raise ConfigError(f"{reg.relative(reg.path)}: [patients.{patient_id}]."
                              f"bed_calibration_s {list(w)} ends after the recording "
                              f"({rec.duration_s:.0f} s); correct the window")
        surgery_s = (entry.surgery_end - pd.Timestamp(0)).total_seconds() - rec.t_s[0]
        if surgery_s > rec.duration_s:
            raise ConfigError(
                f"{reg.relative(reg.path)}: [patients.{patient_id}].surgery_end "
                f"{entry.surgery_end} is after the end of the recording ("
                f"{pd.Timestamp(rec.t_s[-1], unit='s').round('s')}, device clock); correct it")
        if surgery_s < 0:
            warnings.warn(f"{reg.relative(reg.path)}: [patients.{patient_id}].surgery_end "
                          f"{entry.surgery_end} is {-surgery_s / 60:.0f} min before the "
                          f"recording starts ({_clock(rec, 0.0)}, device clock): that time "
                          "after surgery was not recorded; check surgery_end and the device "
                          "clock", stacklevel=2)
        listed = stretch_starts(src, getattr(entry, "remounts", ()))
        stretches = mount_stretches(src, listed, p.frames, surgery_s, bed_calibration_s=w,
                                    remount_params=p.remount)
        # micro-motion (rotation-invariant: the same in sensor and head coordinates) and
        # the off-head spells it shows: one that ends on the head starts a new mount
        micro = micro_motion_chunks(src, epoch_starts(src, p.epoch_s), p.micromotion)
        found, removal_s = _remounts_after_spells(src, entry, p, stretches, micro)
        if found or removal_s is not None:
            stretches = mount_stretches(src, sorted(listed + found), p.frames, surgery_s,
                                        bed_calibration_s=w, worn_end_s=removal_s,
                                        remount_params=p.remount)
        src = to_head_frame_stretches(src, stretches, inplace=True)
        rec = src.meta
        q_mount, align = stretches[0].q_mount, dict(stretches[0].info)
        align["method"] = stretches[0].info.get("method", stretches[0].method)
        align["mounts"] = [m.as_dict() for m in stretches]
        align["remounts_after_spells_s"] = [float(x) for x in found]
        for m in stretches[1:]:
            how = ("after a detected off-head spell" if any(abs(m.start_s - x) <= 300
                                                           for x in found) else "listed")
            m.info["start"] = how
            if not m.certain:
                warnings.warn(f"re-taped at {_clock(rec, m.start_s)} ({how}): no bed "
                              f"calibration found ({m.method}); the direction figures after "
                              "it are less certain", stacklevel=2)
        done("align")
        step("periods")
        # the figures' rate before drift correction, beside the still periods (both only read)
        step_rows = _array_step(src, p)
        wait_before = background(_arrays_before, src, step_rows) if gyro else \
            (lambda: _arrays_gravity(src, step_rows))
        reviewed = getattr(entry, "periods_file", None)
        if reviewed:
            periods = read_periods(reviewed, src)  # the reviewer's choice, taken as given
            period_info = {"detected": None, "reviewed_file": reg.relative(reviewed),
                           "used": int(len(periods))}
        else:
            periods, period_info = still_periods(src, p.stationary)
        if len(periods) and len(faults.stretches):  # a stuck gyroscope looks still
            bad = faults.overlaps(periods["start"].to_numpy(), periods["stop"].to_numpy())
            periods = periods[~bad].reset_index(drop=True)
            period_info = {**period_info, "faulty": int(bad.sum()), "used": int(len(periods))}
        if finish_check is not None:  # its warnings go where the calibration's belong
            n_steps = len(caught)
            acc_fit = finish_check()
            caught[n_warned:] = caught[n_steps:] + caught[n_warned:n_steps]
        arrays = wait_before()
        done("periods")
        step("chain")
        if gyro:
            window = tuple(int(i) for i in SinceStart(rec.t_s).searchsorted(
                align["still_window_s"]))
            align["heading_window"] = window
            if scratch is not None:  # chunked: the orientation on disk too, the rate
                # corrected on the fly wherever it is read (the source stays uncorrected)
                out = NpyFile.create(Path(scratch.name) / "q_head.npy", (src.n_samples, 4),
                                     np.float32)
                res_chain = chain.orient(src, periods, p, heading_window=window, out=out)
                corrected = drift.corrected_chunks(src, res_chain.model)
            else:  # in memory: corrected in place, unless the comparison needs it as it was
                res_chain = chain.orient(rec, periods, p, inplace=not keep_arrays,
                                         heading_window=window)
                corrected = src if not keep_arrays else \
                    InMemory(rec.replace(gyr_dps=res_chain.gyr_dps), src.chunk_samples)
            q, model = res_chain.q, res_chain.model
        else:  # no rate to correct or integrate: the gravity form from the accelerometer
            q, model, corrected = None, drift.DriftModel(name=NO_GYRO_MODEL, periods=periods,
                                                         table=pd.DataFrame()), src
            dflt = PipelineParams()
            unused = [f"{k}={getattr(p, k)}" for k in ("drift_model", "orientation", "beta")
                      if getattr(p, k) != getattr(dflt, k)]
            if unused:
                warnings.warn(f"{rec.source or 'recording'}: no gyroscope, so "
                              f"{', '.join(unused)} has no effect (only the gravity form is "
                              "made)", stacklevel=2)
        done("chain")
        step("epochs")
        wait_arrays = background(_arrays_after, arrays, corrected, q) if gyro else \
            (lambda: arrays)
        try:
            epochs = (epoch_table(corrected, q, p.epoch_s, micro) if gyro else
                      gravity_table(src, p.epoch_s, micro, step_s=p.gravity_step_s))
            epochs["fault"] = faults.epoch_bits(rec.t_s, epochs["t_s"].to_numpy())
            epochs["valid"] &= epochs["fault"].to_numpy() == 0
        finally:
            arrays = wait_arrays()
        done("epochs")
    bar.close()
    timings["total"] = sum(timings.values())
    inputs = {reg.relative(entry.recording): rec_sha}
    if cal_path.exists():
        inputs[reg.relative(cal_path)] = fsutil.file_sha256(cal_path)
    if reviewed:
        inputs[reg.relative(reviewed)] = fsutil.file_sha256(reviewed)
    align["q_mount"] = [float(v) for v in q_mount]
    res = Processed(
        patient=entry, key=key, epochs=epochs, periods=periods, model_table=model.table,
        calibration=cal, alignment=align, qc=_plain_qc(rec.qc), gaps=rec.qc["gaps"],
        skipped_blocks=rec.qc["skipped_blocks"], arrays=arrays,
        warnings=[_relative_message(str(c.message), reg) for c in caught],
        timings_s=timings, inputs=inputs, params=p.to_dict(), interim_dir=folder,
        recording=src if keep_arrays else None, q_head=q if keep_arrays else None,
        drift_model=model if keep_arrays and gyro else None,
        scratch=scratch if keep_arrays else None, code=code_hash(),
    )
    res.qc.update(n_samples=rec.n_samples, fs_hz=rec.fs_hz, duration_s=rec.duration_s,
                  device_id=rec.device.device_id, firmware=rec.device.firmware,
                  drift_model=model.name, periods=period_info,
                  periods_rejected=period_info.get("rejected", 0),
                  gaps=len(rec.qc["gaps"]),
                  gaps_total_s=float(rec.qc["gaps"]["duration_s"].clip(lower=0).sum())
                  if len(rec.qc["gaps"]) else 0.0,
                  calibrated=not cal.is_identity, gyroscope=gyro,
                  orientation=p.orientation if gyro else "gravity (accelerometer only)",
                  acc_freeliving=acc_fit.summary() if acc_fit is not None else None,
                  mounts=len(stretches))
    if cache:
        _save(folder, reg.interim_dir, key, res)
    return res


def _find_faults(src: Chunks, p: PipelineParams) -> Faults:
    """The recording's sensor faults (:mod:`eits.faults`), each kind with a warning; an
    impossible block temperature is replaced by its valid neighbours' (the drift model and
    the off-head cues read temperature; the epochs that hold it are excluded anyway)."""
    found = find_faults(src, p.faults)
    rec = src.meta
    if not len(found.stretches):
        return found
    st = found.stretches
    for bit, name in FAULTS.items():
        sel = st[(st["bits"] & bit).astype(bool)]
        if len(sel):
            n = int((sel["stop"] - sel["start"]).sum())
            first = _clock(rec, float(rec.t_s[int(sel["start"].iloc[0])] - rec.t_s[0]))
            warnings.warn(f"{rec.source or 'recording'}: {name}: {n / rec.fs_hz / 60:.1f} min "
                          f"from {first} ({len(sel)} stretch(es)); those epochs are excluded",
                          stacklevel=2)
    temp = rec.blocks["temp_c"].to_numpy(np.float64)
    lo, hi = p.faults.temp_range_c
    ok = np.isfinite(temp) & (temp >= lo) & (temp <= hi)
    if not ok.all():
        fixed = np.interp(np.arange(len(temp)), np.flatnonzero(ok), temp[ok]) if ok.any() \
            else np.full(len(temp), 25.0)
        rec.blocks["temp_c"] = fixed.astype(rec.blocks["temp_c"].dtype)
    return found


def _clock(rec: Recording, t_rel_s: float) -> str:
    """A time in s from the start of the recording as the device's clock time."""
    return f"{pd.Timestamp(rec.t_s[0] + t_rel_s, unit='s'):%Y-%m-%d %H:%M:%S}"


def _remounts_after_spells(src: Chunks, entry: PatientEntry, p: PipelineParams,
                           stretches, micro: dict) -> tuple[list[float], float | None]:
    """Where the sensor came back on the head after an off-head spell (registry or
    detected on the calibrated recording, :func:`eits.wear.wear_status` on
    :func:`eits.epochs.sensor_table`) with no registry remount near it: s from the start
    of the recording, each the start of a new mount; and the removal (s from the start,
    None when it is after the recording) when a stretch after a re-taping must be
    estimated without the table time after it."""
    cues = sensor_table(src, p.epoch_s, [(m.start_s, m.q_mount) for m in stretches], micro)
    rec = src.meta
    wp = p.posture.wear
    with warnings.catch_warnings():  # the report's own detection warns (posture)
        warnings.simplefilter("ignore")
        wr = wear_status(cues, entry.surgery_end, removed=getattr(entry, "sensor_removed", None),
                         off_head=getattr(entry, "off_head", ()) or (),
                         remounts=getattr(entry, "remounts", ()) or (), params=wp)
    known = [pd.Timestamp(r) for r in getattr(entry, "remounts", ()) or ()]
    last = pd.Timestamp(rec.t_s[-1], unit="s") - pd.Timedelta(seconds=wp.end_tolerance_s)
    out = []
    for end in wr.spells["end"]:
        end = pd.Timestamp(end)
        if end >= min(wr.removal, last):
            continue  # the spell runs into the removal or the end: not back on the head
        if any(abs((end - r).total_seconds()) <= wp.remount_tolerance_s for r in known):
            continue  # the registry's remount starts that mount
        out.append(end)
    removal_s = stretch_starts(src, [wr.removal])[0]
    if not (out or len(stretches) > 1) or removal_s >= rec.duration_s:
        removal_s = None
    return stretch_starts(src, out), removal_s


def _relative_message(msg: str, reg) -> str:
    """A warning with the study folder's absolute path taken out (privacy)."""
    root = str(reg.root)
    return msg.replace(root + os.sep, "").replace(root, ".")


def is_cached(patient_id: str, *, registry=None, params: PipelineParams | None = None,
              sensors_dir: str | os.PathLike | None = None,
              recording_sha256: str | None = None) -> bool:
    """Whether :func:`process` would read this patient's result from the cache (the key
    of the current inputs, parameters and code is there); costs one hash of the file,
    unless the caller gives it (``recording_sha256``, :func:`eits.fsutil.file_sha256` of
    the recording, taken just before)."""
    check_id(patient_id, "patient")
    reg = registry or load_registry()
    entry = reg.patient(patient_id)
    sensors_dir = Path(sensors_dir) if sensors_dir else reg.sensors_dir
    p = (params or PipelineParams()).for_patient(entry)
    key = cache_key(entry, reg, p, sensors_dir=sensors_dir,
                    recording_sha256=recording_sha256 or fsutil.file_sha256(entry.recording))
    return _intact(reg.interim_dir / patient_id, key)


def _intact(folder: Path, key: str, *, warn: bool = False) -> bool:
    """Whether the cached result ``key`` is complete and unchanged since it was written:
    each of its files is in the folder's manifest (group ``cache:<key>``) with its
    content's SHA-256. A result edited after it was written is never used: with ``warn``
    a warning says so (it is then computed again)."""
    if not (folder / f"{key}.json").exists():
        return False
    bad = [n for n in KEY_FILES if not fsutil.is_owned(folder / f"{key}.{n}",
                                                        group=f"cache:{key}")]
    if bad and warn:
        warnings.warn(f"the cached result {key} in {folder.name}/ was changed after it was "
                      f"written ({', '.join(f'{key}.{n}' for n in bad)}: SHA-256 differs "
                      "from the manifest); it is computed again", stacklevel=3)
    return not bad


def result(patient_id: str, key: str = "", registry: str | os.PathLike = "") -> Processed:
    """What a report page shows: the stored result ``key`` of the patient (``eits report``
    computes it before the pages start and passes its key and the registry's path), or,
    with no key (a notebook opened by hand), the patient processed now (or read from the
    cache). ``registry``: the registry's path (empty: the default,
    :func:`eits.config.load_registry`). The registry is kept as ``registry`` of the
    result, for the page's other reads."""
    reg = load_registry(registry or None, check_files=bool(not key))
    res = load(patient_id, key, registry=reg) if key else process(patient_id, registry=reg)
    res.registry = reg
    return res


def load(patient_id: str, key: str, *, registry=None) -> Processed:
    """The cached result ``key`` of a patient (what every report page reads).

    Raises FileNotFoundError naming the key when it is not in the cache (the report run
    computes it first; an interactive notebook calls :func:`process` instead).
    """
    check_id(patient_id, "patient")
    reg = registry or load_registry(check_files=False)
    entry = reg.patient(patient_id)
    folder = reg.interim_dir / patient_id
    if not (folder / f"{key}.json").exists():
        raise FileNotFoundError(f"no cached result {key} for patient {patient_id} in "
                                f"{reg.relative(folder)}; run `eits report {patient_id}`")
    if not _intact(folder, key):
        raise RuntimeError(f"the cached result {key} of patient {patient_id} in "
                           f"{reg.relative(folder)} was changed after it was written (its "
                           f"SHA-256 differs from the manifest); run `eits report "
                           f"{patient_id}` to compute it again")
    out = _load(folder, key, entry)
    out.interim_dir = folder
    return out


# --------------------------------------------------------------------------- cache files
def _save(folder: Path, interim_root: Path, key: str, res: Processed) -> None:
    folder.mkdir(parents=True, exist_ok=True)
    group = f"cache:{key}"
    tables = {"epochs": res.epochs, "periods": res.periods, "model": res.model_table,
              "gaps": res.gaps, "skipped": res.skipped_blocks}
    for name, df in tables.items():
        with fsutil.atomic_path(folder / f"{key}.{name}.parquet", owned=group) as tmp:
            df.to_parquet(tmp)
    with fsutil.atomic_path(folder / f"{key}.arrays.npz", owned=group) as tmp:
        with open(tmp, "wb") as f:
            np.savez(f, **res.arrays)
    meta = {"key": key, "code": res.code, "calibration": res.calibration.to_toml(),
            "alignment": res.alignment,
            "qc": res.qc, "warnings": res.warnings, "timings_s": res.timings_s,
            "inputs": res.inputs, "params": res.params,
            "epoch_s": epoch_length(res.epochs)}
    _write_review(folder / REVIEW_FILE, res)
    # the .json is written last: its presence means the key's files are complete
    fsutil.write_text(folder / f"{key}.json", json.dumps(meta, default=_json_default, indent=1),
                      owned=group)
    # earlier keys' results: only the files the manifest lists as written for them
    # (and unchanged since), never by name
    others = {e["group"] for e in fsutil.owned_files(folder).values()
              if str(e.get("group", "")).startswith("cache:") and e["group"] != group}
    if others:
        fsutil.remove_owned(folder, interim_root, groups=others)


def _write_review(path: Path, res: Processed) -> None:
    """Write the periods for review unless a person edited the file since we wrote it.

    The file is rewritten only while the folder's manifest says the toolkit wrote it and
    its content is unchanged; an edited file is left alone (a warning says where the new
    one is), and a file the toolkit never wrote there is never touched.
    """
    if path.exists() or path.is_symlink():
        if not fsutil.is_owned(path, group="review"):
            if REVIEW_FILE in fsutil.owned_files(path.parent):  # ours once, edited since
                res.warnings.append(
                    f"{path.name} was edited after it was written; it is kept. Copy it "
                    "outside data/interim and set the registry's periods_file to use it")
            return
    with fsutil.atomic_path(path, owned="review") as tmp:
        write_periods(res.periods, tmp)


def _json_default(x):
    if isinstance(x, np.generic):
        return x.item()
    if isinstance(x, np.ndarray | tuple):
        return list(x)
    return str(x)


class StoredArrays(Mapping):
    """A stored result's reduced arrays (``<key>.arrays.npz``), each read from the file when
    first asked for: a page that draws none of them (posture, the drift page but for the
    first sample's time) holds none (their size grows with the hours recorded)."""

    def __init__(self, path: Path):
        self.path = Path(path)
        with np.load(self.path) as z:
            self._names = list(z.files)
        self._read: dict[str, np.ndarray] = {}

    def __getitem__(self, name: str) -> np.ndarray:
        if name not in self._read:
            if name not in self._names:
                raise KeyError(name)
            with np.load(self.path) as z:
                self._read[name] = z[name]
        return self._read[name]

    def __iter__(self):
        return iter(self._names)

    def __len__(self) -> int:
        return len(self._names)


def _load(folder: Path, key: str, entry: PatientEntry) -> Processed:
    meta = json.loads((folder / f"{key}.json").read_text())
    arrays = StoredArrays(folder / f"{key}.arrays.npz")
    epochs = pd.read_parquet(folder / f"{key}.epochs.parquet")
    epochs.attrs["epoch_s"] = float(meta["epoch_s"])  # written with every result
    return Processed(
        patient=entry.on_device_clock(float(epochs["t_s"].iloc[0])), key=key, epochs=epochs,
        periods=pd.read_parquet(folder / f"{key}.periods.parquet"),
        model_table=pd.read_parquet(folder / f"{key}.model.parquet"),
        calibration=SensorCalibration.from_toml(meta["calibration"]),
        alignment=meta["alignment"], qc=meta["qc"],
        gaps=pd.read_parquet(folder / f"{key}.gaps.parquet"),
        skipped_blocks=pd.read_parquet(folder / f"{key}.skipped.parquet"), arrays=arrays,
        warnings=meta["warnings"], timings_s=meta["timings_s"], inputs=meta["inputs"],
        params=meta["params"], from_cache=True, code=meta.get("code"),
    )
