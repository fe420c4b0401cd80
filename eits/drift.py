"""Gyroscope zero-bias (drift) models fitted on still periods.

After calibration the remaining drift of the orientation comes from the gyroscope zero
bias, which changes with temperature and wanders slowly. Each model is fitted on the
still periods of the recording itself, taken as given (:func:`eits.stationary.still_periods`
selects them), and gives a bias series per sample; the corrected rate is ``gyr - bias``.
Models (``MODELS``):

``none``
    No correction (calibrated only).
``linear_regression``
    The thesis (section 3.2, eqs. 2-4; O-larnnithipong & Barreto 2016): per still period
    and axis ``b = alpha + beta * t`` by least squares; inside a period the fit is
    subtracted; between two periods the mean of the two periods' biases (thesis fig. 8);
    before the first and after the last period that period's bias.
``linear_interp``
    The same fits, with the bias interpolated linearly in time from the end of one period
    to the start of the next (instead of a constant mean).
``nmni``
    No motion, no integration (Hoang & Pietrosanto 2021): the rate is integrated as zero
    inside still periods; in motion a constant bias, re-estimated at each period (the
    mean of the latest one), is subtracted. Causal.
``temperature``
    ``b(T) = c0 + c1 (T - T0)`` per axis from all still periods (mean temperature and
    mean rate of each), applied with the per-block temperature; with ``nmni=True`` also
    zero inside still periods. The slope comes from the differences between consecutive
    periods weighted by the inverse time between them (least squares for a random-walk
    residual), so the bias's slow wander is not mistaken for a temperature effect.
``temperature_interp``
    The temperature model plus its residual at the still periods interpolated in time
    (follows the slow random walk that temperature does not explain), with NMNI zeroing.

Fallbacks (never silent; each adds a warning to ``model.warnings`` and issues a
:class:`DriftWarning`): no still period at all -> no correction; no still period in the
first hour -> the bias before the first period is extrapolated from it; less than
``temp_min_span_c`` of temperature range -> the temperature models use a constant bias.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass, field

import numpy as np
import pandas as pd

from eits._numeric import (
    SinceStart,
    interp_sorted_columns,
    linear_temp_bias,
    period_lines,
    run_halves,
    segment_lines,
    subtract_bias,
    subtract_temp_bias,
)
from eits.io import Recording
from eits.stationary import block_mean_temp, temperature_slope_gls

MODELS = ("none", "linear_regression", "linear_interp", "nmni", "temperature",
          "temperature_interp")
GYR_COLS = ["gyr_x_dps", "gyr_y_dps", "gyr_z_dps"]
#: Columns of :func:`period_fits` (thesis tables 1-2 and each period's mean bias).
FIT_COLUMNS = ["start", "stop", "t_start_s", "t_end_s",
               *(f"{k}_{ax}" for k in ("alpha", "beta", "bias") for ax in "xyz"),
               "temp_c", "duration_s"]


class DriftWarning(UserWarning):
    """A drift model fell back to a simpler one; reports show it."""


@dataclass(frozen=True)
class DriftParams:
    """Parameters of :func:`fit`.

    Attributes
    ----------
    temp_weight_cap_s : float, default 300
        A period's weight in the temperature fit is its duration, capped here, s.
    temp_min_span_c : float, default 1.0
        Smallest temperature range over the periods for a temperature slope, deg C.
    first_hour_s : float, default 3600
        A first still period later than this triggers a warning, s.
    temp_smooth_s : float, default 120
        Moving average of the recorded temperature before use, s (it is stored in
        0.29 deg C steps).
    """

    temp_smooth_s: float = 120.0
    temp_weight_cap_s: float = 300.0
    temp_min_span_c: float = 1.0
    first_hour_s: float = 3600.0


@dataclass
class DriftModel:
    """A fitted bias model. ``table`` holds one row per used period (thesis tables 1-2)."""

    name: str
    periods: pd.DataFrame
    table: pd.DataFrame
    coef: dict = field(default_factory=dict)
    zero_in_periods: bool = False
    warnings: list = field(default_factory=list)

    def alpha_beta(self) -> tuple[pd.DataFrame, pd.DataFrame]:
        """alpha (deg/s) and beta (deg/s per s) per period and axis, like thesis tables 1-2."""
        a = self.table[["alpha_x", "alpha_y", "alpha_z"]]
        b = self.table[["beta_x", "beta_y", "beta_z"]]
        return a, b


def _warn(model_warnings: list, msg: str) -> None:
    model_warnings.append(msg)
    warnings.warn(msg, DriftWarning, stacklevel=3)


def _period_fits(rec: Recording, periods: pd.DataFrame, smooth_s: float) -> pd.DataFrame:
    """Least-squares line per period and axis (thesis eqs. 2-4), t in s from recording start."""
    start = periods["start"].to_numpy(np.int64)
    stop = periods["stop"].to_numpy(np.int64)
    t = SinceStart(rec.t_s)
    # the periods in two halves on two cores (each period's line on its own)
    halves = run_halves(lambda a, b: segment_lines(rec.t_s, t.t0_s, rec.gyr_dps, start[a:b],
                                                   stop[a:b]), len(start))
    alpha, beta, mean = (np.concatenate([h[i] for h in halves]) for i in range(3))
    temp = block_mean_temp(rec, start, stop, smooth_s)
    cols = {"start": start, "stop": stop, "t_start_s": t[start], "t_end_s": t[stop - 1]}
    for i, ax in enumerate("xyz"):
        cols[f"alpha_{ax}"] = alpha[:, i]
    for i, ax in enumerate("xyz"):
        cols[f"beta_{ax}"] = beta[:, i]
    for i, ax in enumerate("xyz"):
        cols[f"bias_{ax}"] = mean[:, i]
    cols["temp_c"] = temp
    cols["duration_s"] = t[stop - 1] - t[start]
    return pd.DataFrame(cols)


def _slope_gls(table: pd.DataFrame) -> np.ndarray:
    """Temperature slope per axis from consecutive-period differences, weights 1 / dt."""
    mid = 0.5 * (table["t_start_s"].to_numpy() + table["t_end_s"].to_numpy())
    return temperature_slope_gls(table["temp_c"].to_numpy(),
                                 table[["bias_x", "bias_y", "bias_z"]].to_numpy(), mid)


def period_fits(recording: Recording, periods: pd.DataFrame,
                params: DriftParams | None = None) -> pd.DataFrame:
    """The line of each still period and axis (thesis eqs. 2-4) with its mean bias and
    temperature: the table every model of :func:`fit` starts from. Each period's row
    depends on that period alone, so the rows of a subset of the periods are the subset
    of the rows (the bench's out-of-sample folds take them so)."""
    p = params or DriftParams()
    return _period_fits(recording, periods, p.temp_smooth_s) if len(periods) else \
        pd.DataFrame({c: pd.Series(dtype=np.int64 if c in ("start", "stop") else np.float64)
                      for c in FIT_COLUMNS})


def fit(name: str, recording: Recording, periods: pd.DataFrame,
        params: DriftParams | None = None, *, nmni: bool = False,
        fits: pd.DataFrame | None = None) -> DriftModel:
    """Fit the bias model ``name`` (one of :data:`MODELS`) on the still ``periods``.

    ``fits``: :func:`period_fits` of these periods on this recording, when the caller
    fits several models on them (computed here if not given).
    """
    if name not in MODELS:
        raise KeyError(f"unknown drift model '{name}'; choose one of {', '.join(MODELS)}")
    p = params or DriftParams()
    use = periods
    table = period_fits(recording, use, p) if fits is None else fits
    if len(table) != len(use):
        raise ValueError(f"fits has {len(table)} rows for {len(use)} still periods")
    m = DriftModel(name=name, periods=use, table=table,
                   zero_in_periods=name in ("nmni", "temperature_interp") or
                   (name == "temperature" and nmni))
    if name == "none":
        return m
    src = recording.source or "recording"
    if table.empty:
        _warn(m.warnings, f"{src}: {name}: no still period; falling back to no drift "
                          "correction")
        m.name = f"{name} (fallback: none)"
        m.coef["fallback_none"] = True
        return m
    if table["t_start_s"].iloc[0] > p.first_hour_s:
        _warn(m.warnings, f"{src}: {name}: no still period in the first "
                          f"{p.first_hour_s / 3600:g} h (first at "
                          f"{table['t_start_s'].iloc[0] / 60:.0f} min); the bias before it is "
                          "taken from that first period")
    if name.startswith("temperature"):
        temp = table["temp_c"].to_numpy()
        bias = table[["bias_x", "bias_y", "bias_z"]].to_numpy()
        w = np.minimum(table["duration_s"].to_numpy(), p.temp_weight_cap_s)
        t0c = float(np.average(temp, weights=w))
        if np.ptp(temp) < p.temp_min_span_c or len(table) < 3:
            _warn(m.warnings, f"{src}: {name}: the still periods span only {np.ptp(temp):.2f} "
                              f"deg C (< {p.temp_min_span_c:g}); constant bias, no slope")
            c = np.vstack([np.average(bias, axis=0, weights=w), np.zeros(3)])
        else:
            # b_i = c0 + c1 T_i + r_i with r a random walk: regress the differences between
            # consecutive periods, weighted by 1 / (time between them) (generalised least
            # squares for random-walk residuals), so the slow wander is not taken for a
            # temperature effect
            c1 = _slope_gls(table)
            c0 = np.average(bias - np.outer(temp - t0c, c1), axis=0, weights=w)
            c = np.vstack([c0, c1])
        m.coef.update(t0_c=t0c, c0_dps=c[0], c1_dps_per_c=c[1], temp_smooth_s=p.temp_smooth_s)
    return m


def _piecewise_constant(n: int, edges: np.ndarray, values: np.ndarray,
                        idx: np.ndarray | None = None) -> np.ndarray:
    """Per-sample values (float32, (n, 3)): ``values[j]`` on samples ``edges[j]:edges[j+1]``;
    with ``idx`` only at those sample indices (sorted)."""
    e = np.clip(np.concatenate([[0], edges, [n]]).astype(np.int64), 0, n)
    if idx is not None:  # the segment holding each sample: the last edge at or before it
        return values.astype(np.float32)[np.searchsorted(e, idx, side="right") - 1]
    lengths = np.diff(e)
    return np.repeat(values.astype(np.float32), lengths, axis=0)


def is_zero(model: DriftModel) -> bool:
    """Whether the model's bias is zero everywhere and it zeroes no period ("none", or a
    fallback to it): its correction leaves the rate as it is."""
    return (model.name.startswith("none") or bool(model.coef.get("fallback_none"))) and \
        not (model.zero_in_periods and not model.table.empty)


def _bias_terms(recording: Recording, model: DriftModel) -> dict:
    """What the bias of a model without temperature is made of, as :func:`bias_series` and
    the compiled :func:`eits._numeric.subtract_bias` read it: ``edges`` and ``values`` of
    its piecewise-constant segments (``values[j]`` from ``edges[j - 1]`` to ``edges[j]``),
    or the knot times ``kt`` (device clock) and values ``kv`` (one row per knot) it is
    interpolated between, and whether each period's own line replaces it inside the
    period (``lines``, thesis eq. 2)."""
    tab = model.table
    name = model.name
    start, stop = tab["start"].to_numpy(np.int64), tab["stop"].to_numpy(np.int64)
    means = tab[["bias_x", "bias_y", "bias_z"]].to_numpy()
    alpha = tab[["alpha_x", "alpha_y", "alpha_z"]].to_numpy()
    beta = tab[["beta_x", "beta_y", "beta_z"]].to_numpy()
    out = {"start": start, "stop": stop, "alpha": alpha, "beta": beta, "edges": None,
           "values": None, "kt": None, "kv": None,
           "lines": name in ("linear_regression", "linear_interp")}
    if name == "linear_regression":
        # between periods the mean of the two neighbours' biases (fig. 8), nearest at the ends
        between = np.vstack([means[:1], 0.5 * (means[:-1] + means[1:]), means[-1:]])
        vals = np.empty((2 * len(tab) + 1, 3))
        vals[0::2] = between
        vals[1::2] = means  # replaced by each period's line
        out.update(edges=np.column_stack([start, stop]).ravel(), values=vals)
    elif name == "linear_interp":
        # knots at both ends of every period: start_0, end_0, start_1, end_1, ...
        kt = np.column_stack([tab["t_start_s"], tab["t_end_s"]]).ravel() + float(
            recording.t_s[0])
        kv = np.stack([alpha + beta * tab[["t_start_s"]].to_numpy(),
                       alpha + beta * tab[["t_end_s"]].to_numpy()], axis=1).reshape(-1, 3)
        out.update(kt=np.asarray(kt, np.float64), kv=kv)
    elif name == "nmni":
        # causal: after each period, that period's mean; before the first, the first's
        out.update(edges=stop, values=np.vstack([means[:1], means]))
    return out


def bias_series(recording: Recording, model: DriftModel, step: int = 1) -> np.ndarray:
    """The model's bias per sample (deg/s, float32, shape (N, 3)); with ``step`` only every
    ``step``-th sample (a figure's series: exactly ``bias_series(...)[::step]``, without the
    24 h series)."""
    n = recording.n_samples
    idx = None if step == 1 else np.arange(0, n, int(step))
    m = n if idx is None else len(idx)
    tab = model.table
    name = model.name
    if name.startswith("none") or model.coef.get("fallback_none") or tab.empty:
        return np.zeros((m, 3), dtype=np.float32)
    t = recording.t_s if idx is None else recording.t_s[idx]  # knot times are shifted to it
    t0 = float(recording.t_s[0])  # (no 24 h copy of relative times)
    if name.startswith("temperature"):  # c0 + c1 (T - T0) [+ residual interpolated]
        out = np.empty((m, 3), dtype=np.float32)
        temp = recording.temp_c(model.coef.get("temp_smooth_s", 0.0), at=idx)
        linear_temp_bias(out, temp, t, *_temp_terms(recording, model))
        return out
    b = _bias_terms(recording, model)
    if b["kt"] is not None:
        out = np.empty((m, 3), dtype=np.float32)
        interp_sorted_columns(t, b["kt"], np.ascontiguousarray(b["kv"].T), out)
    else:
        out = _piecewise_constant(n, b["edges"], b["values"], idx)
    if b["lines"]:  # inside each period: its line (eq. 2)
        period_lines(out, t, t0, b["start"], b["stop"],
                     np.ascontiguousarray(b["alpha"], np.float64),
                     np.ascontiguousarray(b["beta"], np.float64),
                     np.zeros(0, np.int64) if idx is None else idx.astype(np.int64))
    return out


def _subtract(src: np.ndarray, out: np.ndarray, recording: Recording,
              model: DriftModel) -> bool:
    """``out = src - bias_series(recording, model)`` for a model without temperature in
    one compiled pass (:func:`eits._numeric.subtract_bias`, two halves on two cores), the
    float32 values numpy gives, without the 24 h bias series and the subtraction's second
    pass. False (nothing done) when its periods are not sorted and apart, where
    :func:`bias_series` overwrites one period's line with the next."""
    b = _bias_terms(recording, model)
    start, stop = b["start"], b["stop"]
    if np.any(stop < start) or np.any(start[1:] < stop[:-1]):
        return False
    n = recording.n_samples
    empty = np.zeros((0, 3))
    edges = (np.zeros(0, np.int64) if b["edges"] is None
             else np.clip(np.asarray(b["edges"], np.int64), 0, n))
    if np.any(np.diff(edges) < 0):
        return False
    vals = (np.zeros((1, 3), np.float32) if b["values"] is None
            else np.ascontiguousarray(b["values"], np.float32))
    kt = np.zeros(0) if b["kt"] is None else b["kt"]
    kv_t = empty.T if b["kv"] is None else np.ascontiguousarray(b["kv"].T)
    lines = b["lines"]
    args = (src, out, recording.t_s, float(recording.t_s[0]), edges, vals, kt, kv_t,
            start, stop, np.ascontiguousarray(b["alpha"] if lines else empty, np.float64),
            np.ascontiguousarray(b["beta"] if lines else empty, np.float64))
    run_halves(lambda i0, i1: subtract_bias(*args, i0, i1), n)
    return True


def _temp_terms(recording: Recording, model: DriftModel) -> tuple:
    """``c0``, ``c1``, ``T0``, the residual's knot times (device clock) and values of a
    temperature model (no knots without the interpolated residual)."""
    tab = model.table
    c0, c1 = np.asarray(model.coef["c0_dps"]), np.asarray(model.coef["c1_dps_per_c"])
    t0c = float(model.coef["t0_c"])
    knots, resid = np.zeros(0), np.zeros((0, 3))
    if model.name == "temperature_interp":
        means = tab[["bias_x", "bias_y", "bias_z"]].to_numpy()
        resid = means - (c0 + np.outer(tab["temp_c"].to_numpy() - t0c, c1))
        knots = (0.5 * (tab["t_start_s"].to_numpy() + tab["t_end_s"].to_numpy())
                 + float(recording.t_s[0]))
    return c0, c1, t0c, knots, resid


def apply(recording: Recording, model: DriftModel) -> tuple[np.ndarray, np.ndarray]:
    """Corrected rate and the bias series.

    Returns
    -------
    gyr_dps : ndarray float32 (N, 3)
        ``gyr - bias``; exactly zero inside the still periods for NMNI models.
    bias_dps : ndarray float32 (N, 3)
    """
    bias = bias_series(recording, model)
    gyr = recording.gyr_dps - bias
    _zero_periods(gyr, model)
    return gyr.astype(np.float32, copy=False), bias


def corrected_rate(recording: Recording, model: DriftModel) -> np.ndarray:
    """``gyr - bias`` (float32 (N, 3)) as :func:`apply` gives it, without keeping the bias
    series: one compiled pass from the rate into a new array (the temperature models: a
    copy corrected in place, :func:`correct`); the same float32 values."""
    if not model.name.startswith("temperature") and not is_zero(model) \
            and not model.table.empty:
        gyr = np.empty_like(recording.gyr_dps)
        if _subtract(recording.gyr_dps, gyr, recording, model):
            _zero_periods(gyr, model)
            return gyr
    gyr = recording.gyr_dps.copy()
    correct(recording.replace(gyr_dps=gyr), model, inplace=True)
    return gyr


def _zero_periods(gyr: np.ndarray, model: DriftModel) -> None:
    """NMNI: the rate is zero inside the still periods (no motion, no integration)."""
    if model.zero_in_periods and not model.table.empty:
        for s0, s1 in zip(model.table["start"], model.table["stop"], strict=True):
            gyr[int(s0) : int(s1)] = 0.0


def correct(recording: Recording, model: DriftModel, *, inplace: bool = False) -> Recording:
    """The recording with its gyroscope drift-corrected (history records the model).

    With ``inplace`` the gyroscope array is overwritten (one copy of 24 h in memory).
    """
    if not inplace:
        gyr, _ = apply(recording, model)
    else:
        gyr = recording.gyr_dps
        if model.name in ("temperature", "temperature_interp") and not model.table.empty:
            # one pass, no 24 h bias series (the same float32 values as bias_series), its
            # two halves on two cores
            args = (gyr, recording.block_mid(),
                    recording.block_temp_c(model.coef.get("temp_smooth_s", 0.0)),
                    recording.t_s, *_temp_terms(recording, model))
            run_halves(lambda i0, i1: subtract_temp_bias(*args, i0, i1), len(gyr))
        elif is_zero(model) or model.table.empty or not _subtract(gyr, gyr, recording, model):
            gyr -= bias_series(recording, model)
        _zero_periods(gyr, model)
    return recording.replace(gyr_dps=gyr, history=recording.history + (f"drift: {model.name}",))
