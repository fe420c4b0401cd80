"""Still (stationary) periods: automatic detection and reviewed CSV files.

The detector works on non-overlapping windows (``window_s``): a window is still when
the gyroscope's standard deviation on every axis, the accelerometer's standard
deviation (norm of the per-axis values) and the gyroscope's mean on every axis stay
under their thresholds; runs of still windows lasting ``min_duration_s`` or more are
the periods. It follows the structure of VQF's rest detection (deviation from a
short-term mean, an absolute gyro limit, a minimum duration; Laidig & Seel 2023) with
windowed statistics instead of a Butterworth low-pass, so it is vectorised and exactly
reproducible. The absolute gyro limit sits above any plausible zero bias (the bias is
what the still periods are used to measure). Without a gyroscope (an AX3) a window is
still when the accelerometer's scatter is under its threshold (at least its noise floor's
``acc_noise_factor`` times) and gravity's direction turns slower than the same absolute
limit (:func:`_gravity_turn_dps`); the periods then carry no rate (NaN) and are not tested
for a bias.
"""

from __future__ import annotations

import os
from dataclasses import dataclass

import numpy as np
import pandas as pd

from eits._numeric import background, segment_means, window_stats
from eits.chunks import Chunks, InMemory
from eits.io import Recording

PERIOD_COLUMNS = [
    "start", "stop", "t_start_s", "t_end_s", "duration_s", "gyr_x_dps", "gyr_y_dps", "gyr_z_dps",
    "temp_c", "grav_x", "grav_y", "grav_z",
]
GYR_MEAN_COLUMNS = ["gyr_x_dps", "gyr_y_dps", "gyr_z_dps"]


@dataclass(frozen=True)
class StationaryParams:
    """Parameters of :func:`detect`.

    Attributes
    ----------
    window_s : float, default 0.5
        Window length, s (VQF low-pass time constant: 0.5 s).
    gyr_std_threshold_dps : float, default 0.4
        Largest per-axis gyro standard deviation in a still window, deg/s (4x the AX6
        noise of 0.1 deg/s at 200 Hz: a breath of 0.3 deg at 0.4 Hz, the deepest and
        fastest simulated, adds up to 0.27 deg/s in a 0.5 s window).
    acc_std_threshold_g : float, default 0.01
        Largest accelerometer standard deviation (norm over axes) in a still window, g.
    gyr_abs_threshold_dps : float, default 2.0
        Largest per-axis absolute mean gyro in a still window, deg/s (VQF restThGyr).
    min_duration_s : float, default 1.5
        Shortest still period, s (VQF restMinT).
    acc_noise_factor : float, default 2.0
        Without a gyroscope the scatter limit is at least this times the recording's own
        noise floor (the 1st percentile of its windows' scatter, windows of zero scatter,
        a stuck stretch, left out): an AX3's accelerometer (about 8-10 mg over three axes
        in the quietest windows of the real AX3 files of ``../shared/data/external``,
        2.5-3 mg on an AX6) sits near ``acc_std_threshold_g``, which alone would find no
        still window on it. The scatter of noise-only windows of ``n`` samples is ``sigma``
        times the root of a chi-square of ``3 (n - 1)`` degrees of freedom over ``n``: at
        25 Hz (12 samples, 33 degrees) its 1st percentile is 0.73 of its median and its
        99th 1.30, so twice the 1st percentile keeps 99 % of a rest's windows at every rate
        from 25 Hz (more samples narrow it).
    acc_std_max_g : float, default 0.03
        ... and never above this, g (a vibrating bed would otherwise set its own floor).

    The selection of :func:`still_periods` (the set the drift model is fitted on):

    min_period_s : float, default 3.0
        Still periods shorter than this are not used to measure the bias, s.
    outlier_dps : float, default 0.03
        A period whose mean rate differs from the median of its neighbours (after the
        temperature effect) by more than this and by more than 4 robust standard
        deviations is not still: a slow, smooth turn (the bed being turned, say) can pass
        the still test because its rate is below the absolute threshold. Such periods are
        dropped, deg/s.
    outlier_neighbours : int, default 4
        Periods on each side forming the neighbourhood of that test.
    refine_dps : float, default 0.1
        Windows of a period whose mean rate over ``refine_window_s`` is further than this
        from the period's median are cut out (:func:`refine`): the slow ends of a smooth
        turn (a rotation of more than ``refine_dps * refine_window_s``, 0.8 deg) must not be
        integrated as zero, deg/s.
    refine_window_s : float, default 8
        The mean rate of that test is taken over this long, s: at least a breath (0.125 Hz
        and faster), so breathing's rate, which swings by up to 0.75 deg/s for a nod of
        0.3 deg at 0.4 Hz but returns, leaves at most ``2 * nod / refine_window_s``
        (0.075 deg/s) in it and a living head's still periods are kept.
    temp_smooth_s : float, default 120
        Moving average of the recorded temperature for the outlier test's temperature
        term, s (it is stored in 0.29 deg C steps).
    """

    window_s: float = 0.5
    gyr_std_threshold_dps: float = 0.4
    acc_std_threshold_g: float = 0.01
    gyr_abs_threshold_dps: float = 2.0
    min_duration_s: float = 1.5
    acc_noise_factor: float = 2.0
    acc_std_max_g: float = 0.03
    min_period_s: float = 3.0
    outlier_dps: float = 0.03
    outlier_neighbours: int = 4
    refine_dps: float = 0.1
    refine_window_s: float = 8.0
    temp_smooth_s: float = 120.0


def detect(recording: Recording | Chunks, params: StationaryParams | None = None
           ) -> pd.DataFrame:
    """Find still periods.

    ``recording`` may be a :class:`~eits.chunks.Chunks`: the window statistics come from
    one pass over chunks whose edges fall on the windows (:func:`_window_features`), the
    runs, the gap rule and the noise floor are decided on them, and the periods' means
    are read a chunk (or a period) at a time (:func:`_range_means`): the whole run's
    result to the last bit. Held: five float64 numbers a window of ``window_s`` (32 MB for
    79.4 M samples at 200 Hz).

    Returns
    -------
    DataFrame
        One row per period, columns :data:`PERIOD_COLUMNS`: sample range
        (``start``, ``stop`` exclusive), times, duration, mean gyro per axis (deg/s),
        mean temperature (deg C), mean gravity direction in the sensor frame (unit).
    """
    return _detect(recording, params or StationaryParams())[0]


def _source(recording: Recording | Chunks) -> Chunks:
    """A :class:`~eits.chunks.Chunks` of ``recording`` (a Recording: one chunk, itself)."""
    return recording if isinstance(recording, Chunks) else \
        InMemory(recording, recording.n_samples)


def _window_features(src: Chunks, w: int) -> tuple:
    """What :func:`detect` reads of each window of ``w`` samples from sample 0:
    ``(mean, gyr_sd_max, acc_sd)``. ``mean``: the gyroscope's per-axis mean (windows, 3),
    or without a gyroscope the accelerometer's; ``gyr_sd_max``: the largest per-axis
    standard deviation of the gyroscope (None without); ``acc_sd``: the norm of the
    accelerometer's per-axis standard deviations. One pass over chunks whose edges are
    multiples of ``w`` fills them (the gyroscope's kernel beside the accelerometer's on
    two cores): each window is the whole run's (the same kernel on the same samples), and
    only these 5 (or 4) float64 numbers a window are kept."""
    nw = src.n_samples // w
    gyro = src.has_gyroscope
    mean = np.zeros((nw, 3))
    gyr_sd_max = np.zeros(nw) if gyro else None
    acc_sd = np.zeros(nw)
    for k0, c in src.chunks(align=w):
        if gyro:
            wait = background(window_stats, c.acc_g, w)  # beside the gyroscope's
            try:
                m, gs = window_stats(c.gyr_dps, w)
            finally:
                as_ = wait()[1]
        else:
            m, as_ = window_stats(c.acc_g, w)
        r = slice(k0 // w, k0 // w + len(m))
        mean[r] = m
        acc_sd[r] = np.linalg.norm(as_, axis=1)
        if gyro:
            gyr_sd_max[r] = gs.max(axis=1)
        del c  # unmapped before the next chunk is mapped
    return mean, gyr_sd_max, acc_sd


def _detect(recording: Recording | Chunks, p: StationaryParams
            ) -> tuple[pd.DataFrame, np.ndarray | None]:
    """:func:`detect`, and the gyroscope's window means (:func:`refine` uses them; None
    without a gyroscope)."""
    src = _source(recording)
    fs = src.fs_hz
    w = max(2, int(round(p.window_s * fs)))
    mean, gyr_sd_max, scatter = _window_features(src, w)
    gm = mean if src.has_gyroscope else None
    if gm is None:
        moving = scatter[scatter > 0]  # a stuck (flat) stretch is no noise floor
        floor = float(np.percentile(moving, 1)) if len(moving) else 0.0
        limit = max(p.acc_std_threshold_g, min(p.acc_noise_factor * floor, p.acc_std_max_g))
        still = ((scatter < limit)
                 & (_gravity_turn_dps(mean, p.window_s) < p.gyr_abs_threshold_dps))
    else:
        still = (
            (gyr_sd_max < p.gyr_std_threshold_dps)
            & (scatter < p.acc_std_threshold_g)
            & (np.abs(gm).max(axis=1) < p.gyr_abs_threshold_dps)
        )
    # windows that straddle a gap are not still (the gaps' sample indices: the whole
    # recording's, as the windows')
    for g in src.meta.qc.get("gaps", pd.DataFrame()).itertuples():
        k = int(g.after_sample) // w
        still[max(0, k - 1) : k + 1] = False
    edges = np.flatnonzero(np.diff(np.concatenate([[0], still.view(np.int8), [0]])))
    w0, w1 = edges[::2], edges[1::2]
    keep = (w1 - w0) * w / fs >= p.min_duration_s
    w0, w1 = w0[keep], w1[keep]
    return _periods_table(src, w0 * w, w1 * w), gm


def _gravity_turn_dps(acc_mean_g: np.ndarray, window_s: float) -> np.ndarray:
    """How fast gravity's direction turns at each window, deg/s: the larger of the angles to
    the previous and the next window's mean direction over ``window_s``. Without a
    gyroscope this stands in for the gyroscope's absolute limit: a slow turn that keeps
    the accelerometer's scatter small still moves gravity (all but a turn about the
    vertical, which no accelerometer sees)."""
    u = acc_mean_g / np.maximum(np.linalg.norm(acc_mean_g, axis=1, keepdims=True), 1e-12)
    step = np.degrees(np.arccos(np.clip(np.sum(u[1:] * u[:-1], axis=1), -1.0, 1.0))) / window_s
    if not len(step):
        return np.zeros(len(u))
    return np.maximum(np.concatenate([[step[0]], step]), np.concatenate([step, [step[-1]]]))


def still_periods(recording: Recording | Chunks, params: StationaryParams | None = None,
                  periods: pd.DataFrame | None = None) -> tuple[pd.DataFrame, dict]:
    """The still periods the drift model uses: detected (or given), then selected.

    ``periods`` (e.g. a reviewed file read with :func:`read_periods`) replaces the
    detection; the selection is the same: periods shorter than ``min_period_s`` are
    dropped, then those whose bias disagrees with their neighbours'
    (:func:`consistent`), then each is trimmed where its rate departs from its median
    (:func:`refine`). Returns the periods and a dict of counts (``detected``,
    ``too_short``, ``rejected``, ``used``).
    """
    p = params or StationaryParams()
    recording = _source(recording)
    # the detection's window means and period means are reused below (the same kernels on
    # the same samples: the same values, without a second pass over 24 h)
    found, gm = _detect(recording, p) if periods is None else (periods, None)
    use = found[found["duration_s"] >= p.min_period_s] if len(found) else found
    info = {"detected": int(len(found)), "too_short": int(len(found) - len(use)),
            "rejected": 0}
    if not recording.has_gyroscope:  # no rate to test or trim: the accelerometer's periods
        info["used"] = int(len(use))
        return use.reset_index(drop=True), info
    if len(use) > 2 * p.outlier_neighbours:
        bias = None if periods is not None else use[GYR_MEAN_COLUMNS].to_numpy(np.float64)
        keep = _consistent(recording, use, p, bias)
        info["rejected"] = int((~keep).sum())
        use = use[keep]
    if len(use) and p.refine_dps > 0:
        use = _refine(recording, use, p.refine_dps, p.window_s, p.min_period_s, gm,
                      p.refine_window_s)
    info["used"] = int(len(use))
    return use.reset_index(drop=True), info


def temperature_slope_gls(temp_c: np.ndarray, bias_dps: np.ndarray,
                          mid_s: np.ndarray) -> np.ndarray:
    """Temperature slope of the bias per axis (deg/s per deg C) from consecutive-period
    differences, weights 1 / dt: generalised least squares for a bias that also wanders as
    a random walk, so the wander is not read as a temperature effect."""
    d_t = np.maximum(np.diff(mid_s), 1.0)
    d_temp = np.diff(temp_c)
    return (d_temp / d_t) @ np.diff(bias_dps, axis=0) / max(float((d_temp**2 / d_t).sum()),
                                                             1e-12)


def consistent(recording: Recording | Chunks, periods: pd.DataFrame,
               params: StationaryParams | None = None) -> np.ndarray:
    """Which periods' mean rate agrees with their neighbours' (after the temperature effect).

    The deviation of each period from the median of the ``outlier_neighbours`` kept periods
    on either side must stay within ``max(outlier_dps, 4 MAD)`` on every axis; the slope is
    re-fitted without the outliers found so far (three passes at most).
    """
    return _consistent(_source(recording), periods, params or StationaryParams())


def _consistent(src: Chunks, periods: pd.DataFrame, p: StationaryParams,
                bias: np.ndarray | None = None) -> np.ndarray:
    """:func:`consistent`; ``bias``: the periods' mean rates when known (else computed)."""
    start = periods["start"].to_numpy(np.int64)
    stop = periods["stop"].to_numpy(np.int64)
    if bias is None:
        bias = _range_means(src, start, stop, True)[1]
    temp = block_mean_temp(src.meta, start, stop, p.temp_smooth_s)
    mid = 0.5 * (src.times_at(start) + src.times_at(stop - 1))
    n = len(periods)
    keep = np.ones(n, dtype=bool)
    k = p.outlier_neighbours
    for _ in range(3):
        c1 = (temperature_slope_gls(temp[keep], bias[keep], mid[keep]) if keep.sum() > 2
              else np.zeros(3))
        r = bias - np.outer(temp, c1)
        idx = np.flatnonzero(keep)
        pos = np.searchsorted(idx, np.arange(n))
        dev = np.zeros((n, 3))
        for i in range(n):  # a loop over periods, not samples
            lo, hi = max(0, pos[i] - k), min(len(idx), pos[i] + k + 1)
            nb = idx[lo:hi]
            nb = nb[nb != i]
            if nb.size:
                dev[i] = r[i] - np.median(r[nb], axis=0)
        mad = 1.4826 * np.median(np.abs(dev[keep]), axis=0)
        thr = np.maximum(p.outlier_dps, 4 * mad)
        new = (np.abs(dev) <= thr).all(axis=1)
        if np.array_equal(new, keep):
            break
        keep = new
    return keep


def refine(recording: Recording | Chunks, periods: pd.DataFrame, max_dev_dps: float = 0.1,
           window_s: float = 0.5, min_duration_s: float = 1.5,
           mean_over_s: float = 8.0) -> pd.DataFrame:
    """Trim and split still periods where the mean rate departs from the period's bias.

    The absolute limit of :func:`detect` has to sit above any zero bias, so the slow start
    and end of a smooth turn (being wheeled, turning over slowly) can pass as still. Inside
    each period the ``window_s`` windows whose mean rate over ``mean_over_s`` (centred, cut
    at the period's ends) differs from the period's median of it by more than
    ``max_dev_dps`` on any axis are cut out; what remains in runs of at least
    ``min_duration_s`` is kept. Averaging over a breath keeps the still periods of a
    breathing head, whose rate oscillates about the bias: the mean rate of a stretch whose
    attitude holds is the bias.
    """
    return _refine(_source(recording), periods, max_dev_dps, window_s, min_duration_s,
                   mean_over_s=mean_over_s)


def _moving_mean(x: np.ndarray, k: int) -> np.ndarray:
    """Centred moving mean over ``k`` rows, the window cut at both ends (rows, float64)."""
    n = len(x)
    c = np.concatenate([np.zeros((1, x.shape[1])), np.cumsum(x, axis=0)])
    i = np.arange(n)
    lo = np.maximum(0, i - k // 2)
    hi = np.minimum(n, lo + k)
    lo = np.maximum(0, hi - k)
    return (c[hi] - c[lo]) / (hi - lo)[:, None]


def _refine(src: Chunks, periods: pd.DataFrame, max_dev_dps: float, window_s: float,
            min_duration_s: float, gm: np.ndarray | None = None,
            mean_over_s: float = 8.0) -> pd.DataFrame:
    """:func:`refine`; ``gm``: the gyroscope's means over windows of ``window_s`` when known
    (:func:`_detect`'s), else computed."""
    if not len(periods):
        return periods
    fs = src.fs_hz
    w = max(2, int(round(window_s * fs)))
    if gm is None:
        gm = _window_features(src, w)[0]
    nw = gm.shape[0]
    w0 = np.minimum(-(-periods["start"].to_numpy(np.int64) // w), nw)
    w1 = np.minimum(periods["stop"].to_numpy(np.int64) // w, nw)
    starts, stops = [], []
    k = max(1, int(round(mean_over_s / window_s)))
    for a, b in zip(w0, w1, strict=True):  # a loop over periods, not samples
        if b <= a:
            continue
        mm = _moving_mean(gm[a:b], k)
        ref = np.median(mm, axis=0)
        keep = (np.abs(mm - ref) <= max_dev_dps).all(axis=1)
        edges = np.flatnonzero(np.diff(np.concatenate([[0], keep.view(np.int8), [0]])))
        starts.append(a + edges[::2])
        stops.append(a + edges[1::2])
    r0 = np.concatenate(starts) if starts else np.zeros(0, np.int64)
    r1 = np.concatenate(stops) if stops else np.zeros(0, np.int64)
    long = (r1 - r0) * w / fs >= min_duration_s
    return _periods_table(src, r0[long] * w, np.minimum(r1[long] * w, src.n_samples))


def _range_means(src: Chunks, start: np.ndarray, stop: np.ndarray, gyro: bool) -> tuple:
    """Mean accelerometer and (with ``gyro``) gyroscope over each sample range
    ``[start, stop)``: ``(acc, gyr)``, (m, 3) float64 (``gyr`` None without).

    The ranges that lie inside one of ``src``'s chunks are averaged on that chunk, all of
    them at once; one that spans a chunk edge (a still night can) on a window of its own
    samples. Either way each mean is the compiled one-pass sum of its samples in order
    (:func:`eits._numeric.segment_means`), so it is the whole run's to the last bit; at most
    one chunk, or one range, is mapped at a time. Only the chunks that hold a range are read.
    """
    m = len(start)
    acc = np.zeros((m, 3))
    gyr = np.zeros((m, 3)) if gyro else None
    ranges = src.ranges()
    if not m or not ranges:
        return acc, gyr
    k0s = np.array([a for a, _ in ranges], np.int64)
    k1s = np.array([b for _, b in ranges], np.int64)
    ci = np.clip(np.searchsorted(k0s, start, "right") - 1, 0, len(ranges) - 1)
    inside = stop <= k1s[ci]
    groups = [(int(k0s[c]), int(k1s[c]), np.flatnonzero(inside & (ci == c)))
              for c in np.unique(ci[inside])]
    groups += [(int(start[i]), int(stop[i]), np.array([i])) for i in np.flatnonzero(~inside)]
    for a, b, sel in groups:
        for k0, c in src.chunks(start=a, stop=b, chunk_samples=max(1, b - a)):
            s0, s1 = start[sel] - k0, stop[sel] - k0
            if gyro:
                wait = background(segment_means, c.acc_g, s0, s1)  # two cores
                try:
                    gyr[sel] = segment_means(c.gyr_dps, s0, s1)
                finally:
                    acc[sel] = wait()
            else:
                acc[sel] = segment_means(c.acc_g, s0, s1)
            del c  # unmapped before the next is mapped
    return acc, gyr


def _periods_table(recording: Recording | Chunks, start: np.ndarray, stop: np.ndarray
                   ) -> pd.DataFrame:
    """Statistics of sample ranges, as a periods table (compiled one-pass means,
    :func:`_range_means`; times and temperatures from the whole recording's tables)."""
    src = _source(recording)
    start = np.asarray(start, dtype=np.int64)
    stop = np.asarray(stop, dtype=np.int64)
    t0, t1 = src.times_at(start), src.times_at(stop - 1)
    if len(start):
        a, g = _range_means(src, start, stop, src.has_gyroscope)
        if g is None:
            g = np.full((len(start), 3), np.nan)
        temp = block_mean_temp(src.meta, start, stop)
    else:
        g = a = np.zeros((0, 3))
        temp = np.zeros(0)
    a = a / np.maximum(np.linalg.norm(a, axis=1, keepdims=True), 1e-12)
    return pd.DataFrame(
        {
            "start": start, "stop": stop, "t_start_s": t0, "t_end_s": t1,
            "duration_s": t1 - t0,
            "gyr_x_dps": g[:, 0], "gyr_y_dps": g[:, 1], "gyr_z_dps": g[:, 2], "temp_c": temp,
            "grav_x": a[:, 0], "grav_y": a[:, 1], "grav_z": a[:, 2],
        },
        columns=PERIOD_COLUMNS,
    )


def summary(periods: pd.DataFrame, duration_s: float) -> pd.DataFrame:
    """Count, total and share of still time, and the duration distribution, as a table."""
    d = periods["duration_s"]
    rows = [
        ("still periods", f"{len(periods)}"),
        ("still time (h)", f"{d.sum() / 3600:.2f}"),
        ("share of the recording (%)", f"{100 * d.sum() / max(duration_s, 1e-9):.1f}"),
        ("periods shorter than 10 s", f"{int((d < 10).sum())}"),
        ("median duration (s)", f"{d.median():.1f}" if len(d) else "-"),
        ("longest (min)", f"{d.max() / 60:.1f}" if len(d) else "-"),
    ]
    return pd.DataFrame(rows, columns=["quantity", "value"]).set_index("quantity")


def block_mean_temp(recording: Recording, start, stop, smooth_s: float = 0.0) -> np.ndarray:
    """Mean temperature over sample ranges, from the blocks whose middle lies in each range
    (the nearest block for a range shorter than a block), deg C."""
    mid = recording.block_mid()
    temp = recording.block_temp_c(smooth_s)
    c = np.concatenate([[0.0], np.cumsum(temp)])
    i0 = np.searchsorted(mid, start)
    i1 = np.searchsorted(mid, stop)
    near = np.clip(np.searchsorted(mid, 0.5 * (np.asarray(start) + np.asarray(stop))), 0,
                   len(temp) - 1)
    n = i1 - i0
    return np.where(n > 0, (c[i1] - c[i0]) / np.maximum(n, 1), temp[near])


def write_periods(periods: pd.DataFrame, path: str | os.PathLike) -> None:
    """Write a reviewed selection as CSV (times in s since the epoch, device clock)."""
    from pathlib import Path

    Path(path).parent.mkdir(parents=True, exist_ok=True)
    periods[PERIOD_COLUMNS].to_csv(path, index=False, float_format="%.6f")


def read_periods(path: str | os.PathLike, recording: Recording | Chunks) -> pd.DataFrame:
    """Read periods from a CSV with at least ``t_start_s`` and ``t_end_s``.

    Sample ranges and statistics are recomputed from the recording, so a hand-edited
    file (times only) is enough. Raises ValueError naming the file and the row of a
    period that is empty or outside the recording.
    """
    df = pd.read_csv(path)
    missing = {"t_start_s", "t_end_s"} - set(df.columns)
    if missing:
        raise ValueError(f"{path}: missing column(s) {sorted(missing)}")
    t = recording.meta.t_s if isinstance(recording, Chunks) else recording.t_s
    tol = 0.25 / recording.fs_hz  # the CSV keeps microseconds: match the nearest sample
    start = np.searchsorted(t, df["t_start_s"].to_numpy() - tol, side="left")
    stop = np.searchsorted(t, df["t_end_s"].to_numpy() + tol, side="right")
    t0, t1 = df["t_start_s"].to_numpy(float), df["t_end_s"].to_numpy(float)
    bad = np.flatnonzero(~np.isfinite(t0) | ~np.isfinite(t1) | (t1 <= t0))
    if bad.size:
        raise ValueError(f"{path}: row {int(bad[0]) + 2}: t_end_s must be after t_start_s "
                         "(both numbers, s since 1970 on the device clock)")
    bad = np.flatnonzero((stop - start < 2) | (t1 < t[0]) | (t0 > t[-1]) | (t0 < t[0] - tol)
                         | (t1 > t[-1] + tol))
    if bad.size:
        raise ValueError(f"{path}: row {int(bad[0]) + 2} is empty or outside the recording "
                         f"({t[0]:.3f} .. {t[-1]:.3f} s)")
    order = np.argsort(t0, kind="stable")
    over = np.flatnonzero(t0[order][1:] < t1[order][:-1])
    if over.size:
        a, b = order[over[0]] + 2, order[over[0] + 1] + 2
        raise ValueError(f"{path}: rows {a} and {b} overlap; merge or trim them")
    return _periods_table(recording, start[order], stop[order])
