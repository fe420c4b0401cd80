"""Writer of AX6 6-axis ``.cwa`` files, so simulated recordings go through the real reader."""

from __future__ import annotations

import os
from urllib.parse import quote_plus

import numpy as np

from eits.io.cwa import BLOCK_BYTES, BLOCK_DTYPE, HEADER_BYTES, block_checksum
from eits.io.recording import Recording

SAMPLES_PER_BLOCK = 40  # 6-axis int16 (numAxesBPS 0x62), CWA_FORMAT §6
ACC_ONLY_PER_BLOCK = 80  # 3-axis int16 (numAxesBPS 0x32): an AX6 with its gyroscope off

_ACC_CODE = {16: 3, 8: 4, 4: 5, 2: 6}  # accel scale code A: 1/2^(8+A) g per count, §7
_RANGE_BITS = {16: 0, 8: 1, 4: 2, 2: 3}  # top two bits of the rate code, §5
_GYR_CODE = {2000: 2, 1000: 3, 500: 4, 250: 5, 125: 6}  # 8000/2^G dps, §7
_WRITE_BLOCKS = 1 << 14  # blocks made and written at a time (8 MB)


def pack_timestamps(seconds: np.ndarray) -> np.ndarray:
    """Unix seconds (integer) to packed 32-bit timestamps (§2); years 2000-2063."""
    s = np.asarray(seconds, dtype=np.int64)
    dt = s.astype("datetime64[s]")
    year = dt.astype("datetime64[Y]").astype(np.int64) + 1970
    if (year < 2000).any() or (year > 2063).any():
        raise ValueError("a .cwa timestamp holds years 2000-2063 only")
    month = dt.astype("datetime64[M]").astype(np.int64) % 12 + 1
    day = (dt.astype("datetime64[D]") - dt.astype("datetime64[M]")).astype(np.int64) + 1
    sod = s - dt.astype("datetime64[D]").astype("datetime64[s]").astype(np.int64)
    hour, minute, sec = sod // 3600, (sod // 60) % 60, sod % 60
    return (
        ((year - 2000) << 26) | (month << 22) | (day << 17) | (hour << 12) | (minute << 6) | sec
    ).astype(np.uint32)


def _rate_code(fs_hz: float, acc_range_g: int) -> int:
    n = np.log2(fs_hz / 3200.0) + 15
    if abs(n - round(n)) > 1e-9 or not 6 <= round(n) <= 15:
        raise ValueError(f"{fs_hz} Hz is not a .cwa sample rate (3200 / 2^k Hz, 6.25-3200)")
    return (_RANGE_BITS[acc_range_g] << 6) | int(round(n))


def write_cwa(
    recording: Recording,
    path: str | os.PathLike,
    *,
    firmware: int | None = None,
    anchor_sample: int | None = None,
) -> None:
    """Write a recording as an AX6 ``.cwa`` file: 6-axis (numAxesBPS 0x62, 40 samples a
    block), or, for a recording without a gyroscope (``gyr_dps`` None), the AX6 with its
    gyroscope off (3-axis int16, 0x32, 80 samples a block, sensorConfig 0).

    Parameters
    ----------
    recording : Recording
        Samples with their true times. ``acc_g`` and ``gyr_dps`` are quantised to
        counts at ``recording.device.acc_range_g`` and ``gyr_range_dps`` and clipped
        at full scale. Temperature per block comes from ``recording.temp_c()``.
    path : path-like
        Output file.
    firmware : int, optional
        Firmware revision written in the header (default: the recording's device
        firmware). Firmware <= 55 makes readers expect the initial axis swap, which
        this writer does not imitate.
    anchor_sample : int
        Which sample of each block the timestamp (``T`` + fractional second) is
        taken at (default: the last); ``timestampOffset`` is written to match
        (CWA_FORMAT §8).

    Notes
    -----
    Timestamps carry the fractional-second field (resolution 2/65536 s), so the
    reader recovers each sample's time within one 1/65536 s tick plus the
    non-linearity of the time base between anchors.
    """
    dev = recording.device
    gyro = recording.gyr_dps is not None
    spb = SAMPLES_PER_BLOCK if gyro else ACC_ONLY_PER_BLOCK
    anchor_sample = spb - 1 if anchor_sample is None else int(anchor_sample)
    acc_range = int(dev.acc_range_g)
    gyr_range = int(dev.gyr_range_dps or 2000)
    if acc_range not in _ACC_CODE or (gyro and gyr_range not in _GYR_CODE):
        raise ValueError(f"unsupported ranges +-{acc_range} g, +-{gyr_range} dps for an AX6")
    fs = float(dev.fs_nominal_hz)
    rate_code = _rate_code(fs, acc_range)
    n = recording.n_samples
    if n == 0:
        raise ValueError("write_cwa: the recording has no samples")
    if not (np.isfinite(recording.acc_g).all()
            and (not gyro or np.isfinite(recording.gyr_dps).all())):
        raise ValueError("write_cwa: samples must be finite (a .cwa file cannot hold NaN)")
    nb = -(-n // spb)

    # ---------------------------------------------------------------- header
    h = bytearray(HEADER_BYTES)
    h[0:2] = (0x444D).to_bytes(2, "little")
    h[2:4] = (1020).to_bytes(2, "little")
    h[4] = 0x64
    h[5:7] = (dev.device_id & 0xFFFF).to_bytes(2, "little")
    h[7:11] = (dev.session_id & 0xFFFFFFFF).to_bytes(4, "little")
    h[11:13] = ((dev.device_id >> 16) & 0xFFFF).to_bytes(2, "little")
    h[13:17] = (0).to_bytes(4, "little")
    h[17:21] = (0xFFFFFFFF).to_bytes(4, "little")
    h[35] = _GYR_CODE[gyr_range] if gyro else 0
    h[36] = rate_code
    h[41] = dev.firmware if firmware is None else firmware
    h[42:44] = (0xFFFF).to_bytes(2, "little")
    ann = "&".join(f"{quote_plus(str(k))}={quote_plus(str(v))}" for k, v in dev.annotations.items())
    ann_b = ann.encode("latin-1")
    if len(ann_b) > 448:
        raise ValueError("header annotation longer than 448 bytes")
    h[64:512] = ann_b.ljust(448, b" ")
    h[512:1024] = b"\xff" * 512

    # ---------------------------------------------------------------- block headers
    start = np.arange(nb, dtype=np.int64) * spb
    count = np.minimum(spb, n - start)
    j = np.minimum(anchor_sample, count - 1)
    t_anchor = recording.t_s[start + j]
    t_int = np.floor(t_anchor).astype(np.int64)
    frac16 = np.round((t_anchor - t_int) * 32768.0).astype(np.int64) * 2
    carry = frac16 >= 65536
    t_int[carry] += 1
    frac16[carry] = 0
    stamps = pack_timestamps(t_int)  # (raises on a year a .cwa cannot hold: before writing)
    b = recording.blocks
    if len(b) == nb and np.array_equal(b["sample_start"].to_numpy(), start):
        temp = b["temp_c"].to_numpy(np.float64)  # already one value per 40-sample block
    elif len(b):
        temp = recording.temp_c()[np.minimum(start + spb // 2, n - 1)]
    else:
        temp = np.full(nb, 25.0)
    light = int(b["light"].to_numpy()[0]) & 0x3FF if "light" in b and len(b) else 0
    acc_scale = float(1 << (8 + _ACC_CODE[acc_range]))

    # ---------------------------------------------------------------- blocks, a chunk at a time
    # (the file is written as it is made: no copy of the whole recording in counts)
    with open(os.fspath(path), "wb") as f:
        f.write(bytes(h))
        for b0 in range(0, nb, _WRITE_BLOCKS):
            b1 = min(nb, b0 + _WRITE_BLOCKS)
            blocks = np.zeros((b1 - b0, BLOCK_BYTES), dtype=np.uint8)
            rec = blocks.view(BLOCK_DTYPE).reshape(b1 - b0)
            rec["header"] = 0x5841
            rec["length"] = 508
            rec["frac"] = 0x8000 | (frac16[b0:b1] >> 1)
            rec["session"] = dev.session_id & 0xFFFFFFFF
            rec["sequence"] = np.arange(b0, b1, dtype=np.uint32)
            rec["timestamp"] = stamps[b0:b1]
            rec["light_scale"] = ((_ACC_CODE[acc_range] << 13)
                                  | ((_GYR_CODE[gyr_range] << 10) if gyro else 0) | light)
            rec["temperature"] = np.clip(np.round((temp[b0:b1] + 50.0) * 256.0 / 75.0), 0, 1023)
            rec["events"] = 0
            rec["battery"] = 4.0 * 1024 * 1000 / 6000 - 512  # 4.0 V
            rec["rate"] = rate_code
            rec["axes_bps"] = 0x62 if gyro else 0x32
            rec["offset"] = j[b0:b1] - ((frac16[b0:b1] * int(fs)) >> 16)
            rec["count"] = count[b0:b1]
            s0, s1 = b0 * spb, min(n, b1 * spb)
            samples = np.zeros(((b1 - b0) * spb, 6 if gyro else 3), dtype=np.int16)
            if gyro:
                samples[: s1 - s0, :3] = np.clip(np.round(
                    recording.gyr_dps[s0:s1] * (32768.0 / gyr_range)), -32768, 32767)
            samples[: s1 - s0, -3:] = np.clip(np.round(recording.acc_g[s0:s1] * acc_scale),
                                              -32768, 32767)
            blocks[:, 30:510] = samples.reshape(b1 - b0, spb * samples.shape[1]).view(
                np.uint8).reshape(b1 - b0, 480)
            rec["checksum"] = block_checksum(blocks)
            f.write(blocks.tobytes())
