"""Accuracy of orientation estimates: thesis eq. 6 on reference still periods, and errors
against simulated truth (heading and tilt).

Thesis eq. 6: with the sensor back in its known starting position (all angles 0), the RMSE
of each Euler angle over the reference periods is ``sqrt(mean(y_i^2))``; the thesis sums
the roll, pitch and yaw RMSE into one figure. Yaw is unwrapped along the recording
relative to an anchor estimate (:func:`rmse_eq6`), so a 360 deg drift is not scored as
none.
"""

from __future__ import annotations

import numpy as np
import pandas as pd
from numba import njit

from eits.orientation.euler import euler
from eits.orientation.quaternion import qconj, qmul


def relative_heading_deg(q: np.ndarray, anchor: np.ndarray) -> np.ndarray:
    """Heading of ``q`` relative to ``anchor`` (deg), unwrapped over time.

    Two estimates of the same motion differ by a slowly varying rotation in the reference
    frame, ``q anchor^-1 = D`` (their drifts; the motion cancels), and the accelerometer
    keeps its tilt small, so the twist of ``D`` about the reference z axis,
    ``2 atan2(D_z, D_w)``, changes slowly and unwraps without ambiguity (changes between
    consecutive samples wrapped to (-180, 180] and summed). The heading of one estimate
    alone cannot be unwrapped: a real motion that leaves and returns to the same pose
    (through orientations on the side or upside down) can wind its heading by 360 deg.
    """
    d = qmul(np.asarray(q, np.float64), qconj(np.asarray(anchor, np.float64)))
    psi = np.degrees(2 * np.arctan2(d[:, 3], d[:, 0]))
    psi = (psi + 180.0) % 360.0 - 180.0
    if len(psi) < 2:
        return psi
    steps = (np.diff(psi) + 180.0) % 360.0 - 180.0
    return psi[0] + np.concatenate([[0.0], np.cumsum(steps)])


def rmse_eq6(q: np.ndarray, reference: pd.DataFrame, *, anchor: np.ndarray | None = None,
             step: int = 10) -> pd.DataFrame:
    """Eq. 6 per reference period: RMSE of roll, pitch, yaw (deg) and their sum.

    ``reference`` has ``start`` and ``stop`` sample indices (and optionally ``t_start_s``);
    the last row, ``all``, pools the samples of all periods.

    Yaw wraps: scored wrapped, as a plain reading of eq. 6 would, the sum is not monotonic
    in drift (a model that drifts by 360 deg scores 0). With ``anchor`` (another estimate
    of the same recording, e.g. the report's own model) the yaw is **unwrapped**: the
    anchor's wrapped yaw plus the heading of ``q`` relative to it, unwrapped along the
    recording (:func:`relative_heading_deg`), so a heading that drifted by 360 deg more
    than the anchor's scores 360 more. Whole turns of the anchor's own drift cannot be
    seen (its yaw stays wrapped): choose a drift-corrected anchor. Roll and pitch are the
    wrapped Euler angles (gravity bounds them). Angles are taken every ``step``-th sample
    (20 Hz at 200 Hz) inside the reference periods; the relative heading is unwrapped
    along every ``20 step``-th sample (1 s at 200 Hz) from the first one on, through
    the scored samples (a drift of less than 180 deg/s unwraps the same as on every
    ``step``-th sample).
    """
    q = np.asarray(q)
    step = max(1, int(step))
    n = len(q)
    # the scored samples: every step-th sample of the recording inside each period
    parts = [np.arange(-(-int(r.start) // step) * step, min(int(r.stop), n), step)
             for r in reference.itertuples()]
    idx = np.concatenate(parts) if parts else np.zeros(0, np.int64)
    ang = euler(q[idx]) if len(idx) else np.zeros((0, 3))
    if anchor is not None and len(idx):
        a = np.asarray(anchor)
        # unwrapped along a 20-step grid through the recording plus the scored samples:
        # the relative heading changes slowly (drift), so the coarser grid unwraps it
        # exactly as every step-th sample would, at a fraction of the cost
        end = int(idx.max()) + 1
        grid = np.union1d(np.arange(0, end, 20 * step), idx)
        rel = relative_heading_deg(q[grid], a[grid])
        ang[:, 2] = euler(a[idx])[:, 2] + rel[np.searchsorted(grid, idx)]
    bounds = np.cumsum([0] + [len(x) for x in parts])
    rows, pooled = [], []
    for i, r in enumerate(reference.itertuples()):
        e = ang[bounds[i]:bounds[i + 1]]
        pooled.append(e)
        rmse = np.sqrt(np.mean(e**2, axis=0)) if len(e) else np.full(3, np.nan)
        rows.append((getattr(r, "t_start_s", np.nan), *rmse, rmse.sum()))
    e = np.vstack(pooled) if pooled else np.zeros((0, 3))
    rmse = np.sqrt(np.mean(e**2, axis=0)) if len(e) else np.full(3, np.nan)
    rows.append((np.nan, *rmse, rmse.sum()))
    idx = [*range(len(reference)), "all"]
    return pd.DataFrame(rows, index=idx, columns=["t_start_s", "roll_deg", "pitch_deg",
                                                  "yaw_deg", "sum_deg"])


def twist_swing(delta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Heading (rotation about reference z) and tilt (deg) of error rotations ``delta``.

    ``delta = q_est * conj(q_true)`` rotates the true reference-frame attitude into the
    estimated one; its twist about z is the heading error (wrapped to (-180, 180]) and the
    angle between the rotated and true up-vectors is the tilt error.
    """
    d = np.asarray(delta, dtype=np.float64)
    heading = np.degrees(2 * np.arctan2(d[:, 3], d[:, 0]))
    heading = (heading + 180.0) % 360.0 - 180.0
    # z component of the rotated up-vector of a unit quaternion: 1 - 2 (x^2 + y^2)
    up_z = 1.0 - 2.0 * (d[:, 1] ** 2 + d[:, 2] ** 2) / np.einsum("ij,ij->i", d, d)
    tilt = np.degrees(np.arccos(np.clip(up_z, -1.0, 1.0)))
    return heading, tilt


@njit(cache=True, nogil=True, error_model="numpy")
def _twist_swing_of_product(q_est, k, conj):  # pragma: no cover - compiled
    """:func:`twist_swing` of ``q_est[k] * conj`` (float64), one pass without the
    intermediate quaternions (the arithmetic of :func:`eits.orientation.quaternion.qmul`
    and :func:`twist_swing`; a zero quaternion gives NaN, as numpy does)."""
    n = k.shape[0]
    heading = np.empty(n)
    tilt = np.empty(n)
    to_deg = 180.0 / np.pi
    for i in range(n):
        j = k[i]
        pw, px, py, pz = (np.float64(q_est[j, 0]), np.float64(q_est[j, 1]),
                          np.float64(q_est[j, 2]), np.float64(q_est[j, 3]))
        qw, qx, qy, qz = conj[i, 0], conj[i, 1], conj[i, 2], conj[i, 3]
        dw = pw * qw - px * qx - py * qy - pz * qz
        dx = pw * qx + px * qw + py * qz - pz * qy
        dy = pw * qy - px * qz + py * qw + pz * qx
        dz = pw * qz + px * qy - py * qx + pz * qw
        h = np.arctan2(dz, dw) * 2.0 * to_deg
        heading[i] = (h + 180.0) % 360.0 - 180.0
        up_z = 1.0 - 2.0 * (dx * dx + dy * dy) / (dw * dw + dx * dx + dy * dy + dz * dz)
        tilt[i] = np.arccos(min(max(up_z, -1.0), 1.0)) * to_deg
    return heading, tilt


def truth_samples(t_est, truth) -> np.ndarray:
    """The estimate's sample nearest each truth time (the first at or after it, clipped;
    int32 below 2^31 samples): ``t_est`` the sample times, or the recording in chunks
    (:class:`eits.chunks.Chunks`: its times searched a chunk at a time)."""
    from eits.chunks import Chunks

    k = t_est.searchsorted(truth.t_s) if isinstance(t_est, Chunks) else \
        np.searchsorted(t_est, truth.t_s)
    n = t_est.n_samples if isinstance(t_est, Chunks) else len(t_est)
    np.clip(k, 0, n - 1, out=k)  # (in place: 62 MB at 9 days of a 10 Hz truth)
    return k.astype(np.int32) if n <= np.iinfo(np.int32).max else k  # (half of that)


def truth_grid(t_est, truth) -> tuple[np.ndarray, np.ndarray]:
    """:func:`truth_samples` and the truth's conjugate (float64): what
    :func:`errors_against_truth` needs of the truth, computed once for many estimates of
    the same recording."""
    return truth_samples(t_est, truth), qconj(np.asarray(truth.q_head, np.float64))


def errors_against_truth(q_est: np.ndarray, t_est: np.ndarray, truth,
                         align_s: float = 30.0, *, grid=None) -> pd.DataFrame:
    """Heading and tilt error over time on the truth grid (deg).

    The estimate is taken at the sample nearest each truth time. Heading has no absolute
    reference without a magnetometer, so each estimate's constant heading offset over the
    first ``align_s`` seconds of the worn truth is removed (the same for every method
    compared). Where the truth has no head orientation (NaN: before surgery, off the
    head) the errors are NaN. ``grid``: :func:`truth_grid` of ``t_est`` and ``truth``
    (computed here if not given).
    """
    k, conj = grid if grid is not None else truth_grid(t_est, truth)
    heading, tilt = _twist_swing_of_product(q_est, k, conj)
    # the truth is NaN where no head carries the sensor (before surgery, off the head):
    # the heading offset comes from the first align_s seconds of the worn truth
    ok = np.isfinite(heading)
    first = ok & (truth.t_s - truth.t_s[ok][0] < align_s) if ok.any() else ok
    off = np.degrees(np.angle(np.mean(np.exp(1j * np.radians(heading[first]))))) \
        if first.any() else 0.0
    heading = (heading - off + 180.0) % 360.0 - 180.0
    return pd.DataFrame({"t_s": truth.t_s, "heading_err_deg": heading, "tilt_err_deg": tilt})


def scores_against_truth(rows_at, k: np.ndarray, truth, align_s: float = 30.0, *,
                         keep_every: int = 1, rows: int | None = None
                         ) -> tuple[dict[str, float], pd.DataFrame]:
    """:func:`errors_against_truth` and the :func:`rms` of its two columns, in bounded
    memory: the truth is taken ``rows`` rows at a time (default
    :data:`eits.epochs.TRUTH_ROWS`, 29 h at 10 Hz), so an estimate of days is scored
    without the whole grid's copies (its rows, their conjugates, the errors: 1 GB at the
    AX6's 4.6 days).

    ``rows_at(idx)`` gives the estimate's rows at the sorted sample indices ``idx`` (an
    array's ``q[idx]``, or a file read a chunk at a time); ``k`` is :func:`truth_grid`'s.
    Returns the RMS (``heading_rms_deg``, ``tilt_rms_deg``) and every ``keep_every``-th
    row of the error series (``t_s`` and the two errors, float64), the rows
    ``errors_against_truth(...)[::keep_every]``. The heading offset is the same (the first
    ``align_s`` s of the worn truth, gathered over slices in order). The RMS is
    ``sqrt(sum x^2 / n)`` with the sums of the slices added: in one slice (a day at
    10 Hz) the value of ``rms(errors_against_truth(...))`` to the last bit, in several
    within rounding (1e-15 relative).
    """
    from eits.epochs import TRUTH_ROWS

    n, every = len(k), max(1, int(keep_every))
    step = max(every, (int(rows or TRUTH_ROWS) // every) * every)  # kept rows: global
    slices = [(a, min(n, a + step)) for a in range(0, n, step)]
    t = np.asarray(truth.t_s, np.float64)

    def errors(a, b):  # the slice's errors, its rows taken an eighth of a slice at a time
        heading, tilt = np.empty(b - a), np.empty(b - a)
        sub = max(1, step // 8)
        for c in range(a, b, sub):
            d = min(b, c + sub)
            conj = qconj(np.asarray(truth.q_head[c:d], np.float64))
            heading[c - a:d - a], tilt[c - a:d - a] = _twist_swing_of_product(
                rows_at(k[c:d]), np.arange(d - c), conj)
        return heading, tilt

    # the heading offset: the first align_s seconds of the worn truth, in order (the
    # slices from the worn start on are kept for the scores: one or two)
    first_h, t_first, done = [], None, {}
    for a, b in slices:
        heading, tilt = errors(a, b)
        ok = np.isfinite(heading)
        if t_first is None and ok.any():
            t_first = t[a:b][ok][0]
        if t_first is not None:
            done[a] = heading, tilt
            first_h.append(heading[ok & (t[a:b] - t_first < align_s)])
            if t[b - 1] - t_first >= align_s:
                break
    first = np.concatenate(first_h) if first_h else np.zeros(0)
    off = np.degrees(np.angle(np.mean(np.exp(1j * np.radians(first))))) \
        if len(first) else 0.0
    sums = {"heading_err_deg": [0.0, 0], "tilt_err_deg": [0.0, 0]}
    kept = {"t_s": [], "heading_err_deg": [], "tilt_err_deg": []}
    for a, b in slices:
        heading, tilt = done.pop(a) if a in done else errors(a, b)
        heading = (heading - off + 180.0) % 360.0 - 180.0
        for name, x in (("heading_err_deg", heading), ("tilt_err_deg", tilt)):
            ok = np.isfinite(x)
            sums[name][0] += np.sum(x[ok] ** 2)
            sums[name][1] += int(ok.sum())
            kept[name].append(x[::every].copy())  # (a view would keep the slice's)
        kept["t_s"].append(t[a:b:every])
    scores = {f"{name[:-8]}_rms_deg": float(np.sqrt(s / c)) if c else float("nan")
              for name, (s, c) in sums.items()}
    series = pd.DataFrame({c: np.concatenate(v) if v else np.zeros(0)
                           for c, v in kept.items()}, copy=False)
    return scores, series


def rms(x) -> float:
    """Root mean square, ignoring NaN."""
    x = np.asarray(x, dtype=np.float64)
    ok = np.isfinite(x)
    return float(np.sqrt(np.mean(x[ok] ** 2))) if ok.any() else float("nan")


def reference_table(recording, periods_min, margin_s: float = 10.0) -> pd.DataFrame:
    """Reference still periods (minutes from the start, as in the registry) as sample ranges,
    shrunk by ``margin_s`` at both ends (the sensor is put down and let go at the edges)."""
    t = recording.t_s - recording.t_s[0]
    rows = []
    for a, b in periods_min:
        s0 = int(np.searchsorted(t, a * 60 + margin_s))
        s1 = int(np.searchsorted(t, b * 60 - margin_s))
        if s1 - s0 > 10:
            rows.append((s0, s1, float(t[s0])))
    return pd.DataFrame(rows, columns=["start", "stop", "t_start_s"])


def sector_differences(est: pd.DataFrame, truth_ep: pd.DataFrame, windows: dict | None = None,
                       sectors: int = 12, rings_deg=(30.0, 60.0, 90.0)) -> dict:
    """Sector-histogram difference from the truth (% of time, half the L1 distance of the
    normalised histograms) for the gravity and the thesis forms, per window.

    ``windows`` maps a name to a boolean epoch mask (default: all epochs).
    """
    from eits.posture import (
        direction_deg,
        histogram_difference,
        sector_histogram,
        thesis_direction_deg,
        tilt_deg,
    )

    n = min(len(est), len(truth_ep))
    ok = est["valid"].to_numpy()[:n] & truth_ep["valid"].to_numpy()[:n]
    windows = windows or {"all": np.ones(n, dtype=bool)}
    # each table's directions and tilt once (elementwise: the values of each window's rows;
    # a frame's rows copied per window and form were 140 MB at 9 days of epochs)
    forms = []
    for df in (est, truth_ep):
        up = df[["up_x", "up_y", "up_z"]].to_numpy(np.float64)[:n]
        zr = df[["zref_x", "zref_y", "zref_z"]].to_numpy(np.float64)[:n]
        forms.append({"gravity": direction_deg(up), "thesis": thesis_direction_deg(zr),
                      "tilt": tilt_deg(up)})
        del up, zr
    out = {}
    for wname, mask in windows.items():
        m = ok & np.asarray(mask)[:n]
        for form in ("gravity", "thesis"):
            hs = [sector_histogram(f[form][m], f["tilt"][m], sectors, rings_deg)
                  for f in forms]
            out[(wname, form)] = 100 * histogram_difference(*hs)
    return out
