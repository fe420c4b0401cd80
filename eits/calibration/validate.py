"""Validation of calibration values and files: the physical limits, the allowed keys.

Every number read from ``data/sensors/<device_id>.toml`` is checked against
:class:`CalibrationLimits` (documented in ``data/sensors/README.md``) and every key must
be known, so a units slip (an accelerometer offset of 20 g) or a typo (``gian``) is an
error that names the file, the key, the value, the limit and the fix, instead of
silently changing every posture figure.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from eits.calibration.model import SensorCalibration

GYR_CORRECTION = "gyr_dps = (gyr_raw_dps - bias_dps) / gain"
GYR_MATRIX_CORRECTION = "gyr_dps = inverse(matrix) @ (gyr_raw_dps - bias_dps)"
ACC_CORRECTION = "acc_g = (acc_raw_g - offset_g) / gain"


class CalibrationError(ValueError):
    """A calibration cannot be made or found; the message names what and how to fix it."""


class UncalibratedWarning(UserWarning):
    """Processing goes on without a sensor calibration (or with part of it missing)."""


class CalibrationWarning(UserWarning):
    """A calibration was made, but something in the recording needs a look (see the message)."""


@dataclass(frozen=True)
class CalibrationLimits:
    """Physical limits of the values in a calibration file (``data/sensors/README.md``).

    A value outside them is not a calibration of an AX6 but a mistake (a unit slip, a
    typo, a failed recording). Defaults are wide around the AX6 datasheet values
    (accelerometer offset +-0.15 g at worst, gyroscope zero-rate offset +-10 deg/s,
    sensitivity tolerance +-3 %), so a real sensor never trips them.

    Attributes
    ----------
    acc_offset_max_g : float, default 0.5
        Largest accelerometer offset per axis, g.
    gain_min, gain_max : float, default 0.8, 1.2
        Range of every accelerometer and gyroscope gain (dimensionless), and of the
        principal gains (singular values) of the gyroscope matrix.
    gyr_bias_max_dps : float, default 50
        Largest gyroscope bias per axis, deg/s.
    matrix_rotation_max_deg : float, default 5
        The gyroscope matrix ``G`` must be a rotation-scaled identity: in its polar
        decomposition ``G = R P`` (``R`` a rotation, ``P`` symmetric positive definite)
        ``R`` turns by at most this angle (the axes' misalignment, about 1 deg in
        practice) and the eigenvalues of ``P`` lie within ``gain_min`` to ``gain_max``.
    matrix_gain_match : float, default 1e-6
        The ``gain`` given beside a matrix must equal its diagonal within this, since
        :func:`apply` uses the matrix.
    """

    acc_offset_max_g: float = 0.5
    gain_min: float = 0.8
    gain_max: float = 1.2
    gyr_bias_max_dps: float = 50.0
    matrix_rotation_max_deg: float = 5.0
    matrix_gain_match: float = 1e-6


LIMITS = CalibrationLimits()

_KEYS = {
    "": {"device_id", "date", "eits_version", "notes", "source", "gyroscope", "accelerometer",
         "residuals"},
    "source": {"file", "sha256"},
    "gyroscope": {"method", "protocol", "correction", "bias_dps", "bias_spread_dps", "gain",
                  "gain_spread", "matrix", "matrix_correction"},
    "accelerometer": {"method", "correction", "offset_g", "offset_spread_g", "gain",
                      "gain_spread"},
    "residuals": {"acc_norm_rms_mg_before", "acc_norm_rms_mg_after",
                  "gyr_angle_error_deg_before", "gyr_angle_error_deg_after",
                  "gyr_off_axis_deg", "rotation_axes_in_accelerometer_frame",
                  "gyr_gain_per_turn"},
}


def _fix(device_id) -> str:
    return (f". Fix: re-run `make calibration SENSOR={device_id}` to write a new file, or "
            "correct the value by hand (limits: data/sensors/README.md)")


#: Residual keys of the accelerometer's fit from a recording
#: (:meth:`eits.calibration.freeliving.FreeLivingFit.calibration`) start with this.
FREELIVING_PREFIX = "acc_freeliving_"


def _check_keys(table: dict, section: str, where: str, device_id="<device id>") -> None:
    allowed = _KEYS[section]
    bad = set(table) - allowed
    if section == "residuals":
        bad = {k for k in bad if not str(k).startswith(FREELIVING_PREFIX)}
    if bad:
        place = f"[{section}]" if section else "the top level"
        raise CalibrationError(
            f"{where}: unknown key(s) {sorted(bad)} in {place}; allowed {sorted(allowed)} "
            f"(a misspelt key would otherwise be ignored){_fix(device_id)}")


def _finite_tree(x, key: str, where: str, dev) -> None:
    if isinstance(x, dict):
        for k, v in x.items():
            _finite_tree(v, f"{key}.{k}", where, dev)
    elif isinstance(x, list | tuple):
        for v in x:
            _finite_tree(v, key, where, dev)
    elif isinstance(x, float) and not math.isfinite(x):
        raise CalibrationError(f"{where}: [{key}] holds {x!r}; every number must be "
                               f"finite{_fix(dev)}")


def _matrix(m, where: str, dev="<device id>"):
    if m is None:
        return None
    try:
        a = np.asarray(m, dtype=float)
    except (TypeError, ValueError) as exc:
        raise CalibrationError(f"{where}: [gyroscope].matrix = {m!r} must be 3 x 3 "
                               f"numbers{_fix(dev)}") from exc
    if a.shape != (3, 3):
        raise CalibrationError(f"{where}: [gyroscope].matrix = {m!r} must be 3 x 3 "
                               f"numbers{_fix(dev)}")
    return tuple(tuple(float(v) for v in row) for row in a)


def _polar(g: np.ndarray) -> tuple[float, np.ndarray, float]:
    """Rotation angle (deg), eigenvalues of P and det(R) of the polar decomposition G = R P."""
    u, s, vt = np.linalg.svd(g)
    r = u @ vt
    det = float(np.linalg.det(r))
    angle = float(np.degrees(np.arccos(np.clip((np.trace(r) - 1) / 2, -1, 1))))
    return angle, s, det


def check_values(cal: SensorCalibration, where: str = "calibration",
                 limits: CalibrationLimits = LIMITS) -> None:
    """Raise :class:`CalibrationError` if a value is not finite or outside ``limits``.

    The message names ``where``, the key, the value, the limit and the fix.
    """
    dev = cal.device_id
    lim = limits

    def check(section, key, values, lo, hi, unit, hint=""):
        for ax, v in zip("xyz", values, strict=True):
            if not math.isfinite(v) or not (lo <= v <= hi):
                raise CalibrationError(
                    f"{where}: [{section}].{key} = {[float(x) for x in values]}: {ax} = {v:g} "
                    f"is outside the physical limits {lo:g} to {hi:g}{unit}{hint}{_fix(dev)}")

    units = " (a units slip? offsets are in g, not m/s^2 or mg)"
    check("accelerometer", "offset_g", cal.acc_offset_g, -lim.acc_offset_max_g,
          lim.acc_offset_max_g, " g", units)
    check("accelerometer", "gain", cal.acc_gain, lim.gain_min, lim.gain_max, "")
    check("gyroscope", "bias_dps", cal.gyr_bias_dps, -lim.gyr_bias_max_dps,
          lim.gyr_bias_max_dps, " deg/s", " (a units slip? biases are in deg/s, not rad/s)")
    check("gyroscope", "gain", cal.gyr_gain, lim.gain_min, lim.gain_max, "")
    for section, key, values, hi in (
            ("accelerometer", "offset_spread_g", cal.acc_offset_spread_g, lim.acc_offset_max_g),
            ("accelerometer", "gain_spread", cal.acc_gain_spread, lim.gain_max - lim.gain_min),
            ("gyroscope", "bias_spread_dps", cal.gyr_bias_spread_dps, lim.gyr_bias_max_dps),
            ("gyroscope", "gain_spread", cal.gyr_gain_spread, lim.gain_max - lim.gain_min)):
        check(section, key, values, 0.0, hi, "", " (a spread is >= 0)")
    if cal.gyr_matrix is None:
        return
    g = np.asarray(cal.gyr_matrix, dtype=float)
    text = f"[gyroscope].matrix = {g.round(6).tolist()}"
    if g.shape != (3, 3) or not np.all(np.isfinite(g)):
        raise CalibrationError(f"{where}: {text} must be 3 x 3 finite numbers{_fix(dev)}")
    angle, s, det = _polar(g)
    if det < 0 or angle > lim.matrix_rotation_max_deg:
        raise CalibrationError(
            f"{where}: {text} is not close to a rotation-scaled identity: its rotation part "
            f"turns by {angle:.1f} deg{' and reflects' if det < 0 else ''} (limit "
            f"{lim.matrix_rotation_max_deg:g} deg){_fix(dev)}")
    if s.min() < lim.gain_min or s.max() > lim.gain_max:
        raise CalibrationError(
            f"{where}: {text}: its principal gains {np.round(s, 4).tolist()} are outside the "
            f"physical limits {lim.gain_min:g} to {lim.gain_max:g}{_fix(dev)}")
    diff = np.abs(np.diag(g) - np.asarray(cal.gyr_gain, dtype=float)).max()
    if diff > lim.matrix_gain_match:
        raise CalibrationError(
            f"{where}: [gyroscope].gain = {list(cal.gyr_gain)} differs from the matrix "
            f"diagonal {np.diag(g).round(6).tolist()} by {diff:.2g} (limit "
            f"{lim.matrix_gain_match:g}); apply uses the matrix, so both must agree{_fix(dev)}")
