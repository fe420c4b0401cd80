"""Physiological micro-motion of a living head: breathing and the pulse.

A head taped with a sensor is never perfectly still: breathing nods it by a fraction of a
degree at 0.15-0.4 Hz, and the pulse moves it too (the ballistocardiographic head motion
that Balakrishnan et al., CVPR 2013, detect in video). A sensor on a pillow or a table shows
neither. The simulator adds this motion to every sample the sensor is on the head
(:func:`eits.simulate.scene._render`), as a small rotation in head coordinates::

    r(t) = A_b(t) sin(phi_b(t)) n_b  +  A_p p(phi_p(t)) n_p

with ``phi = 2 pi integral f(t) dt``: a breathing rate and amplitude that wander slowly by
``variability`` (a few sinusoids of periods 1-10 min, so a 60 s window holds a line a few
bins wide, not a pure tone), ``n_b`` mostly about the ears (the nod), and a pulse wave ``p``
with its first harmonic. Ranges (issue 26 and docs DOMAIN.md): breathing 0.15-0.4 Hz at
0.02-0.3 deg; the pulse at 50-100 beats per minute with a tenth of the breathing amplitude
(an assumption: no head-pulse amplitude was measured here). The motion is closed-form in
``t`` (no state), so chunks of samples are independent.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

DEG = math.pi / 180.0
#: Periods of the slow wander of breathing rate and depth, s.
_WANDER_S = (67.0, 173.0, 431.0)


@dataclass(frozen=True)
class Physiology:
    """Breathing and pulse of one simulated patient (see the module docstring).

    Attributes
    ----------
    breath_amp_deg : peak nod of a breath, deg (0.02-0.3).
    breath_hz : mean breathing rate, Hz (0.15-0.4).
    pulse_amp_deg : peak rotation of the pulse wave, deg.
    pulse_hz : mean heart rate, Hz (0.8-1.7).
    variability : relative slow wander of rates and amplitudes (0.1).
    seed : phases, axes and wander.
    """

    breath_amp_deg: float = 0.1
    breath_hz: float = 0.25
    pulse_amp_deg: float = 0.01
    pulse_hz: float = 1.1
    variability: float = 0.1
    seed: int = 0

    @classmethod
    def draw(cls, rng: np.random.Generator, **fixed) -> Physiology:
        """A patient drawn from the ranges above (log-uniform amplitude), ``fixed`` kept."""
        amp = float(np.exp(rng.uniform(np.log(0.02), np.log(0.3))))
        d = dict(breath_amp_deg=amp, breath_hz=float(rng.uniform(0.15, 0.4)),
                 pulse_amp_deg=0.1 * amp, pulse_hz=float(rng.uniform(50, 100) / 60.0),
                 seed=int(rng.integers(2**31)))
        d.update(fixed)
        if "breath_amp_deg" in fixed and "pulse_amp_deg" not in fixed:
            d["pulse_amp_deg"] = 0.1 * d["breath_amp_deg"]
        return cls(**d)

    def check(self) -> None:
        """Raise ValueError naming a field that cannot be simulated."""
        for name in ("breath_amp_deg", "breath_hz", "pulse_amp_deg", "pulse_hz", "variability"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
                raise ValueError(f"Physiology.{name} = {v!r}: must be a finite number >= 0")
        if self.variability >= 0.5:
            raise ValueError(f"Physiology.variability = {self.variability!r}: must be < 0.5")

    def _parts(self):
        g = np.random.default_rng(self.seed)
        n_b = np.array([1.0, *(0.25 * g.normal(size=2))])
        n_p = g.normal(size=3) + np.array([0.0, 0.0, 0.5])
        wander = g.uniform(0, 2 * np.pi, (4, len(_WANDER_S)))
        w = g.uniform(0.5, 1.0, (4, len(_WANDER_S)))
        w /= w.sum(axis=1, keepdims=True)
        return (n_b / np.linalg.norm(n_b), n_p / np.linalg.norm(n_p), wander, w,
                g.uniform(0, 2 * np.pi, 2))

    def rotation(self, t_s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Rotation vector (rad) and its rate (rad/s) in head coordinates at times ``t_s``
        (s), each (n, 3). The slow wander is evaluated on a 0.5 s grid and interpolated
        linearly (its periods are minutes); the waves themselves per sample (compiled)."""
        t = np.asarray(t_s, np.float64)
        n_b, n_p, ph, wt, ph0 = self._parts()
        r = np.zeros((t.size, 3))
        dr = np.zeros((t.size, 3))
        if not t.size:
            return r, dr
        g0 = float(np.floor(t.min() * 2) / 2)
        grid = np.arange(g0, t.max() + 1.0, 0.5)
        periods = np.asarray(_WANDER_S)
        arg = 2 * np.pi * grid[:, None, None] / periods + ph[None]  # (grid, 4, wander)
        w = np.empty((grid.size, 4, 3))  # s, ds/dt, integral of s
        w[..., 0] = np.einsum("gkw,kw->gk", np.sin(arg), wt)
        w[..., 1] = np.einsum("gkw,kw->gk", np.cos(arg) * (2 * np.pi / periods), wt)
        w[..., 2] = np.einsum("gkw,kw->gk", -np.cos(arg) * periods / (2 * np.pi), wt)
        waves = np.array([[self.breath_amp_deg * DEG, self.breath_hz, ph0[0], 0.0],
                          [self.pulse_amp_deg * DEG, self.pulse_hz, ph0[1], 0.5]])
        _waves(t, g0, 0.5, w, waves, np.vstack([n_b, n_p]), float(self.variability), r, dr)
        return r, dr


@njit(cache=True)
def _waves(t, g0, dg, w, waves, axes, v, r, dr):  # pragma: no cover - compiled
    """Add each wave ``a (1 + v s_a) (sin phi + h sin(2 phi + 0.6)) / (1 + h)`` along its
    axis, ``phi = 2 pi f0 (t + v S_f) + phi0`` (``S_f`` the integral of the rate wander),
    and its time derivative, to ``r`` and ``dr``."""
    m = w.shape[0]
    for i in range(t.shape[0]):
        x = (t[i] - g0) / dg
        j = min(max(int(x), 0), m - 2)
        u = x - j
        for k in range(waves.shape[0]):
            amp, f0, p0, h = waves[k, 0], waves[k, 1], waves[k, 2], waves[k, 3]
            if amp <= 0.0 or f0 <= 0.0:
                continue
            kf, ka = 2 * k, 2 * k + 1
            sf = w[j, kf, 0] + u * (w[j + 1, kf, 0] - w[j, kf, 0])
            sfi = w[j, kf, 2] + u * (w[j + 1, kf, 2] - w[j, kf, 2])
            sa = w[j, ka, 0] + u * (w[j + 1, ka, 0] - w[j, ka, 0])
            dsa = w[j, ka, 1] + u * (w[j + 1, ka, 1] - w[j, ka, 1])
            phase = 2 * math.pi * f0 * (t[i] + v * sfi) + p0
            dphase = 2 * math.pi * f0 * (1 + v * sf)
            a = amp * (1 + v * sa)
            da = amp * v * dsa
            wave = math.sin(phase)
            dwave = math.cos(phase) * dphase
            if h != 0.0:
                wave += h * math.sin(2 * phase + 0.6)
                dwave += 2 * h * math.cos(2 * phase + 0.6) * dphase
            c = 1.0 / (1.0 + h)
            val = a * wave * c
            dval = (da * wave + a * dwave) * c
            for d in range(3):
                r[i, d] += val * axes[k, d]
                dr[i, d] += dval * axes[k, d]
