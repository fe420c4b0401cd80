"""VQF and x-io Fusion run on the same input, returning quaternions in our convention.

Both return scalar-first quaternions rotating body coordinates into a z-up reference
frame, like :func:`eits.orientation.madgwick`; the heading origin is each filter's own
(all three start with zero heading when the first sample is level). Rates are taken from
the data (the effective rate of the recording), never the nominal rate.

Both are causal filters whose object carries its state from one sample to the next, so
:func:`vqf_chunked` and :func:`fusion_chunked` run them over a recording a chunk at a
time (``read(k0, k1)``, as :func:`eits.orientation.offline.offline_chunked` reads) into
an ``(N, 4)`` array or :class:`eits.ondisk.NpyFile`: the same quaternions as one call on
the whole arrays (:func:`fusion_orientation` is one chunk; :func:`vqf_orientation` one
``updateBatch`` call, without a copy). VQF's offline (forward-backward) batch needs the
whole arrays.
"""

from __future__ import annotations

import numpy as np

from eits.ondisk import chunk_bounds, windowed

G_MS2 = 9.80665
DEG = np.pi / 180.0


def _fs(t_s: np.ndarray) -> float:
    span = float(t_s[-1] - t_s[0])
    return (len(t_s) - 1) / span if span > 0 else 1.0


def _whole(acc_g, gyr_dps, t_s):
    """``read(k0, k1)`` of whole arrays."""
    return lambda k0, k1: (acc_g[k0:k1], gyr_dps[k0:k1], t_s[k0:k1])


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

    gyr, acc = _vqf_units(acc_g, gyr_dps)
    if offline:
        out = vqf.offlineVQF(gyr, acc, None, 1.0 / _fs(t_s), params or None)
    else:
        out = vqf.VQF(1.0 / _fs(t_s), **params).updateBatch(gyr, acc)
    return np.asarray(out["quat6D"], dtype=np.float64)


def _vqf_units(acc_g, gyr_dps) -> tuple[np.ndarray, np.ndarray]:
    """VQF's units: rad/s and m/s^2, float64, C order."""
    return (np.ascontiguousarray(np.asarray(gyr_dps, np.float64) * DEG),
            np.ascontiguousarray(np.asarray(acc_g, np.float64) * G_MS2))


def vqf_chunked(read, n: int, out, fs_hz: float, chunk_samples: int | None = None,
                **params) -> None:
    """The causal VQF (``VQF.updateBatch``) over chunks of samples into ``out`` ((n, 4)
    array or :class:`eits.ondisk.NpyFile`, float64 for the whole call's values): one
    filter object carries its state across the chunks, so the result is
    :func:`vqf_orientation`'s (one call). ``fs_hz``: the recording's effective rate
    (:func:`_fs` of all its times)."""
    import vqf

    f = vqf.VQF(1.0 / fs_hz, **params)
    out = windowed(out)
    for k0, k1 in chunk_bounds(0, n, chunk_samples):
        acc, gyr, _ = read(k0, k1)
        q = f.updateBatch(*_vqf_units(acc, gyr))["quat6D"]
        with out.window(k0, k1) as o:
            o[...] = q


def fusion_orientation(acc_g, gyr_dps, t_s, *, gain: float = 0.5,
                       offset_correction: bool = True) -> np.ndarray:
    """x-io Fusion AHRS (Madgwick's revised algorithm), per-sample loop in Python.

    ``gain`` is Fusion's proportional gain (0.5 by default), not Madgwick's beta. With
    ``offset_correction`` the gyroscope passes through Fusion's bias (offset) tracker
    first. Each update uses the sample's own time step.
    """
    q = np.empty((len(t_s), 4))
    fusion_chunked(_whole(acc_g, gyr_dps, t_s), len(t_s), q, _fs(t_s), gain=gain,
                   offset_correction=offset_correction)
    return q


def fusion_chunked(read, n: int, out, fs_hz: float, chunk_samples: int | None = None, *,
                   gain: float = 0.5, offset_correction: bool = True) -> None:
    """:func:`fusion_orientation` over chunks of samples into ``out`` (as
    :func:`vqf_chunked`): the filter and bias tracker objects carry their state, and the
    first time step of a chunk is from the previous chunk's last sample."""
    import imufusion

    fs = fs_hz
    ahrs = imufusion.Ahrs()
    ahrs.set_settings(imufusion.AhrsSettings(sample_rate=fs, convention=imufusion.CONVENTION_ENU,
                                             gain=gain, gyroscope_range=2000.0,
                                             acceleration_rejection=10.0,
                                             magnetic_rejection=0.0,
                                             rejection_timeout=int(5 * fs)))
    bias = imufusion.Bias()
    bias.set_settings(imufusion.BiasSettings(sample_rate=fs, stationary_threshold=3.0,
                                             stationary_period=3.0))
    out = windowed(out)
    t_prev = None
    for k0, k1 in chunk_bounds(0, n, chunk_samples):
        acc, gyr, t_s = read(k0, k1)
        acc, gyr = np.asarray(acc, np.float64), np.asarray(gyr, np.float64)
        dts = np.diff(t_s, prepend=t_s[0] - 1.0 / fs if t_prev is None else t_prev)
        t_prev = t_s[-1]
        with out.window(k0, k1) as q:
            for k in range(k1 - k0):  # Fusion has no batch API: a loop, as users write it
                g = bias.update(gyr[k]) if offset_correction else gyr[k]
                ahrs.set_sample_period(float(dts[k]) if dts[k] > 0 else 1.0 / fs)
                ahrs.update_no_magnetometer(g, acc[k])
                q[k] = ahrs.get_quaternion()


def madgwick_chunked(read, n: int, out, segments=None, beta: float = 0.033,
                     chunk_samples: int | None = None, *, still_s: float = 0.5) -> None:
    """:func:`eits.orientation.madgwick.madgwick_recording` over chunks of samples into
    ``out`` ((n, 4) float32 array or :class:`eits.ondisk.NpyFile`): each segment starts
    as there (the tilt of its first ``still_s``, the heading the filter had at the end of
    the previous segment); inside a segment each chunk is run from the previous chunk's
    last sample with the filter's float64 state (the kernel keeps its first row as the
    start), so every update is the whole run's, to the last bit."""
    from eits.orientation.madgwick import _madgwick_kernel, acc_to_q, heading_of
    from eits.orientation.quaternion import qmul

    out = windowed(out)
    starts, stops = ([0], [n]) if segments is None else (segments["start"], segments["stop"])
    t_head = np.asarray(read(0, min(n, 2000))[2], np.float64)
    fs = 1.0 / np.median(np.diff(t_head)) if n > 1 else 1.0
    m = max(1, int(round(still_s * fs)))
    prev = None
    for s0, s1 in zip(starts, stops, strict=True):
        s0, s1 = int(s0), int(s1)
        a0 = np.nanmean(np.asarray(read(s0, min(s1, s0 + m))[0], np.float64), axis=0)
        q = acc_to_q(a0) if np.all(np.isfinite(a0)) and np.linalg.norm(a0) > 0 else \
            np.array([1.0, 0.0, 0.0, 0.0])
        if prev is not None:  # the heading of the previous segment's end
            yaw = heading_of(prev.astype(np.float64))
            q = qmul(np.array([np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2)]), q)
        q = q / np.linalg.norm(q)  # (as madgwick normalises its start)
        for k0, k1 in chunk_bounds(s0, s1, chunk_samples):
            first = k0 == s0  # else from the previous chunk's last sample and state
            acc, gyr, t = read(k0 if first else k0 - 1, k1)
            buf = np.empty((len(t), 4))
            _madgwick_kernel(np.ascontiguousarray(acc), np.ascontiguousarray(gyr),
                             np.ascontiguousarray(t, np.float64), float(beta), q, buf, False)
            q = buf[-1].copy()
            with out.window(k0, k1) as o:
                o[...] = buf if first else buf[1:]
        with out.window(s1 - 1, s1, writable=False) as last:
            prev = np.array(last[0])
