"""Sensor calibration: estimate from the cube recording, store per sensor, apply.

Model (the same as :mod:`eits.simulate`)::

    gyr_meas = gain_g * w + bias_g        ->  w     = (gyr_meas - bias_g) / gain_g
    acc_meas = gain_a * f + offset_a      ->  f     = (acc_meas - offset_a) / gain_a

per axis. The gyroscope gain is thesis eq. 1, ``gain = phi_sensor / phi_actual``: the
angle integrated from the bias-free rate over a known rotation divided by that
rotation. Because the gain multiplies the true rate, the correction that undoes it is a
*division*; the thesis (section 3.1) multiplied by the gains, which doubles the error
instead of removing it (a 2 % gain error becomes 4 %). :func:`apply` divides.

The accelerometer offset and gain come from a sphere fit of all still poses, |f| = 1 g
(van Hees et al. 2014, doi:10.1152/japplphysiol.00421.2014, as in GGIR's autocalibration).
"""

from __future__ import annotations

import datetime as _dt
import hashlib
import os
import tomllib
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd
import tomli_w

from eits import __version__
from eits.io import Recording
from eits.stationary import StationaryParams, detect

#: The thesis protocol (section 3.1): (axis, nominal angle, deg) of each rotation, in order.
#: The first of each pair may be turned either way; the second turns back.
CUBE_PROTOCOL = (("z", 360.0), ("z", -360.0), ("y", 90.0), ("y", -90.0), ("x", 90.0),
                 ("x", -90.0))
#: Sensor calibration files, ``data/sensors`` beside the registry (see eits.config).
SENSORS_DIR = Path(os.environ.get(
    "EITS_REGISTRY", Path(__file__).resolve().parent.parent / "data" / "patients.toml")
).resolve().parent / "sensors"


class CalibrationError(ValueError):
    """A calibration cannot be made or found; the message names what and how to fix it."""


class UncalibratedWarning(UserWarning):
    """Processing goes on without a sensor calibration."""


@dataclass(frozen=True)
class CubeParams:
    """Parameters of :func:`estimate_from_cube`.

    Attributes
    ----------
    still : StationaryParams
        Detection of the still pauses (min 2 s by default here).
    big_rotation_deg : float, default 45
        A motion between pauses whose integrated angle exceeds this is a protocol
        rotation; smaller ones (setting the cube on its mark) belong to the rotation before.
    angle_tolerance : float, default 0.10
        Largest relative difference between the integrated and the nominal angle; a
        larger one is an error (the protocol was not followed, or the range is wrong).
    min_acc_poses : int, default 6
        Distinct still poses needed for the accelerometer sphere fit.
    pose_separation_deg : float, default 30
        Two still poses are distinct when their gravity directions differ by more.
    """

    still: StationaryParams = StationaryParams(min_duration_s=2.0)
    big_rotation_deg: float = 45.0
    angle_tolerance: float = 0.10
    min_acc_poses: int = 6
    pose_separation_deg: float = 30.0


@dataclass
class SensorCalibration:
    """One sensor's calibration; values per axis (x, y, z), with spreads and residuals.

    ``gyr_gain`` and ``acc_gain`` are dimensionless (measured = gain * true);
    biases and offsets are in deg/s and g. ``gyr_matrix`` (optional, 3 x 3) is the full
    sensitivity ``G`` (measured = G @ true + bias): its diagonal is the gain, the rest the
    cross-axis sensitivity (axis misalignment); when given, :func:`apply` uses ``G^-1``.
    Correction: see the module docstring.
    """

    device_id: int
    gyr_bias_dps: tuple = (0.0, 0.0, 0.0)
    gyr_bias_spread_dps: tuple = (0.0, 0.0, 0.0)
    gyr_gain: tuple = (1.0, 1.0, 1.0)
    gyr_gain_spread: tuple = (0.0, 0.0, 0.0)
    gyr_matrix: tuple | None = None
    acc_offset_g: tuple = (0.0, 0.0, 0.0)
    acc_offset_spread_g: tuple = (0.0, 0.0, 0.0)
    acc_gain: tuple = (1.0, 1.0, 1.0)
    acc_gain_spread: tuple = (0.0, 0.0, 0.0)
    gyr_method: str = "none"
    acc_method: str = "none"
    date: str = ""
    source_file: str = ""
    source_sha256: str = ""
    residuals: dict = field(default_factory=dict)
    notes: str = ""

    # ---------------------------------------------------------------- files
    def to_toml(self) -> str:
        """Human-readable TOML with units in the key names."""
        doc = {
            "device_id": int(self.device_id),
            "date": self.date,
            "eits_version": __version__,
            "notes": self.notes,
            "source": {"file": self.source_file, "sha256": self.source_sha256},
            "gyroscope": {
                "method": self.gyr_method,
                "correction": "gyr_dps = (gyr_raw_dps - bias_dps) / gain",
                "bias_dps": [float(v) for v in self.gyr_bias_dps],
                "bias_spread_dps": [float(v) for v in self.gyr_bias_spread_dps],
                "gain": [float(v) for v in self.gyr_gain],
                "gain_spread": [float(v) for v in self.gyr_gain_spread],
                **({"matrix": [[float(v) for v in row] for row in self.gyr_matrix],
                    "matrix_correction": "gyr_dps = inverse(matrix) @ (gyr_raw_dps - bias_dps)"}
                   if self.gyr_matrix is not None else {}),
            },
            "accelerometer": {
                "method": self.acc_method,
                "correction": "acc_g = (acc_raw_g - offset_g) / gain",
                "offset_g": [float(v) for v in self.acc_offset_g],
                "offset_spread_g": [float(v) for v in self.acc_offset_spread_g],
                "gain": [float(v) for v in self.acc_gain],
                "gain_spread": [float(v) for v in self.acc_gain_spread],
            },
            "residuals": _plain(self.residuals),
        }
        return "# EITS sensor calibration (eits.calibration)\n" + tomli_w.dumps(doc)

    def save(self, folder: str | os.PathLike = SENSORS_DIR) -> Path:
        """Write ``<folder>/<device_id>.toml``."""
        folder = Path(folder)
        folder.mkdir(parents=True, exist_ok=True)
        path = folder / f"{self.device_id}.toml"
        path.write_text(self.to_toml())
        return path

    @classmethod
    def from_toml(cls, text: str, where: str = "calibration") -> SensorCalibration:
        try:
            d = tomllib.loads(text)
        except tomllib.TOMLDecodeError as exc:
            raise CalibrationError(f"{where}: not valid TOML: {exc}") from exc
        allowed = {"device_id", "date", "eits_version", "notes", "source", "gyroscope",
                   "accelerometer", "residuals"}
        bad = set(d) - allowed
        if bad:
            raise CalibrationError(
                f"{where}: unknown key(s) {sorted(bad)}; allowed {sorted(allowed)}"
            )
        if "device_id" not in d:
            raise CalibrationError(f"{where}: missing key 'device_id'")
        g, a = d.get("gyroscope", {}), d.get("accelerometer", {})

        def vec(t, key, default, sect):
            v = t.get(key, default)
            if not (isinstance(v, list | tuple) and len(v) == 3):
                raise CalibrationError(f"{where}: [{sect}].{key} must be 3 numbers (x, y, z)")
            try:
                return tuple(float(x) for x in v)
            except (TypeError, ValueError) as exc:
                raise CalibrationError(f"{where}: [{sect}].{key} must be numbers") from exc

        cal = cls(
            device_id=int(d["device_id"]),
            gyr_bias_dps=vec(g, "bias_dps", [0, 0, 0], "gyroscope"),
            gyr_bias_spread_dps=vec(g, "bias_spread_dps", [0, 0, 0], "gyroscope"),
            gyr_gain=vec(g, "gain", [1, 1, 1], "gyroscope"),
            gyr_gain_spread=vec(g, "gain_spread", [0, 0, 0], "gyroscope"),
            gyr_matrix=_matrix(g.get("matrix"), where),
            acc_offset_g=vec(a, "offset_g", [0, 0, 0], "accelerometer"),
            acc_offset_spread_g=vec(a, "offset_spread_g", [0, 0, 0], "accelerometer"),
            acc_gain=vec(a, "gain", [1, 1, 1], "accelerometer"),
            acc_gain_spread=vec(a, "gain_spread", [0, 0, 0], "accelerometer"),
            gyr_method=str(g.get("method", "given")), acc_method=str(a.get("method", "given")),
            date=str(d.get("date", "")), source_file=str(d.get("source", {}).get("file", "")),
            source_sha256=str(d.get("source", {}).get("sha256", "")),
            residuals=d.get("residuals", {}), notes=str(d.get("notes", "")),
        )
        for name, v in (("gyroscope gain", cal.gyr_gain), ("accelerometer gain", cal.acc_gain)):
            if not all(0.5 < x < 2.0 for x in v):
                raise CalibrationError(f"{where}: {name} {v} is implausible (expected near 1)")
        return cal

    @classmethod
    def known(cls, device_id: int, **values) -> SensorCalibration:
        """A calibration from known values (e.g. the manufacturer's accelerometer values)."""
        cal = cls(device_id=device_id, date=_now(), gyr_method="given", acc_method="given")
        for k, v in values.items():
            if not hasattr(cal, k):
                raise KeyError(f"SensorCalibration has no field '{k}'")
            setattr(cal, k, tuple(v) if isinstance(v, list | np.ndarray) else v)
        return cal

    @property
    def is_identity(self) -> bool:
        return (np.allclose(self.gyr_bias_dps, 0) and np.allclose(self.gyr_gain, 1)
                and np.allclose(self.acc_offset_g, 0) and np.allclose(self.acc_gain, 1))


def _matrix(m, where: str):
    if m is None:
        return None
    try:
        a = np.asarray(m, dtype=float)
    except (TypeError, ValueError) as exc:
        raise CalibrationError(f"{where}: [gyroscope].matrix must be 3 x 3 numbers") from exc
    if a.shape != (3, 3) or not np.all(np.isfinite(a)) or abs(np.linalg.det(a)) < 0.5:
        raise CalibrationError(f"{where}: [gyroscope].matrix must be an invertible 3 x 3 "
                               "matrix near the identity")
    return tuple(tuple(float(v) for v in row) for row in a)


def _plain(x):
    if isinstance(x, dict):
        return {str(k): _plain(v) for k, v in x.items()}
    if isinstance(x, list | tuple | np.ndarray):
        return [_plain(v) for v in x]
    if isinstance(x, np.generic):
        return x.item()
    return x


def _now() -> str:
    return _dt.datetime.now().replace(microsecond=0).isoformat()


def file_sha256(path: str | os.PathLike) -> str:
    """SHA-256 of a file, hex."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 22), b""):
            h.update(chunk)
    return h.hexdigest()


# =========================================================================== apply
def apply(recording: Recording, calibration: SensorCalibration, *,
          inplace: bool = False) -> Recording:
    """A calibrated recording: ``gyr = (gyr_raw - bias) / gain``, ``acc = (acc_raw - offset) /
    gain``, per axis.

    By default the raw recording is untouched and new arrays are returned; with
    ``inplace`` the sample arrays are overwritten (the pipeline does this to hold one copy
    of 24 h in memory).
    """
    if calibration.device_id != recording.device.device_id and recording.device.device_id:
        warnings.warn(
            f"{recording.source}: calibration of device {calibration.device_id} applied to a "
            f"recording of device {recording.device.device_id}", UncalibratedWarning, stacklevel=2)
    acc = recording.acc_g if inplace else recording.acc_g.copy()
    acc -= np.asarray(calibration.acc_offset_g, np.float32)
    acc /= np.asarray(calibration.acc_gain, np.float32)
    gyr = None
    if recording.gyr_dps is not None:
        gyr = recording.gyr_dps if inplace else recording.gyr_dps.copy()
        gyr -= np.asarray(calibration.gyr_bias_dps, np.float32)
        if calibration.gyr_matrix is None:
            gyr /= np.asarray(calibration.gyr_gain, np.float32)
        else:  # gyr = G^-1 (gyr_raw - bias), in chunks (no full-size temporary)
            inv_t = np.linalg.inv(np.asarray(calibration.gyr_matrix)).T.astype(np.float32)
            for c0 in range(0, gyr.shape[0], 1 << 20):
                gyr[c0 : c0 + (1 << 20)] = gyr[c0 : c0 + (1 << 20)] @ inv_t
    label = "uncalibrated" if calibration.is_identity else "calibrated"
    return recording.replace(acc_g=acc, gyr_dps=gyr, history=recording.history + (label,))


def load_calibration(device_id: int, folder: str | os.PathLike = SENSORS_DIR, *,
                     allow_uncalibrated: bool = False) -> SensorCalibration:
    """The stored calibration of a device.

    Raises
    ------
    CalibrationError
        No file ``<folder>/<device_id>.toml``; the message names the command that makes
        one. With ``allow_uncalibrated`` an identity calibration is returned instead and
        an :class:`UncalibratedWarning` is issued (reports show it).
    """
    path = Path(folder) / f"{device_id}.toml"
    if not path.exists():
        msg = (f"no calibration for sensor {device_id} ({path} does not exist); make one with "
               f"`make calibration SENSOR={device_id}` from its cube recording, or write the file "
               "by hand (see data/sensors/README.md)")
        if not allow_uncalibrated:
            raise CalibrationError(msg)
        warnings.warn(msg + "; going on UNCALIBRATED", UncalibratedWarning, stacklevel=2)
        return SensorCalibration(device_id=device_id, notes="uncalibrated (no calibration file)")
    return SensorCalibration.from_toml(path.read_text(), where=str(path))


# =========================================================================== estimation
@dataclass
class CubeResult:
    """Everything :func:`estimate_from_cube` found, for the calibration notebook."""

    calibration: SensorCalibration
    periods: pd.DataFrame  # the still pauses
    rotations: pd.DataFrame  # one row per protocol rotation
    poses: pd.DataFrame  # still poses used for the sphere fit
    warnings: list = field(default_factory=list)


def _integrate(rec: Recording, bias: np.ndarray) -> np.ndarray:
    """Cumulative bias-free angle per axis (deg), trapezoid-free rectangle rule on each dt."""
    dt = np.diff(rec.t_s, append=rec.t_s[-1])
    return np.cumsum((rec.gyr_dps.astype(np.float64) - bias) * dt[:, None], axis=0)


def estimate_from_cube(
    recording: Recording,
    params: CubeParams | None = None,
    *,
    known: SensorCalibration | None = None,
) -> CubeResult:
    """Estimate a sensor's calibration from its cube recording (thesis 3.1).

    Parameters
    ----------
    recording : Recording
        The raw cube recording (:data:`CUBE_PROTOCOL`), with still pauses between the turns.
    params : CubeParams
    known : SensorCalibration, optional
        Known accelerometer values to use instead of the sphere fit (the thesis used the
        manufacturer's); its gyroscope values are ignored.

    Returns
    -------
    CubeResult

    Raises
    ------
    CalibrationError
        A protocol rotation is missing, or its angle is off beyond ``angle_tolerance``;
        the message names the rotation.

    Notes
    -----
    - Gyroscope bias: duration-weighted mean of the still pauses' mean rate; spread:
      standard deviation of the pauses' means.
    - Gain (thesis eq. 1): ``phi_sensor / phi_actual`` per rotation, ``phi_sensor`` the
      bias-free rate integrated from the middle of the pause before the turn to the
      middle of the pause before the next turn (so the hand's correction onto the face or
      mark is included and ``phi_actual`` is the nominal angle). The axis gain is the mean
      of the two directions; its spread is half their difference.
    - Accelerometer: sphere fit over the still poses (``known`` overrides).
    """
    p = params or CubeParams()
    src = recording.source or "cube recording"
    if recording.gyr_dps is None:
        raise CalibrationError(f"{src}: has no gyroscope; a cube calibration needs an AX6")
    periods = detect(recording, p.still)
    if len(periods) < 2:
        raise CalibrationError(f"{src}: found {len(periods)} still pause(s); the cube protocol "
                               "needs a still pause before and after every rotation")
    w = periods["duration_s"].to_numpy()
    means = periods[["gyr_x_dps", "gyr_y_dps", "gyr_z_dps"]].to_numpy()
    bias = (means * w[:, None]).sum(axis=0) / w.sum()
    bias_spread = means.std(axis=0, ddof=1) if len(periods) > 2 else np.zeros(3)

    cum = _integrate(recording, bias)
    cum_raw = _integrate(recording, np.zeros(3))
    # the motion between consecutive pauses, integrated from the middle of one to the next
    m_start = periods["stop"].to_numpy()[:-1]
    mid = ((periods["start"].to_numpy() + periods["stop"].to_numpy()) // 2).astype(np.int64)
    ang = cum[mid[1:]] - cum[mid[:-1]]
    big = np.flatnonzero(np.linalg.norm(ang, axis=1) > p.big_rotation_deg)
    rows = []
    dom = np.argmax(np.abs(ang), axis=1)
    found_axes = ", ".join(f"{'xyz'[dom[k]]} {ang[k, dom[k]]:+.0f}" for k in big)
    j = 0  # index into big motions
    for r, (axis, nominal) in enumerate(CUBE_PROTOCOL):
        ax = "xyz".index(axis)
        back = r % 2 == 1
        label = f"rotation {r + 1} ({abs(nominal):.0f} deg about {axis}{', back' if back else ''})"
        while j < len(big) and dom[big[j]] != ax:
            j += 1
        if j >= len(big):
            raise CalibrationError(
                f"{src}: {label} not found. Big rotations found between still pauses (dominant "
                f"axis, deg): [{found_axes}]. Repeat the recording following the protocol "
                "(360 z and back, 90 y and back, 90 x and back, still pauses in between).")
        k = big[j]
        # the turn runs from its motion to the pause before the next big motion
        nxt = big[j + 1] if j + 1 < len(big) else len(m_start)
        # from the middle of the pause before to the middle of the pause before the next
        # turn: the slow start and end of a turn can pass the still test
        i0, i1 = mid[k], mid[nxt]
        phi = cum[i1] - cum[i0]
        phi_raw = cum_raw[i1] - cum_raw[i0]
        sign = np.sign(phi[ax])
        if back and rows and sign == np.sign(rows[-1]["phi_dps_s"][ax]):
            raise CalibrationError(f"{src}: {label} turns the same way as the one before it; "
                                   "the protocol turns back")
        actual = abs(nominal) * sign
        rel = phi[ax] / actual - 1
        if abs(rel) > p.angle_tolerance:
            raise CalibrationError(
                f"{src}: {label}: integrated angle {phi[ax]:+.1f} deg is {100 * rel:+.1f} % off "
                f"the nominal {actual:+.0f} deg (tolerance {100 * p.angle_tolerance:.0f} %); was "
                "the turn complete, and is the gyro range right?")
        rows.append({
            "rotation": r + 1, "axis": axis, "nominal_deg": actual, "pause_before": int(k),
            "pause_after": int(nxt), "t_start_s":
            recording.t_s[i0], "t_end_s": recording.t_s[i1], "phi_dps_s": phi,
            "integrated_deg": phi[ax], "integrated_raw_deg": phi_raw[ax],
            "off_axis_deg": float(np.linalg.norm(np.delete(phi, ax))),
            "gain": phi[ax] / actual,
        })
        j += 1
    rot = pd.DataFrame(rows)
    gain = np.ones(3)
    gain_spread = np.zeros(3)
    for ax, axis in enumerate("xyz"):
        g = rot.loc[rot.axis == axis, "gain"].to_numpy()
        gain[ax] = g.mean()
        gain_spread[ax] = 0.5 * abs(g[0] - g[1])
    rot["error_after_deg"] = [r.integrated_deg / gain["xyz".index(r.axis)] - r.nominal_deg
                              for r in rot.itertuples()]
    rot["error_before_deg"] = rot["integrated_raw_deg"] - rot["nominal_deg"]

    # ------------------------------------------------------------------ accelerometer
    notes = []
    poses = _still_poses(recording, periods)
    n_distinct = _distinct(poses[["ax", "ay", "az"]].to_numpy(), p.pose_separation_deg)
    if known is not None:
        offset, a_gain = np.asarray(known.acc_offset_g), np.asarray(known.acc_gain)
        off_sd, gain_sd = np.asarray(known.acc_offset_spread_g), np.asarray(known.acc_gain_spread)
        acc_method = f"given ({known.acc_method})"
    elif n_distinct >= p.min_acc_poses:
        offset, a_gain, off_sd, gain_sd = sphere_fit(poses[["ax", "ay", "az"]].to_numpy(),
                                                     poses["n"].to_numpy())
        acc_method = f"sphere fit |a| = 1 g over {len(poses)} still windows, {n_distinct} poses"
    else:
        offset, a_gain, off_sd, gain_sd = np.zeros(3), np.ones(3), np.zeros(3), np.zeros(3)
        acc_method = "none"
        notes.append(
            f"accelerometer not calibrated: the recording holds {n_distinct} distinct still "
            f"poses, the sphere fit needs {p.min_acc_poses} (rest the cube on each of its six "
            "faces, or give known values)")
        warnings.warn(f"{src}: {notes[-1]}", UncalibratedWarning, stacklevel=2)
    gyr_matrix, axes_acc = _sensitivity(recording, rot, periods, offset, a_gain)
    raw_norm = np.linalg.norm(poses[["ax", "ay", "az"]].to_numpy(), axis=1)
    cal_norm = np.linalg.norm((poses[["ax", "ay", "az"]].to_numpy() - offset) / a_gain, axis=1)
    residuals = {
        "acc_norm_rms_mg_before": float(1000 * np.sqrt(np.mean((raw_norm - 1) ** 2))),
        "acc_norm_rms_mg_after": float(1000 * np.sqrt(np.mean((cal_norm - 1) ** 2))),
        "gyr_angle_error_deg_before": rot["error_before_deg"].round(4).tolist(),
        "gyr_angle_error_deg_after": rot["error_after_deg"].round(4).tolist(),
        "gyr_off_axis_deg": rot["off_axis_deg"].round(4).tolist(),
        "rotation_axes_in_accelerometer_frame": np.round(axes_acc, 6).tolist(),
    }
    sha = file_sha256(recording.source) if recording.source and os.path.exists(
        recording.source) else ""
    cal = SensorCalibration(
        device_id=recording.device.device_id,
        gyr_bias_dps=tuple(bias), gyr_bias_spread_dps=tuple(bias_spread),
        gyr_gain=tuple(np.diag(gyr_matrix)), gyr_gain_spread=tuple(gain_spread),
        gyr_matrix=tuple(map(tuple, gyr_matrix)), acc_offset_g=tuple(offset),
        acc_offset_spread_g=tuple(off_sd),
        acc_gain=tuple(a_gain), acc_gain_spread=tuple(gain_sd),
        gyr_method=f"cube: bias from {len(periods)} still pauses; gain = phi_sensor / "
                   "phi_actual (thesis eq. 1), both directions; full sensitivity matrix from "
                   "the turns' axes seen by the accelerometer",
        acc_method=acc_method, date=_now(), source_file=recording.source, source_sha256=sha,
        residuals=residuals, notes="; ".join(notes),
    )
    return CubeResult(cal, periods, rot, poses, notes)


def _sensitivity(rec: Recording, rot: pd.DataFrame, periods: pd.DataFrame, offset, gain):
    """Gyroscope sensitivity matrix G (measured = G @ true) from the six turns.

    Each turn's axis is taken in the accelerometer frame: for the x and y turns (about a
    horizontal axis) gravity rotates by the turn, so the axis is -(g_before x g_after)
    normalised (times the turn's sign); for the z turns (about the vertical) it is the
    gravity direction. With A = [n_x n_y n_z] and Phi = [phi_x/theta_x ...] (the integrated
    bias-free rate per unit turn, mean of both directions), G = Phi A^-1. A sensor taped a
    little askew on the cube thus changes A, not the gyroscope-to-accelerometer alignment.
    """
    from eits._numeric import segment_means

    acc = segment_means(rec.acc_g, periods["start"].to_numpy(np.int64),
                        periods["stop"].to_numpy(np.int64))
    acc = (acc - np.asarray(offset)) / np.asarray(gain)  # calibrated gravity of each pause
    cols_phi, cols_n = [], []
    for axis in "xyz":
        phis, ns = [], []
        for r in rot[rot.axis == axis].itertuples():
            phis.append(np.asarray(r.phi_dps_s) / r.nominal_deg)
            gb, ga = acc[r.pause_before], acc[r.pause_after]
            if axis == "z":
                n = gb + ga
                n = n / np.linalg.norm(n) * (np.sign(n[2]) if abs(n[2]) > 1e-6 else 1.0)
            else:
                c = np.cross(gb, ga)
                n = -c / np.linalg.norm(c) * np.sign(r.nominal_deg)
            ns.append(n)
        cols_phi.append(np.mean(phis, axis=0))
        n = np.mean(ns, axis=0)
        cols_n.append(n / np.linalg.norm(n))
    a = np.column_stack(cols_n)
    return np.column_stack(cols_phi) @ np.linalg.inv(a), a


def _still_poses(rec: Recording, periods: pd.DataFrame, window_s: float = 1.0) -> pd.DataFrame:
    """Mean acceleration of 1 s windows inside the still periods."""
    w = max(1, int(round(window_s * rec.fs_hz)))
    rows = []
    for p in periods.itertuples():  # a loop over periods, not samples
        n = (p.stop - p.start) // w
        if n == 0:
            continue
        v = rec.acc_g[p.start : p.start + n * w].astype(np.float64).reshape(n, w, 3).mean(axis=1)
        rows.append(np.column_stack([v, np.full(n, w)]))
    a = np.vstack(rows) if rows else np.zeros((0, 4))
    return pd.DataFrame(a, columns=["ax", "ay", "az", "n"])


def _distinct(a: np.ndarray, sep_deg: float) -> int:
    """Number of gravity directions more than ``sep_deg`` apart (greedy clustering)."""
    u = a / np.linalg.norm(a, axis=1, keepdims=True)
    centres: list[np.ndarray] = []
    cos = np.cos(np.radians(sep_deg))
    for v in u[:: max(1, len(u) // 2000)]:
        if all(np.dot(v, c) < cos for c in centres):
            centres.append(v)
    return len(centres)


def sphere_fit(acc_g: np.ndarray, weights: np.ndarray | None = None, *, iterations: int = 50):
    """Offset and gain per axis such that ``|(acc - offset) / gain| = 1`` on still samples.

    The iteration of van Hees et al. (2014): project the calibrated points onto the
    unit sphere, regress each raw axis on its projection (weighted least squares,
    ``raw = gain * target + offset``), repeat until the change is below 1e-10.

    Returns
    -------
    offset_g, gain, offset_se_g, gain_se : ndarray (3,)
        Values and their standard errors from the final regression.
    """
    a = np.asarray(acc_g, dtype=np.float64)
    wts = np.ones(len(a)) if weights is None else np.asarray(weights, dtype=np.float64)
    offset, gain = np.zeros(3), np.ones(3)
    se_o, se_g = np.zeros(3), np.zeros(3)
    for _ in range(iterations):
        cal = (a - offset) / gain
        target = cal / np.linalg.norm(cal, axis=1, keepdims=True)
        new_o, new_g = np.empty(3), np.empty(3)
        for ax in range(3):
            x = np.column_stack([np.ones(len(a)), target[:, ax]])
            sw = np.sqrt(wts)[:, None]
            coef, res, *_ = np.linalg.lstsq(x * sw, a[:, ax] * sw[:, 0], rcond=None)
            new_o[ax], new_g[ax] = coef
            r = a[:, ax] - x @ coef
            dof = max(1, len(a) - 2)
            s2 = float((wts * r * r).sum() / dof)
            cov = s2 * np.linalg.pinv((x * wts[:, None]).T @ x)
            se_o[ax], se_g[ax] = np.sqrt(np.diag(cov))
        done = np.abs(new_o - offset).max() < 1e-10 and np.abs(new_g - gain).max() < 1e-10
        offset, gain = new_o, new_g
        if done:
            break
    return offset, gain, se_o, se_g


# =========================================================================== one call
def calibrate_sensor(sensor: str | int, *, registry=None, sensors_dir: str | os.PathLike =
                     SENSORS_DIR, params: CubeParams | None = None, save: bool = True):
    """Estimate (and store) a sensor's calibration from its cube recording.

    Parameters
    ----------
    sensor : device id or path
        A device id registered with a ``cube_recording`` in the registry, or the path of
        a cube ``.cwa`` file.
    registry : Registry, optional
        Default: :func:`eits.config.load_registry`.
    save : bool
        Write ``<sensors_dir>/<device_id>.toml``.

    Returns
    -------
    recording : Recording
        The raw cube recording.
    result : CubeResult
    path : Path or None
        The calibration file written.
    """
    from eits.config import ConfigError, load_registry
    from eits.io import read_cwa

    text = str(sensor)
    if text.isdigit() and not Path(text).exists():
        reg = registry or load_registry(check_files=False)
        entry = reg.sensor(int(text))
        if entry.cube_recording is None:
            raise ConfigError(f"{reg.path}: sensor {text} has no cube_recording")
        cube = entry.cube_recording
    else:
        cube = Path(text)
    if not Path(cube).exists():
        hint = "run `make demo-data`" if "demo" in Path(cube).name else "check the path"
        raise CalibrationError(f"cube recording {cube} does not exist; {hint}")
    rec = read_cwa(cube)
    result = estimate_from_cube(rec, params)
    path = result.calibration.save(sensors_dir) if save else None
    return rec, result, path


def summary_table(cal: SensorCalibration) -> pd.DataFrame:
    """Values with their spreads, one row per quantity and axis, units in the column."""
    rows = []
    for name, val, sd, unit in (
        ("gyroscope bias", cal.gyr_bias_dps, cal.gyr_bias_spread_dps, "deg/s"),
        ("gyroscope gain", cal.gyr_gain, cal.gyr_gain_spread, "1"),
        ("accelerometer offset", cal.acc_offset_g, cal.acc_offset_spread_g, "g"),
        ("accelerometer gain", cal.acc_gain, cal.acc_gain_spread, "1"),
    ):
        for i, ax in enumerate("xyz"):
            rows.append((name, ax, unit, float(val[i]), float(sd[i])))
    return pd.DataFrame(rows, columns=["quantity", "axis", "unit", "value", "spread"])
