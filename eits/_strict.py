"""One rule for every step's parameter dataclass: built from a mapping, a misspelt name
raises :class:`KeyError` naming it and the known names (as vqf's parameter handling does)."""

from __future__ import annotations

from dataclasses import fields


def from_dict(cls, d: dict):
    """``cls(**d)``; an unknown key raises KeyError naming it and the known keys."""
    names = {f.name for f in fields(cls)}
    bad = set(d) - names
    if bad:
        raise KeyError(f"{cls.__name__}: unknown key(s) {sorted(bad)}; known {sorted(names)}")
    return cls(**d)
