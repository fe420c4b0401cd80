"""Vectorised unit-quaternion helpers.

Convention (docs/conventions.md): scalar-first ``(w, x, y, z)``, arrays of shape (N, 4) or
(4,); ``q`` rotates body (head or sensor) coordinates into the reference frame,
``v_ref = q * v_body * q^-1``. scipy's Rotation is scalar-last by default: the
adapters here always pass ``scalar_first=True``.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from scipy.spatial.transform import Rotation


def qmul(p: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Hamilton product ``p * q`` (broadcasts over leading dimensions)."""
    p = np.asarray(p)
    q = np.asarray(q)
    pw, px, py, pz = np.moveaxis(p, -1, 0)
    qw, qx, qy, qz = np.moveaxis(q, -1, 0)
    return np.stack(
        [
            pw * qw - px * qx - py * qy - pz * qz,
            pw * qx + px * qw + py * qz - pz * qy,
            pw * qy - px * qz + py * qw + pz * qx,
            pw * qz + px * qy - py * qx + pz * qw,
        ],
        axis=-1,
    )


def qconj(q: np.ndarray) -> np.ndarray:
    """Conjugate (the inverse of a unit quaternion)."""
    q = np.asarray(q)
    return q * np.array([1.0, -1.0, -1.0, -1.0], dtype=q.dtype if q.dtype.kind == "f" else float)


def from_rotvec(r: np.ndarray) -> np.ndarray:
    """Quaternion from a rotation vector (axis * angle, rad)."""
    r = np.asarray(r, dtype=float)
    angle = np.linalg.norm(r, axis=-1, keepdims=True)
    half = 0.5 * angle
    # sin(half)/angle with its series near 0
    k = np.where(angle > 1e-8, np.sin(half) / np.where(angle > 1e-8, angle, 1.0),
                 0.5 - angle**2 / 48.0)
    return np.concatenate([np.cos(half), r * k], axis=-1)


def rotvec(q: np.ndarray) -> np.ndarray:
    """Rotation vector (rad) of a unit quaternion, angle in [0, pi]."""
    q = np.asarray(q, dtype=float)
    q = np.where(q[..., :1] < 0, -q, q)
    v = q[..., 1:]
    s = np.linalg.norm(v, axis=-1, keepdims=True)
    angle = 2.0 * np.arctan2(s, q[..., :1])
    k = np.where(s > 1e-12, angle / np.where(s > 1e-12, s, 1.0), 2.0)
    return v * k


def rotate(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Rotate body vectors ``v`` into the reference frame: ``q * v * q^-1``."""
    q = np.asarray(q, dtype=float)
    v = np.asarray(v, dtype=float)
    w = q[..., :1]
    u = q[..., 1:]
    t = 2.0 * np.cross(u, v)
    return v + w * t + np.cross(u, t)


def to_scipy(q: np.ndarray) -> Rotation:
    """scipy Rotation from scalar-first quaternions."""
    from scipy.spatial.transform import Rotation  # (0.2 s of import: a report page needs none)

    return Rotation.from_quat(np.asarray(q, dtype=float), scalar_first=True)


def from_scipy(r: Rotation) -> np.ndarray:
    """Scalar-first quaternions from a scipy Rotation."""
    return r.as_quat(scalar_first=True)
