"""One rule for every setting: a parameter dataclass is built from a mapping, a misspelt
name raises :class:`KeyError` naming it and the known names (as vqf's parameter handling
does), and a value is checked against its default's type by :func:`typed`, the one
coercer (run settings, ``--set``, notebook parameters)."""

from __future__ import annotations

import json
import math
from dataclasses import fields

_TRUE, _FALSE = ("true", "yes", "1"), ("false", "no", "0")


def typed(name: str, value, default):
    """``value`` as the type of the parameter's ``default``, or ValueError naming it.

    Text from a command line is read first (``True``/``False``, yes/no, 1/0 for a flag; a
    number; a JSON list for a tuple); text stays text where the default is text. Then the
    type must match, never silently changed: a flag is not a number, a fraction is not a
    whole number, and a number must be finite (``NaN`` and ``inf`` are refused). A
    default of None takes any value."""
    if default is None:
        return value
    if isinstance(value, str) and not isinstance(default, str):
        value = _read(name, value.strip(), default)
    if isinstance(default, bool):
        ok = isinstance(value, bool)
    elif isinstance(default, int | float):
        ok = isinstance(value, int | float) and not isinstance(value, bool)
        if ok and not math.isfinite(value):
            raise ValueError(f"{name}: expected a finite number, found {value!r}")
        if ok and (isinstance(default, float) or float(value).is_integer()):
            value = type(default)(value)
        ok = ok and isinstance(value, type(default))
    elif isinstance(default, tuple):
        ok = isinstance(value, list | tuple)
        value = tuple(value) if ok else value
    else:
        ok = isinstance(value, type(default))
    if not ok:
        raise ValueError(f"{name}: expected {type(default).__name__} like {default!r}, "
                         f"found {value!r}")
    return value


def _read(name: str, text: str, default):
    """Command-line text as the kind of value ``default`` is (see :func:`typed`)."""
    if isinstance(default, bool):
        if text.lower() in _TRUE + _FALSE:
            return text.lower() in _TRUE
        raise ValueError(f"{name}={text!r}: expected True or False")
    try:
        return json.loads(text) if isinstance(default, tuple | list | dict) else \
            (int(text) if isinstance(default, int) and text.lstrip("+-").isdigit()
             else float(text))
    except ValueError:
        raise ValueError(f"{name}={text!r}: expected {type(default).__name__} like "
                         f"{default!r}") from None


def from_dict(cls, d: dict):
    """``cls(**d)``; an unknown key raises KeyError naming it and the known keys."""
    names = {f.name for f in fields(cls)}
    bad = set(d) - names
    if bad:
        raise KeyError(f"{cls.__name__}: unknown key(s) {sorted(bad)}; known {sorted(names)}")
    return cls(**d)
