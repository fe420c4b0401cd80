"""Micro-motion of a living head against the sensor's own noise floor.

A head is never still: breathing nods it by a fraction of a degree at 0.15-0.4 Hz and the
pulse moves it at the heart rate; a sensor on a pillow or a table shows only its noise. The
cue is spectral. The rate (and the accelerometer) is averaged over blocks to about 20 Hz
(block means of white noise stay white, so the noise floor stays flat), then in windows of
``window_s`` (linear trend removed, Hann taper) the periodogram summed over the three axes
(independent of the mount) is smoothed over ``smooth_bins`` bins. The statistic of a band
is its largest smoothed bin over the mean of the floor band::

    R_band = max_{f in band} P_s(f) / mean_{f in floor} P(f)

The floor band (4-8 Hz) holds no head motion of a person lying in bed, so it measures the
sensor's own noise in the same window and at the same temperature; with noise only
``R`` is about 2 (the largest of ~30 bins), and breathing of 0.02 deg at 0.25 Hz already
gives tens (its power sits in a few bins). Breathing and the pulse are narrow lines, so
a peak over the floor is what distinguishes them from noise, 1/f noise included.
Method and thresholds: docs/methods.md ("Off the head").
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np

from eits.chunks import Chunks, InMemory
from eits.io import Recording

#: Windows whose spectra are taken together (one FFT call; the streaming batch).
WINDOW_BATCH = 256


@dataclass(frozen=True)
class MicroMotionParams:
    """Parameters of :func:`micro_motion`.

    Attributes
    ----------
    rate_hz : float, default 20
        Rate the signals are averaged down to, Hz (block means; at most the sample rate).
    window_s : float, default 60
        Window of one spectrum, s (frequency resolution 1 / window_s).
    hop_s : float, default 15
        Step between windows, s (each epoch takes the window centred nearest).
    breath_hz : (float, float), default (0.1, 0.6)
        Band of breathing, Hz (6-36 breaths per minute).
    pulse_hz : (float, float), default (0.7, 2.5)
        Band of the pulse, Hz (42-150 beats per minute).
    floor_hz : (float, float), default (4, 8)
        Band of the noise floor, Hz: above breathing, the pulse and its first harmonics
        (clipped to 0.4-0.8 of the Nyquist rate of slow recordings).
    smooth_bins : int, default 3
        Bins averaged around each bin before the peak is taken (a breathing rate that
        wanders within a window spreads over a few bins).
    """

    rate_hz: float = 20.0
    window_s: float = 60.0
    hop_s: float = 15.0
    breath_hz: tuple = (0.1, 0.6)
    pulse_hz: tuple = (0.7, 2.5)
    floor_hz: tuple = (4.0, 8.0)
    smooth_bins: int = 3


def _block_means(x: np.ndarray, w: int) -> np.ndarray:
    """Means of consecutive blocks of ``w`` rows (float64), the last partial block dropped
    (one compiled pass, :func:`eits._numeric.segment_means`: no full-rate copy)."""
    from eits._numeric import segment_means

    m = len(x) // w
    start = np.arange(m, dtype=np.int64) * w
    return segment_means(x, start, start + w)


def _bands(fs_d: float, p: MicroMotionParams):
    nyq = 0.5 * fs_d
    lo, hi = p.floor_hz
    if hi > 0.8 * nyq:  # a slow recording: the floor just below its Nyquist rate
        lo, hi = 0.4 * nyq, 0.8 * nyq
    pulse = (p.pulse_hz[0], min(p.pulse_hz[1], 0.95 * lo))
    return (lo, hi), tuple(p.breath_hz), pulse


def _window_stats(x: np.ndarray, fs_d: float, n_win: int, starts: np.ndarray,
                  p: MicroMotionParams) -> np.ndarray:
    """(len(starts), 2): breathing- and pulse-band statistics of the windows of ``x``
    (n, 3) starting at ``starts``."""
    from scipy import fft  # here: a report page imports no scipy
    from scipy.ndimage import uniform_filter1d

    floor, breath, pulse = _bands(fs_d, p)
    f = np.fft.rfftfreq(n_win, 1.0 / fs_d)
    taper = np.hanning(n_win).astype(np.float32)
    u = np.linspace(-1.0, 1.0, n_win)
    basis = np.vstack([np.ones(n_win), u]).T.astype(np.float32)  # mean and linear trend
    proj = np.linalg.pinv(basis.astype(np.float64)).astype(np.float32)
    sel_floor = (f >= floor[0]) & (f <= floor[1])
    k = max(1, int(p.smooth_bins))
    out = np.full((len(starts), 2), np.nan)
    step = WINDOW_BATCH
    xs = np.ascontiguousarray(x, dtype=np.float32)
    for c0 in range(0, len(starts), step):  # windows in batches
        idx = starts[c0:c0 + step, None] + np.arange(n_win)[None, :]
        seg = xs[idx]  # (b, n_win, 3)
        seg -= basis @ (proj @ seg)  # each window's mean and linear trend removed
        seg *= taper[None, :, None]
        spec = fft.rfft(seg, axis=1, workers=2)
        power = (spec.real ** 2 + spec.imag ** 2).sum(axis=2, dtype=np.float64)  # any mount
        ref = power[:, sel_floor].mean(axis=1)
        smooth = uniform_filter1d(power, k, axis=1, mode="nearest")
        for j, (lo, hi) in enumerate((breath, pulse)):
            sel = (f >= lo) & (f <= hi)
            if sel.any() and hi > lo:
                out[c0:c0 + step, j] = smooth[:, sel].max(axis=1) / np.maximum(ref, 1e-30)
    return out


def micro_motion(t_s: np.ndarray, gyr_dps: np.ndarray | None, acc_g: np.ndarray,
                 fs_hz: float, epoch_t_s: np.ndarray,
                 params: MicroMotionParams | None = None) -> dict[str, np.ndarray]:
    """Micro-motion statistics per epoch (see the module docstring).

    Parameters
    ----------
    t_s : (n,) sample times, s; gyr_dps : (n, 3) rate, deg/s, or None (no gyroscope);
    acc_g : (n, 3) accelerometer, g; fs_hz : nominal sample rate, Hz;
    epoch_t_s : (m,) epoch start times, s (the epoch table's ``t_s``).

    Returns
    -------
    dict of (m,) float32 arrays: ``micro_gyr_breath``, ``micro_gyr_pulse`` (NaN without a
    gyroscope), ``micro_acc_breath``, ``micro_acc_pulse``: each the ratio ``R`` of its band
    in the window centred nearest the epoch's middle (NaN where no full window fits).
    :func:`micro_motion_chunks` is the same over a recording in chunks.
    """
    return _micro_motion([(0, t_s, gyr_dps, acc_g)], len(t_s), fs_hz, gyr_dps is not None,
                         epoch_t_s, params or MicroMotionParams())


def micro_motion_chunks(recording: Recording | Chunks, epoch_t_s: np.ndarray,
                        params: MicroMotionParams | None = None) -> dict[str, np.ndarray]:
    """:func:`micro_motion` of a recording or a :class:`~eits.chunks.Chunks` (what it
    returns, to the last bit): the block means of each chunk (edges on multiples of the
    block width ``w``) extend the decimated series, and each batch of windows is taken as
    soon as it is complete. Held: one chunk and about an hour of the decimated series
    (float32, 20 Hz), whatever the length of the recording."""
    p = params or MicroMotionParams()
    src = recording if isinstance(recording, Chunks) else \
        InMemory(recording, recording.n_samples)
    w = _block_width(src.fs_hz, p)

    def pieces():
        for k0, c in src.chunks(align=w):
            yield k0, c.t_s, c.gyr_dps, c.acc_g
            del c  # unmapped before the next chunk is mapped

    return _micro_motion(pieces(), src.n_samples, src.fs_hz, src.has_gyroscope, epoch_t_s, p)


def _block_width(fs_hz: float, p: MicroMotionParams) -> int:
    """Samples averaged into one sample of the decimated series (about ``rate_hz``)."""
    return max(1, int(round(fs_hz / p.rate_hz)))


def _micro_motion(pieces: Iterable[tuple], n: int, fs_hz: float, gyro: bool,
                  epoch_t_s: np.ndarray, p: MicroMotionParams) -> dict[str, np.ndarray]:
    """:func:`micro_motion` of consecutive pieces ``(k0, t_s, gyr_dps, acc_g)`` of ``n``
    samples whose starts ``k0`` are multiples of the block width.

    The windows' statistics are computed a batch of :data:`WINDOW_BATCH` windows at a
    time as soon as the pieces have brought the batch's last sample, and the decimated
    series is held only from the first window not yet computed: a chunk and a batch's
    span (about an hour at the defaults), not the whole wear (183 MB a sensor for 9 days
    at 100 Hz). The batches are those of the whole series, so the result is the same to
    the last bit."""
    w = _block_width(fs_hz, p)
    fs_d = fs_hz / w
    n_win = int(round(p.window_s * fs_d))
    hop = max(1, int(round(p.hop_s * fs_d)))
    m = len(epoch_t_s)
    names = ("micro_gyr_breath", "micro_gyr_pulse", "micro_acc_breath", "micro_acc_pulse")
    out = {k: np.full(m, np.nan, np.float32) for k in names}
    n_d = n // w
    if n_d < n_win or m == 0:
        return out
    starts = np.arange(0, n_d - n_win + 1, hop)
    mid_block = starts + n_win // 2
    centre = np.empty(len(starts))  # the windows' centres: the blocks' centres, s
    sensors = ("gyr", "acc") if gyro else ("acc",)
    stats = {s: np.full((len(starts), 2), np.nan) for s in sensors}
    # block means in float32 (what the spectra take): rows base:base + len of the series
    held = {s: np.zeros((0, 3), np.float32) for s in sensors}
    base, done = 0, 0  # first row held; windows computed

    def windows(upto: int) -> None:  # every batch whose last window ends by row ``upto``
        nonlocal base, done
        while done < len(starts):
            stop = min(done + WINDOW_BATCH, len(starts))
            if starts[stop - 1] + n_win > upto:
                break
            for s in sensors:
                stats[s][done:stop] = _window_stats(held[s], fs_d, n_win,
                                                    starts[done:stop] - base, p)
            done = stop
        keep_from = int(starts[done]) if done < len(starts) else base
        for s in sensors:
            held[s] = held[s][keep_from - base:]
        base = keep_from

    for k0, t, gyr, acc in pieces:
        b0 = k0 // w
        nb = min(len(t) // w, n_d - b0)
        if nb > 0:
            for s, x in (("gyr", gyr), ("acc", acc)):
                if s in held:
                    held[s] = np.concatenate([held[s], _block_means(x[:nb * w], w)
                                              .astype(np.float32)])
            del x
            windows(b0 + nb)
        sel = (mid_block >= b0) & (mid_block < b0 + nb)
        centre[sel] = t[(mid_block[sel] - b0) * w] + 0.5 * (w - 1) / fs_hz
        del t, gyr, acc  # a chunk's maps go before the next chunk's come
    # each epoch: the window whose centre is nearest its middle
    mid = np.asarray(epoch_t_s, np.float64) + 0.5 * (np.median(np.diff(epoch_t_s))
                                                     if m > 1 else 1.0)
    j = np.clip(np.searchsorted(centre, mid), 1, len(centre) - 1) if len(centre) > 1 else \
        np.zeros(m, np.int64)
    if len(centre) > 1:
        j = np.where(np.abs(centre[j - 1] - mid) <= np.abs(centre[j] - mid), j - 1, j)
    half = 0.5 * p.window_s
    covered = (mid >= centre[0] - half) & (mid <= centre[-1] + half)
    for s in sensors:
        for c, band in enumerate(("breath", "pulse")):
            v = stats[s][j, c].astype(np.float32)
            v[~covered] = np.nan
            out[f"micro_{s}_{band}"] = v
    return out
