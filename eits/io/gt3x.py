"""Reader for ActiGraph ``.gt3x`` files (accelerometer only), from ActiGraph's public format.

A ``.gt3x`` is a zip archive. Two layouts exist (``docs/formats.md``):

- **log.bin** (GT3X+ firmware >= 3.0, wGT3X+, wGT3X-BT, GT9X Link, ...): a stream of
  records ``1E type ts[4] size[2] payload[size] checksum``, the time stamp in whole
  seconds of the device clock, the checksum the one's complement of the XOR of header and
  payload [G]. ACTIVITY (0x00) holds one second of 12-bit samples packed in Y, X, Z order,
  ACTIVITY2 (0x1A) one second of little-endian int16 in X, Y, Z order (a 1-byte ACTIVITY2
  marks a USB connection, not samples) [G]. EVENT (0x03) payload 0x08 / 0x09 marks the
  start / end of idle sleep mode, the device's sleep after 10 s without motion, during
  which it writes no samples.
- **activity.bin** (GT3X+ and ActiSleep+ "NEO"/"MRA" with firmware <= 2.5.0, NHANES): one
  continuous stream of 12-bit Y, X, Z samples from the ``info.txt`` start time, with
  ``lux.bin`` holding one light value a second [N].

Scale: the PARAMETERS record's ACCEL_SCALE, else ``info.txt`` "Acceleration Scale", else
341 LSB/g (NEO, CLE, MRA: +-6 g) or 256 LSB/g (MOS, TAS: +-8 g) [G]. Times are the device
clock read as UTC, as for ``.cwa`` files: ActiGraph clocks are local clocks.

[G] github.com/actigraph/GT3X-File-Format (README, LogRecords/Activity.md,
Activity2.md, Parameters.md); [N] github.com/actigraph/NHANES-GT3X-File-Format
(fileformats/activity.bin.md, lux.bin.md, info.txt.md).
"""

from __future__ import annotations

import os
import zipfile
import zlib
from dataclasses import dataclass

import numpy as np
from numba import njit

from eits.io.cwa import ReadParams
from eits.io.dispatch import (
    RecordingFormatError,
    finish_recording,
    firmware_number,
    require_extra,
    serial_device_id,
    skipped_table,
)
from eits.io.recording import DeviceInfo, Recording

ACTIVITY, BATTERY, EVENT, LUX, PARAMETERS, ACTIVITY2, ACTIVITY3 = 0x00, 0x02, 0x03, 0x05, \
    0x15, 0x1A, 0x1B
IMU_TYPES = (0x11, 0x16, 0x18, 0x19)  # IMU, IMU accelerometer, sensor schema, sensor data
ISM_ON, ISM_OFF = 0x08, 0x09
TICKS_AT_UNIX_EPOCH = 621355968000000000  # .NET ticks (100 ns since 0001-01-01) at 1970
ISM_REASON = "idle sleep mode"

_OK, _BAD_CHECKSUM, _JUNK = 0, 1, 2


def ticks_to_unix_s(ticks: int) -> float:
    """.NET ticks of ``info.txt`` as seconds since 1970 (the same clock, read as UTC)."""
    return (int(ticks) - TICKS_AT_UNIX_EPOCH) / 1e7


def parse_info(text: str) -> dict[str, str]:
    """``info.txt``: one ``Key: Value`` a line [N]."""
    out = {}
    for line in text.splitlines():
        key, sep, value = line.partition(":")
        if sep:
            out[key.strip()] = value.strip()
    return out


def _ssp_float(v: int) -> float:
    """A PARAMETERS float: signed 24-bit fraction / 2^23 times 2^(signed top byte) [G]."""
    exp = (v >> 24) & 0xFF
    exp = exp - 256 if exp & 0x80 else exp
    frac = v & 0xFFFFFF
    frac = frac - (1 << 24) if frac & 0x800000 else frac
    return frac / 8388608.0 * 2.0 ** exp


@njit(cache=True, nogil=True)
def _scan(buf, off, typ, ts, size, status):  # pragma: no cover - compiled
    """Walk the log records of ``buf``; returns (entries, truncated bytes).

    Each entry is a record (status 0: checksum right, 1: wrong, the record framed by the
    next separator) or a run of unreadable bytes (status 2: ``off``, length in ``size``).
    Zero bytes between records are padding [G]. Out of step (after unreadable bytes) a
    record is taken only when its checksum is right and a separator, a zero or the end of
    the data follows it.
    """
    n = buf.size
    i = 0
    k = 0
    in_step = True
    junk_start = -1
    truncated = 0
    while i < n:
        b = buf[i]
        if b == 0 and in_step:
            i += 1
            continue
        found = False
        if b == 0x1E and i + 8 <= n:
            sz = np.int64(buf[i + 6]) | (np.int64(buf[i + 7]) << 8)
            end = i + 8 + sz
            if end >= n:
                if in_step:
                    truncated = n - i
                    break
            else:
                x = 0
                for j in range(i, end):
                    x ^= buf[j]
                ok = ((~x) & 0xFF) == buf[end]
                framed = end + 1 >= n or buf[end + 1] == 0x1E or buf[end + 1] == 0
                if (ok and (in_step or framed)) or (in_step and framed):
                    if junk_start >= 0:
                        off[k] = junk_start
                        size[k] = i - junk_start
                        status[k] = 2
                        k += 1
                        junk_start = -1
                    off[k] = i
                    typ[k] = buf[i + 1]
                    ts[k] = (np.uint32(buf[i + 2]) | (np.uint32(buf[i + 3]) << 8)
                             | (np.uint32(buf[i + 4]) << 16) | (np.uint32(buf[i + 5]) << 24))
                    size[k] = sz
                    status[k] = 0 if ok else 1
                    k += 1
                    i = end + 1
                    in_step = True
                    found = True
        if not found:
            if junk_start < 0:
                junk_start = i
            in_step = False
            i += 1
    if junk_start >= 0:
        off[k] = junk_start
        size[k] = i - junk_start
        status[k] = 2
        k += 1
    return k, truncated


def _ranges(starts: np.ndarray, lengths: np.ndarray) -> np.ndarray:
    """The indices ``starts[k] .. starts[k] + lengths[k] - 1`` of every k, concatenated."""
    lengths = lengths.astype(np.int64)
    total = int(lengths.sum())
    first = np.cumsum(lengths) - lengths
    return np.repeat(starts.astype(np.int64) - first, lengths) + np.arange(total, dtype=np.int64)


@njit(cache=True, nogil=True)
def _decode(buf, pos, n, packed, t_rec, step, counts, t):  # pragma: no cover - compiled
    """Samples of the records at byte ``pos`` (``n`` each) into ``counts`` (int16, X, Y,
    Z) and their times ``t_rec + j * step`` into ``t``.

    ``packed``: 12-bit two's complement in Y, X, Z order, 9 nibbles a sample from the
    most significant (an odd count leaves the last nibble unused) [G][N]; else
    little-endian int16 in X, Y, Z order (ACTIVITY2) [G].
    """
    k = 0
    for r in range(pos.size):
        p = pos[r]
        for j in range(n[r]):
            if packed[r]:
                for a in range(3):
                    v = np.int64(0)
                    for q in range(9 * j + 3 * a, 9 * j + 3 * a + 3):
                        byte = np.int64(buf[p + (q >> 1)])
                        v = (v << 4) | ((byte & 0x0F) if q & 1 else (byte >> 4))
                    if v >= 2048:
                        v -= 4096
                    counts[k, 1 if a == 0 else 0 if a == 1 else 2] = v
            else:
                for a in range(3):
                    q = p + 6 * j + 2 * a
                    v = np.int64(buf[q]) | (np.int64(buf[q + 1]) << 8)
                    if v >= 32768:
                        v -= 65536
                    counts[k, a] = v
            t[k] = t_rec[r] + j * step[r]
            k += 1


def decode_samples(buf: np.ndarray, pos, n, packed, t_rec, step) -> tuple[np.ndarray, np.ndarray]:
    """Counts (int16, shape (N, 3), X, Y, Z) and times (s) of the records at byte ``pos``
    of ``buf`` holding ``n`` samples each (see :func:`_decode`)."""
    total = int(np.sum(n))
    counts = np.empty((total, 3), np.int16)
    t = np.empty(total, np.float64)
    _decode(buf, np.asarray(pos, np.int64), np.asarray(n, np.int64),
            np.asarray(packed, np.bool_), np.asarray(t_rec, np.float64),
            np.asarray(step, np.float64), counts, t)
    return counts, t


@dataclass
class _Info:
    serial: str
    device_type: str
    firmware: str
    fs_hz: float
    start_s: float | None
    stop_s: float | None
    last_sample_s: float | None
    scale: float | None
    range_g: float | None
    time_zone: str


def _info(path: str, text: str) -> _Info:
    d = parse_info(text)
    try:
        fs = float(d["Sample Rate"])
    except (KeyError, ValueError):
        raise RecordingFormatError(path, None, "info.txt gives no sample rate ('Sample Rate: "
                                   "<Hz>'); is this a .gt3x file?") from None

    def when(key):
        v = d.get(key, "0").strip()
        return ticks_to_unix_s(int(v)) if v.isdigit() and int(v) > 0 else None

    def number(key):
        try:
            v = float(d[key])
        except (KeyError, ValueError):
            return None
        return v if v != 0 else None

    return _Info(serial=d.get("Serial Number", ""), device_type=d.get("Device Type", ""),
                 firmware=d.get("Firmware", ""), fs_hz=fs, start_s=when("Start Date"),
                 stop_s=when("Stop Date"), last_sample_s=when("Last Sample Time"),
                 scale=number("Acceleration Scale"), range_g=number("Acceleration Max"),
                 time_zone=d.get("TimeZone", ""))


def _default_scale(path: str, serial: str) -> float:
    if serial[:3] in ("NEO", "CLE", "MRA"):
        return 341.0
    if serial[:3] in ("MOS", "TAS"):
        return 256.0
    raise RecordingFormatError(path, None, f"the accelerometer scale of device {serial!r} is "
                               "unknown: neither a PARAMETERS record nor info.txt gives it")


def _device(info: _Info, scale: float, layout: str) -> DeviceInfo:
    range_g = info.range_g or (6.0 if scale == 341.0 else 8.0 if scale == 256.0
                               else round(2048.0 / scale, 3))
    text = {"serial": info.serial, "device_type": info.device_type,
            "firmware": info.firmware, "time_zone": info.time_zone, "layout": layout,
            "acc_scale_lsb_per_g": f"{scale:g}"}

    def iso(t):
        import pandas as pd

        return str(pd.Timestamp(t, unit="s")) if t is not None else None

    return DeviceInfo(
        device_id=serial_device_id(info.serial) if info.serial else 0, session_id=0,
        hardware_type=0, hardware=f"ActiGraph {info.device_type or info.serial[:3]}".strip(),
        firmware=firmware_number(info.firmware), fs_nominal_hz=info.fs_hz,
        acc_range_g=float(range_g), gyr_range_dps=None,
        logging_start=iso(info.start_s) or "always", logging_end=iso(info.stop_s) or "never",
        annotations=text,
    )


#: The largest archive member read, bytes (a GT9X's 4 GB memory holds less than this
#: uncompressed at its rates), and the largest ratio of a member's size to its compressed
#: size for one over 16 MiB (accelerometer records compress a few times; a zip bomb,
#: a thousand): both refuse a hostile archive before it is read.
MAX_MEMBER_BYTES = 2 << 30
MAX_RATIO = 200


def _member(z: zipfile.ZipFile, path: str, name: str, limit: int) -> bytes:
    """The bytes of archive member ``name``, refused (one line) when it is larger than
    ``limit`` or compressed suspiciously well; read so that a size the archive misstates
    never takes more than ``limit`` bytes of memory."""
    info = z.getinfo(name)
    ratio = info.file_size / max(1, info.compress_size)
    if info.file_size > limit or (info.file_size > 16 << 20 and ratio > MAX_RATIO):
        raise RecordingFormatError(
            path, None, f"{name} in the archive is {info.file_size / 2**20:.0f} MiB "
            f"({ratio:.0f}x its compressed size): no .gt3x holds that; refused unread")
    with z.open(name) as f:
        data = f.read(limit + 1)
    if len(data) > limit:
        raise RecordingFormatError(path, None, f"{name} in the archive is larger than it "
                                   "says; refused")
    return data


def read_gt3x(path: str | os.PathLike, *, params: ReadParams | None = None,
              fill_idle_sleep: bool = False, backend: str = "eits") -> Recording:
    """Read an ActiGraph ``.gt3x`` file.

    Parameters
    ----------
    path : path-like
        The ``.gt3x`` (a zip archive; only read).
    params : ReadParams, optional
        Only ``content_hash`` is used (``qc["content_hash"]``).
    fill_idle_sleep : bool, default False
        Idle sleep mode leaves no samples: by default each such stretch is a gap
        (``qc["gaps"]`` reason ``"idle sleep mode"``) and is listed in
        ``qc["idle_sleep"]``. True fills it the way ActiLife does: the last sample before
        the sleep repeated at the nominal rate, up to the next record (or, at the end, to
        ``info.txt``'s "Last Sample Time"); those blocks have ``events`` 1 and their
        sample count is ``qc["idle_sleep_filled_samples"]``.
    backend : {"eits", "pygt3x"}
        ``"pygt3x"`` reads a log.bin file with ActiGraph's pygt3x (GPL-3.0, the optional
        extra ``eits[gt3x]``), for a cross-check; it is also used, when installed, for
        ACTIVITY3 records, which the public format does not document.

    Returns
    -------
    Recording
        Accelerometer only (``gyr_dps`` None), in g; one block per record (log.bin) or
        per second (activity.bin) with ``battery_v`` and raw ``light`` where the file has
        them and ``temp_c`` NaN (the format stores no temperature). ``offset_bytes`` is the
        record's offset in the archive's log.bin.

    Raises
    ------
    RecordingFormatError
        Not a zip archive, no info.txt or no log.bin / activity.bin, no samples, an
        unknown scale; :class:`~eits.io.dispatch.MissingExtraError` for ACTIVITY3 records
        without pygt3x.
    """
    path = os.fspath(path)
    if backend not in ("eits", "pygt3x"):
        raise ValueError(f"backend must be 'eits' or 'pygt3x', not {backend!r}")
    try:
        with zipfile.ZipFile(path) as z:
            names = set(z.namelist())
            if "info.txt" not in names:
                raise RecordingFormatError(path, None, "a zip archive without info.txt: not a "
                                           ".gt3x file")
            info = _info(path, _member(z, path, "info.txt", 1 << 20).decode("utf-8",
                                                                            "replace"))
            if "log.bin" in names:
                if backend == "pygt3x":
                    return _read_pygt3x(path, params, fill_idle_sleep)
                log = np.frombuffer(_member(z, path, "log.bin", MAX_MEMBER_BYTES), np.uint8)
                return _read_log(path, log, info, params, fill_idle_sleep)
            if "activity.bin" in names:
                act = np.frombuffer(_member(z, path, "activity.bin", MAX_MEMBER_BYTES),
                                    dtype=np.uint8)
                lux = None
                if "lux.bin" in names:
                    raw = _member(z, path, "lux.bin", MAX_MEMBER_BYTES // 4)
                    lux = np.frombuffer(raw, dtype="<u2") if len(raw) % 2 == 0 else None
                return _read_nhanes(path, act, lux, info, params)
            raise RecordingFormatError(path, None, "the archive holds neither log.bin nor "
                                       "activity.bin: not a .gt3x file")
    except (zipfile.BadZipFile, zlib.error, EOFError) as exc:
        raise RecordingFormatError(path, None, f"not a readable .gt3x (zip) archive: {exc}; "
                                   "is the file complete?") from None
    except OSError as exc:
        raise RecordingFormatError(path, None, f"cannot read the file: {exc}") from None


def _read_nhanes(path: str, act: np.ndarray, lux: np.ndarray | None, info: _Info,
                 params: ReadParams | None) -> Recording:
    """activity.bin [N]: 12-bit samples from the start time, one light value a second."""
    if info.start_s is None:
        raise RecordingFormatError(path, None, "info.txt gives no start date: the samples of "
                                   "activity.bin have no time")
    n = (2 * act.size) // 9
    if n == 0:
        raise RecordingFormatError(path, None, "activity.bin holds no samples")
    scale = info.scale or _default_scale(path, info.serial)
    fs = info.fs_hz
    counts, t = decode_samples(act, [0], [n], [True], [info.start_s], [1.0 / fs])
    per = max(1, int(round(fs)))
    start = np.arange(0, n, per)
    light = np.zeros(start.size, np.float32)
    if lux is not None:
        k = min(lux.size, start.size)
        light[:k] = lux[:k]
    blocks = {"sample_start": start, "sample_count": np.minimum(per, n - start),
              "t_s": t[start], "temp_c": np.full(start.size, np.nan), "light": light}
    return finish_recording(path, t, counts / np.float32(scale), None, blocks,
                            _device(info, scale, "activity.bin (NHANES, firmware <= 2.5.0)"),
                            n_blocks_in_file=start.size, params=params,
                            extra_qc={"idle_sleep": _ism_table([]), "idle_sleep_filled_samples": 0})


def _records(path: str, log: np.ndarray):
    cap = log.size // 4 + 4
    off = np.zeros(cap, np.int64)
    typ = np.zeros(cap, np.uint8)
    ts = np.zeros(cap, np.uint32)
    size = np.zeros(cap, np.int64)
    status = np.zeros(cap, np.uint8)
    k, truncated = _scan(log, off, typ, ts, size, status)
    return off[:k], typ[:k], ts[:k].astype(np.int64), size[:k], status[:k], int(truncated)


def _read_log(path: str, log: np.ndarray, info: _Info, params: ReadParams | None,
              fill: bool) -> Recording:
    """log.bin [G]: the records, their samples, idle sleep and the per-record table."""
    msgs: list[str] = []
    off, typ, ts, size, status, truncated = _records(path, log)
    good = status == _OK
    skip_rows = [(np.flatnonzero(status == _BAD_CHECKSUM), "checksum mismatch", "record"),
                 (np.flatnonzero(status == _JUNK), "unreadable bytes", "bytes")]
    if truncated:
        msgs.append(f"the last {truncated} bytes of log.bin are a truncated record and were "
                    "dropped")
    # scale and rate from the PARAMETERS record when there is one
    scale, fs = info.scale, info.fs_hz
    for r in np.flatnonzero(good & (typ == PARAMETERS)):
        pairs = log[off[r] + 8: off[r] + 8 + (size[r] // 8) * 8].view("<u4").reshape(-1, 2)
        for key, value in zip(pairs[:, 0].tolist(), pairs[:, 1].tolist(), strict=True):
            if key == 55 << 16:  # address space 0, identifier 55: ACCEL_SCALE
                scale = _ssp_float(value) or scale
            elif key == (10 << 16) | 1:  # address space 1, identifier 10: SAMPLE_RATE
                fs = float(value) or fs
    if fs != info.fs_hz:
        msgs.append(f"info.txt says {info.fs_hz:g} Hz, the PARAMETERS record {fs:g} Hz: "
                    "the record is used")
        info.fs_hz = fs

    is_act = good & ((typ == ACTIVITY) | (typ == ACTIVITY2)) & (size > 1)
    if not is_act.any() and (good & (typ == ACTIVITY3)).any():
        require_extra(path, "pygt3x.reader", "gt3x", "this .gt3x holds ACTIVITY3 records, "
                      "which ActiGraph's public format does not document and only pygt3x "
                      "(GPL-3.0) decodes")
        return _read_pygt3x(path, params, fill)
    scale = scale or _default_scale(path, info.serial)
    if (good & np.isin(typ, IMU_TYPES)).any():
        msgs.append("IMU records (gyroscope, magnetometer) are not read: gyr_dps is None")
    act = np.flatnonzero(is_act)
    if act.size == 0:
        raise RecordingFormatError(path, None, f"log.bin holds no activity record "
                                   f"({off.size} records)")
    # records in time order; a repeated second keeps its first record
    order = act[np.argsort(ts[act], kind="stable")]
    repeat = np.r_[False, np.diff(ts[order]) == 0]
    if repeat.any():
        skip_rows.append((order[repeat], "duplicate time stamp", "record"))
        msgs.append(f"{int(repeat.sum())} activity records repeat the second of the one "
                    "before and were dropped")
    if not np.array_equal(order, act):
        msgs.append("activity records were out of time order and were put in order")
    act = order[~repeat]
    packed = typ[act] == ACTIVITY
    n = np.where(packed, (2 * size[act]) // 9, size[act] // 6)
    partial = int((n != int(round(fs))).sum())
    if partial:
        msgs.append(f"{partial} of {act.size} activity records hold another number of "
                    f"samples than {fs:g}")
    first = np.cumsum(n) - n
    rec_t = ts[act].astype(np.float64)
    counts, t = decode_samples(log, off[act] + 8, n, packed, rec_t, 1.0 / np.maximum(fs, n))
    acc = counts / np.float32(scale)

    # idle sleep: EVENT 0x08 .. 0x09 (to the end of the recording when no 0x09 follows)
    ev = np.flatnonzero(good & (typ == EVENT) & (size >= 1))
    kind = log[off[ev] + 8]
    end_s = info.last_sample_s or info.stop_s or float(rec_t[-1] + 1)
    ism = _ism_intervals(ts[ev][kind == ISM_ON], ts[ev][kind == ISM_OFF], end_s)
    events = np.zeros(act.size, np.uint8)
    filled = 0
    if fill and ism:
        t, acc, rec_t, n, events, filled = _fill_idle_sleep(t, acc, rec_t, n, fs, ism, end_s)
        first = np.cumsum(n) - n
        msgs.append(f"filled {filled} samples of idle sleep mode with the last sample before "
                    "each sleep (as ActiLife does)")
    elif ism:
        total = sum(b - a for a, b in ism)
        msgs.append(f"idle sleep mode: {len(ism)} stretch(es), {total:.0f} s without samples "
                    "(gaps; fill_idle_sleep=True fills them as ActiLife does)")
    # battery (mV) and light of the latest record before each activity record
    blocks = {"sample_start": first, "sample_count": n, "t_s": rec_t,
              "temp_c": np.full(rec_t.size, np.nan), "events": events}
    file_rec = np.full(rec_t.size, -1, np.int64)
    file_rec[events == 0] = act
    blocks["file_block"] = file_rec
    blocks["offset_bytes"] = np.where(file_rec >= 0, off[np.maximum(file_rec, 0)], -1)
    blocks["sequence_id"] = np.arange(rec_t.size)
    for kind_, key, conv in ((BATTERY, "battery_v", 1e-3), (LUX, "light", 1.0)):
        r = np.flatnonzero(good & (typ == kind_) & (size >= 2))
        if r.size:
            val = log[_ranges(off[r] + 8, np.full(r.size, 2))].view("<u2") * conv
            k = np.searchsorted(ts[r], rec_t, side="right") - 1
            blocks[key] = np.where(k >= 0, val[np.maximum(k, 0)], np.nan if conv != 1 else 0)
    skipped = _skipped(skip_rows, off, size)
    if len(skipped):
        msgs.append(f"skipped {len(skipped)} parts of log.bin "
                    f"({skipped['reason'].value_counts().to_dict()}); first at byte "
                    f"{int(skipped['offset_bytes'].iloc[0])} of log.bin")
    return finish_recording(
        path, t, acc, None, blocks, _device(info, scale, "log.bin"),
        n_blocks_in_file=int((good & ((typ == ACTIVITY) | (typ == ACTIVITY2))).sum()
                             + (status != _OK).sum()),
        skipped=skipped, truncated_bytes=truncated, msgs=msgs, params=params,
        gap_reasons=[(a, b, ISM_REASON) for a, b in ism],
        extra_qc={"idle_sleep": _ism_table(ism, filled > 0),
                  "idle_sleep_filled_samples": int(filled)})


def _skipped(rows, off, size):
    idx = [i for i, _, _ in rows]
    if not sum(len(i) for i in idx):
        return skipped_table()
    pos = np.concatenate(idx)
    reason = np.concatenate([np.full(len(i), r, dtype=object) for i, r, _ in rows])
    detail = np.concatenate([np.char.add(np.char.add(size[i].astype(str), " "), unit)
                             if len(i) else np.zeros(0, object) for i, _, unit in rows])
    o = np.argsort(off[pos], kind="stable")
    return skipped_table(pos[o], off[pos][o], reason[o], detail[o])


def _ism_intervals(on: np.ndarray, off: np.ndarray, end_s: float) -> list[tuple[float, float]]:
    """(start, end) of each idle sleep: an ON event to the next OFF, or to ``end_s``."""
    out = []
    for a in np.sort(on):
        later = off[off > a]
        out.append((float(a), float(later.min()) if later.size else float(end_s)))
    return out


def _ism_table(ism, filled: bool = False):
    import pandas as pd

    a = np.array([x for x, _ in ism], dtype=np.float64)
    b = np.array([y for _, y in ism], dtype=np.float64)
    return pd.DataFrame({"t_start_s": a, "t_end_s": b, "duration_s": b - a,
                         "filled": np.full(a.size, filled)})


def _fill_idle_sleep(t, acc, rec_t, n, fs, ism, end_s):
    """ActiLife's fill: every whole second without a record inside an idle sleep gets
    ``fs`` copies of the last sample before it."""
    per = int(round(fs))
    have = set(rec_t.astype(np.int64).tolist())
    missing = sorted({s for a, b in ism for s in range(int(np.ceil(a)), int(np.ceil(b)))
                      if s not in have and s >= rec_t[0] and s < end_s})
    if not missing:
        return t, acc, rec_t, n, np.zeros(rec_t.size, np.uint8), 0
    miss = np.array(missing, dtype=np.float64)
    all_t = np.concatenate([rec_t, miss])
    o = np.argsort(all_t, kind="stable")
    is_fill = np.r_[np.zeros(rec_t.size, bool), np.ones(miss.size, bool)][o]
    n_all = np.r_[n, np.full(miss.size, per)][o]
    # samples: the real ones in order, each filled second a copy of the last sample before
    last_real = np.searchsorted(t, miss, side="left") - 1
    fill_acc = np.repeat(acc[np.maximum(last_real, 0)], per, axis=0)
    fill_t = np.repeat(miss, per) + np.tile(np.arange(per) / fs, miss.size)
    t2 = np.concatenate([t, fill_t])
    acc2 = np.concatenate([acc, fill_acc])
    so = np.argsort(t2, kind="stable")
    return (t2[so], acc2[so], all_t[o], n_all, is_fill.astype(np.uint8),
            int(miss.size * per))


def _read_pygt3x(path: str, params: ReadParams | None, fill: bool) -> Recording:
    """A log.bin file through pygt3x (optional extra ``eits[gt3x]``, GPL-3.0)."""
    reader = require_extra(path, "pygt3x.reader", "gt3x", "reading this .gt3x with pygt3x "
                           "needs pygt3x (GPL-3.0)")
    with reader.FileReader(path) as r:
        df = r.to_pandas()
        pinfo = r.info
    ism = df["IdleSleepMode"].to_numpy(bool) if "IdleSleepMode" in df else np.zeros(len(df), bool)
    keep = np.ones(len(df), bool) if fill else ~ism
    t = df.index.to_numpy(np.float64)[keep]
    if t.size == 0:
        raise RecordingFormatError(path, None, "pygt3x read no samples")
    acc = df[["X", "Y", "Z"]].to_numpy(np.float32)[keep]
    sec = np.floor(t + 1e-9)
    start = np.flatnonzero(np.r_[True, np.diff(sec) != 0])
    count = np.diff(np.r_[start, t.size])
    info = _Info(serial=pinfo.serial_number or "", device_type=pinfo.device_type or "",
                 firmware=pinfo.firmware or "", fs_hz=float(pinfo.sample_rate),
                 start_s=ticks_to_unix_s(pinfo.start_date) if pinfo.start_date else None,
                 stop_s=ticks_to_unix_s(pinfo.stop_date) if pinfo.stop_date else None,
                 last_sample_s=None, scale=pinfo.acceleration_scale or None,
                 range_g=pinfo.acceleration_max or None, time_zone="")
    scale = info.scale or _default_scale(path, info.serial)
    blocks = {"sample_start": start, "sample_count": count, "t_s": t[start],
              "temp_c": np.full(start.size, np.nan),
              "events": ism[keep][start].astype(np.uint8)}
    return finish_recording(path, t, acc, None, blocks,
                            _device(info, scale, "log.bin (read by pygt3x)"),
                            n_blocks_in_file=start.size, params=params,
                            extra_qc={"idle_sleep_filled_samples": int(ism[keep].sum())})
