"""Sensor-to-head alignment from the bed calibration at the start of a recording.

The patient lies supine and still (>= 30 s), then nods slowly about the ears:

- head z (out of the forehead) is the upward direction during the still window, i.e.
  the mean accelerometer direction there (a still accelerometer reads +1 g up);
- head x (through the ears, towards the left ear) is the axis of the nod. During a
  rotation about a horizontal axis gravity sweeps the plane normal to it, so the axis
  is the normal of the accelerometer directions (smallest singular vector), made
  orthogonal to z; the gyroscope's dominant axis (principal eigenvector of sum(w w^T))
  finds the nod, gives the sign with the nominal mounting and is reported as a check
  (without a gyroscope, an AX3: the nod is the motion gravity shows, its sign the nominal
  mounting's).
  The accelerometer is used for the axis because it is calibrated to the mg level and
  does not drift, while the gyroscope's axes carry ~1 deg of misalignment;
- without a usable nod, head x is the nominal mounting's x axis (``axis_map``) made
  orthogonal to z; the rotation of the mount about z is then not observed.

Head y = z x x. The result ``q_mount`` rotates sensor coordinates into head
coordinates, ``v_head = q_mount * v_sensor * q_mount^-1``, as in :mod:`eits.simulate`.

Re-taping: after an off-head spell the sensor is taped on again at another angle.
:func:`mount_stretches` gives one :class:`MountStretch` per taping (the first from the bed
calibration after the end of surgery, one per re-taping from the bed calibration after it,
or, without one, estimated from the stretch's dominant still posture and marked less
certain); :func:`to_head_frame_stretches` rotates each stretch with its own mount. Note that
a bed calibration defines supine: a head lying a few degrees off supine in it tilts every
posture of its stretch by that much (no calibration can see it).

A recording in chunks (:class:`eits.chunks.Chunks`, e.g. on disk) is read as the searches
need it: the times by binary search, each searched stretch (the ``search_s`` after the end
of surgery, a still window, a nod, a re-taping's search) by ``select``, a stretch whose
mount is estimated a chunk at a time; the head frame rotates each chunk's rows in place.
A :class:`~eits.io.Recording` is one chunk of its whole arrays: the same code, the same
values.

Size: the bed calibration and the per-taping mounts use the same still-window and nod
analysis; a re-taped mount is a bed calibration found later.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass, replace

import numpy as np
import pandas as pd

from eits._numeric import SinceStart, matmul3_inplace, segment_means
from eits.calibration.model import labelled, writable_chunks
from eits.chunks import Chunks, InMemory
from eits.io import Recording
from eits.io.recording import clip_tables
from eits.orientation.quaternion import from_scipy
from eits.stationary import StationaryParams, detect


class AlignmentError(ValueError):
    """No usable bed calibration: names what was missing and what to configure."""


@dataclass(frozen=True)
class FrameParams:
    """Parameters of :func:`bed_alignment`.

    Attributes
    ----------
    axis_map : tuple of str, default ("x", "y", "z")
        Nominal mounting: the sensor axis (optionally signed, e.g. "-y") along head x,
        y and z. Used for the sign of x and when there is no nod.
    search_s : float, default 900
        How long after the end of surgery to look for the calibration when no windows are
        configured, s.
    min_still_s : float, default 20
        Shortest supine still window accepted, s.
    nod_search_s : float, default 120
        How long after the still window a nod may start, s.
    nod_min_deg : float, default 5
        Smallest nod (peak to peak about its axis) that fixes head x, deg.
    clock_search_s : float, default 7200
        When no bed calibration passes the checks of a re-taping's
        (:class:`RemountParams`) in the ``search_s`` after the registered end of surgery,
        one is searched this long after it, then this long before it, s: a device clock or
        a surgery time that is off (a daylight-saving change) moves the calibration away
        from the registered time.
    late_s : float, default 600
        A bed calibration found this long or more after the registered end of surgery, or
        any time before it, gives a warning to check the clock and ``surgery_end``, s.
    """

    axis_map: tuple = ("x", "y", "z")
    search_s: float = 900.0
    min_still_s: float = 20.0
    nod_search_s: float = 120.0
    nod_min_deg: float = 5.0
    clock_search_s: float = 7200.0
    late_s: float = 600.0


def _axis(spec: str) -> np.ndarray:
    spec = spec.strip().lower()
    sign = -1.0 if spec.startswith("-") else 1.0
    name = spec.lstrip("+-")
    if name not in ("x", "y", "z"):
        raise ValueError(f"axis_map entry {spec!r}: expected x, y or z with an optional sign")
    v = np.zeros(3)
    v["xyz".index(name)] = sign
    return v


def _unit(v):
    return v / np.linalg.norm(v)


class _Span:
    """Samples ``0:stop`` of a recording, whole or in chunks, as the searches read them: the
    times ``t`` (s from the first sample; a search reads log N of them) and bounded
    stretches (:meth:`select`: views of a recording in memory, a copy of a recording on
    disk, freed after), never a whole array. ``stop`` keeps a re-taping's search out of
    the next stretch."""

    def __init__(self, src: Chunks, stop: int | None = None):
        n = src.n_samples
        self.src = src
        self.stop = n if stop is None else max(0, min(int(stop), n))
        self.meta = src.meta  # the whole recording: its t_s[0], source, qc
        self.t = SinceStart(src.meta.t_s[:self.stop])  # a view: nothing read
        self.fs_hz = self.range_fs_hz(0, self.stop)
        self.gyro = src.has_gyroscope

    def range_fs_hz(self, k0: int, k1: int) -> float:
        """The effective rate of samples ``k0:k1`` (:attr:`Recording.fs_hz` of their
        segments, as of ``select(k0, k1)``) without cutting the blocks table."""
        meta = self.meta
        _, seg = clip_tables(meta.blocks.iloc[:0], meta.segments, k0, k1)
        return replace(meta, segments=seg).fs_hz

    def limited(self, stop: int) -> _Span:
        return _Span(self.src, min(int(stop), self.stop))

    def select(self, k0: int, k1: int) -> Recording:
        """Samples ``k0:k1`` (within ``0:stop``), their gaps counted from ``k0`` (the
        whole recording's ``qc["gaps"]`` count from sample 0, and :func:`detect` reads
        them as the given recording's own)."""
        k0 = max(0, int(k0))
        r = self.src.select(k0, max(k0, min(int(k1), self.stop)))
        gaps = r.qc.get("gaps")
        if gaps is not None and len(gaps):
            at = gaps["after_sample"].to_numpy(np.int64)
            inside = gaps[(at >= k0) & (at <= k0 + r.n_samples)]
            r = r.replace(qc={**r.qc, "gaps": inside.assign(
                after_sample=inside["after_sample"] - k0)})
        return r


def _span(recording: Recording | Chunks | _Span) -> _Span:
    """The searches' view of a recording: a Recording is one chunk of its whole arrays."""
    if isinstance(recording, _Span):
        return recording
    if isinstance(recording, Chunks):
        return _Span(recording)
    return _Span(InMemory(recording, max(1, recording.n_samples)))


def bed_alignment(recording: Recording | Chunks, params: FrameParams | None = None, *,
                  still_s: tuple[float, float] | None = None,
                  nod_s: tuple[float, float] | None = None,
                  search_from_s: float = 0.0) -> tuple[np.ndarray, dict]:
    """Sensor-to-head rotation from the bed calibration.

    Parameters
    ----------
    recording : Recording or Chunks
        Calibrated recording (sensor frame). Only the searched stretches are read
        (:meth:`Chunks.select`: the ``search_s`` after ``search_from_s``, the still
        window, the ``nod_search_s`` after it).
    params : FrameParams
    still_s, nod_s : (start, end) in s from the start of the recording, optional
        The windows (from the patient configuration); found automatically if not given.
    search_from_s : float
        Where the automatic search starts, s from the start of the recording: the end of
        surgery (a recording that starts before surgery holds table time first; the bed
        calibration follows the surgery). The search covers ``params.search_s`` from there.

    Returns
    -------
    q_mount : ndarray (4,)
        Sensor-to-head quaternion.
    info : dict
        ``method``, the windows used, ``gravity_spread_deg`` (direction scatter in the
        still window), ``nod_amplitude_deg``, ``nod_planarity`` (off-axis rms rate over
        on-axis), ``nod_tilt_deg`` (angle between the nod axis and the horizontal plane,
        removed by the orthogonalisation), ``mount_angle_deg`` (total rotation from the
        nominal mounting).
    """
    from scipy.spatial.transform import Rotation  # here: a report page imports no scipy

    p = params or FrameParams()
    sp = _span(recording)
    t = sp.t
    src = sp.meta.source or "recording"
    if still_s is None:
        k0 = int(t.searchsorted(max(0.0, search_from_s)))
        head = sp.select(k0, int(t.searchsorted(max(0.0, search_from_s) + p.search_s)))
        periods = detect(head, StationaryParams(min_duration_s=p.min_still_s))
        if not len(periods):
            raise AlignmentError(
                f"{src}: no still window of >= {p.min_still_s:g} s in the {p.search_s:g} s after "
                f"{search_from_s:.0f} s (the end of surgery) for the bed calibration; give "
                "bed_calibration_s in the patient registry")
        first = periods.iloc[0]
        i0, i1 = k0 + int(first.start), k0 + int(first.stop)
    else:
        i0, i1 = (int(x) for x in t.searchsorted(still_s))
        if i1 - i0 < 10:
            raise AlignmentError(f"{src}: bed calibration window {still_s} s holds no samples")
    still = sp.select(i0, i1)
    acc = still.acc_g.astype(np.float64)
    z = _unit(acc.mean(axis=0))
    dirs = acc / np.linalg.norm(acc, axis=1, keepdims=True)
    spread = float(np.degrees(np.sqrt(np.mean(np.arccos(np.clip(dirs @ z, -1, 1)) ** 2))))
    gyro = sp.gyro
    bias = still.gyr_dps.astype(np.float64).mean(axis=0) if gyro else None
    del still, acc, dirs
    nominal_x = _axis(p.axis_map[0])
    info = {"still_window_s": (float(t[i0]), float(t[i1 - 1])), "gravity_spread_deg": spread}

    # ----------------------------------------------------------------- the nod
    if nod_s is None:
        # the first motion after the still window, up to the next still pause (>= 2 s)
        j0 = i1
        j1 = int(t.searchsorted(t[i1 - 1] + p.nod_search_s))
        after = detect(sp.select(j0, j1), StationaryParams(min_duration_s=2.0))
        later = after[after.start > int(1.0 * sp.fs_hz)]
        if len(later):
            j1 = j0 + int(later.start.iloc[0])
    else:
        j0, j1 = (int(x) for x in t.searchsorted(nod_s))
    x = None
    nod = sp.select(j0, j1)
    if j1 - j0 > 10 and not gyro:
        x = _nod_from_gravity(nod, z, nominal_x, t.t0_s, p, info)
    elif j1 - j0 > 10:
        w = nod.gyr_dps.astype(np.float64) - bias
        moving = np.linalg.norm(w, axis=1) > 2.0
        if moving.sum() > 10:
            wm = w[moving]
            evals, evecs = np.linalg.eigh(wm.T @ wm)
            gyr_axis = evecs[:, -1]
            tn = nod.t_s - t.t0_s  # t[j0:j1]
            dt = np.diff(tn, append=tn[-1])
            angle = np.cumsum((w @ gyr_axis) * dt)
            amp = float(angle.max() - angle.min())
            info.update(nod_window_s=(float(tn[0]), float(tn[-1])), nod_amplitude_deg=amp,
                        nod_planarity=float(np.sqrt(max(evals[0] + evals[1], 0) / evals[2])))
            if amp >= p.nod_min_deg:
                # gravity sweeps the plane normal to the nod axis: its normal (smallest
                # singular vector) is the axis, free of gyroscope misalignment and drift
                a = nod.acc_g.astype(np.float64)
                u = np.vstack([a / np.linalg.norm(a, axis=1, keepdims=True), z])
                axis = np.linalg.svd(u, full_matrices=False)[2][-1]
                if axis @ gyr_axis < 0:
                    axis = -axis
                info["nod_gyro_vs_gravity_axis_deg"] = float(np.degrees(np.arccos(
                    np.clip(abs(axis @ gyr_axis), -1, 1))))
                tilt = float(np.degrees(np.arcsin(min(1.0, abs(axis @ z)))))
                x = _unit(axis - (axis @ z) * z)
                if x @ nominal_x < 0:
                    x = -x
                info.update(method="gravity + nod", nod_tilt_deg=tilt)
    if x is None:
        xn = nominal_x - (nominal_x @ z) * z
        if np.linalg.norm(xn) < 0.3:
            raise AlignmentError(f"{src}: the nominal head x axis {p.axis_map[0]} is nearly "
                                 "vertical during the still window: check axis_map")
        x = _unit(xn)
        info["method"] = "gravity + nominal axis map (no usable nod)"
    y = np.cross(z, x)
    r_hs = np.vstack([x, y, z])  # rows: head axes in sensor coordinates
    q_mount = from_scipy(Rotation.from_matrix(r_hs))
    nominal = np.vstack([_axis(a) for a in p.axis_map])
    info["mount_angle_deg"] = float(np.degrees(
        Rotation.from_matrix(r_hs @ nominal.T).magnitude()))
    return q_mount, info


def _nod_from_gravity(nod: Recording, z: np.ndarray, nominal_x: np.ndarray, t0_s: float,
                      p: FrameParams, info: dict):
    """Head x from the nod (the samples ``nod``; ``t0_s`` the recording's first time)
    without a gyroscope: the normal of the plane gravity sweeps (smallest singular vector
    of the directions, as with a gyroscope), its sign from the nominal mounting; the
    amplitude is the span of gravity's angle about that axis. Fills ``info`` as the
    gyroscope's nod does (``nod_gyro_vs_gravity_axis_deg`` NaN: not measured) and returns
    x, or None without a nod of ``nod_min_deg``."""
    a = nod.acc_g.astype(np.float64)
    d = a / np.maximum(np.linalg.norm(a, axis=1, keepdims=True), 1e-12)
    if (np.degrees(np.arccos(np.clip(d @ z, -1, 1))) > 2.0).sum() <= 10:
        return None
    u = np.vstack([d, z])
    sv, vt = np.linalg.svd(u, full_matrices=False)[1:]
    axis = vt[-1]
    if axis @ nominal_x < 0:
        axis = -axis
    ref = _unit(z - (z @ axis) * axis)
    angle = np.degrees(np.arctan2(np.cross(ref, d) @ axis, d @ ref))
    amp = float(angle.max() - angle.min())
    info.update(nod_window_s=(float(nod.t_s[0] - t0_s), float(nod.t_s[-1] - t0_s)),
                nod_amplitude_deg=amp, nod_planarity=float(sv[-1] / max(sv[-2], 1e-12)),
                nod_gyro_vs_gravity_axis_deg=float("nan"))
    if amp < p.nod_min_deg:
        return None
    tilt = float(np.degrees(np.arcsin(min(1.0, abs(axis @ z)))))
    info.update(method="gravity + nod", nod_tilt_deg=tilt)
    return _unit(axis - (axis @ z) * z)


def to_head_frame(recording: Recording | Chunks, q_mount: np.ndarray, *,
                  inplace: bool = False) -> Recording | Chunks:
    """The recording with accelerometer and gyroscope expressed in head coordinates
    (``v_head = R(q_mount) v_sensor``); ``inplace`` overwrites the sample arrays (a Chunks:
    always, :func:`to_head_frame_stretches` with one stretch)."""
    one = MountStretch(0.0, float("inf"), np.asarray(q_mount, np.float64), {}, "given")
    return to_head_frame_stretches(recording, [one], inplace=inplace)


# =========================================================================== re-taped mounts
@dataclass
class MountStretch:
    """One taping of the sensor: the samples it covers and its sensor-to-head rotation.

    Attributes
    ----------
    start_s, stop_s : float
        The stretch, s from the start of the recording: from the end of surgery (the first
        stretch) or the re-taping, to the next re-taping or the end of the recording.
    q_mount : ndarray (4,)
        Sensor-to-head quaternion of this taping.
    info : dict
        What :func:`bed_alignment` reports (windows, ``gravity_spread_deg``, nod residuals),
        or for an estimated mount the ``supine_*`` residuals (see :func:`mount_stretches`);
        plus ``angle_to_previous_deg`` (rotation from the previous stretch's mount).
    method : str
        ``"bed calibration"`` (still + nod after the re-taping, or the first one), or
        ``"estimated from the stretch"``.
    certain : bool
        False for an estimated mount: the stretch's direction figures (which way the
        head turned) are less certain; tilt from supine rests on the assumption that the
        dominant still posture is supine.
    """

    start_s: float
    stop_s: float
    q_mount: np.ndarray
    info: dict
    method: str
    certain: bool = True

    def as_dict(self) -> dict:
        """Plain values for the cached alignment (JSON)."""
        return {"start_s": float(self.start_s), "stop_s": float(self.stop_s),
                "q_mount": [float(v) for v in self.q_mount], "method": self.method,
                "certain": bool(self.certain), "info": self.info}


@dataclass(frozen=True)
class RemountParams:
    """Parameters of :func:`mount_stretches` beyond :class:`FrameParams`.

    Attributes
    ----------
    min_nod_deg : float, default 10
        A re-taping's bed calibration counts only with a nod at least this large (peak to
        peak), deg: a still window without a nod may be any posture, not the supine
        calibration.
    max_gravity_spread_deg : float, default 2
        ... and a still window whose gravity direction scatters less than this, deg.
    max_mount_deg : float, default 45
        ... and a mount within this of the nominal mounting (``axis_map``), deg: the sensor
        is re-taped the way round it is designed for (mounts of up to ~25 deg); a turn to
        the side after a still window would otherwise pass for the nod and take head y for
        head x.
    nod_return_deg : float, default 10
        ... and a nod that ends where it started: gravity in the last second of the nod
        window within this of the still window's, deg (a turn to a side does not return).
    max_nod_axis_deg : float, default 15
        ... and a nod whose gyroscope axis is within this of the axis gravity turned about,
        deg (a turn about the vertical, as when the sensor is picked up from a pillow and
        taped on, barely moves gravity: the two axes then disagree).
    before_s : float, default 120
        The bed calibration of a re-taping is searched from this long before the noted time
        (a time noted a little late), s; the stretch then starts at its still window.
    max_candidates : int, default 10
        Still windows tried, in time order, as the bed calibration of a re-taping.
    supine_cluster_deg : float, default 15
        Still directions within this of the densest direction form the dominant posture of
        an estimated mount, deg.
    min_supine_share : float, default 0.3
        The dominant posture must hold at least this share of the stretch's still time;
        else the new mount is not estimated and the previous one is kept (a warning says
        so; ``method`` "previous mount kept").
    """

    min_nod_deg: float = 10.0
    max_gravity_spread_deg: float = 2.0
    max_mount_deg: float = 45.0
    nod_return_deg: float = 10.0
    max_nod_axis_deg: float = 15.0
    before_s: float = 120.0
    max_candidates: int = 10
    supine_cluster_deg: float = 15.0
    min_supine_share: float = 0.3


def _angle_deg(q1: np.ndarray, q2: np.ndarray) -> float:
    from scipy.spatial.transform import Rotation  # here: a report page imports no scipy

    r = Rotation.from_quat(q1, scalar_first=True) * Rotation.from_quat(
        q2, scalar_first=True).inv()
    return float(np.degrees(r.magnitude()))


def _still_periods(sp: _Span, i0: int, i1: int, min_duration_s: float) -> pd.DataFrame:
    """:func:`detect` over samples ``i0:i1`` (a stretch may be days long) in pieces of at
    most a chunk (``sp.src.chunk_samples``, whole windows from ``i0``): each piece's runs
    of still windows (any length), runs that meet at a piece's edge joined, then those of
    ``min_duration_s`` kept. Columns ``start``, ``stop`` (from ``i0``), ``duration_s``,
    ``grav_x/y/z``. In one piece (a recording in memory) this is ``detect`` itself. With a
    gyroscope every window's decision is its own, so the pieces give the same periods; the
    direction of a joined period is the mean of its pieces' sums (float64: within 1e-12 of
    the one-pass mean). Without one ``detect``'s noise floor (a percentile of the
    range's windows) and gravity's turn at a piece's edge are the piece's own: periods may
    then differ a little from the whole range's."""
    p = StationaryParams(min_duration_s=min_duration_s)
    fs = sp.range_fs_hz(i0, i1)  # the range's rate, as detect's
    w = max(2, int(round(p.window_s * fs)))
    size = max(w, (sp.src.chunk_samples // w) * w)
    if i1 - i0 <= size:
        return detect(sp.select(i0, i1), p)
    every = StationaryParams(min_duration_s=0.0)
    rows: list[list] = []  # start, stop, t_start_s, t_end_s, direction (or summed acc)
    for a in range(i0, i1, size):
        piece = sp.select(a, min(a + size, i1))
        per = detect(piece, every)
        for r in per.itertuples():
            edge = r.start == 0 or r.stop == piece.n_samples
            total = (segment_means(piece.acc_g, np.array([r.start]), np.array([r.stop]))[0]
                     * (r.stop - r.start)) if edge else None
            start, stop = a - i0 + int(r.start), a - i0 + int(r.stop)
            if rows and rows[-1][1] == start and total is not None:  # one run: joined
                rows[-1][1], rows[-1][3] = stop, float(piece.t_s[r.stop - 1])
                rows[-1][5] = (rows[-1][5] if rows[-1][5] is not None else 0.0) + total
                rows[-1][4] = None
                continue
            rows.append([start, stop, float(piece.t_s[r.start]), float(piece.t_s[r.stop - 1]),
                         np.array([r.grav_x, r.grav_y, r.grav_z]), total])
    keep = [r for r in rows if (r[1] - r[0]) / fs >= p.min_duration_s]
    g = np.array([r[4] if r[4] is not None else r[5] / np.maximum(np.linalg.norm(r[5]), 1e-12)
                  for r in keep]).reshape(-1, 3)
    return pd.DataFrame({"start": [r[0] for r in keep], "stop": [r[1] for r in keep],
                         "duration_s": [r[3] - r[2] for r in keep], "grav_x": g[:, 0],
                         "grav_y": g[:, 1], "grav_z": g[:, 2]})


def _estimate_mount(sp: _Span, i0: int, i1: int, q_prev: np.ndarray,
                    rp: RemountParams) -> tuple[np.ndarray | None, dict]:
    """Mount of a stretch without a bed calibration: z from the dominant still posture
    (assumed supine), x from the previous mount's head x projected onto the plane normal
    to z. Returns (None, info) when there is no dominant posture."""
    from scipy.spatial.transform import Rotation  # here: a report page imports no scipy

    periods = _still_periods(sp, i0, i1, 5.0)
    info: dict = {"still_periods": int(len(periods))}
    if not len(periods):
        return None, {**info, "reason": "no still period in the stretch"}
    g = periods[["grav_x", "grav_y", "grav_z"]].to_numpy(np.float64, copy=True)
    g = g / np.linalg.norm(g, axis=1, keepdims=True)
    w = periods["duration_s"].to_numpy(np.float64)
    cos = np.cos(np.radians(rp.supine_cluster_deg))
    close = (g @ g.T) > cos
    density = close.astype(float) @ w
    r_prev = Rotation.from_quat(q_prev, scalar_first=True).as_matrix()  # rows: head axes
    # a re-taping turns the mount by less than max_mount_deg: supine is near the previous
    # mount's head z (a patient who lay mostly on a side would otherwise give that side)
    near = (g @ r_prev[2]) > np.cos(np.radians(rp.max_mount_deg))
    k = int(np.argmax(np.where(near, density, -1.0))) if near.any() else int(np.argmax(density))
    member = close[k]
    z = _unit((g[member] * w[member, None]).sum(axis=0))
    member = (g @ z) > cos  # re-centred cluster
    z = _unit((g[member] * w[member, None]).sum(axis=0))
    share = float(w[member].sum() / w.sum())
    spread = float(np.degrees(np.sqrt(np.average(
        np.arccos(np.clip(g[member] @ z, -1, 1)) ** 2, weights=w[member]))))
    info.update(supine_share=share, supine_still_s=float(w[member].sum()),
                supine_spread_deg=spread)
    if share < rp.min_supine_share:
        return None, {**info, "reason": f"the densest still posture holds {100 * share:.0f} % "
                                        f"of the still time (< {100 * rp.min_supine_share:.0f} %)"}
    x = r_prev[0] - (r_prev[0] @ z) * z
    if np.linalg.norm(x) < 0.3:
        x = r_prev[1] - (r_prev[1] @ z) * z
        x = _unit(np.cross(x / np.linalg.norm(x), z))
    x = _unit(x)
    q = from_scipy(Rotation.from_matrix(np.vstack([x, np.cross(z, x), z])))
    return q, info


def _not_a_bed_calibration(sp: _Span, q: np.ndarray, info: dict,
                           rp: RemountParams) -> str:
    """Why a still window and the motion after it are no bed calibration ('' if they are)."""
    if info.get("method") != "gravity + nod":
        return "has no nod after it"
    if info["nod_amplitude_deg"] < rp.min_nod_deg:
        return f"is followed by a nod of {info['nod_amplitude_deg']:.0f} deg only"
    if info["gravity_spread_deg"] >= rp.max_gravity_spread_deg:
        return f"scatters {info['gravity_spread_deg']:.1f} deg"
    if info["nod_gyro_vs_gravity_axis_deg"] > rp.max_nod_axis_deg:
        return (f"is followed by a motion whose gyroscope axis is "
                f"{info['nod_gyro_vs_gravity_axis_deg']:.0f} deg from the axis gravity turned "
                "about (not a nod about a horizontal axis)")
    if info["mount_angle_deg"] > rp.max_mount_deg:
        return (f"and its motion give a mount {info['mount_angle_deg']:.0f} deg from the "
                "nominal one (a turn, not a nod)")
    s0, s1 = (int(x) for x in sp.t.searchsorted(info["still_window_s"]))
    n0, n1 = (int(x) for x in sp.t.searchsorted(info["nod_window_s"]))
    k = max(1, int(sp.fs_hz))
    g0 = _unit(sp.select(s0, s1).acc_g.astype(np.float64).mean(axis=0))
    g1 = _unit(sp.select(max(n0, n1 - k), n1).acc_g.astype(np.float64).mean(axis=0))
    back = float(np.degrees(np.arccos(np.clip(g0 @ g1, -1, 1))))
    info["nod_return_deg"] = back
    if back > rp.nod_return_deg:
        return f"is followed by a motion that ends {back:.0f} deg away (a turn, not a nod)"
    return ""


def _agrees_with_stretch(sp: _Span, found, i0: int, i1: int, worn_end_s, t,
                         prev: np.ndarray, rp: RemountParams):
    """Without a gyroscope a re-taping's bed calibration cannot be told from a still window
    followed by a turn to a side and back (the nod's axis is not checked against the
    gyroscope's): it counts only when its supine agrees with the stretch's dominant still
    posture (within ``supine_cluster_deg``); else why not, as a string."""
    q, info = found
    i_end = i1 if worn_end_s is None else max(i0 + 1, min(i1, int(t.searchsorted(worn_end_s))))
    q_est, _ = _estimate_mount(sp, i0, i_end, prev, rp)
    if q_est is None:
        return found
    from scipy.spatial.transform import Rotation  # here: a report page imports no scipy

    z_cal, z_est = (Rotation.from_quat(x, scalar_first=True).inv().apply([0.0, 0.0, 1.0])
                    for x in (q, q_est))
    off = float(np.degrees(np.arccos(np.clip(z_cal @ z_est, -1.0, 1.0))))
    if off > rp.supine_cluster_deg:
        return (f"the still window at {info['still_window_s'][0]:.0f} s and the motion after "
                f"it give a supine {off:.0f} deg from the stretch's dominant posture, and "
                "without a gyroscope its nod cannot be checked")
    return found


def _find_bed_calibration(sp: _Span, p: FrameParams, rp: RemountParams, at_s: float,
                          from_s: float):
    """The first still window from ``from_s`` to ``at_s + p.search_s`` that, with the motion
    after it, is a bed calibration (:func:`_not_a_bed_calibration`): ``(q, info)``, or a
    string saying what was found instead. Reads that stretch only."""
    t = sp.t
    k0, k1 = (int(x) for x in t.searchsorted([from_s, at_s + p.search_s]))
    periods = detect(sp.select(k0, k1), StationaryParams(min_duration_s=p.min_still_s))
    if not len(periods):
        return (f"no still window of >= {p.min_still_s:g} s from {from_s:.0f} s to "
                f"{at_s + p.search_s:.0f} s")
    seen = []
    for r in periods.head(rp.max_candidates).itertuples():
        w = (float(t[k0 + r.start]), float(t[k0 + r.stop - 1]))
        try:
            q, info = bed_alignment(sp, p, still_s=w)
        except AlignmentError as exc:
            seen.append(f"the still window at {w[0]:.0f} s: {exc}")
            continue
        why = _not_a_bed_calibration(sp, q, info, rp)
        if not why:
            return q, info
        seen.append(f"the still window at {w[0]:.0f} s {why}")
    return "; ".join(seen)


def first_bed_calibration(recording: Recording | Chunks, p: FrameParams, rp: RemountParams,
                          surgery_s: float) -> tuple[np.ndarray, dict]:
    """The bed calibration after the end of surgery, checked as a re-taping's is
    (:func:`_not_a_bed_calibration`: a nod that returns, about a horizontal axis, a
    plausible mount): searched from ``surgery_s`` for ``p.search_s``, else in the
    ``p.clock_search_s`` before it (a clock that is off); one found before the registered
    end of surgery or ``p.late_s`` after it gives a warning naming both times. Without any
    the first still window after surgery is used as :func:`bed_alignment` does, with a
    warning. Reads the searched stretches only (:func:`bed_alignment`)."""
    sp = _span(recording)
    src = sp.meta.source or "recording"
    t0 = float(sp.meta.t_s[0])

    def clock(x):
        import pandas as pd

        return f"{pd.Timestamp(t0 + x, unit='s'):%Y-%m-%d %H:%M:%S}"

    s0 = max(0.0, float(surgery_s))
    found = _find_bed_calibration(sp, p, rp, s0, s0)
    if isinstance(found, str) and p.clock_search_s > p.search_s:  # a clock behind the ward's
        later = _find_bed_calibration(sp, p, replace(rp, max_candidates=100),
                                      s0 + p.clock_search_s - p.search_s, s0 + p.search_s)
        if not isinstance(later, str):
            found = later
    if isinstance(found, str) and p.clock_search_s > 0 and s0 > 0:
        early = max(0.0, s0 - p.clock_search_s)
        sub = sp.limited(int(sp.t.searchsorted(s0)))
        found_early = _find_bed_calibration(sub, p, replace(rp, max_candidates=100),
                                            s0 - p.search_s, early)
        if not isinstance(found_early, str):
            found = found_early
    if isinstance(found, str):
        q, info = bed_alignment(sp, p, search_from_s=s0)
        info["checks"] = f"no bed calibration passed the checks: {found}"
        warnings.warn(f"{src}: no bed calibration (still, then a nod that returns) after the "
                      f"end of surgery at {clock(s0)} passed the checks; the first still "
                      f"window at {clock(info['still_window_s'][0])} is taken for supine "
                      f"({info['method']}); check surgery_end and the device clock, or give "
                      "bed_calibration_s", stacklevel=3)
        return q, info
    q, info = found
    _check_clock(sp.meta, p, s0, info)
    return q, info


def _check_clock(recording: Recording, p: FrameParams, surgery_s: float, info: dict,
                 source: str = "the bed calibration") -> None:
    """Warn, and note in ``info``, when the bed calibration (found or registered) starts
    before the registered end of surgery or ``p.late_s`` or more after it: the device clock
    or ``surgery_end`` is off (a daylight-saving change, a clock set wrong), and every time
    measured from the end of surgery with it."""
    import pandas as pd

    at, s0 = float(info["still_window_s"][0]), max(0.0, float(surgery_s))
    if s0 <= at < s0 + p.late_s:
        return
    t0 = float(recording.t_s[0])

    def clock(x):
        return f"{pd.Timestamp(t0 + x, unit='s'):%Y-%m-%d %H:%M:%S}"

    when = (f"{(s0 - at) / 60:.0f} min before" if at < s0 else
            f"{(at - s0) / 60:.0f} min after")
    warnings.warn(f"{recording.source or 'recording'}: {source} is at {clock(at)}, {when} the "
                  f"registered end of surgery ({clock(s0)}): check surgery_end and the device "
                  "clock (a daylight-saving change or a clock set wrong moves every registry "
                  "time)", stacklevel=4)
    info["clock_check"] = f"{(at - s0) / 60:+.0f} min from surgery_end"


def mount_stretches(recording: Recording | Chunks, starts_s, params: FrameParams | None = None,
                    surgery_s: float = 0.0, *, bed_calibration_s: tuple | None = None,
                    remount_params: RemountParams | None = None,
                    worn_end_s: float | None = None) -> list[MountStretch]:
    """One mount per taping: the first from the bed calibration after the end of surgery,
    one more per re-taping.

    Parameters
    ----------
    recording : Recording or Chunks
        Calibrated recording (sensor frame). The searches read bounded stretches
        (:meth:`Chunks.select`); a mount estimated from its stretch reads it a chunk at a
        time (:func:`_still_periods`).
    starts_s : sequence of float
        Re-tapings, s from the start of the recording (the registry's ``remounts``, or the
        detected mount changes, :func:`stretch_starts`). Those before ``surgery_s`` or
        after the end are ignored.
    params : FrameParams
    surgery_s : float
        End of surgery, s from the start of the recording (the first bed calibration is
        searched from there, as by :func:`bed_alignment`).
    bed_calibration_s : (start, end), optional
        The first bed calibration's still window (registry ``bed_calibration_s``).
    remount_params : RemountParams
    worn_end_s : float, optional
        The removal, s from the start of the recording: a mount estimated from its stretch
        uses only the stretch's time before it (not the table after the check-up).

    Returns
    -------
    list of MountStretch
        In time order, contiguous: stretch ``i`` runs from its start to the next one's.

    Notes
    -----
    After each re-taping the bed calibration (supine still, then the nod) is searched
    from ``before_s`` before the re-taping to ``params.search_s`` after it: the first still
    window (:func:`bed_alignment` with that window) that counts is taken; it counts when the
    nod is at least ``min_nod_deg``, returns to within ``nod_return_deg``, the still
    window's gravity scatters less than ``max_gravity_spread_deg`` and the mount is within
    ``max_mount_deg`` of the nominal one (a still window followed by a turn to the side is
    no calibration). Without one the mount is estimated from the stretch itself
    (:class:`RemountParams`):

    - head z: the dominant still posture's gravity direction, assumed supine (the patient
      is told to lie face up): the duration-weighted mean direction of the still periods
      within ``supine_cluster_deg`` of the densest direction among those within
      ``max_mount_deg`` of the previous mount's head z (a re-taping turns the mount by
      less than that);
    - head x: the previous mount's head x (in sensor coordinates) made orthogonal to the
      new z (the sensor is re-taped the same way round; the rotation about z is not
      observed);

    ``certain`` is then False and the info lists ``supine_share`` (share of the still
    time in that posture), ``supine_spread_deg`` and ``angle_to_previous_deg``. Without a
    dominant posture the previous mount is kept (``method`` "previous mount kept").
    """
    p = params or FrameParams()
    rp = remount_params or RemountParams()
    sp = _span(recording)
    t = sp.t
    end_s = float(t[-1])
    if bed_calibration_s is not None:  # the registry's window: taken as given
        q0, info0 = bed_alignment(sp, p, still_s=bed_calibration_s)
        w = list(bed_calibration_s)
        _check_clock(sp.meta, p, surgery_s, info0,
                     f"the registered bed calibration (bed_calibration_s {w})")
    else:
        q0, info0 = first_bed_calibration(sp, p, rp, surgery_s)
    starts = sorted(float(s) for s in starts_s if surgery_s < float(s) < end_s)
    bounds = [max(0.0, float(surgery_s)), *starts, end_s]
    out = [MountStretch(bounds[0], bounds[1], q0, {**info0, "angle_to_previous_deg": None},
                        "bed calibration", True)]
    for a_s, b_s in zip(bounds[1:-1], bounds[2:], strict=True):
        prev = out[-1].q_mount
        i0, i1 = (int(x) for x in t.searchsorted([a_s, b_s]))
        sub = sp.limited(i1)  # the search must not run into the next stretch
        q, info, method, certain = None, {}, "", True
        found = _find_bed_calibration(sub, p, rp, a_s,
                                      max(0.0, a_s - rp.before_s, out[-1].start_s))
        if not isinstance(found, str) and not sp.gyro:
            found = _agrees_with_stretch(sp, found, i0, i1, worn_end_s, t, prev, rp)
        if isinstance(found, str):
            info = {"bed_calibration": f"not found after the re-taping: {found}"}
        else:
            q, info = found
            method = "bed calibration"
            if info["still_window_s"][0] < a_s:  # the re-taping was noted a little late
                a_s = float(info["still_window_s"][0])
                out[-1].stop_s = a_s
                i0 = int(t.searchsorted(a_s))
        if q is None:
            i_end = i1 if worn_end_s is None else max(i0 + 1, min(i1, int(t.searchsorted(
                worn_end_s))))
            q, est = _estimate_mount(sp, i0, i_end, prev, rp)
            info.update(est)
            certain = False
            if q is None:
                q, method = prev.copy(), "previous mount kept"
            else:
                method = "estimated from the stretch"
        info["angle_to_previous_deg"] = _angle_deg(q, prev)
        out.append(MountStretch(a_s, b_s, q, info, method, certain))
    return out


def to_head_frame_stretches(recording: Recording | Chunks, stretches: list[MountStretch], *,
                            inplace: bool = True) -> Recording | Chunks:
    """The recording in head coordinates, each stretch with its own mount
    (``v_head = R(q_mount_i) v_sensor``); the samples before the first stretch (before
    the end of surgery) take the first mount, as :func:`to_head_frame` does.

    A :class:`~eits.chunks.Chunks` is rotated in place chunk by chunk (writable chunks;
    ``inplace`` must hold) and returned: the stretches' edges are sample indices of the
    whole recording, so the rows of a stretch that spans chunks all get its mount, and
    each row the values the whole array's rotation gives (the same kernel, row by row).
    """
    from scipy.spatial.transform import Rotation  # here: a report page imports no scipy

    if not stretches:
        raise ValueError("to_head_frame_stretches: no mount stretches (mount_stretches gives "
                         "at least the first)")
    src = writable_chunks(recording, inplace, "rotated")
    t = SinceStart(src.meta.t_s)
    cuts = [0] + [int(t.searchsorted(s.start_s)) for s in stretches[1:]] + [src.n_samples]
    mats = [Rotation.from_quat(s.q_mount, scalar_first=True).as_matrix().astype(np.float32)
            for s in stretches]
    for k0, chunk in src.chunks(writable=True):
        k1 = k0 + chunk.n_samples
        for r, a, b in zip(mats, cuts[:-1], cuts[1:], strict=True):
            lo, hi = max(a, k0) - k0, min(b, k1) - k0
            for x in (chunk.acc_g, chunk.gyr_dps):
                if x is not None and lo < hi:
                    _rotate_rows(x[lo:hi], r)
    return labelled(recording, src, "head frame" if len(stretches) == 1
                    else f"head frame ({len(stretches)} mounts)")


def _rotate_rows(x: np.ndarray, r: np.ndarray) -> None:
    """``x[i] = r x[i]`` in place (float32 rows: one compiled pass, the values of numpy's
    ``x @ r.T``; other arrays: numpy, in chunks without a full-size temporary)."""
    m = np.ascontiguousarray(r.T, dtype=np.float32)
    if x.dtype == np.float32 and x.flags.c_contiguous:
        matmul3_inplace(x, m)
        return
    for c0 in range(0, len(x), 1 << 20):
        x[c0:c0 + (1 << 20)] = x[c0:c0 + (1 << 20)] @ m


def stretch_starts(recording: Recording | Chunks, times) -> list[float]:
    """Clock times (registry ``remounts``, or the ``end`` column of
    :attr:`eits.epochs.WearResult.mount_changes`: where the still stretch with the new
    mount starts) as s from the start of the recording (device clock)."""
    import pandas as pd

    t0 = float(_span(recording).meta.t_s[0])
    return [(pd.Timestamp(x) - pd.Timestamp(0)).total_seconds() - t0 for x in times]
