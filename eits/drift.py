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
from eits.chunks import Chunks, InMemory, Mapped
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


def as_chunks(src: Recording | Chunks) -> Chunks:
    """``src`` as a :class:`~eits.chunks.Chunks`: a Recording as one chunk (the whole, as
    views), so a step has one code path for both."""
    return src if isinstance(src, Chunks) else InMemory(src, max(src.n_samples, 1))


def _period_groups(start: np.ndarray, stop: np.ndarray, span: int):
    """Consecutive periods in groups whose samples ``[min start, max stop)`` span at most
    ``span`` (a longer period alone): ``(g0, g1, i0, i1)``, periods ``i0:i1`` read as one
    range ``g0:g1``."""
    i0 = 0
    while i0 < len(start):
        g0, g1, i1 = int(start[i0]), int(stop[i0]), i0 + 1
        while i1 < len(start) and max(g1, stop[i1]) - min(g0, start[i1]) <= span:
            g0, g1, i1 = min(g0, int(start[i1])), max(g1, int(stop[i1])), i1 + 1
        yield g0, max(g1, g0), i0, i1
        i0 = i1


def _period_fits(src: Recording | Chunks, periods: pd.DataFrame,
                 smooth_s: float) -> pd.DataFrame:
    """Least-squares line per period and axis (thesis eqs. 2-4), t in s from recording start.

    The periods are read a group of at most a chunk's samples at a time (``src.select``):
    each line sums its own period's samples, so the rows do not depend on the grouping."""
    src = as_chunks(src)
    start = periods["start"].to_numpy(np.int64)
    stop = periods["stop"].to_numpy(np.int64)
    t = SinceStart(src.meta.t_s)
    alpha, beta, mean = (np.zeros((len(start), 3)) for _ in range(3))
    for g0, g1, i0, i1 in _period_groups(start, stop, src.chunk_samples):
        r = src.select(g0, g1)
        s0, s1 = start[i0:i1] - g0, stop[i0:i1] - g0
        # the periods in two halves on two cores (each period's line on its own)
        halves = run_halves(lambda a, b, r=r, s0=s0, s1=s1: segment_lines(
            r.t_s, t.t0_s, r.gyr_dps, s0[a:b], s1[a:b]), i1 - i0)
        for i, out in enumerate((alpha, beta, mean)):
            out[i0:i1] = np.concatenate([h[i] for h in halves])
        del r
    temp = block_mean_temp(src.meta, start, stop, smooth_s)
    # the periods' end times read a chunk at a time (``t[start]`` would read the whole map)
    t_a, t_b = (src.times_at(k) - t.t0_s for k in (start, stop - 1))
    cols = {"start": start, "stop": stop, "t_start_s": t_a, "t_end_s": t_b}
    for i, ax in enumerate("xyz"):
        cols[f"alpha_{ax}"] = alpha[:, i]
    for i, ax in enumerate("xyz"):
        cols[f"beta_{ax}"] = beta[:, i]
    for i, ax in enumerate("xyz"):
        cols[f"bias_{ax}"] = mean[:, i]
    cols["temp_c"] = temp
    cols["duration_s"] = t_b - t_a
    return pd.DataFrame(cols)


def _slope_gls(table: pd.DataFrame) -> np.ndarray:
    """Temperature slope per axis from consecutive-period differences, weights 1 / dt."""
    mid = 0.5 * (table["t_start_s"].to_numpy() + table["t_end_s"].to_numpy())
    return temperature_slope_gls(table["temp_c"].to_numpy(),
                                 table[["bias_x", "bias_y", "bias_z"]].to_numpy(), mid)


def period_fits(recording: Recording | Chunks, periods: pd.DataFrame,
                params: DriftParams | None = None) -> pd.DataFrame:
    """The line of each still period and axis (thesis eqs. 2-4) with its mean bias and
    temperature: the table every model of :func:`fit` starts from. Each period's row
    depends on that period alone, so the rows of a subset of the periods are the subset
    of the rows (the bench's out-of-sample folds take them so). A :class:`Chunks` is read
    a few periods at a time (the same rows)."""
    p = params or DriftParams()
    return _period_fits(as_chunks(recording), periods, p.temp_smooth_s) if len(periods) else \
        pd.DataFrame({c: pd.Series(dtype=np.int64 if c in ("start", "stop") else np.float64)
                      for c in FIT_COLUMNS})


def fit(name: str, recording: Recording | Chunks, periods: pd.DataFrame,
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
    src = (recording.meta if isinstance(recording, Chunks) else recording).source or \
        "recording"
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


def _no_bias(model: DriftModel) -> bool:
    """Whether :func:`bias_series` of the model is zero everywhere."""
    return model.name.startswith("none") or bool(model.coef.get("fallback_none")) or \
        model.table.empty


def bias_series(recording: Recording | Chunks, model: DriftModel, step: int = 1) -> np.ndarray:
    """The model's bias per sample (deg/s, float32, shape (N, 3)); with ``step`` only every
    ``step``-th sample (a figure's series: exactly ``bias_series(...)[::step]``, without the
    24 h series). A :class:`Chunks` is swept a chunk at a time (chunks aligned to
    ``step``): each sample's bias depends on its index and time alone, and the whole
    recording's tables (time of sample 0, the blocks' temperature) give it, so the rows
    are the whole recording's."""
    src = as_chunks(recording)
    step = int(step)
    n = src.n_samples
    m = -(-n // step)
    if _no_bias(model):
        return np.zeros((m, 3), dtype=np.float32)
    out = None
    for k0, c in src.chunks(align=step):
        part = _bias_rows(src.meta, model, k0, k0 + c.n_samples,
                          np.ascontiguousarray(c.t_s[::step]), step)
        if out is None and len(part) == m:  # one chunk: the whole series
            return part
        out = np.empty((m, 3), dtype=np.float32) if out is None else out
        out[k0 // step: k0 // step + len(part)] = part
    return np.zeros((m, 3), dtype=np.float32) if out is None else out


def _bias_rows(rec: Recording, model: DriftModel, k0: int, k1: int, t: np.ndarray,
               step: int = 1) -> np.ndarray:
    """:func:`bias_series` of every ``step``-th sample of ``k0:k1`` (``t``: their times;
    ``rec``: the whole recording, for its tables)."""
    n = rec.n_samples
    idx = None if (k0 == 0 and k1 == n and step == 1) else np.arange(k0, k1, step)
    m = len(t)
    name = model.name
    t0 = float(rec.t_s[0])  # (no 24 h copy of relative times)
    if name.startswith("temperature"):  # c0 + c1 (T - T0) [+ residual interpolated]
        out = np.empty((m, 3), dtype=np.float32)
        temp = rec.temp_c(model.coef.get("temp_smooth_s", 0.0), at=idx)
        linear_temp_bias(out, temp, t, *_temp_terms(rec, model))
        return out
    b = _bias_terms(rec, model)
    if b["kt"] is not None:  # knot times are on the device clock, as t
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


class Correction:
    """``gyr - bias`` of a fitted model for any rows of a recording: what :func:`correct`
    subtracts, prepared once from the whole recording's tables (the time of sample 0, the
    blocks' smoothed temperature, the periods, segments and knots), so each chunk of rows
    is corrected on its own with the whole run's float32 values: each sample's bias
    depends on its own index and time only, and the compiled passes
    (:func:`eits._numeric.subtract_bias`, :func:`~eits._numeric.subtract_temp_bias`) take
    a chunk's rows with the tables' sample indices shifted to them (exact: integers and
    half-integers in float64).

    Parameters
    ----------
    recording : Recording
        The whole recording (a :class:`Chunks`'s ``meta``: only its tables, ``t_s[0]`` and
        ``n_samples`` are read).
    """

    def __init__(self, recording: Recording, model: DriftModel):
        self.rec, self.model = recording, model
        tab = model.table
        self.kind = "none"
        if model.name in ("temperature", "temperature_interp") and not tab.empty:
            # one pass, no 24 h bias series (the values of bias_series)
            self.kind = "temperature"
            self.mid = np.asarray(recording.block_mid(), np.float64)
            self.temp = recording.block_temp_c(model.coef.get("temp_smooth_s", 0.0))
            self.terms = _temp_terms(recording, model)
        elif not (is_zero(model) or tab.empty):
            self.kind = "kernel" if self._plan() else "series"

    def _plan(self) -> bool:
        """The arguments of :func:`eits._numeric.subtract_bias` (a model without
        temperature); False when its periods are not sorted and apart, where
        :func:`bias_series` overwrites one period's line with the next."""
        b = _bias_terms(self.rec, self.model)
        start, stop = b["start"], b["stop"]
        if np.any(stop < start) or np.any(start[1:] < stop[:-1]):
            return False
        edges = np.zeros(0, np.int64) if b["edges"] is None else np.asarray(b["edges"],
                                                                            np.int64)
        if np.any(np.diff(np.clip(edges, 0, self.rec.n_samples)) < 0):
            return False
        empty = np.zeros((0, 3))
        lines = b["lines"]
        self.edges, self.start, self.stop = edges, start, stop
        self.args = (
            np.zeros((1, 3), np.float32) if b["values"] is None
            else np.ascontiguousarray(b["values"], np.float32),
            np.zeros(0) if b["kt"] is None else b["kt"],
            empty.T if b["kv"] is None else np.ascontiguousarray(b["kv"].T))
        self.lines = (np.ascontiguousarray(b["alpha"] if lines else empty, np.float64),
                      np.ascontiguousarray(b["beta"] if lines else empty, np.float64))
        return True

    def rows(self, k0: int, gyr: np.ndarray, t_s: np.ndarray,
             out: np.ndarray | None = None) -> np.ndarray:
        """The corrected rate of samples ``k0:k0 + len(gyr)`` (``gyr`` float32 (m, 3),
        ``t_s`` their times) into ``out`` (new if None; may be ``gyr``: in place), in one
        compiled pass (two halves on two cores); NMNI zeros inside the still periods."""
        gyr = np.asarray(gyr)
        t = np.asarray(t_s)
        m = len(gyr)
        out = np.empty_like(gyr) if out is None else np.asarray(out)
        if self.kind == "temperature":
            if out is not gyr:
                out[...] = gyr
            # the blocks around the rows (the interpolation's brackets: the same values)
            j0 = max(int(np.searchsorted(self.mid, k0, "left")) - 1, 0)
            j1 = min(int(np.searchsorted(self.mid, k0 + m - 1, "right")) + 1, len(self.mid))
            args = (out, self.mid[j0:j1] - k0, self.temp[j0:j1], t, *self.terms)
            run_halves(lambda i0, i1: subtract_temp_bias(*args, i0, i1), m)
        elif self.kind == "kernel":
            args = (gyr, out, t, float(self.rec.t_s[0]), np.clip(self.edges - k0, 0, m),
                    *self.args, self.start - k0, self.stop - k0, *self.lines)
            run_halves(lambda i0, i1: subtract_bias(*args, i0, i1), m)
        elif self.kind == "series":
            np.subtract(gyr, _bias_rows(self.rec, self.model, k0, k0 + m, t), out=out)
        elif out is not gyr:
            out[...] = gyr
        _zero_periods(out, self.model, k0)
        return out


def corrected_chunks(src: Chunks, model: DriftModel) -> Mapped:
    """``src`` whose chunks carry their rate drift-corrected (:class:`Correction`, a copy
    per chunk): what the epochs and the figures read after the chain, the source left
    uncorrected for the model comparison."""
    corr = Correction(src.meta, model)
    return Mapped(src, lambda k0, c: c.replace(gyr_dps=corr.rows(k0, c.gyr_dps, c.t_s)))


def corrected_read(src: Chunks, model: DriftModel):
    """The estimator's ``read(k0, k1) -> (acc_g, gyr_dps, t_s)`` (:meth:`Chunks.read`)
    with the rate drift-corrected on the fly (:class:`Correction`): no corrected copy of
    the whole rate, and the source stays as it is."""
    corr = Correction(src.meta, model)
    copies = not isinstance(src, InMemory)  # (select copies an OnDisk's rows: correct them)

    def read(k0: int, k1: int):
        r = src.select(k0, k1)
        return r.acc_g, corr.rows(k0, r.gyr_dps, r.t_s, r.gyr_dps if copies else None), r.t_s

    return read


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


def corrected_rate(recording: Recording | Chunks, model: DriftModel, start: int = 0,
                   stop: int | None = None) -> np.ndarray:
    """``gyr - bias`` (float32) of samples ``start:stop`` (default all) as :func:`apply`
    gives it, without the bias series: one compiled pass (:class:`Correction`) into a new
    array; the same float32 values."""
    src = as_chunks(recording)
    return corrected_read(src, model)(start, src.n_samples if stop is None else stop)[1]


def _zero_periods(gyr: np.ndarray, model: DriftModel, k0: int = 0) -> None:
    """NMNI: the rate is zero inside the still periods (no motion, no integration); ``gyr``
    holds the samples from ``k0``."""
    if model.zero_in_periods and not model.table.empty:
        for s0, s1 in zip(model.table["start"], model.table["stop"], strict=True):
            a, b = max(int(s0) - k0, 0), min(int(s1) - k0, len(gyr))
            if b > a:
                gyr[a:b] = 0.0


def correct(recording: Recording | Chunks, model: DriftModel, *,
            inplace: bool = False) -> Recording | Chunks:
    """The recording with its gyroscope drift-corrected (history records the model).

    With ``inplace`` the gyroscope array is overwritten (one copy of 24 h in memory); a
    :class:`Chunks` is corrected only so, chunk by chunk (its writable chunks), and is
    returned.
    """
    history = (f"drift: {model.name}",)
    if isinstance(recording, Chunks):
        if not inplace:
            raise ValueError("drift.correct: a Chunks is corrected in place only "
                             "(inplace=True), or on the fly by corrected_read")
        corr = Correction(recording.meta, model)
        for k0, c in recording.chunks(writable=True):
            corr.rows(k0, c.gyr_dps, c.t_s, out=c.gyr_dps)
        if hasattr(recording, "replace_header"):
            recording.replace_header(history=recording.meta.history + history)
        else:
            recording.meta = recording.meta.replace(history=recording.meta.history + history)
        return recording
    if not inplace:
        gyr, _ = apply(recording, model)
    else:
        gyr = Correction(recording, model).rows(0, recording.gyr_dps, recording.t_s,
                                                out=recording.gyr_dps)
    return recording.replace(gyr_dps=gyr, history=recording.history + history)
