"""Orientation: quaternion helpers (scalar-first, body -> reference), the compiled Madgwick
filter, the offline forward-backward estimator (:mod:`eits.orientation.offline`), Euler
angles, and VQF/Fusion adapters (:mod:`eits.orientation.adapters`)."""

from eits.orientation.euler import euler, wrap_deg
from eits.orientation.madgwick import acc_to_q, madgwick, madgwick_recording
from eits.orientation.offline import OfflineParams, offline_orientation
from eits.orientation.quaternion import (
    from_rotvec,
    from_scipy,
    qconj,
    qmul,
    rotate,
    rotvec,
    to_scipy,
)

__all__ = ["OfflineParams", "acc_to_q", "euler", "from_rotvec", "from_scipy", "madgwick",
           "madgwick_recording", "offline_orientation", "qconj", "qmul", "rotate", "rotvec",
           "to_scipy", "wrap_deg"]
