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


def _anchors(t_anchor: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Whole seconds and the fractional-second field (2/65536 s steps) of each block's
    anchor time (§8)."""
    t_int = np.floor(t_anchor).astype(np.int64)
    frac16 = np.round((t_anchor - t_int) * 32768.0).astype(np.int64) * 2
    carry = frac16 >= 65536
    t_int[carry] += 1
    frac16[carry] = 0
    return t_int, frac16


class CwaWriter:
    """An AX6 ``.cwa`` file written a stretch of samples at a time, in bounded memory: the
    blocks of :func:`write_cwa` (which writes through it), from samples that need never be
    held whole (a simulated recording of days, :mod:`eits.simulate`).

    ``device`` (:class:`~eits.io.DeviceInfo`) gives the header; ``gyroscope`` False: the
    3-axis file of an AX6 with its gyroscope off; ``light`` the light field of every
    block. :meth:`write` takes consecutive samples
    with their times and the temperature of each block that starts among them (blocks of
    :attr:`samples_per_block` from sample 0); whole blocks are written at once, the rest
    waits for the next samples or :meth:`close`, which writes the last block. Use as a
    context manager (closed on success; on an error the file is left as written, for the
    caller's temporary path to be removed).
    """

    def __init__(self, path: str | os.PathLike, device, *, gyroscope: bool = True,
                 firmware: int | None = None, anchor_sample: int | None = None,
                 light: int = 0):
        self.device, self.gyro, self.light = device, bool(gyroscope), int(light) & 0x3FF
        self.samples_per_block = SAMPLES_PER_BLOCK if self.gyro else ACC_ONLY_PER_BLOCK
        spb = self.samples_per_block
        self.anchor_sample = spb - 1 if anchor_sample is None else int(anchor_sample)
        self.acc_range = int(device.acc_range_g)
        self.gyr_range = int(device.gyr_range_dps or 2000)
        if self.acc_range not in _ACC_CODE or (self.gyro and self.gyr_range not in _GYR_CODE):
            raise ValueError(f"unsupported ranges +-{self.acc_range} g, +-{self.gyr_range} "
                             "dps for an AX6")
        self.fs = float(device.fs_nominal_hz)
        self.rate_code = _rate_code(self.fs, self.acc_range)
        self.firmware = device.firmware if firmware is None else firmware
        self.session_id = device.session_id
        header = self._header(self.session_id)  # (raises before the file is made)
        self.n_blocks = 0
        self._pending: list[tuple[np.ndarray, ...]] = []
        self._pending_temp: list[np.ndarray] = []
        self._f = open(os.fspath(path), "wb")
        self._f.write(header)

    def _header(self, session_id: int) -> bytes:
        dev = self.device
        h = bytearray(HEADER_BYTES)
        h[0:2] = (0x444D).to_bytes(2, "little")
        h[2:4] = (1020).to_bytes(2, "little")
        h[4] = 0x64
        h[5:7] = (dev.device_id & 0xFFFF).to_bytes(2, "little")
        h[7:11] = (session_id & 0xFFFFFFFF).to_bytes(4, "little")
        h[11:13] = ((dev.device_id >> 16) & 0xFFFF).to_bytes(2, "little")
        h[13:17] = (0).to_bytes(4, "little")
        h[17:21] = (0xFFFFFFFF).to_bytes(4, "little")
        h[35] = _GYR_CODE[self.gyr_range] if self.gyro else 0
        h[36] = self.rate_code
        h[41] = self.firmware
        h[42:44] = (0xFFFF).to_bytes(2, "little")
        ann = "&".join(f"{quote_plus(str(k))}={quote_plus(str(v))}"
                       for k, v in dev.annotations.items())
        ann_b = ann.encode("latin-1")
        if len(ann_b) > 448:
            raise ValueError("header annotation longer than 448 bytes")
        h[64:512] = ann_b.ljust(448, b" ")
        h[512:1024] = b"\xff" * 512
        return bytes(h)

    def write(self, t_s: np.ndarray, acc_g: np.ndarray, gyr_dps: np.ndarray | None,
              temp_c: np.ndarray) -> None:
        """The next samples (times in s, acc in g, rate in deg/s; ``gyr_dps`` None for a
        3-axis file) and ``temp_c``, one value per block that starts among them."""
        if not (np.isfinite(acc_g).all() and (not self.gyro or np.isfinite(gyr_dps).all())):
            raise ValueError("write_cwa: samples must be finite (a .cwa file cannot hold "
                             "NaN)")
        self._pending.append((t_s, acc_g, gyr_dps))
        self._pending_temp.append(np.asarray(temp_c, np.float64))
        held = sum(len(x[0]) for x in self._pending)
        whole = held // self.samples_per_block
        if whole:
            self._flush(whole * self.samples_per_block)

    def _flush(self, m: int) -> None:
        """Write the first ``m`` held samples (whole blocks, or the rest at the end)."""
        cat = [np.concatenate([x[i] for x in self._pending]) if self.gyro or i != 2 else None
               for i in range(3)]
        temp = np.concatenate(self._pending_temp)
        spb = self.samples_per_block
        nb = -(-m // spb)
        self._pending = [tuple(None if x is None else x[m:].copy() for x in cat)]
        self._pending_temp = [temp[nb:].copy()]
        t_s, acc_g, gyr_dps = (None if x is None else x[:m] for x in cat)
        for c0 in range(0, nb, _WRITE_BLOCKS):  # blocks made and written 8 MB at a time
            c1 = min(nb, c0 + _WRITE_BLOCKS)
            s0, s1 = c0 * spb, min(m, c1 * spb)
            self._f.write(self._blocks(t_s[s0:s1], acc_g[s0:s1],
                                       None if gyr_dps is None else gyr_dps[s0:s1],
                                       temp[c0:c1]).tobytes())

    def _blocks(self, t_s, acc_g, gyr_dps, temp) -> np.ndarray:
        """The blocks of these samples (whole blocks but the file's last), numbered on."""
        spb, n = self.samples_per_block, len(t_s)
        nb = -(-n // spb)
        b0 = self.n_blocks
        start = np.arange(nb, dtype=np.int64) * spb
        count = np.minimum(spb, n - start)
        j = np.minimum(self.anchor_sample, count - 1)
        t_int, frac16 = _anchors(t_s[start + j])
        acc_range, gyr_range, gyro = self.acc_range, self.gyr_range, self.gyro
        blocks = np.zeros((nb, BLOCK_BYTES), dtype=np.uint8)
        rec = blocks.view(BLOCK_DTYPE).reshape(nb)
        rec["header"] = 0x5841
        rec["length"] = 508
        rec["frac"] = 0x8000 | (frac16 >> 1)
        rec["session"] = self.session_id & 0xFFFFFFFF
        rec["sequence"] = np.arange(b0, b0 + nb, dtype=np.uint32)
        rec["timestamp"] = pack_timestamps(t_int)
        rec["light_scale"] = ((_ACC_CODE[acc_range] << 13)
                              | ((_GYR_CODE[gyr_range] << 10) if gyro else 0) | self.light)
        rec["temperature"] = np.clip(np.round((temp + 50.0) * 256.0 / 75.0), 0, 1023)
        rec["events"] = 0
        rec["battery"] = 4.0 * 1024 * 1000 / 6000 - 512  # 4.0 V
        rec["rate"] = self.rate_code
        rec["axes_bps"] = 0x62 if gyro else 0x32
        rec["offset"] = j - ((frac16 * int(self.fs)) >> 16)
        rec["count"] = count
        acc_scale = float(1 << (8 + _ACC_CODE[acc_range]))
        samples = np.zeros((nb * spb, 6 if gyro else 3), dtype=np.int16)
        if gyro:
            samples[:n, :3] = np.clip(np.round(gyr_dps * (32768.0 / gyr_range)), -32768, 32767)
        samples[:n, -3:] = np.clip(np.round(acc_g * acc_scale), -32768, 32767)
        blocks[:, 30:510] = samples.reshape(nb, spb * samples.shape[1]).view(
            np.uint8).reshape(nb, 480)
        rec["checksum"] = block_checksum(blocks)
        self.n_blocks += nb
        return blocks

    def close(self, session_id: int | None = None) -> None:
        """Write the last block and close the file. ``session_id``: the session written
        in the header and every block, when it was not known at the start (a simulation
        draws it last): the blocks written are rewritten with it, a range at a time.
        Closing a closed writer does nothing."""
        if self._f.closed:
            return
        rest = sum(len(x[0]) for x in self._pending)
        if rest:
            self._flush(rest)
        if self.n_blocks == 0:
            self._f.close()
            raise ValueError("write_cwa: the recording has no samples")
        if session_id is not None and session_id != self.session_id:
            self.session_id = session_id
            f = self._f
            f.seek(0)
            f.write(self._header(session_id))
            for c0 in range(0, self.n_blocks, _WRITE_BLOCKS):
                c1 = min(self.n_blocks, c0 + _WRITE_BLOCKS)
                f.flush()
                blocks = np.fromfile(f.name, np.uint8, (c1 - c0) * BLOCK_BYTES,
                                     offset=HEADER_BYTES + c0 * BLOCK_BYTES).reshape(
                                         -1, BLOCK_BYTES)
                rec = blocks.view(BLOCK_DTYPE).reshape(-1)
                rec["session"] = session_id & 0xFFFFFFFF
                rec["checksum"] = block_checksum(blocks)
                f.seek(HEADER_BYTES + c0 * BLOCK_BYTES)
                f.write(blocks.tobytes())
        self._f.close()

    def __enter__(self) -> CwaWriter:
        return self

    def __exit__(self, kind, exc, tb) -> None:
        if kind is None:
            self.close()
        else:
            self._f.close()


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
    non-linearity of the time base between anchors. The blocks are made and written
    a range at a time (:class:`CwaWriter`): no copy of the whole recording in counts.
    """
    gyro = recording.gyr_dps is not None
    spb = SAMPLES_PER_BLOCK if gyro else ACC_ONLY_PER_BLOCK
    n = recording.n_samples
    if n == 0:
        raise ValueError("write_cwa: the recording has no samples")
    if not (np.isfinite(recording.acc_g).all()
            and (not gyro or np.isfinite(recording.gyr_dps).all())):
        raise ValueError("write_cwa: samples must be finite (a .cwa file cannot hold NaN)")
    nb = -(-n // spb)
    start = np.arange(nb, dtype=np.int64) * spb
    count = np.minimum(spb, n - start)
    a = spb - 1 if anchor_sample is None else int(anchor_sample)
    # (raises on a year a .cwa cannot hold: before writing)
    pack_timestamps(_anchors(recording.t_s[start + np.minimum(a, count - 1)])[0])
    b = recording.blocks
    if len(b) == nb and np.array_equal(b["sample_start"].to_numpy(), start):
        temp = b["temp_c"].to_numpy(np.float64)  # already one value per 40-sample block
    elif len(b):
        temp = recording.temp_c()[np.minimum(start + spb // 2, n - 1)]
    else:
        temp = np.full(nb, 25.0)
    light = int(b["light"].to_numpy()[0]) if "light" in b and len(b) else 0
    with CwaWriter(path, recording.device, gyroscope=gyro, firmware=firmware,
                   anchor_sample=anchor_sample, light=light) as w:
        step = _WRITE_BLOCKS * spb
        for s0 in range(0, n, step):
            s1 = min(n, s0 + step)
            w.write(recording.t_s[s0:s1], recording.acc_g[s0:s1],
                    recording.gyr_dps[s0:s1] if gyro else None,
                    temp[s0 // spb:-(-s1 // spb)])
