"""One entry point for every raw format: :func:`read_recording` picks the reader by content.

The format is told by the file's first bytes (``docs/formats.md``), never by its name
alone: an Axivity ``.cwa`` starts with ``b"MD"``, an ActiGraph ``.gt3x`` is a zip archive
holding ``info.txt`` and ``log.bin`` (or ``activity.bin``), a GENEActiv ``.bin`` is text
starting with ``Device Identity``, an OmGui raw export is comma-separated numbers in 4 or 7
columns. The suffix is a hint: when the content matches no format, the reader its suffix
names is asked, so that a damaged ``x.cwa`` gets the ``.cwa`` reader's precise reason.

This module also holds what the readers of the other formats share: the error and warning
types, the device id of a serial number, and :func:`finish_recording`, which turns
samples and a per-block table into a :class:`~eits.io.recording.Recording` whose ``qc``
has every key :func:`~eits.io.read_cwa` fills.
"""

from __future__ import annotations

import hashlib
import os
import re
import warnings
import zipfile
from pathlib import Path

import numpy as np
import pandas as pd

from eits.io.cwa import CwaFormatError, CwaWarning, ReadParams, content_hash
from eits.io.recording import DeviceInfo, Recording, segments_from_time

#: name, suffixes, what a person calls it (the order of the unknown-format message)
FORMATS = {
    "cwa": ((".cwa",), "Axivity .cwa"),
    "gt3x": ((".gt3x",), "ActiGraph .gt3x"),
    "geneactiv": ((".bin",), "GENEActiv .bin"),
    "omgui_csv": ((".csv",), "OmGui raw .csv export (4 or 7 columns)"),
}
ACCEPTED = ", ".join(text for _, text in FORMATS.values())
SNIFF_BYTES = 4096


class RecordingFormatError(CwaFormatError):
    """A raw recording of any format cannot be read: names the file, the byte offset (where
    one applies) and the reason, in one line. A :class:`CwaFormatError`, so every caller
    that reports a bad ``.cwa`` file in one line reports these too."""

    def __init__(self, path: str, offset: int | None, reason: str):
        super().__init__(path, offset, " ".join(str(reason).split()))  # one line


class MissingExtraError(RecordingFormatError):
    """The file needs an optional dependency that is not installed; the message names the
    ``pip install`` line."""


class RecordingWarning(CwaWarning):
    """Data were skipped, dropped, filled or guessed while reading a raw recording."""


# --------------------------------------------------------------------------- detection
def detect_format(path: str | os.PathLike) -> str | None:
    """The format of a file from its content: ``"cwa"``, ``"gt3x"``, ``"geneactiv"``,
    ``"omgui_csv"``, or None when it is none of them (its suffix is not read)."""
    with open(path, "rb") as f:
        head = f.read(SNIFF_BYTES)
    if head[:2] == b"MD":
        return "cwa"
    if head[:4] == b"PK\x03\x04":
        return "gt3x" if _is_gt3x_zip(path) else None
    text = head.lstrip(b"\xef\xbb\xbf").lstrip()
    if text.startswith(b"Device Identity"):
        return "geneactiv"
    if _looks_like_omgui_csv(text):
        return "omgui_csv"
    return None


def _is_gt3x_zip(path) -> bool:
    try:
        with zipfile.ZipFile(path) as z:
            names = set(z.namelist())
    except (zipfile.BadZipFile, OSError):
        return True  # a damaged zip: the .gt3x reader says why in one line
    return "info.txt" in names and ("log.bin" in names or "activity.bin" in names)


_NUMBER = re.compile(rb"^\s*[-+]?(\d+\.?\d*|\.\d+)([eE][-+]?\d+)?\s*$")
_CSV_TIME = re.compile(rb"^\s*\d{4}-\d\d-\d\d[ T]\d\d:\d\d:\d\d(\.\d*)?\s*$")


def _looks_like_omgui_csv(text: bytes) -> bool:
    """Up to five complete lines of 4 or 7 comma-separated fields, numbers after the first
    (a time: Unix seconds or ``YYYY-MM-DD hh:mm:ss.fff``); a header line is allowed."""
    lines = [ln for ln in text.splitlines()[:-1] if ln.strip() and not ln.startswith(b"#")]
    if lines and not _csv_row(lines[0]):
        lines = lines[1:]  # a header row
    rows = lines[:5]
    return bool(rows) and all(_csv_row(r) for r in rows)


def _csv_row(line: bytes) -> bool:
    f = line.split(b",")
    return (len(f) in (4, 7) and bool(_NUMBER.match(f[0]) or _CSV_TIME.match(f[0]))
            and all(_NUMBER.match(x) for x in f[1:]))


# --------------------------------------------------------------------------- read_recording
def read_recording(path: str | os.PathLike, params: ReadParams | None = None) -> Recording:
    """Read a raw recording of any format ``eits`` knows, chosen by the file's content.

    Parameters
    ----------
    path : path-like
        An Axivity ``.cwa``, an ActiGraph ``.gt3x``, a GENEActiv ``.bin`` or an OmGui raw
        CSV export (see ``docs/formats.md`` for what each reader reads).
    params : ReadParams, optional
        The ``.cwa`` reader's settings (:class:`~eits.io.ReadParams`). The other readers
        take only ``content_hash`` from it: the file's hash in ``qc["content_hash"]``.

    Returns
    -------
    Recording
        As :func:`~eits.io.read_cwa` returns it: ``gyr_dps`` None for an
        accelerometer-only device, ``blocks.temp_c`` NaN where the format stores no
        temperature, and ``qc`` with every key ``read_cwa`` fills.

    Raises
    ------
    RecordingFormatError
        The file is of no known format (the message lists those accepted) or its reader
        cannot read it; :class:`MissingExtraError` when the file needs an optional extra
        that is not installed. Both are :class:`~eits.io.CwaFormatError`.
    """
    path = os.fspath(path)
    try:
        if os.path.isdir(path):
            raise RecordingFormatError(path, None, "is a folder, not a recording file")
        if os.path.getsize(path) == 0:
            raise RecordingFormatError(path, 0, "the file is empty; is this the right file?")
        fmt = detect_format(path)
    except OSError as exc:
        raise RecordingFormatError(path, None, f"cannot open the file: {exc.strerror}") from None
    suffix = Path(path).suffix.lower()
    hinted = next((name for name, (sfx, _) in FORMATS.items() if suffix in sfx), None)
    if fmt is None and hinted is None:
        raise RecordingFormatError(
            path, None, f"not a recording format eits reads (by its content); accepted: "
            f"{ACCEPTED}")
    if fmt is not None and hinted is not None and fmt != hinted:
        warnings.warn(f"{path}: named {suffix} but its content is a {FORMATS[fmt][1]}; read "
                      "as that", RecordingWarning, stacklevel=2)
    try:
        return _reader(fmt or hinted)(path, params)
    except (OverflowError, ZeroDivisionError, FloatingPointError) as exc:  # a header's
        # numbers beyond reason (Number of Pages: inf): one line, never a traceback
        raise RecordingFormatError(path, None, f"a value in the file is out of range "
                                   f"({type(exc).__name__}: {exc}); is it damaged?") from None


def _reader(fmt: str):
    if fmt == "cwa":
        from eits.io.cwa import read_cwa

        return lambda path, params: read_cwa(path, params=params)
    if fmt == "gt3x":
        from eits.io.gt3x import read_gt3x

        return lambda path, params: read_gt3x(path, params=params)
    if fmt == "geneactiv":
        from eits.io.geneactiv import read_geneactiv

        return lambda path, params: read_geneactiv(path, params=params)
    from eits.io.omgui import read_omgui_csv

    return lambda path, params: read_omgui_csv(path, params=params)


def require_extra(path: str, module: str, extra: str, why: str):
    """Import ``module`` of optional extra ``extra``, or raise :class:`MissingExtraError`
    saying which extra to install and ``why`` the file needs it."""
    import importlib

    try:
        return importlib.import_module(module)
    except ImportError:
        raise MissingExtraError(path, None, f"{why}; install the optional extra: "
                                f"pip install 'eits[{extra}]'") from None


# --------------------------------------------------------------------------- shared pieces
def serial_device_id(serial: str) -> int:
    """The ``DeviceInfo.device_id`` of a serial number: the number itself when the serial
    is all digits (GENEActiv "051386" -> 51386), else a stable 31-bit hash of it (the
    first four bytes of its SHA-256, top bit cleared: ActiGraph "NEO1C04110003"), the same
    on every machine and run. The serial text itself is in ``DeviceInfo.annotations``."""
    s = serial.strip()
    if s.isdigit():
        return int(s)
    return int.from_bytes(hashlib.sha256(s.encode()).digest()[:4], "big") & 0x7FFFFFFF


def firmware_number(text: str) -> int:
    """A firmware version text as one integer, major * 10000 + minor * 100 + patch
    ("2.5.0" -> 20500, "Ver4.08a" -> 40800); 0 when the text holds no version."""
    m = re.search(r"(\d+)(?:\.(\d+))?(?:\.(\d+))?", text or "")
    if not m:
        return 0
    major, minor, patch = (int(g) if g else 0 for g in m.groups())
    return major * 10000 + minor * 100 + patch


def skipped_table(file_block=(), offset_bytes=(), reason=(), detail=()) -> pd.DataFrame:
    """``qc["skipped_blocks"]`` of :func:`~eits.io.read_cwa`: one row per unit of the file
    (block, record, page) that was not used."""
    return pd.DataFrame({
        "file_block": np.asarray(file_block, dtype=np.int64),
        "offset_bytes": np.asarray(offset_bytes, dtype=np.int64),
        "reason": np.asarray(reason, dtype=object).astype(str),
        "detail": np.asarray(detail, dtype=object).astype(str),
    })


def clipped_counts(x: np.ndarray | None, full_scale: float | None) -> list[int]:
    """Samples per axis at full scale (at least 99.9 % of it), as ``qc["clipped_acc"]``."""
    if x is None or full_scale is None or not np.isfinite(full_scale) or not len(x):
        return [0, 0, 0]
    limit = 0.999 * full_scale
    if max(float(x.max()), -float(x.min())) < limit:  # the usual case, in two fast passes
        return [0, 0, 0]
    return np.count_nonzero(np.abs(x) >= limit, axis=0).astype(int).tolist()


def finish_recording(path: str, t_s: np.ndarray, acc_g: np.ndarray, gyr_dps: np.ndarray | None,
                     blocks: dict, device: DeviceInfo, *, n_blocks_in_file: int,
                     skipped: pd.DataFrame | None = None, truncated_bytes: int = 0,
                     msgs: list[str] | None = None, params: ReadParams | None = None,
                     gap_reasons: list[tuple[float, float, str]] = (),
                     extra_qc: dict | None = None) -> Recording:
    """The :class:`Recording` of a reader of another format than ``.cwa``.

    Segments and gaps come from the sample times (:func:`segments_from_time`: a step of
    more than two nominal periods, or none, is a gap); a gap that overlaps an interval of
    ``gap_reasons`` (t_start_s, t_end_s, reason) takes that reason. ``blocks`` holds
    per-block columns (``sample_start``, ``sample_count``, ``t_s`` and ``temp_c`` at least);
    the missing ones of :attr:`Recording.blocks` are filled (NaN, 0 or the row number).
    ``qc`` has every key of :func:`~eits.io.read_cwa` (``n_blocks_*``, ``gaps``,
    ``skipped_blocks``, ``clipped_*``, ``temp_range_c``, ...), the ``.cwa``-only ones at 0
    or empty, and the messages are issued as :class:`RecordingWarning`.
    """
    msgs = list(msgs or [])
    t_s = np.ascontiguousarray(t_s, dtype=np.float64)
    acc_g = np.ascontiguousarray(acc_g, dtype=np.float32)
    if gyr_dps is not None:
        gyr_dps = np.ascontiguousarray(gyr_dps, dtype=np.float32)
    segments, gaps = segments_from_time(t_s, device.fs_nominal_hz)
    if len(gaps) and len(gap_reasons):
        g0 = gaps["t_start_s"].to_numpy()
        g1 = g0 + gaps["duration_s"].to_numpy()
        reason = gaps["reason"].to_numpy(dtype=object)
        for a, b, why in gap_reasons:
            reason[(g0 < b) & (g1 > a)] = why
        gaps["reason"] = reason.astype(str)
    if (np.diff(t_s) <= 0).any():
        msgs.append("the sample times do not always increase; each step back starts a "
                    "new segment")
    if len(gaps):
        msgs.append(f"{len(gaps)} gap(s) between {len(segments)} segments, "
                    f"{float(gaps['duration_s'].clip(lower=0).sum()):.3f} s in total "
                    f"({gaps['reason'].value_counts().to_dict()})")
    n_blk = len(blocks["sample_start"])
    start = np.asarray(blocks["sample_start"], dtype=np.int64)
    table = {
        "file_block": np.arange(n_blk, dtype=np.int64),
        "offset_bytes": np.full(n_blk, -1, dtype=np.int64),
        "sequence_id": np.arange(n_blk, dtype=np.int64),
        "sample_start": start,
        "sample_count": np.asarray(blocks["sample_count"], dtype=np.int64),
        "t_s": np.asarray(blocks["t_s"], dtype=np.float64),
        "temp_c": np.asarray(blocks["temp_c"], dtype=np.float32),
        "battery_v": np.full(n_blk, np.nan),
        "light": np.zeros(n_blk, dtype=np.float32),
        "events": np.zeros(n_blk, dtype=np.uint8),
    }
    for key, value in blocks.items():
        if key in table and key not in ("sample_start", "sample_count", "t_s", "temp_c"):
            table[key] = np.asarray(value).astype(table[key].dtype)
    table["segment"] = (np.searchsorted(segments["start"].to_numpy(), start, side="right")
                        - 1).astype(np.int64)
    temp = table["temp_c"][np.isfinite(table["temp_c"])]
    skipped = skipped if skipped is not None else skipped_table()
    clipped_acc = clipped_counts(acc_g, device.acc_range_g)
    clipped_gyr = clipped_counts(gyr_dps, device.gyr_range_dps)
    if any(clipped_acc) or any(clipped_gyr):
        msgs.append(f"full-scale (clipped) samples: accelerometer {clipped_acc}, gyroscope "
                    f"{clipped_gyr} (x, y, z)")
    p = params or ReadParams()
    qc = {
        "n_blocks_in_file": int(n_blocks_in_file),
        "n_blocks_read": int(n_blk),
        "n_blocks_skipped": int(len(skipped)),
        "skipped_blocks": skipped,
        "n_blocks_erased": 0,
        "n_blocks_other_type": 0,
        "truncated_bytes": int(truncated_bytes),
        "gaps": gaps,
        "ax6_swap_corrected_samples": 0,
        "clipped_acc": clipped_acc,
        "clipped_gyr": clipped_gyr,
        "temp_range_c": ((float(temp.min()), float(temp.max())) if temp.size
                         else (float("nan"), float("nan"))),
        "data_start_bytes": 0,
        "header_conflicts": [],
        "n_blocks_session_mismatch": 0,
        "n_blocks_bad_time": 0,
        "n_blocks_duplicate": 0,
        "n_blocks_out_of_order": 0,
        "block_order": pd.DataFrame({"file_block": np.zeros(0, np.int64),
                                     "offset_bytes": np.zeros(0, np.int64),
                                     "sequence_id": np.zeros(0, np.int64),
                                     "action": np.zeros(0, object),
                                     "reason": np.zeros(0, object)}),
        "content_hash": content_hash(path, p.content_hash) if p.content_hash else None,
        **(extra_qc or {}),
        "warnings": msgs,
    }
    for m in msgs:
        warnings.warn(f"{path}: {m}", RecordingWarning, stacklevel=3)
    return Recording(t_s=t_s, acc_g=acc_g, gyr_dps=gyr_dps, blocks=pd.DataFrame(table),
                     segments=segments, device=device, qc=qc, source=path)
