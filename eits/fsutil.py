"""Safe file operations: atomic writes, owned-folder deletes, per-patient locks.

What the toolkit promises about files (README, "What the toolkit promises"):

- every output is written atomically: to a temporary name in the same folder, then
  :func:`os.replace`, so an interrupted run (Ctrl-C, a full disk) leaves either the old
  file or the complete new one, never a partial file that looks complete;
- nothing is deleted outside the folders the toolkit owns (``reports/<id>/`` and
  ``data/interim/<id>/``), and inside them only files it wrote itself
  (:func:`remove_owned` takes the names or patterns of those files);
- raw files are never written: :func:`refuse_raw` is called before every write whose
  destination a user chooses;
- one run per patient at a time (:func:`exclusive`).
"""

from __future__ import annotations

import contextlib
import errno
import fnmatch
import hashlib
import os
import tempfile
from collections.abc import Iterable, Iterator
from pathlib import Path


class SafetyError(RuntimeError):
    """A requested write or delete would touch something the toolkit does not own."""


def inside(path: str | os.PathLike, root: str | os.PathLike) -> bool:
    """Whether ``path`` resolves to ``root`` or to something below it (symlinks followed)."""
    p, r = Path(path).resolve(), Path(root).resolve()
    return p == r or r in p.parents


def ensure_inside(path: str | os.PathLike, root: str | os.PathLike, what: str) -> Path:
    """Resolve ``path`` and raise :class:`SafetyError` unless it lies strictly below ``root``."""
    p, r = Path(path).resolve(), Path(root).resolve()
    if p == r or r not in p.parents:
        raise SafetyError(f"{what}: {path} is not inside {root}; refusing to touch it")
    return p


def refuse_raw(path: str | os.PathLike, raw_dir: str | os.PathLike, what: str) -> None:
    """Raise :class:`SafetyError` if ``path`` lies in the raw-data folder (never written)."""
    if inside(path, raw_dir):
        raise SafetyError(f"{what}: {path} is inside the raw-data folder {raw_dir}, which is "
                          "never written; choose another output path")


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike, *, suffix: str | None = None) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; on success it replaces ``path`` atomically.

    On any exception, KeyboardInterrupt included, the temporary file is removed and
    ``path`` is left as it was. The temporary name keeps ``path``'s suffix (writers such
    as ``DataFrame.to_parquet`` or ``write_cwa`` may look at it).
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=suffix or path.suffix + ".tmp",
                               dir=path.parent)
    os.close(fd)
    tmp = Path(tmp)
    # mkstemp makes the file private (0600); the output gets the mode of the file it
    # replaces, or the ordinary mode under the process's umask
    mode = path.stat().st_mode & 0o777 if path.exists() else 0o666 & ~_umask()
    try:
        yield tmp
        if tmp.exists():
            os.chmod(tmp, mode)
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            tmp.unlink()
        raise


def _umask() -> int:
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def write_text(path: str | os.PathLike, text: str) -> Path:
    """Write ``text`` (UTF-8) to ``path`` atomically."""
    with atomic_path(path) as tmp:
        tmp.write_text(text, encoding="utf-8")
    return Path(path)


def write_bytes(path: str | os.PathLike, data: bytes) -> Path:
    """Write ``data`` to ``path`` atomically."""
    with atomic_path(path) as tmp:
        tmp.write_bytes(data)
    return Path(path)


_SHA256_SEEN: dict[tuple, str] | None = None


@contextlib.contextmanager
def hashes_remembered() -> Iterator[None]:
    """Inside the block (one report) a file is hashed once: :func:`file_sha256` remembers
    each hash with the file's device, inode, size and modification and status-change
    times (a file edited or replaced meanwhile is read again). Only for the length of a
    run: a write through a shared memory map can change a file without changing its
    times, so nothing is remembered across runs."""
    global _SHA256_SEEN
    outer = _SHA256_SEEN
    _SHA256_SEEN = {} if outer is None else outer
    try:
        yield
    finally:
        _SHA256_SEEN = outer


def file_sha256(path: str | os.PathLike, chunk_bytes: int = 1 << 22) -> str:
    """SHA-256 of a file's content (hex), read in 4 MiB chunks (once per file inside
    :func:`hashes_remembered`)."""
    memo = _SHA256_SEEN
    with open(path, "rb") as f:
        st = os.fstat(f.fileno())
        seen = (st.st_dev, st.st_ino, st.st_size, st.st_mtime_ns, st.st_ctime_ns)
        if memo is not None and seen in memo:
            return memo[seen]
        h = hashlib.sha256()
        while block := f.read(chunk_bytes):
            h.update(block)
    if memo is not None:
        memo[seen] = h.hexdigest()
    return h.hexdigest()


def remove_owned(folder: str | os.PathLike, root: str | os.PathLike,
                 patterns: Iterable[str], *, rmdir: bool = False) -> list[Path]:
    """Delete the files in ``folder`` whose names match ``patterns`` (fnmatch), nothing else.

    ``folder`` must lie strictly below ``root`` (checked after resolving symlinks). Sub-
    folders and files that match no pattern are left alone. With ``rmdir`` the folder is
    removed too if it is then empty. Returns the deleted paths.
    """
    folder = ensure_inside(folder, root, "delete")
    patterns = list(patterns)
    removed = []
    if not folder.is_dir():
        return removed
    for f in folder.iterdir():
        if f.is_file() and not f.is_symlink() and any(fnmatch.fnmatch(f.name, p)
                                                      for p in patterns):
            f.unlink()
            removed.append(f)
    if rmdir:
        with contextlib.suppress(OSError):
            folder.rmdir()  # only when empty
    return removed


@contextlib.contextmanager
def exclusive(lock_file: str | os.PathLike, what: str, *, wait: bool = False
              ) -> Iterator[None]:
    """Hold an exclusive lock on ``lock_file`` (created if needed) for the block.

    A second holder is refused at once with :class:`SafetyError` naming ``what`` (two runs
    of one patient must not write the same report), or with ``wait`` waits for the first
    to finish (two processes that need the same cached result: the second reads what the
    first wrote). The lock is released by the operating system when the process ends, so
    a killed run leaves no stale lock.
    """
    import fcntl

    lock_file = Path(lock_file)
    lock_file.parent.mkdir(parents=True, exist_ok=True)
    fd = os.open(lock_file, os.O_RDWR | os.O_CREAT, 0o644)
    _HELD_LOCKS.add(fd)
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | (0 if wait else fcntl.LOCK_NB))
        except OSError as exc:
            if exc.errno in (errno.EAGAIN, errno.EACCES):
                raise SafetyError(f"{what} is already running in another process (lock "
                                  f"{lock_file.name}); wait for it to finish") from None
            raise
        yield
    finally:
        _HELD_LOCKS.discard(fd)
        os.close(fd)


#: The file descriptors of the locks this process holds (:func:`exclusive`).
_HELD_LOCKS: set[int] = set()


def close_inherited_locks() -> None:
    """In a forked child: close its copies of the parent's lock descriptors, so the locks
    end with the parent alone (a lock is held while any copy of its descriptor is open;
    closing the child's copies leaves the parent's locks held)."""
    for fd in list(_HELD_LOCKS):
        with contextlib.suppress(OSError):
            os.close(fd)
    _HELD_LOCKS.clear()
