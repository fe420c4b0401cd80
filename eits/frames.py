"""Sensor-to-head alignment from the bed calibration at the start of a recording.

The patient lies supine and still (>= 30 s), then nods slowly about the ears:

- head z (out of the forehead) is the upward direction during the still window, i.e.
  the mean accelerometer direction there (a still accelerometer reads +1 g up);
- head x (through the ears, towards the left ear) is the axis of the nod. During a
  rotation about a horizontal axis gravity sweeps the plane normal to it, so the axis
  is the normal of the accelerometer directions (smallest singular vector), made
  orthogonal to z; the gyroscope's dominant axis (principal eigenvector of sum(w w^T))
  finds the nod, gives the sign with the nominal mounting and is reported as a check.
  The accelerometer is used for the axis because it is calibrated to the mg level and
  does not drift, while the gyroscope's axes carry ~1 deg of misalignment;
- without a usable nod, head x is the nominal mounting's x axis (``axis_map``) made
  orthogonal to z; the rotation of the mount about z is then not observed.

Head y = z x x. The result ``q_mount`` rotates sensor coordinates into head
coordinates, ``v_head = q_mount * v_sensor * q_mount^-1``, as in :mod:`eits.simulate`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from eits.io import Recording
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
    """

    axis_map: tuple = ("x", "y", "z")
    search_s: float = 900.0
    min_still_s: float = 20.0
    nod_search_s: float = 120.0
    nod_min_deg: float = 5.0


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


def bed_alignment(recording: Recording, params: FrameParams | None = None, *,
                  still_s: tuple[float, float] | None = None,
                  nod_s: tuple[float, float] | None = None,
                  search_from_s: float = 0.0) -> tuple[np.ndarray, dict]:
    """Sensor-to-head rotation from the bed calibration.

    Parameters
    ----------
    recording : Recording
        Calibrated recording (sensor frame).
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
    p = params or FrameParams()
    t = recording.t_s - recording.t_s[0]
    src = recording.source or "recording"
    if still_s is None:
        k0 = int(np.searchsorted(t, max(0.0, search_from_s)))
        head = recording.select(k0, int(np.searchsorted(t, max(0.0, search_from_s) + p.search_s)))
        periods = detect(head, StationaryParams(min_duration_s=p.min_still_s))
        if not len(periods):
            raise AlignmentError(
                f"{src}: no still window of >= {p.min_still_s:g} s in the {p.search_s:g} s after "
                f"{search_from_s:.0f} s (the end of surgery) for the bed calibration; give "
                "bed_calibration_s in the patient registry")
        first = periods.iloc[0]
        i0, i1 = k0 + int(first.start), k0 + int(first.stop)
    else:
        i0, i1 = (int(x) for x in np.searchsorted(t, still_s))
        if i1 - i0 < 10:
            raise AlignmentError(f"{src}: bed calibration window {still_s} s holds no samples")
    acc = recording.acc_g[i0:i1].astype(np.float64)
    z = _unit(acc.mean(axis=0))
    dirs = acc / np.linalg.norm(acc, axis=1, keepdims=True)
    spread = float(np.degrees(np.sqrt(np.mean(np.arccos(np.clip(dirs @ z, -1, 1)) ** 2))))
    bias = recording.gyr_dps[i0:i1].astype(np.float64).mean(axis=0)
    nominal_x = _axis(p.axis_map[0])
    info = {"still_window_s": (float(t[i0]), float(t[i1 - 1])), "gravity_spread_deg": spread}

    # ----------------------------------------------------------------- the nod
    if nod_s is None:
        # the first motion after the still window, up to the next still pause (>= 2 s)
        j0 = i1
        j1 = int(np.searchsorted(t, t[i1 - 1] + p.nod_search_s))
        after = detect(recording.select(j0, j1), StationaryParams(min_duration_s=2.0))
        later = after[after.start > int(1.0 * recording.fs_hz)]
        if len(later):
            j1 = j0 + int(later.start.iloc[0])
    else:
        j0, j1 = (int(x) for x in np.searchsorted(t, nod_s))
    x = None
    if j1 - j0 > 10:
        w = recording.gyr_dps[j0:j1].astype(np.float64) - bias
        moving = np.linalg.norm(w, axis=1) > 2.0
        if moving.sum() > 10:
            wm = w[moving]
            evals, evecs = np.linalg.eigh(wm.T @ wm)
            gyr_axis = evecs[:, -1]
            dt = np.diff(t[j0:j1], append=t[j1 - 1])
            angle = np.cumsum((w @ gyr_axis) * dt)
            amp = float(angle.max() - angle.min())
            info.update(nod_window_s=(float(t[j0]), float(t[j1 - 1])), nod_amplitude_deg=amp,
                        nod_planarity=float(np.sqrt(max(evals[0] + evals[1], 0) / evals[2])))
            if amp >= p.nod_min_deg:
                # gravity sweeps the plane normal to the nod axis: its normal (smallest
                # singular vector) is the axis, free of gyroscope misalignment and drift
                a = recording.acc_g[j0:j1].astype(np.float64)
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


def to_head_frame(recording: Recording, q_mount: np.ndarray, *,
                  inplace: bool = False) -> Recording:
    """The recording with accelerometer and gyroscope expressed in head coordinates
    (``v_head = R(q_mount) v_sensor``); ``inplace`` overwrites the sample arrays."""
    r = Rotation.from_quat(q_mount, scalar_first=True).as_matrix().astype(np.float32)
    out = {}
    step = 1 << 20
    for name in ("acc_g", "gyr_dps"):
        x = getattr(recording, name)
        if x is None:
            out[name] = None
            continue
        y = x if inplace else np.empty_like(x)
        for c0 in range(0, x.shape[0], step):  # chunks: no full-size temporary
            y[c0 : c0 + step] = x[c0 : c0 + step] @ r.T
        out[name] = y
    return recording.replace(**out, history=recording.history + ("head frame",))
