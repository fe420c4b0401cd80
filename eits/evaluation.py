"""Accuracy of orientation estimates: thesis eq. 6 on reference still periods, and errors
against simulated truth (heading and tilt).

Thesis eq. 6: with the sensor back in its known starting position (all angles 0), the RMSE
of each Euler angle over the reference periods is ``sqrt(mean(y_i^2))``; the thesis sums
the roll, pitch and yaw RMSE into one figure.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from eits.orientation.euler import euler
from eits.orientation.quaternion import qconj, qmul, rotate


def rmse_eq6(q: np.ndarray, reference: pd.DataFrame) -> pd.DataFrame:
    """Eq. 6 per reference period: RMSE of roll, pitch, yaw (deg) and their sum.

    ``reference`` has ``start`` and ``stop`` sample indices (and optionally ``t_start_s``);
    the last row, ``all``, pools the samples of all periods.
    """
    rows, pooled = [], []
    for r in reference.itertuples():
        e = euler(q[int(r.start) : int(r.stop)])
        pooled.append(e)
        rmse = np.sqrt(np.mean(e**2, axis=0))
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
    up = rotate(d, np.array([0.0, 0.0, 1.0]))
    tilt = np.degrees(np.arccos(np.clip(up[:, 2], -1.0, 1.0)))
    return heading, tilt


def errors_against_truth(q_est: np.ndarray, t_est: np.ndarray, truth,
                         align_s: float = 30.0) -> pd.DataFrame:
    """Heading and tilt error over time on the truth grid (deg).

    The estimate is taken at the sample nearest each truth time. Heading has no absolute
    reference without a magnetometer, so each estimate's constant heading offset over the
    first ``align_s`` seconds is removed (the same for every method compared).
    """
    k = np.clip(np.searchsorted(t_est, truth.t_s), 0, len(t_est) - 1)
    delta = qmul(np.asarray(q_est[k], np.float64), qconj(np.asarray(truth.q_head, np.float64)))
    heading, tilt = twist_swing(delta)
    first = truth.t_s - truth.t_s[0] < align_s
    off = np.degrees(np.angle(np.mean(np.exp(1j * np.radians(heading[first])))))
    heading = (heading - off + 180.0) % 360.0 - 180.0
    return pd.DataFrame({"t_s": truth.t_s, "heading_err_deg": heading, "tilt_err_deg": tilt})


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
    est, tru = est.iloc[:n], truth_ep.iloc[:n]
    ok = est["valid"].to_numpy() & tru["valid"].to_numpy()
    windows = windows or {"all": np.ones(n, dtype=bool)}
    out = {}
    for wname, mask in windows.items():
        m = ok & np.asarray(mask)[:n]
        for form in ("gravity", "thesis"):
            hs = []
            for df in (est[m], tru[m]):
                up = df[["up_x", "up_y", "up_z"]].to_numpy(np.float64)
                zr = df[["zref_x", "zref_y", "zref_z"]].to_numpy(np.float64)
                d = direction_deg(up) if form == "gravity" else thesis_direction_deg(zr)
                hs.append(sector_histogram(d, tilt_deg(up), sectors, rings_deg))
            out[(wname, form)] = 100 * histogram_difference(*hs)
    return out
