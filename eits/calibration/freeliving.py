"""Accelerometer calibration from the recording itself (free-living sphere fit).

When the sensor's cube recording holds too few still poses for an accelerometer fit (the
thesis protocol turns the cube about three axes and rests it in three poses; the
calibration then has ``acc_method == "none"`` with identity offset and gain), the
patient's own recording can calibrate the accelerometer: over 24 h the sensor is still in
many orientations, and while it is still it measures gravity alone, ``|f| = 1 g``. This is
the autocalibration of van Hees et al. (2014, doi:10.1152/japplphysiol.00421.2014), as in
GGIR (``g.calibrate``).

Model (per axis ``k``; the model of :mod:`eits.calibration.model` plus an optional
temperature term)::

    a_k = g_k f_k + o_k + b_k (T - T_ref)                                   (FL1)
    f_k = (a_k - o_k - b_k (T - T_ref)) / g_k                               (FL2)

with ``a`` the measured mean acceleration of a still window (g), ``f`` the true specific
force (gravity, ``|f| = 1 g``), ``o`` the offset (g), ``g`` the gain (1), ``b`` the
temperature coefficient (g/degC), ``T`` the window's temperature and ``T_ref`` the
weighted mean temperature of the windows used.

Estimation (closest-point iteration, van Hees et al. 2014):

1. Still windows: the recording is cut into ``window_s`` windows (10 s, GGIR); a window
   is used when every axis' standard deviation is below ``max_sd_g`` (13 mg, GGIR), its
   mean magnitude is within ``max_norm_dev_g`` of 1 g, it does not straddle a gap and (when
   still periods are given) it lies inside one of them. Its mean ``a_i`` and temperature
   ``T_i`` are the data.
2. Sphere coverage (``sphere_rule``): with "range" (default) every axis' component of the
   unit directions ``u_i = a_i / |a_i|`` must span at least ``min_axis_range``
   (``max_i u_ik - min_i u_ik``); with "ggir" it must reach beyond ``+-sphere_g`` on every
   axis (GGIR's ``spherecrit`` 0.3). The default departs from GGIR because a head's still
   poses never turn the top of the head down: on simulated 24 h days the sensor's y axis
   sees [-0.2, +1.0] (sitting up), GGIR's rule refuses every day, while the regression of
   step 3 needs a spread of ``p_k``, not both signs, and the fit with the "range" rule comes
   within 0.03 mg of the true offsets (``benchmarks/bench_clinical.py``). Otherwise the fit
   is refused (``ok`` False, ``reason`` names the axes and the range seen). An axis never
   turned towards gravity has its offset enter ``|a|`` only to second order: it is not
   observable.
3. Iteration ``j``: ``f_i = (FL2)`` with the current values, the closest point on the unit
   sphere ``p_i = f_i / |f_i|``; per axis a weighted least-squares regression of the
   measured ``a_ik`` on ``[1, p_ik, T_i - T_ref]`` gives ``o_k, g_k, b_k`` (FL1); the
   weights are ``w_i = min(1 / ||f_i| - 1|, 1 / weight_cap_g)`` (GGIR), which makes the fit
   robust to windows that are not gravity alone. Repeat until no value changes by more
   than ``tolerance`` (or ``max_iterations``).
3b. Refinement: the closest-point iteration converges linearly and slowly when the poses
   cover the sphere unevenly (a head's day: 1000 iterations still leave ~1 mg). It
   minimises ``S = sum_i w_i (|f_i| - 1)^2``; with the weights held, ``S`` is minimised
   directly by Levenberg-Marquardt (:func:`scipy.optimize.least_squares`) over ``o, g, b``,
   the weights renewed from the result, and this repeated (at most ``refine_rounds``)
   until no value changes by more than ``tolerance``. Standard errors then come from the
   Jacobian ``J`` at the solution, ``cov = s^2 (J^T J)^-1``, ``s^2 = S / (n - m)``.
4. Temperature term per axis (``temperature="auto"``): used when the windows' temperature
   span (5th to 95th percentile) is at least ``min_temp_span_c`` and the temperature is not
   confounded with the pose on that axis: the variance inflation factor of ``T - T_ref``
   against ``[1, p_k]``, ``VIF = 1 / (1 - R^2)``, is at most ``max_temp_vif`` (a sensor on
   a cold table face down, then on a warm head face up, would otherwise trade offset for
   temperature coefficient).
5. Residuals: rms of ``|a_i| - 1`` before and ``|f_i| - 1`` after, mg. A fit whose residual
   after exceeds ``max_residual_mg`` is refused.

Use (:func:`acc_from_recording`): a :class:`FreeLivingFit` with ``ok``, ``reason``, the
values, the pose spread and the residuals; :meth:`FreeLivingFit.apply` corrects a
recording (FL2, including the temperature terms); :meth:`FreeLivingFit.calibration` gives a
:class:`~eits.calibration.model.SensorCalibration` with the accelerometer values replaced
(the temperature terms have no place there: that file is exact at ``T_ref``). When the cube
calibration does have accelerometer values, :func:`compare_with` says where the recording's
fit disagrees with them by more than their spreads. :func:`calibrate_from_recording` is the
pipeline's use of all this in one call (fit and apply when the cube gave no accelerometer
values, warn when refused; else compare and warn). Each takes a recording in chunks
(:class:`eits.chunks.Chunks`) as well: the windows' statistics over chunks whose edges are
windows' edges (:func:`window_sweep`: the whole run's windows), the correction per chunk in
place, its temperature from the whole blocks table.

Measured (``tests/test_freeliving.py``, ``benchmarks/bench_clinical.py``): on a simulated 1-2 h
bench recording held in random orientations the offsets come within 0.02 mg of the truth and
the gains within 5e-5; on simulated 24 h patient days (3 seeds) within 0.03 mg and 2e-4, in
about 1.2 s; on 8 h days the sensor's y axis (the top of the head) is never still with more
than +-0.25 g along it, and the fit is refused.

Size: one method (van Hees et al. 2014) with its documented equations, the coverage
rules and the pipeline's single call.
"""

from __future__ import annotations

import dataclasses
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from eits import _strict
from eits._numeric import window_stats
from eits.calibration.cube import distinct_directions
from eits.calibration.model import SensorCalibration, labelled, writable_chunks
from eits.calibration.validate import CalibrationWarning, UncalibratedWarning
from eits.chunks import Chunks, InMemory
from eits.io import Recording

AXES = "xyz"


@dataclass(frozen=True)
class FreeLivingParams:
    """Parameters of :func:`acc_from_recording` (equations in the module docstring).

    Attributes
    ----------
    window_s : float, default 10
        Length of the still windows, s (GGIR: 10 s).
    max_sd_g : float, default 0.013
        Largest standard deviation of every axis in a still window, g (GGIR: 13 mg).
    max_norm_dev_g : float, default 0.3
        Largest distance of a window's mean magnitude from 1 g, g (a window far from 1 g
        is not gravity alone, or the sensor is grossly off).
    sphere_rule : str, default "range"
        Coverage needed (module docstring, step 2): "range" (a span of
        ``min_axis_range`` per axis) or "ggir" (both signs beyond ``sphere_g``).
    sphere_g : float, default 0.3
        With ``sphere_rule`` "ggir": every axis must see unit gravity components beyond
        +this and below -this (GGIR's ``spherecrit``).
    min_axis_range : float, default 0.8
        With ``sphere_rule`` "range": smallest span of every axis' unit gravity component
        (GGIR's rule implies 0.6 with both signs; a one-sided span needs more).
    min_windows : int, default 10
        Fewest still windows for a fit.
    pose_separation_deg : float, default 30
        Two windows are distinct poses when their gravity directions differ by more, deg
        (reported as ``n_poses``).
    temperature : str, default "auto"
        Temperature term per axis: "auto" (rule of the module docstring, step 4), "off".
    min_temp_span_c : float, default 2.0
        Smallest temperature span (5th to 95th percentile of the windows) for a
        temperature term, degC.
    max_temp_vif : float, default 5.0
        Largest variance inflation factor of the temperature against the pose for a
        temperature term on an axis.
    temp_smooth_s : float, default 120
        Moving average of the block temperature (stored in 0.29 degC steps), s.
    weight_cap_g : float, default 0.01
        Weights are ``min(1 / residual, 1 / weight_cap_g)``, g (GGIR: 0.01).
    max_iterations : int, default 100
        Closest-point iterations before the refinement (GGIR runs up to 1000 without one).
    refine_rounds : int, default 10
        Rounds of the refinement (step 3b); 0 turns it off.
    tolerance : float, default 1e-10
        Convergence: largest change of any value between iterations.
    max_residual_mg : float, default 10
        A fit whose rms residual after calibration exceeds this is refused, mg (GGIR calls
        a calibration error above 10 mg poor).
    """

    window_s: float = 10.0
    max_sd_g: float = 0.013
    max_norm_dev_g: float = 0.3
    sphere_rule: str = "range"
    sphere_g: float = 0.3
    min_axis_range: float = 0.8
    min_windows: int = 10
    pose_separation_deg: float = 30.0
    temperature: str = "auto"
    min_temp_span_c: float = 2.0
    max_temp_vif: float = 5.0
    temp_smooth_s: float = 120.0
    weight_cap_g: float = 0.01
    max_iterations: int = 100
    refine_rounds: int = 10
    tolerance: float = 1e-10
    max_residual_mg: float = 10.0

    def __post_init__(self):
        if self.sphere_rule not in ("ggir", "range"):
            raise ValueError(f"FreeLivingParams.sphere_rule = {self.sphere_rule!r}: expected "
                             '"ggir" or "range"')
        if self.temperature not in ("auto", "off"):
            raise ValueError(f"FreeLivingParams.temperature = {self.temperature!r}: expected "
                             '"auto" or "off"')
        for name in ("window_s", "max_sd_g", "weight_cap_g", "tolerance"):
            if not getattr(self, name) > 0:
                raise ValueError(f"FreeLivingParams.{name} = {getattr(self, name)!r}: must be > 0")

    @classmethod
    def from_dict(cls, d: dict) -> FreeLivingParams:
        """Build from a mapping; an unknown key raises KeyError naming it."""
        return _strict.from_dict(cls, d)


@dataclass
class FreeLivingFit:
    """Result of :func:`acc_from_recording`.

    Values are in the units of the recording that was fitted; when that recording had a
    calibration applied already (``applied``), :attr:`raw_offset_g` and :attr:`raw_gain`
    give the equivalent values for the raw samples.

    Attributes
    ----------
    ok : bool
        The fit is usable; else ``reason`` says why (and the values are identity).
    reason : str
    offset_g, gain, temp_coeff_g_per_c : ndarray (3,)
        ``o``, ``g``, ``b`` of (FL1); ``b`` is 0 on axes without a temperature term.
    offset_se_g, gain_se, temp_coeff_se_g_per_c : ndarray (3,)
        Standard errors from the final regression.
    temp_ref_c : float
    temp_axes : tuple of bool
        Axes with a temperature term.
    temp_span_c : float
        5th to 95th percentile of the windows' temperature, degC.
    temp_vif : ndarray (3,)
        Variance inflation factor of the temperature against the pose, per axis.
    n_windows, n_poses : int
        Still windows used; distinct poses among them (``pose_separation_deg``).
    axis_min, axis_max : ndarray (3,)
        Per axis the smallest and largest component of the unit gravity direction.
    residual_mg_before, residual_mg_after : float
        Rms of ``|a| - 1`` before and ``|f| - 1`` after, mg.
    iterations : int
    temp_smooth_s : float
        Smoothing of the block temperature the fit used (and :meth:`apply` uses), s.
    windows : DataFrame
        The windows used: ``t_s`` (middle), ``ax, ay, az`` (mean, g), ``temp_c``,
        ``weight`` (final), ``residual_mg`` (after).
    applied_offset_g, applied_gain : ndarray (3,)
        The calibration applied to the recording before the fit (zeros and ones: raw).
    warnings : list of str
    """

    ok: bool
    reason: str = ""
    offset_g: np.ndarray = field(default_factory=lambda: np.zeros(3))
    gain: np.ndarray = field(default_factory=lambda: np.ones(3))
    temp_coeff_g_per_c: np.ndarray = field(default_factory=lambda: np.zeros(3))
    offset_se_g: np.ndarray = field(default_factory=lambda: np.zeros(3))
    gain_se: np.ndarray = field(default_factory=lambda: np.zeros(3))
    temp_coeff_se_g_per_c: np.ndarray = field(default_factory=lambda: np.zeros(3))
    temp_ref_c: float = float("nan")
    temp_axes: tuple = (False, False, False)
    temp_span_c: float = 0.0
    temp_vif: np.ndarray = field(default_factory=lambda: np.full(3, np.nan))
    n_windows: int = 0
    n_poses: int = 0
    axis_min: np.ndarray = field(default_factory=lambda: np.full(3, np.nan))
    axis_max: np.ndarray = field(default_factory=lambda: np.full(3, np.nan))
    residual_mg_before: float = float("nan")
    residual_mg_after: float = float("nan")
    iterations: int = 0
    windows: pd.DataFrame = field(default_factory=pd.DataFrame)
    applied_offset_g: np.ndarray = field(default_factory=lambda: np.zeros(3))
    applied_gain: np.ndarray = field(default_factory=lambda: np.ones(3))
    warnings: list = field(default_factory=list)
    temp_smooth_s: float = 120.0

    @property
    def raw_offset_g(self) -> np.ndarray:
        """Offset for the raw samples: ``o_applied + g_applied o`` (the two corrections
        composed)."""
        return self.applied_offset_g + self.applied_gain * self.offset_g

    @property
    def raw_gain(self) -> np.ndarray:
        """Gain for the raw samples: ``g_applied g``."""
        return self.applied_gain * self.gain

    @property
    def method(self) -> str:
        """One line for the calibration's ``acc_method``."""
        temp = "".join(a for a, t in zip(AXES, self.temp_axes, strict=True) if t)
        return (f"free-living sphere fit |a| = 1 g (van Hees et al. 2014) over {self.n_windows} "
                f"still windows of the recording, {self.n_poses} poses"
                + (f", temperature term on {temp}" if temp else ""))

    def summary(self) -> dict:
        """Plain values for a report or summary.json (mg, 1, mg/degC)."""
        def r(v, k=3):
            return [round(float(x), k) for x in v]

        return {
            "ok": self.ok, "reason": self.reason, "offset_mg": r(1000 * self.offset_g),
            "offset_se_mg": r(1000 * self.offset_se_g), "gain": r(self.gain, 5),
            "gain_se": r(self.gain_se, 5),
            "temp_coeff_mg_per_c": r(1000 * self.temp_coeff_g_per_c),
            "temp_axes": [a for a, t in zip(AXES, self.temp_axes, strict=True) if t],
            "temp_ref_c": round(float(self.temp_ref_c), 2),
            "temp_span_c": round(float(self.temp_span_c), 2),
            "n_windows": int(self.n_windows), "n_poses": int(self.n_poses),
            "axis_min": r(self.axis_min), "axis_max": r(self.axis_max),
            "residual_mg_before": round(float(self.residual_mg_before), 3),
            "residual_mg_after": round(float(self.residual_mg_after), 3),
            "iterations": int(self.iterations), "warnings": list(self.warnings),
        }

    def apply(self, recording: Recording | Chunks, *,
              inplace: bool = False) -> Recording | Chunks:
        """The recording with the accelerometer corrected by (FL2), temperature terms
        included (the gyroscope is untouched). A :class:`~eits.chunks.Chunks` is corrected
        in place chunk by chunk (``inplace`` must be given) and returned; the temperature
        of each sample comes from the whole blocks table (a chunk's blocks are clipped, and
        the moving average over them would differ at its edges).

        Raises
        ------
        ValueError
            The fit was refused (``ok`` False): its reason and what the pipeline does then;
            or a Chunks without ``inplace``.
        """
        meta = recording.meta if isinstance(recording, Chunks) else recording
        if not self.ok:
            raise ValueError(f"{meta.source or 'recording'}: the free-living accelerometer "
                             f"fit was refused ({self.reason}); keep the accelerometer "
                             "uncalibrated (and say so) instead of applying it")
        src = writable_chunks(recording, inplace, "corrected", ("acc_g",))
        whole = src.meta  # the temperature's knots once, from the whole blocks table
        knots = (whole.block_mid(), whole.block_temp_c(self.temp_smooth_s)) \
            if any(self.temp_axes) else None
        for k0, chunk in src.chunks(writable=True):
            self._correct(chunk.acc_g, k0, knots)
        return labelled(recording, src, "accelerometer free-living fit")

    def _correct(self, acc: np.ndarray, k0: int, knots) -> None:
        """(FL2) in place on ``acc``, the samples ``k0:k0 + len(acc)``, in steps of 2^20
        rows (no chunk-sized temporaries; float32 as numpy's operators); ``knots`` the
        blocks' middles and temperatures (:meth:`Recording.temp_c`'s), or None."""
        from eits._numeric import interp_sorted

        step = 1 << 20
        off = np.asarray(self.offset_g, np.float32)
        gain = np.asarray(self.gain, np.float32)
        b = np.asarray(self.temp_coeff_g_per_c, np.float32)
        for c0 in range(0, acc.shape[0], step):
            x = acc[c0:c0 + step]
            x -= off
            if knots is not None:  # Recording.temp_c at these samples
                temp = np.empty(len(x), np.float32)
                interp_sorted(np.arange(k0 + c0, k0 + c0 + len(x), dtype=np.float64), *knots,
                              temp, False)
                x -= (temp[:, None] - np.float32(self.temp_ref_c)) * b
            x /= gain

    def calibration(self, base: SensorCalibration) -> SensorCalibration:
        """``base`` with its accelerometer values replaced by this fit's (raw units,
        :attr:`raw_offset_g`, :attr:`raw_gain`); the temperature terms are not stored
        (the values hold at ``temp_ref_c``) and the residuals go under
        ``acc_freeliving_*``. Raises ValueError when the fit was refused."""
        if not self.ok:
            raise ValueError(f"the free-living accelerometer fit was refused ({self.reason})")
        res = dict(base.residuals)
        # a value that is not a finite number (no temperature: temp_ref_c NaN) is left out:
        # a calibration holds finite numbers only (eits.calibration.validate)
        res.update({f"acc_freeliving_{k}": v for k, v in self.summary().items()
                    if k not in ("ok", "reason", "warnings") and _finite_value(v)})
        return dataclasses.replace(
            base, acc_offset_g=tuple(float(v) for v in self.raw_offset_g),
            acc_gain=tuple(float(v) for v in self.raw_gain),
            acc_offset_spread_g=tuple(float(v) for v in self.applied_gain * self.offset_se_g),
            acc_gain_spread=tuple(float(v) for v in self.applied_gain * self.gain_se),
            acc_method=self.method, residuals=res)


def _finite_value(v) -> bool:
    """Whether ``v`` (a number, or a list of them) holds only finite numbers."""
    try:
        return bool(np.isfinite(np.asarray(v, dtype=float)).all())
    except (TypeError, ValueError):
        return False


# =========================================================================== windows
def still_windows(recording: Recording | Chunks, periods: pd.DataFrame | None = None,
                  params: FreeLivingParams | None = None) -> pd.DataFrame:
    """The still windows of step 1 (module docstring): ``start`` (sample), ``t_s``
    (middle), ``ax, ay, az`` (mean, g), ``sd_g`` (largest axis standard deviation),
    ``temp_c``; only the windows that pass the criteria. A :class:`~eits.chunks.Chunks`
    is swept chunk by chunk (:func:`window_sweep`)."""
    p = params or FreeLivingParams()
    src = _as_chunks(recording)
    w = max(2, int(round(p.window_s * src.fs_hz)))
    return _windows_table(src.meta, periods, p, w, *window_sweep(src, w))


def _as_chunks(recording: Recording | Chunks) -> Chunks:
    """A Chunks as it is; a Recording as one chunk (its whole arrays, no copy)."""
    if isinstance(recording, Chunks):
        return recording
    return InMemory(recording, max(1, recording.n_samples))


def window_sweep(src: Chunks, w: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The accelerometer's windows of ``w`` samples from sample 0 (the incomplete last one
    dropped): mean and standard deviation per axis (``window_stats``) and the time at each
    window's middle, over chunks whose edges fall on windows' edges, so every window is the
    whole run's. The time at the (fractional) middle sample ``m`` is ``np.interp`` between
    the samples ``floor(m)`` and ``floor(m) + 1`` (clipped to the last sample): those
    samples' times are gathered chunk by chunk and interpolated once, as over the whole."""
    n = src.n_samples
    nw = n // w
    mid = np.arange(nw, dtype=np.int64) * w + w / 2.0
    knots = np.unique(np.clip(np.r_[np.floor(mid), np.floor(mid) + 1], 0,
                              max(0, n - 1)).astype(np.int64))
    t_knots = np.empty(len(knots))
    means, sds = [np.zeros((0, 3))], [np.zeros((0, 3))]
    for k0, chunk in src.chunks(align=w):
        mean, sd = window_stats(chunk.acc_g, w)
        means.append(mean)
        sds.append(sd)
        a, b = np.searchsorted(knots, [k0, k0 + chunk.n_samples])
        t_knots[a:b] = chunk.t_s[knots[a:b] - k0]
    t_mid = np.interp(mid, knots, t_knots) if nw else np.zeros(0)
    return np.concatenate(means), np.concatenate(sds), t_mid


def _windows_table(recording: Recording, periods: pd.DataFrame | None, p: FreeLivingParams,
                   w: int, mean: np.ndarray, sd: np.ndarray, t_mid: np.ndarray) -> pd.DataFrame:
    """:func:`still_windows` from the windows' statistics (:func:`window_sweep` over ``w``
    samples): only the block table and the QC are read from ``recording``."""
    n = len(mean)
    start = np.arange(n, dtype=np.int64) * w
    norm = np.linalg.norm(mean, axis=1)
    keep = (sd.max(axis=1) < p.max_sd_g) & (np.abs(norm - 1.0) < p.max_norm_dev_g)
    for g in recording.qc.get("gaps", pd.DataFrame()).itertuples():
        k = int(g.after_sample) // w  # windows straddling a gap are not still
        keep[max(0, k - 1):k + 1] = False
    if periods is not None:
        inside = np.zeros(n, dtype=bool)
        for a, b in zip(periods["start"].to_numpy(np.int64), periods["stop"].to_numpy(np.int64),
                        strict=True):
            k0, k1 = -(-a // w), b // w  # windows wholly inside [a, b)
            inside[k0:max(k0, k1)] = True
        keep &= inside
    mid = start + w / 2.0
    temp = np.interp(mid, recording.block_mid(), recording.block_temp_c(p.temp_smooth_s))
    return pd.DataFrame({"start": start[keep], "t_s": t_mid[keep], "ax": mean[keep, 0],
                         "ay": mean[keep, 1], "az": mean[keep, 2], "sd_g": sd[keep].max(axis=1),
                         "temp_c": temp[keep]})


def _wls(x: np.ndarray, y: np.ndarray, w: np.ndarray):
    """Weighted least squares: coefficients and their standard errors."""
    sw = np.sqrt(w)[:, None]
    coef = np.linalg.lstsq(x * sw, y * sw[:, 0], rcond=None)[0]
    r = y - x @ coef
    dof = max(1, len(y) - x.shape[1])
    s2 = float((w * r * r).sum() / w.sum() * len(y) / dof)
    cov = s2 * np.linalg.pinv((x * (w / w.mean())[:, None]).T @ x)
    return coef, np.sqrt(np.clip(np.diag(cov), 0, None))


def _vif(target: np.ndarray, dt: np.ndarray, w: np.ndarray) -> float:
    """Variance inflation factor of ``dt`` against ``[1, target]`` (weighted)."""
    x = np.column_stack([np.ones(len(dt)), target])
    coef, _ = _wls(x, dt, w)
    r = dt - x @ coef
    mean = np.average(dt, weights=w)
    ss_tot = float(np.sum(w * (dt - mean) ** 2))
    if ss_tot <= 0:
        return float("inf")
    r2 = 1.0 - float(np.sum(w * r * r)) / ss_tot
    return float("inf") if r2 >= 1 else 1.0 / (1.0 - r2)


def _iterate(a: np.ndarray, dt: np.ndarray, use_t: np.ndarray, p: FreeLivingParams,
             fitted: np.ndarray | None = None):
    """The closest-point iteration (module docstring, step 3); axes not ``fitted`` stay at
    offset 0, gain 1."""
    fitted = np.ones(3, dtype=bool) if fitted is None else fitted
    o, g, b = np.zeros(3), np.ones(3), np.zeros(3)
    se = np.zeros((3, 3))
    w = np.ones(len(a))
    it = 0
    for it in range(1, p.max_iterations + 1):  # noqa: B007 - the count is reported
        f = (a - o - b * dt[:, None]) / g
        target = f / np.linalg.norm(f, axis=1, keepdims=True)
        new_o, new_g, new_b = np.zeros(3), np.ones(3), np.zeros(3)
        for k in np.flatnonzero(fitted):
            cols = [np.ones(len(a)), target[:, k]] + ([dt] if use_t[k] else [])
            coef, s = _wls(np.column_stack(cols), a[:, k], w)
            new_o[k], new_g[k] = coef[0], coef[1]
            se[k, :2] = s[:2]
            if use_t[k]:
                new_b[k], se[k, 2] = coef[2], s[2]
        change = max(np.abs(new_o - o).max(), np.abs(new_g - g).max(), np.abs(new_b - b).max())
        o, g, b = new_o, new_g, new_b
        f = (a - o - b * dt[:, None]) / g
        dist = np.abs(np.linalg.norm(f, axis=1) - 1.0)
        w = np.minimum(1.0 / np.maximum(dist, 1e-12), 1.0 / p.weight_cap_g)
        if change < p.tolerance:
            break
    return o, g, b, se, w, it


def _refine(a, dt, use_t, o, g, b, w, p: FreeLivingParams):
    """Levenberg-Marquardt on ``sum_i w_i (|f_i| - 1)^2`` with the weights renewed between
    rounds (module docstring, step 3b). Returns o, g, b, se (3 x 3: offset, gain,
    temperature), w, rounds, converged."""
    from scipy.optimize import least_squares

    kt = np.flatnonzero(use_t)

    def unpack(x):
        bb = np.zeros(3)
        bb[kt] = x[6:]
        return x[:3], x[3:6], bb

    def fun(x, sw):
        oo, gg, bb = unpack(x)
        return sw * (np.linalg.norm((a - oo - bb * dt[:, None]) / gg, axis=1) - 1.0)

    x = np.concatenate([o, g, b[kt]])
    converged, rounds, res = False, 0, None
    for rounds in range(1, p.refine_rounds + 1):  # noqa: B007 - the count is reported
        sw = np.sqrt(w)
        res = least_squares(fun, x, args=(sw,), method="lm", xtol=1e-15, ftol=1e-15,
                            gtol=1e-15, max_nfev=2000)
        change = float(np.abs(res.x - x).max())
        x = res.x
        oo, gg, bb = unpack(x)
        dist = np.abs(np.linalg.norm((a - oo - bb * dt[:, None]) / gg, axis=1) - 1.0)
        w = np.minimum(1.0 / np.maximum(dist, 1e-12), 1.0 / p.weight_cap_g)
        if change < p.tolerance:
            converged = True
            break
    oo, gg, bb = unpack(x)
    se = np.zeros((3, 3))
    jac = res.jac
    dof = max(1, len(a) - len(x))
    s2 = float(np.sum(res.fun ** 2) / dof)
    cov = s2 * np.linalg.pinv(jac.T @ jac)
    sd = np.sqrt(np.clip(np.diag(cov), 0, None))
    se[:, 0], se[:, 1] = sd[:3], sd[3:6]
    se[kt, 2] = sd[6:]
    return oo, gg, bb, se, w, rounds, converged


# =========================================================================== the fit
def acc_from_recording(recording: Recording | Chunks, periods: pd.DataFrame | None = None,
                       params: FreeLivingParams | None = None, *,
                       applied: SensorCalibration | None = None) -> FreeLivingFit:
    """Calibrate the accelerometer from the recording's still windows (module docstring).

    Parameters
    ----------
    recording : Recording or Chunks
        The recording in the sensor frame (before the head-frame rotation), raw or with a
        calibration applied whose accelerometer part is ``applied``; a Chunks is read a
        chunk at a time (:func:`still_windows`).
    periods : DataFrame, optional
        Still periods (``start``, ``stop`` sample indices, e.g.
        :func:`eits.stationary.detect`); the windows must then lie inside one. Default:
        every window that passes the still criteria of :class:`FreeLivingParams`.
    params : FreeLivingParams
    applied : SensorCalibration, optional
        The calibration already applied to ``recording`` (its accelerometer offset and
        gain give :attr:`FreeLivingFit.raw_offset_g` and ``raw_gain``).

    Returns
    -------
    FreeLivingFit
        ``ok`` False with a ``reason`` when there are too few windows, the poses do not
        cover the sphere (step 2), the iteration gives a non-physical result or the
        residual after stays above ``max_residual_mg``.
    """
    p = params or FreeLivingParams()
    return _fit_windows(_name(recording), still_windows(recording, periods, p), p, applied)


def _name(recording: Recording | Chunks) -> str:
    """The recording's file name (no folder), for messages."""
    source = (recording.meta if isinstance(recording, Chunks) else recording).source
    return Path(source).name if source else "recording"


def _fit_windows(src: str, win: pd.DataFrame, p: FreeLivingParams,
                 applied: SensorCalibration | None) -> FreeLivingFit:
    """:func:`acc_from_recording` on the still windows ``win`` (:func:`still_windows`)."""
    base = {}
    if applied is not None:
        base = {"applied_offset_g": np.asarray(applied.acc_offset_g, float),
                "applied_gain": np.asarray(applied.acc_gain, float)}
    a = win[["ax", "ay", "az"]].to_numpy(np.float64)
    n = len(a)
    if n < p.min_windows:
        return FreeLivingFit(False, f"{src}: {n} still windows of {p.window_s:g} s, the fit "
                             f"needs {p.min_windows}", n_windows=n, windows=win, **base)
    u = a / np.linalg.norm(a, axis=1, keepdims=True)
    lo, hi = u.min(axis=0), u.max(axis=0)
    n_poses = distinct_directions(u, p.pose_separation_deg, 3000)
    before = float(1000 * np.sqrt(np.mean((np.linalg.norm(a, axis=1) - 1.0) ** 2)))
    common = dict(n_windows=n, n_poses=n_poses, axis_min=lo, axis_max=hi,
                  residual_mg_before=before, windows=win, **base)
    if p.sphere_rule == "ggir":
        covered = (lo < -p.sphere_g) & (hi > p.sphere_g)
        need = f"does not reach beyond +-{p.sphere_g:g}"
    else:
        covered = (hi - lo) >= p.min_axis_range
        need = f"spans less than {p.min_axis_range:g}"
    short = [f"{AXES[k]} [{lo[k]:+.2f}, {hi[k]:+.2f}]" for k in range(3) if not covered[k]]
    notes = []
    if short:
        return FreeLivingFit(
            False, f"{src}: the still poses do not cover the sphere: unit gravity on axis "
            f"{', '.join(short)} {need} (over {n} still windows, "
            f"{n_poses} poses); the offset and gain of such an axis are not observable",
            **common)
    temp = win["temp_c"].to_numpy(np.float64)
    t_ref = float(np.mean(temp))
    dt = temp - t_ref
    span = float(np.percentile(temp, 95) - np.percentile(temp, 5))
    use_t = np.zeros(3, dtype=bool)
    vif = np.full(3, np.nan)
    if p.temperature == "auto" and span >= p.min_temp_span_c:
        # confounding of temperature and pose: from the fit without temperature terms
        o0, g0, _, _, w0, _ = _iterate(a, dt, use_t, p, covered)
        f0 = (a - o0) / g0
        target = f0 / np.linalg.norm(f0, axis=1, keepdims=True)
        vif = np.array([_vif(target[:, k], dt, w0) for k in range(3)])
        use_t = (vif <= p.max_temp_vif) & covered
    o, g, b, se, w, it = _iterate(a, dt, use_t, p, covered)
    f = (a - o - b * dt[:, None]) / g
    resid = np.linalg.norm(f, axis=1) - 1.0
    after = float(1000 * np.sqrt(np.mean(resid ** 2)))
    win = win.assign(weight=w, residual_mg=1000 * resid)
    if p.temperature == "auto" and span >= p.min_temp_span_c and not use_t[covered].all():
        notes.append("no temperature term on axis " + ", ".join(
            f"{AXES[k]} (VIF {vif[k]:.1f} > {p.max_temp_vif:g}: temperature and pose confounded)"
            for k in range(3) if covered[k] and not use_t[k]))
    if p.refine_rounds > 0:
        o, g, b, se, w, rounds, converged = _refine(a, dt, use_t, o, g, b, w, p)
        it += rounds
        f = (a - o - b * dt[:, None]) / g
        resid = np.linalg.norm(f, axis=1) - 1.0
        after = float(1000 * np.sqrt(np.mean(resid ** 2)))
        win = win.assign(weight=w, residual_mg=1000 * resid)
        if not converged:
            notes.append(f"the refinement did not converge in {p.refine_rounds} rounds")
    elif it >= p.max_iterations:
        notes.append(f"the iteration did not converge in {p.max_iterations} steps")
    fit = FreeLivingFit(
        True, "", offset_g=o, gain=g, temp_coeff_g_per_c=b, offset_se_g=se[:, 0],
        gain_se=se[:, 1], temp_coeff_se_g_per_c=se[:, 2], temp_ref_c=t_ref,
        temp_axes=tuple(bool(x) for x in use_t), temp_span_c=span, temp_vif=vif,
        iterations=it, warnings=notes, temp_smooth_s=p.temp_smooth_s,
        **{**common, "windows": win},
        residual_mg_after=after)
    bad = []
    if not (np.all(np.isfinite(o)) and np.all(np.isfinite(g))):
        bad.append("non-finite values")
    elif np.abs(o).max() > 0.5 or np.abs(g - 1).max() > 0.2:
        bad.append(f"offsets {np.round(1000 * o, 1).tolist()} mg, gains {np.round(g, 4).tolist()} "
                   "are not physical (|offset| <= 500 mg, |gain - 1| <= 0.2)")
    if after > p.max_residual_mg:
        bad.append(f"the residual after calibration is {after:.1f} mg (> {p.max_residual_mg:g} "
                   "mg): the windows are not gravity alone")
    if bad:
        fit.ok = False
        fit.reason = f"{src}: " + "; ".join(bad)
        fit.offset_g, fit.gain, fit.temp_coeff_g_per_c = np.zeros(3), np.ones(3), np.zeros(3)
    return fit


def compare_with(cal: SensorCalibration, fit: FreeLivingFit, *, n_sigma: float = 3.0,
                 min_offset_g: float = 0.003, min_gain: float = 0.003) -> list[str]:
    """Warnings where the recording's fit disagrees with the cube calibration's
    accelerometer values by more than their spreads.

    Per axis, a difference ``|x_fit - x_cube|`` (raw units, :attr:`FreeLivingFit.raw_offset_g`,
    ``raw_gain``) is reported when it exceeds ``max(n_sigma sqrt(s_fit^2 + s_cube^2),
    floor)``, with ``s`` the standard errors / spreads and the floor ``min_offset_g`` or
    ``min_gain`` (the spreads of two sphere fits are a fraction of a mg, smaller than what
    distinguishes a real disagreement from the model's limits). Nothing to compare (no
    accelerometer values in ``cal``, or the fit refused) gives no warning.
    """
    if not fit.ok or cal.acc_method == "none" or (
            np.allclose(cal.acc_offset_g, 0) and np.allclose(cal.acc_gain, 1)):
        return []
    out = []
    for name, mine, sd_mine, theirs, sd_theirs, floor, unit, scale in (
            ("offset", fit.raw_offset_g, fit.applied_gain * fit.offset_se_g, cal.acc_offset_g,
             cal.acc_offset_spread_g, min_offset_g, "mg", 1000.0),
            ("gain", fit.raw_gain, fit.applied_gain * fit.gain_se, cal.acc_gain,
             cal.acc_gain_spread, min_gain, "", 1.0)):
        for k in range(3):
            diff = float(mine[k] - theirs[k])
            tol = max(n_sigma * float(np.hypot(sd_mine[k], sd_theirs[k])), floor)
            if abs(diff) > tol:
                out.append(
                    f"accelerometer {name} {AXES[k]}: the recording's free-living fit gives "
                    f"{scale * mine[k]:.4g}{unit}, the cube calibration {scale * theirs[k]:.4g}"
                    f"{unit} (difference {scale * diff:+.3g}{unit}, more than the allowed "
                    f"{scale * tol:.3g}{unit}); check the cube recording or re-calibrate the "
                    "sensor")
    return out


def acc_uncalibrated(cal: SensorCalibration) -> bool:
    """True when the calibration has no accelerometer values (``acc_method`` "none", as
    :func:`~eits.calibration.cube.estimate_from_cube` marks a cube with too few poses, or
    identity offset and gain)."""
    return cal.acc_method == "none" or (np.allclose(cal.acc_offset_g, 0)
                                        and np.allclose(cal.acc_gain, 1))


def calibrate_from_recording(recording: Recording | Chunks, cal: SensorCalibration,
                             params: FreeLivingParams | None = None, *,
                             periods: pd.DataFrame | None = None, compare: bool = True,
                             inplace: bool = True):
    """The pipeline's use of the free-living fit, in one call.

    ``recording`` has ``cal`` applied already (:func:`eits.calibration.apply`), in the
    sensor frame. When ``cal`` has no accelerometer values (:func:`acc_uncalibrated`) the
    accelerometer is fitted from the recording (:func:`acc_from_recording`): applied if the
    fit is usable, else the recording is left as it is and an :class:`UncalibratedWarning`
    gives the reason. When ``cal`` has accelerometer values and ``compare`` is set, the fit
    only checks them: every disagreement of :func:`compare_with` is a
    :class:`CalibrationWarning`; the recording is not changed. A
    :class:`~eits.chunks.Chunks` is read and corrected a chunk at a time, in place.

    Returns
    -------
    recording : Recording or Chunks
        Corrected when the fit was applied (in place with ``inplace``; a Chunks always).
    calibration : SensorCalibration
        ``cal``, or with the fitted accelerometer values (:meth:`FreeLivingFit.calibration`)
        when the fit was applied.
    fit : FreeLivingFit or None
        None when ``cal`` has accelerometer values and ``compare`` is off.
    """
    src = _name(recording)
    if acc_uncalibrated(cal):
        fit = acc_from_recording(recording, periods, params, applied=cal)
        if not fit.ok:
            gyro = (recording.has_gyroscope if isinstance(recording, Chunks)
                    else recording.gyr_dps is not None)
            why = ("the sensor has no gyroscope and no cube calibration, so the recording's "
                   "own still poses are all there is" if not gyro
                   else "the sensor's cube recording has no accelerometer values: rest the "
                   "cube on its six faces, or give known values")
            warnings.warn(f"{fit.reason}. The accelerometer stays UNCALIBRATED ({why}); tilt "
                          "figures carry its offsets",
                          UncalibratedWarning, stacklevel=2)
            return recording, cal, fit
        for note in fit.warnings:
            warnings.warn(f"{src}: free-living accelerometer fit: {note}", CalibrationWarning,
                          stacklevel=2)
        return (fit.apply(recording, inplace=inplace or isinstance(recording, Chunks)),
                fit.calibration(cal), fit)
    if not compare:
        return recording, cal, None
    fit = acc_from_recording(recording, periods, params, applied=cal)
    for msg in compare_with(cal, fit):
        warnings.warn(f"{src}: {msg}", CalibrationWarning, stacklevel=2)
    return recording, cal, fit


def start_check(recording: Recording | Chunks, cal: SensorCalibration,
                params: FreeLivingParams | None = None):
    """The check of :func:`calibrate_from_recording` (``cal`` has accelerometer values),
    run beside the next steps of the pipeline.

    The still windows' statistics are taken from ``recording`` now (sensor frame, ``cal``
    applied; a Chunks is swept a chunk at a time, :func:`window_sweep`); the fit on them (a
    few hundred small least-squares problems, about 0.5 s on a 24 h recording) runs in a
    second thread, so the caller may go on and change the recording's samples in place.
    Returns ``finish()``: it waits for the fit, issues the :class:`CalibrationWarning` of
    every disagreement (:func:`compare_with`) and returns the :class:`FreeLivingFit`, which
    is the fit :func:`calibrate_from_recording` returns.

    Raises
    ------
    ValueError
        ``cal`` has no accelerometer values (:func:`acc_uncalibrated`): the fit must then
        be applied before the next steps (:func:`calibrate_from_recording`).
    """
    from eits._numeric import background

    if acc_uncalibrated(cal):
        raise ValueError("start_check: the calibration has no accelerometer values; the "
                         "recording's own fit must be applied first (calibrate_from_recording)")
    p = params or FreeLivingParams()
    src, chunks = _name(recording), _as_chunks(recording)
    w = max(2, int(round(p.window_s * chunks.fs_hz)))
    stats = window_sweep(chunks, w)
    whole = chunks.meta
    meta = whole.replace(t_s=whole.t_s[:0], acc_g=whole.acc_g[:0], gyr_dps=None)  # no samples

    def fit():
        return _fit_windows(src, _windows_table(meta, None, p, w, *stats), p, cal)

    wait = background(fit)

    def finish() -> FreeLivingFit:
        result = wait()
        for msg in compare_with(cal, result):
            warnings.warn(f"{src}: {msg}", CalibrationWarning, stacklevel=2)
        return result

    return finish
