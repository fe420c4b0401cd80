r"""Offline orientation: gyroscope integration with the tilt taken from the accelerometer
low-passed forward and backward in the gyroscope's inertial frame (zero phase).

The whole recording is available, so the estimator need not be causal. It follows the
structure of VQF's offline mode (Laidig & Seel 2023, sec. 3 and the ``offlineVQF`` of the
``vqf`` package) with a cheaper filter and no second pass of the real-time filter: one
compiled pass forward, one backward, and a last in-place turn about the vertical (plus
a warm-up over the first 10 tau of each segment).
Public entry: :func:`offline_orientation` with :class:`OfflineParams`; the same in chunks
of samples with the state carried, the output in memory or on disk: :func:`offline_chunked`.

Method
------
1. **Gyroscope strapdown** (forward). With ``w_k`` the drift-corrected rate (rad/s) and
   ``dt_k = t_k - t_{k-1}`` the sample's own time step,

   .. math:: q^g_k = q^g_{k-1} \otimes \exp\!\left(\tfrac12 w_k\,dt_k\right),
      \qquad \exp(\tfrac12\theta) = \left(\cos\tfrac{|\theta|}{2},
      \tfrac{\theta}{|\theta|}\sin\tfrac{|\theta|}{2}\right)                        (1)

   (exact rotation of each step; the Taylor series to 4th order below 0.01 rad).
   ``q^g`` rotates head to an *almost inertial* frame: it differs from the true
   reference only by the slowly growing effect of the residual gyro bias.

2. **Specific force in that frame.** ``a^I_k = q^g_k a_k (q^g_k)^*`` (g, not normalised).
   In an inertial frame ``a^I = g_up + \dot v / g``: the linear acceleration is the
   derivative of the velocity, so any average over an interval whose end velocities are
   equal (rest to rest, or a to-and-fro movement) is exactly gravity. A zero-phase
   low-pass of ``a^I`` therefore removes linear acceleration in proportion to
   ``|\Delta v|/(g\,\tau)``, while it follows the slow drift of the gyro frame
   (a symmetric filter reproduces a linear trend exactly).

3. **Zero-phase low-pass** (forward pass, then backward pass). Two first-order stages
   per direction, each with the per-sample gain

   .. math:: y_k = y_{k-1} + \kappa_k (x_k - y_{k-1}),\qquad
      \kappa_k = \omega_k\,(1 - e^{-dt_k/\tau_{acc}})                              (2)

   i.e. a critically damped second-order low-pass (time constant ``tau_acc_s`` per
   stage) run forward over ``a^I`` and then backward over its output. The composite
   impulse response ``K(u) = (1 + |u|/\tau)\,e^{-|u|/\tau}/(4\tau)`` is symmetric and
   positive, with unit area and peak ``K(0) = 1/(4\tau)``; its half-power frequency is
   ``\sqrt{2^{1/4} - 1}/(2\pi\tau) = 0.035`` Hz for ``\tau`` = 2 s (VQF offline's
   forward-backward Butterworth with tauAcc = 3 s: 0.060 Hz, with a steeper roll-off).
   ``\omega_k \in [0, 1]`` is the acceleration gate (below); it is 0 for samples with a
   NaN or zero accelerometer, so the filters hold their state over them.

   A linear acceleration ``a`` held for ``T`` (velocity change ``aT``) tilts the result
   by at most ``aT\,K(0) = aT/(4\tau)`` rad (0.2 g for 1 s: 1.4 deg; Madgwick with
   beta 0.033: 3.8 deg); one that returns to the starting velocity averages out.

4. **Inclination correction** (backward pass). With ``s_k`` the smoothed ``a^I`` and
   ``c`` the correction (a rotation of the gyro frame), each sample turns ``c`` by the
   shortest rotation that puts ``c s_k c^*`` on the reference z axis:

   .. math:: v = \frac{c_{k+1} s_k c_{k+1}^*}{|\cdot|},\quad
      \sigma(v) = \left(\sqrt{\tfrac{1+v_z}{2}},\ \frac{v_y}{2\sigma_w},
      -\frac{v_x}{2\sigma_w}, 0\right),\quad c_k = \sigma(v)\,c_{k+1},\quad
      q_k = c_k\,q^g_k                                                             (3)

   (VQF's ``accCorrection``, here run backwards). ``c`` stays continuous however far
   the gyro frame drifts over 24 h, and its z component (the heading it picks up along
   the way) is removed at the end by one constant turn about the reference z axis,

   .. math:: q_k \leftarrow R_z(-\psi_0)\,q_k,\qquad
      \psi_0 = 2\,\mathrm{atan2}(c_{0,z}, c_{0,w})                                 (4)

   so the first sample of each segment keeps the heading it started with: the heading
   comes from the gyroscope integration alone, the inclination from gravity alone.

Acceleration gating
-------------------
``\omega_k = 1/(1 + ((|a_k| - 1)/g_{gate})^2)`` with ``gate_g > 0``; off by default.
Gating (like Fusion's acceleration rejection) suits a causal filter, where a transient
acceleration would otherwise pull the estimate at once. Here it defeats step 2: it
removes the samples of the strongest acceleration and keeps their decelerating
counterparts of smaller norm, so the linear acceleration no longer averages out. On the
four BROAD trials gating raised the mean inclination RMSE (``gate_g`` = 0.1 g: 0.43 deg;
0.3 g: 0.32 deg; 1 g: 0.263 deg; off: 0.256 deg); on the simulated patients it changed
nothing. It helps only against *unbalanced* accelerations (a held acceleration, an
impact), which is what the option is for.

Ends of a segment
-----------------
A zero-phase filter is one-sided near the ends (Gustafsson 1996). Where gravity moves
in the gyro frame there (rotation, or an uncorrected bias), a filter started in the
steady state of a constant would be wrong by that movement during its lag of
``2 tau_acc_s`` (a bias of 0.5 deg/s: 0.7 deg in the first and 1.9 deg in the last
seconds). Both passes therefore start in the steady state of a *ramp*: the backward
stages at the end from the forward stages' own lags (``z_1 = y_2 + (y_1 - y_2)``,
``z_2 = y_2 + 2 (y_1 - y_2)``), the forward stages at the start from the stages run
backwards over the first ``10 tau_acc_s`` (``y_1 = 3 w_1 - 2 w_2``,
``y_2 = 4 w_1 - 3 w_2``); the same case is then exact to 0.011 deg everywhere.

Segments and bad samples
------------------------
Each segment of the recording (gaps) restarts the gyro frame from the tilt of the mean
accelerometer over its first ``still_s`` and the heading of the previous segment's last
sample (as :func:`eits.orientation.madgwick.madgwick_recording`); the low-pass states
start as above (from the first valid sample when the first 10 tau hold none). A sample
with a NaN gyroscope or a non-increasing time is not integrated; a sample with a NaN or
zero accelerometer has weight 0.

Memory and passes
-----------------
Only the output (N, 4) is allocated, as for Madgwick. Between the passes it holds the
forward-filtered ``a^I`` and the gate weight of each sample; the backward pass does not
need ``q^g`` stored, because it integrates the gyroscope back from the last sample (eq.
1 with ``-w``: each step is a rotation, undone exactly, so only rounding remains: 17.28
M steps of 30 deg/s rms forward and back return to the start within 6e-12 rad). Forward,
backward, and the turn of eq. 4 read the input once each. Measured on 23.4 h (16.9 M
samples) on a 2-core machine shared with other jobs
(``benchmarks/bench_orientation.py``, repeated runs): 56-78 ns/sample of CPU and 61-117
ns/sample wall-clock with the page faults of the fresh output (Madgwick: 46-58 and 46-76
in the same runs); VQF offline 760-1680 ns/sample and 4.5 GB.

In chunks (:func:`offline_chunked`) the forward pass carries the gyro orientation, both
stages and the previous sample's time from chunk to chunk; the backward pass runs over the
chunks last to first and carries the stages, the correction and the gyro orientation; the
turn of eq. 4 is a third pass. The kernels see the samples in the same order, so the result
is the whole run's to the last bit. Overlapping chunks would not do: the low-pass forgets
(5e-4 after 10 tau) but the heading, the gyroscope's integral, never does.

References
----------
D. Laidig, T. Seel, "VQF: Highly accurate IMU orientation estimation with bias estimation
and magnetic disturbance rejection", Information Fusion 91:187-204, 2023,
doi:10.1016/j.inffus.2022.10.014 (inertial-frame accelerometer low-pass, offline mode).
F. Gustafsson, "Determining the initial states in forward-backward filtering", IEEE
Transactions on Signal Processing, 1996 (zero-phase filtering and its end transients).
D. Laidig et al., "BROAD - A Benchmark for Robust Inertial Orientation Estimation",
Data 6(7):72, 2021, doi:10.3390/data6070072 (the trials it is scored on).

Size: one estimator, about half of it the documented equations and their compiled
kernels, which numba needs in one module to inline.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit

from eits import _strict
from eits._numeric import run_halves
from eits.orientation.madgwick import acc_to_q, heading_of
from eits.orientation.quaternion import qmul

# LLVM fast-math flags without the no-NaN / no-Inf assumptions, so the NaN checks stay:
# fused multiply-add, reassociation, reciprocals (2x faster kernels; results agree with
# the strict build to ~1e-12, see the tests)
_FAST = {"contract", "arcp", "nsz", "afn", "reassoc"}


@dataclass(frozen=True)
class OfflineParams:
    """Parameters of :func:`offline_orientation` (a misspelt name raises TypeError in the
    constructor and KeyError in :meth:`from_dict`).

    Attributes
    ----------
    tau_acc_s : float, default 2.0
        Time constant of each of the two first-order stages of the accelerometer low-pass
        in the inertial frame, per direction (eq. 2), s. Longer averages linear
        acceleration out better (tilt <= ``a T / (4 tau)`` for an acceleration ``a`` held
        for ``T``), shorter follows the errors of the gyro frame (scale factor,
        misalignment) sooner. 2 s puts the half-power frequency of the whole zero-phase
        filter at 0.035 Hz, about VQF's tauAcc = 3 s (0.060 Hz for its Butterworth);
        measured sensitivity (BROAD and simulated patients): flat within 0.01 deg from
        1.5 to 4 s (``benchmarks/bench_orientation.py``).
    gate_g : float, default 0.0
        Acceleration gate scale, g: weight ``1/(1 + ((|a| - 1)/gate_g)^2)``; 0 turns
        gating off (see the module docstring for why off is the default).
    still_s : float, default 0.5
        Length of the start of each segment whose mean accelerometer gives its initial
        tilt, s (as :func:`eits.orientation.madgwick.madgwick_recording`).
    """

    tau_acc_s: float = 2.0
    gate_g: float = 0.0
    still_s: float = 0.5

    def __post_init__(self):
        if not self.tau_acc_s > 0:
            raise ValueError(f"OfflineParams.tau_acc_s = {self.tau_acc_s}: must be > 0 s")
        if not self.gate_g >= 0:
            raise ValueError(f"OfflineParams.gate_g = {self.gate_g}: must be >= 0 g (0: off)")
        if not self.still_s > 0:
            raise ValueError(f"OfflineParams.still_s = {self.still_s}: must be > 0 s")

    @classmethod
    def from_dict(cls, d: dict) -> OfflineParams:
        """Build from a mapping; an unknown key raises KeyError naming it."""
        return _strict.from_dict(cls, d)


@njit(cache=True, nogil=True, inline="always", fastmath=_FAST)
def _gain(dt, tau):  # pragma: no cover - compiled
    """1 - exp(-dt/tau), by its series when small (eq. 2)."""
    x = dt / tau
    if x < 0.01:
        return x * (1.0 - 0.5 * x * (1.0 - x / 3.0))
    return 1.0 - np.exp(-x)


@njit(cache=True, nogil=True, inline="always", fastmath=_FAST)
def _weight(ax, ay, az, gate_g):  # pragma: no cover - compiled
    """Acceleration gate: 0 for a NaN or zero sample, else 1/(1 + ((|a| - 1)/gate)^2)."""
    a2 = ax * ax + ay * ay + az * az
    if not (a2 > 0.0):  # also NaN
        return 0.0
    if gate_g <= 0.0:
        return 1.0
    d = (np.sqrt(a2) - 1.0) / gate_g
    return 1.0 / (1.0 + d * d)


@njit(cache=True, nogil=True, inline="always", fastmath=_FAST)
def _step(qw, qx, qy, qz, gx, gy, gz, dt, sign):  # pragma: no cover - compiled
    """``q * exp(sign * w dt / 2)`` (eq. 1), w in rad/s; sign -1 undoes sign +1 exactly
    (the same rotation, inverted), so the backward pass re-integrates the forward one."""
    hx, hy, hz = 0.5 * sign * gx * dt, 0.5 * sign * gy * dt, 0.5 * sign * gz * dt
    h2 = hx * hx + hy * hy + hz * hz
    if h2 < 1e-4:  # |h| < 0.01 rad: 4th-order series of cos h and sin(h)/h
        c = 1.0 - 0.5 * h2 + h2 * h2 / 24.0
        s = 1.0 - h2 / 6.0 + h2 * h2 / 120.0
    else:
        h = np.sqrt(h2)
        c = np.cos(h)
        s = np.sin(h) / h
    hx *= s
    hy *= s
    hz *= s
    nw = qw * c - qx * hx - qy * hy - qz * hz
    nx = qw * hx + qx * c + qy * hz - qz * hy
    ny = qw * hy - qx * hz + qy * c + qz * hx
    nz = qw * hz + qx * hy - qy * hx + qz * c
    # renormalise by one Newton step of 1/sqrt (|q| - 1 is ~1e-16 per step)
    r = 1.5 - 0.5 * (nw * nw + nx * nx + ny * ny + nz * nz)
    return nw * r, nx * r, ny * r, nz * r


@njit(cache=True, nogil=True, fastmath=_FAST)
def _start_state(acc, gyr, t, q0, tau_acc, gate_g):  # pragma: no cover - compiled
    """Initial states of the forward stages for a signal that continued as a ramp before
    the first sample (the counterpart of the backward pass's start at the end).

    The stages are run backwards over ``q a q*`` of the first samples (as many as given,
    about 10 tau: the far start is then forgotten to 5e-4); for a ramp of slope r they
    end at sample 0 leading by ``w1 = x0 + tau r`` and ``w2 = x0 + 2 tau r``, so the
    forward stages start lagging as in their steady state: ``y1 = x0 - tau r =
    3 w1 - 2 w2``, ``y2 = x0 - 2 tau r = 4 w1 - 3 w2``. NaN if no sample is valid.
    """
    m = t.shape[0]
    d2r = np.pi / 180.0
    ai = np.empty((m, 4))
    qw, qx, qy, qz = q0[0], q0[1], q0[2], q0[3]
    for k in range(m):
        dt = t[k] - t[k - 1] if k > 0 else 0.0
        gx = gyr[k, 0] * d2r
        gy = gyr[k, 1] * d2r
        gz = gyr[k, 2] * d2r
        if dt > 0.0 and not np.isnan(gx + gy + gz):
            qw, qx, qy, qz = _step(qw, qx, qy, qz, gx, gy, gz, dt, 1.0)
        ax = np.float64(acc[k, 0])
        ay = np.float64(acc[k, 1])
        az = np.float64(acc[k, 2])
        ai[k, 3] = _weight(ax, ay, az, gate_g)
        tx = 2.0 * (qy * az - qz * ay)
        ty = 2.0 * (qz * ax - qx * az)
        tz = 2.0 * (qx * ay - qy * ax)
        ai[k, 0] = ax + qw * tx + (qy * tz - qz * ty)
        ai[k, 1] = ay + qw * ty + (qz * tx - qx * tz)
        ai[k, 2] = az + qw * tz + (qx * ty - qy * tx)
    res = np.full(6, np.nan)
    started = False
    w1 = np.zeros(3)
    w2 = np.zeros(3)
    for k in range(m - 1, -1, -1):
        if not ai[k, 3] > 0.0:
            continue
        if not started:
            for i in range(3):
                w1[i] = w2[i] = ai[k, i]
            started = True
            continue
        dt = t[k + 1] - t[k] if k < m - 1 else 0.0
        if dt > 0.0:
            kb = ai[k, 3] * _gain(dt, tau_acc)
            for i in range(3):
                w1[i] += kb * (ai[k, i] - w1[i])
                w2[i] += kb * (w1[i] - w2[i])
    if started:
        for i in range(3):
            res[i] = 3.0 * w1[i] - 2.0 * w2[i]
            res[3 + i] = 4.0 * w1[i] - 3.0 * w2[i]
    return res


@njit(cache=True, nogil=True, fastmath=_FAST)
def _forward(acc, gyr, t, t_prev, state, tau_acc, gate_g, out):  # pragma: no cover - compiled
    """Eq. 1 and the forward low-pass (eq. 2) of ``q a q*``: ``out[k] = (y_k, weight_k)``.

    ``state`` (10,), carried from chunk to chunk and updated in place: the gyro-frame
    orientation after the sample before ``t[0]`` (4) and the two stages ``y1``, ``y2``
    (3 each; from :func:`_start_state` at a segment's start; NaN: start in steady state on
    the first valid sample). ``t_prev``: the time of the sample before ``t[0]`` (NaN at a
    segment's start: its first sample is not integrated).
    """
    qw, qx, qy, qz = state[0], state[1], state[2], state[3]
    d2r = np.pi / 180.0
    n = t.shape[0]
    started = not np.isnan(state[4])
    y1x, y1y, y1z, y2x, y2y, y2z = state[4], state[5], state[6], state[7], state[8], state[9]
    for k in range(n):
        dt = t[k] - (t[k - 1] if k > 0 else t_prev)
        gx = gyr[k, 0] * d2r
        gy = gyr[k, 1] * d2r
        gz = gyr[k, 2] * d2r
        if dt > 0.0 and not np.isnan(gx + gy + gz):
            qw, qx, qy, qz = _step(qw, qx, qy, qz, gx, gy, gz, dt, 1.0)
        ax = np.float64(acc[k, 0])
        ay = np.float64(acc[k, 1])
        az = np.float64(acc[k, 2])
        w = _weight(ax, ay, az, gate_g)
        if w > 0.0:
            # a in the inertial frame: a + qw t + u x t, t = 2 u x a, u = (qx, qy, qz)
            tx = 2.0 * (qy * az - qz * ay)
            ty = 2.0 * (qz * ax - qx * az)
            tz = 2.0 * (qx * ay - qy * ax)
            rx = ax + qw * tx + (qy * tz - qz * ty)
            ry = ay + qw * ty + (qz * tx - qx * tz)
            rz = az + qw * tz + (qx * ty - qy * tx)
            if not started:  # the filter starts in steady state on the first valid sample
                y1x = y2x = rx
                y1y = y2y = ry
                y1z = y2z = rz
                started = True
            elif dt > 0.0:
                ka = w * _gain(dt, tau_acc)
                y1x += ka * (rx - y1x)
                y1y += ka * (ry - y1y)
                y1z += ka * (rz - y1z)
                y2x += ka * (y1x - y2x)
                y2y += ka * (y1y - y2y)
                y2z += ka * (y1z - y2z)
        out[k, 0], out[k, 1], out[k, 2], out[k, 3] = y2x, y2y, y2z, w
    state[0], state[1], state[2], state[3] = qw, qx, qy, qz
    state[4], state[5], state[6], state[7], state[8], state[9] = y1x, y1y, y1z, y2x, y2y, y2z


@njit(cache=True, nogil=True, fastmath=_FAST)
def _end_state(fstate, y_last):  # pragma: no cover - compiled
    """The backward pass's state (14,) at a segment's last sample from the forward state
    there and that sample's stored ``y_2``: the gyro orientation (4), the stages ``z1``,
    ``z2`` (3 each) in the steady state of a ramp continuing past the end (the forward
    stages lag by tau r and 2 tau r, the backward ones lead by as much, so
    ``z1 = y2 + (y1 - y2)``, ``z2 = y2 + 2 (y1 - y2)``: the unlagged signal at the end),
    and the correction ``c`` (4, identity)."""
    st = np.zeros(14)
    for i in range(4):
        st[i] = fstate[i]
    for i in range(3):
        lag = fstate[4 + i] - fstate[7 + i]
        st[4 + i] = np.float64(y_last[i]) + lag
        st[7 + i] = st[4 + i] + lag
    st[10] = 1.0
    return st


@njit(cache=True, nogil=True, fastmath=_FAST)
def _backward(gyr, t, t_prev, t_next, state, tau_acc, out):  # pragma: no cover - compiled
    """Backward low-pass (eq. 2) of the forward output in ``out``, the inclination
    correction (eq. 3), and the gyro orientation integrated back: ``out[k] = c_k q_k``.

    ``state`` (14,), carried from chunk to chunk (the chunks taken last to first) and
    updated in place: the gyro orientation at the last sample of the chunk (4), the stages
    ``z1``, ``z2`` (3 each) and the correction ``c`` (4), from :func:`_end_state` at a
    segment's end. ``t_prev`` / ``t_next``: the times of the samples before ``t[0]`` and
    after ``t[-1]`` (NaN at a segment's start / end). After the segment's first chunk,
    ``state[10:14]`` is the correction at its first sample (eq. 4).
    """
    n = t.shape[0]
    d2r = np.pi / 180.0
    qw, qx, qy, qz = state[0], state[1], state[2], state[3]
    z1x, z1y, z1z, z2x, z2y, z2z = state[4], state[5], state[6], state[7], state[8], state[9]
    cw, cx, cy, cz = state[10], state[11], state[12], state[13]
    for k in range(n - 1, -1, -1):
        dt = (t[k + 1] if k < n - 1 else t_next) - t[k]
        w = np.float64(out[k, 3])
        if w > 0.0 and dt > 0.0:
            kb = w * _gain(dt, tau_acc)
            z1x += kb * (out[k, 0] - z1x)
            z1y += kb * (out[k, 1] - z1y)
            z1z += kb * (out[k, 2] - z1z)
            z2x += kb * (z1x - z2x)
            z2y += kb * (z1y - z2y)
            z2z += kb * (z1z - z2z)
        # v = c s c*: the smoothed gravity direction after the correction so far
        tx = 2.0 * (cy * z2z - cz * z2y)
        ty = 2.0 * (cz * z2x - cx * z2z)
        tz = 2.0 * (cx * z2y - cy * z2x)
        vx = z2x + cw * tx + (cy * tz - cz * ty)
        vy = z2y + cw * ty + (cz * tx - cx * tz)
        vz = z2z + cw * tz + (cx * ty - cy * tx)
        # c <- sigma c, sigma the shortest rotation taking v onto z (eq. 3), here as
        # (|v| + v_z, v_y, -v_x, 0) / (2 |v|): |v| = |s| does not depend on c, and the norm
        # of this sigma, cos(angle / 2), differs from 1 by ~1e-11 (steps of ~1e-5 rad),
        # which the Newton step on c removes; no square root waits for the previous c
        nv2 = z2x * z2x + z2y * z2y + z2z * z2z
        nv = np.sqrt(nv2)
        sw = nv + vz
        if sw > 0.2 * nv:  # within 160 deg of z
            f = 0.5 / nv
            sw, sx, sy = sw * f, vy * f, -vx * f
            if sw < 0.9999:  # more than 1.6 deg: normalise exactly (the first sample)
                f = 1.0 / np.sqrt(sw * sw + sx * sx + sy * sy)
                sw, sx, sy = sw * f, sx * f, sy * f
        elif sw > 1e-12 * nv:
            sx, sy = vy, -vx
            f = 1.0 / np.sqrt(sw * sw + sx * sx + sy * sy)
            sw, sx, sy = sw * f, sx * f, sy * f
        elif nv > 0.0:  # v within 1e-4 deg of -z: half a turn about x
            sw, sx, sy = 0.0, 1.0, 0.0
        else:
            sw, sx, sy = 1.0, 0.0, 0.0
        nw = sw * cw - sx * cx - sy * cy
        nx = sw * cx + sx * cw + sy * cz
        ny = sw * cy - sx * cz + sy * cw
        nz = sw * cz + sx * cy - sy * cx
        r = 1.5 - 0.5 * (nw * nw + nx * nx + ny * ny + nz * nz)  # Newton step to |c| = 1
        cw, cx, cy, cz = nw * r, nx * r, ny * r, nz * r
        out[k, 0] = cw * qw - cx * qx - cy * qy - cz * qz
        out[k, 1] = cw * qx + cx * qw + cy * qz - cz * qy
        out[k, 2] = cw * qy - cx * qz + cy * qw + cz * qx
        out[k, 3] = cw * qz + cx * qy - cy * qx + cz * qw
        # the gyro orientation of sample k - 1: undo sample k's step
        dtk = t[k] - (t[k - 1] if k > 0 else t_prev)
        gx = gyr[k, 0] * d2r
        gy = gyr[k, 1] * d2r
        gz = gyr[k, 2] * d2r
        if dtk > 0.0 and not np.isnan(gx + gy + gz):
            qw, qx, qy, qz = _step(qw, qx, qy, qz, gx, gy, gz, dtk, -1.0)
    state[0], state[1], state[2], state[3] = qw, qx, qy, qz
    state[4], state[5], state[6], state[7], state[8], state[9] = z1x, z1y, z1z, z2x, z2y, z2z
    state[10], state[11], state[12], state[13] = cw, cx, cy, cz


@njit(cache=True, nogil=True, fastmath=_FAST)
def _turn_heading(out, cw, sw, k0, k1):  # pragma: no cover - compiled
    """``out[k0:k1] <- (cw, 0, 0, sw) * out[k0:k1]`` (eq. 4; a product of unit
    quaternions, each sample on its own: two threads may take two ranges)."""
    for k in range(k0, k1):
        qw, qx, qy, qz = out[k, 0], out[k, 1], out[k, 2], out[k, 3]
        out[k, 0] = cw * qw - sw * qz
        out[k, 1] = cw * qx - sw * qy
        out[k, 2] = cw * qy + sw * qx
        out[k, 3] = cw * qz + sw * qw


def offline_orientation(acc_g, gyr_dps, t_s, segments=None, params: OfflineParams | None = None,
                        out_dtype=np.float32, *, q0: np.ndarray | None = None) -> np.ndarray:
    """Head (or sensor) orientation from the whole recording, forward and backward.

    Parameters
    ----------
    acc_g : ndarray (N, 3)
        Calibrated accelerometer, g (its magnitude matters for the gate only).
    gyr_dps : ndarray (N, 3)
        Gyroscope, deg/s, drift-corrected (the estimator removes no bias itself).
    t_s : ndarray (N,)
        Sample times, s; each sample uses its own time step.
    segments : DataFrame, optional
        ``start``, ``stop`` sample indices of the continuous segments
        (:attr:`eits.io.Recording.segments`); default one segment.
    params : OfflineParams, optional
    out_dtype : dtype, default float32
    q0 : ndarray (4,), optional
        Initial orientation of the first segment (default: the tilt of its first
        ``still_s`` of accelerometer, zero heading).

    Returns
    -------
    ndarray (N, 4)
        Scalar-first quaternions, head to reference (reference z up), the convention of
        :func:`eits.orientation.madgwick.madgwick_recording`.
    """
    acc = np.ascontiguousarray(acc_g)
    gyr = np.ascontiguousarray(gyr_dps)
    t = np.ascontiguousarray(t_s, dtype=np.float64)
    n = t.shape[0]
    if acc.shape != (n, 3) or gyr.shape != (n, 3):
        raise ValueError(f"acc {acc.shape}, gyr {gyr.shape} and t ({n},) do not match")
    out = np.empty((n, 4), dtype=out_dtype)
    offline_chunked(lambda k0, k1: (acc[k0:k1], gyr[k0:k1], t[k0:k1]), n, out, segments,
                    params, q0=q0)
    return out


def offline_chunked(read, n: int, out, segments=None, params: OfflineParams | None = None, *,
                    chunk_samples: int | None = None, q0: np.ndarray | None = None) -> None:
    """:func:`offline_orientation` over chunks of samples, with its state carried: the
    same result, in bounded memory.

    Each segment is run forward chunk by chunk (the gyro orientation and the two stages
    carried from one chunk to the next), then backward over the chunks from the last to
    the first (the stages, the correction and the gyro orientation carried), then turned
    (eq. 4). Between the passes ``out`` holds the forward output of every sample
    (``y_2`` and the weight), as in the whole-recording run. The kernels are the same and
    take the samples in the same order, so the result does not depend on the chunks:
    equal to the whole-recording run to the last bit in the tests (which allow 1e-6).

    Parameters
    ----------
    read : callable
        ``read(k0, k1) -> (acc_g, gyr_dps, t_s)`` of samples ``k0:k1`` (each chunk is read
        twice: forward and backward).
    n : int
        Number of samples.
    out : ndarray (n, 4), or :class:`eits.ondisk.NpyFile` / :class:`eits.ondisk.InMemory`
        Written with the orientation (an ``NpyFile`` keeps it on disk: one window of
        ``chunk_samples`` rows in memory at a time).
    segments, params, q0 : as :func:`offline_orientation`
    chunk_samples : int, optional
        Samples per chunk (default: each segment whole).
    """
    from eits.ondisk import chunk_bounds, windowed

    p = params or OfflineParams()
    if not isinstance(p, OfflineParams):
        raise TypeError(f"params must be OfflineParams, not {type(p).__name__}")
    out = windowed(out)
    if n == 0:
        return
    if segments is None:
        starts, stops = [0], [n]
    else:
        starts, stops = segments["start"], segments["stop"]
    t_head = np.ascontiguousarray(read(0, min(n, 2000))[2], dtype=np.float64)
    fs = 1.0 / np.median(np.diff(t_head)) if n > 1 else 1.0
    m = max(1, int(round(p.still_s * fs)))
    tau, gate = float(p.tau_acc_s), float(p.gate_g)
    prev = None
    for s0, s1 in zip(starts, stops, strict=True):
        s0, s1 = int(s0), int(s1)
        if not 0 <= s0 < s1 <= n:
            raise ValueError(f"segment [{s0}, {s1}) is empty or outside the {n} samples")
        a0 = np.nanmean(np.asarray(read(s0, min(s1, s0 + m))[0], np.float64), axis=0)
        tilt = acc_to_q(a0) if np.all(np.isfinite(a0)) and np.linalg.norm(a0) > 0 else \
            np.array([1.0, 0.0, 0.0, 0.0])
        if prev is None:
            start = tilt if q0 is None else np.asarray(q0, np.float64) / np.linalg.norm(q0)
        else:
            yaw = heading_of(prev.astype(np.float64))
            start = qmul(np.array([np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2)]), tilt)
        _segment(read, out, chunk_bounds(s0, s1, chunk_samples), start, tau, gate, fs)
        with out.window(s1 - 1, s1, writable=False) as last:
            prev = np.array(last[0])


def _contiguous(x, dtype=None) -> np.ndarray:
    return np.ascontiguousarray(x, dtype=dtype)


def _segment(read, out, chunks: list, start: np.ndarray, tau: float, gate: float,
             fs: float) -> None:
    """One segment of :func:`offline_chunked`, over its ``chunks`` ((k0, k1) in order)."""
    s0, s1 = chunks[0][0], chunks[-1][1]
    m_start = min(s1 - s0, int(10 * tau * fs) + 2)
    a, g, tt = read(s0, s0 + m_start)
    state = np.empty(10)
    state[:4] = start
    state[4:] = _start_state(_contiguous(a), _contiguous(g), _contiguous(tt, np.float64),
                             start, tau, gate)
    ends = []  # the time of each chunk's last sample: the backward pass's t_prev
    t_prev = np.nan
    for k0, k1 in chunks:
        a, g, tt = read(k0, k1)
        tt = _contiguous(tt, np.float64)
        with out.window(k0, k1) as o:
            _forward(_contiguous(a), _contiguous(g), tt, t_prev, state, tau, gate, o)
        t_prev = tt[-1]
        ends.append(t_prev)
    with out.window(s1 - 1, s1, writable=False) as last:
        back = _end_state(state, np.array(last[0], np.float64))
    t_next = np.nan
    for i in range(len(chunks) - 1, -1, -1):
        k0, k1 = chunks[i]
        _, g, tt = read(k0, k1)
        tt = _contiguous(tt, np.float64)
        with out.window(k0, k1) as o:
            _backward(_contiguous(g), tt, ends[i - 1] if i else np.nan, t_next, back, tau, o)
        t_next = tt[0]
    # eq. 4: remove the heading the correction picked up, so sample s0 keeps its heading
    angle = -2.0 * np.arctan2(back[13], back[10])
    for k0, k1 in chunks:
        with out.window(k0, k1) as o:
            turn_heading(o, angle)


def turn_heading(q: np.ndarray, angle_rad: float) -> np.ndarray:
    """``q <- R_z(angle) q`` in place: the reference frame turned about its vertical, so the
    heading of every sample (the twist ``2 atan2(q_z, q_w)``) grows by ``angle_rad``
    exactly (eq. 4; compiled, two halves on two cores). Returns ``q``."""
    half = 0.5 * float(angle_rad)
    cw, sw = np.cos(half), np.sin(half)
    run_halves(lambda k0, k1: _turn_heading(q, cw, sw, k0, k1), len(q))
    return q
