"""Vectorised reader for Axivity AX3/AX6 ``.cwa`` files.

The format is described in ``docs/cwa_format.md`` of this repository (sections
are cited as §n below). The reader works on the whole file at once as an array of
512-byte blocks: no Python loop runs per sample or per block.

:func:`read_cwa` runs these stages, each a private function here:

1. header (:func:`_read_header`, §3);
2. block region (:func:`_block_region`): the data start from the blocks, a truncated tail;
3. screening (:func:`_screen_blocks`): type, checksum (§9), length, a calendar-valid
   timestamp (§2), packing and sample count of each block on its own;
4. header against blocks (:func:`_reconcile_header`): device type, rate, ranges, session;
5. consistency (:func:`eits.io._consistency.check_blocks`): rate codes, timestamps against
   sequence ids, duplicates and order;
6. time (:func:`_ordered_times`, :func:`_sample_times`: the sample clock of
   :mod:`eits.io._clock`, §8) and segments;
7. samples (:func:`_decode_samples`, §6, §7, §10), compiled in :mod:`eits.io._kernels`;
8. QC tables.

Size: one reader in named stages (header, block region, screening, header against
blocks, consistency, time, samples, QC tables), the consistency rules apart in
:mod:`eits.io._consistency`; the stages share the block arrays of one file.
"""

from __future__ import annotations

import hashlib
import os
import threading
import warnings
from dataclasses import dataclass, replace
from urllib.parse import unquote_plus

import numpy as np
import pandas as pd

from eits._numeric import background, run_halves
from eits.io._clock import Clock, sample_times
from eits.io._consistency import REASON_TIME, BlockChecks, BlockMeta, check_blocks
from eits.io._kernels import decode_int16, decode_packed, empty_counts, warm_up
from eits.io.recording import DeviceInfo, Recording

HEADER_MD = 0x444D
BLOCK_AX = 0x5841
BLOCK_BYTES = 512
HEADER_BYTES = 1024

# numAxesBPS -> (axes, bytes per sample, samples in a full block), §6
PACKINGS = {0x30: (3, 4, 120), 0x32: (3, 6, 80), 0x62: (6, 12, 40), 0x92: (9, 18, 26)}

AX6_HARDWARE = 0x64

def ax6_swap_samples(firmware: int) -> int:
    """Number of initial 6-axis samples stored in (A, G) order by this AX6 firmware (§10)."""
    if firmware <= 53:
        return 128
    if firmware <= 55:
        return 1024
    return 0


BLOCK_DTYPE = np.dtype(
    {
        "names": [
            "header", "length", "frac", "session", "sequence", "timestamp", "light_scale",
            "temperature", "events", "battery", "rate", "axes_bps", "offset", "count",
            "checksum",
        ],
        "formats": [
            "<u2", "<u2", "<u2", "<u4", "<u4", "<u4", "<u2", "<u2", "u1", "u1", "u1", "u1",
            "<i2", "<u2", "<u2",
        ],
        "offsets": [0, 2, 4, 6, 10, 14, 18, 20, 22, 23, 24, 25, 26, 28, 510],
        "itemsize": BLOCK_BYTES,
    }
)


# the 30 header bytes of a data block (BLOCK_DTYPE without the samples and the checksum):
# a compact copy of them keeps every per-block field access out of the 512-byte stride
HEAD_BYTES = 30
HEAD_DTYPE = np.dtype({
    "names": [n for n in BLOCK_DTYPE.names if n != "checksum"],
    "formats": [BLOCK_DTYPE.fields[n][0] for n in BLOCK_DTYPE.names if n != "checksum"],
    "offsets": [BLOCK_DTYPE.fields[n][1] for n in BLOCK_DTYPE.names if n != "checksum"],
    "itemsize": HEAD_BYTES,
})


class CwaFormatError(ValueError):
    """A .cwa file cannot be read: names the file, the byte offset and the reason."""

    def __init__(self, path: str, offset: int | None, reason: str):
        self.path = str(path)
        self.offset = offset
        self.reason = reason
        where = f" at byte offset {offset}" if offset is not None else ""
        super().__init__(f"{self.path}{where}: {reason}")

    def __reduce__(self):  # rebuilt from its fields in another process (a report's child)
        return type(self), (self.path, self.offset, self.reason)


class CwaWarning(UserWarning):
    """Data were skipped, dropped or corrected while reading a .cwa file."""


# --------------------------------------------------------------------------- helpers
def block_checksum(blocks: np.ndarray) -> np.ndarray:
    """The checksum word that makes each 512-byte block's 16-bit word sum 0 (§9).

    ``blocks`` is uint8 of shape (n, 512); the stored checksum word (bytes 510-511)
    is ignored.
    """
    words = np.ascontiguousarray(blocks).view("<u2")
    return ((-(words[:, :255].sum(axis=1, dtype=np.uint32))) & 0xFFFF).astype(np.uint16)


_DAYS_IN_MONTH = np.array([0, 31, 28, 31, 30, 31, 30, 31, 31, 30, 31, 30, 31])


def _days_from_civil(y: np.ndarray, m: np.ndarray, d: np.ndarray) -> np.ndarray:
    """Days since 1970-01-01 for the proleptic Gregorian date (vectorised, H. Hinnant)."""
    y = y.astype(np.int64) - (m <= 2)
    era = np.floor_divide(y, 400)
    yoe = y - era * 400
    mp = (m.astype(np.int64) + 9) % 12
    doy = (153 * mp + 2) // 5 + d.astype(np.int64) - 1
    doe = yoe * 365 + yoe // 4 - yoe // 100 + doy
    return era * 146097 + doe - 719468


def unpack_timestamps(packed: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Decode packed 32-bit timestamps (§2) to Unix seconds.

    Returns
    -------
    seconds : ndarray of int64
        Seconds since 1970-01-01 of the device clock read as UTC.
    valid : ndarray of bool
        False where the value is 0 (unknown), 0xFFFFFFFF, or not a calendar date and
        time (month 13, 31 February, 29 February of a common year, hour 24 or more,
        minute or second 60 or more).
    """
    p = np.asarray(packed, dtype=np.uint32).astype(np.int64)
    year = 2000 + ((p >> 26) & 0x3F)
    month = (p >> 22) & 0x0F
    day = (p >> 17) & 0x1F
    hour = (p >> 12) & 0x1F
    minute = (p >> 6) & 0x3F
    second = p & 0x3F
    leap = (year % 4 == 0) & ((year % 100 != 0) | (year % 400 == 0))
    days_in_month = _DAYS_IN_MONTH[np.clip(month, 1, 12)] + ((month == 2) & leap)
    valid = (
        (p != 0) & (p != 0xFFFFFFFF) & (month >= 1) & (month <= 12) & (day >= 1)
        & (day <= days_in_month) & (hour < 24) & (minute < 60) & (second < 60)
    )
    days = _days_from_civil(year, np.clip(month, 1, 12), np.clip(day, 1, 31))
    return days * 86400 + hour * 3600 + minute * 60 + second, valid


def _timestamp_text(packed: int) -> str:
    if packed == 0:
        return "always"
    if packed == 0xFFFFFFFF:
        return "never"
    sec, ok = unpack_timestamps(np.array([packed]))
    if not ok[0]:
        return f"invalid (0x{packed:08X})"
    return str(pd.Timestamp(int(sec[0]), unit="s"))


def rate_hz(code: np.ndarray) -> np.ndarray:
    """Sample rate in Hz from the rate/range code (§5): 3200 / 2^(15 - (code & 15))."""
    code = np.asarray(code).astype(np.int64)
    return 3200.0 / (1 << (15 - (code & 0x0F))).astype(np.float64)


def acc_range_g(code: np.ndarray) -> np.ndarray:
    """Accelerometer range (+- g) from the rate/range code (§5): 16 >> (code >> 6)."""
    return (16 >> (np.asarray(code).astype(np.int64) >> 6)).astype(np.float64)


def _parse_annotation(raw: bytes) -> dict:
    text = raw.rstrip(b" \x00\xff").decode("latin-1")
    out = {}
    for pair in text.split("&"):
        if not pair:
            continue
        key, _, value = pair.partition("=")
        out[unquote_plus(key)] = unquote_plus(value)
    return out


# --------------------------------------------------------------------------- parameters
@dataclass(frozen=True)
class ReadParams:
    """Parameters of :func:`read_cwa`.

    Attributes
    ----------
    correct_ax6_swap : bool, default True
        Undo the AX6 firmware's initial accelerometer/gyroscope swap (firmware <= 55,
        CWA_FORMAT §10).
    content_hash : str, optional
        A :mod:`hashlib` algorithm ("sha256", "blake2b"): hash the file's bytes in a
        second thread while it is read, into ``qc["content_hash"]`` as
        ``"<algorithm>:<hex digest>"`` (a cache key). The hash runs beside the reader's
        compiled kernels, which release the GIL, so on two cores it costs little wall
        time (``benchmarks/bench_read.py``).
    time_tolerance_s : float, default 0.25
        Largest disagreement, s, between a block's timestamp and the time its sequence id
        and the neighbouring blocks predict (:func:`eits.io._consistency.check_blocks`).
        In the real files it is at most 10 ms with the fractional field and 31 ms
        without it (example-610-steps.cwa); 0.25 s is also where a segment would break
        for a time jump, so a block off by more is dropped rather than split off.
    rate_tolerance : float, default 0.02
        Relative difference between the true sample rate and the rate of the blocks
        around a hole in the sequence that is still "the same clock" (the true rate of
        an AX3/AX6 drifts by well under 1 % within a recording).
    min_run_blocks : int, default 8
        A stretch of this many consecutive blocks (or half its logging run) that agree
        with each other is real data; a shorter one that disagrees with the rest of its
        run is corrupt (3 s of AX6 data at 100 Hz, 10 s of AX3 data).
    """

    correct_ax6_swap: bool = True
    content_hash: str | None = None
    time_tolerance_s: float = 0.25
    rate_tolerance: float = 0.02
    min_run_blocks: int = 8


@dataclass
class _Screen:
    """Result of the block screening stage: per block of the file only what later stages
    read of every block (its header fields, whether it passed, whether it was skipped);
    the skipped blocks' reasons as a short table (30 bytes a block in all: 59 MB for
    9 days at 100 Hz, where per-block reason strings and offsets took twice that)."""

    blk: np.ndarray  # HEAD_DTYPE: the header fields of every block (a compact copy)
    accept: np.ndarray  # passed its own checks
    skipped: np.ndarray  # an AX (or zeroed) block that failed them
    skip_pos: np.ndarray  # the skipped blocks (file block numbers, ascending)
    skip_reason: np.ndarray  # object array of str, one per skipped block
    skip_detail: np.ndarray  # object array of str
    n_erased: int
    n_other_nonzero: int
    data_start: int  # byte offset of data block 0

    def offsets(self, pos: np.ndarray) -> np.ndarray:
        """Byte offsets of the file blocks ``pos``."""
        return self.data_start + BLOCK_BYTES * np.asarray(pos, np.int64)

    @classmethod
    def concatenate(cls, parts: list[_Screen]) -> _Screen:
        """The screens of consecutive ranges of blocks as one (each block copied once)."""
        n = sum(q.blk.size for q in parts)
        blk = np.empty(n, HEAD_DTYPE)
        accept, skipped = np.empty(n, bool), np.empty(n, bool)
        k = 0
        for q in parts:
            m = q.blk.size
            blk[k:k + m], accept[k:k + m], skipped[k:k + m] = q.blk, q.accept, q.skipped
            k += m
        return cls(blk=blk, accept=accept, skipped=skipped,
                   **{f: np.concatenate([getattr(q, f) for q in parts])
                      for f in ("skip_pos", "skip_reason", "skip_detail")},
                   n_erased=sum(q.n_erased for q in parts),
                   n_other_nonzero=sum(q.n_other_nonzero for q in parts),
                   data_start=parts[0].data_start if parts else 0)


def _capacity(axes_bps: np.ndarray) -> np.ndarray:
    """Samples a full block of each packing holds (0 for an unknown packing)."""
    cap = np.zeros(axes_bps.shape, dtype=np.int64)
    for packing, (_, _, c) in PACKINGS.items():  # four packings, not a loop over blocks
        cap[axes_bps == packing] = c
    return cap


def content_hash(path: str | os.PathLike, algorithm: str = "sha256") -> str:
    """``"<algorithm>:<hex digest>"`` of a file's bytes (hashed from a read-only memory map).

    Parameters
    ----------
    path : path-like
        The file.
    algorithm : str, default "sha256"
        Any :func:`hashlib.new` algorithm.
    """
    path = os.fspath(path)
    h = hashlib.new(algorithm)
    if os.path.getsize(path):
        h.update(memoryview(np.memmap(path, dtype=np.uint8, mode="r")))
    return f"{algorithm}:{h.hexdigest()}"


def _start_hash(raw: np.ndarray, algorithm: str | None):
    """Hash ``raw`` in a thread; returns a function that waits for ``"<algo>:<hex>"``."""
    if not algorithm:
        return lambda: None
    h = hashlib.new(algorithm)  # an unknown name raises here, before the thread
    th = threading.Thread(target=h.update, args=(memoryview(raw),), daemon=True)
    th.start()

    def result():
        th.join()
        return f"{algorithm}:{h.hexdigest()}"

    return result


# --------------------------------------------------------------------------- stage: header
def _read_header(path: str, raw: np.ndarray) -> tuple[DeviceInfo, dict]:
    """Header block (§3): the device info and the raw fields the blocks are checked against."""
    if raw.size == 0:
        raise CwaFormatError(path, 0, "the file is empty; is this the right file?")
    if raw.size < 64 or int(raw[:2].view("<u2")[0]) != HEADER_MD:
        raise CwaFormatError(
            path, 0, "not a .cwa file: it does not start with the 'MD' header block"
        )
    h = raw[: min(raw.size, HEADER_BYTES)].tobytes().ljust(HEADER_BYTES, b"\x00")

    def u(off, n):
        return int.from_bytes(h[off : off + n], "little")

    hw = u(4, 1)
    upper = u(11, 2)
    device_id = u(5, 2) | ((0 if upper == 0xFFFF else upper) << 16)
    sensor_config = u(35, 1)
    rate_code = u(36, 1)
    info = DeviceInfo(
        device_id=device_id,
        session_id=u(7, 4),
        hardware_type=hw,
        hardware="AX6" if hw == AX6_HARDWARE else "AX3",
        firmware=u(41, 1),
        fs_nominal_hz=float(rate_hz(np.array([rate_code]))[0]),
        acc_range_g=float(acc_range_g(np.array([rate_code]))[0]),
        gyr_range_dps=_gyr_range_from_config(sensor_config),
        logging_start=_timestamp_text(u(13, 4)),
        logging_end=_timestamp_text(u(17, 4)),
        annotations=_parse_annotation(h[64:512]),
    )
    return info, {"packet_length": u(2, 2), "rate_code": rate_code,
                  "sensor_config": sensor_config}


def _gyr_range_from_config(sensor_config: int) -> float | None:
    if sensor_config in (0x00, 0xFF):
        return None
    n = sensor_config & 0x0F
    return 8000.0 / (1 << n) if n else 2000.0


def _header_data_start(packet_length: int) -> int:
    """Where the header's packetLength puts the first data block (openmovement-python, §1)."""
    return -(-(packet_length + 4) // BLOCK_BYTES) * BLOCK_BYTES


def _parse_header(path: str, raw: np.ndarray) -> tuple[DeviceInfo, int]:
    """Header block (§3). Returns the device info and the byte offset the header implies
    for the first data block (the reader itself finds it from the blocks)."""
    info, fields = _read_header(path, raw)
    return info, _header_data_start(fields["packet_length"])


# --------------------------------------------------------------------------- stage: block region
def _block_region(path: str, raw: np.ndarray, packet_length: int, msgs: list,
                  conflicts: list) -> tuple[int, int, int, np.ndarray]:
    """The data blocks: start, count, dropped tail bytes and a plain uint8 view of them.

    The data start is taken from the blocks, not from the header: data blocks follow the
    1024-byte header at 512-byte boundaries (§1). A header packetLength that would put
    them elsewhere (0xFFFF says byte 66048) contradicts the blocks; the blocks win, with
    a warning and an entry in ``qc["header_conflicts"]``.
    """
    data_start = HEADER_BYTES
    n_blocks = max(0, (raw.size - data_start) // BLOCK_BYTES)
    if n_blocks == 0:
        raise CwaFormatError(
            path, data_start, "header only: the file holds no data blocks (was the device "
            "downloaded before it recorded?)"
        )
    truncated = max(0, raw.size - data_start - n_blocks * BLOCK_BYTES)
    if truncated:
        msgs.append(
            f"the last {truncated} bytes at offset {data_start + n_blocks * BLOCK_BYTES} are "
            "a truncated block and were dropped"
        )
    buf = np.asarray(raw[data_start : data_start + n_blocks * BLOCK_BYTES])  # plain view
    header_start = _header_data_start(packet_length)
    if header_start != data_start:
        first = np.flatnonzero(buf.view("<u2")[:: BLOCK_BYTES // 2] == BLOCK_AX)
        where = (f"the first data block is at byte {data_start + BLOCK_BYTES * int(first[0])}"
                 if first.size else "no data block follows it")
        msgs.append(
            f"the header's packetLength 0x{packet_length:04X} would put the data at byte "
            f"{header_start}, but data blocks follow the header at byte {data_start} "
            f"({where}): read from byte {data_start}"
        )
        conflicts.append({"field": "packetLength", "header": f"0x{packet_length:04X}",
                          "blocks": f"data blocks from byte {data_start}",
                          "used": f"data start {data_start}"})
    return data_start, n_blocks, truncated, buf


# --------------------------------------------------------------------------- stage: screening
def _screen_blocks(path: str, buf: np.ndarray, data_start: int, first_block: int = 0) -> _Screen:
    """Each block's own checks: type, checksum (§9), length, timestamp (§2), packing, count.
    ``buf`` holds data blocks ``first_block...`` of the file, the first at ``data_start``."""
    n_blocks = buf.size // BLOCK_BYTES
    blk = np.ascontiguousarray(buf.reshape(n_blocks, BLOCK_BYTES)[:, :HEAD_BYTES])
    blk = blk.view(HEAD_DTYPE).reshape(n_blocks)
    words = buf.view("<u2").reshape(n_blocks, BLOCK_BYTES // 2)
    is_ax = blk["header"] == BLOCK_AX
    erased = blk["header"] == 0xFFFF
    other = ~is_ax & ~erased
    checksum_ok = (words.sum(axis=1, dtype=np.uint32) & 0xFFFF) == 0
    ts_ok = unpack_timestamps(blk["timestamp"])[1]
    axes_bps = blk["axes_bps"]
    length_ok = blk["length"] == 508
    good = is_ax & checksum_ok & length_ok
    known = np.isin(axes_bps, list(PACKINGS))
    unknown = good & ~known
    if unknown.any():
        k = int(np.flatnonzero(unknown)[0])
        raise CwaFormatError(
            path, data_start + BLOCK_BYTES * k,
            f"data block {k + first_block} has an unknown sample packing "
            f"numAxesBPS=0x{int(axes_bps[k]):02X} "
            f"(known: {', '.join(f'0x{p:02X}' for p in PACKINGS)})",
        )
    count = blk["count"].astype(np.int64)
    count_ok = count <= _capacity(axes_bps)
    accept = good & ts_ok & count_ok & (count > 0)
    other_nonzero = other & (blk["header"] != 0)
    zero_blocks = other & ~other_nonzero
    skipped = (is_ax & ~accept) | zero_blocks

    at = np.flatnonzero(skipped)  # the reasons of the skipped blocks only
    reasons = np.full(at.size, "", dtype=object)
    for cond, text in ((is_ax & ~checksum_ok, "checksum"),
                       (is_ax & checksum_ok & ~length_ok, "packet length"),
                       (good & ~ts_ok, "invalid timestamp"),
                       (good & ts_ok & ~count_ok, "sample count larger than the block holds"),
                       (good & ts_ok & count_ok & (count == 0), "no samples"),
                       (zero_blocks, "zeroed block")):
        reasons[cond[at]] = text
    details = np.full(at.size, "", dtype=object)
    bad_ts = (good & ~ts_ok)[at]
    details[bad_ts] = np.char.mod("packed timestamp 0x%08X", blk["timestamp"][at[bad_ts]])
    return _Screen(blk=blk, accept=accept, skipped=skipped, skip_pos=at + first_block,
                   skip_reason=reasons, skip_detail=details, n_erased=int(erased.sum()),
                   n_other_nonzero=int(other_nonzero.sum()),
                   data_start=data_start - BLOCK_BYTES * first_block)


# ------------------------------------------------------------------ stage: header vs blocks
def _dominant(values: np.ndarray) -> int:
    return int(np.bincount(values.astype(np.int64)).argmax())


def _reconcile_header(device: DeviceInfo, fields: dict, blk: np.ndarray, idx: np.ndarray,
                      msgs: list, conflicts: list) -> tuple[DeviceInfo, int]:
    """Check the header against the accepted blocks ``idx``; the blocks win.

    Checked: the device type (6- or 9-axis blocks come from an AX6, whatever
    hardwareType says: the firmware axis swap depends on it), the sample rate and
    accelerometer range (the blocks' most common rate code, §5), the gyroscope range
    (the blocks' gyro scale code, §7) and the session id (a block of another session is
    reported, and kept). Returns the corrected device info and the number of blocks
    whose session id differs from the header's.
    """
    changes = {}
    packing = blk["axes_bps"][idx]
    gyro_blocks = np.isin(packing, [0x62, 0x92])

    def conflict(field, header, blocks, used, text):
        conflicts.append({"field": field, "header": header, "blocks": blocks, "used": used})
        msgs.append(f"the header contradicts the data blocks: {text}; the blocks are used")

    if gyro_blocks.any() and device.hardware_type != AX6_HARDWARE:
        conflict("hardwareType", f"0x{device.hardware_type:02X} ({device.hardware})",
                 "6-axis blocks (AX6)", "AX6",
                 f"hardwareType 0x{device.hardware_type:02X} means {device.hardware}, but "
                 f"{int(gyro_blocks.sum())} blocks hold gyroscope samples (an AX6)")
        changes.update(hardware_type=AX6_HARDWARE, hardware="AX6")
    rates = blk["rate"][idx]
    rates = rates[rates != 0]
    if rates.size:
        code = _dominant(rates)
        fs, rng = float(rate_hz(np.array([code]))[0]), float(acc_range_g(np.array([code]))[0])
        if (fs, rng) != (device.fs_nominal_hz, device.acc_range_g):
            conflict("samplingRate", f"0x{fields['rate_code']:02X}", f"0x{code:02X}",
                     f"{fs:g} Hz, +-{rng:g} g",
                     f"samplingRate 0x{fields['rate_code']:02X} says {device.fs_nominal_hz:g} Hz "
                     f"+-{device.acc_range_g:g} g, the blocks 0x{code:02X} ({fs:g} Hz "
                     f"+-{rng:g} g)")
            changes.update(fs_nominal_hz=fs, acc_range_g=rng)
    if gyro_blocks.any():
        g = _dominant((blk["light_scale"][idx][gyro_blocks] >> 10) & 0x7)
        rng = 2000.0 if g == 0 else 8000.0 / (1 << g)
        if device.gyr_range_dps != rng:
            conflict("sensorConfig", f"0x{fields['sensor_config']:02X}", f"gyro code {g}",
                     f"+-{rng:g} deg/s",
                     f"sensorConfig 0x{fields['sensor_config']:02X} says gyroscope "
                     f"{'off' if device.gyr_range_dps is None else device.gyr_range_dps}, "
                     f"the blocks +-{rng:g} deg/s")
            changes["gyr_range_dps"] = rng
    sessions = blk["session"][idx]
    other = sessions != device.session_id
    n_other = int(other.sum())
    if n_other:
        ids = np.unique(sessions[other])
        shown = ", ".join(str(int(v)) for v in ids[:5]) + (" ..." if ids.size > 5 else "")
        conflicts.append({"field": "sessionId", "header": int(device.session_id),
                          "blocks": shown, "used": "blocks kept"})
        msgs.append(
            f"{n_other} of {idx.size} data blocks carry session id {shown}, not the header's "
            f"{device.session_id} (first at file block {int(idx[np.argmax(other)])}); they "
            "are kept: check that the file is one recording"
        )
    return (replace(device, **changes) if changes else device), n_other


# --------------------------------------------------------------------------- stage: time
def _segment_breaks(seq, session, pos, fs_block, anchor_idx, anchor_t):
    """Segment starts (bool per used block) and the reason of each break (object array,
    one per start), between consecutive used blocks (in slices of :data:`FIELD_SLICE`)."""
    n = seq.size
    brk = np.zeros(n, dtype=bool)
    brk[0] = True
    at, why = [np.zeros(1, np.int64)], [np.full(1, "", dtype=object)]
    for i0 in range(1, n, FIELD_SLICE):  # blocks i0:i1 against the block before each
        w = slice(i0 - 1, min(n, i0 + FIELD_SLICE))
        sq, sn, ps, fs = seq[w], session[w], pos[w], fs_block[w]
        dseq = np.diff(sq)
        new_session = np.diff(sn) != 0
        da = np.diff(anchor_idx[w]) / fs[1:]
        dt = np.diff(anchor_t[w])
        conds = (
            ((dt > 1.1 * da + 0.25) | (dt < 0.9 * da - 0.25), "time jump"),
            (np.diff(fs) != 0, "rate change"),
            ((dseq > 1) & (np.diff(ps) == 1), "missing blocks"),
            ((dseq > 1) & (np.diff(ps) != 1), "skipped blocks"),
            (new_session & (dseq > 0) & (sq[1:] != 0), "time jump"),
            ((dseq <= 0) | (new_session & (sq[1:] == 0)), "logging restarted"),
        )
        part = brk[w.start + 1:w.stop]
        for cond, _ in conds:
            part |= cond
        k = np.flatnonzero(part)
        if k.size:
            reason = np.full(k.size, "", dtype=object)
            for cond, text in conds:  # the last condition that holds names the break
                reason[cond[k]] = text
            at.append(k + i0)
            why.append(reason)
    return brk, np.concatenate(why)


def _sample_times(seq, session, pos, fs_block, anchor_rel, anchor_t, n_per, t=None):
    """The sample clock of the used blocks (in their final order) and the segments.

    Returns the :class:`eits.io._clock.Clock`, ``start`` (first sample of each block),
    ``seg_id`` (segment of each block), ``segments`` (DataFrame), ``reason`` of the break
    before each segment, notes (degraded segments), and the times of each block's first
    and last sample. With ``t`` (float64, one per sample) the times of every sample are
    written into it; without it they are checked in bounded memory (the same values).
    """
    start = np.zeros(seq.size, dtype=np.int64)
    np.cumsum(n_per[:-1], out=start[1:])
    anchor_idx = start + anchor_rel
    brk, why = _segment_breaks(seq, session, pos, fs_block, anchor_idx, anchor_t)
    seg_id = np.cumsum(brk) - 1
    seg_first = np.flatnonzero(brk)
    seg_last = np.append(seg_first[1:] - 1, seq.size - 1)
    clock, rows, notes = sample_times(seg_first, seg_last, start, n_per, anchor_idx,
                                      anchor_t, fs_block, t)
    segments = pd.DataFrame(
        rows, columns=["start", "stop", "t_start_s", "t_end_s", "n_samples", "fs_hz"]
    )
    ends = (clock.at(start), clock.at(start + n_per - 1))
    return clock, start, seg_id, segments, why, notes, ends


def _overlapping_blocks(first_t, last_t, seg_id, segments):
    """Blocks to drop and the new block order so that no segment overlaps another.

    Segments are taken in order of their start time; a block whose first sample is not
    later than the end of the data before it is dropped. Returns (order, dropped) as
    indices into the current block list, or None when the segments are already ordered.
    """
    t0 = segments["t_start_s"].to_numpy()
    t1 = segments["t_end_s"].to_numpy()
    if len(segments) < 2 or (t0[1:] > t1[:-1]).all():
        return None
    seg_order = np.argsort(t0, kind="stable")
    keep = np.ones(first_t.size, dtype=bool)
    last_end = -np.inf
    bounds = np.r_[np.flatnonzero(np.r_[True, np.diff(seg_id) != 0]), seg_id.size]
    for s in seg_order:  # one pass per segment; its blocks are contiguous
        blocks = np.arange(bounds[s], bounds[s + 1])
        late = first_t[blocks] > last_end
        keep[blocks[~late]] = False
        if late.any():
            b = blocks[late][-1]
            last_end = max(last_end, float(last_t[b]))
    rank = np.empty(len(segments), dtype=np.int64)
    rank[seg_order] = np.arange(len(segments))
    order = np.lexsort((np.arange(first_t.size), rank[seg_id]))
    order = order[keep[order]]
    return order, np.flatnonzero(~keep)


# --------------------------------------------------------------------------- stage: samples
def _decode_samples(buf, pos, start, n_per, packing, light_scale, rate, seq, swap_n,
                    gyro: bool | None = None):
    """Samples of the used blocks, in their order: acc (g), gyro (deg/s) or None, clipping
    counts per axis and the number of samples whose AX6 axis swap was undone (§6, §7, §10).
    ``gyro``: whether the file has a gyroscope (default: whether these blocks have one; a
    chunk of a file with one gets NaN where its blocks have none)."""
    n_total = int(n_per.sum())
    light_scale = light_scale.astype(np.int64)
    acc_code = (light_scale >> 13) & 0x7
    gyr_code = (light_scale >> 10) & 0x7
    acc_scale = 1.0 / (1 << (8 + acc_code)).astype(np.float64)  # g per count, §7
    gyr_range_block = np.where(gyr_code == 0, 2000.0, 8000.0 / (1 << gyr_code))
    gyr_scale = gyr_range_block / 32768.0  # dps per count, §7
    has_gyro = np.isin(packing, [0x62, 0x92])
    acc = np.empty((n_total, 3), dtype=np.float32)
    if has_gyro.all() and gyro is not False:
        gyr = np.empty((n_total, 3), dtype=np.float32)  # every sample is written below
    elif has_gyro.any() or gyro:
        gyr = np.full((n_total, 3), np.nan, dtype=np.float32)
    else:
        gyr = None
    clipped_acc, clipped_gyr = empty_counts(), empty_counts()
    acc_full = (acc_range_g(rate) / acc_scale).astype(np.int64)  # counts at full scale
    swapped = 0
    i16 = buf.view("<i2")
    for pk in np.unique(packing):  # at most four packings: not a loop over blocks
        sel = np.flatnonzero(packing == pk)
        axes, bps, c = PACKINGS[int(pk)]
        if pk == 0x30:
            decode_packed(buf.view("<u2"), pos[sel], start[sel], n_per[sel], acc_scale[sel],
                          acc_full[sel], acc, clipped_acc)
            continue
        n_swap = np.zeros(sel.size, dtype=np.int64)
        if axes >= 6 and swap_n:
            n_swap = np.clip(swap_n - seq[sel].astype(np.int64) * c, 0, n_per[sel])
            swapped += int(n_swap.sum())

        def decode(k0, k1, sel=sel, n_swap=n_swap, bps=bps, axes=axes):
            """Blocks ``sel[k0:k1]`` (they write disjoint samples); their clip counts."""
            ca, cg = empty_counts(), empty_counts()
            b = sel[k0:k1]
            decode_int16(
                i16, pos[b], start[b], n_per[b], bps // 2, 3 if axes >= 6 else 0,
                0 if axes >= 6 else -1, acc_scale[b], gyr_scale[b], acc_full[b],
                n_swap[k0:k1], acc, gyr if gyr is not None else acc, ca, cg,
            )
            return ca, cg

        # two halves of the blocks on two cores (the kernel releases the GIL)
        for ca, cg in run_halves(decode, sel.size):
            clipped_acc += ca
            clipped_gyr += cg
    return acc, gyr, clipped_acc, clipped_gyr, swapped, has_gyro


# --------------------------------------------------------------------------- reader
def _skip_table(rows_pos, offsets, reasons, details) -> pd.DataFrame:
    return pd.DataFrame({"file_block": rows_pos.astype(np.int64),
                         "offset_bytes": np.asarray(offsets, np.int64),
                         "reason": np.asarray(reasons, dtype=object).astype(str),
                         "detail": np.asarray(details, dtype=object).astype(str)})


def read_cwa(path: str | os.PathLike, *, correct_ax6_swap: bool | None = None,
             params: ReadParams | None = None) -> Recording:
    """Read an Axivity AX3 or AX6 ``.cwa`` file.

    Parameters
    ----------
    path : str or path-like
        The file.
    correct_ax6_swap : bool, optional
        Overrides ``params.correct_ax6_swap`` (default True): undo the AX6 firmware's
        initial accelerometer/gyroscope swap (firmware <= 55, CWA_FORMAT §10): the first
        128 (fw <= 53) or 1024 (fw 54-55) samples of each logging run are stored
        accelerometer-first.
    params : ReadParams, optional
        Tolerances of the block consistency checks (see :class:`ReadParams`).

    Returns
    -------
    Recording
        Samples as float32 (acc in g, gyro in deg/s), per-sample times from the
        block timestamps, per-block temperature, battery, light and events, and
        ``qc`` with the keys:

        ``n_blocks_in_file``, ``n_blocks_read``, ``n_blocks_skipped`` and
        ``skipped_blocks`` (DataFrame: file_block, offset_bytes, reason, detail);
        ``n_blocks_erased`` and ``n_blocks_other_type`` (unwritten sectors and
        non-data blocks, not errors); ``gaps`` (DataFrame: t_start_s, duration_s,
        after_sample, reason); ``truncated_bytes``; ``ax6_swap_corrected_samples``;
        ``clipped_acc`` and ``clipped_gyr`` (full-scale samples per axis);
        ``temp_range_c``; ``data_start_bytes``; ``header_conflicts`` (list of dicts
        field, header, blocks, used: header fields the blocks contradict);
        ``n_blocks_session_mismatch``; ``n_blocks_bad_time`` (dropped because their
        timestamp disagrees with their sequence id and neighbours);
        ``n_blocks_duplicate`` and ``n_blocks_out_of_order`` with ``block_order``
        (DataFrame: file_block, offset_bytes, sequence_id, action, reason);
        ``content_hash`` (``"<algorithm>:<hex>"`` or None, see
        :attr:`ReadParams.content_hash`);
        ``warnings`` (list of str, also issued as :class:`CwaWarning`).

    Raises
    ------
    CwaFormatError
        Empty file, not a .cwa file, header only, no readable data block, or a valid
        block with an unknown sample packing.

    Notes
    -----
    Stages: header (§3) -> block region (data start from the blocks) -> block
    screening (checksum §9, length, calendar-valid timestamp §2, sample count) ->
    header against blocks (the blocks win) -> block consistency
    (:func:`eits.io._consistency.check_blocks`) -> time -> samples.

    Block consistency: a block whose timestamp disagrees with what its sequence id and
    the blocks around it predict (clock offset, eq. 1 of :mod:`eits.io._consistency`,
    more than ``time_tolerance_s`` away) is corrupt and skipped when it is a short
    excursion (fewer than ``min_run_blocks`` blocks) that the rest of the run does not
    follow; a step of the clock with consistent blocks on both sides is a genuine gap.
    Duplicated sequence ids keep the first copy in the file and drop the repeat; blocks
    out of order are put in sequence order when their time agrees with it (else they are
    skipped as above). A block with another rate code or packing than the rest of its
    logging run is skipped.

    Time (§8): each used block gives an anchor: sample index
    ``start + offset + ((frac16 * int(fs)) >> 16)`` is at time
    ``T + frac16 / 65536`` (with no fractional field, index ``start + offset`` is
    at ``T``). Sample times are interpolated linearly between the anchors of a
    segment, so they follow the true, drifting rate; never ``n / fs``. A segment
    ends at a skipped block, a sequence restart, a change of rate or a jump in
    time; each break is a gap in ``qc["gaps"]``. Times increase strictly within a
    segment, and segments follow each other in time: where two would overlap (a
    restart with the clock set back), the later data of the overlap are dropped
    (``"time overlaps other data"`` in ``skipped_blocks``).
    """
    path = os.fspath(path)
    p = params or ReadParams()
    if correct_ax6_swap is not None:
        p = replace(p, correct_ax6_swap=bool(correct_ax6_swap))
    try:
        size = os.path.getsize(path)
        # a read-only memory map of the page cache: no copy of the file into fresh memory
        raw = np.memmap(path, dtype=np.uint8, mode="r") if size else np.zeros(0, np.uint8)
    except OSError as exc:
        raise CwaFormatError(path, None, f"cannot open the file: {exc.strerror}") from exc
    hash_result = _start_hash(raw, p.content_hash)
    # the compiled kernels load (from numba's disk cache) beside the numpy-only stages
    warmed = background(warm_up)
    try:
        rec = _read(path, raw, p)
    finally:
        digest = hash_result()
        warmed()
    rec.qc["content_hash"] = digest
    return rec


#: Blocks whose fields are derived at a time (elementwise work in slices: the temporaries
#: of 2 M blocks would be ten arrays of 16 MB).
FIELD_SLICE = 1 << 16


def _block_meta(scr: _Screen, idx: np.ndarray, device: DeviceInfo) -> BlockMeta:
    """Rate, anchor sample and anchor time of the accepted blocks ``idx`` (§5, §8)."""
    n = idx.size
    meta = BlockMeta(pos=idx, seq=np.empty(n, np.int64), t=np.empty(n),
                     anchor=np.empty(n, np.int64), fs=np.empty(n), cap=np.empty(n, np.int64),
                     key=np.empty(n, np.int64))
    for i0 in range(0, n, FIELD_SLICE):
        at = slice(i0, i0 + FIELD_SLICE)
        blk = scr.blk[idx[at]]
        rate = blk["rate"]
        raw_offset = blk["offset"]
        old_format = rate == 0  # @26 holds the rate in Hz and there is no offset
        fs_block = np.where(old_format, raw_offset.astype(np.float64), rate_hz(rate))
        fs_block = np.where(fs_block > 0, fs_block, device.fs_nominal_hz)
        frac = blk["frac"]
        frac16 = np.where((frac & 0x8000) != 0, (frac.astype(np.int64) & 0x7FFF) << 1, 0)
        meta.anchor[at] = (np.where(old_format, 0, raw_offset).astype(np.int64)
                           + ((frac16 * fs_block.astype(np.int64)) >> 16))
        meta.t[at] = unpack_timestamps(blk["timestamp"])[0].astype(np.float64) + frac16 / 65536.0
        meta.seq[at] = blk["sequence"]
        meta.fs[at] = fs_block
        meta.cap[at] = _capacity(blk["axes_bps"])
        meta.key[at] = (rate.astype(np.int64) << 8) | blk["axes_bps"]
    return meta


def _duplicate_details(buf: np.ndarray, meta: BlockMeta, chk: BlockChecks) -> np.ndarray:
    """``chk.dropped_detail`` with the duplicates' text: identical copy or other data."""
    detail = chk.dropped_detail.copy()
    dup = np.flatnonzero(chk.duplicate_of >= 0)
    if dup.size:
        a, b = meta.pos[chk.dropped[dup]], meta.pos[chk.duplicate_of[dup]]
        words = buf.view("<u2").reshape(-1, BLOCK_BYTES // 2)
        same = (words[a] == words[b]).all(axis=1)
        detail[dup] = np.char.add(np.where(same, "identical copy of file block ",
                                           "same sequence id, other data than file block "),
                                  b.astype(str))
    return detail


def _ordered_times(path, data_start, meta: BlockMeta, count, order, session, drops, t=None):
    """Times of the blocks ``order`` (indices into ``meta``), dropping blocks that overlap
    other data in time (appended to ``drops`` as (indices, reason, detail)); returns the
    order and :func:`_sample_times` of it (with ``t``: a float64 array of one time per
    sample, written with the times)."""
    for _ in range(10):  # converges in one or two rounds; bounded for safety
        same = order.size == meta.seq.size and bool(
            order[0] == 0 and (np.diff(order) == 1).all())  # the usual file: no copies
        seq, pos, fs, anchor, at, n = (x if same else x[order] for x in (
            meta.seq, meta.pos, meta.fs, meta.anchor, meta.t, count))
        out = _sample_times(seq, session, pos, fs, anchor, at, n,
                            None if t is None else t(int(n.sum())))
        del seq, pos, fs, anchor, at, n
        seg_id, segments, ends = out[2], out[3], out[6]
        fix = _overlapping_blocks(ends[0], ends[1], seg_id, segments)
        if fix is None:
            return order, out
        new_order, drop = fix
        drops.append((order[drop], "time overlaps other data", ""))
        order, session = order[new_order], session[new_order]
        if order.size == 0:
            raise CwaFormatError(path, data_start, "no data block with a usable time")
    raise CwaFormatError(path, data_start, "the blocks' times cannot be put in order "
                         "(segments keep overlapping); please report this file")


def _block_tables(scr: _Screen, meta: BlockMeta, chk: BlockChecks, dup_detail, drops):
    """``skipped_blocks`` (every block not used, with its reason) and ``block_order``."""
    parts = [(scr.skip_pos, scr.skip_reason, scr.skip_detail),
             (meta.pos[chk.dropped], chk.dropped_reason, dup_detail)]
    parts += [(meta.pos[i], np.full(i.size, r, dtype=object), np.full(i.size, d, dtype=object))
              for i, r, d in drops]
    pos = np.concatenate([q[0] for q in parts])
    o = np.argsort(pos, kind="stable")
    skipped = _skip_table(pos[o], scr.offsets(pos[o]), np.concatenate([q[1] for q in parts])[o],
                          np.concatenate([q[2] for q in parts])[o])
    dup = np.flatnonzero(chk.duplicate_of >= 0)
    rows = np.r_[chk.dropped[dup], chk.reordered].astype(np.int64)
    order_df = pd.DataFrame({
        "file_block": meta.pos[rows].astype(np.int64),
        "offset_bytes": scr.offsets(meta.pos[rows]),
        "sequence_id": meta.seq[rows].astype(np.int64),
        "action": ["dropped"] * dup.size + ["reordered"] * chk.reordered.size,
        "reason": np.r_[
            np.char.add("duplicate sequence id: ", dup_detail[dup].astype(str)),
            np.char.mod("out of order: found after sequence id %d", chk.reordered_after)],
    }).sort_values("file_block", kind="stable").reset_index(drop=True)
    return skipped, order_df


def _gap_table(segments: pd.DataFrame, seg_reason) -> pd.DataFrame:
    """One row per break between segments: from one period after the end of a segment to
    the start of the next."""
    g0 = (segments["t_end_s"] + 1.0 / segments["fs_hz"]).to_numpy()[:-1]
    return pd.DataFrame({
        "t_start_s": g0,
        "duration_s": segments["t_start_s"].to_numpy()[1:] - g0,
        "after_sample": segments["start"].to_numpy()[1:].astype(np.int64),
        "reason": np.asarray(seg_reason[1:], dtype=object).astype(str),
    })


@dataclass
class _Plan:
    """Everything the reader knows before it decodes a sample: the used blocks in their
    final order, the sample clock, the tables and the QC (without clipping counts)."""

    rec: Recording  # blocks, segments, device, qc, source; t_s, acc_g, gyr_dps empty
    clock: Clock
    pos: np.ndarray  # file block of each used block, in sample order
    start: np.ndarray  # its first sample
    n_per: np.ndarray  # its sample count
    seq: np.ndarray  # its sequence id
    packing: np.ndarray  # its numAxesBPS (§6)
    light_scale: np.ndarray  # its light and scale codes (§7)
    rate: np.ndarray  # its rate code (§5)
    swap_n: int  # initial samples of a logging run stored (A, G) (§10)
    gyro: bool  # whether any used block holds gyroscope samples


def _read(path: str, raw: np.ndarray, p: ReadParams) -> Recording:
    """The stages of :func:`read_cwa` on the file's bytes."""
    t = None

    def times(n):
        nonlocal t
        t = np.empty(n, dtype=np.float64)
        return t

    def screen(buf, data_start):
        return buf, _screen_blocks(path, buf, data_start)

    plan = _plan(path, raw, p, screen, times)
    rec = plan.rec
    acc, gyr, clipped_acc, clipped_gyr, _, _ = _decode_samples(
        _block_region_view(raw, rec.qc["data_start_bytes"]), plan.pos, plan.start,
        plan.n_per, plan.packing, plan.light_scale, plan.rate, plan.seq, plan.swap_n)
    msgs = rec.qc["warnings"]
    if clipped_acc.any() or clipped_gyr.any():
        msgs.append(
            f"full-scale (clipped) samples: accelerometer {clipped_acc.tolist()}, "
            f"gyroscope {clipped_gyr.tolist()} (x, y, z)"
        )
    rec.qc.update(clipped_acc=clipped_acc.tolist(), clipped_gyr=clipped_gyr.tolist())
    warn_messages(path, msgs)
    return replace(rec, t_s=t, acc_g=acc, gyr_dps=gyr)


def warn_messages(path: str, msgs: list[str]) -> None:
    """Issue the reader's messages as :class:`CwaWarning` (not the swap correction)."""
    for m in msgs:
        if not m.startswith("corrected"):
            warnings.warn(f"{path}: {m}", CwaWarning, stacklevel=4)


def _block_region_view(raw: np.ndarray, data_start: int) -> np.ndarray:
    """The data blocks of the file's bytes as a plain uint8 view (whole blocks)."""
    n_blocks = max(0, (raw.size - data_start) // BLOCK_BYTES)
    return np.asarray(raw[data_start: data_start + n_blocks * BLOCK_BYTES])


def _plan(path: str, raw: np.ndarray, p: ReadParams, screen, times) -> _Plan:
    """Every stage of :func:`read_cwa` but the samples' decoding.

    ``screen(buf, data_start) -> (buf, _Screen)``: the screening of the data region (the
    whole region at once, or range by range); ``times(n)``: a float64 array for the times
    of the ``n`` samples, or None to keep only the clock (a chunked read).
    """
    msgs: list[str] = []
    conflicts: list[dict] = []
    # header, block region, screening, header against blocks
    device, fields = _read_header(path, raw)
    data_start, n_blocks, truncated, buf = _block_region(path, raw, fields["packet_length"],
                                                         msgs, conflicts)
    buf, scr = screen(buf, data_start)
    idx = np.flatnonzero(scr.accept)
    if idx.size == 0:
        raise CwaFormatError(
            path, data_start,
            f"no readable data block: {n_blocks} blocks, {int(scr.skipped.sum())} failed their "
            f"checks, {scr.n_erased} erased, {scr.n_other_nonzero} of another "
            "type",
        )
    device, n_session_other = _reconcile_header(device, fields, scr.blk, idx, msgs, conflicts)

    # block consistency and time
    blk = scr.blk
    meta = _block_meta(scr, idx, device)
    chk = check_blocks(meta, time_tolerance_s=p.time_tolerance_s,
                       rate_tolerance=p.rate_tolerance, min_run_blocks=p.min_run_blocks)
    drops: list = []
    order, (clock, start, seg_id, segments, seg_reason, notes, ends) = _ordered_times(
        path, data_start, meta, blk["count"][idx].astype(np.int64), chk.order, chk.session,
        drops, times)
    msgs.extend(notes)
    pos = idx[order]
    n_per = blk["count"][pos].astype(np.int64)
    seq = meta.seq[order]
    skipped_df, order_df = _block_tables(scr, meta, chk, _duplicate_details(buf, meta, chk),
                                         drops)
    if len(skipped_df):
        summary = skipped_df["reason"].value_counts().to_dict()
        msgs.append(
            f"skipped {len(skipped_df)} of {n_blocks} blocks ({summary}); first at byte offset "
            f"{int(skipped_df['offset_bytes'].iloc[0])}"
        )
    if chk.reordered.size:
        msgs.append(f"{chk.reordered.size} blocks were out of order and were put in sequence "
                    f"order (first at file block {int(idx[chk.reordered].min())})")

    # what the samples will hold
    swap_n = ax6_swap_samples(device.firmware) if device.hardware_type == AX6_HARDWARE else 0
    if not p.correct_ax6_swap:
        swap_n = 0
    packing = blk["axes_bps"][pos]
    has_gyro = np.isin(packing, [0x62, 0x92])
    swapped = _swapped_samples(packing, seq, n_per, swap_n)
    if swapped:
        msgs.append(
            f"corrected the AX6 firmware {device.firmware} initial axis swap in {swapped} samples"
        )
    if has_gyro.any() and not has_gyro.all():
        msgs.append(
            f"{int((~has_gyro).sum())} blocks hold no gyroscope samples; their gyro is NaN"
        )
    if (packing == 0x92).any():
        msgs.append("magnetometer samples (9-axis blocks) are not kept")

    # gaps, per-block table and QC
    gaps = _gap_table(segments, seg_reason)
    if len(gaps):
        msgs.append(
            f"{len(gaps)} gap(s) between {len(segments)} segments, "
            f"{float(gaps['duration_s'].clip(lower=0).sum()):.3f} s in total "
            f"({gaps['reason'].value_counts().to_dict()})"
        )
    temp_c = (blk["temperature"][pos].astype(np.int64) & 0x3FF) * 75.0 / 256.0 - 50.0
    blocks = pd.DataFrame(
        {
            "file_block": pos,
            "offset_bytes": scr.offsets(pos),
            "sequence_id": seq,
            "sample_start": start,
            "sample_count": n_per,
            "t_s": ends[0],
            "temp_c": temp_c.astype(np.float32),
            "battery_v": ((blk["battery"][pos].astype(np.float64) + 512.0) * 6000.0 / 1024.0
                          / 1000.0),
            "light": (blk["light_scale"][pos] & 0x3FF).astype(np.int16),
            "events": blk["events"][pos].astype(np.uint8),
            "segment": seg_id,
        }
    )
    qc = {
        "n_blocks_in_file": int(n_blocks),
        "n_blocks_read": int(pos.size),
        "n_blocks_skipped": int(len(skipped_df)),
        "skipped_blocks": skipped_df,
        "n_blocks_erased": scr.n_erased,
        "n_blocks_other_type": scr.n_other_nonzero,
        "truncated_bytes": int(truncated),
        "gaps": gaps,
        "ax6_swap_corrected_samples": int(swapped),
        "clipped_acc": None,
        "clipped_gyr": None,
        "temp_range_c": (float(temp_c.min()), float(temp_c.max())),
        "data_start_bytes": int(data_start),
        "header_conflicts": conflicts,
        "n_blocks_session_mismatch": int(n_session_other),
        "n_blocks_bad_time": int((skipped_df["reason"] == REASON_TIME).sum()),
        "n_blocks_duplicate": int((chk.duplicate_of >= 0).sum()),
        "n_blocks_out_of_order": int(chk.reordered.size),
        "block_order": order_df,
        "warnings": msgs,
    }
    empty = np.zeros((0, 3), np.float32)
    rec = Recording(t_s=np.zeros(0), acc_g=empty, gyr_dps=empty if has_gyro.any() else None,
                    blocks=blocks, segments=segments, device=device, qc=qc, source=path)
    return _Plan(rec=rec, clock=clock, pos=pos, start=start, n_per=n_per, seq=seq,
                 packing=packing, light_scale=blk["light_scale"][pos], rate=blk["rate"][pos],
                 swap_n=swap_n, gyro=bool(has_gyro.any()))


def _swapped_samples(packing, seq, n_per, swap_n) -> int:
    """Samples whose AX6 axis swap is undone (§10): the first ``swap_n`` of each logging
    run in the 6- and 9-axis blocks (as :func:`_decode_samples` counts them)."""
    if not swap_n:
        return 0
    n = 0
    for pk in (0x62, 0x92):
        sel = packing == pk
        c = PACKINGS[pk][2]
        n += int(np.clip(swap_n - seq[sel].astype(np.int64) * c, 0, n_per[sel]).sum())
    return n
