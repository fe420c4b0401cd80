"""Posture epochs and the worn window: which epochs count.

Two builders make the epoch table the posture figures start from (one row per epoch,
the epoch length recorded in ``df.attrs["epoch_s"]``):

- :func:`epoch_table` from a recording and its head orientation (the pipeline);
- :func:`truth_epochs` from the ground truth of a simulated recording.

:func:`wear_status` then gives every epoch one status (:data:`STATUSES`):

``before surgery``
    before the end of surgery (the sensor is switched on in advance, often on a table);
``after removal``
    from the removal of the sensor at the 24 h check-up (the registry's
    ``sensor_removed``; when absent, an off-head stretch that runs to the end of the
    recording and starts after ``WearParams.removal_search_h``; else surgery end +
    ``WearParams.default_removal_h``, with a warning);
``off head``
    a registry ``off_head`` window (these win over detection) or a detected spell;
``excluded``
    inside the worn window but without enough samples (a gap), or the few epochs of a
    detected change of the mount;
``worn``
    everything else: these epochs are ``included`` in the figures.

Detection of the sensor lying off the head (rule and thresholds in :class:`WearParams`)
works on stretches of stillness beyond physiological micro-motion: an epoch is still when
its mean angular speed is below ``still_speed_dps``, that speed varies (standard deviation
over ``still_window_s`` before or after the epoch) less than ``still_speed_sd_dps`` (a head on a
pillow moves with breathing and pulse; a sensor on a table shows gyroscope noise only),
and its upward direction turns slower than ``still_tilt_rate_dps``; still runs separated
by less than ``still_merge_s`` are one stretch. A stretch of at
least ``min_still_s`` is off the head when any of these holds:

1. *cold*: its median temperature is below ``cold_c`` and it is not warming (mean slope
   below ``warming_c_per_min``, least-squares; a sensor just taped on warms from room
   temperature);
2. *cooling*: the temperature falls by at least ``cooling_drop_c`` over the stretch
   (median of its first minute to median of its last), at least ``cooling_c_per_min``
   over the first ``cooling_window_s`` after the onset of the fall (a head that sits up
   cools by ~1.5 degC, slowly);
3. *orientation no head holds*: the top of the head points down (median ``up_y`` below
   ``head_down_up_y``);
4. *no micro-motion for long*: the stretch lasts at least ``motionless_min_s`` (no head
   is that still for that long, whatever the temperature: a sensor fallen into the warm
   bed).

When the stretch starts at skin level (at least ``cold_c``) and cools by
``cooling_drop_c``, the spell starts where the temperature has fallen ``cooling_onset_c``
below that level (the head may have lain still before the sensor came off).

A change of the mount is a jump of the upward direction by more than ``mount_jump_deg``
from the end of one still stretch to the start of the next while the gyroscope saw less
than ``mount_jump_rotation_ratio`` of that rotation in between (the sensor was re-taped
or slipped, no head turn explains it); its transition epochs are excluded and a warning
says that posture after it is relative to the new mount.

Off-head spells are listed with their start, end, duration, source (``registry`` or
``detected``) and reason (:func:`wear_status`).

Size: the epoch builders and the worn window (status, off-head spells, removal, mount
changes) work on the same epoch table and thresholds (:class:`WearParams`).
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np
import pandas as pd

from eits._numeric import epoch_posture, next_epoch_start, run_halves
from eits.orientation import qconj, rotate

#: Status of an epoch, in the order of :func:`wear_status`'s codes.
STATUSES = ("before surgery", "worn", "off head", "excluded", "after removal")

SPELL_COLUMNS = ["start", "end", "duration_min", "source", "reason"]


class WearWarning(UserWarning):
    """The worn window rests on an assumption (no removal time, a mount change)."""


# =========================================================================== epoch tables
def epoch_length(df: pd.DataFrame, epoch_s: float | None = None) -> float:
    """The epoch length of a table: ``df.attrs["epoch_s"]``, else the spacing of ``t_s``.

    Raises ValueError if a given ``epoch_s`` disagrees with the table's own.
    """
    own = df.attrs.get("epoch_s")
    if own is None and "t_s" in df and len(df) > 1:
        own = float(np.median(np.diff(df["t_s"].to_numpy(np.float64))))
    if epoch_s is not None and own is not None and not np.isclose(own, epoch_s, rtol=1e-6):
        raise ValueError(f"epoch table has {own:g} s epochs, but epoch_s={epoch_s:g} was given")
    out = float(epoch_s if epoch_s is not None else own if own is not None else 1.0)
    if not out > 0:
        raise ValueError(f"epoch length must be positive, found {out!r}")
    return out


def epoch_table(rec, q_head: np.ndarray, epoch_s: float = 1.0) -> pd.DataFrame:
    """Per-epoch posture inputs from the head orientation.

    Parameters
    ----------
    rec : Recording
        Head-frame, calibrated, drift-corrected recording (``t_s``, ``gyr_dps``, blocks
        with ``temp_c``).
    q_head : ndarray (N, 4)
        Head-to-reference quaternions, scalar first.
    epoch_s : float
        Epoch length, s; epoch ``k`` holds the samples with
        ``k <= (t - t[0]) / epoch_s < k + 1``.

    Returns
    -------
    DataFrame
        ``t_s`` (epoch start, device clock, s), ``up_x/y/z`` (unit upward direction in
        head coordinates: the third row of the rotation matrix, the gravity form),
        ``zref_x/y/z`` (head z axis in the reference frame, the thesis form),
        ``speed_dps`` (mean angular speed), ``valid`` (at least half the nominal number
        of samples), ``temp_c`` (temperature of the block holding the epoch's first
        sample, interpolated). ``attrs["epoch_s"]`` is the epoch length.
    """
    if not epoch_s > 0:
        raise ValueError(f"epoch_s must be positive, found {epoch_s!r}")
    t = rec.t_s
    n_ep = int((t[-1] - t[0]) // epoch_s) + 1
    up, zr, speed, counts = _epoch_sums(q_head, rec.gyr_dps, t, float(epoch_s), n_ep)
    up /= np.maximum(np.linalg.norm(up, axis=1, keepdims=True), 1e-12)
    zr /= np.maximum(np.linalg.norm(zr, axis=1, keepdims=True), 1e-12)
    cols = {"t_s": t[0] + np.arange(n_ep) * epoch_s}
    for i, ax in enumerate("xyz"):
        cols[f"up_{ax}"] = up[:, i].astype(np.float32)
    for i, ax in enumerate("xyz"):
        cols[f"zref_{ax}"] = zr[:, i].astype(np.float32)
    cols["speed_dps"] = (speed / np.maximum(counts, 1)).astype(np.float32)
    cols["valid"] = counts >= 0.5 * epoch_s * rec.fs_hz
    first = np.searchsorted(t, t[0] + np.arange(n_ep) * epoch_s)  # first sample per epoch
    cols["temp_c"] = np.interp(first, rec.block_mid(), rec.blocks["temp_c"].to_numpy()
                               ).astype(np.float32)
    df = pd.DataFrame(cols)
    df.attrs["epoch_s"] = float(epoch_s)
    return df


def _epoch_sums(q, gyr, t, epoch_s: float, n_ep: int):
    """:func:`eits._numeric.epoch_posture` over all samples, the two halves (split where an
    epoch starts) on two cores. Each epoch's sums come from one half, so they are the
    single pass's to the last bit; the second half is redone from the first's last epoch
    should its assumed start differ (times that step back)."""
    n = len(t)

    def split(m):
        return next_epoch_start(t, m, epoch_s, n_ep)

    def part(i0, i1):
        last0 = 0 if i0 == 0 else max(0, min(int((t[i0 - 1] - t[0]) // epoch_s), n_ep - 1))
        return epoch_posture(q, gyr, t, epoch_s, n_ep, i0, i1, last0), last0

    (a, _), (b, last0) = run_halves(part, n, split)
    if a[4] != last0:  # times stepped back in the first half: go on from where it ended
        b = epoch_posture(q, gyr, t, epoch_s, n_ep, split(n // 2), n, a[4])
    return a[0] + b[0], a[1] + b[1], a[2] + b[2], a[3] + b[3]


def truth_epochs(truth, t0_s: float, n_epochs: int, epoch_s: float = 1.0) -> pd.DataFrame:
    """Per-epoch posture inputs from the ground truth of a simulated recording.

    Columns as :func:`epoch_table`: ``t_s``, ``up_x/y/z`` and ``zref_x/y/z`` (the mean
    over the epoch's truth samples, normalised), ``speed_dps`` (true angular speed from
    consecutive truth quaternions, ``2 arccos|q_i . q_i+1| / dt``), ``valid`` (the epoch
    has truth samples with a head orientation: the truth is NaN off the head),
    ``temp_c`` (true sensor temperature at the epoch start), and
    ``true_status`` when the truth carries a per-second status (``truth.status``, codes
    into :data:`eits.simulate.truth.STATUSES`, or labels). ``attrs["epoch_s"]`` is the epoch length.
    """
    if not epoch_s > 0:
        raise ValueError(f"epoch_s must be positive, found {epoch_s!r}")
    q = np.asarray(truth.q_head, np.float64)
    t = np.asarray(truth.t_s, np.float64)
    e_all = np.floor((t - t0_s) / epoch_s).astype(np.int64)
    finite = np.isfinite(q).all(axis=1)  # NaN while the sensor is off the head
    ok = (e_all >= 0) & (e_all < n_epochs) & finite
    e, qk = e_all[ok], q[ok]
    up = rotate(qconj(qk), np.array([0.0, 0.0, 1.0]))
    zr = rotate(qk, np.array([0.0, 0.0, 1.0]))
    cols = {"t_s": t0_s + np.arange(n_epochs) * epoch_s}
    for name, v in (("up", up), ("zref", zr)):
        s = np.stack([np.bincount(e, v[:, i], minlength=n_epochs) for i in range(3)], axis=1)
        s /= np.maximum(np.linalg.norm(s, axis=1, keepdims=True), 1e-12)
        for i, ax in enumerate("xyz"):
            cols[f"{name}_{ax}"] = s[:, i]
    counts = np.bincount(e, minlength=n_epochs)
    speed = np.zeros(n_epochs)
    if len(t) > 1:
        dot = np.abs(np.sum(q[1:] * q[:-1], axis=1))
        rate = np.degrees(2 * np.arccos(np.clip(dot, 0.0, 1.0))) / np.maximum(np.diff(t), 1e-9)
        ok2 = ok[:-1] & ok[1:]
        speed = np.bincount(e_all[:-1][ok2], rate[ok2], minlength=n_epochs)
        speed /= np.maximum(np.bincount(e_all[:-1][ok2], minlength=n_epochs), 1)
    cols["speed_dps"] = speed
    cols["valid"] = counts > 0
    grid = np.asarray(getattr(truth, "bias_t_s", []), np.float64)
    temp = np.asarray(getattr(truth, "temp_c", []), np.float64)
    if len(grid) and len(grid) == len(temp):
        cols["temp_c"] = np.interp(cols["t_s"], grid, temp)
    status = getattr(truth, "status", None)
    if status is not None and len(grid) == len(status):
        lab = np.asarray(status)
        if lab.dtype.kind in "iu":
            try:  # the simulator's own code order
                from eits.simulate.truth import STATUSES as codes
            except ImportError:  # pragma: no cover - older simulator
                codes = STATUSES
            lab = np.asarray(codes, dtype=object)[lab]
        idx = np.clip(np.searchsorted(grid, cols["t_s"], side="right") - 1, 0, len(grid) - 1)
        cols["true_status"] = lab[idx]
    df = pd.DataFrame(cols)
    df.attrs["epoch_s"] = float(epoch_s)
    return df


# =========================================================================== worn window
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
        than this, deg/s (noise only; micro-motion of a head varies by 0.1-1 deg/s) ...
    still_window_s : float, default 60
        ... the window of that standard deviation, s (the quieter of the window ending
        and the window starting at the epoch, so stretches keep sharp edges) ...
    still_tilt_rate_dps : float, default 0.5
        ... and its upward direction turns slower than this, deg/s.
    still_merge_s : float, default 20
        Still runs separated by less movement than this are one stretch, s (a pillow
        jostled by the patient).
    min_still_s : float, default 300
        Shortest still stretch examined, s.
    cold_c : float, default 28
        A still stretch whose median temperature is below this, degC, and which is not
        warming, is off the head (skin under the tape is 32-35 degC; a room 20-25).
    warming_c_per_min : float, default 0.05
        Not warming: mean temperature slope over the stretch below this, degC/min.
    cooling_drop_c : float, default 2.0
        A still stretch over which the temperature falls by at least this, degC ...
    cooling_c_per_min : float, default 0.1
        ... at a mean rate of at least this, degC/min, is off the head (cooling towards
        room temperature; sitting up cools the sensor by about 1.5 degC).
    cooling_window_s : float, default 600
        ... the rate is measured over this long from the onset of the cooling, s.
    cooling_onset_c : float, default 0.3
        A spell in a stretch that starts at skin level (at least ``cold_c``) and cools by
        ``cooling_drop_c`` starts where the temperature has fallen this far below that
        level, degC (the head may have lain still before the sensor came off).
    head_down_up_y : float, default -0.7
        A still stretch with the top of the head pointing down (median ``up_y`` below
        this, i.e. more than 45 deg below the horizontal) is no head posture.
    motionless_min_s : float, default 7200
        A still stretch (no micro-motion) at least this long is off the head whatever the
        temperature, s.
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
    cold_c: float = 28.0
    warming_c_per_min: float = 0.05
    cooling_drop_c: float = 2.0
    cooling_c_per_min: float = 0.1
    cooling_window_s: float = 600.0
    cooling_onset_c: float = 0.3
    head_down_up_y: float = -0.7
    motionless_min_s: float = 7200.0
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
        ``reason``), in time order.
    removal : Timestamp of the removal (start of "after removal").
    removal_source : "registry", "detected" or "default".
    mount_changes : DataFrame (``start``, ``end``, ``jump_deg``, ``rotation_deg``,
        ``registered``: near a registry remount).
    warnings : list of str (also issued as :class:`WearWarning`).
    """

    status: np.ndarray
    spells: pd.DataFrame
    removal: pd.Timestamp
    removal_source: str
    mount_changes: pd.DataFrame
    warnings: list


def _runs(mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    m = np.concatenate([[0], np.asarray(mask).astype(np.int8), [0]])
    e = np.flatnonzero(np.diff(m))
    return e[::2], e[1::2]


def _still_stretches(df: pd.DataFrame, epoch_s: float, p: WearParams):
    """Start/stop epoch indices of still stretches (merged across short movements)."""
    up = df[["up_x", "up_y", "up_z"]].to_numpy(np.float64)
    cosd = np.clip(np.sum(up[1:] * up[:-1], axis=1), -1.0, 1.0)
    rate = np.concatenate([[0.0], np.degrees(np.arccos(cosd)) / epoch_s])
    speed = df["speed_dps"].astype(np.float64)
    win = max(2, int(round(p.still_window_s / epoch_s)))
    # the smaller of the trailing and leading windows: sharp edges where motion starts
    back = speed.rolling(win, min_periods=2).std().to_numpy()
    fwd = speed[::-1].rolling(win, min_periods=2).std().to_numpy()[::-1]
    sd = np.nan_to_num(np.fmin(back, fwd), nan=0.0)
    still = (speed.to_numpy() < p.still_speed_dps) & (sd < p.still_speed_sd_dps) & \
        (rate < p.still_tilt_rate_dps) & df["valid"].to_numpy(bool)
    s0, e0 = _runs(still)
    s, e = s0, e0
    if len(s) > 1:
        join = (s[1:] - e[:-1]) * epoch_s < p.still_merge_s
        s = np.concatenate([s[:1], s[1:][~join]])
        e = np.concatenate([e[:-1][~join], e[-1:]])
    return s, e, s0, e0


def _mean_up(up: np.ndarray) -> np.ndarray:
    m = up.mean(axis=0)
    return m / max(np.linalg.norm(m), 1e-12)


def _detect(df: pd.DataFrame, epoch_s: float, p: WearParams):
    """Detected off-head stretches ``[(a, b, reason)]`` and mount changes."""
    s, e, s0, e0 = _still_stretches(df, epoch_s, p)
    temp = df["temp_c"].to_numpy(np.float64) if "temp_c" in df else None
    speed = df["speed_dps"].to_numpy(np.float64)
    valid = df["valid"].to_numpy(bool)
    up = df[["up_x", "up_y", "up_z"]].to_numpy(np.float64)
    found, jumps = [], []
    edge = max(1, int(round(p.mount_edge_s / epoch_s)))
    for i in range(1, len(s0)):  # mount change between consecutive still runs
        a0, b0, a, b = s0[i - 1], e0[i - 1], s0[i], e0[i]
        if min(b0 - a0, b - a) < edge or not valid[b0:a].all():
            continue  # too short to know the direction, or a data gap in between
        u0, u1 = _mean_up(up[b0 - edge:b0]), _mean_up(up[a:a + edge])
        jump = float(np.degrees(np.arccos(np.clip(u0 @ u1, -1.0, 1.0))))
        turned = float(speed[b0:a].sum() * epoch_s)
        if jump > p.mount_jump_deg and turned < p.mount_jump_rotation_ratio * jump:
            jumps.append((int(b0), int(a), jump, turned))
    for a, b in zip(s, e, strict=True):
        dur_s = (b - a) * epoch_s
        if dur_s < p.min_still_s:
            continue
        reasons = []
        onset = 0  # where the spell starts inside the stretch
        if temp is not None:
            tt = temp[a:b]
            t_min = np.arange(len(tt)) * epoch_s / 60.0
            slope = float(np.polyfit(t_min, tt, 1)[0]) if len(tt) > 1 else 0.0
            if np.median(tt) < p.cold_c and slope < p.warming_c_per_min:
                reasons.append(f"cold ({np.median(tt):.1f} degC)")
            k = max(1, int(round(p.still_window_s / epoch_s)))  # robust ends: medians
            level = float(np.median(tt[:k]))
            below = np.flatnonzero(tt < level - p.cooling_onset_c)
            drop = level - float(np.median(tt[-k:]))
            if len(below) and drop >= p.cooling_drop_c:
                # the rate over the first cooling_window_s after the onset (a head that
                # lay still before the sensor came off does not dilute it)
                c0 = int(below[0])
                c1 = min(len(tt), c0 + max(2, int(round(p.cooling_window_s / epoch_s))))
                rate = (tt[c0] - tt[c1 - 1]) / max((c1 - 1 - c0) * epoch_s / 60.0, 1e-9)
                if rate >= p.cooling_c_per_min:
                    reasons.append(f"cooling ({drop:.1f} degC, {rate:.2f} degC/min)")
                if level >= p.cold_c:  # it started at skin level: the spell starts here
                    onset = c0
        if np.median(up[a + onset:b, 1]) < p.head_down_up_y:
            reasons.append("orientation no head holds (top of the head down)")
        if (b - a - onset) * epoch_s >= p.motionless_min_s:
            reasons.append(f"no micro-motion for {(b - a - onset) * epoch_s / 3600:.1f} h")
        a = a + onset
        if reasons:
            found.append((int(a), int(b), "; ".join(reasons)))
    return found, jumps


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


def wear_status(df: pd.DataFrame, surgery_end, *, removed=None, off_head=(), remounts=(),
                params: WearParams | None = None, epoch_s: float | None = None,
                clock: pd.Series | None = None) -> WearResult:
    """Status of every epoch and the off-head spells (rule: module docstring).

    Parameters
    ----------
    df : DataFrame
        Epoch table (:func:`epoch_table`): ``t_s``, ``up_x/y/z``, ``speed_dps``,
        ``valid`` and, if available, ``temp_c``.
    surgery_end : Timestamp
        End of surgery (local clock, the device's clock).
    removed : Timestamp, optional
        Removal of the sensor (registry ``sensor_removed``).
    off_head : sequence of (start, end)
        Registry windows when the sensor was known to be off the head; they win over
        detection (a detected spell that overlaps one is dropped).
    remounts : sequence of Timestamps
        Registry re-tapings: a mount change detected within ``remount_tolerance_s`` of one
        is expected (listed, ``registered`` True, no warning).
    params : WearParams
    epoch_s : float, optional
        Epoch length, s (default: the table's own, :func:`epoch_length`).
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
    found, jumps = _detect(df, ep_s, p)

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
        at = pd.Timestamp(clk_ns[b0])
        registered.append(any(abs((at - r).total_seconds()) <= p.remount_tolerance_s
                              for r in known))
        if registered[-1]:
            continue
        msgs.append(f"the mount changed at {pd.Timestamp(clk_ns[b0]):%Y-%m-%d %H:%M:%S}: the "
                    f"upward direction jumped {jump:.0f} deg with {turned:.0f} deg of rotation "
                    "in between; posture after it is relative to the new mount (add a remount "
                    "to the registry)")
    det_mask = np.zeros(n, dtype=bool)
    for a, b, reason in found:
        if reg_mask[a:b].any():
            continue  # the registry's times win
        det_mask[a:b] = True
        end = clk_ns[b] if b < n else clk_ns[-1] + np.timedelta64(int(ep_s * 1e9), "ns")
        spells.append({"start": pd.Timestamp(clk_ns[a]), "end": pd.Timestamp(end),
                       "source": "detected", "reason": reason})
    status[excl] = "excluded"
    status[det_mask] = "off head"
    status[reg_mask] = "off head"
    status[clk_ns < t0_ns] = "before surgery"
    status[clk_ns >= rem_ns] = "after removal"

    # spells: keep those overlapping the worn window; duration inside it
    rows = []
    for sp in spells:
        a, b = max(sp["start"], t0), min(sp["end"], removal)
        if b > a:
            rows.append({**sp, "duration_min": (b - a).total_seconds() / 60})
    table = pd.DataFrame(rows, columns=SPELL_COLUMNS)
    if len(table):
        table = table.sort_values("start", kind="stable").reset_index(drop=True)
    mounts = pd.DataFrame(
        [{"start": pd.Timestamp(clk_ns[b0]), "end": pd.Timestamp(clk_ns[min(a1, n - 1)]),
          "jump_deg": j, "rotation_deg": r, "registered": reg}
         for (b0, a1, j, r), reg in zip(jumps, registered, strict=True)],
        columns=["start", "end", "jump_deg", "rotation_deg", "registered"])
    for m in msgs:
        warnings.warn(m, WearWarning, stacklevel=2)
    return WearResult(status=status, spells=table, removal=removal, removal_source=source,
                      mount_changes=mounts, warnings=msgs)
