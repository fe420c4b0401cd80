"""A sensor's calibration as data: the values, their TOML file, its validation, and apply.

Model (the same as :mod:`eits.simulate`)::

    gyr_meas = gain_g * w + bias_g        ->  w     = (gyr_meas - bias_g) / gain_g
    acc_meas = gain_a * f + offset_a      ->  f     = (acc_meas - offset_a) / gain_a

per axis. The gyroscope gain is thesis eq. 1, ``gain = phi_sensor / phi_actual``: the
angle integrated from the bias-free rate over a known rotation divided by that
rotation. Because the gain multiplies the true rate, the correction that undoes it is a
*division*; the thesis (section 3.1) multiplied by the gains, which doubles the error
instead of removing it (a 2 % gain error becomes 4 %). :func:`apply` divides. With the
full sensitivity matrix ``G`` (``gyr_meas = G @ w + bias_g``) it applies ``G^-1``.

File safety: every number read from ``data/sensors/<device_id>.toml`` is checked against
the physical limits of :class:`CalibrationLimits` (documented in ``data/sensors/README.md``)
and an unknown key anywhere is an error, so a units slip (an offset of 20 g) or a typo
(``gian``) stops the run instead of silently changing every posture figure.
"""

from __future__ import annotations

import datetime as _dt
import os
import tomllib
import warnings
from dataclasses import dataclass, field, fields
from pathlib import Path

import numpy as np
import pandas as pd
import tomli_w

from eits import __version__, fsutil
from eits.calibration.validate import (
    ACC_CORRECTION,
    GYR_CORRECTION,
    GYR_MATRIX_CORRECTION,
    CalibrationError,
    UncalibratedWarning,
    _check_keys,
    _finite_tree,
    _fix,
    _matrix,
    check_values,
)
from eits.chunks import Chunks, InMemory
from eits.fsutil import file_sha256  # noqa: F401  (the one hash; re-exported)
from eits.io import Recording

#: The manifest group of the calibration files :meth:`SensorCalibration.save` writes.
CALIBRATION_GROUP = "calibration"


@dataclass
class SensorCalibration:
    """One sensor's calibration; values per axis (x, y, z), with spreads and residuals.

    ``gyr_gain`` and ``acc_gain`` are dimensionless (measured = gain * true);
    biases and offsets are in deg/s and g. ``gyr_matrix`` (optional, 3 x 3) is the full
    sensitivity ``G`` (measured = G @ true + bias): its diagonal is the gain, the rest the
    cross-axis sensitivity (axis misalignment); when given, :func:`apply` uses ``G^-1``.
    ``protocol`` names the cube protocol the values were estimated from.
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
    protocol: str = ""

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
                **({"protocol": self.protocol} if self.protocol else {}),
                "correction": GYR_CORRECTION,
                "bias_dps": [float(v) for v in self.gyr_bias_dps],
                "bias_spread_dps": [float(v) for v in self.gyr_bias_spread_dps],
                "gain": [float(v) for v in self.gyr_gain],
                "gain_spread": [float(v) for v in self.gyr_gain_spread],
                **({"matrix": [[float(v) for v in row] for row in self.gyr_matrix],
                    "matrix_correction": GYR_MATRIX_CORRECTION}
                   if self.gyr_matrix is not None else {}),
            },
            "accelerometer": {
                "method": self.acc_method,
                "correction": ACC_CORRECTION,
                "offset_g": [float(v) for v in self.acc_offset_g],
                "offset_spread_g": [float(v) for v in self.acc_offset_spread_g],
                "gain": [float(v) for v in self.acc_gain],
                "gain_spread": [float(v) for v in self.acc_gain_spread],
            },
            "residuals": _plain(self.residuals),
        }
        return "# EITS sensor calibration (eits.calibration)\n" + tomli_w.dumps(doc)

    def save(self, folder: str | os.PathLike | None = None, *, force: bool = False) -> Path:
        """Write ``<folder>/<device_id>.toml`` atomically (temporary file + os.replace),
        recorded in the folder's manifest.

        ``folder`` defaults to the registry's ``sensors_dir``. The values are checked
        first (:func:`check_values`): a file that :func:`load_calibration` would refuse
        is never written. An existing file that the toolkit wrote and nobody edited since
        is replaced; any other (a hand-edited calibration, or one an older version wrote)
        is a person's: it is kept, renamed ``<id>.toml.kept-<time>``, with a warning
        naming it, unless ``force``.
        """
        folder = Path(folder) if folder is not None else default_sensors_dir()
        path = folder / f"{self.device_id}.toml"
        check_values(self, str(path))
        if (path.exists() or path.is_symlink()) and not force and \
                not fsutil.is_owned(path, group=CALIBRATION_GROUP):
            stamp = _dt.datetime.now().strftime("%Y%m%dT%H%M%S")
            kept, n = path.with_name(f"{path.name}.kept-{stamp}"), 1
            while kept.exists() or kept.is_symlink():
                n += 1
                kept = path.with_name(f"{path.name}.kept-{stamp}-{n}")
            os.replace(path, kept)
            warnings.warn(f"{path}: a calibration the toolkit did not write, or edited since, "
                          f"is kept as {kept.name}; the new one takes its place",
                          stacklevel=2)
        fsutil.write_text(path, self.to_toml(), owned=CALIBRATION_GROUP)
        return path

    @classmethod
    def from_toml(cls, text: str, where: str = "calibration") -> SensorCalibration:
        """Parse and validate a calibration file's text.

        Raises
        ------
        CalibrationError
            Invalid TOML, an unknown key (at the top or inside a section), a missing
            ``device_id``, a malformed or non-finite number, or a value outside
            :class:`CalibrationLimits`; the message names ``where``, the key, the value,
            the limit and the fix.
        """
        try:
            d = tomllib.loads(text)
        except tomllib.TOMLDecodeError as exc:
            raise CalibrationError(f"{where}: not valid TOML: {exc}") from exc
        _check_keys(d, "", where)
        if "device_id" not in d:
            raise CalibrationError(f"{where}: missing key 'device_id' (the sensor's device id "
                                   "from the .cwa header)")
        dev = d["device_id"]
        if isinstance(dev, bool) or not isinstance(dev, int) or dev < 0:
            raise CalibrationError(f"{where}: device_id = {dev!r} must be a non-negative "
                                   "integer (the device id from the .cwa header)")
        sect = {}
        for name in ("source", "gyroscope", "accelerometer", "residuals"):
            t = d.get(name, {})
            if not isinstance(t, dict):
                raise CalibrationError(f"{where}: [{name}] must be a table, found {t!r}")
            _check_keys(t, name, where, dev)
            sect[name] = t
        g, a = sect["gyroscope"], sect["accelerometer"]
        for s, key, expected in (("gyroscope", "correction", GYR_CORRECTION),
                                 ("gyroscope", "matrix_correction", GYR_MATRIX_CORRECTION),
                                 ("accelerometer", "correction", ACC_CORRECTION)):
            if key in sect[s] and sect[s][key] != expected:
                raise CalibrationError(
                    f"{where}: [{s}].{key} = {sect[s][key]!r} is not what eits applies "
                    f"({expected!r}); it documents the correction and cannot change it. "
                    f"Remove the key or restore it{_fix(dev)}")

        def vec(t, key, default, s):
            v = t.get(key, default)
            if not (isinstance(v, list | tuple) and len(v) == 3):
                raise CalibrationError(f"{where}: [{s}].{key} = {v!r} must be 3 numbers "
                                       f"(x, y, z){_fix(dev)}")
            if not all(isinstance(x, int | float) and not isinstance(x, bool) for x in v):
                raise CalibrationError(f"{where}: [{s}].{key} = {v!r} must be numbers{_fix(dev)}")
            return tuple(float(x) for x in v)

        _finite_tree(sect["residuals"], "residuals", where, dev)
        src = sect["source"]
        cal = cls(
            device_id=dev,
            gyr_bias_dps=vec(g, "bias_dps", [0, 0, 0], "gyroscope"),
            gyr_bias_spread_dps=vec(g, "bias_spread_dps", [0, 0, 0], "gyroscope"),
            gyr_gain=vec(g, "gain", [1, 1, 1], "gyroscope"),
            gyr_gain_spread=vec(g, "gain_spread", [0, 0, 0], "gyroscope"),
            gyr_matrix=_matrix(g.get("matrix"), where, dev),
            acc_offset_g=vec(a, "offset_g", [0, 0, 0], "accelerometer"),
            acc_offset_spread_g=vec(a, "offset_spread_g", [0, 0, 0], "accelerometer"),
            acc_gain=vec(a, "gain", [1, 1, 1], "accelerometer"),
            acc_gain_spread=vec(a, "gain_spread", [0, 0, 0], "accelerometer"),
            gyr_method=str(g.get("method", "given")), acc_method=str(a.get("method", "given")),
            date=str(d.get("date", "")), source_file=str(src.get("file", "")),
            source_sha256=str(src.get("sha256", "")),
            residuals=sect["residuals"], notes=str(d.get("notes", "")),
            protocol=str(g.get("protocol", "")),
        )
        check_values(cal, where)
        return cal

    @classmethod
    def known(cls, device_id: int, **values) -> SensorCalibration:
        """A calibration from known values (e.g. the manufacturer's accelerometer values)."""
        cal = cls(device_id=device_id, date=_now(), gyr_method="given", acc_method="given")
        names = {f.name for f in fields(cls)}
        for k, v in values.items():
            if k not in names:
                raise KeyError(f"SensorCalibration has no field '{k}'; fields: {sorted(names)}")
            setattr(cal, k, tuple(v) if isinstance(v, list | np.ndarray) else v)
        return cal

    @property
    def is_identity(self) -> bool:
        return (np.allclose(self.gyr_bias_dps, 0) and np.allclose(self.gyr_gain, 1)
                and np.allclose(self.acc_offset_g, 0) and np.allclose(self.acc_gain, 1)
                and (self.gyr_matrix is None or np.allclose(self.gyr_matrix, np.eye(3))))


# =========================================================================== helpers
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


def default_sensors_dir() -> Path:
    """The registry's sensor folder (:attr:`eits.config.Registry.sensors_dir`)."""
    from eits.config import load_registry

    return load_registry(check_files=False).sensors_dir


# =========================================================================== apply
def apply(recording: Recording | Chunks, calibration: SensorCalibration, *,
          inplace: bool = False) -> Recording | Chunks:
    """A calibrated recording: ``gyr = (gyr_raw - bias) / gain`` (or ``G^-1 (gyr_raw - bias)``
    with the matrix), ``acc = (acc_raw - offset) / gain``, per axis.

    By default the raw recording is untouched and new arrays are returned; with
    ``inplace`` the sample arrays are overwritten (the pipeline does this to hold one copy
    of 24 h in memory). A :class:`~eits.chunks.Chunks` is calibrated in place, chunk by
    chunk (writable chunks; ``inplace`` must be given), and returned: the correction is
    per sample, so every sample gets the values the whole array would.
    """
    src = writable_chunks(recording, inplace, "calibrated")
    meta = src.meta
    if calibration.device_id != meta.device.device_id and meta.device.device_id:
        warnings.warn(
            f"{meta.source}: calibration of device {calibration.device_id} applied to a "
            f"recording of device {meta.device.device_id}", UncalibratedWarning, stacklevel=2)
    for _, chunk in src.chunks(writable=True):
        _calibrate_samples(chunk.acc_g, chunk.gyr_dps, calibration)
    return labelled(recording, src, "uncalibrated" if calibration.is_identity else "calibrated")


def writable_chunks(recording: Recording | Chunks, inplace: bool, done: str,
                    fields: tuple = ("acc_g", "gyr_dps")) -> Chunks:
    """The chunks a per-sample correction writes (``chunks(writable=True)``): a Chunks
    itself (``inplace`` must hold: its samples are on disk, or another's); a Recording as
    one chunk of its whole arrays, those of ``fields`` copied first unless ``inplace``.
    ``done`` names the correction in the error ("calibrated")."""
    if isinstance(recording, Chunks):
        if not inplace:
            raise ValueError(f"{recording.meta.source or 'recording'}: a recording in chunks "
                             f"is {done} in place: pass inplace=True")
        return recording
    if not inplace:
        recording = recording.replace(**{f: getattr(recording, f).copy() for f in fields
                                         if getattr(recording, f) is not None})
    return InMemory(recording, max(1, recording.n_samples))  # one chunk: the whole arrays


def labelled(recording: Recording | Chunks, src: Chunks, label: str) -> Recording | Chunks:
    """After :func:`writable_chunks`: a Chunks with ``label`` added to its history (its
    header), or the corrected Recording with it."""
    history = src.meta.history + (label,)
    if not isinstance(recording, Chunks):
        return src.meta.replace(history=history)
    if hasattr(recording, "replace_header"):  # on disk: the header is kept apart from the maps
        recording.replace_header(history=history)
    else:
        recording.meta = recording.meta.replace(history=history)
    return recording


def _calibrate_samples(acc: np.ndarray, gyr: np.ndarray | None,
                       calibration: SensorCalibration) -> None:
    """:func:`apply`'s correction of sample arrays in place: one compiled pass per array,
    the accelerometer's in a second thread (the float32 values of ``acc -= offset;
    acc /= gain`` and of ``gyr -= bias; gyr /= gain``, or ``gyr @ G^-T``)."""
    from eits._numeric import background, matmul3_inplace  # numba only where needed

    wait = background(_affine, acc, calibration.acc_offset_g, calibration.acc_gain)
    try:
        if gyr is not None:
            if calibration.gyr_matrix is None:
                _affine(gyr, calibration.gyr_bias_dps, calibration.gyr_gain)
            else:  # gyr = G^-1 (gyr_raw - bias)
                _affine(gyr, calibration.gyr_bias_dps, np.ones(3))
                inv_t = np.linalg.inv(np.asarray(calibration.gyr_matrix)).T.astype(np.float32)
                if gyr.dtype == np.float32 and gyr.flags.c_contiguous:
                    matmul3_inplace(gyr, np.ascontiguousarray(inv_t))  # = gyr @ inv_t
                else:
                    for c0 in range(0, gyr.shape[0], 1 << 20):
                        gyr[c0 : c0 + (1 << 20)] = gyr[c0 : c0 + (1 << 20)] @ inv_t
    finally:
        wait()


def _affine(x: np.ndarray, offset, gain) -> None:
    """``x = (x - offset) / gain`` per column in place, in float32 (:func:`affine_inplace`)."""
    if x.dtype != np.float32 or not x.flags.c_contiguous:  # numpy's in-place operators
        x -= np.asarray(offset, np.float32)
        x /= np.asarray(gain, np.float32)
        return
    from eits._numeric import affine_inplace  # numba only where samples are calibrated

    affine_inplace(x, np.asarray(offset, np.float32), np.asarray(gain, np.float32))


def load_calibration(device_id: int, folder: str | os.PathLike | None = None, *,
                     allow_uncalibrated: bool = False) -> SensorCalibration:
    """The stored calibration of a device, validated (:meth:`SensorCalibration.from_toml`).

    Parameters
    ----------
    device_id : int
    folder : path, optional
        Default: the registry's ``sensors_dir`` (``data/sensors`` beside the registry).
    allow_uncalibrated : bool
        Without a file, return an identity calibration and warn instead of raising.

    Raises
    ------
    CalibrationError
        No file ``<folder>/<device_id>.toml`` (the message names the command that makes
        one), an invalid file, or a file whose ``device_id`` is another sensor's. With
        ``allow_uncalibrated`` a missing file gives an identity calibration and an
        :class:`UncalibratedWarning` (reports show it); an invalid file still raises.
    """
    folder = Path(folder) if folder is not None else default_sensors_dir()
    path = folder / f"{device_id}.toml"
    if not path.exists():
        msg = (f"no calibration for sensor {device_id} ({path} does not exist); make one with "
               f"`make calibration SENSOR={device_id}` from its cube recording, or write the file "
               "by hand (see data/sensors/README.md)")
        if not allow_uncalibrated:
            raise CalibrationError(msg)
        warnings.warn(msg + "; going on UNCALIBRATED", UncalibratedWarning, stacklevel=2)
        return SensorCalibration(device_id=device_id, notes="uncalibrated (no calibration file)")
    fsutil.regular_file(path, "sensor calibration")  # a FIFO would hang the read
    cal = SensorCalibration.from_toml(path.read_text(), where=str(path))
    if cal.device_id != int(device_id):
        raise CalibrationError(
            f"{path}: device_id = {cal.device_id} is another sensor's (the file is named for "
            f"{device_id}); rename the file or re-run `make calibration SENSOR={device_id}`")
    return cal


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
