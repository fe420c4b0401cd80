"""Publishing a report folder: built in a temporary folder, put in place whole, the old
folder's own files deleted by its manifest and everything else kept; an interrupted run
recovered; a published report that is current kept as it is."""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

from eits.reporting.index import PATIENT_NOTEBOOKS

MARKER = ".eits-report"
#: Name of the study folder inside the reports folder (no patient may have this id).
STUDY_DIR = "study"
#: The manifest group of the files a report run writes (every one of them, pages,
#: exports, summary, marker): the only files a report run replaces or deletes.
OWNED = "report"


def _json_safe(x):
    """NaN and infinities -> None, numpy scalars -> Python, recursively (valid JSON)."""
    from eits.posture import json_safe

    return json_safe(x)


def publish(partial: Path, final: Path, out_root: Path) -> None:
    """Put the complete report folder ``partial`` in place of ``final``.

    The old report is renamed aside, the new one renamed in, then the old one's files that
    its manifest says a report run wrote (unchanged since, :func:`eits.fsutil.remove_owned`)
    are deleted; anything else in the old folder (a person's file, or one of ours a person
    edited) is moved into the new one, under its own name or, when the new report has a
    file of that name, as ``kept-<name>``. An interruption between the two renames leaves
    the old report in ``.<id>.old-*``, which the next run restores.
    """
    import contextlib

    from eits import fsutil

    fsutil.ensure_inside(partial, out_root, "report")
    fsutil.ensure_inside(final, out_root, "report")
    old = None
    if final.exists() or final.is_symlink():
        if not final.is_dir() or final.is_symlink():
            raise fsutil.SafetyError(f"{final} is not a report folder; move it away")
        old = Path(tempfile.mkdtemp(prefix=f".{final.name}.old-", dir=out_root))
        old.rmdir()
        os.replace(final, old)
    os.replace(partial, final)
    if old is not None:
        _keep_the_rest(old, final, out_root)
        with contextlib.suppress(OSError):
            old.rmdir()


def _keep_the_rest(old: Path, final: Path, out_root: Path) -> None:
    """Delete the old folder's own files (manifest), move everything else into ``final``."""
    from eits import fsutil

    fsutil.remove_owned(old, out_root)
    for f in sorted(old.iterdir()):  # not ours: keep it, in the new report folder
        target = final / f.name
        n = 0
        while target.exists() or target.is_symlink():
            n += 1
            target = final / (f"kept-{f.name}" if n == 1 else f"kept{n}-{f.name}")
        os.replace(f, target)


def _temporary(out_root: Path, patient_id: str, kind: str) -> list[Path]:
    """The temporary folders ``.<id>.<kind>-XXXXXXXX`` of this patient's runs (mkdtemp's
    eight characters exactly: the id ``a`` never takes those of ``a.partial-x``)."""
    import re

    name = re.compile(rf"\.{re.escape(patient_id)}\.{kind}-[a-z0-9_]{{8}}")
    return [d for d in out_root.glob(f".{patient_id}.{kind}-*") if name.fullmatch(d.name)]


def _recover(out_root: Path, patient_id: str) -> None:
    """Clean up after an interrupted run: restore an old report renamed aside (a real
    folder only, never a symlink), and delete the files of unfinished temporary folders
    that their manifests say a report run wrote; a person's file there is moved into the
    report folder."""
    import contextlib

    from eits import fsutil

    final = out_root / patient_id
    olds = sorted(d for d in _temporary(out_root, patient_id, "old")
                  if d.is_dir() and not d.is_symlink())
    if not (final.exists() or final.is_symlink()) and olds:
        os.replace(olds.pop(), final)
    for d in [*olds, *_temporary(out_root, patient_id, "partial")]:
        if d.is_dir() and not d.is_symlink():
            fsutil.remove_owned(d, out_root)
            if d.name.startswith(f".{patient_id}.old-") and final.is_dir() \
                    and not final.is_symlink():
                _keep_the_rest(d, final, out_root)
            with contextlib.suppress(OSError):
                d.rmdir()


def recover_all(out_root: Path, ids) -> list[str]:
    """:func:`_recover` for each of ``ids`` whose report is not being built now (its lock
    is free; a busy one is left to its run): the temporary folders a killed run left.
    Returns the ids left alone."""
    from eits import fsutil

    busy = []
    for pid in ids:
        if not any(_temporary(out_root, pid, k) for k in ("old", "partial")):
            continue
        try:
            with fsutil.exclusive(out_root / f".{pid}.lock", f"a report of patient {pid}"):
                _recover(out_root, pid)
        except fsutil.Busy:
            busy.append(pid)
    return busy


def is_current(folder: Path, rkey: str, pages=PATIENT_NOTEBOOKS) -> bool:
    """Whether the published report in ``folder`` is of report key ``rkey`` and whole: its
    marker names the key, and every page (``pages``: the notebooks the report has), the
    summary and the exports the manifest lists are there with the content the report run
    wrote."""
    from eits import exports, fsutil

    if not folder.is_dir() or folder.is_symlink():
        return False
    listed = fsutil.owned_files(folder)
    need = {"index.html", "summary.json", MARKER, *(f"{n}.html" for n in pages),
            *exports.EXPORT_FILES}
    if not need <= set(listed) or fsutil.changed_owned(folder, group=OWNED) or \
            any(listed[n].get("group") != OWNED for n in need):  # another command's page
        return False
    try:
        return f"report {rkey}" in (folder / MARKER).read_text()
    except OSError:
        return False
