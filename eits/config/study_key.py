"""The study key file (``data/study_key.csv``): each patient id's code in de-identified
exports. It stays in the study folder, beside the registry, and never goes into an
export: whoever holds it (and only they) can link a code back to a patient.

A code, once given, never changes (an export of next month uses the same codes); a new
patient gets a new random code (:data:`CODE_ALPHABET`, ``S-`` and six letters), so the
codes tell nothing about the ids or the order of the patients.
"""

from __future__ import annotations

import csv
import io
import re
import secrets

from eits import fsutil
from eits.config.entries import ConfigError

#: Letters of a code (no I or O, which read as digits).
CODE_ALPHABET = "ABCDEFGHJKLMNPQRSTUVWXYZ"
_CODE_RE = re.compile(rf"S-[{CODE_ALPHABET}]{{6}}")
_HEADER = ["patient", "code"]


def read_key(reg) -> dict[str, str]:
    """The study key of registry ``reg``: patient id -> code ({} when there is no file)."""
    path = reg.key_file
    if not path.exists():
        return {}
    fsutil.regular_file(path, "study key file")
    rows = list(csv.reader(io.StringIO(path.read_text(encoding="utf-8"))))
    where = reg.relative(path)
    if not rows or rows[0] != _HEADER:
        raise ConfigError(f"{where}: the study key file must start with the header "
                          f"'patient,code'; restore it from a backup (codes already handed "
                          "out must not change)")
    out: dict[str, str] = {}
    for n, row in enumerate(rows[1:], start=2):
        if not row:
            continue
        if len(row) != 2 or not _CODE_RE.fullmatch(row[1]):
            raise ConfigError(f"{where}: line {n}: expected 'patient,S-XXXXXX', found "
                              f"{','.join(row)!r}; restore the file from a backup")
        if row[0] in out or row[1] in out.values():
            raise ConfigError(f"{where}: line {n}: {row[0]!r} or {row[1]!r} is listed twice; "
                              "each patient has one code and each code one patient")
        out[row[0]] = row[1]
    return out


def study_codes(reg, ids) -> dict[str, str]:
    """The code of each patient id in ``ids``: from the study key file, and for an id not
    in it a new random code, added to the file (written atomically) before it is used.
    Two runs handing out codes at once would each keep their own: new codes are given
    under the key file's lock (a second run is refused, :class:`eits.fsutil.Busy`), from
    the file read again under it."""
    key = read_key(reg)
    if all(pid in key for pid in ids):
        return {pid: key[pid] for pid in ids}
    with fsutil.exclusive(reg.key_file.with_name(f".{reg.key_file.name}.lock"),
                          "a run assigning study codes"):
        key = read_key(reg)
        used = set(key.values())
        for pid in [pid for pid in ids if pid not in key]:
            code = ""
            while not code or code in used:
                code = "S-" + "".join(secrets.choice(CODE_ALPHABET) for _ in range(6))
            used.add(code)
            key[pid] = code
        buf = io.StringIO()
        w = csv.writer(buf, lineterminator="\n")
        w.writerow(_HEADER)
        w.writerows(key.items())
        fsutil.write_text(reg.key_file, buf.getvalue())
    return {pid: key[pid] for pid in ids}
