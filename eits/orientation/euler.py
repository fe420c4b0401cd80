"""Euler angles in the thesis naming: roll about x (nodding), pitch about y (shaking no),
yaw about z (ear to shoulder; about the vertical while the patient lies supine).

Sequence: intrinsic z-y'-x'' (yaw, then pitch, then roll), i.e. for the head-to-reference
rotation ``R = Rz(yaw) @ Ry(pitch) @ Rx(roll)``. Degrees, wrapped to (-180, 180].
"""

from __future__ import annotations

import numpy as np

from eits.orientation.quaternion import to_scipy


def wrap_deg(a: np.ndarray) -> np.ndarray:
    """Wrap angles to (-180, 180] degrees."""
    a = np.asarray(a, dtype=np.float64)
    w = np.mod(a + 180.0, 360.0) - 180.0
    return np.where(w == -180.0, 180.0, w)


def euler(q: np.ndarray, *, unwrap: bool = False) -> np.ndarray:
    """Roll, pitch and yaw (deg) of head-to-reference quaternions.

    Parameters
    ----------
    q : ndarray (N, 4)
        Scalar-first quaternions.
    unwrap : bool
        Remove the 360 deg jumps along the time axis (``numpy.unwrap``).

    Returns
    -------
    ndarray (N, 3)
        Columns roll (about x), pitch (about y), yaw (about z), sequence intrinsic ZYX.
    """
    zyx = to_scipy(np.asarray(q, dtype=np.float64)).as_euler("ZYX", degrees=True)
    rpy = wrap_deg(zyx[:, ::-1])
    if unwrap:
        rpy = np.degrees(np.unwrap(np.radians(rpy), axis=0))
    return rpy
