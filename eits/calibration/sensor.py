"""One sensor's calibration run: the registry's cube recording and protocol in, a checked
calibration file, its verdict and the tables of the calibration page out.

:func:`run_calibration` is what notebook 01 (``make calibration SENSOR=<id>``) calls;
:func:`calibrate_sensor` is the older tuple-returning form.
"""

from __future__ import annotations

import os
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import pandas as pd

from eits import _strict
from eits.calibration.cube import CubeParams, CubeResult, estimate_from_cube
from eits.calibration.model import file_sha256
from eits.calibration.protocol import THESIS_PROTOCOL, describe, parse_protocol
from eits.calibration.validate import CalibrationError
from eits.io import Recording


@dataclass(frozen=True)
class VerdictParams:
    """Limits of the calibration verdict (:func:`assess`).

    A value above its ``check`` limit makes the verdict "check", above its ``bad`` limit
    "not usable". Defaults: a calibration that meets the benchmark targets (gyroscope gain
    within 0.2 %, bias within 0.01 deg/s, accelerometer within 5 mg) is well inside them.

    Attributes
    ----------
    angle_error_check_deg, angle_error_bad_deg : float, default 1, 3
        Largest turn angle error after bias and gain correction, deg.
    gain_spread_check, gain_spread_bad : float, default 0.005, 0.02
        Largest spread of the per-turn gyroscope gains of an axis (dimensionless).
    bias_spread_check_dps, bias_spread_bad_dps : float, default 0.1, 0.5
        Largest spread of the still pauses' gyroscope means, deg/s.
    acc_rms_check_mg, acc_rms_bad_mg : float, default 5, 20
        Rms of |a| - 1 g over the still windows after calibration, mg.
    """

    angle_error_check_deg: float = 1.0
    angle_error_bad_deg: float = 3.0
    gain_spread_check: float = 0.005
    gain_spread_bad: float = 0.02
    bias_spread_check_dps: float = 0.1
    bias_spread_bad_dps: float = 0.5
    acc_rms_check_mg: float = 5.0
    acc_rms_bad_mg: float = 20.0

    @classmethod
    def from_dict(cls, d: dict) -> VerdictParams:
        """Build from a mapping; an unknown key raises KeyError naming it."""
        return _strict.from_dict(cls, d)


@dataclass(frozen=True)
class Verdict:
    """``level`` is "usable", "check" or "not usable"; ``reasons`` say why."""

    level: str
    reasons: tuple

    def markdown(self) -> str:
        """The verdict for a Markdown cell (the reasons, which may quote data, escaped)."""
        from eits.safehtml import md

        return f"**Verdict: {md(self.level)}.** " + " ".join(md(r) for r in self.reasons)


def assess(result: CubeResult, params: VerdictParams | None = None) -> Verdict:
    """The verdict on a cube calibration: usable, check, or not usable, with the reasons.

    Looks at the turn angle errors after bias and gain correction, the spreads of the
    per-turn gains and of the pauses' biases, the accelerometer residual, a missing
    accelerometer calibration and the estimator's warnings (see :class:`VerdictParams`).
    """
    p = params or VerdictParams()
    cal, rot = result.calibration, result.rotations
    bad, check = [], []

    def grade(value, lo, hi, text):
        if value > hi:
            bad.append(f"{text} is above {hi:g}.")
        elif value > lo:
            check.append(f"{text} is above {lo:g}.")

    err = float(rot["error_after_deg"].abs().max())
    grade(err, p.angle_error_check_deg, p.angle_error_bad_deg,
          f"The largest turn angle error after calibration, {err:.2f} deg,")
    gs = max(cal.gyr_gain_spread)
    grade(gs, p.gain_spread_check, p.gain_spread_bad,
          f"The largest spread of the per-turn gyroscope gains, {gs:.4f},")
    bs = max(cal.gyr_bias_spread_dps)
    grade(bs, p.bias_spread_check_dps, p.bias_spread_bad_dps,
          f"The largest spread of the still pauses' gyroscope bias, {bs:.3f} deg/s,")
    acc_rms = cal.residuals.get("acc_norm_rms_mg_after", float("nan"))
    if cal.acc_method == "none":
        check.append("The accelerometer is not calibrated (too few distinct still poses): "
                     "tilt comes from the raw accelerometer.")
    else:
        grade(acc_rms, p.acc_rms_check_mg, p.acc_rms_bad_mg,
              f"The accelerometer residual |a| - 1 g, {acc_rms:.2f} mg rms,")
    others = [w for w in result.warnings if not str(w).startswith("accelerometer not")]
    check += [f"Warning: {w}." for w in others]
    if bad:
        return Verdict("not usable", tuple(bad + check))
    if check:
        return Verdict("check", tuple(check))
    acc = f", accelerometer residual {acc_rms:.2f} mg rms" if cal.acc_method != "none" else ""
    return Verdict("usable", (
        f"Largest turn angle error after calibration {err:.2f} deg, per-turn gain spread "
        f"{gs:.4f}, bias spread {bs:.3f} deg/s{acc}: all within the limits.",))


def display_path(path, root: str | os.PathLike | None) -> str:
    """``path`` relative to the registry root, or only its file name if outside it."""
    if path is None or str(path) == "":
        return ""
    p = Path(path)
    if root is not None:
        try:
            return p.resolve().relative_to(Path(root).resolve()).as_posix()
        except ValueError:
            pass
    return p.name


@dataclass
class CalibrationRun:
    """What :func:`run_calibration` did: inputs, result, verdict, and the file written."""

    recording: Recording
    result: CubeResult
    verdict: Verdict
    protocol_source: str  # where the protocol came from
    root: Path | None = None  # the registry root, for relative paths
    path: Path | None = None  # the calibration file written
    sha256: str = ""  # of the file written
    cube_path: str = ""
    warnings: list = field(default_factory=list)
    sensor: str = ""  # the sensor as given (a path relative to the registry root)

    def rel(self, path) -> str:
        return display_path(path, self.root)

    def turns_table(self) -> pd.DataFrame:
        """One row per turn: declared and integrated angles before and after correction."""
        r = self.result.rotations
        return pd.DataFrame({
            "turn": r["rotation"], "axis": r["axis"], "declared (deg)": r["nominal_deg"],
            "raw (deg)": r["integrated_raw_deg"], "bias-corrected (deg)": r["integrated_deg"],
            "bias and gain corrected (deg)": r["integrated_calibrated_deg"],
            "error after (deg)": r["error_after_deg"], "gain": r["gain"],
            "off-axis (deg)": r["off_axis_deg"]})

    def summary_markdown(self) -> str:
        from eits.safehtml import code, md

        cal = self.result.calibration
        lines = [f"Protocol: {md(cal.protocol)} ({md(self.protocol_source)}).",
                 f"Gyroscope: {md(cal.gyr_method)}.", f"Accelerometer: {md(cal.acc_method)}."]
        if self.path is not None:
            lines.append(f"Written to {code(self.rel(self.path))}, sha256 "
                         f"{code(self.sha256)}.")
        else:
            lines.append(f"Not saved (`save = False`); `make calibration "
                         f"SENSOR={cal.device_id}` writes `data/sensors/{cal.device_id}.toml`.")
        return "  \n".join(lines)


def as_flag(value, name: str) -> bool:
    """A yes/no parameter from a bool or from the text a command line passes ("True", "0")."""
    if isinstance(value, bool):
        return value
    text = str(value).strip().lower()
    if text in ("true", "1", "yes"):
        return True
    if text in ("false", "0", "no", ""):
        return False
    raise CalibrationError(f"parameter {name} = {value!r}: expected True or False")


def _registry(registry):
    from eits.config import ConfigError, load_registry

    if registry is not None:
        return registry
    try:
        return load_registry(check_files=False)
    except ConfigError:
        return None


def run_calibration(sensor: str | int, *, protocol="", save: bool = False, registry=None,
                    sensors_dir: str | os.PathLike | None = None,
                    params: CubeParams | None = None,
                    verdict_params: VerdictParams | None = None) -> CalibrationRun:
    """Calibrate a sensor from its cube recording; write the file only with ``save``.

    Parameters
    ----------
    sensor : device id or path
        A device id registered with a ``cube_recording`` in the registry, or the path of
        a cube ``.cwa`` file.
    protocol : str or sequence, default ""
        "" takes the registry entry's ``cube_protocol`` (the thesis protocol when it has
        none, or for an unregistered file); else a name or turns
        (:func:`~eits.calibration.protocol.parse_protocol`).
    save : bool, default False
        Write ``<sensors_dir>/<device_id>.toml`` (atomically) and return its sha256. The
        text "True" / "False" of a command line is understood (:func:`as_flag`).
    registry : Registry, optional
        Default: :func:`eits.config.load_registry` (``check_files=False``).
    sensors_dir : path, optional
        Default: the registry's ``sensors_dir``.

    Warnings raised while estimating are collected in ``CalibrationRun.warnings`` (the
    calibration page lists them) rather than printed.
    """
    from eits.config import ConfigError
    from eits.io import read_recording

    save = as_flag(save, "save")
    text = str(sensor)
    reg = _registry(registry)
    entry = None
    if text.isdigit() and not Path(text).exists():
        if reg is None:
            from eits.config import load_registry

            reg = load_registry(check_files=False)  # raises the ConfigError
        entry = reg.sensor(int(text))
        if entry.cube_recording is None:
            raise ConfigError(f"{reg.path}: sensor {text} has no cube_recording")
        cube = Path(entry.cube_recording)
    else:
        cube = Path(text)
        if reg is not None:  # a registered sensor's cube file: its protocol applies
            entry = next((e for e in reg.sensors.values() if e.cube_recording is not None
                          and Path(e.cube_recording).resolve() == cube.resolve()), None)
    root = reg.root if reg is not None else None
    given = protocol is not None and not (isinstance(protocol, str) and not protocol.strip())
    if given:
        turns, how = parse_protocol(protocol, "parameter protocol"), "from the parameter"
    elif entry is not None and getattr(entry, "cube_protocol", None):
        where = f"{display_path(reg.path, root)}: [sensors.\"{entry.device_id}\"].cube_protocol"
        turns, how = parse_protocol(entry.cube_protocol, where), "from the registry"
    else:
        turns, how = THESIS_PROTOCOL, "the default"
    if not cube.exists():
        hint = "run `make demo-data`" if "demo" in cube.name else "check the path"
        raise CalibrationError(f"cube recording {display_path(cube, root)} does not exist; "
                               f"{hint}")
    rec = read_recording(cube)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        result = estimate_from_cube(rec, params, protocol=turns)
    result.calibration.source_file = display_path(cube, root)
    result.calibration.protocol = describe(turns)
    run = CalibrationRun(rec, result, assess(result, verdict_params), how, root,
                         cube_path=display_path(cube, root),
                         warnings=[str(w.message) for w in caught],
                         sensor=text if entry is not None and text.isdigit() else
                         display_path(cube, root))
    if save:
        folder = Path(sensors_dir) if sensors_dir is not None else (
            reg.sensors_dir if reg is not None else None)
        if folder is None:
            raise CalibrationError("no registry to find data/sensors in; pass sensors_dir or "
                                   "set EITS_REGISTRY")
        run.path = result.calibration.save(folder)
        run.sha256 = file_sha256(run.path)
    return run


def calibrate_sensor(sensor: str | int, *, registry=None,
                     sensors_dir: str | os.PathLike | None = None,
                     params: CubeParams | None = None, save: bool = True, protocol=""):
    """Estimate (and store) a sensor's calibration from its cube recording.

    As :func:`run_calibration` (the protocol from the registry's ``cube_protocol``, else
    the thesis one), but saving by default, re-issuing the warnings, and returning
    ``(recording, result, path)``: the raw cube recording, the :class:`CubeResult` and the
    file written (None without ``save``).
    """
    run = run_calibration(sensor, protocol=protocol, save=save, registry=registry,
                          sensors_dir=sensors_dir, params=params)
    for w in run.warnings:
        warnings.warn(w, stacklevel=2)
    return run.recording, run.result, run.path
