"""Compiled per-sample kernels of the renderer (the moving samples of a scene).

The same formulas as :mod:`eits.orientation.quaternion` (scalar-first, Hamilton product,
``q`` rotates body coordinates into the reference frame), fused so that each sample is
touched once instead of once per numpy operation.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit


@njit(cache=True, inline="always")
def _exp(rx, ry, rz):
    angle = math.sqrt(rx * rx + ry * ry + rz * rz)
    half = 0.5 * angle
    k = math.sin(half) / angle if angle > 1e-8 else 0.5 - angle * angle / 48.0
    return math.cos(half), rx * k, ry * k, rz * k


@njit(cache=True, inline="always")
def _mul(pw, px, py, pz, qw, qx, qy, qz):
    return (pw * qw - px * qx - py * qy - pz * qz,
            pw * qx + px * qw + py * qz - pz * qy,
            pw * qy - px * qz + py * qw + pz * qx,
            pw * qz + px * qy - py * qx + pz * qw)


@njit(cache=True)
def expmap_mul(q0: np.ndarray, r: np.ndarray) -> np.ndarray:
    """``q0[i] * exp(r[i])`` for rotation vectors ``r`` (rad): (n, 4), (n, 3) -> (n, 4)."""
    n = q0.shape[0]
    out = np.empty((n, 4))
    for i in range(n):
        ew, ex, ey, ez = _exp(r[i, 0], r[i, 1], r[i, 2])
        out[i, 0], out[i, 1], out[i, 2], out[i, 3] = _mul(q0[i, 0], q0[i, 1], q0[i, 2], q0[i, 3],
                                                          ew, ex, ey, ez)
    return out


@njit(cache=True)
def mul_rows(p: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Row-wise Hamilton product ``p[i] * q[i]``, (n, 4) x (n, 4) -> (n, 4)."""
    n = p.shape[0]
    out = np.empty((n, 4))
    for i in range(n):
        out[i, 0], out[i, 1], out[i, 2], out[i, 3] = _mul(p[i, 0], p[i, 1], p[i, 2], p[i, 3],
                                                          q[i, 0], q[i, 1], q[i, 2], q[i, 3])
    return out


@njit(cache=True)
def mul_right(p: np.ndarray, q: np.ndarray) -> np.ndarray:
    """``p[i] * q`` for one quaternion ``q``, (n, 4) x (4,) -> (n, 4)."""
    n = p.shape[0]
    out = np.empty((n, 4))
    for i in range(n):
        out[i, 0], out[i, 1], out[i, 2], out[i, 3] = _mul(p[i, 0], p[i, 1], p[i, 2], p[i, 3],
                                                          q[0], q[1], q[2], q[3])
    return out


@njit(cache=True)
def body_rate(q: np.ndarray, t: np.ndarray, idx: np.ndarray) -> np.ndarray:
    """Body-frame angular rate (rad/s) over each step ``idx -> idx + 1``:
    ``rotvec(conj(q[i]) * q[i+1]) / (t[i+1] - t[i])``, (len(idx), 3)."""
    out = np.empty((idx.size, 3))
    for j in range(idx.size):
        i = idx[j]
        w, x, y, z = _mul(q[i, 0], -q[i, 1], -q[i, 2], -q[i, 3],
                          q[i + 1, 0], q[i + 1, 1], q[i + 1, 2], q[i + 1, 3])
        if w < 0:
            w, x, y, z = -w, -x, -y, -z
        s = math.sqrt(x * x + y * y + z * z)
        angle = 2.0 * math.atan2(s, w)
        k = angle / s if s > 1e-12 else 2.0
        dt = t[i + 1] - t[i]
        out[j, 0], out[j, 1], out[j, 2] = x * k / dt, y * k / dt, z * k / dt
    return out


@njit(cache=True)
def to_body(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Reference-frame vectors ``v[i]`` in body coordinates: ``conj(q[i]) * v[i] * q[i]``."""
    n = q.shape[0]
    out = np.empty((n, 3))
    for i in range(n):
        w, ux, uy, uz = q[i, 0], -q[i, 1], -q[i, 2], -q[i, 3]
        vx, vy, vz = v[i, 0], v[i, 1], v[i, 2]
        tx = 2.0 * (uy * vz - uz * vy)
        ty = 2.0 * (uz * vx - ux * vz)
        tz = 2.0 * (ux * vy - uy * vx)
        out[i, 0] = vx + w * tx + (uy * tz - uz * ty)
        out[i, 1] = vy + w * ty + (uz * tx - ux * tz)
        out[i, 2] = vz + w * tz + (ux * ty - uy * tx)
    return out


@njit(cache=True)
def catmull_rom(knots: np.ndarray, spacing_s: float, t_rel: np.ndarray) -> np.ndarray:
    """Smooth (C1) interpolation of knot values (n, d) spaced ``spacing_s`` apart."""
    m, d = t_rel.size, knots.shape[1]
    hi = knots.shape[0] - 3
    out = np.empty((m, d))
    for j in range(m):
        x = t_rel[j] / spacing_s
        i = int(math.floor(x))
        i = min(max(i, 1), hi)
        u = x - i
        for c in range(d):
            p0, p1, p2, p3 = knots[i - 1, c], knots[i, c], knots[i + 1, c], knots[i + 2, c]
            out[j, c] = 0.5 * (2 * p1 + (-p0 + p2) * u + (2 * p0 - 5 * p1 + 4 * p2 - p3) * u**2
                               + (-p0 + 3 * p1 - 3 * p2 + p3) * u**3)
    return out


@njit(cache=True)
def assemble(w_rad_s, g_mat, bias_dps, noise_g, f_g, acc_scale, acc_offset_g, noise_a,
             gyr_out, acc_out) -> None:
    """The measured samples (float32): ``gyr = G (w / DEG) + b + n_g`` and
    ``acc = diag(scale) f + offset + n_a`` (the sensor model in the package docstring)."""
    to_deg = 180.0 / math.pi
    for i in range(w_rad_s.shape[0]):
        wx, wy, wz = w_rad_s[i, 0] * to_deg, w_rad_s[i, 1] * to_deg, w_rad_s[i, 2] * to_deg
        for k in range(3):
            gyr_out[i, k] = (g_mat[k, 0] * wx + g_mat[k, 1] * wy + g_mat[k, 2] * wz
                             + bias_dps[i, k] + noise_g[i, k])
            acc_out[i, k] = f_g[i, k] * acc_scale[k] + acc_offset_g[k] + noise_a[i, k]


@njit(cache=True)
def breathe(q_s, r_h, q_mount, on_head) -> None:
    """``q_s[i] = q_s[i] * exp(conj(q_m) r_h q_m)`` in place for the samples on the head: a
    small head rotation ``r_h`` (head coordinates, rad) seen by the sensor through the mount
    in force ``q_mount[i]``; the rate and specific force follow from the orientation as
    everywhere (finite differences, gravity in body coordinates)."""
    for i in range(q_s.shape[0]):
        if not on_head[i]:
            continue
        mw, mx, my, mz = q_mount[i, 0], -q_mount[i, 1], -q_mount[i, 2], -q_mount[i, 3]
        vx, vy, vz = r_h[i, 0], r_h[i, 1], r_h[i, 2]
        tx = 2.0 * (my * vz - mz * vy)
        ty = 2.0 * (mz * vx - mx * vz)
        tz = 2.0 * (mx * vy - my * vx)
        ew, ex, ey, ez = _exp(vx + mw * tx + (my * tz - mz * ty),
                              vy + mw * ty + (mz * tx - mx * tz),
                              vz + mw * tz + (mx * ty - my * tx))
        q_s[i, 0], q_s[i, 1], q_s[i, 2], q_s[i, 3] = _mul(q_s[i, 0], q_s[i, 1], q_s[i, 2],
                                                          q_s[i, 3], ew, ex, ey, ez)
