"""Compliance against the prescribed regimen (:class:`eits.config.regimen.Regimen`), hour by
hour and day by day from the end of surgery.

Hour ``k`` is [surgery end + k h, + (k + 1) h); day ``d`` (from 1) holds hours
``24 (d - 1)`` to ``24 d - 1``. In each prescribed hour the *recorded* minutes are the
counted (worn, valid) epochs; the rest of the hour (off the head, a data gap, after the
recording ended) is *unrecorded*, and unrecorded time is never counted as in position or
out of it. *Out* minutes are recorded minutes beyond ``within_deg``. An hour is

- ``not met`` when its out minutes exceed the allowance (whatever the unrecorded time held),
- ``met`` when its out minutes plus all its unrecorded minutes stay within the allowance,
- ``not recorded`` when none of it was recorded, else ``undetermined``.

A day is met when all its prescribed hours are, not met when one is not, not recorded when
none was, else undetermined.
The time out of position beyond the allowance is the sum over hours of
``max(0, out - allowance)``.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from eits.config.regimen import Regimen

HOUR_STATUSES = ("met", "not met", "undetermined", "not recorded")


def _epochs(ep):
    d = ep.df
    h = d["hours_since_surgery"].to_numpy(np.float64)
    return d, h, d["included"].to_numpy(bool), d["tilt_deg"].to_numpy(np.float64)


def hours_table(ep, regimen: Regimen | None = None) -> pd.DataFrame:
    """One row per prescribed hour (module docstring): ``hour`` (from 0), ``day`` (from 1),
    ``start`` (device clock), ``recorded_min``, ``out_min``, ``unrecorded_min``,
    ``excess_min`` and ``status``. ``ep``: :class:`eits.posture.Epochs`; ``regimen``:
    default 24 h supine (:func:`eits.config.regimen.regimen_of` gives a patient's)."""
    _, h, inc, tilt = _epochs(ep)
    return hours_of(h, inc, tilt, ep.epoch_s, ep.surgery_end, regimen)


def hours_of(hours_since_surgery, counted, tilt_deg, epoch_s: float, surgery_end,
             regimen: Regimen | None = None) -> pd.DataFrame:
    """:func:`hours_table` of epochs given as arrays: each epoch's start in hours since
    the end of surgery, whether it is counted (worn, valid) and its tilt from supine (deg);
    ``epoch_s`` their length. The one definition of an hour's status, for the pipeline's
    epochs and a simulation's truth alike."""
    reg = regimen or Regimen()
    h = np.asarray(hours_since_surgery, np.float64)
    inc, tilt = np.asarray(counted, bool), np.asarray(tilt_deg, np.float64)
    n_h = int(np.ceil(reg.prescribed_h - 1e-9))
    per_min = epoch_s / 60.0
    k = np.floor(h).astype(np.int64)
    sel = inc & (h >= 0) & (k < n_h)
    recorded = np.bincount(k[sel], minlength=n_h)[:n_h] * per_min
    out = np.bincount(k[sel & (tilt >= reg.within_deg)], minlength=n_h)[:n_h] * per_min
    length = np.minimum(1.0, reg.prescribed_h - np.arange(n_h)) * 60.0  # the last may be short
    unrecorded = np.maximum(length - recorded, 0.0)
    allow = reg.upright_allowance_min_per_hour * length / 60.0
    status = np.where(out > allow + 1e-9, "not met",
                      np.where(out + unrecorded <= allow + 1e-9, "met",
                               np.where(recorded <= 0, "not recorded", "undetermined")))
    start = pd.Timestamp(surgery_end) + pd.to_timedelta(np.arange(n_h), unit="h")
    return pd.DataFrame({"hour": np.arange(n_h), "day": np.arange(n_h) // 24 + 1,
                         "start": start, "recorded_min": recorded, "out_min": out,
                         "unrecorded_min": unrecorded,
                         "excess_min": np.maximum(out - allow, 0.0), "status": status})


def day_status(hour_status) -> tuple[str, dict]:
    """A day's status from its prescribed hours' statuses (module docstring), and the count
    of its hours in each of :data:`HOUR_STATUSES`."""
    st = np.asarray(hour_status, dtype=object)
    counts = {s: int((st == s).sum()) for s in HOUR_STATUSES}
    status = ("not prescribed" if not len(st) else "not met" if counts["not met"] else
              "met" if counts["met"] == len(st) else
              "not recorded" if counts["not recorded"] == len(st) else "undetermined")
    return status, counts


def days_table(ep, regimen: Regimen | None = None, hours: pd.DataFrame | None = None
               ) -> pd.DataFrame:
    """One row per day of the prescribed positioning and of the recording: ``day``,
    ``start``, hours prescribed and recorded, the hours met / not met / undetermined / not
    recorded, the day's ``status``, ``excess_min``, % of recorded time within
    ``within_deg`` and within 30 deg, the same for its night epochs, the deviation episodes
    that start in it (count, minutes; the count of those that start in its night) and the
    hours each graft quadrant was unsupported, in the day and in its night (the night
    epochs of the day: a night that spans the day's edge is split between two days).
    ``hours``: :func:`hours_table` of the same epochs and regimen, when already made."""
    from eits.posture import QUADRANTS, episodes

    reg = regimen or Regimen()
    hrs = hours_table(ep, reg) if hours is None else hours
    d, h, inc, tilt = _epochs(ep)
    night = d["night"].to_numpy(bool)
    day = np.floor(h / 24.0).astype(np.int64) + 1
    last_recorded = int(day[inc & (h >= 0)].max()) if (inc & (h >= 0)).any() else 0
    n_days = max(int(np.ceil(reg.supine_days - 1e-9)), last_recorded)
    eps = episodes(ep)
    eh = eps["hours_since_surgery"].to_numpy(np.float64) if len(eps) else np.zeros(0)
    ep_day = np.floor(eh / 24.0).astype(int) + 1
    # an episode is the night's when its first epoch is (epochs in order of time)
    ep_night = night[np.clip(np.searchsorted(h, eh - 1e-9), 0, max(len(h) - 1, 0))] \
        if len(h) else np.zeros(0, bool)
    quadrant = d["graft_quadrant"].to_numpy(np.int64) if "graft_quadrant" in d else None
    rows = []
    for k in range(1, n_days + 1):
        m = inc & (day == k) & (h >= 0)
        hk = hrs[hrs["day"] == k]
        status, counts = day_status(hk["status"])
        row = {"day": k, "start": pd.Timestamp(ep.surgery_end) + pd.Timedelta(days=k - 1),
               "prescribed_h": float(np.clip(reg.prescribed_h - 24 * (k - 1), 0, 24)),
               "recorded_h": ep.hours(m.sum()),
               **{f"hours_{s.replace(' ', '_')}": c for s, c in counts.items()},
               "status": status, "excess_min": float(hk["excess_min"].sum()),
               "within_regimen_pct": _pct(tilt[m] < reg.within_deg),
               "within_30_pct": _pct(tilt[m] < 30.0),
               "night_recorded_h": ep.hours((m & night).sum()),
               "night_within_regimen_pct": _pct(tilt[m & night] < reg.within_deg),
               "night_within_30_pct": _pct(tilt[m & night] < 30.0),
               "episodes": int((ep_day == k).sum()),
               "episodes_min": float(eps["duration_min"].to_numpy()[ep_day == k].sum())
               if len(eps) else 0.0,
               "night_episodes": int(((ep_day == k) & ep_night).sum())}
        for prefix, sel in (("", m), ("night_", m & night)):
            q = np.full(4, np.nan)  # without the operated eye: empty
            if quadrant is not None:
                tilted = sel & (tilt >= ep.params.graft_min_tilt_deg)
                q = np.bincount(quadrant[tilted], minlength=4)
            for i, name in enumerate(QUADRANTS):
                row[f"{prefix}graft_{name}_unsupported_h"] = ep.hours(q[i])
        rows.append(row)
    return pd.DataFrame(rows)


def summary(ep, regimen: Regimen | None = None) -> dict:
    """The regimen's headline figures: what was prescribed, how much of it was recorded,
    hours and days met, and the time out of position beyond the allowance."""
    reg = regimen or Regimen()
    hrs = hours_table(ep, reg)
    days = days_table(ep, reg, hrs)
    prescribed_days = days[days["prescribed_h"] > 0]
    recorded_h = float(hrs["recorded_min"].sum() / 60)
    return {
        "regimen": reg.describe(), "regimen_prescribed_h": reg.prescribed_h,
        "regimen_recorded_h": recorded_h,
        "regimen_recorded_pct": 100 * recorded_h / reg.prescribed_h,
        **{f"regimen_hours_{s.replace(' ', '_')}": int((hrs["status"] == s).sum())
           for s in HOUR_STATUSES},
        "regimen_days_met": int((prescribed_days["status"] == "met").sum()),
        "regimen_days": int(len(prescribed_days)),
        "regimen_excess_min": float(hrs["excess_min"].sum()),
    }


def _pct(x: np.ndarray) -> float:
    return 100 * float(np.mean(x)) if len(x) else float("nan")
