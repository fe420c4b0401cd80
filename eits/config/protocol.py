"""The study's protocol, ``[study.protocol]``: the device settings every recording of the
study should have (rate, ranges, gyroscope on or off, device type), compared with each
recording's header. A sensor set to 25 Hz or +-2 g by mistake is said on the patient's
page and in the study's quality table, not taken silently."""

from __future__ import annotations

import math

from eits.config.entries import ConfigError

#: The keys of ``[study.protocol]`` and what each compares (all optional).
PROTOCOL_KEYS = {
    "device": "the device type of the header, e.g. \"AX6\" (AX3, AX6, GENEActiv, ActiGraph)",
    "fs_hz": "the configured sample rate, Hz",
    "acc_range_g": "the accelerometer's range, +- g",
    "gyroscope": "whether the gyroscope records (true or false)",
    "gyr_range_dps": "the gyroscope's range, +- deg/s",
}


def check_protocol(where: str, t) -> dict:
    """The ``[study.protocol]`` table, checked: known keys, each of its type."""
    if not isinstance(t, dict):
        raise ConfigError(f"{where}: expected a table like {{ fs_hz = 100, acc_range_g = 8 }}, "
                          f"found {t!r}")
    unknown = sorted(set(t) - set(PROTOCOL_KEYS))
    if unknown:
        raise ConfigError(f"{where}: unknown key(s) {unknown}; known: {sorted(PROTOCOL_KEYS)}")
    out = {}
    for k, v in t.items():
        if k == "device":
            ok = isinstance(v, str) and 0 < len(v) <= 32
        elif k == "gyroscope":
            ok = isinstance(v, bool)
        else:
            ok = (isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)
                  and v > 0)
        if not ok:
            raise ConfigError(f"{where}.{k}: expected {PROTOCOL_KEYS[k]}, found {v!r}")
        out[k] = v
    return out


def protocol_mismatches(protocol: dict, device, has_gyroscope: bool) -> list[str]:
    """What a recording's header (``device``: :class:`eits.io.DeviceInfo`) says that the
    protocol does not, one short text each ("sample rate 25 Hz, protocol 100 Hz");
    empty when it agrees or there is no protocol. A rate agrees within 1 %."""
    out = []
    if not protocol:
        return out
    want = protocol.get("device")
    hw = str(getattr(device, "hardware", "") or "")
    if want is not None and hw.lower() != want.lower():
        out.append(f"device {hw or 'unknown'}, protocol {want}")
    fs = getattr(device, "fs_nominal_hz", None)
    if "fs_hz" in protocol and (fs is None or abs(fs - protocol["fs_hz"]) >
                                0.01 * protocol["fs_hz"]):
        out.append(f"sample rate {fs:g} Hz, protocol {protocol['fs_hz']:g} Hz" if fs else
                   f"sample rate unknown, protocol {protocol['fs_hz']:g} Hz")
    acc = getattr(device, "acc_range_g", None)
    if "acc_range_g" in protocol and acc != protocol["acc_range_g"]:
        out.append(f"accelerometer range +-{acc:g} g, protocol +-{protocol['acc_range_g']:g} g"
                   if acc else "accelerometer range unknown, protocol "
                   f"+-{protocol['acc_range_g']:g} g")
    if "gyroscope" in protocol and bool(protocol["gyroscope"]) != has_gyroscope:
        out.append(f"gyroscope {'on' if has_gyroscope else 'off'}, protocol "
                   f"{'on' if protocol['gyroscope'] else 'off'}")
    gyr = getattr(device, "gyr_range_dps", None)
    if "gyr_range_dps" in protocol and has_gyroscope and gyr != protocol["gyr_range_dps"]:
        out.append(f"gyroscope range +-{gyr:g} deg/s, protocol "
                   f"+-{protocol['gyr_range_dps']:g} deg/s" if gyr else
                   f"gyroscope range unknown, protocol +-{protocol['gyr_range_dps']:g} deg/s")
    return out
