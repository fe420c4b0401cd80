"""Reader for GENEActiv ``.bin`` files (accelerometer only), with numpy.

A GENEActiv ``.bin`` is text (``docs/formats.md``). A header of ``Key:Value`` lines in
sections ("Device Identity", "Configuration Info", "Calibration Data", "Memory Status",
...) is followed by pages, each a "Recorded Data" line, ``Key:Value`` lines (``Sequence
Number``, ``Page Time`` as ``YYYY-MM-DD hh:mm:ss:mmm``, ``Temperature`` in deg C,
``Battery voltage``, ``Measurement Frequency`` in Hz) and one line of hexadecimal
digits: 300 samples of 12 digits, 48 bits from the most significant: x, y, z as 12-bit
two's complement, 10 bits of light, 1 bit of button, 1 bit unused. The header's
calibration turns counts into g and lux [A][S]::

    a_g = (count * 100 - offset) / gain        lux = light * Lux / Volts

Sample i of a page is at ``Page Time + i / Measurement Frequency`` (the device clock read
as UTC, as for ``.cwa`` files), as scikit-digital-health reads it.

[A] Activinsights, GENEActiv instructions and data format (the header's own "Calibration
Data" keys); [S] scikit-digital-health ``skdh.io.ReadBin`` (MIT), the reference decoding
this reader is tested against.
"""

from __future__ import annotations

import os
import re

import numpy as np
import pandas as pd
from numba import njit

from eits.io.cwa import ReadParams
from eits.io.dispatch import (
    RecordingFormatError,
    finish_recording,
    firmware_number,
    serial_device_id,
    skipped_table,
)
from eits.io.recording import DeviceInfo, Recording

SAMPLES_PER_PAGE = 300
HEX_PER_SAMPLE = 12
PAGE_MARK = b"Recorded Data"


def _fields(lines: list[bytes]) -> dict[str, str]:
    out = {}
    for line in lines:
        key, sep, value = line.partition(b":")
        if sep:
            out[key.strip().decode("latin-1")] = value.strip().decode("latin-1")
    return out


def _page_fields(lines: list[bytes]) -> dict[str, str]:
    """A page's ``Key:Value`` lines (the fast form of :func:`_fields` for 9 short lines)."""
    return {k.strip().decode("latin-1"): v.strip().decode("latin-1")
            for k, _, v in (x.partition(b":") for x in lines)}


def _number(text: str | None) -> float | None:
    try:
        return float(text)
    except (TypeError, ValueError):
        pass
    m = re.search(r"[-+]?\d+(\.\d+)?", text or "")
    return float(m.group()) if m else None


@njit(cache=True, nogil=True)
def _decode(raw, offset, gain, lux_per_count, acc, light):  # pragma: no cover - compiled
    """48-bit samples (6 bytes each, most significant first: x, y, z 12-bit two's
    complement, 10 bits of light) into g and lux (module docstring)."""
    for k in range(raw.shape[0]):
        b0, b1, b2 = np.int64(raw[k, 0]), np.int64(raw[k, 1]), np.int64(raw[k, 2])
        b3, b4, b5 = np.int64(raw[k, 3]), np.int64(raw[k, 4]), np.int64(raw[k, 5])
        v = ((b0 << 4) | (b1 >> 4), ((b1 & 0x0F) << 8) | b2, (b3 << 4) | (b4 >> 4))
        for a in range(3):
            c = v[a] - 4096 if v[a] >= 2048 else v[a]
            acc[k, a] = (c * 100.0 - offset[a]) / gain[a]
        light[k] = (((b4 & 0x0F) << 6) | (b5 >> 2)) * lux_per_count


def read_geneactiv(path: str | os.PathLike, *, params: ReadParams | None = None) -> Recording:
    """Read a GENEActiv ``.bin`` file.

    Parameters
    ----------
    path : path-like
        The file (only read).
    params : ReadParams, optional
        Only ``content_hash`` is used (``qc["content_hash"]``).

    Returns
    -------
    Recording
        Accelerometer only (``gyr_dps`` None), calibrated to g with the header's gains
        and offsets; one block per page with its ``temp_c``, ``battery_v``, ``sequence_id``
        and ``light`` (the page's mean, lux). A page whose data line is not 300 samples of
        hexadecimal digits is skipped (``qc["skipped_blocks"]``); a short last page is a
        truncated tail (``qc["truncated_bytes"]``).

    Raises
    ------
    RecordingFormatError
        Not a GENEActiv file, no calibration data, no readable page.
    """
    path = os.fspath(path)
    try:
        with open(path, "rb") as f:
            data = f.read()
    except OSError as exc:
        raise RecordingFormatError(path, None, f"cannot open the file: {exc.strerror}") from None
    if not data.lstrip(b"\xef\xbb\xbf").lstrip().startswith(b"Device Identity"):
        raise RecordingFormatError(path, 0, "not a GENEActiv .bin file: it does not start with "
                                   "'Device Identity'")
    lines = data.split(b"\n")
    line_off = np.cumsum([0] + [len(x) + 1 for x in lines[:-1]])
    lines = [x.rstrip(b"\r") for x in lines]
    marks = [i for i, x in enumerate(lines) if x == PAGE_MARK]
    if not marks:
        raise RecordingFormatError(path, None, "the header is not followed by any 'Recorded "
                                   "Data' page (truncated, or recorded nothing)")
    head = _fields(lines[:marks[0]])
    try:
        gain = np.array([float(head[f"{a} gain"]) for a in "xyz"])
        offset = np.array([float(head[f"{a} offset"]) for a in "xyz"])
    except (KeyError, ValueError):
        raise RecordingFormatError(path, None, "the header's Calibration Data (x/y/z gain and "
                                   "offset) is missing or not numeric") from None
    if (gain == 0).any() or not (np.isfinite(gain).all() and np.isfinite(offset).all()):
        raise RecordingFormatError(path, None, f"the header's calibration gain {gain} or "
                                   f"offset {offset} is 0 or not a finite number")
    lux_per_count = (_number(head.get("Lux")) or 0.0) / (_number(head.get("Volts")) or 1.0)
    fs_nominal = _number(head.get("Measurement Frequency"))

    msgs: list[str] = []
    pages, skipped, truncated = [], [], 0
    ends = marks[1:] + [len(lines)]
    n_chars = SAMPLES_PER_PAGE * HEX_PER_SAMPLE
    for k, (a, b) in enumerate(zip(marks, ends, strict=True)):
        body = [x for x in lines[a + 1:b] if x]
        hexline = body[-1] if body else b""
        meta = _page_fields(body[:-1])
        payload = None
        if len(hexline) == n_chars and "Page Time" in meta:
            try:
                payload = bytes.fromhex(hexline.decode("ascii"))
            except (ValueError, UnicodeDecodeError):
                payload = None
        if payload is not None:
            pages.append((k, int(line_off[a]), meta, payload))
        elif k == len(marks) - 1 and len(hexline) < n_chars:
            truncated = len(data) - int(line_off[a])
            msgs.append(f"the last page (at byte {int(line_off[a])}) is incomplete: "
                        f"{truncated} bytes dropped")
        else:
            skipped.append((k, int(line_off[a]), "unreadable page",
                            f"data line of {len(hexline)} characters"))
    if not pages:
        raise RecordingFormatError(path, int(line_off[marks[0]]), "no readable page: "
                                   f"{len(marks)} pages, none with 300 samples of hex data")
    expected = _number(head.get("Number of Pages"))
    if expected is not None and len(marks) < expected:
        msgs.append(f"the header says {int(expected)} pages, the file holds {len(marks)}")

    raw = np.frombuffer(b"".join(p[3] for p in pages), dtype=np.uint8).reshape(-1, 6)
    acc = np.empty((raw.shape[0], 3), np.float32)
    light = np.empty(raw.shape[0], np.float32)
    _decode(raw, offset, gain, lux_per_count, acc, light)

    meta = [p[2] for p in pages]
    page_t = (pd.to_datetime([m["Page Time"] for m in meta], format="%Y-%m-%d %H:%M:%S:%f")
              - pd.Timestamp(0)).total_seconds().to_numpy()
    fs_page = np.array([_number(m.get("Measurement Frequency")) or fs_nominal or np.nan
                        for m in meta])
    if fs_nominal is None:
        fs_nominal = float(np.median(fs_page))
    if not np.isfinite(fs_page).all() or (fs_page <= 0).any():
        raise RecordingFormatError(path, None, "no measurement frequency in the header or pages")
    n = len(pages)
    t = (page_t[:, None] + np.arange(SAMPLES_PER_PAGE) / fs_page[:, None]).ravel()
    start = np.arange(n) * SAMPLES_PER_PAGE
    blocks = {
        "file_block": [p[0] for p in pages], "offset_bytes": [p[1] for p in pages],
        "sequence_id": [int(_number(m.get("Sequence Number")) or 0) for m in meta],
        "sample_start": start, "sample_count": np.full(n, SAMPLES_PER_PAGE),
        "t_s": page_t,
        "temp_c": [_number(m.get("Temperature")) if "Temperature" in m else np.nan
                   for m in meta],
        "battery_v": [_number(m.get("Battery voltage")) or np.nan for m in meta],
        "light": light.reshape(n, SAMPLES_PER_PAGE).mean(axis=1),
    }
    if skipped:
        msgs.append(f"skipped {len(skipped)} unreadable page(s); first at byte "
                    f"{skipped[0][1]}")
    serial = head.get("Device Unique Serial Code", "")
    firmware = head.get("Device Firmware Version", "")
    acc_range = _number((head.get("Accelerometer Range") or "").split(" to ")[-1]) or 8.0
    device = DeviceInfo(
        device_id=serial_device_id(serial) if serial else 0, session_id=0, hardware_type=0,
        hardware=f"{head.get('Device Type', 'GENEActiv')} {head.get('Device Model', '')}".strip(),
        firmware=firmware_number(firmware), fs_nominal_hz=float(fs_nominal),
        acc_range_g=float(acc_range), gyr_range_dps=None,
        logging_start=head.get("Start Time", "always"),
        annotations={k: v for k, v in {
            "serial": serial, "firmware": firmware, "time_zone": head.get("Time Zone", ""),
            "device_location": head.get("Device Location Code", ""),
            "calibration_date": head.get("Calibration Date", ""),
            "extract_notes": head.get("Extract Notes", ""),
        }.items() if v},
    )
    skip_df = skipped_table(*zip(*skipped, strict=True)) if skipped else skipped_table()
    return finish_recording(path, t, acc, None, blocks, device, n_blocks_in_file=len(marks),
                            skipped=skip_df, truncated_bytes=truncated, msgs=msgs,
                            params=params)
