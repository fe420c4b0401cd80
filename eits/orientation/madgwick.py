"""Madgwick's IMU filter (2010 report), compiled with numba, with per-sample time steps.

Update from ``q_{k-1}`` to ``q_k`` with the gyroscope ``w_k`` (rad/s) and accelerometer
``a_k`` of sample k and ``dt_k = t_k - t_{k-1}`` (Madgwick 2010, eqs. 12, 25, 26, 33, 34):

    qdot = 0.5 q * (0, w)  -  beta * grad / |grad|,   grad = J(q)^T f(q, a/|a|)
    q_k  = (q_{k-1} + qdot dt_k) / |q_{k-1} + qdot dt_k|

with ``f`` the difference between the gravity direction the quaternion predicts in the
body frame and the measured one. This is the form of ``ahrs.filters.Madgwick`` (ahrs
0.4.0) with one normalisation per update instead of two (ahrs also normalises the prior);
the two agree to < 1e-12 per component (tested to 1e-9).

Defined behaviour on bad input (ahrs has none of these):

- a sample with a NaN in gyro or accelerometer, or whose time step is not positive
  (time not increasing), is skipped: the output repeats the previous quaternion;
- a zero accelerometer norm: gyroscope integration only for that sample;
- a gap (a segment boundary of the recording, see :func:`madgwick_recording`): the filter
  restarts from the accelerometer tilt, keeping the heading it had before the gap.

``ahrs_compat=True`` also reproduces ahrs's rule of skipping the whole update when the
gyroscope sample is exactly zero.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from eits.orientation.quaternion import qmul

DEG = np.pi / 180.0


@njit(cache=True, nogil=True, fastmath=False)
def _madgwick_kernel(acc, gyr, t, beta, q0, out, ahrs_compat):  # pragma: no cover - compiled
    qw, qx, qy, qz = q0[0], q0[1], q0[2], q0[3]
    out[0, 0], out[0, 1], out[0, 2], out[0, 3] = qw, qx, qy, qz
    d2r = np.pi / 180.0
    for k in range(1, t.shape[0]):
        dt = t[k] - t[k - 1]
        gx = gyr[k, 0] * d2r
        gy = gyr[k, 1] * d2r
        gz = gyr[k, 2] * d2r
        ax = np.float64(acc[k, 0])
        ay = np.float64(acc[k, 1])
        az = np.float64(acc[k, 2])
        bad = not (dt > 0.0) or np.isnan(gx + gy + gz + ax + ay + az)
        if bad or (ahrs_compat and gx == 0.0 and gy == 0.0 and gz == 0.0):
            out[k, 0], out[k, 1], out[k, 2], out[k, 3] = qw, qx, qy, qz
            continue
        # rate of change from the gyroscope (eq. 12)
        dw = 0.5 * (-qx * gx - qy * gy - qz * gz)
        dx = 0.5 * (qw * gx + qy * gz - qz * gy)
        dy = 0.5 * (qw * gy - qx * gz + qz * gx)
        dz = 0.5 * (qw * gz + qx * gy - qy * gx)
        an = np.sqrt(ax * ax + ay * ay + az * az)
        if an > 0.0:
            ax /= an
            ay /= an
            az /= an
            # objective function (eq. 25) and its gradient J^T f (eqs. 26, 34)
            f0 = 2.0 * (qx * qz - qw * qy) - ax
            f1 = 2.0 * (qw * qx + qy * qz) - ay
            f2 = 2.0 * (0.5 - qx * qx - qy * qy) - az
            sw = -2.0 * qy * f0 + 2.0 * qx * f1
            sx = 2.0 * qz * f0 + 2.0 * qw * f1 - 4.0 * qx * f2
            sy = -2.0 * qw * f0 + 2.0 * qz * f1 - 4.0 * qy * f2
            sz = 2.0 * qx * f0 + 2.0 * qy * f1
            sn = np.sqrt(sw * sw + sx * sx + sy * sy + sz * sz)
            if sn > 0.0:
                dw -= beta * (sw / sn)  # eq. 33, normalised gradient as ahrs
                dx -= beta * (sx / sn)
                dy -= beta * (sy / sn)
                dz -= beta * (sz / sn)
        qw += dw * dt  # eq. 13
        qx += dx * dt
        qy += dy * dt
        qz += dz * dt
        n = np.sqrt(qw * qw + qx * qx + qy * qy + qz * qz)
        qw /= n
        qx /= n
        qy /= n
        qz /= n
        out[k, 0], out[k, 1], out[k, 2], out[k, 3] = qw, qx, qy, qz


def acc_to_q(acc_g: np.ndarray) -> np.ndarray:
    """Orientation with zero heading whose predicted gravity direction is ``acc_g``.

    The same construction as ``ahrs.common.orientation.acc2q``: roll = atan2(ay, az),
    pitch = atan2(-ax, sqrt(ay^2 + az^2)), yaw = 0, then q = Rz(0) Ry(pitch) Rx(roll).
    """
    a = np.asarray(acc_g, dtype=np.float64)
    a = a / np.linalg.norm(a)
    roll = np.arctan2(a[1], a[2])
    pitch = np.arctan2(-a[0], np.hypot(a[1], a[2]))
    cr, sr = np.cos(roll / 2), np.sin(roll / 2)
    cp, sp = np.cos(pitch / 2), np.sin(pitch / 2)
    return np.array([cp * cr, cp * sr, sp * cr, -sp * sr])


def madgwick(
    acc_g: np.ndarray,
    gyr_dps: np.ndarray,
    t_s: np.ndarray,
    beta: float = 0.033,
    q0: np.ndarray | None = None,
    *,
    out_dtype=np.float64,
    ahrs_compat: bool = False,
    out: np.ndarray | None = None,
) -> np.ndarray:
    """Madgwick IMU filter over a whole stretch of samples.

    Parameters
    ----------
    acc_g : ndarray, shape (N, 3)
        Accelerometer, g (any unit: only its direction is used).
    gyr_dps : ndarray, shape (N, 3)
        Gyroscope, deg/s.
    t_s : ndarray, shape (N,)
        Sample times, s; each update uses its own ``dt_k = t_k - t_{k-1}``.
    beta : float, default 0.033
        Gradient-descent gain, rad/s (ahrs's default; beta = sqrt(3/4) * gyro error).
    q0 : ndarray (4,), optional
        Initial orientation; default :func:`acc_to_q` of the first sample (ahrs's choice).
    out_dtype : dtype
        float64, or float32 to halve the memory of a 24 h result.
    ahrs_compat : bool
        Skip samples whose gyroscope is exactly zero, as ahrs does.
    out : ndarray (N, 4), optional
        Write the result here (reused buffers avoid page faults on 24 h runs).

    Returns
    -------
    ndarray, shape (N, 4)
        Scalar-first quaternions, body to reference (reference z up).
    """
    acc = np.ascontiguousarray(acc_g)
    gyr = np.ascontiguousarray(gyr_dps)
    t = np.ascontiguousarray(t_s, dtype=np.float64)
    n = t.shape[0]
    if acc.shape != (n, 3) or gyr.shape != (n, 3):
        raise ValueError(f"acc {acc.shape}, gyr {gyr.shape} and t ({n},) do not match")
    if out is None:
        out = np.empty((n, 4), dtype=out_dtype)
    elif out.shape != (n, 4):
        raise ValueError(f"out has shape {out.shape}, expected {(n, 4)}")
    if n == 0:
        return out
    q = acc_to_q(acc[0]) if q0 is None else np.asarray(q0, np.float64) / np.linalg.norm(q0)
    _madgwick_kernel(acc, gyr, t, float(beta), q, out, bool(ahrs_compat))
    return out


def heading_of(q: np.ndarray) -> float:
    """Rotation about the reference z axis (rad) in the swing-twist decomposition of ``q``."""
    return float(2.0 * np.arctan2(q[3], q[0]))


def madgwick_recording(acc_g, gyr_dps, t_s, segments, beta: float = 0.033,
                       q0: np.ndarray | None = None, *, still_s: float = 0.5,
                       out_dtype=np.float32) -> np.ndarray:
    """Run :func:`madgwick` segment by segment, restarting after each gap.

    The first segment starts from ``q0`` (default: the tilt of the mean accelerometer
    over its first ``still_s``); later ones from the tilt of their first ``still_s`` of
    accelerometer and the heading the filter had at the end of the previous segment.
    """
    out = np.empty((len(t_s), 4), dtype=out_dtype)
    fs = 1.0 / np.median(np.diff(t_s[: min(len(t_s), 2000)])) if len(t_s) > 1 else 1.0
    m = max(1, int(round(still_s * fs)))
    prev = None
    for s0, s1 in zip(segments["start"], segments["stop"], strict=True):
        s0, s1 = int(s0), int(s1)
        a0 = np.nanmean(np.asarray(acc_g[s0 : min(s1, s0 + m)], np.float64), axis=0)
        tilt = acc_to_q(a0) if np.all(np.isfinite(a0)) and np.linalg.norm(a0) > 0 else \
            np.array([1.0, 0.0, 0.0, 0.0])
        if prev is None:
            start = tilt if q0 is None else np.asarray(q0, np.float64)
        else:
            yaw = heading_of(prev.astype(np.float64))
            start = qmul(np.array([np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2)]), tilt)
        madgwick(acc_g[s0:s1], gyr_dps[s0:s1], t_s[s0:s1], beta, start, out=out[s0:s1])
        prev = out[s1 - 1]
    return out
