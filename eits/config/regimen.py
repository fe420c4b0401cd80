"""What the surgeon prescribed, ``regimen = { ... }`` in ``[study]`` and, key by key, in a
patient's entry: how long the patient lies supine and how many minutes of each hour may be
spent out of position. Compliance is measured against it (:mod:`eits.regimen`).

Two published regimens: the plain 24 h supine default (``supine_days = 1``, no allowance),
and SUPER-DMEK's 5 days supine, upright only 10 minutes in every hour (Kladny et al., Am J
Ophthalmol 2024; NCT05399095): ``{ supine_days = 5, upright_allowance_min_per_hour = 10 }``.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

from eits.config.entries import ConfigError

#: The keys of a ``regimen`` table, what each means and its allowed range.
REGIMEN_KEYS = {
    "supine_days": ("days of positioning from the end of surgery", 0.0, 30.0),
    "upright_allowance_min_per_hour": ("minutes of each hour allowed out of position", 0.0, 60.0),
    "within_deg": ("the angle of supine that counts as in position, deg", 0.0, 90.0),
}


@dataclass(frozen=True)
class Regimen:
    """A prescribed positioning (module docstring).

    Attributes
    ----------
    supine_days : float, default 1
        How long positioning is prescribed, days from the end of surgery (``> 0``).
    upright_allowance_min_per_hour : float, default 0
        Minutes of each hour since the end of surgery that may be spent beyond
        ``within_deg`` (``0 <= a < 60``): SUPER-DMEK allows 10.
    within_deg : float, default 30
        A head within this of supine is in position, deg (``0 < w <= 90``).
    """

    supine_days: float = 1.0
    upright_allowance_min_per_hour: float = 0.0
    within_deg: float = 30.0

    @property
    def prescribed_h(self) -> float:
        """Hours of prescribed positioning from the end of surgery."""
        return 24.0 * self.supine_days

    def describe(self) -> str:
        """One line for a page: "supine (within 30 deg) for 5 days, up to 10 min of each
        hour out of position"."""
        days = f"{self.supine_days:g} day" + ("" if self.supine_days == 1 else "s")
        allow = (f"up to {self.upright_allowance_min_per_hour:g} min of each hour out of "
                 "position" if self.upright_allowance_min_per_hour else "no time out of position")
        return f"supine (within {self.within_deg:g} deg) for {days}, {allow}"

    def as_dict(self) -> dict:
        return asdict(self)


def check_regimen(where: str, t) -> dict:
    """A ``regimen`` table, checked: known keys, finite numbers in range. Returns the
    keys given (a patient's table overrides the study's key by key)."""
    if not isinstance(t, dict):
        raise ConfigError(f"{where}: expected a table like {{ supine_days = 5, "
                          f"upright_allowance_min_per_hour = 10 }}, found {t!r}")
    unknown = sorted(set(t) - set(REGIMEN_KEYS))
    if unknown:
        raise ConfigError(f"{where}: unknown key(s) {unknown}; known: {sorted(REGIMEN_KEYS)}")
    out = {}
    for k, v in t.items():
        what, lo, hi = REGIMEN_KEYS[k]
        ok = isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)
        # supine_days and within_deg must be above 0; the allowance may be 0, not 60
        if ok and k == "upright_allowance_min_per_hour":
            ok = lo <= v < hi
        elif ok:
            ok = lo < v <= hi
        if not ok:
            raise ConfigError(f"{where}.{k}: expected {what} ({lo:g}-{hi:g}), found {v!r}")
        out[k] = float(v)
    return out


def regimen_of(entry) -> Regimen:
    """The regimen of a patient entry (its ``regimen`` keys over the study's, over the
    default of 24 h supine)."""
    return Regimen(**(getattr(entry, "regimen", None) or {}))
