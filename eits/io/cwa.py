"""Vectorised reader for Axivity AX3/AX6 ``.cwa`` files.

The format is described in ``docs/CWA_FORMAT.md`` of the shared material (sections
are cited as §n below). The reader works on the whole file at once as an array of
512-byte blocks: no Python loop runs per sample or per block.
"""

from __future__ import annotations

import os
import warnings
from urllib.parse import unquote_plus

import numpy as np
import pandas as pd

from eits.io._kernels import decode_int16, decode_packed, empty_counts, fill_times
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


class CwaFormatError(ValueError):
    """A .cwa file cannot be read: names the file, the byte offset and the reason."""

    def __init__(self, path: str, offset: int | None, reason: str):
        self.path = str(path)
        self.offset = offset
        self.reason = reason
        where = f" at byte offset {offset}" if offset is not None else ""
        super().__init__(f"{self.path}{where}: {reason}")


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
        False where the value is 0 (unknown), 0xFFFFFFFF or a field is out of range.
    """
    p = np.asarray(packed, dtype=np.uint32).astype(np.int64)
    year = 2000 + ((p >> 26) & 0x3F)
    month = (p >> 22) & 0x0F
    day = (p >> 17) & 0x1F
    hour = (p >> 12) & 0x1F
    minute = (p >> 6) & 0x3F
    second = p & 0x3F
    valid = (
        (p != 0) & (p != 0xFFFFFFFF) & (month >= 1) & (month <= 12) & (day >= 1)
        & (hour < 24) & (minute < 60) & (second < 60)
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


def _parse_header(path: str, raw: np.ndarray) -> tuple[DeviceInfo, int]:
    """Header block (§3). Returns the device info and the byte offset of the first data block."""
    if raw.size == 0:
        raise CwaFormatError(path, 0, "the file is empty; is this the right file?")
    if raw.size < 64 or int(raw[:2].view("<u2")[0]) != HEADER_MD:
        raise CwaFormatError(
            path, 0, "not a .cwa file: it does not start with the 'MD' header block"
        )
    h = raw[: min(raw.size, HEADER_BYTES)].tobytes().ljust(HEADER_BYTES, b"\x00")

    def u(off, n):
        return int.from_bytes(h[off : off + n], "little")

    packet_length = u(2, 2)
    data_start = -(-(packet_length + 4) // BLOCK_BYTES) * BLOCK_BYTES
    hw = u(4, 1)
    upper = u(11, 2)
    device_id = u(5, 2) | ((0 if upper == 0xFFFF else upper) << 16)
    sensor_config = u(35, 1)
    rate_code = u(36, 1)
    if sensor_config in (0x00, 0xFF):
        gyr_range = None
    else:
        n = sensor_config & 0x0F
        gyr_range = 8000.0 / (1 << n) if n else 2000.0
    info = DeviceInfo(
        device_id=device_id,
        session_id=u(7, 4),
        hardware_type=hw,
        hardware="AX6" if hw == AX6_HARDWARE else "AX3",
        firmware=u(41, 1),
        fs_nominal_hz=float(rate_hz(np.array([rate_code]))[0]),
        acc_range_g=float(acc_range_g(np.array([rate_code]))[0]),
        gyr_range_dps=gyr_range,
        logging_start=_timestamp_text(u(13, 4)),
        logging_end=_timestamp_text(u(17, 4)),
        annotations=_parse_annotation(h[64:512]),
    )
    return info, data_start


# --------------------------------------------------------------------------- reader
def read_cwa(path: str | os.PathLike, *, correct_ax6_swap: bool = True) -> Recording:
    """Read an Axivity AX3 or AX6 ``.cwa`` file.

    Parameters
    ----------
    path : str or path-like
        The file.
    correct_ax6_swap : bool, default True
        Undo the AX6 firmware's initial accelerometer/gyroscope swap (firmware <= 55,
        CWA_FORMAT §10): the first 128 (fw <= 53) or 1024 (fw 54-55) samples of each
        logging run are stored accelerometer-first.

    Returns
    -------
    Recording
        Samples as float32 (acc in g, gyro in deg/s), per-sample times from the
        block timestamps, per-block temperature, battery, light and events, and
        ``qc`` with the keys:

        ``n_blocks_in_file``, ``n_blocks_read``, ``n_blocks_skipped`` and
        ``skipped_blocks`` (DataFrame: file_block, offset_bytes, reason);
        ``n_blocks_erased`` and ``n_blocks_other_type`` (unwritten sectors and
        non-data blocks, not errors); ``gaps`` (DataFrame: t_start_s, duration_s,
        after_sample, reason); ``truncated_bytes``; ``ax6_swap_corrected_samples``;
        ``clipped_acc`` and ``clipped_gyr`` (full-scale samples per axis);
        ``temp_range_c``; ``warnings`` (list of str, also issued as
        :class:`CwaWarning`).

    Raises
    ------
    CwaFormatError
        Empty file, not a .cwa file, header only, no readable data block, or a valid
        block with an unknown sample packing.

    Notes
    -----
    Time (§8): each accepted block gives an anchor: sample index
    ``start + offset + ((frac16 * int(fs)) >> 16)`` is at time
    ``T + frac16 / 65536`` (with no fractional field, index ``start + offset`` is
    at ``T``). Sample times are interpolated linearly between the anchors of a
    segment, so they follow the true, drifting rate; never ``n / fs``. A segment
    ends at a skipped block, a sequence restart, a change of rate or a jump in
    time; each break is a gap in ``qc["gaps"]``. Data keep their file order, so
    later data never overwrite earlier data.

    Blocks whose 16-bit word sum is not 0 (§9) are skipped whole.
    """
    path = os.fspath(path)
    try:
        size = os.path.getsize(path)
        # a read-only memory map of the page cache: no copy of the file into fresh memory
        raw = np.memmap(path, dtype=np.uint8, mode="r") if size else np.zeros(0, np.uint8)
    except OSError as exc:
        raise CwaFormatError(path, None, f"cannot open the file: {exc.strerror}") from exc
    device, data_start = _parse_header(path, raw)
    msgs: list[str] = []
    n_blocks = max(0, (raw.size - data_start) // BLOCK_BYTES)
    truncated = max(0, raw.size - data_start - n_blocks * BLOCK_BYTES)
    if truncated:
        msgs.append(
            f"the last {truncated} bytes at offset {data_start + n_blocks * BLOCK_BYTES} are "
            "a truncated block and were dropped"
        )
    if n_blocks == 0:
        raise CwaFormatError(
            path, data_start, "header only: the file holds no data blocks (was the device "
            "downloaded before it recorded?)"
        )
    buf = np.asarray(raw[data_start : data_start + n_blocks * BLOCK_BYTES])  # plain view
    blk = buf.view(BLOCK_DTYPE)
    words = buf.view("<u2").reshape(n_blocks, BLOCK_BYTES // 2)
    offsets = data_start + BLOCK_BYTES * np.arange(n_blocks, dtype=np.int64)

    is_ax = blk["header"] == BLOCK_AX
    erased = blk["header"] == 0xFFFF
    other = ~is_ax & ~erased
    checksum_ok = (words.sum(axis=1, dtype=np.uint32) & 0xFFFF) == 0
    ts_sec, ts_ok = unpack_timestamps(blk["timestamp"])
    axes_bps = blk["axes_bps"]
    length_ok = blk["length"] == 508
    good = is_ax & checksum_ok & length_ok
    known = np.isin(axes_bps, list(PACKINGS))
    unknown = good & ~known
    if unknown.any():
        k = int(np.flatnonzero(unknown)[0])
        raise CwaFormatError(
            path, int(offsets[k]),
            f"data block {k} has an unknown sample packing numAxesBPS=0x{int(axes_bps[k]):02X} "
            f"(known: {', '.join(f'0x{p:02X}' for p in PACKINGS)})",
        )
    cap = np.zeros(n_blocks, dtype=np.int64)
    for packing, (_, _, c) in PACKINGS.items():
        cap[axes_bps == packing] = c
    count = blk["count"].astype(np.int64)
    count_ok = count <= cap
    blk["rate"]
    accept = good & ts_ok & count_ok & (count > 0)

    reasons = np.full(n_blocks, "", dtype=object)
    reasons[is_ax & ~checksum_ok] = "checksum"
    reasons[is_ax & checksum_ok & ~length_ok] = "packet length"
    reasons[good & ~ts_ok] = "invalid timestamp"
    reasons[good & ts_ok & ~count_ok] = "sample count larger than the block holds"
    reasons[good & ts_ok & count_ok & (count == 0)] = "no samples"
    skipped = is_ax & ~accept
    other_nonzero = other & (blk["header"] != 0)
    zero_blocks = other & ~other_nonzero
    reasons[zero_blocks] = "zeroed block"
    skipped |= zero_blocks
    skipped_df = pd.DataFrame(
        {
            "file_block": np.flatnonzero(skipped),
            "offset_bytes": offsets[skipped],
            "reason": reasons[skipped].astype(str),
        }
    )
    if len(skipped_df):
        summary = skipped_df["reason"].value_counts().to_dict()
        msgs.append(
            f"skipped {len(skipped_df)} of {n_blocks} blocks ({summary}); first at byte offset "
            f"{int(skipped_df['offset_bytes'].iloc[0])}"
        )

    idx = np.flatnonzero(accept)
    if idx.size == 0:
        raise CwaFormatError(
            path, data_start,
            f"no readable data block: {n_blocks} blocks, {int(skipped.sum())} failed their checks, "
            f"{int(erased.sum())} erased, {int(other_nonzero.sum())} of another type",
        )
    b = {name: blk[name][idx] for name in BLOCK_DTYPE.names}  # fields only, no block copy
    n_per = count[idx]
    packing = axes_bps[idx]
    old_format = b["rate"] == 0
    fs_block = np.where(old_format, b["offset"].astype(np.float64), rate_hz(b["rate"]))
    fs_block = np.where(fs_block > 0, fs_block, device.fs_nominal_hz)
    offset = np.where(old_format, 0, b["offset"]).astype(np.int64)

    # ------------------------------------------------------------------ samples
    start = np.zeros(idx.size, dtype=np.int64)
    np.cumsum(n_per[:-1], out=start[1:])
    n_total = int(n_per.sum())
    light_scale = b["light_scale"].astype(np.int64)
    acc_code = (light_scale >> 13) & 0x7
    gyr_code = (light_scale >> 10) & 0x7
    acc_scale = 1.0 / (1 << (8 + acc_code)).astype(np.float64)  # g per count, §7
    gyr_range_block = np.where(gyr_code == 0, 2000.0, 8000.0 / (1 << gyr_code))
    gyr_scale = gyr_range_block / 32768.0  # dps per count, §7
    has_gyro = np.isin(packing, [0x62, 0x92])
    acc = np.empty((n_total, 3), dtype=np.float32)
    if has_gyro.all():
        gyr = np.empty((n_total, 3), dtype=np.float32)  # every sample is written below
    elif has_gyro.any():
        gyr = np.full((n_total, 3), np.nan, dtype=np.float32)
    else:
        gyr = None
    clipped_acc, clipped_gyr = empty_counts(), empty_counts()
    swap_n = ax6_swap_samples(device.firmware) if device.hardware_type == AX6_HARDWARE else 0
    if not correct_ax6_swap:
        swap_n = 0
    acc_full = (acc_range_g(b["rate"]) / acc_scale).astype(np.int64)  # counts at full scale
    swapped = 0
    i16 = buf.view("<i2")
    for pk in np.unique(packing):  # at most four packings: not a loop over blocks
        sel = np.flatnonzero(packing == pk)
        axes, bps, c = PACKINGS[int(pk)]
        if pk == 0x30:
            decode_packed(buf.view("<u2"), idx[sel], start[sel], n_per[sel], acc_scale[sel],
                          acc_full[sel], acc, clipped_acc)
            continue
        n_swap = np.zeros(sel.size, dtype=np.int64)
        if axes >= 6 and swap_n:
            n_swap = np.clip(swap_n - b["sequence"][sel].astype(np.int64) * c, 0, n_per[sel])
            swapped += int(n_swap.sum())
        decode_int16(
            i16, idx[sel], start[sel], n_per[sel], bps // 2, 3 if axes >= 6 else 0,
            0 if axes >= 6 else -1, acc_scale[sel], gyr_scale[sel], acc_full[sel], n_swap,
            acc, gyr if gyr is not None else acc, clipped_acc, clipped_gyr,
        )
    if swapped:
        msgs.append(
            f"corrected the AX6 firmware {device.firmware} initial axis swap in {swapped} samples"
        )
    if gyr is not None and not has_gyro.all():
        msgs.append(
            f"{int((~has_gyro).sum())} blocks hold no gyroscope samples; their gyro is NaN"
        )
    if (packing == 0x92).any():
        msgs.append("magnetometer samples (9-axis blocks) are not kept")

    # ------------------------------------------------------------------ time
    frac_on = (b["frac"] & 0x8000) != 0
    frac16 = np.where(frac_on, (b["frac"].astype(np.int64) & 0x7FFF) << 1, 0)
    anchor_idx = start + offset + ((frac16 * fs_block.astype(np.int64)) >> 16)
    anchor_t = ts_sec[idx].astype(np.float64) + frac16 / 65536.0

    brk = np.zeros(idx.size, dtype=bool)
    brk[0] = True
    reason_brk = np.full(idx.size, "", dtype=object)
    file_jump = np.diff(idx) != 1
    seq = b["sequence"].astype(np.int64)
    restart = np.diff(seq) < 0
    seq_jump = (np.diff(seq) != 1) & ~restart
    rate_change = np.diff(fs_block) != 0
    da = np.diff(anchor_idx) / fs_block[1:]
    dt = np.diff(anchor_t)
    time_jump = (dt > 1.1 * da + 0.25) | (dt < 0.9 * da - 0.25)
    for cond, why in (
        (time_jump, "time jump"), (rate_change, "rate change"), (seq_jump, "missing blocks"),
        (file_jump, "skipped blocks"), (restart, "logging restarted"),
    ):
        reason_brk[1:][cond] = why
        brk[1:] |= cond
    seg_id = np.cumsum(brk) - 1
    seg_first = np.flatnonzero(brk)
    seg_last = np.append(seg_first[1:] - 1, idx.size - 1)

    t = np.empty(n_total, dtype=np.float64)
    seg_rows = []
    fallback_fs = None
    for k0, k1 in zip(seg_first, seg_last, strict=True):  # one pass per segment
        a_i = anchor_idx[k0 : k1 + 1].astype(np.float64)
        a_t = anchor_t[k0 : k1 + 1]
        keep = np.ones(a_i.size, dtype=bool)
        keep[1:] = (np.diff(a_i) > 0) & (np.diff(a_t) > 0)
        a_i, a_t = a_i[keep], a_t[keep]
        s0, s1 = int(start[k0]), int(start[k1] + n_per[k1])
        if a_i.size >= 2:
            fs_eff = float((a_i[-1] - a_i[0]) / (a_t[-1] - a_t[0]))
        else:
            fs_eff = fallback_fs or float(fs_block[k0])
        # beyond the first/last anchor: the local rate over >= 1 s of anchors (the rate drifts)
        fs_lo, fs_hi = fs_eff, fs_eff
        if a_i.size >= 2:
            m = min(int(np.searchsorted(a_t, a_t[0] + 1.0)), a_i.size - 1)
            fs_lo = (a_i[m] - a_i[0]) / (a_t[m] - a_t[0])
            m = max(int(np.searchsorted(a_t, a_t[-1] - 1.0, side="right")) - 1, 0)
            fs_hi = (a_i[-1] - a_i[m]) / (a_t[-1] - a_t[m]) if m < a_i.size - 1 else fs_eff
        fill_times(t, s0, s1, a_i, a_t, float(fs_lo), float(fs_hi))
        if a_i.size >= 2 and fallback_fs is None:
            fallback_fs = fs_eff
        seg_rows.append((s0, s1, t[s0], t[s1 - 1], s1 - s0, fs_eff))
    segments = pd.DataFrame(
        seg_rows, columns=["start", "stop", "t_start_s", "t_end_s", "n_samples", "fs_hz"]
    )
    gap_rows = []
    for s in range(1, len(segments)):
        prev, cur = segments.iloc[s - 1], segments.iloc[s]
        g0 = prev.t_end_s + 1.0 / prev.fs_hz
        gap_rows.append((g0, cur.t_start_s - g0, int(cur.start), reason_brk[seg_first[s]]))
    gaps = pd.DataFrame(gap_rows, columns=["t_start_s", "duration_s", "after_sample", "reason"])
    if len(gaps):
        msgs.append(
            f"{len(gaps)} gap(s) between {len(segments)} segments, "
            f"{float(gaps['duration_s'].clip(lower=0).sum()):.3f} s in total "
            f"({gaps['reason'].value_counts().to_dict()})"
        )
        if (gaps["duration_s"] < 0).any():
            msgs.append("time goes backwards at a segment boundary; samples kept in file order")

    temp_c = (b["temperature"].astype(np.int64) & 0x3FF) * 75.0 / 256.0 - 50.0
    blocks = pd.DataFrame(
        {
            "file_block": idx,
            "offset_bytes": offsets[idx],
            "sequence_id": seq,
            "sample_start": start,
            "sample_count": n_per,
            "t_s": t[start],
            "temp_c": temp_c.astype(np.float32),
            "battery_v": ((b["battery"].astype(np.float64) + 512.0) * 6000.0 / 1024.0 / 1000.0),
            "light": (b["light_scale"] & 0x3FF).astype(np.int16),
            "events": b["events"].astype(np.uint8),
            "segment": seg_id,
        }
    )
    if clipped_acc.any() or clipped_gyr.any():
        msgs.append(
            f"full-scale (clipped) samples: accelerometer {clipped_acc.tolist()}, "
            f"gyroscope {clipped_gyr.tolist()} (x, y, z)"
        )
    qc = {
        "n_blocks_in_file": int(n_blocks),
        "n_blocks_read": int(idx.size),
        "n_blocks_skipped": int(len(skipped_df)),
        "skipped_blocks": skipped_df,
        "n_blocks_erased": int(erased.sum()),
        "n_blocks_other_type": int(other_nonzero.sum()),
        "truncated_bytes": int(truncated),
        "gaps": gaps,
        "ax6_swap_corrected_samples": int(swapped),
        "clipped_acc": clipped_acc.tolist(),
        "clipped_gyr": clipped_gyr.tolist(),
        "temp_range_c": (float(temp_c.min()), float(temp_c.max())),
        "warnings": msgs,
    }
    for m in msgs:
        if not m.startswith("corrected"):
            warnings.warn(f"{path}: {m}", CwaWarning, stacklevel=2)
    return Recording(
        t_s=t,
        acc_g=acc,
        gyr_dps=gyr,
        blocks=blocks,
        segments=segments,
        device=device,
        qc=qc,
        source=path,
    )
