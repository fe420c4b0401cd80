"""Reader for OmGui's "Export Raw CSV" (time, ax, ay, az[, gx, gy, gz]).

The export is a second, independent decoding of a ``.cwa`` file by Open Movement's OmGui
(``docs/formats.md``): no header row by default (one is allowed), the time in Unix seconds
of the device clock (or ``YYYY-MM-DD hh:mm:ss.fff``), acceleration in g and, from an AX6,
the gyroscope in deg/s. It keeps neither the device id, the ranges nor the temperature.
"""

from __future__ import annotations

import os

import numpy as np
import pandas as pd

from eits.io.cwa import ReadParams
from eits.io.dispatch import RecordingFormatError, finish_recording
from eits.io.recording import DeviceInfo, Recording, segments_from_time


def read_omgui_csv(
    path: str | os.PathLike, *, fs_nominal_hz: float | None = None, device_id: int = 0,
    params: ReadParams | None = None,
) -> Recording:
    """Read an OmGui raw CSV export.

    Parameters
    ----------
    path : path-like
        CSV with columns time (Unix seconds or ``YYYY-MM-DD hh:mm:ss.fff``), ax, ay,
        az in g and optionally gx, gy, gz in deg/s. A header row is allowed.
    fs_nominal_hz : float, optional
        Nominal rate; by default the median sample rate rounded to a .cwa rate.
    device_id : int
        The export does not carry the device id; give it to find the calibration.
    params : ReadParams, optional
        Only ``content_hash`` is used (``qc["content_hash"]``).

    Returns
    -------
    Recording
        One block per segment, ``temp_c`` NaN (the export holds no temperature); ranges
        NaN (unknown); ``qc`` with every key of :func:`~eits.io.read_cwa`, the block
        counts those of the segments.
    """
    path = os.fspath(path)
    try:
        df = pd.read_csv(path, header=None, comment="#")
    except (OSError, pd.errors.ParserError, pd.errors.EmptyDataError, UnicodeDecodeError) as exc:
        raise RecordingFormatError(path, None, f"not a readable OmGui CSV export: {exc}") from None
    if df.shape[0] and not _is_number(df.iloc[0, 1]):
        df = df.iloc[1:].reset_index(drop=True)
    if df.shape[1] not in (4, 7) or df.shape[0] < 2:
        raise RecordingFormatError(
            path, None,
            f"expected 4 (time, ax, ay, az) or 7 (+ gx, gy, gz) columns and >= 2 rows, found "
            f"{df.shape[1]} columns and {df.shape[0]} rows",
        )
    first = df.iloc[:, 0]
    try:
        if _is_number(first.iloc[0]):
            t_s = pd.to_numeric(first, errors="coerce").to_numpy(np.float64)
        else:
            t_s = (pd.to_datetime(first, errors="coerce")
                   - pd.Timestamp("1970-01-01")).dt.total_seconds().to_numpy()
    except (ValueError, TypeError) as exc:
        raise RecordingFormatError(path, None, f"the time column is not readable: {exc}") from None
    nan = np.flatnonzero(~np.isfinite(t_s))
    if nan.size:
        raise RecordingFormatError(path, None, f"row {int(nan[0]) + 1}: the time is empty or not a "
                             "time; fix or drop the row")
    back = np.flatnonzero(np.diff(t_s) <= 0)
    if back.size:
        raise RecordingFormatError(
            path, None, f"row {int(back[0]) + 2}: the time does not increase "
            f"({t_s[back[0] + 1]!r} after {t_s[back[0]]!r}); the export must be in time "
            "order without repeated times")
    values = df.iloc[:, 1:].apply(pd.to_numeric, errors="coerce").to_numpy(np.float32)
    bad = ~np.isfinite(values).all(axis=1)
    if bad.any():
        raise RecordingFormatError(path, None,
                                   f"row {int(np.flatnonzero(bad)[0]) + 1} is not numeric")
    if fs_nominal_hz is None:
        dt_s = float(np.median(np.diff(t_s))) if len(t_s) > 1 else 0.0
        if not 1.0 / 1000 <= dt_s <= 1.0:  # 1 Hz to 1 kHz: a time column, not a number
            raise RecordingFormatError(path, None, f"the rows are {dt_s:g} s apart (median): "
                                       "not a recording at 1-1000 Hz")
        fs_med = 1.0 / dt_s
        fs_nominal_hz = float(3200.0 / 2 ** np.round(np.log2(3200.0 / fs_med)))
    segments, _ = segments_from_time(t_s, fs_nominal_hz)
    gyr = values[:, 3:6].copy() if values.shape[1] == 6 else None
    device = DeviceInfo(
        device_id=device_id, session_id=0, hardware_type=0x64 if gyr is not None else 0,
        hardware="AX6" if gyr is not None else "AX3", firmware=0, fs_nominal_hz=fs_nominal_hz,
        acc_range_g=float("nan"), gyr_range_dps=None if gyr is None else float("nan"),
    )
    start = segments["start"].to_numpy()
    blocks = {"sample_start": start, "sample_count": segments["n_samples"].to_numpy(),
              "t_s": t_s[start], "temp_c": np.full(start.size, np.nan)}
    return finish_recording(path, t_s, values[:, :3], gyr, blocks, device,
                            n_blocks_in_file=start.size, params=params)


def _is_number(x) -> bool:
    try:
        float(x)
    except (TypeError, ValueError):
        return False
    return True
