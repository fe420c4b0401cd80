"""Estimate a sensor's calibration from its cube recording (thesis section 3.1).

The sensor, taped to a cube, is turned by hand following a declared protocol
(:mod:`eits.calibration.protocol`) with still pauses in between. The pauses give the
gyroscope bias; every turn gives the gyroscope gain (thesis eq. 1); the turns' axes seen
by the accelerometer give the full sensitivity matrix; all still poses give the
accelerometer offset and gain by a sphere fit (van Hees et al. 2014,
doi:10.1152/japplphysiol.00421.2014, as in GGIR's autocalibration).
"""

from __future__ import annotations

import os
import warnings
from dataclasses import dataclass, field

import numpy as np
import pandas as pd

from eits import _strict
from eits.calibration.model import SensorCalibration, _now, file_sha256
from eits.calibration.protocol import THESIS_PROTOCOL, Turn, describe, parse_protocol
from eits.calibration.validate import CalibrationError, CalibrationWarning, UncalibratedWarning
from eits.io import Recording
from eits.stationary import StationaryParams, detect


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
        Largest relative difference between the integrated and the declared angle; a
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

    @classmethod
    def from_dict(cls, d: dict) -> CubeParams:
        """Build from a mapping; an unknown key raises KeyError naming it."""
        return _strict.from_dict(cls, d)


@dataclass
class CubeResult:
    """Everything :func:`estimate_from_cube` found, for the calibration notebook."""

    calibration: SensorCalibration
    periods: pd.DataFrame  # the still pauses
    rotations: pd.DataFrame  # one row per protocol turn
    poses: pd.DataFrame  # still poses used for the sphere fit
    warnings: list = field(default_factory=list)
    protocol: tuple = THESIS_PROTOCOL


def _integrate(rec: Recording, bias: np.ndarray) -> np.ndarray:
    """Cumulative bias-free angle per axis (deg), rectangle rule on each sample's dt."""
    dt = np.diff(rec.t_s, append=rec.t_s[-1])
    return np.cumsum((rec.gyr_dps.astype(np.float64) - bias) * dt[:, None], axis=0)


def estimate_from_cube(
    recording: Recording,
    params: CubeParams | None = None,
    *,
    known: SensorCalibration | None = None,
    protocol=None,
) -> CubeResult:
    """Estimate a sensor's calibration from its cube recording (thesis 3.1).

    Parameters
    ----------
    recording : Recording
        The raw cube recording, with still pauses between the turns.
    params : CubeParams
    known : SensorCalibration, optional
        Known accelerometer values to use instead of the sphere fit (the thesis used the
        manufacturer's); its gyroscope values are ignored.
    protocol : str or sequence of Turn / (axis, angle_deg), optional
        The declared sequence of turns (:func:`~eits.calibration.protocol.parse_protocol`);
        default :data:`~eits.calibration.protocol.THESIS_PROTOCOL`.

    Returns
    -------
    CubeResult

    Raises
    ------
    CalibrationError
        A declared turn is missing, turns the wrong way, or its angle is off beyond
        ``angle_tolerance``; the message names the turn (index, axis, declared angle),
        what was measured and by how much.

    Notes
    -----
    - Gyroscope bias: duration-weighted mean of the still pauses' mean rate; spread:
      standard deviation of the pauses' means.
    - The big motions between pauses are matched in order to the declared turns by their
      dominant axis; a big motion about another axis before a turn is reported as a
      warning and left out. The first turn about an axis may go either way, later ones
      must go the way their declared sign says relative to it.
    - Gain (thesis eq. 1): ``g_i = phi_i / theta_i`` per turn, ``phi_i`` the bias-free
      rate integrated from the middle of the pause before the turn to the middle of the
      pause before the next big motion (so the hand's correction onto the face or mark
      is included and ``theta_i`` is the declared angle). The axis gain comes from ALL
      turns about it, both directions: ``g = sum_i |theta_i| g_i / sum_i |theta_i|``
      (the total integrated angle over the total turned); its spread is the standard
      deviation of the ``g_i`` (0 with a single turn, with a warning).
    - Sensitivity matrix ``G = Phi A^-1`` (see :func:`_sensitivity`); the stored gain is
      its diagonal.
    - Accelerometer: sphere fit over the still poses (``known`` overrides).
    """
    p = params or CubeParams()
    turns = parse_protocol(THESIS_PROTOCOL if protocol is None else protocol)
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

    rot, notes = _match_turns(recording, periods, bias, turns, p, src)
    gain_spread = np.zeros(3)  # the gains themselves: the diagonal of G (_sensitivity)
    for ax, axis in enumerate("xyz"):
        r = rot[rot.axis == axis]
        if len(r) > 1:
            gain_spread[ax] = r.gain.std(ddof=1)
        else:
            notes.append(f"gyroscope gain of axis {axis} from a single turn: its spread is "
                         "unknown (a protocol that turns back gives two)")
    for note in notes:
        warnings.warn(f"{src}: {note}", CalibrationWarning, stacklevel=2)

    # ------------------------------------------------------------------ accelerometer
    poses = _still_poses(recording, periods)
    n_distinct = distinct_directions(poses[["ax", "ay", "az"]].to_numpy(), p.pose_separation_deg)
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
    gyr_matrix, axes_acc, turn_axes = _sensitivity(recording, rot, periods, offset, a_gain)
    # the angle of each turn after bias AND gain (matrix) correction, about its axis
    inv = np.linalg.inv(gyr_matrix)
    rot["axis_in_acc"] = list(turn_axes)
    rot["integrated_calibrated_deg"] = [
        float(axes_acc[:, "xyz".index(r.axis)] @ (inv @ np.asarray(r.phi_dps_s)))
        for r in rot.itertuples()]
    rot["error_after_deg"] = rot["integrated_calibrated_deg"] - rot["nominal_deg"]
    rot["error_before_deg"] = rot["integrated_raw_deg"] - rot["nominal_deg"]
    raw_norm = np.linalg.norm(poses[["ax", "ay", "az"]].to_numpy(), axis=1)
    cal_norm = np.linalg.norm((poses[["ax", "ay", "az"]].to_numpy() - offset) / a_gain, axis=1)
    residuals = {
        "acc_norm_rms_mg_before": float(1000 * np.sqrt(np.mean((raw_norm - 1) ** 2))),
        "acc_norm_rms_mg_after": float(1000 * np.sqrt(np.mean((cal_norm - 1) ** 2))),
        "gyr_angle_error_deg_before": rot["error_before_deg"].round(4).tolist(),
        "gyr_angle_error_deg_after": rot["error_after_deg"].round(4).tolist(),
        "gyr_off_axis_deg": rot["off_axis_deg"].round(4).tolist(),
        "gyr_gain_per_turn": rot["gain"].round(6).tolist(),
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
                   f"phi_actual (thesis eq. 1) over all {len(rot)} turns; full sensitivity "
                   "matrix from the turns' axes seen by the accelerometer",
        acc_method=acc_method, date=_now(), source_file=recording.source, source_sha256=sha,
        residuals=residuals, notes="; ".join(notes), protocol=describe(turns),
    )
    return CubeResult(cal, periods, rot, poses, notes, turns)


def _match_turns(rec: Recording, periods: pd.DataFrame, bias: np.ndarray,
                 turns: tuple[Turn, ...], p: CubeParams, src: str):
    """Match the big motions between still pauses to the declared turns, in order.

    Returns the table of turns (one row each) and the warnings.
    """
    cum = _integrate(rec, bias)
    cum_raw = _integrate(rec, np.zeros(3))
    # the motion between consecutive pauses, integrated from the middle of one to the next
    n_gaps = len(periods) - 1
    mid = ((periods["start"].to_numpy() + periods["stop"].to_numpy()) // 2).astype(np.int64)
    ang = cum[mid[1:]] - cum[mid[:-1]]
    big = np.flatnonzero(np.linalg.norm(ang, axis=1) > p.big_rotation_deg)
    dom = np.argmax(np.abs(ang), axis=1)

    def listed(ks) -> str:
        return "[" + ", ".join(f"{'xyz'[dom[k]]} {ang[k, dom[k]]:+.0f}" for k in ks) + "]"

    rows, notes = [], []
    sense: dict[str, tuple[float, int]] = {}  # axis -> (sense, index of its first turn)
    j = 0  # index into big motions
    for r, turn in enumerate(turns):
        ax = "xyz".index(turn.axis)
        label = turn.label(r)
        j0 = j
        while j < len(big) and dom[big[j]] != ax:
            j += 1
        if j >= len(big):
            after = f"after turn {r}" if r else "in the recording"
            seen = (f"the big rotations between still pauses {after} (dominant axis, deg) "
                    f"are {listed(big[j0:])}, none about {turn.axis}" if j0 < len(big) else
                    f"there is no big rotation between still pauses {after}")
            raise CalibrationError(
                f"{src}: {label} not found: {seen}. The "
                f"declared protocol is {describe(turns)}; repeat the recording following it, "
                "or declare the protocol that was turned (cube_protocol in the registry).")
        if j > j0:
            notes.append(f"big rotation(s) {listed(big[j0:j])} before {label} are not in the "
                         "protocol and were left out")
        k = big[j]
        nxt = big[j + 1] if j + 1 < len(big) else n_gaps
        # from the middle of the pause before to the middle of the pause before the next
        # big motion: the slow start and end of a turn can pass the still test
        i0, i1 = mid[k], mid[nxt]
        phi = cum[i1] - cum[i0]
        phi_raw = cum_raw[i1] - cum_raw[i0]
        measured_sign = 1.0 if phi[ax] >= 0 else -1.0
        if turn.axis not in sense:
            sense[turn.axis] = (measured_sign * np.sign(turn.angle_deg), r)
        s, first = sense[turn.axis]
        actual = turn.angle_deg * s
        if np.sign(actual) != measured_sign:
            raise CalibrationError(
                f"{src}: {label}: measured {phi[ax]:+.1f} deg, the other way than declared "
                f"relative to {turns[first].label(first)}, which measured "
                f"{rows[first]['integrated_deg']:+.1f} deg; follow the protocol's directions "
                f"({describe(turns)}) or declare the protocol that was turned.")
        rel = phi[ax] / actual - 1
        if abs(rel) > p.angle_tolerance:
            raise CalibrationError(
                f"{src}: {label}: measured {phi[ax]:+.1f} deg, {100 * rel:+.1f} % "
                f"({phi[ax] - actual:+.1f} deg) off the declared {actual:+.0f} deg (tolerance "
                f"{100 * p.angle_tolerance:.0f} %); was the turn complete, is the gyro range "
                f"right, and is the declared protocol ({describe(turns)}) the one turned?")
        rows.append({
            "rotation": r + 1, "axis": turn.axis, "declared_deg": turn.angle_deg,
            "nominal_deg": actual, "pause_before": int(k), "pause_after": int(nxt),
            "i_start": int(i0), "i_end": int(i1),
            "t_start_s": rec.t_s[i0], "t_end_s": rec.t_s[i1], "phi_dps_s": phi,
            "integrated_deg": phi[ax], "integrated_raw_deg": phi_raw[ax],
            "off_axis_deg": float(np.linalg.norm(np.delete(phi, ax))),
            "gain": phi[ax] / actual,
        })
        j += 1
    return pd.DataFrame(rows), notes


def _turn_axis(rec: Recording, r, gb: np.ndarray, ga: np.ndarray, offset, gain) -> np.ndarray:
    """Unit axis of one turn in the accelerometer frame, pointing along +axis.

    - about the vertical (gravity within 37 deg of the axis before the turn): the
      gravity direction;
    - about a horizontal axis with gravity turned by 30 to 150 deg: gravity rotates by
      the turn, so the axis is ``-(g_before x g_after) / |...| * sign(sin theta)``;
    - otherwise (a full turn about a horizontal axis brings gravity back): the normal of
      the plane swept by the calibrated accelerometer during the turn (the smallest
      principal axis of its samples).
    """
    ax = "xyz".index(r.axis)
    ub = gb / np.linalg.norm(gb)
    c = np.cross(gb, ga)
    if abs(ub[ax]) > 0.8:
        n = gb + ga
    elif np.linalg.norm(c) >= 0.5 * np.linalg.norm(gb) * np.linalg.norm(ga):
        n = -c * np.sign(np.sin(np.radians(r.nominal_deg)))
    else:
        step = max(1, (r.i_end - r.i_start) // 5000)
        a = (rec.acc_g[r.i_start : r.i_end : step].astype(np.float64) - offset) / gain
        _, _, vt = np.linalg.svd(a - a.mean(axis=0), full_matrices=False)
        n = vt[-1]
    n = n / np.linalg.norm(n)
    return n if n[ax] >= 0 else -n


def _sensitivity(rec: Recording, rot: pd.DataFrame, periods: pd.DataFrame, offset, gain):
    """Gyroscope sensitivity matrix G (measured = G @ true) from the turns.

    Each turn's axis ``n_i`` is taken in the accelerometer frame (:func:`_turn_axis`), so a
    sensor taped a little askew on the cube changes ``A``, not the gyroscope-to-
    accelerometer alignment. With ``A = [n_x n_y n_z]`` (per axis the angle-weighted mean
    of its turns' ``n_i``) and ``Phi = [phi_x/theta_x ...]`` (per axis the integrated
    bias-free rate per unit turn, ``sum_i phi_i sign(theta_i) / sum_i |theta_i|``),
    ``G = Phi A^-1``.

    Returns
    -------
    G : ndarray (3, 3)
    A : ndarray (3, 3)
        The axes, one column per sensor axis.
    turn_axes : list of ndarray (3,)
        Each turn's axis, in the order of ``rot``.
    """
    from eits._numeric import segment_means

    acc = segment_means(rec.acc_g, periods["start"].to_numpy(np.int64),
                        periods["stop"].to_numpy(np.int64))
    acc = (acc - np.asarray(offset)) / np.asarray(gain)  # calibrated gravity of each pause
    turn_axes = [_turn_axis(rec, r, acc[r.pause_before], acc[r.pause_after], offset, gain)
                 for r in rot.itertuples()]
    cols_phi, cols_n = [], []
    for axis in "xyz":
        idx = np.flatnonzero(rot.axis.to_numpy() == axis)
        theta = rot.nominal_deg.to_numpy()[idx]
        phis = np.array([rot.phi_dps_s.iloc[i] for i in idx]) * np.sign(theta)[:, None]
        cols_phi.append(phis.sum(axis=0) / np.abs(theta).sum())
        n = (np.array([turn_axes[i] for i in idx]) * np.abs(theta)[:, None]).sum(axis=0)
        cols_n.append(n / np.linalg.norm(n))
    a = np.column_stack(cols_n)
    return np.column_stack(cols_phi) @ np.linalg.inv(a), a, turn_axes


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


def distinct_directions(a: np.ndarray, sep_deg: float, max_points: int = 2000) -> int:
    """Number of directions of the rows of ``a`` more than ``sep_deg`` apart (greedy
    clustering over at most about ``max_points`` of them, evenly spaced)."""
    u = a / np.linalg.norm(a, axis=1, keepdims=True)
    centres: list[np.ndarray] = []
    cos = np.cos(np.radians(sep_deg))
    for v in u[:: max(1, len(u) // max_points)]:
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
