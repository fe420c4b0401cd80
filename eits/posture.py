"""Head posture relative to gravity, and the compliance figures clinicians report.

Inputs are 1 s epochs (:func:`eits.pipeline.epoch_table`): the unit upward direction in
head coordinates ``u = (up_x, up_y, up_z)`` (from the drift-corrected orientation; the
accelerometer keeps it free of drift) and the head z axis in the reference frame
``zref`` (the thesis form, which depends on yaw).

Geometry (head frame: x through the ears towards the left ear, y out of the top of the
head, z out of the forehead):

- tilt from supine = angle between the forehead normal and the vertical,
  ``arccos(u_z)``; the same angle in both forms;
- direction of tilt, gravity form: the side of the head that is lowest,
  ``d = -(u_x, u_y)``, as an angle in the head xy plane from +x: 0 = left ear down,
  180 = right ear down, -90 = chin down (the head tilted forward, as when sitting up),
  +90 = chin up (head tilted back). For a pure rotation from supine about a horizontal
  axis this equals the thesis form's angle;
- thesis form (thesis eq. 7): the head z axis projected onto the reference xy plane, its
  polar angle from the reference x axis. It turns with every change of heading.

The air bubble under the graft rises to the highest point of the anterior chamber, so
the gravity form is the physically relevant one (DOMAIN.md).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import pandas as pd
from numba import njit

CATEGORIES = ("supine", "left side", "right side", "prone", "upright", "head down")
QUADRANTS = ("superior", "nasal", "inferior", "temporal")


@dataclass(frozen=True)
class PostureParams:
    """Parameters of the posture figures.

    Attributes
    ----------
    thresholds_deg : tilt limits reported, deg (15/30/45/60/90; DOMAIN.md).
    headline_deg : the headline limit, deg (30, the thesis's inner ring).
    night : (start, end) clock times of the night, "HH:MM" (23:00-07:00).
    first_hours : the in-hospital window after surgery, h (3).
    episode_min_s : shortest deviation episode counted, s (60).
    episode_merge_s : episodes separated by less than this are one, s (5).
    upright_flag_min : upright minutes per hour above which the hour is flagged (10,
        SUPER-DMEK).
    upright_cos : a head counts as upright when its top points within arccos of this of
        straight up (0.7, about 45 deg).
    immobility_deg, immobility_min_s : no angle change over this for at least that long is
        an immobility bout (5 deg, 5 min; GGIR sustained inactivity).
    shift_deg : a change of head direction larger than this is a position shift (20 deg).
    off_head_temp_c, off_head_min_s, off_head_slope_c_per_min : a sensor lying still below
        this temperature, not warming, for at least this long is off the head.
    graft_min_tilt_deg : tilts below this leave the whole graft supported (15 deg).
    sectors : number of angular sectors of the sector plot (12, of 30 deg, centred on the
        head axes).
    rings_deg : ring edges of the sector plot, deg ((30, 60, 90)).
    """

    thresholds_deg: tuple = (15.0, 30.0, 45.0, 60.0, 90.0)
    headline_deg: float = 30.0
    night: tuple = ("23:00", "07:00")
    first_hours: float = 3.0
    episode_min_s: float = 60.0
    episode_merge_s: float = 5.0
    upright_flag_min: float = 10.0
    upright_cos: float = 0.7
    immobility_deg: float = 5.0
    immobility_min_s: float = 300.0
    shift_deg: float = 20.0
    off_head_temp_c: float = 28.0
    off_head_min_s: float = 600.0
    off_head_slope_c_per_min: float = 0.05
    graft_min_tilt_deg: float = 15.0
    sectors: int = 12
    rings_deg: tuple = (30.0, 60.0, 90.0)


# =========================================================================== per epoch
def tilt_deg(up: np.ndarray) -> np.ndarray:
    """Tilt from supine (deg) of upward directions in head coordinates, shape (n, 3)."""
    return np.degrees(np.arccos(np.clip(up[:, 2], -1.0, 1.0)))


def direction_deg(up: np.ndarray) -> np.ndarray:
    """Gravity-form direction of tilt (deg, (-180, 180]): the lowest side of the head in
    the head xy plane, 0 = left ear down, 180 = right ear down, -90 = chin down, 90 = chin up."""
    return np.degrees(np.arctan2(-up[:, 1], -up[:, 0]))


def thesis_direction_deg(zref: np.ndarray) -> np.ndarray:
    """Thesis-form direction (eq. 7): polar angle of the head z axis projected on the
    reference xy plane, from the reference x axis, deg."""
    return np.degrees(np.arctan2(zref[:, 1], zref[:, 0]))


def categories(up: np.ndarray, upright_cos: float = 0.7) -> np.ndarray:
    """Posture category per epoch (index into :data:`CATEGORIES`), from gravity in the head frame.

    Upright when the top of the head points up (``u_y > upright_cos``); otherwise the
    dominant component of ``u``: +z supine, -z prone, -x left side (left ear down),
    +x right side, -y head down.
    """
    ux, uy, uz = up[:, 0], up[:, 1], up[:, 2]
    out = np.full(len(up), 5, dtype=np.int8)  # head down unless below
    ax = np.argmax(np.abs(up), axis=1)
    out[(ax == 2) & (uz > 0)] = 0
    out[(ax == 2) & (uz <= 0)] = 3
    out[(ax == 0) & (ux < 0)] = 1
    out[(ax == 0) & (ux >= 0)] = 2
    out[(ax == 1) & (uy > 0)] = 4
    out[uy > upright_cos] = 4
    return out


def graft_quadrant(up: np.ndarray, eye: str) -> np.ndarray:
    """Which quadrant of the graft loses the bubble's support per epoch (index into
    :data:`QUADRANTS`): the lowest part of the cornea, i.e. the direction of tilt seen on
    the operated eye (superior = top of the head, nasal = towards the nose)."""
    d = -up[:, :2]  # lowest side, head x (left ear), y (top of head)
    nasal_sign = 1.0 if eye == "right" else -1.0  # right eye: nose towards the left ear (+x)
    s, n = d[:, 1], nasal_sign * d[:, 0]
    ang = np.degrees(np.arctan2(n, s))  # 0 superior, 90 nasal, 180 inferior, -90 temporal
    return (np.round(np.mod(ang, 360.0) / 90.0).astype(np.int64) % 4).astype(np.int8)


# =========================================================================== helpers
def _runs(mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    m = np.concatenate([[0], mask.astype(np.int8), [0]])
    e = np.flatnonzero(np.diff(m))
    return e[::2], e[1::2]


@njit(cache=True)
def _greedy_bouts(up, limit_cos):  # pragma: no cover - compiled
    """Split epochs into bouts during which the direction stays within the limit of the
    direction at the bout's start; returns the start index of each bout."""
    starts = np.empty(up.shape[0], dtype=np.int64)
    nb = 0
    ax, ay, az = up[0, 0], up[0, 1], up[0, 2]
    starts[0] = 0
    nb = 1
    for i in range(1, up.shape[0]):
        c = ax * up[i, 0] + ay * up[i, 1] + az * up[i, 2]
        if c < limit_cos:
            starts[nb] = i
            nb += 1
            ax, ay, az = up[i, 0], up[i, 1], up[i, 2]
    return starts[:nb]


@dataclass
class Epochs:
    """Epoch table with the derived columns and the clock, for any time window."""

    df: pd.DataFrame
    surgery_end: pd.Timestamp
    params: PostureParams = field(default_factory=PostureParams)

    @classmethod
    def from_table(cls, epochs: pd.DataFrame, surgery_end, params: PostureParams | None = None,
                   eye: str | None = None) -> Epochs:
        p = params or PostureParams()
        df = epochs.copy()
        up = df[["up_x", "up_y", "up_z"]].to_numpy(np.float64)
        zr = df[["zref_x", "zref_y", "zref_z"]].to_numpy(np.float64)
        df["tilt_deg"] = tilt_deg(up)
        df["direction_deg"] = direction_deg(up)
        df["thesis_direction_deg"] = thesis_direction_deg(zr)
        df["category"] = categories(up, p.upright_cos)
        if eye in ("left", "right"):
            df["graft_quadrant"] = graft_quadrant(up, eye)
        clock = pd.to_datetime(df["t_s"], unit="s")
        df["clock"] = clock
        df["hours_since_surgery"] = (clock - pd.Timestamp(surgery_end)).dt.total_seconds() / 3600
        h = clock.dt.hour + clock.dt.minute / 60
        n0, n1 = (int(x.split(":")[0]) + int(x.split(":")[1]) / 60 for x in p.night)
        df["night"] = (h >= n0) | (h < n1) if n0 > n1 else (h >= n0) & (h < n1)
        return cls(df, pd.Timestamp(surgery_end), p)

    def window(self, name: str) -> pd.DataFrame:
        """Epochs of a named window: "all", "first 3 h", "hours 3-24", "day", "night",
        or "hour k" (k from 0, hours since the end of surgery)."""
        d, fh = self.df, self.params.first_hours
        h = d["hours_since_surgery"]
        if name == "all":
            sel = np.ones(len(d), dtype=bool)
        elif name == f"first {fh:g} h":
            sel = h < fh
        elif name == f"hours {fh:g}-24":
            sel = (h >= fh) & (h < 24)
        elif name == "day":
            sel = ~d["night"]
        elif name == "night":
            sel = d["night"]
        elif name.startswith("hour "):
            k = int(name.split()[1])
            sel = (h >= k) & (h < k + 1)
        else:
            raise KeyError(f"unknown window '{name}'")
        return d[sel & d["valid"]]

    @property
    def windows(self) -> list[str]:
        fh = self.params.first_hours
        return ["all", f"first {fh:g} h", f"hours {fh:g}-24", "day", "night"]


# =========================================================================== figures as tables
def compliance(ep: Epochs) -> pd.DataFrame:
    """% of time within each threshold of supine, per window (rows) and threshold (columns)."""
    rows = {}
    for w in ep.windows:
        d = ep.window(w)
        rows[w] = {f"within {t:g} deg (%)": 100 * float((d.tilt_deg < t).mean()) if len(d)
                   else np.nan for t in ep.params.thresholds_deg}
        rows[w]["hours"] = len(d) / 3600
    return pd.DataFrame(rows).T


def hourly(ep: Epochs) -> pd.DataFrame:
    """Per hour since surgery: % within each threshold, minutes out of the headline
    tolerance, minutes upright (flagged above ``upright_flag_min``), posture shifts."""
    d = ep.df[ep.df["valid"]]
    hour = np.floor(d["hours_since_surgery"]).astype(int)
    p = ep.params
    rows = []
    shifts = position_shifts(ep)
    for k, g in d.groupby(hour):
        if k < 0:
            continue
        row = {"hour": int(k), "clock": g["clock"].iloc[0].strftime("%H:%M"),
               "minutes": len(g) / 60}
        for t in p.thresholds_deg:
            row[f"within {t:g} deg (%)"] = 100 * float((g.tilt_deg < t).mean())
        row["minutes out of tolerance"] = float((g.tilt_deg >= p.headline_deg).sum() / 60)
        row["minutes upright"] = float((g.category == 4).sum() / 60)
        row["flag upright"] = row["minutes upright"] > p.upright_flag_min
        row["position shifts"] = int(((shifts >= g.index[0]) & (shifts <= g.index[-1])).sum())
        row["night"] = bool(g["night"].mean() > 0.5)
        rows.append(row)
    return pd.DataFrame(rows)


def episodes(ep: Epochs, threshold_deg: float | None = None) -> pd.DataFrame:
    """Deviation episodes: runs of epochs beyond the threshold lasting >= ``episode_min_s``
    (gaps shorter than ``episode_merge_s`` merged). Columns: start clock, hours since
    surgery, duration_min, max_tilt_deg."""
    p = ep.params
    thr = p.headline_deg if threshold_deg is None else threshold_deg
    d = ep.df
    out = (d["tilt_deg"].to_numpy() >= thr) & d["valid"].to_numpy()
    s, e = _runs(out)
    if len(s) > 1:  # merge runs separated by short returns below the threshold
        join = (s[1:] - e[:-1]) < p.episode_merge_s
        s = np.concatenate([s[:1], s[1:][~join]])
        e = np.concatenate([e[:-1][~join], e[-1:]])
    long = (e - s) >= p.episode_min_s
    s, e = s[long], e[long]
    tilt = d["tilt_deg"].to_numpy()
    return pd.DataFrame({
        "start": d["clock"].to_numpy()[s] if len(s) else [],
        "hours_since_surgery": d["hours_since_surgery"].to_numpy()[s] if len(s) else [],
        "duration_min": (e - s) / 60.0,
        "max_tilt_deg": [float(tilt[a:b].max()) for a, b in zip(s, e, strict=True)],
    })


def episode_summary(eps: pd.DataFrame) -> dict:
    """Count, total and longest duration of deviation episodes (min)."""
    return {"episodes": int(len(eps)),
            "episodes_total_min": float(eps["duration_min"].sum()) if len(eps) else 0.0,
            "episodes_longest_min": float(eps["duration_min"].max()) if len(eps) else 0.0}


def category_time(ep: Epochs, window: str = "all") -> pd.DataFrame:
    """Time per posture category (h and %) in a window."""
    d = ep.window(window)
    counts = np.bincount(d["category"].to_numpy(np.int64), minlength=len(CATEGORIES))
    return pd.DataFrame({"hours": counts / 3600, "%": 100 * counts / max(len(d), 1)},
                        index=list(CATEGORIES))


def position_shifts(ep: Epochs) -> np.ndarray:
    """Epoch indices (into ``ep.df``) where the head direction moved more than
    ``shift_deg`` from where it was at the previous shift."""
    d = ep.df
    up = d[["up_x", "up_y", "up_z"]].to_numpy(np.float64)
    starts = _greedy_bouts(up, np.cos(np.radians(ep.params.shift_deg)))
    return d.index.to_numpy()[starts[1:]]


def immobility_bouts(ep: Epochs) -> pd.DataFrame:
    """Bouts of at least ``immobility_min_s`` in which the head direction stays within
    ``immobility_deg`` of its direction at the start (GGIR's sustained inactivity)."""
    d = ep.df
    up = d[["up_x", "up_y", "up_z"]].to_numpy(np.float64)
    starts = _greedy_bouts(up, np.cos(np.radians(ep.params.immobility_deg)))
    ends = np.append(starts[1:], len(d))
    long = (ends - starts) >= ep.params.immobility_min_s
    return pd.DataFrame({"start": d["clock"].to_numpy()[starts[long]],
                         "duration_min": (ends - starts)[long] / 60.0})


def movement(ep: Epochs) -> dict:
    """Angular speed distribution, position shifts per hour and immobility bouts."""
    d = ep.df[ep.df["valid"]]
    sp = d["speed_dps"].to_numpy()
    imm = immobility_bouts(ep)
    hours = max(len(d) / 3600, 1e-9)
    return {
        "speed_median_dps": float(np.median(sp)) if len(sp) else np.nan,
        "speed_p95_dps": float(np.percentile(sp, 95)) if len(sp) else np.nan,
        "speed_p99_dps": float(np.percentile(sp, 99)) if len(sp) else np.nan,
        "position_shifts_per_h": float(len(position_shifts(ep)) / hours),
        "immobility_bouts": int(len(imm)),
        "immobility_total_h": float(imm["duration_min"].sum() / 60) if len(imm) else 0.0,
    }


def off_head(ep: Epochs) -> pd.DataFrame:
    """Periods when the sensor was probably not on the head: still (no direction change
    over ``immobility_deg``), below ``off_head_temp_c`` and not warming, for at least
    ``off_head_min_s``."""
    p = ep.params
    d = ep.df
    temp = d["temp_c"].to_numpy(np.float64)
    slope = np.gradient(temp) * 60.0  # deg C per minute (1 s epochs)
    k = 301
    slope = np.convolve(slope, np.ones(k) / k, mode="same") if len(slope) > k else slope
    cold = (temp < p.off_head_temp_c) & (np.abs(slope) < p.off_head_slope_c_per_min)
    still = d["speed_dps"].to_numpy() < 1.0
    s, e = _runs(cold & still)
    long = (e - s) >= p.off_head_min_s
    return pd.DataFrame({"start": d["clock"].to_numpy()[s[long]],
                         "duration_min": (e[long] - s[long]) / 60.0})


def graft_time(ep: Epochs, window: str = "all") -> pd.DataFrame | None:
    """Time (h, %) per graft quadrant that loses the bubble's support (tilts of at least
    ``graft_min_tilt_deg``), with the supported time; None if the operated eye is unknown."""
    d = ep.window(window)
    if "graft_quadrant" not in d:
        return None
    tilted = d["tilt_deg"] >= ep.params.graft_min_tilt_deg
    counts = np.bincount(d.loc[tilted, "graft_quadrant"].to_numpy(np.int64), minlength=4)
    idx = [f"{q} unsupported" for q in QUADRANTS] + [
        f"all supported (tilt < {ep.params.graft_min_tilt_deg:g} deg)"]
    c = np.append(counts, int((~tilted).sum()))
    return pd.DataFrame({"hours": c / 3600, "%": 100 * c / max(len(d), 1)}, index=idx)


def sector_histogram(direction_deg: np.ndarray, tilt: np.ndarray, sectors: int = 12,
                     rings_deg=(30.0, 60.0, 90.0)) -> np.ndarray:
    """Counts per (ring, sector); sectors centred on 0, 360/sectors, ... deg; rings split
    at ``rings_deg`` (the last ring is beyond the last edge). Shape (len(rings)+1, sectors)."""
    width = 360.0 / sectors
    s = (np.floor(np.mod(np.asarray(direction_deg) + width / 2, 360.0) / width)).astype(int)
    s = np.clip(s, 0, sectors - 1)
    r = np.searchsorted(np.asarray(rings_deg), np.asarray(tilt), side="right")
    h = np.zeros((len(rings_deg) + 1, sectors))
    np.add.at(h, (r, s), 1)
    return h


def histogram_difference(h1: np.ndarray, h2: np.ndarray) -> float:
    """Half the L1 distance between two histograms normalised to sum 1 (share of time that
    is in a different cell), in [0, 1]."""
    a = h1 / max(h1.sum(), 1e-12)
    b = h2 / max(h2.sum(), 1e-12)
    return 0.5 * float(np.abs(a - b).sum())


def summary(ep: Epochs, qc: dict | None = None) -> dict:
    """Headline figures of a patient (a flat dict: the report index shows it)."""
    p = ep.params
    comp = compliance(ep)
    fh = f"first {p.first_hours:g} h"
    key = f"within {p.headline_deg:g} deg (%)"
    d = ep.window("all")
    eps = episodes(ep)
    hr = hourly(ep)
    out = {
        "headline_deg": p.headline_deg,
        "compliance_all_pct": float(comp.loc["all", key]),
        "compliance_first_pct": float(comp.loc[fh, key]),
        "compliance_rest_pct": float(comp.loc[f"hours {p.first_hours:g}-24", key]),
        "compliance_day_pct": float(comp.loc["day", key]),
        "compliance_night_pct": float(comp.loc["night", key]),
        "tilt_median_deg": float(d["tilt_deg"].median()),
        "tilt_mean_deg": float(d["tilt_deg"].mean()),
        "hours_recorded": float(len(d) / 3600),
        "upright_hours_flagged": int(hr["flag upright"].sum()) if len(hr) else 0,
        **episode_summary(eps),
        **movement(ep),
    }
    out["off_head_min"] = float(off_head(ep)["duration_min"].sum())
    if qc:
        out.update(gaps=int(qc.get("n_gaps", 0)), skipped_blocks=int(qc.get("n_blocks_skipped", 0)),
                   clipped_samples=int(sum(qc.get("clipped_acc", [0])) + sum(qc.get("clipped_gyr",
                                                                                  [0]))))
    return out
