"""Sensor error model of the simulator.

Per axis (:class:`SensorErrors`)::

    gyr_meas = diag(gyr_scale) @ M @ w_true + b0 + k_T (T - T_ref) + b_rw(t) + n_g
    acc_meas = diag(acc_scale) @ f_true + acc_offset + n_a

with ``M`` the axis misalignment (identity plus small off-diagonal terms), ``b_rw`` a
random walk and white noises ``n``; the sensor temperature ``T`` follows
:class:`TemperatureModel`.
"""

from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np

DEG = np.pi / 180.0


def _check_keys(cls, kwargs: dict) -> None:
    names = {f.name for f in fields(cls)}
    unknown = set(kwargs) - names
    if unknown:
        raise KeyError(f"{cls.__name__}: unknown parameter(s) {sorted(unknown)}; known: "
                       f"{sorted(names)}")


@dataclass
class SensorErrors:
    """Sensor error parameters, per axis (x, y, z), close to a consumer MEMS IMU like the AX6.

    Attributes
    ----------
    gyr_bias_dps : constant gyroscope bias at ``temp_ref_c``, deg/s (up to ±0.5).
    gyr_temp_coeff_dps_per_c : bias change per deg C, deg/s/°C (0.01-0.05 in magnitude).
    temp_ref_c : temperature at which the bias equals ``gyr_bias_dps``, °C.
    gyr_bias_rw_dps_per_sqrt_s : bias random walk, deg/s/sqrt(s).
    gyr_noise_dps_per_sqrt_hz : white noise density, deg/s/sqrt(Hz) (0.007, BMI160 class).
    gyr_scale : gain, measured = gain * true (thesis eq. 1), dimensionless (±3 %).
    gyr_misalignment_rad : off-diagonal terms of M as (xy, xz, yx, yz, zx, zy), rad (~1 deg).
    acc_offset_g : accelerometer offset, g (±50 mg).
    acc_scale : accelerometer gain, dimensionless (±2 %).
    acc_noise_g : accelerometer white noise, g rms per sample.
    fs_rel_error : relative error of the true sample rate from nominal (real files: -1 to -2.5 %).
    fs_drift_rel : amplitude of the slow relative rate variation.
    fs_drift_period_s : period of that variation, s.
    """

    gyr_bias_dps: tuple = (0.30, -0.20, 0.15)
    gyr_temp_coeff_dps_per_c: tuple = (0.020, -0.030, 0.015)
    temp_ref_c: float = 25.0
    gyr_bias_rw_dps_per_sqrt_s: float = 2e-4
    gyr_noise_dps_per_sqrt_hz: float = 0.007
    gyr_scale: tuple = (1.020, 0.985, 1.010)
    gyr_misalignment_rad: tuple = (0.010, -0.015, 0.012, 0.008, -0.011, 0.014)
    acc_offset_g: tuple = (0.020, -0.030, 0.015)
    acc_scale: tuple = (1.010, 0.990, 1.005)
    acc_noise_g: float = 0.0025
    fs_rel_error: float = -0.014
    fs_drift_rel: float = 1e-3
    fs_drift_period_s: float = 7200.0

    @classmethod
    def random(cls, rng: np.random.Generator, **overrides) -> SensorErrors:
        """Errors drawn within the ranges above (uniform), with optional fixed overrides."""
        _check_keys(cls, overrides)
        u = rng.uniform
        e = cls(
            gyr_bias_dps=tuple(u(-0.5, 0.5, 3)),
            gyr_temp_coeff_dps_per_c=tuple(u(0.01, 0.05, 3) * rng.choice([-1, 1], 3)),
            gyr_scale=tuple(1 + u(-0.03, 0.03, 3)),
            gyr_misalignment_rad=tuple(rng.normal(0, 1.0 * DEG, 6)),
            acc_offset_g=tuple(u(-0.05, 0.05, 3)),
            acc_scale=tuple(1 + u(-0.02, 0.02, 3)),
            fs_rel_error=float(u(-0.025, -0.01)),
        )
        for k, v in overrides.items():
            setattr(e, k, v)
        return e

    def gyr_matrix(self) -> np.ndarray:
        """``diag(gyr_scale) @ M``: maps the true rate to the measured rate (before bias)."""
        xy, xz, yx, yz, zx, zy = self.gyr_misalignment_rad
        m = np.array([[1.0, xy, xz], [yx, 1.0, yz], [zx, zy, 1.0]])
        return np.diag(self.gyr_scale) @ m


@dataclass
class TemperatureModel:
    """Sensor temperature: first-order approach to a target that depends on the situation.

    Attributes
    ----------
    room_c : temperature before the sensor is taped on, °C.
    skin_c : steady temperature on the forehead, °C.
    tau_s : time constant of the approach, s (tens of minutes for the first warm-up).
    night_delta_c : change under a blanket at night, °C.
    upright_delta_c : change while sitting up or walking (forehead in the open air), °C.
    off_tau_s : time constant of the approach to room temperature once the sensor is off
        the head (on a pillow or a table), s: minutes, the small case cools in air.
    """

    room_c: float = 22.0
    skin_c: float = 33.5
    tau_s: float = 900.0
    night_delta_c: float = 1.0
    upright_delta_c: float = -1.5
    off_tau_s: float = 420.0
