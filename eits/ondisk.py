"""Arrays read and written in windows of rows, in memory or as a ``.npy`` file on disk.

A long recording's full-rate arrays (79.4 M samples of quaternions: 1.27 GB) need not be in
memory at once: a step that runs over the recording in chunks asks for one window of rows
at a time (:meth:`NpyFile.window`). On disk each window is its own memory map of the
file's rows ``k0:k1``, unmapped when the window closes, so the pages it touched leave the
process's resident set with it (they stay in the page cache, charged to no process);
a single map of the whole file would keep every page it ever touched resident.

Why ``.npy`` and not zarr: numpy reads and writes it (no dependency), a row range is one
``offset`` into the file, so a window costs one ``mmap`` call and no decompression;
quaternions and rates are noise in their low bits and compress poorly anyway, which is
zarr's main gain. A page reads its arrays with ``np.load(path, mmap_mode="r")``.
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class ChunkParams:
    """How much of a recording the pipeline holds at a time (issue 24).

    Attributes
    ----------
    chunk_h : float, default 1.0
        Hours of samples per chunk. The recording is read into ``.npy`` files beside the
        cache and every step runs over it a chunk at a time (the orientation with its state
        carried), so memory does not grow with the length of the wear: the same result as
        the whole recording in memory (``0``, the reference; tested to the last bit).
    """

    chunk_h: float = 1.0

    def __post_init__(self):
        if not self.chunk_h >= 0:
            raise ValueError(f"ChunkParams.chunk_h = {self.chunk_h}: must be >= 0 h (0: off)")

    def samples(self, fs_hz: float) -> int | None:
        """Samples per chunk at ``fs_hz`` (None: off)."""
        return max(1, int(round(self.chunk_h * 3600.0 * fs_hz))) if self.chunk_h > 0 else None


#: Hours of wear past which what is held once per model or per page is done one at a time,
#: so that a report stays within 1.5 GB: the model comparison's models (each holds its
#: orientation's rows on the truth grid and their errors: 1-2 GB at the AX6's 4.6 days,
#: two at once), the truth's orientation (then read from its file a slice at a time) and
#: a report's pages (a kernel holds the epochs and posture of the whole wear, 300-1000 MB
#: at 4.6-9 days, as does the index's work in the report's process). Up to it two share
#: the two cores, which pays.
LONG_WEAR_H = 48.0


def long_wear(duration_s: float) -> bool:
    """Whether ``duration_s`` of recording is past :data:`LONG_WEAR_H`."""
    return float(duration_s) / 3600.0 > LONG_WEAR_H


class InMemory:
    """An ndarray behind the window interface (the whole-recording path): a window is a
    view of its rows, written in place."""

    def __init__(self, array: np.ndarray):
        self.array = array

    @property
    def shape(self) -> tuple:
        return self.array.shape

    @contextlib.contextmanager
    def window(self, k0: int, k1: int, writable: bool = True) -> Iterator[np.ndarray]:
        yield self.array[k0:k1]


class NpyFile:
    """A ``.npy`` file of shape ``(N, ...)`` whose rows are mapped one window at a time.

    Create one with :meth:`create` (the header is written, the data left as zeros in a
    sparse file), open an existing one with :meth:`open`.
    """

    def __init__(self, path: str | os.PathLike, shape: tuple, dtype, offset_bytes: int):
        self.path = os.fspath(path)
        self.shape = tuple(int(s) for s in shape)
        self.dtype = np.dtype(dtype)
        self.offset_bytes = int(offset_bytes)
        self._row_bytes = self.dtype.itemsize * int(np.prod(self.shape[1:], dtype=np.int64))

    @classmethod
    def create(cls, path: str | os.PathLike, shape: tuple, dtype) -> NpyFile:
        """A new C-ordered ``.npy`` file (replaces one at ``path``), its disk space
        reserved: a full disk is an error here, in one line, not a crash (SIGBUS) when a
        window's page is first written, and the windows are never flushed
        (:meth:`window`), so nothing later would report it."""
        import errno

        m = np.lib.format.open_memmap(os.fspath(path), mode="w+", dtype=dtype, shape=shape)
        del m  # only the header and the file's length are written
        fd = os.open(path, os.O_RDWR | os.O_CLOEXEC)
        try:
            size = os.fstat(fd).st_size
            os.posix_fallocate(fd, 0, size)
        except OSError as exc:
            if exc.errno in (errno.ENOSPC, errno.EDQUOT):
                raise OSError(exc.errno, f"no space on the disk for the scratch file {path} "
                                         f"({size / 1e6:.0f} MB); free some and run again"
                              ) from None
            # (a file system without fallocate: the space is taken when written)
        finally:
            os.close(fd)
        return cls.open(path)

    @classmethod
    def open(cls, path: str | os.PathLike) -> NpyFile:
        """An existing ``.npy`` file (C order)."""
        with open(path, "rb") as f:
            version = np.lib.format.read_magic(f)
            read = (np.lib.format.read_array_header_1_0 if version == (1, 0) else
                    np.lib.format.read_array_header_2_0)
            shape, fortran, dtype = read(f)
            if fortran and len(shape) > 1:
                raise ValueError(f"{path}: a Fortran-ordered .npy array cannot be read in "
                                 "windows of rows; save it in C order")
            return cls(path, shape, dtype, f.tell())

    def __len__(self) -> int:
        return self.shape[0]

    @contextlib.contextmanager
    def window(self, k0: int, k1: int, writable: bool = True) -> Iterator[np.ndarray]:
        """Rows ``k0:k1`` as a memory map of the file, unmapped when the window closes.
        What is written stays in the page cache, which every later map and read of the
        file sees; it is not flushed (``msync``): the files are scratch that no run reads
        after a crash, and a synchronous write-back of every written window took 8 % of
        a 24 h report's processing and comparison."""
        k0, k1 = max(0, int(k0)), min(self.shape[0], int(k1))
        shape = (max(0, k1 - k0),) + self.shape[1:]
        if shape[0] == 0:
            yield np.empty(shape, self.dtype)
            return
        m = np.memmap(self.path, dtype=self.dtype, mode="r+" if writable else "r",
                      offset=self.offset_bytes + k0 * self._row_bytes, shape=shape)
        try:
            yield m
        finally:
            del m

    def read(self, k0: int, k1: int) -> np.ndarray:
        """A copy of rows ``k0:k1`` in memory."""
        with self.window(k0, k1, writable=False) as w:
            return np.array(w)


def windowed(x) -> InMemory | NpyFile:
    """``x`` behind the window interface: an :class:`NpyFile` or :class:`InMemory` as it
    is, an ndarray wrapped."""
    return x if isinstance(x, InMemory | NpyFile) else InMemory(np.asarray(x))


def chunk_bounds(start: int, stop: int, chunk: int | None) -> list[tuple[int, int]]:
    """``[start, stop)`` cut into consecutive ranges of at most ``chunk`` rows (one range
    with ``chunk`` None or <= 0)."""
    if not chunk or chunk <= 0 or stop - start <= chunk:
        return [(int(start), int(stop))]
    edges = list(range(int(start), int(stop), int(chunk))) + [int(stop)]
    return list(zip(edges[:-1], edges[1:], strict=True))
