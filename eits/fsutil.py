"""Safe file operations: atomic writes, owned-folder deletes, per-patient locks.

What the toolkit promises about files (README, "What the toolkit promises"):

- every output is written atomically: to a temporary name in the same folder, then
  :func:`os.replace`, so an interrupted run (Ctrl-C, a full disk) leaves either the old
  file or the complete new one, never a partial file that looks complete;
- nothing is deleted outside the folders the toolkit owns (``reports/<id>/`` and
  ``data/interim/<id>/``), and inside them only the files its own manifest says it wrote,
  unchanged since: every owned write (``atomic_path(..., owned=GROUP)``) first records the
  file's name, SHA-256 and group in ``.eits-manifest.json`` beside it (written atomically,
  under a lock), and :func:`remove_owned` deletes only files listed there whose content
  still has the recorded hash; never by name pattern;
- raw files are never written: :func:`refuse_raw` is called before every write whose
  destination a user chooses, and :func:`check_output` before every file a command creates
  (raw data, a registered recording, a registry, an existing file without ``--force``);
- one run per patient at a time (:func:`exclusive`);
- a run's scratch files (a recording's samples as ``.npy``, the comparison's
  orientations: gigabytes at days of wear) live in a :class:`ScratchFolder` that the run
  removes when it ends, and that the next run removes when a killed run left it
  (:func:`sweep_scratch`).
"""

from __future__ import annotations

import contextlib
import errno
import hashlib
import json
import os
import shutil
import stat
import tempfile
import weakref
from collections.abc import Iterable, Iterator
from pathlib import Path


class SafetyError(RuntimeError):
    """A requested write or delete would touch something the toolkit does not own."""


class Busy(SafetyError):
    """The lock of :func:`exclusive` is held by another process (a run of the same thing)."""


class OutOfMemory(MemoryError):
    """Not enough memory for a recording: the message names it and the memory needed."""


def out_of_memory(path: str | os.PathLike | None, exc: BaseException) -> OutOfMemory:
    """A :class:`MemoryError` (numpy's ``_ArrayMemoryError`` says how much it asked for) as
    one line naming the recording, the memory needed and the fix."""
    need = ""
    nbytes = getattr(exc, "_total_size", None)
    if isinstance(nbytes, int | float) and nbytes > 0:
        need = f" (an array of {nbytes / 2**30:.2f} GiB could not be allocated)"
    what = f"{path}: " if path is not None else ""
    return OutOfMemory(f"{what}not enough memory to process this recording{need}; close "
                       "other programs, run one patient at a time (--jobs 1) or use a "
                       "machine with more memory")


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


def refuse_reserved(folder: str | os.PathLike, study_root: str | os.PathLike,
                    what: str) -> None:
    """Raise :class:`SafetyError` if ``folder`` (an output folder the toolkit fills and
    replaces, a report's) is, holds or lies in a folder of the study that it must never
    replace: ``data/`` with the raw data, the registry and the sensor files, and any
    ``data/raw`` (symlinks followed)."""
    f = Path(folder).resolve()
    data = Path(study_root).resolve() / "data"
    reserved = [data, data / "raw", data / "sensors", data / "interim"]
    for r in reserved:
        if f == r or f in r.parents or (r != data and r in f.parents):
            raise SafetyError(f"{what}: {folder} would replace or lie in {r}, which a report "
                              "never touches; choose another output folder")
    holds_raw = f.is_dir() and f.name == "data" and (f / "raw").is_dir()
    if study_folders(f, itself=True) or holds_raw or (f / "data" / "raw").is_dir():
        raise SafetyError(f"{what}: {folder} is or holds a data/raw folder, which is never "
                          "written; choose another output folder")
    # any study's data/interim, data/sensors, or data/ itself
    for a in [*study_folders(f, STUDY_DATA_FOLDERS, itself=True),
              *[a for a in (f, *f.parents)
                if a.name == "data" and any((a / n).is_dir() for n in STUDY_DATA_FOLDERS)]]:
        raise SafetyError(f"{what}: {folder} would replace or lie in {a}, a study's data "
                          "folder, which a report never touches; choose another output folder")
    if f.is_dir():  # a folder with a person's recordings or a registry is no report's
        owned = owned_files(f)
        data = sorted(x.name for x in f.iterdir() if x.suffix.lower() in RAW_SUFFIXES
                      and x.name not in owned)
        if data:
            raise SafetyError(f"{what}: {folder} holds {data[0]!r}, a recording or registry "
                              "the toolkit did not write; choose another output folder")


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike, *, suffix: str | None = None,
                owned: str | None = None) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; on success it replaces ``path`` atomically.

    On any exception, KeyboardInterrupt included, the temporary file is removed and
    ``path`` is left as it was. The temporary name keeps ``path``'s suffix (writers such
    as ``DataFrame.to_parquet`` or ``write_cwa`` may look at it). With ``owned`` (a group
    name, e.g. ``"cache:<key>"``) the file's SHA-256 is recorded in the folder's manifest
    (:func:`record_owned`) before the rename, so the toolkit may later replace or delete
    it (:func:`remove_owned`) while its content is unchanged.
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
        try:
            yield tmp
            if tmp.exists():
                os.chmod(tmp, mode)
            if owned is not None:
                record_owned(path, file_sha256(tmp), owned)
            os.replace(tmp, path)
        except OSError as exc:  # name the output, not its temporary file
            if exc.filename is None or str(exc.filename) != str(tmp) or exc.errno is None:
                raise
            raise OSError(exc.errno, exc.strerror, str(path)) from None
    except BaseException:
        with contextlib.suppress(OSError):
            tmp.unlink()
        raise


def _umask() -> int:
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def write_text(path: str | os.PathLike, text: str, *, owned: str | None = None) -> Path:
    """Write ``text`` (UTF-8) to ``path`` atomically (``owned``: :func:`atomic_path`)."""
    with atomic_path(path, owned=owned) as tmp:
        tmp.write_text(text, encoding="utf-8")
    return Path(path)


def write_bytes(path: str | os.PathLike, data: bytes, *, owned: str | None = None) -> Path:
    """Write ``data`` to ``path`` atomically (``owned``: :func:`atomic_path`)."""
    with atomic_path(path, owned=owned) as tmp:
        tmp.write_bytes(data)
    return Path(path)


def regular_file(path: str | os.PathLike, what: str = "file") -> Path:
    """``path`` if it is a regular file (symlinks followed); else a one-line error naming
    it: a FIFO, a device (``/dev/zero``) or a folder would hang or never end a read."""
    path = Path(path)
    try:
        st = os.stat(path)
    except FileNotFoundError:
        raise FileNotFoundError(f"{what} {path} does not exist; check the path (in the "
                                "registry or on the command line)") from None
    if not stat.S_ISREG(st.st_mode):
        kind = ("a folder" if stat.S_ISDIR(st.st_mode) else "a FIFO (named pipe)"
                if stat.S_ISFIFO(st.st_mode) else "a device" if stat.S_ISCHR(st.st_mode)
                or stat.S_ISBLK(st.st_mode) else "a socket" if stat.S_ISSOCK(st.st_mode)
                else "not a regular file")
        raise SafetyError(f"{what} {path} is {kind}, not a regular file; give the path of "
                          "a file")
    return path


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
    regular_file(path)  # a FIFO or /dev/zero would block or never end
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


#: The folders of a study's ``data/`` that the toolkit never replaces (any study's).
STUDY_DATA_FOLDERS = ("raw", "interim", "sensors")
#: Suffixes of recordings and registries: a folder holding one is never a report folder.
RAW_SUFFIXES = (".cwa", ".gt3x", ".bin", ".toml")

#: The manifest of the files the toolkit wrote into a folder (name -> sha256, group).
MANIFEST = ".eits-manifest.json"
_MANIFEST_LOCK = ".eits-manifest.lock"


def owned_files(folder: str | os.PathLike) -> dict[str, dict]:
    """The folder's manifest: file name -> ``{"sha256": ..., "group": ...}`` of every file
    the toolkit recorded writing there (empty when there is none or it is unreadable)."""
    f = Path(folder) / MANIFEST
    try:
        if not f.is_file() or f.is_symlink():
            return {}
        files = json.loads(f.read_text(encoding="utf-8")).get("files", {})
    except (OSError, ValueError, AttributeError):
        return {}
    return {k: v for k, v in files.items() if isinstance(v, dict) and "sha256" in v
            and "/" not in k and k not in (MANIFEST, _MANIFEST_LOCK)}


def _write_manifest(folder: Path, files: dict) -> None:
    path = folder / MANIFEST
    if not files:
        with contextlib.suppress(FileNotFoundError):
            path.unlink()  # our own file: the manifest of nothing
        return
    with atomic_path(path) as tmp:
        tmp.write_text(json.dumps({"written_by": "eits", "files": files}, indent=1,
                                  sort_keys=True), encoding="utf-8")


@contextlib.contextmanager
def _manifest(folder: Path) -> Iterator[dict]:
    """The folder's manifest to change, under its lock; written back atomically."""
    with exclusive(folder / _MANIFEST_LOCK, f"the manifest of {folder.name}", wait=True):
        files = owned_files(folder)
        before = json.dumps(files, sort_keys=True)
        yield files
        if json.dumps(files, sort_keys=True) != before:
            _write_manifest(folder, files)


def record_owned(path: str | os.PathLike, sha256: str, group: str) -> None:
    """Record in the manifest beside ``path`` that the toolkit wrote it (``sha256`` of
    its content, ``group``: what it belongs to, e.g. ``"cache:<key>"``)."""
    path = Path(path)
    with _manifest(path.parent) as files:
        files[path.name] = {"sha256": sha256, "group": group}


def is_owned(path: str | os.PathLike, *, group: str | None = None) -> bool:
    """Whether the toolkit wrote ``path`` (listed in its folder's manifest, in ``group``
    if given) and its content is unchanged since (same SHA-256; a regular file, not a
    symlink)."""
    path = Path(path)
    entry = owned_files(path.parent).get(path.name)
    if entry is None or (group is not None and entry.get("group") != group):
        return False
    try:
        if path.is_symlink() or not path.is_file():
            return False
        return file_sha256(path) == entry["sha256"]
    except OSError:
        return False


def changed_owned(folder: str | os.PathLike, *, group: str | None = None) -> list[str]:
    """Files of the manifest (of ``group``) that are missing or whose content is not what
    the toolkit wrote (edited, replaced); empty when all are intact."""
    folder = Path(folder)
    return [name for name, e in sorted(owned_files(folder).items())
            if (group is None or e.get("group") == group)
            and not is_owned(folder / name, group=e.get("group"))]


def remove_owned(folder: str | os.PathLike, root: str | os.PathLike, *,
                 groups: Iterable[str] | None = None, keep: Iterable[str] = (),
                 rmdir: bool = False) -> list[Path]:
    """Delete the files the manifest of ``folder`` lists (of ``groups``, all when None;
    not the names in ``keep``) whose content is still what the toolkit wrote.

    ``folder`` must lie strictly below ``root`` (checked after resolving symlinks). A
    listed file a person edited or replaced since is left alone and forgotten (it is no
    longer the toolkit's); files the manifest does not list, and sub-folders, are never
    touched. With ``rmdir`` the folder is removed too if it is then empty. Returns the
    deleted paths.
    """
    folder = ensure_inside(folder, root, "delete")
    removed: list[Path] = []
    if not folder.is_dir() or folder.is_symlink():
        return removed
    groups = None if groups is None else set(groups)
    keep = set(keep)
    with _manifest(folder) as files:
        for name, e in list(files.items()):
            if name in keep or (groups is not None and e.get("group") not in groups):
                continue
            f = folder / name
            if is_owned(f, group=e.get("group")):
                f.unlink()
                removed.append(f)
            del files[name]  # deleted, gone, or no longer ours
    if not owned_files(folder):  # nothing of ours left: the manifest's lock goes too
        lock = folder / _MANIFEST_LOCK
        with contextlib.suppress(OSError):
            if lock.is_file() and not lock.is_symlink() and lock.stat().st_size == 0:
                lock.unlink()
    if rmdir:
        with contextlib.suppress(OSError):
            folder.rmdir()  # only when empty
    return removed


def looks_like_registry(path: str | os.PathLike) -> bool:
    """Whether ``path`` is a TOML file with a ``[patients]`` or ``[sensors]`` table (a
    study's registry, this study's or another's). Reads at most 1 MB."""
    import tomllib

    path = Path(path)
    if path.suffix.lower() != ".toml":
        return False
    try:
        with open(path, "rb") as f:
            text = f.read(1 << 20)
    except OSError:
        return False
    try:
        doc = tomllib.loads(text.decode("utf-8-sig"))
    except (ValueError, UnicodeDecodeError):  # a registry with a typo is still one
        return b"[patients." in text or b"[sensors." in text
    return isinstance(doc.get("patients"), dict) or isinstance(doc.get("sensors"), dict)


def study_folders(path: str | os.PathLike, names=("raw",), *, itself: bool = False
                  ) -> list[Path]:
    """The folders on the way to ``path`` (and ``path`` itself with ``itself``) that are a
    study's ``data/<name>`` for one of ``names``, whatever registry is in force."""
    p = Path(os.path.abspath(path))
    return [a for a in ([p] if itself else []) + list(p.parents)
            if a.name in names and a.parent.name == "data"]


def raw_folders(path: str | os.PathLike) -> list[Path]:
    """The ``data/raw`` folders on the way to ``path`` (an ancestor named ``raw`` inside
    one named ``data``): raw data, whatever registry is in force."""
    return study_folders(path)


def check_output(path: str | os.PathLike, what: str, *, force: bool = False,
                 raw_dirs: Iterable[str | os.PathLike] = (),
                 protected: Iterable[str | os.PathLike] = (),
                 own_group: str | None = None, new_in_raw: bool = False,
                 registry_broken: bool = False) -> Path:
    """Raise (one line naming ``what``, the path and the fix) unless the toolkit may write
    ``path``: the one check of every command that creates files (``eits convert``,
    ``eits simulate``, ``eits demo``).

    Refused always: a path in ``protected`` (the registry and the files it names: see
    :func:`eits.config.output_rules`), and anything inside a folder of ``raw_dirs`` or a
    ``data/raw`` folder (raw data are never written; with ``new_in_raw``, the demo's case,
    a file that does not exist yet is allowed there and may be a registered one, as the
    demo registry names the demo files; an existing one never). Refused unless ``force``: an
    existing file. Refused even with ``force``: any study's registry
    (:func:`looks_like_registry`), and an existing file while ``registry_broken`` (the
    registry in force does not parse: what it protects is unknown). A folder is never an
    output. Allowed whatever the rest: a file the
    toolkit itself wrote in ``own_group`` (listed in its folder's manifest and unchanged
    since, e.g. the demo files ``eits demo`` wrote).
    """
    path = Path(path)
    resolved = path.resolve()  # symlinks followed: a link into data/raw is data/raw
    exists = path.exists() or path.is_symlink()
    if exists and path.exists() and not path.is_dir() and not path.is_file():
        raise SafetyError(f"{what}: {path} is a device, FIFO or socket, never replaced by a "
                          "file (not even with --force); choose another output path")
    if own_group is not None and is_owned(resolved, group=own_group):
        return path  # the toolkit's own file of this group (a demo file the registry names)
    for p in protected:
        if Path(p).resolve() == resolved and (exists or not new_in_raw):
            raise SafetyError(f"{what}: {path} is a registered recording or registry file, "
                              "never overwritten; choose another output path")
    for raw in [*raw_dirs, *raw_folders(path), *raw_folders(resolved)]:
        if inside(path, raw) and (exists or not new_in_raw):
            raise SafetyError(f"{what}: {path} is inside the raw-data folder {raw}, which is "
                              "never written; choose another output path")
    for a in study_folders(resolved, ("sensors",)):  # any study's sensor calibrations
        raise SafetyError(f"{what}: {path} is inside {a}, a study's sensor calibrations, "
                          "written only by the calibration; choose another output path")
    if resolved.name == "study_key.csv" and (exists or resolved.parent.name == "data"):
        raise SafetyError(f"{what}: {path} is a study's key file (patients to codes), never "
                          "overwritten; choose another output path")
    if exists and path.is_file() and looks_like_registry(resolved):
        raise SafetyError(f"{what}: {path} is a study's registry (patients or sensors "
                          "tables), never overwritten, not even with --force; choose another "
                          "output path")
    if exists and force and registry_broken:
        raise SafetyError(f"{what}: the registry does not parse, so the files it protects "
                          f"are unknown; fix it before replacing {path} with --force")
    if path.is_dir():
        raise IsADirectoryError(f"{what}: {path} is a folder; give a file name")
    if exists and not force:
        raise FileExistsError(f"{what}: {path} exists; pass --force to replace it")
    return path


@contextlib.contextmanager
def exclusive(lock_file: str | os.PathLike, what: str, *, wait: bool = False
              ) -> Iterator[None]:
    """Hold an exclusive lock on ``lock_file`` (created if needed) for the block.

    A second holder is refused at once with :class:`Busy` naming ``what`` (two runs
    of one patient must not write the same report), or with ``wait`` waits for the first
    to finish (two processes that need the same cached result: the second reads what the
    first wrote). The lock is released by the operating system when the process ends, so
    a killed run leaves no stale lock.
    """
    import fcntl

    lock_file = Path(lock_file)
    lock_file.parent.mkdir(parents=True, exist_ok=True)
    try:  # never through a symlink: a dangling one would create its target anywhere
        fd = os.open(lock_file, os.O_RDWR | os.O_CREAT | os.O_NOFOLLOW | os.O_CLOEXEC, 0o644)
    except OSError as exc:
        if exc.errno == errno.ELOOP:
            raise SafetyError(f"{what}: the lock file {lock_file} is a symlink; remove it "
                              "(the toolkit makes its own)") from None
        raise
    _HELD_LOCKS.add(fd)
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | (0 if wait else fcntl.LOCK_NB))
        except OSError as exc:
            if exc.errno in (errno.EAGAIN, errno.EACCES):
                raise Busy(f"{what} is already running in another process (lock "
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


#: The file in a :class:`ScratchFolder` whose lock says that the run that made it lives.
SCRATCH_LOCK = ".alive"

#: The prefixes of the scratch folders (:func:`sweep_scratch`) in ``data/interim/<id>/``:
#: the recording's samples on disk (:func:`eits.pipeline.process`) and the comparison's
#: orientations (those it makes in the system's temporary folder, for a result without a
#: cache folder, are not swept).
SCRATCH_PREFIXES = (".chunks-", ".compare-")


class ScratchFolder:
    """A run's temporary folder in ``parent`` (``prefix`` + random), removed with its
    contents by :meth:`cleanup`, on leaving a ``with`` block (which gives its path) or when
    the object is collected, as :class:`tempfile.TemporaryDirectory`.

    While it lives, this process holds an exclusive lock on its ``.alive`` file (made
    under another name, locked, then renamed: a ``.alive`` is locked from the moment it
    exists). The operating system releases the lock when the process ends however it
    ends, so a folder whose lock is free was left by a killed run (SIGKILL, the system
    out of memory) and :func:`sweep_scratch` removes it.
    """

    def __init__(self, parent: str | os.PathLike, prefix: str):
        import fcntl

        self.name = tempfile.mkdtemp(prefix=prefix, dir=parent)
        tmp = os.path.join(self.name, ".alive-making")
        fd = None
        try:
            fd = os.open(tmp, os.O_RDWR | os.O_CREAT | os.O_EXCL | os.O_NOFOLLOW
                         | os.O_CLOEXEC, 0o600)
            fcntl.flock(fd, fcntl.LOCK_EX)
            os.rename(tmp, os.path.join(self.name, SCRATCH_LOCK))
        except BaseException:  # (no lock: a file system without flock) nothing left behind
            if fd is not None:
                os.close(fd)
            shutil.rmtree(self.name, ignore_errors=True)
            raise
        _HELD_LOCKS.add(fd)  # (a forked worker closes its copy: the lock stays ours)
        self._finalizer = weakref.finalize(self, _remove_scratch, self.name, fd, os.getpid())

    def cleanup(self) -> None:
        """Remove the folder and release its lock (once; later calls do nothing)."""
        self._finalizer()

    def __enter__(self) -> str:
        return self.name

    def __exit__(self, *exc) -> None:
        self.cleanup()


def _remove_scratch(path: str, fd: int, pid: int) -> None:
    if os.getpid() != pid:  # a forked child's copy: the folder is its parent's
        return
    try:  # its files under the lock; the lock file once closed (NFS keeps an open one)
        for f in os.scandir(path):
            if f.name != SCRATCH_LOCK:
                (shutil.rmtree if f.is_dir(follow_symlinks=False) else os.unlink)(f.path)
    except OSError:
        pass
    finally:
        _HELD_LOCKS.discard(fd)
        with contextlib.suppress(OSError):
            os.close(fd)
    _remove_lock_and_folder(Path(path))


def _remove_lock_and_folder(folder: Path) -> None:
    with contextlib.suppress(OSError):
        (folder / SCRATCH_LOCK).unlink()
    with contextlib.suppress(OSError):
        folder.rmdir()


def sweep_scratch(parent: str | os.PathLike, prefixes: tuple[str, ...] = SCRATCH_PREFIXES
                  ) -> list[Path]:
    """Remove the :class:`ScratchFolder` s in ``parent`` that killed runs left: a real
    folder (not a symlink) named with one of ``prefixes`` whose ``.alive`` file is a
    regular file that nobody holds locked. A folder without one (not a scratch folder, or
    one being made this instant) and a live run's folder are left alone. Returns the
    folders removed."""
    removed = []
    try:
        entries = list(Path(parent).iterdir())
    except OSError:
        return removed
    for d in entries:
        try:
            if _sweep_one(d, prefixes):
                removed.append(d)
        except OSError:  # best effort (another run swept it first, NFS): nothing lost
            continue
    return removed


def _sweep_one(d: Path, prefixes: tuple[str, ...]) -> bool:
    import fcntl

    if not d.name.startswith(prefixes) or d.is_symlink() or not d.is_dir():
        return False
    try:
        fd = os.open(d / SCRATCH_LOCK, os.O_RDWR | os.O_NOFOLLOW | os.O_CLOEXEC)
    except OSError:  # none, or a symlink: not ours to remove
        return False
    try:
        if not stat.S_ISREG(os.fstat(fd).st_mode):
            return False
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:  # held: its run is alive
            return False
        files = _scratch_files(d)
        if files is None:  # something there the toolkit does not write: all kept
            return False
        for f in files:
            if f.name != SCRATCH_LOCK:
                f.unlink()
        for sub in sorted({f.parent for f in files} - {d}, reverse=True):
            sub.rmdir()
    finally:
        os.close(fd)
    _remove_lock_and_folder(d)
    return not d.exists()


def _scratch_files(folder: Path, inner: bool = False) -> list[Path] | None:
    """The files of a scratch folder (``.npy`` files and the lock, in it or in a
    ``recording`` folder in it: what its runs write), or None when it holds anything else
    (a person's file is never deleted with it)."""
    out = []
    for f in folder.iterdir():
        if f.is_symlink():
            return None
        if f.is_dir() and f.name == "recording" and not inner:
            files = _scratch_files(f, inner=True)
            if files is None:
                return None
            out.extend(files)
        elif f.is_file() and (f.suffix == ".npy" or not inner and f.name == SCRATCH_LOCK):
            out.append(f)
        else:
            return None
    return out
