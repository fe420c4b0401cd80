"""The one chain from still periods to head orientation: fit drift -> correct -> orient.

:func:`orient` is the only place that runs this sequence; the pipeline
(:func:`eits.pipeline.process`), the model comparison and the bench scores
(:mod:`eits.compare`) and the benchmarks call it with the run's
:class:`~eits.params.PipelineParams`, so a non-default drift, stationary or orientation
parameter reaches every one of them. A recording in chunks (:class:`eits.chunks.Chunks`,
e.g. on disk) goes through the same chain a chunk at a time: the model fitted from its
periods, each chunk's rate corrected as the estimator reads it, the orientation into a
file.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd

from eits import drift
from eits.chunks import Chunks
from eits.io import Recording
from eits.ondisk import NpyFile, chunk_bounds
from eits.orientation.offline import turn_heading
from eits.params import PipelineParams


@dataclass
class Oriented:
    """Result of :func:`orient`.

    Attributes
    ----------
    q : ndarray float32 (N, 4), or NpyFile
        Orientation, scalar first, rotating the recording's frame into the reference frame
        (the file ``out`` when :func:`orient` wrote it there).
    model : DriftModel
        The fitted bias model.
    gyr_dps : ndarray float32 (N, 3) or None
        The drift-corrected rate (None when corrected in place into the recording; the
        recording's own array, not a copy, for a model with nothing to subtract).
    bias_dps : ndarray float32 (N, 3) or None
        The bias series, when asked for (``keep_bias``).
    """

    q: np.ndarray
    model: drift.DriftModel
    gyr_dps: np.ndarray | None = None
    bias_dps: np.ndarray | None = None


def orientation(acc_g: np.ndarray, gyr_dps: np.ndarray, t_s: np.ndarray, segments,
                params: PipelineParams) -> np.ndarray:
    """Orientation (float32 quaternions) by the run's method (``params.orientation``)."""
    if params.orientation == "offline":
        from eits.orientation import offline_orientation

        return offline_orientation(acc_g, gyr_dps, t_s, segments, params.offline,
                                   out_dtype=np.float32)
    from eits.orientation.madgwick import madgwick_recording

    return madgwick_recording(acc_g, gyr_dps, t_s, segments, params.beta, out_dtype=np.float32)


def reference_heading(q, window: tuple[int, int] | None, chunk_samples: int | None = None):
    """Turn the reference frame about its vertical so the heading is 0 over ``window``.

    Without a magnetometer the heading of the reference frame is wherever the filter
    started (for a recording that starts on a table: the table's). Referenced to the bed
    calibration (supine, head straight: ``window`` = its samples) the thesis form's
    directions mean the same on every recording. The mean heading over the window is the
    circular mean of the twist ``2 atan2(q_z, q_w)``; ``q`` becomes ``Rz(-h) q``, in
    place; ``q`` may be an :class:`eits.ondisk.NpyFile` (turned ``chunk_samples`` rows at a
    time). Returns ``q``.
    """
    if window is None or window[1] <= window[0]:
        return q
    if isinstance(q, NpyFile):
        w = q.read(int(window[0]), int(window[1])).astype(np.float64)
    else:
        w = q[int(window[0]):int(window[1])].astype(np.float64)
    h = np.angle(np.mean(np.exp(1j * 2 * np.arctan2(w[:, 3], w[:, 0]))))
    if not isinstance(q, NpyFile):
        turn_heading(q, -h)  # (cos(h/2), 0, 0, -sin(h/2)) * q, compiled, in place
        return q
    for k0, k1 in chunk_bounds(0, len(q), chunk_samples):
        with q.window(k0, k1) as part:
            turn_heading(part, -h)
    return q


def orient(rec: Recording | Chunks, periods: pd.DataFrame,
           params: PipelineParams | None = None, *, model: str | None = None,
           inplace: bool = False, keep_bias: bool = False,
           fit_on: Recording | Chunks | None = None,
           heading_window: tuple[int, int] | None = None,
           fits: pd.DataFrame | None = None, out: NpyFile | None = None) -> Oriented:
    """Fit the bias ``model`` (default ``params.drift_model``) on ``periods``, correct the
    gyroscope and estimate the orientation.

    Parameters
    ----------
    rec : Recording or Chunks
        Calibrated recording (head frame for patients, sensor frame for the bench). A
        :class:`~eits.chunks.Chunks` (an ``OnDisk`` recording, say) is oriented into
        ``out``, a chunk at a time.
    periods : DataFrame
        The still periods, as :func:`eits.stationary.detect` returns them (or a reviewed
        file): the drift model takes them as given.
    inplace : bool
        Correct ``rec.gyr_dps`` in place (saves a copy of the 24 h rate; a Chunks: its
        writable chunks).
    keep_bias : bool
        Also return the bias series (not with ``inplace`` or ``out``).
    fit_on : Recording or Chunks, optional
        Fit the model on this recording (``rec`` is then its first part: the bench's
        out-of-sample scoring orients only up to the fold's last period).
    heading_window : (start, stop) sample indices, optional
        The bed calibration: the orientation's heading is 0 there
        (:func:`reference_heading`).
    fits : DataFrame, optional
        :func:`eits.drift.period_fits` of ``periods`` (on ``fit_on`` if given), when
        several models are fitted on the same periods.
    out : NpyFile, optional
        Estimate the orientation into this ``.npy`` file of shape ``(N, 4)``, chunk by
        chunk (``params.chunk``, else the Chunks' own chunk size; the offline estimator),
        instead of into memory; ``Oriented.q`` is then ``out``. Without ``inplace`` the
        estimator's reads are drift-corrected on the fly
        (:func:`eits.drift.corrected_read`): no corrected copy of the rate exists and the
        source stays uncorrected. Needed for a Chunks.
    """
    p = params or PipelineParams()
    m = drift.fit(model or p.drift_model, rec if fit_on is None else fit_on, periods, p.drift,
                  fits=fits)
    if isinstance(rec, Chunks) and out is None:
        raise ValueError("orient: a recording in chunks is oriented into a file: give out "
                         "(an NpyFile of shape (N, 4))")
    if out is not None:
        if keep_bias:
            raise ValueError("orient: no bias series (keep_bias) with the orientation on "
                             "disk (out)")
        src = drift.as_chunks(rec)
        if inplace:
            drift.correct(rec, m, inplace=True)
        read = src.read if inplace else drift.corrected_read(src, m)
        return Oriented(q=_orient_chunked(src, read, p, out, heading_window), model=m)
    if inplace:
        drift.correct(rec, m, inplace=True)
        q = orientation(rec.acc_g, rec.gyr_dps, rec.t_s, rec.segments, p)
        return Oriented(q=reference_heading(q, heading_window), model=m)
    if not keep_bias and drift.is_zero(m):  # nothing to subtract: orient the rate as it is
        q = reference_heading(orientation(rec.acc_g, rec.gyr_dps, rec.t_s, rec.segments, p),
                              heading_window)
        return Oriented(q=q, model=m, gyr_dps=rec.gyr_dps)
    gyr, bias = drift.apply(rec, m) if keep_bias else (drift.corrected_rate(rec, m), None)
    q = reference_heading(orientation(rec.acc_g, gyr, rec.t_s, rec.segments, p), heading_window)
    return Oriented(q=q, model=m, gyr_dps=gyr, bias_dps=bias)


def _orient_chunked(src: Chunks, read, p: PipelineParams, out: NpyFile,
                    heading_window: tuple[int, int] | None) -> NpyFile:
    """The run's orientation (``p.orientation``) of ``src`` (its samples by ``read(k0,
    k1)``) into ``out``, ``p.chunk`` (else ``src.chunk_samples``) at a time, its state
    carried, referenced to ``heading_window`` (the same quaternions as
    :func:`orientation` and :func:`reference_heading` in memory)."""
    n = src.n_samples
    if out.shape != (n, 4):
        raise ValueError(f"{out.path}: shape {out.shape}, expected ({n}, 4)")
    chunk = p.chunk.samples(src.fs_hz) or src.chunk_samples
    if p.orientation == "offline":
        from eits.orientation.offline import offline_chunked

        offline_chunked(read, n, out, src.meta.segments, p.offline, chunk_samples=chunk)
    else:
        from eits.orientation.adapters import madgwick_chunked

        madgwick_chunked(read, n, out, src.meta.segments, p.beta, chunk_samples=chunk)
    return reference_heading(out, heading_window, chunk)
