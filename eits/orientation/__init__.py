"""Orientation: quaternion helpers (scalar-first, body -> reference); filters follow."""

from eits.orientation.quaternion import (
    from_rotvec,
    from_scipy,
    qconj,
    qmul,
    qnormalize,
    rotate,
    rotvec,
    slerp,
    to_scipy,
)

__all__ = ["from_rotvec", "from_scipy", "qconj", "qmul", "qnormalize", "rotate", "rotvec",
           "slerp", "to_scipy"]
