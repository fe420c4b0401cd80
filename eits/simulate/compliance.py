"""The true compliance of a simulated patient with a regimen, hour by hour and day by day.

From the truth alone (:class:`~eits.simulate.truth.Truth`: the true head orientation and
the sensor's status every second), never from the pipeline, with the definitions of
:mod:`eits.regimen` (:func:`~eits.regimen.hours_of`, :func:`~eits.regimen.day_status`), so
the pipeline's tables can be held against these cell by cell. An epoch counts (is
*recorded*) when the sensor is "worn" and the truth has a head orientation in it; the time
after the recording stopped (a battery that ran out) has no epochs, so it is unrecorded,
never in position or out of it. Tilt from supine is ``arccos(u_z)`` of the mean upward
direction over the epoch, as the pipeline takes it.
"""

from __future__ import annotations

import math

import numpy as np
import pandas as pd

from eits.config.regimen import Regimen


def surgery_end_of(truth) -> pd.Timestamp:
    """The end of surgery of a simulated patient (device clock): ``pre_surgery_h`` after the
    start of its recording."""
    t_s = float(truth.t0_epoch_s) + float(truth.params.get("pre_surgery_h", 0.0)) * 3600.0
    return pd.Timestamp(round(t_s * 1e6), unit="us")


def true_epochs(truth, surgery_end=None, epoch_s: float = 1.0) -> pd.DataFrame:
    """Epochs from the end of surgery to the end of the recording: ``hours_since_surgery``
    (each epoch's start), ``counted`` (status "worn" at its start and a head orientation in
    it) and ``tilt_deg`` (of the epoch's mean upward direction, as
    :func:`eits.epochs.truth_epochs` takes it; here in closed form, ``u = R^T e_z =
    (2(xz - wy), 2(yz + wx), 1 - 2(x^2 + y^2))``, for days of truth in seconds)."""
    end = pd.Timestamp(surgery_end) if surgery_end is not None else surgery_end_of(truth)
    t0_s = (end - pd.Timestamp(0)).total_seconds()
    t = np.asarray(truth.t_s, np.float64)
    n = max(0, math.ceil((t[-1] - t0_s) / epoch_s)) if t.size else 0
    e = np.floor((t - t0_s) / epoch_s).astype(np.int64)
    q = np.asarray(truth.q_head)
    ok = (e >= 0) & (e < n) & np.isfinite(q).all(axis=1)  # NaN off the head
    w, x, y, z = (q[ok, i].astype(np.float64) for i in range(4))
    e = e[ok]
    u = [np.bincount(e, c, minlength=n) for c in (2 * (x * z - w * y), 2 * (y * z + w * x),
                                                   1 - 2 * (x * x + y * y))]
    norm = np.maximum(np.sqrt(u[0] ** 2 + u[1] ** 2 + u[2] ** 2), 1e-12)
    tilt = np.degrees(np.arccos(np.clip(u[2] / norm, -1.0, 1.0)))
    starts = t0_s + np.arange(n) * epoch_s
    worn = truth.status_at(starts) == "worn"
    counted = (np.bincount(e, minlength=n) > 0) & worn
    return pd.DataFrame({"hours_since_surgery": (starts - t0_s) / 3600.0,
                         "counted": counted, "tilt_deg": tilt})


def true_hours(truth, regimen: Regimen | None = None, surgery_end=None,
               epochs: pd.DataFrame | None = None, epoch_s: float = 1.0) -> pd.DataFrame:
    """:func:`eits.regimen.hours_table` of the truth: one row per prescribed hour.
    ``epochs``: :func:`true_epochs` of the same truth, when already made."""
    from eits.regimen import hours_of

    ep = true_epochs(truth, surgery_end, epoch_s) if epochs is None else epochs
    end = pd.Timestamp(surgery_end) if surgery_end is not None else surgery_end_of(truth)
    return hours_of(ep["hours_since_surgery"], ep["counted"], ep["tilt_deg"], epoch_s, end,
                    regimen)


def true_days(truth, regimen: Regimen | None = None, surgery_end=None,
              epoch_s: float = 1.0) -> pd.DataFrame:
    """One row per day of the prescription and of the recording, the columns of
    :func:`eits.regimen.days_table` that the truth decides: ``day``, ``prescribed_h``,
    ``recorded_h``, ``hours_met`` / ``_not_met`` / ``_undetermined`` / ``_not_recorded``,
    ``status`` and ``within_regimen_pct`` (% of the day's recorded time within the
    regimen's angle; NaN when none was recorded)."""
    from eits.regimen import HOUR_STATUSES, day_status

    reg = regimen or Regimen()
    ep = true_epochs(truth, surgery_end, epoch_s)
    hrs = true_hours(truth, reg, surgery_end, ep, epoch_s)
    h = ep["hours_since_surgery"].to_numpy()
    counted, tilt = ep["counted"].to_numpy(bool), ep["tilt_deg"].to_numpy()
    day = np.floor(h / 24.0).astype(np.int64) + 1
    last = int(day[counted].max()) if counted.any() else 0
    rows = []
    for k in range(1, max(math.ceil(reg.supine_days - 1e-9), last) + 1):
        m = counted & (day == k)
        status, counts = day_status(hrs.loc[hrs["day"] == k, "status"])
        rows.append({"day": k,
                     "prescribed_h": float(np.clip(reg.prescribed_h - 24 * (k - 1), 0, 24)),
                     "recorded_h": float(m.sum() * epoch_s / 3600.0),
                     **{f"hours_{s.replace(' ', '_')}": counts[s] for s in HOUR_STATUSES},
                     "status": status,
                     "within_regimen_pct": 100 * float(np.mean(tilt[m] < reg.within_deg))
                     if m.any() else float("nan")})
    return pd.DataFrame(rows)
