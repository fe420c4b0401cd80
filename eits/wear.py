"""The worn window: which epochs count, and why a stretch was taken as off the head.

:func:`wear_status` gives every epoch of an epoch table (:mod:`eits.epochs`) one status
(:data:`STATUSES`):

``before surgery``
    before the end of surgery (the sensor is switched on in advance, often on a table);
``after removal``
    from the removal of the sensor at the check-up (the registry's ``sensor_removed``;
    when absent, an off-head stretch that runs to the end of the recording and starts
    after ``WearParams.removal_search_h``; else surgery end + ``default_removal_h``, with
    a warning);
``off head``
    a registry ``off_head`` window (these win over detection) or a detected spell;
``excluded``
    inside the worn window but without enough samples (a gap), or the few epochs of a
    detected change of the mount;
``worn``
    everything else: these epochs are ``included`` in the figures.

Off the head is decided on *still stretches* and never on stillness alone: the most
compliant patients lie stillest. An epoch is still when its mean angular speed is below
``still_speed_dps``, that speed varies (standard deviation over ``still_window_s``) less
than ``still_speed_sd_dps`` and its upward direction turns slower than
``still_tilt_rate_dps``; runs separated by less than ``still_merge_s`` are one stretch. A
stretch is examined when it lasts ``min_still_s``; its cues (columns of the epoch table,
shown on the patient's page):

- *micro-motion* (:mod:`eits.micromotion`): the breathing and pulse lines of a living head
  over the sensor's own noise floor, ``R``: ``absent`` below ``micro_absent``, ``present``
  from ``micro_present``, ``weak`` between;
- *temperature*: ``cold`` (median below ``cold_c`` or ``below_worn_c`` under the patient's
  own worn temperature, the median of the epochs with micro-motion present, and not
  warming) or ``cooling`` (a fall of ``cooling_drop_c`` at ``cooling_c_per_min``);
- *attitude*: the top of the head pointing down (``head_down_up_y``), which no head holds.

The rule: the part of a still stretch where micro-motion is ``absent`` for ``min_still_s``
or more is off the head (a living head always shows it; the other cues are listed with
it). Where micro-motion is ``weak`` or not measured, a temperature or attitude cue makes the
stretch off the head; without one the stretch is counted as worn and *flagged for review*
(:attr:`WearResult.review`; an unmeasured one from ``review_unmeasured_s``). Where it is
``present`` the stretch is worn; a temperature or attitude cue against it is flagged for
review too. A spell that starts at skin level and
cools starts where the temperature has fallen ``cooling_onset_c`` below that level.

A change of the mount is a jump of the upward direction by more than ``mount_jump_deg``
from the end of one still stretch to the start of the next while the gyroscope saw less
than ``mount_jump_rotation_ratio`` of that rotation in between; its transition epochs are
excluded and a warning says that posture after it is relative to the new mount. Every
detected off-head spell that ends on the head starts a new mount
(:func:`eits.pipeline.process` searches a bed calibration after it).

Thresholds and their sources: docs/methods.md ("Off the head").

Size: the worn window is one decision over the cues of each still stretch; its rules
read one another's results (a removal ends the spells, a spell starts a remount).
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass, field

import numpy as np
import pandas as pd

from eits._numeric import runs
from eits.epochs import epoch_length

#: Status of an epoch, in the order of :func:`wear_status`'s codes.
STATUSES = ("before surgery", "worn", "off head", "excluded", "after removal")

SPELL_COLUMNS = ["start", "end", "duration_min", "source", "reason"]
REVIEW_COLUMNS = ["start", "end", "duration_min", "reason"]
#: Micro-motion columns of an epoch table, gyroscope first (:mod:`eits.micromotion`).
MICRO_GYR = ("micro_gyr_breath", "micro_gyr_pulse")
MICRO_ACC = ("micro_acc_breath", "micro_acc_pulse")


class WearWarning(UserWarning):
    """The worn window rests on an assumption (no removal time, a mount change)."""


@dataclass(frozen=True)
class WearParams:
    """Rule and thresholds of the worn window (see the module docstring).

    Attributes
    ----------
    still_speed_dps : float, default 1.5
        An epoch is still when its mean angular speed is below this, deg/s (a sensor on a
        table shows gyroscope noise and residual bias, 0.1-0.5 deg/s).
    still_speed_sd_dps : float, default 0.05
        ... and the epoch speed varies (standard deviation over ``still_window_s``) less
        than this, deg/s ...
    still_window_s : float, default 60
        ... the window of that standard deviation, s (the quieter of the window ending
        and the window starting at the epoch, so stretches keep sharp edges) ...
    still_tilt_rate_dps : float, default 0.5
        ... and its upward direction turns slower than this, deg/s.
    still_merge_s : float, default 20
        Still runs separated by less movement than this are one stretch, s.
    min_still_s : float, default 300
        Shortest still stretch (and shortest spell without micro-motion) examined, s.
    micro_absent : float, default 4
        Micro-motion ``R`` below this is absent: noise only (a sensor at rest gives 1-4.7
        in 60 s windows: the four BROAD rests and simulated pillows and tables).
    micro_present : float, default 6
        ``R`` from this is a living head (breathing of 0.02 deg at 0.15 Hz, the weakest
        simulated, gives 6-10 with the AX6's gyroscope noise).
    micro_smooth_s : float, default 120
        Running median of ``R`` over this long before the thresholds, s (two windows'
        worth of hops either side: a single noisy window neither starts nor breaks a
        spell).
    review_unmeasured_s : float, default 7200
        A still stretch whose micro-motion was not measured (an epoch table without it) and
        that shows no other cue is flagged for review from this long, s (a weak measured
        one from ``min_still_s``).
    cold_c : float, default 28
        A stretch whose median temperature is below this, degC, and which is not warming,
        is cold (skin under the tape is 32-35 degC; a room 20-25).
    below_worn_c : float, default 3
        ... or whose median is this far below the patient's own worn temperature, degC.
    warming_c_per_min : float, default 0.05
        Not warming: mean temperature slope over the stretch below this, degC/min.
    cooling_drop_c : float, default 2.0
        A stretch over which the temperature falls by at least this, degC ...
    cooling_c_per_min : float, default 0.1
        ... at a mean rate of at least this, degC/min, is cooling (towards room
        temperature; sitting up cools the sensor by about 1.5 degC).
    cooling_window_s : float, default 600
        ... the rate is measured over this long from the onset of the cooling, s.
    cooling_onset_c : float, default 0.3
        A spell in a stretch that starts at skin level (at least ``cold_c``) and cools by
        ``cooling_drop_c`` starts where the temperature has fallen this far below that
        level, degC (the head may have lain still before the sensor came off).
    head_down_up_y : float, default -0.7
        A stretch with the top of the head pointing down (median ``up_y`` below this, i.e.
        more than 45 deg below the horizontal) is no head posture.
    mount_jump_deg : float, default 30
        Jump of the upward direction between consecutive still stretches, deg ...
    mount_jump_rotation_ratio : float, default 0.5
        ... with less gyroscope rotation in between than this share of the jump: a change
        of the mount.
    mount_edge_s : float, default 30
        The upward direction at a stretch's end (start) is its mean over this long, s.
    default_removal_h : float, default 24
        Removal time assumed when the registry gives none and none is detected, h after
        the end of surgery (the 24 h check-up).
    removal_search_h : float, default 20
        An off-head stretch that runs to the end of the recording and starts at least this
        long after the end of surgery is the removal, h (when the registry gives none).
    end_tolerance_s : float, default 120
        A stretch ending within this of the last epoch runs to the end of the recording, s.
    remount_tolerance_s : float, default 600
        A mount change within this of a registry remount is that remount, s.
    """

    still_speed_dps: float = 1.5
    still_speed_sd_dps: float = 0.05
    still_window_s: float = 60.0
    still_tilt_rate_dps: float = 0.5
    still_merge_s: float = 20.0
    min_still_s: float = 300.0
    micro_absent: float = 4.0
    micro_present: float = 6.0
    micro_smooth_s: float = 120.0
    review_unmeasured_s: float = 7200.0
    cold_c: float = 28.0
    below_worn_c: float = 3.0
    warming_c_per_min: float = 0.05
    cooling_drop_c: float = 2.0
    cooling_c_per_min: float = 0.1
    cooling_window_s: float = 600.0
    cooling_onset_c: float = 0.3
    head_down_up_y: float = -0.7
    mount_jump_deg: float = 30.0
    mount_jump_rotation_ratio: float = 0.5
    mount_edge_s: float = 30.0
    default_removal_h: float = 24.0
    removal_search_h: float = 20.0
    end_tolerance_s: float = 120.0
    remount_tolerance_s: float = 600.0


@dataclass
class WearResult:
    """Output of :func:`wear_status`.

    Attributes
    ----------
    status : ndarray of str, one per epoch (:data:`STATUSES`).
    spells : DataFrame of off-head spells (``start``, ``end`` clock Timestamps,
        ``duration_min`` inside the worn window, ``source`` "registry"/"detected",
        ``reason``: every cue with its value), in time order.
    removal : Timestamp of the removal (start of "after removal").
    removal_source : "registry", "detected" or "default".
    mount_changes : DataFrame (``start``, ``end``, ``jump_deg``, ``rotation_deg``,
        ``registered``: near a registry remount).
    warnings : list of str (also issued as :class:`WearWarning`).
    review : DataFrame of still stretches counted as worn on mixed evidence (``start``,
        ``end``, ``duration_min`` inside the worn window, ``reason``): a reviewer should
        look at them (a registry ``off_head`` window settles one).
    """

    status: np.ndarray
    spells: pd.DataFrame
    removal: pd.Timestamp
    removal_source: str
    mount_changes: pd.DataFrame
    warnings: list
    review: pd.DataFrame = field(default_factory=lambda: pd.DataFrame(columns=REVIEW_COLUMNS))


def micro_motion(df: pd.DataFrame) -> np.ndarray:
    """The micro-motion ``R`` of each epoch (float, NaN where not measured): the larger of
    the gyroscope's breathing and pulse statistics, or the accelerometer's when the table
    has no gyroscope statistics."""
    for cols in (MICRO_GYR, MICRO_ACC):
        have = [c for c in cols if c in df]
        if have:
            v = np.fmax.reduce([df[c].to_numpy(np.float64) for c in have])
            if np.isfinite(v).any():
                return v
    return np.full(len(df), np.nan)


def has_gyroscope(df: pd.DataFrame) -> bool:
    """Whether an epoch table comes from a recording with a gyroscope: its gyroscope
    micro-motion columns hold a value (a table without micro-motion columns counts as one:
    the rules as tuned)."""
    have = [c for c in MICRO_GYR if c in df]
    return not have or any(np.isfinite(df[c].to_numpy(np.float64)).any() for c in have)


def _still_stretches(df: pd.DataFrame, epoch_s: float, p: WearParams):
    """Start/stop epoch indices of still stretches (merged across short movements).

    Without a gyroscope the speed is how fast gravity turns (:func:`eits.epochs.
    gravity_speed_dps`), whose noise (0.06-0.3 deg/s over 60 s, AX6 to AX3 noise, 400 to
    25 Hz) is above ``still_speed_sd_dps``, a gyroscope's: that test is left out, and the
    tilt rate (the same gravity, over an epoch) says what it would; and still runs are not
    merged across a movement after which gravity points ``mount_jump_deg`` elsewhere."""
    up = df[["up_x", "up_y", "up_z"]].to_numpy(np.float64)
    cosd = np.clip(np.sum(up[1:] * up[:-1], axis=1), -1.0, 1.0)
    rate = np.concatenate([[0.0], np.degrees(np.arccos(cosd)) / epoch_s])
    speed = df["speed_dps"].astype(np.float64)
    win = max(2, int(round(p.still_window_s / epoch_s)))
    # the smaller of the trailing and leading windows: sharp edges where motion starts
    back = speed.rolling(win, min_periods=2).std().to_numpy()
    fwd = speed[::-1].rolling(win, min_periods=2).std().to_numpy()[::-1]
    sd = np.nan_to_num(np.fmin(back, fwd), nan=0.0)
    sd_ok = sd < p.still_speed_sd_dps if has_gyroscope(df) else np.ones(len(sd), bool)
    still = (speed.to_numpy() < p.still_speed_dps) & sd_ok & \
        (rate < p.still_tilt_rate_dps) & df["valid"].to_numpy(bool)
    s0, e0 = runs(still)
    s, e = s0, e0
    if len(s) > 1:
        join = (s[1:] - e[:-1]) * epoch_s < p.still_merge_s
        if not has_gyroscope(df):
            # no micro-motion to end a spell where the head comes back: a short movement
            # after which gravity points elsewhere (picked up from a table and taped on)
            # ends the stretch
            k = max(1, int(round(p.mount_edge_s / epoch_s)))
            turn = np.array([np.degrees(np.arccos(np.clip(
                _mean_up(up[max(a0, b0 - k):b0]) @ _mean_up(up[a1:min(b1, a1 + k)]), -1, 1)))
                for a0, b0, a1, b1 in zip(s[:-1], e[:-1], s[1:], e[1:], strict=True)])
            join &= turn < p.mount_jump_deg
        s = np.concatenate([s[:1], s[1:][~join]])
        e = np.concatenate([e[:-1][~join], e[-1:]])
    return s, e, s0, e0


def _mean_up(up: np.ndarray) -> np.ndarray:
    m = up.mean(axis=0)
    return m / max(np.linalg.norm(m), 1e-12)


def _mount_jumps(df, up, speed, valid, s0, e0, epoch_s, p):
    """Mount changes between consecutive still runs: ``[(b0, a1, jump, turned)]``."""
    jumps = []
    edge = max(1, int(round(p.mount_edge_s / epoch_s)))
    for i in range(1, len(s0)):
        a0, b0, a, b = s0[i - 1], e0[i - 1], s0[i], e0[i]
        if min(b0 - a0, b - a) < edge or not valid[b0:a].all():
            continue  # too short to know the direction, or a data gap in between
        u0, u1 = _mean_up(up[b0 - edge:b0]), _mean_up(up[a:a + edge])
        jump = float(np.degrees(np.arccos(np.clip(u0 @ u1, -1.0, 1.0))))
        turned = float(speed[b0:a].sum() * epoch_s)
        if jump > p.mount_jump_deg and turned < p.mount_jump_rotation_ratio * jump:
            jumps.append((int(b0), int(a), jump, turned))
    return jumps


def _temperature_cues(tt: np.ndarray, epoch_s: float, worn_c: float | None,
                      p: WearParams) -> tuple[list[str], int]:
    """Temperature cues of a stretch (``cold``, ``cooling``) and where a spell that starts at
    skin level begins (index into the stretch)."""
    cues, onset = [], 0
    if len(tt) < 2 or not np.isfinite(tt).all():
        return cues, onset
    t_min = np.arange(len(tt)) * epoch_s / 60.0
    slope = float(np.polyfit(t_min, tt, 1)[0])
    med = float(np.median(tt))
    if slope < p.warming_c_per_min:
        if med < p.cold_c:
            cues.append(f"cold ({med:.1f} degC)")
        elif worn_c is not None and med < worn_c - p.below_worn_c:
            cues.append(f"cold for this patient ({med:.1f} degC, worn {worn_c:.1f} degC)")
    k = max(1, int(round(p.still_window_s / epoch_s)))  # robust ends: medians
    level = float(np.median(tt[:k]))
    below = np.flatnonzero(tt < level - p.cooling_onset_c)
    drop = level - float(np.median(tt[-k:]))
    if len(below) and drop >= p.cooling_drop_c:
        # the rate over the first cooling_window_s after the onset (a head that lay still
        # before the sensor came off does not dilute it)
        c0 = int(below[0])
        c1 = min(len(tt), c0 + max(2, int(round(p.cooling_window_s / epoch_s))))
        rate = (tt[c0] - tt[c1 - 1]) / max((c1 - 1 - c0) * epoch_s / 60.0, 1e-9)
        if rate >= p.cooling_c_per_min:
            cues.append(f"cooling ({drop:.1f} degC, {rate:.2f} degC/min)")
            if level >= p.cold_c:  # it started at skin level: the spell starts here
                onset = c0
    return cues, onset


def _detect(df: pd.DataFrame, epoch_s: float, p: WearParams):
    """Detected off-head stretches ``[(a, b, reason)]``, stretches for review
    ``[(a, b, reason)]`` and mount changes (the rule: module docstring)."""
    s, e, s0, e0 = _still_stretches(df, epoch_s, p)
    temp = df["temp_c"].to_numpy(np.float64) if "temp_c" in df else None
    speed = df["speed_dps"].to_numpy(np.float64)
    valid = df["valid"].to_numpy(bool)
    up = df[["up_x", "up_y", "up_z"]].to_numpy(np.float64)
    micro = micro_motion(df)
    gyro_micro = has_gyroscope(df)
    if np.isfinite(micro).any() and p.micro_smooth_s > 0:  # one noisy window is no breath
        k = max(1, int(round(p.micro_smooth_s / epoch_s)))
        micro = pd.Series(micro).rolling(k, center=True, min_periods=1).median().to_numpy()
    jumps = _mount_jumps(df, up, speed, valid, s0, e0, epoch_s, p)
    alive = np.isfinite(micro) & (micro >= p.micro_present) & valid
    worn_c = (float(np.median(temp[alive])) if temp is not None and alive.sum() > 60 / epoch_s
              else None)
    n_min = int(np.ceil(p.min_still_s / epoch_s))
    found, review = [], []

    def cues_of(a, b):
        tc, onset = _temperature_cues(temp[a:b], epoch_s, worn_c, p) if temp is not None \
            else ([], 0)
        ac = ([f"orientation no head holds (top of the head down, up_y "
               f"{np.median(up[a + onset:b, 1]):.2f})"]
              if np.median(up[a + onset:b, 1]) < p.head_down_up_y else [])
        return tc + ac, onset

    for a, b in zip(s, e, strict=True):
        if b - a < n_min:
            continue
        m = micro[a:b]
        absent = np.isfinite(m) & (m < p.micro_absent)
        r0, r1 = runs(absent)
        keep = (r1 - r0) >= n_min
        covered = np.zeros(b - a, dtype=bool)
        for i0, i1 in zip(r0[keep], r1[keep], strict=True):  # no micro-motion: off the head
            cues, _ = cues_of(a + i0, a + i1)
            if not gyro_micro and not cues:
                # the gyroscope's micro-motion tells a still living head from a sensor at
                # rest; the accelerometer's is weaker (a still sleeper's R falls under
                # micro_absent): without a gyroscope its absence needs another cue
                continue
            med = float(np.nanmedian(m[i0:i1]))
            found.append((a + int(i0), a + int(i1),
                          "; ".join([f"no micro-motion (R {med:.1f} < {p.micro_absent:g})",
                                     *cues])))
            covered[i0:i1] = True
        # the rest of the stretch: weak, unmeasured or present micro-motion
        for i0, i1 in zip(*runs(~covered), strict=True):
            if i1 - i0 < n_min:
                continue
            mm = m[i0:i1]
            med = float(np.nanmedian(mm)) if np.isfinite(mm).any() else float("nan")
            cues, onset = cues_of(a + i0, a + i1)
            if np.isfinite(med) and med >= p.micro_present:
                if cues:
                    review.append((a + int(i0), a + int(i1),
                                   f"micro-motion of a living head (R {med:.1f}) but "
                                   + "; ".join(cues)))
                continue
            what = (f"weak micro-motion (R {med:.1f})" if np.isfinite(med)
                    else "micro-motion not measured")
            if cues:
                found.append((a + int(i0) + onset, a + int(i1), "; ".join([what, *cues])))
            elif np.isfinite(med) or (i1 - i0) * epoch_s >= p.review_unmeasured_s:
                review.append((a + int(i0), a + int(i1),
                               f"still for {(i1 - i0) * epoch_s / 60:.0f} min, {what}, "
                               "temperature and attitude of a head"))
    found.sort()
    return found, review, jumps


def _as_windows(where: str, windows) -> list[tuple[pd.Timestamp, pd.Timestamp]]:
    out = []
    for w in windows or ():
        try:
            a, b = (pd.Timestamp(x) for x in w)
        except (TypeError, ValueError) as exc:
            raise ValueError(f"{where}: expected (start, end) date-times, found {w!r}") from exc
        if not a < b:
            raise ValueError(f"{where}: window {w!r} ends before it starts; swap start and end")
        out.append((a, b))
    return sorted(out)


def _clip_rows(rows: list[dict], t0: pd.Timestamp, removal: pd.Timestamp,
               columns: list[str]) -> pd.DataFrame:
    """Rows overlapping the worn window, with their ``duration_min`` inside it."""
    out = []
    for r in rows:
        a, b = max(r["start"], t0), min(r["end"], removal)
        if b > a:
            out.append({**r, "duration_min": (b - a).total_seconds() / 60})
    table = pd.DataFrame(out, columns=columns)
    if len(table):
        table = table.sort_values("start", kind="stable").reset_index(drop=True)
    return table


def wear_status(df: pd.DataFrame, surgery_end, *, removed=None, off_head=(), remounts=(),
                params: WearParams | None = None, epoch_s: float | None = None,
                clock: pd.Series | None = None) -> WearResult:
    """Status of every epoch, the off-head spells and the stretches for review (rule: the
    module docstring).

    Parameters
    ----------
    df : DataFrame
        Epoch table (:func:`eits.epochs.epoch_table`): ``t_s``, ``up_x/y/z``, ``speed_dps``,
        ``valid`` and, if available, ``temp_c`` and the micro-motion columns.
    surgery_end : Timestamp
        End of surgery (local clock, the device's clock).
    removed : Timestamp, optional
        Removal of the sensor (registry ``sensor_removed``).
    off_head : sequence of (start, end)
        Registry windows when the sensor was known to be off the head; they win over
        detection (a detected spell or a stretch for review that overlaps one is dropped).
    remounts : sequence of Timestamps
        Registry re-tapings: a mount change detected within ``remount_tolerance_s`` of one
        is expected (listed, ``registered`` True, no warning).
    params : WearParams
    epoch_s : float, optional
        Epoch length, s (default: the table's own, :func:`eits.epochs.epoch_length`).
    clock : Series of Timestamps, optional
        Epoch start clock times (default from ``t_s``).
    """
    p = params or WearParams()
    ep_s = epoch_length(df, epoch_s)
    n = len(df)
    t0 = pd.Timestamp(surgery_end)
    clk = pd.to_datetime(df["t_s"], unit="s") if clock is None else clock
    clk_ns = clk.to_numpy("datetime64[ns]")
    msgs: list[str] = []
    registry = _as_windows("off_head", off_head)
    found, review, jumps = _detect(df, ep_s, p) if n else ([], [], [])

    # the removal: registry, else a detected final stretch, else the default
    end_i = n - 1
    if removed is not None:
        removal, source = pd.Timestamp(removed), "registry"
    else:
        removal, source = t0 + pd.Timedelta(hours=p.default_removal_h), "default"
        tol = int(np.ceil(p.end_tolerance_s / ep_s))
        if found and found[-1][1] >= end_i + 1 - tol:
            start = pd.Timestamp(clk_ns[found[-1][0]])
            if start >= t0 + pd.Timedelta(hours=p.removal_search_h):
                removal, source = start, "detected"
                found = found[:-1]
        if source == "default":
            msgs.append(f"no sensor_removed time in the registry and no removal detected: the "
                        f"worn window ends at surgery end + {p.default_removal_h:g} h "
                        f"({removal:%Y-%m-%d %H:%M}); add sensor_removed to the patient entry")
    t0_ns, rem_ns = np.datetime64(t0.as_unit("ns")), np.datetime64(removal.as_unit("ns"))

    def at(i):  # clock time of epoch i's start (the end of the table for i == n)
        return pd.Timestamp(clk_ns[i] if i < n else
                            clk_ns[-1] + np.timedelta64(int(ep_s * 1e9), "ns"))

    status = np.full(n, "worn", dtype=object)
    spells = []
    reg_mask = np.zeros(n, dtype=bool)
    for a, b in registry:
        m = (clk_ns >= np.datetime64(a.as_unit("ns"))) & (clk_ns < np.datetime64(b.as_unit("ns")))
        reg_mask |= m
        spells.append({"start": a, "end": b, "source": "registry",
                       "reason": "registry off_head window"})
    excl = ~df["valid"].to_numpy(bool)
    known = [pd.Timestamp(r) for r in remounts or ()]
    registered = []
    for b0, a1, jump, turned in jumps:
        excl[b0:a1] = True
        at_b0 = pd.Timestamp(clk_ns[b0])
        registered.append(any(abs((at_b0 - r).total_seconds()) <= p.remount_tolerance_s
                              for r in known))
        if registered[-1]:
            continue
        msgs.append(f"the mount changed at {at_b0:%Y-%m-%d %H:%M:%S}: the upward direction "
                    f"jumped {jump:.0f} deg with {turned:.0f} deg of rotation in between; "
                    "posture after it is relative to the new mount (add a remount to the "
                    "registry)")
    det_mask = np.zeros(n, dtype=bool)
    for a, b, reason in found:
        if reg_mask[a:b].any():
            continue  # the registry's times win
        det_mask[a:b] = True
        spells.append({"start": at(a), "end": at(b), "source": "detected", "reason": reason})
    flagged = [{"start": at(a), "end": at(b), "reason": reason} for a, b, reason in review
               if not reg_mask[a:b].any()]
    status[excl] = "excluded"
    status[det_mask] = "off head"
    status[reg_mask] = "off head"
    status[clk_ns < t0_ns] = "before surgery"
    status[clk_ns >= rem_ns] = "after removal"

    table = _clip_rows(spells, t0, removal, SPELL_COLUMNS)
    review_table = _clip_rows(flagged, t0, removal, REVIEW_COLUMNS)
    for r in review_table.itertuples():
        msgs.append(f"{r.start:%Y-%m-%d %H:%M}-{r.end:%H:%M} ({r.duration_min:.0f} min) is "
                    f"counted as worn on mixed evidence ({r.reason}); review it, and add an "
                    "off_head window to the registry if the sensor was off the head")
    mounts = pd.DataFrame(
        [{"start": pd.Timestamp(clk_ns[b0]), "end": pd.Timestamp(clk_ns[min(a1, n - 1)]),
          "jump_deg": j, "rotation_deg": r, "registered": reg}
         for (b0, a1, j, r), reg in zip(jumps, registered, strict=True)],
        columns=["start", "end", "jump_deg", "rotation_deg", "registered"])
    for m in msgs:
        warnings.warn(m, WearWarning, stacklevel=2)
    return WearResult(status=status, spells=table, removal=removal, removal_source=source,
                      mount_changes=mounts, warnings=msgs, review=review_table)
