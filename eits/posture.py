"""Head posture relative to gravity, and the compliance figures clinicians report.

Inputs are epochs of any length (:func:`eits.epochs.epoch_table`, 1 s by default; the
length travels with the table and every count of epochs becomes time through it): the
unit upward direction in head coordinates ``u = (up_x, up_y, up_z)`` (from the
drift-corrected orientation; the accelerometer keeps it free of drift) and the head z axis
in the reference frame ``zref`` (the thesis form, which depends on yaw).

Every figure counts only *included* epochs (status "worn": on the head, with data) and
every window is defined once, from the end of surgery (:func:`windows`): time before
surgery, after the removal, off the head or excluded is data quality
(:func:`data_quality`, :func:`summary`), never a compliance denominator. The statuses and
the off-head detection are in :mod:`eits.epochs`.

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

Size: the clinical figures (compliance, hourly, episodes, categories, movement, graft
quadrants, summary) all read the same :class:`Epochs` and windows; each is short.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import pandas as pd
from numba import njit

from eits._numeric import runs
from eits.epochs import epoch_length
from eits.wear import REVIEW_COLUMNS, STATUSES, WearParams, micro_motion, wear_status

CATEGORIES = ("supine", "left side", "right side", "prone", "upright", "head down")
QUADRANTS = ("superior", "nasal", "inferior", "temporal")
#: The four quarters of the direction of tilt (gravity form), centred on 0, 90, 180 and
#: -90 deg (:func:`direction_quarter`).
DIRECTIONS = ("left ear down", "chin up", "right ear down", "chin down")


def within_column(threshold_deg: float) -> str:
    """The column of the share of time within ``threshold_deg`` of supine, in %
    (``within_30_deg_pct``; a decimal point as ``p``, ``within_22p5_deg_pct``): one
    name in every table and export (snake_case, the unit last; docs/exports.md)."""
    return f"within_{threshold_deg:g}_deg_pct".replace(".", "p")


@dataclass(frozen=True)
class PostureParams:
    """Parameters of the posture figures.

    Attributes
    ----------
    thresholds_deg : tilt limits reported, deg (15/30/45/60/90; DOMAIN.md).
    headline_deg : the headline limit, deg (30, the thesis's inner ring).
    night : (start, end) clock times of the night, "HH:MM" (23:00-07:00); the default
        only: a patient entry's ``night`` wins (:meth:`Epochs.from_table`).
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
    graft_min_tilt_deg : tilts below this leave the whole graft supported (15 deg).
    sectors : number of angular sectors of the sector plot (12, of 30 deg, centred on the
        head axes).
    rings_deg : ring edges of the sector plot, deg ((30, 60, 90)).
    wear : the worn-window rule and its thresholds (:class:`eits.wear.WearParams`).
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
    graft_min_tilt_deg: float = 15.0
    sectors: int = 12
    rings_deg: tuple = (30.0, 60.0, 90.0)
    wear: WearParams = WearParams()

    def __post_init__(self):
        def angle(name, v, lo=0.0):
            if not (isinstance(v, (int, float)) and lo < v <= 180):
                raise ValueError(f"posture.{name} = {v!r}: an angle above {lo:g} and at most "
                                 "180 deg")

        angle("headline_deg", self.headline_deg)
        for v in (*self.thresholds_deg, *self.rings_deg):
            angle("thresholds_deg / rings_deg", v)
        angle("graft_min_tilt_deg", self.graft_min_tilt_deg, lo=-1e-9)
        angle("shift_deg", self.shift_deg)
        angle("immobility_deg", self.immobility_deg)
        for name in ("first_hours", "episode_min_s", "immobility_min_s"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and 0 < v < 1e7):
                raise ValueError(f"posture.{name} = {v!r}: must be > 0")
        if not (isinstance(self.sectors, int) and 1 <= self.sectors <= 360):
            raise ValueError(f"posture.sectors = {self.sectors!r}: an integer from 1 to 360")
        if self.headline_deg not in self.thresholds_deg:
            raise ValueError(f"posture.thresholds_deg = {self.thresholds_deg!r}: must hold the "
                             f"headline angle posture.headline_deg = {self.headline_deg:g}")
        n0, n1 = (_clock_hours("posture.night", x) for x in self.night) \
            if len(self.night) == 2 else (None, None)
        if n0 is None or n0 == n1:
            raise ValueError(f"posture.night = {self.night!r}: two different clock times "
                             "\"HH:MM\", e.g. (\"23:00\", \"07:00\")")



# =========================================================================== per epoch
def tilt_deg(up: np.ndarray) -> np.ndarray:
    """Tilt from supine (deg) of upward directions in head coordinates, shape (n, 3)."""
    return np.degrees(np.arccos(np.clip(up[:, 2], -1.0, 1.0)))


def direction_deg(up: np.ndarray) -> np.ndarray:
    """Gravity-form direction of tilt (deg, (-180, 180]): the lowest side of the head in
    the head xy plane, 0 = left ear down, 180 = right ear down, -90 = chin down, 90 = chin up."""
    d = np.degrees(np.arctan2(-up[:, 1], -up[:, 0]))
    d[d <= -180.0] = 180.0  # arctan2(-0.0, -x) is -180: keep the half-open range
    return d


def thesis_direction_deg(zref: np.ndarray) -> np.ndarray:
    """Thesis-form direction (eq. 7): polar angle of the head z axis projected on the
    reference xy plane, from the reference x axis, deg."""
    return np.degrees(np.arctan2(zref[:, 1], zref[:, 0]))


def direction_quarter(direction_deg) -> np.ndarray:
    """The quarter (index into :data:`DIRECTIONS`) each gravity-form direction of tilt
    falls in: 90-degree quarters centred on the head axes."""
    d = np.asarray(direction_deg, dtype=np.float64)
    return (np.round(np.mod(d, 360.0) / 90.0).astype(np.int64) % 4).astype(np.int8)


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


def _clock_hours(where: str, hhmm: str) -> float:
    try:
        h, m = (int(x) for x in str(hhmm).split(":"))
    except ValueError as exc:
        raise ValueError(f"{where}: expected a clock time \"HH:MM\", found {hhmm!r}") from exc
    if not (0 <= h < 24 and 0 <= m < 60):
        raise ValueError(f"{where}: expected a clock time \"HH:MM\", found {hhmm!r}")
    return h + m / 60


def _night_mask(clock: pd.Series, night: tuple[str, str]) -> np.ndarray:
    """Epochs whose clock time is inside the night window (which may span midnight)."""
    if len(night) != 2:
        raise ValueError(f"night: expected (start, end) clock times, found {night!r}")
    n0, n1 = (_clock_hours("night", x) for x in night)
    h = (clock.dt.hour + clock.dt.minute / 60 + clock.dt.second / 3600).to_numpy()
    return (h >= n0) | (h < n1) if n0 > n1 else (h >= n0) & (h < n1)


@dataclass
class Epochs:
    """Epoch table with the derived columns, the clock and the worn window.

    Attributes
    ----------
    df : DataFrame
        The epoch table plus ``tilt_deg``, ``direction_deg``, ``thesis_direction_deg``,
        ``category``, ``graft_quadrant`` (operated eye known), ``clock``,
        ``hours_since_surgery``, ``night`` (clock time inside the night window),
        ``micro_motion`` (:func:`eits.wear.micro_motion`, NaN where not measured),
        ``status`` (:data:`eits.wear.STATUSES`) and ``included`` (status "worn":
        counted in the figures).
    surgery_end : Timestamp
    params : PostureParams
    epoch_s : epoch length, s (every count of epochs becomes time through it).
    removal : Timestamp of the removal of the sensor (end of the worn window).
    removal_source : "registry", "detected" or "default" (surgery end + 24 h).
    spells : off-head spells (``start``, ``end``, ``duration_min``, ``source``, ``reason``).
    mount_changes : detected changes of the mount (``start``, ``end``, ``jump_deg``,
        ``rotation_deg``, ``registered``).
    review : still stretches counted as worn on mixed evidence (``start``, ``end``,
        ``duration_min``, ``reason``; :attr:`eits.wear.WearResult.review`).
    night : the (start, end) clock times used.
    warnings : assumptions the worn window rests on (also issued as warnings).
    """

    df: pd.DataFrame
    surgery_end: pd.Timestamp
    params: PostureParams = field(default_factory=PostureParams)
    epoch_s: float = 1.0
    removal: pd.Timestamp | None = None
    removal_source: str = "default"
    spells: pd.DataFrame = field(default_factory=lambda: pd.DataFrame(
        columns=["start", "end", "duration_min", "source", "reason"]))
    mount_changes: pd.DataFrame = field(default_factory=pd.DataFrame)
    night: tuple = field(default_factory=lambda: PostureParams.night)
    warnings: list = field(default_factory=list)
    review: pd.DataFrame = field(default_factory=lambda: pd.DataFrame(columns=REVIEW_COLUMNS))

    @classmethod
    def from_table(cls, epochs: pd.DataFrame, surgery_end=None,
                   params: PostureParams | None = None, eye: str | None = None, *,
                   entry=None, epoch_s: float | None = None, removed=None,
                   off_head=None, remounts=None) -> Epochs:
        """Derive posture, clock and worn-window columns from an epoch table.

        Parameters
        ----------
        epochs : DataFrame
            :func:`eits.epochs.epoch_table` (or :func:`eits.epochs.truth_epochs`).
        surgery_end : Timestamp or PatientEntry
            End of surgery; a patient entry here is taken as ``entry``.
        params : PostureParams
        eye : "left" or "right", optional (default: the entry's ``operated_eye``).
        entry : PatientEntry, optional
            Gives ``surgery_end``, ``operated_eye``, ``night`` (which wins over
            ``params.night``), ``sensor_removed``, the ``off_head`` windows and the
            ``remounts``.
        epoch_s : float, optional
            Epoch length, s; default ``epochs.attrs["epoch_s"]`` or the spacing of ``t_s``.
        removed : Timestamp, optional
            Removal time (default: the entry's ``sensor_removed``; without one the removal
            is detected or assumed, :func:`eits.wear.wear_status`).
        off_head : sequence of (start, end), optional
            Known off-head windows (default: the entry's ``off_head``).
        remounts : sequence of Timestamps, optional
            Known re-tapings (default: the entry's ``remounts``): a mount change detected
            near one is expected and gives no warning.
        """
        if entry is None and hasattr(surgery_end, "surgery_end"):
            entry, surgery_end = surgery_end, None
        p = params or PostureParams()
        night = tuple(p.night)
        if entry is not None:
            surgery_end = entry.surgery_end if surgery_end is None else surgery_end
            eye = eye or getattr(entry, "operated_eye", None)
            night = tuple(getattr(entry, "night", night) or night)
            if removed is None:  # not entry.removed: that falls back to a default itself
                removed = getattr(entry, "sensor_removed", None)
            if off_head is None:
                off_head = getattr(entry, "off_head", ()) or ()
            if remounts is None:
                remounts = getattr(entry, "remounts", ()) or ()
        if surgery_end is None:
            raise ValueError("Epochs.from_table: give surgery_end or a patient entry")
        missing = {"t_s", "up_x", "up_y", "up_z", "zref_x", "zref_y", "zref_z", "speed_dps",
                   "valid"} - set(epochs.columns)
        if missing:
            raise KeyError(f"epoch table lacks column(s) {sorted(missing)}; build it with "
                           "eits.epochs.epoch_table")
        ep_s = epoch_length(epochs, epoch_s)
        df = epochs.copy()
        df.attrs["epoch_s"] = ep_s
        up = df[["up_x", "up_y", "up_z"]].to_numpy(np.float64)
        zr = df[["zref_x", "zref_y", "zref_z"]].to_numpy(np.float64)
        df["tilt_deg"] = tilt_deg(up)
        df["direction_deg"] = direction_deg(up)
        df["thesis_direction_deg"] = thesis_direction_deg(zr)
        df["category"] = categories(up, p.upright_cos)
        if eye in ("left", "right"):
            df["graft_quadrant"] = graft_quadrant(up, eye)
        # to the millisecond: t_s is float seconds since 1970, whose last microseconds
        # are rounding (an epoch of 10:00:00 read as 09:59:59.999988, in the hour before)
        clock = pd.to_datetime(df["t_s"], unit="s").dt.round("ms")
        df["clock"] = clock
        t0 = pd.Timestamp(surgery_end)
        df["hours_since_surgery"] = (clock - t0).dt.total_seconds() / 3600
        # the night is the ward's: on the local clock when the registry's times were
        # converted from a study time zone (a daylight-saving night is an hour off else)
        local = entry.local(clock) if hasattr(entry, "local") else clock
        df["night"] = _night_mask(local, night)
        df["micro_motion"] = micro_motion(df).astype(np.float32)
        wr = wear_status(df, t0, removed=removed, off_head=off_head, remounts=remounts,
                         params=p.wear, epoch_s=ep_s, clock=clock)
        df["status"] = pd.Categorical(wr.status, categories=list(STATUSES))
        df["included"] = wr.status == "worn"
        return cls(df, t0, p, epoch_s=ep_s, removal=wr.removal,
                   removal_source=wr.removal_source, spells=wr.spells,
                   mount_changes=wr.mount_changes, night=night, warnings=list(wr.warnings),
                   review=wr.review)

    def hours(self, n_epochs) -> float:
        """Hours covered by ``n_epochs`` epochs."""
        return float(n_epochs) * self.epoch_s / 3600.0

    def window(self, name: str) -> pd.DataFrame:
        """Included epochs of a named window (see :func:`windows`): "all", "first 3 h",
        "hours 3-24", "day", "night", or "hour k" (k from 0, hours since the end of
        surgery)."""
        if name.startswith("hour ") and name[5:].isdigit():
            mask = _hour_mask(self, int(name[5:]))
        else:
            w = windows(self)
            if name not in w:
                raise KeyError(f"unknown window '{name}'; choose one of {list(w)} or 'hour k'")
            mask = w[name]
        return self.df[mask]

    @property
    def windows(self) -> list[str]:
        """Names of the main windows (the keys of :func:`windows`)."""
        return ["all", self.first_window, self.rest_window, "day", "night"]

    @property
    def first_window(self) -> str:
        """The name of the first hours' window: "first 3 h"."""
        return f"first {self.params.first_hours:g} h"

    @property
    def rest_window(self) -> str:
        """The name of the window from the first hours to the removal: "hours 3-24" as in
        the thesis when the removal is at most 24 h after surgery, else up to the
        removal's hour ("hours 3-120" for 5 days), so the name says what it covers."""
        end_h = self.removal_h
        end = 24 if not np.isfinite(end_h) or end_h <= 24 + 1e-6 else int(np.ceil(end_h - 1e-6))
        return f"hours {self.params.first_hours:g}-{end}"

    @property
    def removal_h(self) -> float:
        """Hours from the end of surgery to the removal (inf without one)."""
        return ((self.removal - self.surgery_end).total_seconds() / 3600
                if self.removal is not None else float("inf"))


# =========================================================================== the windows
def _hour_mask(ep: Epochs, k: int) -> np.ndarray:
    h = ep.df["hours_since_surgery"].to_numpy()
    return ep.df["included"].to_numpy(bool) & (h >= k) & (h < k + 1)


def windows(ep: Epochs, hours: bool = False) -> dict[str, np.ndarray]:
    """The clinical windows as boolean masks over ``ep.df`` (the one definition).

    All windows count from the end of surgery and hold only ``included`` epochs (worn and
    valid): "all" = the worn window; "first 3 h" = [surgery end, + ``first_hours``);
    "hours 3-24" = [+ ``first_hours``, removal) (:attr:`Epochs.rest_window`: "hours 3-120"
    for a removal at 120 h); "day" / "night" by clock time
    (the entry's night) inside the worn window; with ``hours``, also "hour k" =
    [surgery end + k h, + (k + 1) h) for every hour up to the removal.
    """
    d = ep.df
    fh = ep.params.first_hours
    inc = d["included"].to_numpy(bool)
    h = d["hours_since_surgery"].to_numpy()
    rem_h = ep.removal_h
    night = d["night"].to_numpy(bool)
    out = {"all": inc.copy(), ep.first_window: inc & (h >= 0) & (h < fh),
           ep.rest_window: inc & (h >= fh) & (h < rem_h),
           "day": inc & ~night, "night": inc & night}
    if hours and len(h):
        last = min(rem_h, float(np.nanmax(h)) + 1e-9)
        for k in range(int(np.ceil(max(last, 0)))):
            out[f"hour {k}"] = _hour_mask(ep, k)
    return out


def hours_by_day(ep: Epochs) -> dict[int, list[str]]:
    """The hour windows of :func:`windows` ("hour k", up to the removal) by day of wear:
    day ``d`` (from 1) holds hours ``24 (d - 1)`` to ``24 d - 1``, as
    :func:`eits.regimen.days_table` counts them."""
    out: dict[int, list[str]] = {}
    for w in windows(ep, hours=True):
        if w.startswith("hour "):
            out.setdefault(int(w[5:]) // 24 + 1, []).append(w)
    return out


# =========================================================================== figures as tables
def _pct(x: np.ndarray) -> float:
    return 100 * float(np.mean(x)) if len(x) else np.nan


def compliance(ep: Epochs) -> pd.DataFrame:
    """% of included time within each threshold of supine, per window (rows) and
    threshold (columns, :func:`within_column`), and the included hours of each window
    (``worn_h``)."""
    rows = {}
    tilt = ep.df["tilt_deg"].to_numpy()
    for w, mask in windows(ep).items():
        t = tilt[mask]
        rows[w] = {within_column(th): _pct(t < th) for th in ep.params.thresholds_deg}
        rows[w]["worn_h"] = ep.hours(mask.sum())
    return pd.DataFrame(rows).T


def hourly(ep: Epochs) -> pd.DataFrame:
    """Per hour since surgery (included epochs) over the whole wear, with its day of wear
    (from 1: hours 0-23 are day 1): worn minutes, % within each threshold,
    minutes out of the headline tolerance, minutes upright (flagged above
    ``upright_flag_min``), posture shifts, and the minutes inside the night window (the
    epochs' ``night``, the night of :func:`windows`: the hours' ``night_min`` add up to
    the night's worn time, an hour that straddles the night's edge counts its part)."""
    d = ep.df[ep.df["included"]]
    hour = np.floor(d["hours_since_surgery"]).astype(int)
    p = ep.params
    rows = []
    shifts = position_shifts(ep)
    min_per_epoch = ep.epoch_s / 60.0
    for k, g in d.groupby(hour):
        if k < 0:
            continue
        row = {"hour": int(k), "day": int(k) // 24 + 1,
               "clock": g["clock"].iloc[0].strftime("%H:%M"),
               "worn_min": len(g) * min_per_epoch}
        for t in p.thresholds_deg:
            row[within_column(t)] = 100 * float((g.tilt_deg < t).mean())
        row["out_of_tolerance_min"] = float((g.tilt_deg >= p.headline_deg).sum()
                                            * min_per_epoch)
        row["upright_min"] = float((g.category == 4).sum() * min_per_epoch)
        row["upright_flag"] = bool(row["upright_min"] > p.upright_flag_min)
        row["position_shifts"] = int(((shifts >= g.index[0]) & (shifts <= g.index[-1])).sum())
        row["night_min"] = float(g["night"].sum() * min_per_epoch)
        rows.append(row)
    return pd.DataFrame(rows)


def episodes(ep: Epochs, threshold_deg: float | None = None) -> pd.DataFrame:
    """Deviation episodes: runs of included epochs beyond the threshold lasting >=
    ``episode_min_s`` (gaps shorter than ``episode_merge_s`` merged). Columns:
    ``episode`` (its id, 1, 2, ... in order of start: the one number of an episode on
    every page and in ``episodes.csv``), ``start`` (clock), ``hours_since_surgery``,
    ``duration_min``, ``max_tilt_deg`` and ``direction``, the quarter of the direction of
    tilt (:data:`DIRECTIONS`) that holds most of the episode's epochs beyond the
    threshold."""
    p = ep.params
    thr = p.headline_deg if threshold_deg is None else threshold_deg
    d = ep.df
    out = (d["tilt_deg"].to_numpy() >= thr) & d["included"].to_numpy(bool)
    s, e = runs(out)
    if len(s) > 1:  # merge runs separated by short returns below the threshold
        join = (s[1:] - e[:-1]) * ep.epoch_s < p.episode_merge_s
        s = np.concatenate([s[:1], s[1:][~join]])
        e = np.concatenate([e[:-1][~join], e[-1:]])
    long = (e - s) * ep.epoch_s >= p.episode_min_s
    s, e = s[long], e[long]
    tilt = d["tilt_deg"].to_numpy()
    quarter = direction_quarter(d["direction_deg"].to_numpy())
    most = [DIRECTIONS[int(np.bincount(quarter[a:b][out[a:b]], minlength=4).argmax())]
            for a, b in zip(s, e, strict=True)]
    return pd.DataFrame({
        "episode": np.arange(1, len(s) + 1, dtype=np.int64),
        "start": d["clock"].to_numpy()[s] if len(s) else pd.Series([], dtype="datetime64[ns]"),
        "hours_since_surgery": d["hours_since_surgery"].to_numpy()[s] if len(s) else [],
        "duration_min": (e - s) * ep.epoch_s / 60.0,
        "max_tilt_deg": [float(tilt[a:b].max()) for a, b in zip(s, e, strict=True)],
        "direction": pd.Series(most, dtype=object),
    })


def episode_summary(eps: pd.DataFrame) -> dict:
    """Count, total and longest duration of deviation episodes (min)."""
    return {"episodes": int(len(eps)),
            "episodes_total_min": float(eps["duration_min"].sum()) if len(eps) else 0.0,
            "episodes_longest_min": float(eps["duration_min"].max()) if len(eps) else 0.0}


def category_time(ep: Epochs, window: str = "all") -> pd.DataFrame:
    """Time per posture category (h and % of the window's included time)."""
    d = ep.window(window)
    counts = np.bincount(d["category"].to_numpy(np.int64), minlength=len(CATEGORIES))
    return pd.DataFrame({"hours": counts * ep.epoch_s / 3600,
                         "%": 100 * counts / max(len(d), 1)}, index=list(CATEGORIES))


def _bouts_in_included(ep: Epochs, limit_deg: float) -> tuple[np.ndarray, np.ndarray]:
    """Greedy direction bouts (:func:`_greedy_bouts`) inside each run of included
    epochs; returns start and end positions in ``ep.df``."""
    d = ep.df
    up = d[["up_x", "up_y", "up_z"]].to_numpy(np.float64)
    cos = np.cos(np.radians(limit_deg))
    starts, ends = [], []
    for a, b in zip(*runs(d["included"].to_numpy(bool)), strict=True):
        st = _greedy_bouts(np.ascontiguousarray(up[a:b]), cos) + a
        starts.append(st)
        ends.append(np.append(st[1:], b))
    if not starts:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    return np.concatenate(starts), np.concatenate(ends)


def position_shifts(ep: Epochs) -> np.ndarray:
    """Index labels (of ``ep.df``) of included epochs where the head direction moved more
    than ``shift_deg`` from where it was at the previous shift (each run of included
    epochs starts afresh)."""
    d = ep.df
    starts, _ = _bouts_in_included(ep, ep.params.shift_deg)
    run_start = np.zeros(len(d) + 1, dtype=bool)  # a bout that starts a run is no shift
    run_start[runs(d["included"].to_numpy(bool))[0]] = True
    keep = ~run_start[starts]
    return d.index.to_numpy()[starts[keep]]


def immobility_bouts(ep: Epochs) -> pd.DataFrame:
    """Bouts of at least ``immobility_min_s`` of included epochs in which the head
    direction stays within ``immobility_deg`` of its direction at the start (GGIR's
    sustained inactivity)."""
    d = ep.df
    starts, ends = _bouts_in_included(ep, ep.params.immobility_deg)
    long = (ends - starts) * ep.epoch_s >= ep.params.immobility_min_s
    return pd.DataFrame({"start": d["clock"].to_numpy()[starts[long]],
                         "duration_min": (ends - starts)[long] * ep.epoch_s / 60.0})


def movement(ep: Epochs) -> dict:
    """Angular speed distribution, position shifts per hour and immobility bouts
    (included epochs)."""
    d = ep.df[ep.df["included"]]
    sp = d["speed_dps"].to_numpy()
    imm = immobility_bouts(ep)
    hours = max(ep.hours(len(d)), 1e-9)
    return {
        "speed_median_dps": float(np.median(sp)) if len(sp) else np.nan,
        "speed_p95_dps": float(np.percentile(sp, 95)) if len(sp) else np.nan,
        "speed_p99_dps": float(np.percentile(sp, 99)) if len(sp) else np.nan,
        "position_shifts_per_h": float(len(position_shifts(ep)) / hours) if len(sp) else np.nan,
        "immobility_bouts": int(len(imm)),
        "immobility_total_h": float(imm["duration_min"].sum() / 60) if len(imm) else 0.0,
    }


def off_head(ep: Epochs) -> pd.DataFrame:
    """Off-head spells inside the worn window: ``start``, ``end``, ``duration_min``,
    ``source`` ("registry" or "detected") and ``reason`` (:func:`eits.wear.wear_status`)."""
    return ep.spells.copy()


PLACES = ("on the head", "in the bed, off the head", "on the table")


def period_places(periods: pd.DataFrame, ep: Epochs) -> pd.Series:
    """Where each still period was (:data:`PLACES`), from the status of the epoch at its
    middle: worn (or before surgery or after removal with the micro-motion of a living
    head, as in the operating room) on the head; off the head inside the worn window in
    the bed (a pillow, the blanket or the bedside table); otherwise on the table."""
    if not len(periods):
        return pd.Series([], dtype=object, name="place")
    mid = 0.5 * (periods["t_start_s"].to_numpy(np.float64) + periods["t_end_s"].to_numpy(
        np.float64))
    t = ep.df["t_s"].to_numpy(np.float64)
    k = np.clip(np.searchsorted(t, mid, side="right") - 1, 0, len(t) - 1)
    status = ep.df["status"].astype(str).to_numpy()[k]
    alive = micro_motion(ep.df)[k] >= ep.params.wear.micro_present
    place = np.where(status == "off head", PLACES[1],
                     np.where((status == "worn") | (status == "excluded") | alive, PLACES[0],
                              PLACES[2]))
    return pd.Series(place, index=periods.index, name="place")


def period_place_table(periods: pd.DataFrame, ep: Epochs) -> pd.DataFrame:
    """Still periods and their hours per place (:func:`period_places`)."""
    place = period_places(periods, ep)
    dur = periods["duration_s"] if len(periods) else pd.Series([], dtype=float)
    return pd.DataFrame({"periods": [int((place == p).sum()) for p in PLACES],
                         "hours": [round(float(dur[place == p].sum() / 3600), 2)
                                   for p in PLACES]},
                        index=pd.Index(PLACES, name="where"))


def data_quality(ep: Epochs) -> dict:
    """Hours of the recording per status (none of them in a compliance denominator)."""
    st = ep.df["status"].to_numpy()
    out = {f"{s.replace(' ', '_')}_h": ep.hours((st == s).sum()) for s in STATUSES}
    out["worn_h"] = ep.hours(ep.df["included"].sum())
    return out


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
    return pd.DataFrame({"hours": c * ep.epoch_s / 3600, "%": 100 * c / max(len(d), 1)},
                        index=idx)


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


# =========================================================================== summary and exports
def json_safe(x):
    """A JSON-safe copy of ``x``: numpy scalars to Python, NaN and infinities to None,
    Timestamps to ISO strings, tuples and arrays to lists (recursively)."""
    if isinstance(x, dict):
        return {str(k): json_safe(v) for k, v in x.items()}
    if isinstance(x, list | tuple | np.ndarray):
        return [json_safe(v) for v in x]
    if isinstance(x, np.generic):
        x = x.item()
    if isinstance(x, pd.Timestamp | np.datetime64):
        return None if pd.isna(x) else pd.Timestamp(x).isoformat()
    if isinstance(x, float) and not np.isfinite(x):
        return None
    if x is pd.NaT or x is pd.NA:
        return None
    return x


def _fault_summary(ep: Epochs) -> dict:
    """Minutes of epochs with a sensor fault (:mod:`eits.faults`) and what they were."""
    from eits.faults import describe

    bits = ep.df["fault"].to_numpy() if "fault" in ep.df else np.zeros(0, np.int8)
    kinds = describe(bits, ep.epoch_s)
    return {"fault_min": float(np.count_nonzero(bits) * ep.epoch_s / 60),
            "faults": "; ".join(f"{k} {v:.1f} min" for k, v in kinds.items()) or None}


def summary(ep: Epochs, qc: dict | None = None, *, gaps: pd.DataFrame | None = None) -> dict:
    """Headline figures of a patient: a flat, JSON-safe dict (every key in docs/summary.md).

    Parameters
    ----------
    ep : Epochs
    qc : dict, optional
        Reader QC (``n_blocks_skipped``, ``clipped_acc``, ``clipped_gyr``; a ``gaps``
        DataFrame is used when ``gaps`` is not given).
    gaps : DataFrame, optional
        The reader's gaps table (``duration_s``); without it (and without ``qc["gaps"]``)
        ``gaps`` and ``gaps_total_s`` are None (unknown), never 0.

    Values are Python scalars, strings or None (no NaN: an empty window gives None).
    """
    p = ep.params
    comp = compliance(ep)
    fh = ep.first_window
    key = within_column(p.headline_deg)
    d = ep.window("all")
    eps = episodes(ep)
    hr = hourly(ep)
    dq = data_quality(ep)
    spells = ep.spells
    out = {
        "headline_deg": p.headline_deg,
        "compliance_all_pct": comp.loc["all", key],
        "compliance_first_pct": comp.loc[fh, key],
        "compliance_rest_pct": comp.loc[ep.rest_window, key],
        "compliance_day_pct": comp.loc["day", key],
        "compliance_night_pct": comp.loc["night", key],
        "tilt_median_deg": float(d["tilt_deg"].median()) if len(d) else None,
        "tilt_mean_deg": float(d["tilt_deg"].mean()) if len(d) else None,
        "hours_recorded": ep.hours(len(ep.df)),
        "upright_hours_flagged": int(hr["upright_flag"].sum()) if len(hr) else 0,
        **episode_summary(eps),
        **movement(ep),
        "epoch_s": ep.epoch_s,
        "night": f"{ep.night[0]}-{ep.night[1]}",
        "surgery_end": ep.surgery_end,
        "removal_time": ep.removal,
        "removal_is_default": ep.removal_source == "default",
        "removal_source": ep.removal_source,
        "worn_h": dq["worn_h"],
        "before_surgery_h": dq["before_surgery_h"],
        "after_removal_h": dq["after_removal_h"],
        "off_head_h": dq["off_head_h"],
        "excluded_h": dq["excluded_h"],
        "off_head_min": dq["off_head_h"] * 60,
        "off_head_spells": int(len(spells)),
        "off_head_spells_registry": int((spells["source"] == "registry").sum())
        if len(spells) else 0,
        "mount_changes": int(len(ep.mount_changes)),
        **_fault_summary(ep),
        "wear_review_stretches": int(len(ep.review)),
        "wear_review_min": float(ep.review["duration_min"].sum()) if len(ep.review) else 0.0,
    }
    qc = qc or {}
    if gaps is None and isinstance(qc.get("gaps"), pd.DataFrame):
        gaps = qc["gaps"]
    out["gaps"] = int(len(gaps)) if gaps is not None else None
    out["gaps_total_s"] = (float(gaps["duration_s"].clip(lower=0).sum())
                           if gaps is not None and len(gaps) else 0.0 if gaps is not None
                           else None)
    out["skipped_blocks"] = int(qc["n_blocks_skipped"]) if "n_blocks_skipped" in qc else None
    out["clipped_samples"] = (int(sum(qc.get("clipped_acc") or [0])
                                  + sum(qc.get("clipped_gyr") or [0]))
                              if "clipped_acc" in qc or "clipped_gyr" in qc else None)
    out["gyroscope"] = bool(qc["gyroscope"]) if "gyroscope" in qc else None
    return json_safe(out)


#: Columns of :func:`export_epochs`, export name -> source column of :attr:`Epochs.df`:
#: the one place the epoch table's exported names are given (docs/exports.md). Every
#: export names its columns the same way: snake_case, the unit as the last part
#: (``_deg``, ``_dps``, ``_c``, ``_h``, ``_min``, ``_pct``), so R, SPSS and pandas read them
#: as they are.
EXPORT_COLUMNS = {
    "time": "clock",
    "hours_since_surgery": "hours_since_surgery",
    "status": "status",
    "included": "included",
    "tilt_from_supine_deg": "tilt_deg",
    "direction_of_tilt_deg": "direction_deg",
    "thesis_direction_deg": "thesis_direction_deg",
    "category": "category",
    "graft_quadrant": "graft_quadrant",
    "angular_speed_dps": "speed_dps",
    "temperature_c": "temp_c",
    "micro_motion_r": "micro_motion",
    "sensor_fault": "fault",
}


def export_epochs(ep: Epochs) -> pd.DataFrame:
    """The epoch table for export (:data:`EXPORT_COLUMNS`; documented in
    docs/exports.md). Category and graft quadrant are labels; the quadrant is empty where
    the whole graft is supported (tilt below ``graft_min_tilt_deg``, as
    :func:`graft_time` counts it) and when the operated eye is unknown."""
    d = ep.df
    out = pd.DataFrame(index=d.index)
    for name, col in EXPORT_COLUMNS.items():
        if col == "category":
            out[name] = np.asarray(CATEGORIES, dtype=object)[d[col].to_numpy(np.int64)]
        elif col == "graft_quadrant":
            q = (np.asarray(QUADRANTS, dtype=object)[d[col].to_numpy(np.int64)]
                 if col in d else np.full(len(d), None, dtype=object))
            q[~(d["tilt_deg"].to_numpy() >= ep.params.graft_min_tilt_deg)] = None
            out[name] = q
        elif col == "status":
            out[name] = d[col].astype(str)
        elif col == "fault":
            from eits.faults import FAULTS

            bits = d[col].to_numpy(np.int64) if col in d else np.zeros(len(d), np.int64)
            out[name] = ["; ".join(v for b, v in FAULTS.items() if x & b) for x in bits]
        elif col not in d:
            out[name] = np.nan
        else:
            out[name] = d[col].to_numpy()
    out.attrs["epoch_s"] = ep.epoch_s
    return out.reset_index(drop=True)
