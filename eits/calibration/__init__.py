"""Sensor calibration: estimate from the cube recording, store per sensor, apply.

- :mod:`~eits.calibration.model`: :class:`SensorCalibration`, its TOML file,
  :func:`load_calibration`, :func:`apply` (the correction divides by the gain, thesis
  eq. 1 undone);
- :mod:`~eits.calibration.validate`: the physical limits every file value is checked
  against, :class:`CalibrationError`;
- :mod:`~eits.calibration.protocol`: the cube protocol as data (:class:`Turn`,
  :data:`THESIS_PROTOCOL`, :data:`FULL_TURNS_PROTOCOL`, :func:`parse_protocol`);
- :mod:`~eits.calibration.cube`: :func:`estimate_from_cube`, :func:`sphere_fit`;
- :mod:`~eits.calibration.sensor`: :func:`run_calibration` (notebook 01), the verdict.
"""

from eits.calibration.cube import CubeParams, CubeResult, estimate_from_cube, sphere_fit
from eits.calibration.model import (
    SensorCalibration,
    apply,
    default_sensors_dir,
    file_sha256,
    load_calibration,
    summary_table,
)
from eits.calibration.protocol import (
    CUBE_PROTOCOL,
    FULL_TURNS_PROTOCOL,
    PROTOCOLS,
    THESIS_PROTOCOL,
    Turn,
    describe,
    parse_protocol,
    protocol_name,
)
from eits.calibration.sensor import (
    CalibrationRun,
    Verdict,
    VerdictParams,
    as_flag,
    assess,
    calibrate_sensor,
    display_path,
    run_calibration,
)
from eits.calibration.validate import (
    LIMITS,
    CalibrationError,
    CalibrationLimits,
    CalibrationWarning,
    UncalibratedWarning,
    check_values,
)

__all__ = [
    "CUBE_PROTOCOL", "CalibrationError", "CalibrationLimits", "CalibrationRun",
    "CalibrationWarning", "CubeParams", "CubeResult", "FULL_TURNS_PROTOCOL", "LIMITS", "PROTOCOLS",
    "SensorCalibration", "THESIS_PROTOCOL", "Turn", "UncalibratedWarning", "Verdict",
    "VerdictParams", "apply", "as_flag", "assess", "calibrate_sensor", "check_values",
    "default_sensors_dir", "describe", "display_path", "estimate_from_cube", "file_sha256",
    "load_calibration", "parse_protocol", "protocol_name", "run_calibration", "sphere_fit",
    "summary_table",
]
