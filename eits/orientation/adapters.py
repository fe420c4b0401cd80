"""VQF and x-io Fusion run on the same input, returning quaternions in our convention.

Both return scalar-first quaternions rotating body coordinates into a z-up reference
frame, like :func:`eits.orientation.madgwick`; the heading origin is each filter's own
(all three start with zero heading when the first sample is level). Rates are taken from
the data (the effective rate of the recording), never the nominal rate.
"""

from __future__ import annotations

import numpy as np

G_MS2 = 9.80665
DEG = np.pi / 180.0


def _fs(t_s: np.ndarray) -> float:
    span = float(t_s[-1] - t_s[0])
    return (len(t_s) - 1) / span if span > 0 else 1.0


def vqf_orientation(acc_g, gyr_dps, t_s, *, offline: bool = False, **params) -> np.ndarray:
    """VQF 6D (Laidig & Seel 2023) with its rest detection and bias estimation.

    Parameters
    ----------
    offline : bool
        ``vqf.offlineVQF`` (forward-backward, best accuracy) instead of the C++
        ``VQF.updateBatch`` (causal).
    params : VQF parameters (e.g. ``tauAcc=3.0``); an unknown one raises.
    """
    import vqf

    gyr = np.ascontiguousarray(np.asarray(gyr_dps, np.float64) * DEG)
    acc = np.ascontiguousarray(np.asarray(acc_g, np.float64) * G_MS2)
    ts = 1.0 / _fs(t_s)
    if offline:
        out = vqf.offlineVQF(gyr, acc, None, ts, params or None)
    else:
        f = vqf.VQF(ts, **params)
        out = f.updateBatch(gyr, acc)
    return np.asarray(out["quat6D"], dtype=np.float64)


def fusion_orientation(acc_g, gyr_dps, t_s, *, gain: float = 0.5,
                       offset_correction: bool = True) -> np.ndarray:
    """x-io Fusion AHRS (Madgwick's revised algorithm), per-sample loop in Python.

    ``gain`` is Fusion's proportional gain (0.5 by default), not Madgwick's beta. With
    ``offset_correction`` the gyroscope passes through Fusion's bias (offset) tracker
    first. Each update uses the sample's own time step.
    """
    import imufusion

    fs = _fs(t_s)
    acc = np.asarray(acc_g, np.float64)
    gyr = np.asarray(gyr_dps, np.float64)
    ahrs = imufusion.Ahrs()
    ahrs.set_settings(imufusion.AhrsSettings(sample_rate=fs, convention=imufusion.CONVENTION_ENU,
                                             gain=gain, gyroscope_range=2000.0,
                                             acceleration_rejection=10.0,
                                             magnetic_rejection=0.0,
                                             rejection_timeout=int(5 * fs)))
    bias = imufusion.Bias()
    bias.set_settings(imufusion.BiasSettings(sample_rate=fs, stationary_threshold=3.0,
                                             stationary_period=3.0))
    dts = np.diff(t_s, prepend=t_s[0] - 1.0 / fs)
    q = np.empty((len(t_s), 4))
    for k in range(len(t_s)):  # Fusion has no batch API: a loop, as its users write it
        g = bias.update(gyr[k]) if offset_correction else gyr[k]
        ahrs.set_sample_period(float(dts[k]) if dts[k] > 0 else 1.0 / fs)
        ahrs.update_no_magnetometer(g, acc[k])
        q[k] = ahrs.get_quaternion()
    return q
