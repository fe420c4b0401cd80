"""A recording's samples a chunk at a time: the one interface every chunked step takes.

A step that sweeps the whole recording (window statistics, a per-sample correction, the
estimator) asks a :class:`Chunks` for consecutive windows of samples; a step that reads a
few stretches (a still period, a bed calibration, a search for a time) uses ``.meta``, the
whole recording, whose arrays may be memory maps of files on disk (then only the pages it
touches are read). Two kinds:

- :class:`InMemory`: a :class:`~eits.io.Recording` held whole (short recordings, tests):
  each chunk is a view of its rows.
- :class:`OnDisk`: the recording's arrays in ``.npy`` files (:func:`OnDisk.from_chunks`
  writes them from the reader's chunks); each chunk maps only its rows and unmaps them
  when the iteration moves on, so its pages leave the process's resident set
  (:mod:`eits.ondisk`); ``.meta``'s arrays are read-only maps of the whole files.

Chunk boundaries fall on multiples of ``align`` samples counted from sample 0 (the last
chunk excepted), so a step whose windows of ``w`` samples start at sample 0 gets, with
``align`` a multiple of ``w``, exactly the windows of the whole recording. A chunk's blocks
and segments are cut as :meth:`Recording.select` cuts them; what needs the whole tables
(the per-sample temperature smoothed over blocks, the time of sample 0) is read from
``.meta``, never from the chunk.
"""

from __future__ import annotations

import contextlib
import os
import warnings
from collections.abc import Iterable, Iterator
from dataclasses import replace
from pathlib import Path

import numpy as np

from eits.io.recording import Recording, clip_tables
from eits.ondisk import NpyFile

#: Samples per chunk by default (about 1.5 h at 200 Hz: 33 MB of samples and times).
CHUNK_SAMPLES = 1 << 20

_FIELDS = ("t_s", "acc_g", "gyr_dps")


def chunk_ranges(n: int, chunk_samples: int, align: int = 1, start: int = 0,
                 stop: int | None = None) -> list[tuple[int, int]]:
    """``[start, stop)`` (default all ``n``) cut into consecutive ranges of about
    ``chunk_samples`` (at least ``align``) samples whose inner edges are multiples of
    ``align`` counted from sample 0."""
    stop = n if stop is None else min(int(stop), n)
    start = max(0, int(start))
    align = max(1, int(align))
    step = max(align, (int(chunk_samples) // align) * align)
    if stop <= start:
        return []
    edges = [start]
    k = (start // align) * align + step
    while k < stop:
        edges.append(k)
        k += step
    edges.append(stop)
    return list(zip(edges[:-1], edges[1:], strict=True))


class Chunks:
    """A recording's samples in chunks (see the module docstring).

    Attributes
    ----------
    meta : Recording
        The whole recording (its arrays whole, in memory or as read-only memory maps).
    chunk_samples : int
        Samples per chunk, by default.
    """

    meta: Recording
    chunk_samples: int

    @property
    def n_samples(self) -> int:
        return self.meta.n_samples

    @property
    def fs_hz(self) -> float:
        return self.meta.fs_hz

    @property
    def has_gyroscope(self) -> bool:
        return self.meta.gyr_dps is not None

    def ranges(self, align: int = 1, start: int = 0, stop: int | None = None,
               chunk_samples: int | None = None) -> list[tuple[int, int]]:
        """The chunks' sample ranges (:func:`chunk_ranges`)."""
        return chunk_ranges(self.n_samples, chunk_samples or self.chunk_samples, align,
                            start, stop)

    def chunks(self, align: int = 1, start: int = 0, stop: int | None = None, *,
               writable: bool = False, chunk_samples: int | None = None,
               reverse: bool = False) -> Iterator[tuple[int, Recording]]:
        """``(k0, chunk)`` for consecutive ranges (last to first with ``reverse``): the
        samples ``k0:k0 + chunk.n_samples`` as a :class:`Recording`. With ``writable``
        the chunk's arrays may be changed in place and the change is kept."""
        rs = self.ranges(align, start, stop, chunk_samples)
        yield from self.over(reversed(rs) if reverse else rs, writable=writable)

    def over(self, ranges: Iterable[tuple[int, int]], *, writable: bool = False
             ) -> Iterator[tuple[int, Recording]]:
        """``(k0, chunk)`` for the given sample ranges, in their order."""
        for k0, k1 in ranges:
            with self.window(k0, k1, writable) as chunk:
                yield k0, chunk

    def window(self, k0: int, k1: int, writable: bool = False):
        """Context manager: samples ``k0:k1`` as a :class:`Recording` (views of memory,
        or maps of the files unmapped on exit)."""
        return self._window(max(0, int(k0)), min(self.n_samples, int(k1)), writable)

    def select(self, k0: int, k1: int) -> Recording:
        """Samples ``k0:k1`` in memory (a copy of rows that are not in memory)."""
        with self.window(k0, k1) as w:
            return w.replace(t_s=np.array(w.t_s), acc_g=np.array(w.acc_g),
                             gyr_dps=None if w.gyr_dps is None else np.array(w.gyr_dps))

    def times_at(self, idx) -> np.ndarray:
        """``meta.t_s[idx]`` for indices ``0 <= idx < n_samples``, the times read a chunk at
        a time: scattered reads of the whole map of a file keep every page they touched
        mapped as long as the map lives, and the page cache's large folios make that up to
        2 MB a read (180 MB for the still periods of 9 days, measured)."""
        idx = np.asarray(idx, np.int64)
        flat = idx.ravel()
        if flat.size and (flat.min() < 0 or flat.max() >= self.n_samples):
            raise IndexError(f"sample index out of range 0..{self.n_samples - 1}")
        out = np.empty(flat.shape, np.float64)
        order = np.argsort(flat, kind="stable")
        at = flat[order]
        for k0, k1 in self.ranges():
            i0, i1 = np.searchsorted(at, [k0, k1])
            if i1 > i0:
                with self.window(k0, k1) as c:
                    out[order[i0:i1]] = c.t_s[at[i0:i1] - k0]
        return out.reshape(idx.shape)

    def searchsorted(self, t_s) -> np.ndarray:
        """``np.searchsorted(meta.t_s, t_s)`` for sorted times ``t_s``, the sample times
        read a chunk at a time (one search of many times in the whole map of a file would
        touch all of its pages)."""
        t_s = np.asarray(t_s, np.float64)
        first = np.full(len(t_s), self.n_samples, np.int64)
        lo = 0  # times up to t[k0 - 1] are answered in earlier chunks
        for k0, k1 in self.ranges():
            with self.window(k0, k1) as c:
                hi = int(np.searchsorted(t_s, c.t_s[-1], side="right"))
                if hi > lo:
                    first[lo:hi] = np.searchsorted(c.t_s, t_s[lo:hi]) + k0
                lo = max(lo, hi)
        return first

    def read(self, k0: int, k1: int):
        """``(acc_g, gyr_dps, t_s)`` of samples ``k0:k1`` in memory (the estimator's
        ``read``, :func:`eits.orientation.offline.offline_chunked`)."""
        r = self.select(k0, k1)
        return r.acc_g, r.gyr_dps, r.t_s

    def _window(self, k0: int, k1: int, writable: bool):
        raise NotImplementedError

    def _cut(self, k0: int, k1: int, **arrays) -> Recording:
        """The chunk ``k0:k1`` with its blocks and segments, as :meth:`Recording.select`
        cuts them (the whole range: the whole tables, not copied)."""
        meta = self.meta
        if k0 == 0 and k1 == meta.n_samples:
            return replace(meta, **arrays)
        b = meta.blocks
        if getattr(self, "_block_edges", None) is None or self._block_edges[2] is not b:
            start = b["sample_start"].to_numpy(np.int64)
            end = start + b["sample_count"].to_numpy(np.int64)
            ordered = bool(np.all(np.diff(start) >= 0) and np.all(np.diff(end) >= 0))
            self._block_edges = (start, end, b) if ordered else (None, None, b)
        start, end, _ = self._block_edges
        if start is not None:  # blocks in sample order: the chunk's rows by bisection
            i0 = int(np.searchsorted(end, k0, side="right"))
            i1 = int(np.searchsorted(start, k1, side="left"))
            b = b.iloc[i0:max(i0, i1)]
        blocks, segments = clip_tables(b, meta.segments, k0, k1)
        return replace(meta, blocks=blocks, segments=segments,
                       history=meta.history + (f"samples {k0}:{k1}",), **arrays)


class InMemory(Chunks):
    """A recording held whole, in chunks of views."""

    def __init__(self, recording: Recording, chunk_samples: int = CHUNK_SAMPLES):
        self.meta = recording
        self.chunk_samples = int(chunk_samples)

    def select(self, k0: int, k1: int) -> Recording:
        """Samples ``k0:k1``: views of the recording held in memory."""
        with self.window(k0, k1) as w:
            return w

    @contextlib.contextmanager
    def _window(self, k0: int, k1: int, writable: bool):
        r = self.meta
        yield self._cut(k0, k1, t_s=r.t_s[k0:k1], acc_g=r.acc_g[k0:k1],
                        gyr_dps=None if r.gyr_dps is None else r.gyr_dps[k0:k1])


class OnDisk(Chunks):
    """A recording whose arrays are ``.npy`` files in ``folder`` (``t_s.npy``,
    ``acc_g.npy``, ``gyr_dps.npy``), mapped a chunk at a time."""

    def __init__(self, folder: str | os.PathLike, header: Recording,
                 chunk_samples: int = CHUNK_SAMPLES):
        self.folder = Path(folder)
        self.chunk_samples = int(chunk_samples)
        self.files = {f: NpyFile.open(self.folder / f"{f}.npy") for f in _FIELDS
                      if (self.folder / f"{f}.npy").exists()}
        self._header = _without_samples(header)
        self.meta = self._whole()

    def _whole(self) -> Recording:
        maps = {f: np.load(self.files[f].path, mmap_mode="r") if f in self.files else None
                for f in _FIELDS}
        return replace(self._header, **maps)

    @classmethod
    def from_chunks(cls, folder: str | os.PathLike, header: Recording, n_samples: int,
                    parts: Iterable[Recording], chunk_samples: int = CHUNK_SAMPLES) -> OnDisk:
        """Write consecutive chunks (e.g. :meth:`eits.io.cwa_chunks.CwaChunks.chunks`) of
        a recording of ``n_samples`` into ``folder`` (created); ``header`` is the whole
        recording without its samples (blocks, segments, device, qc)."""
        folder = Path(folder)
        folder.mkdir(parents=True, exist_ok=True)
        files: dict[str, NpyFile] = {}
        k = 0
        for part in parts:
            m = part.n_samples
            for f in _FIELDS:
                x = getattr(part, f)
                if x is None:
                    continue
                if f not in files:
                    files[f] = NpyFile.create(folder / f"{f}.npy", (n_samples,) + x.shape[1:],
                                              x.dtype)
                with files[f].window(k, k + m) as w:
                    w[...] = x
            k += m
        if k != n_samples:
            raise ValueError(f"{folder}: the chunks hold {k} samples, not {n_samples}")
        return cls(folder, header, chunk_samples)

    @classmethod
    def from_recording(cls, folder: str | os.PathLike, recording: Recording,
                       chunk_samples: int = CHUNK_SAMPLES) -> OnDisk:
        """A recording in memory written to ``folder`` (tests, other readers)."""
        mem = InMemory(recording, chunk_samples)
        return cls.from_chunks(folder, recording, recording.n_samples,
                               (c for _, c in mem.chunks()), chunk_samples)

    @contextlib.contextmanager
    def _window(self, k0: int, k1: int, writable: bool):
        with contextlib.ExitStack() as stack:
            arrays = {f: stack.enter_context(self.files[f].window(k0, k1, writable))
                      if f in self.files else None for f in _FIELDS}
            yield self._cut(k0, k1, **arrays)

    def replace_header(self, **changes) -> None:
        """Change the whole recording's non-sample fields (``qc``, ``history``, ...)."""
        self._header = _without_samples(replace(self._header, **changes))
        self.meta = self._whole()


class Mapped(Chunks):
    """``src`` with each chunk passed through ``fn(k0, chunk) -> Recording`` (a changed
    copy, e.g. its rate drift-corrected): the source is untouched, nothing of full length
    is made. Read-only."""

    def __init__(self, src: Chunks, fn):
        self.src, self.fn = src, fn
        self.meta = src.meta
        self.chunk_samples = src.chunk_samples

    @contextlib.contextmanager
    def _window(self, k0: int, k1: int, writable: bool):
        if writable:
            raise ValueError("a mapped recording is read-only: write to its source")
        with self.src.window(k0, k1) as c:
            yield self.fn(k0, c)


def read_on_disk(path: str | os.PathLike, folder: str | os.PathLike, params=None,
                 chunk_samples: int = CHUNK_SAMPLES) -> OnDisk:
    """A raw recording read into ``.npy`` files in ``folder``: equal to
    :func:`eits.io.read_recording` (arrays, tables, ``qc`` and warnings).

    A ``.cwa`` file is decoded a chunk of blocks at a time
    (:class:`eits.io.cwa_chunks.CwaChunks`), so the read holds one chunk of samples; the
    other formats' readers read the whole file first (none of their files comes near an
    AX6's capacity in the studies this serves).
    """
    from eits.io.cwa import CwaWarning
    from eits.io.cwa_chunks import CwaChunks
    from eits.io.dispatch import detect_format, read_recording

    path = os.fspath(path)
    try:
        fmt = detect_format(path) if os.path.isfile(path) and os.path.getsize(path) else None
    except OSError:
        fmt = None
    if fmt != "cwa":  # errors and warnings as the whole read gives them
        return OnDisk.from_recording(folder, read_recording(path, params), chunk_samples)
    cw = CwaChunks(path, params)
    clipped = {"clipped_acc": np.zeros(3, np.int64), "clipped_gyr": np.zeros(3, np.int64)}

    def parts():
        for part in cw.chunks(chunk_samples):
            for k in clipped:
                clipped[k] += np.asarray(part.qc[k], np.int64)
            yield part

    src = OnDisk.from_chunks(folder, cw.recording, cw.n_samples, parts(), chunk_samples)
    qc = dict(cw.recording.qc)
    ca, cg = clipped["clipped_acc"], clipped["clipped_gyr"]
    if ca.any() or cg.any():  # the message read_cwa adds once the samples are decoded
        msg = (f"full-scale (clipped) samples: accelerometer {ca.tolist()}, "
               f"gyroscope {cg.tolist()} (x, y, z)")
        qc["warnings"] = [*qc["warnings"], msg]
        warnings.warn(f"{path}: {msg}", CwaWarning, stacklevel=2)
    qc.update(clipped_acc=ca.tolist(), clipped_gyr=cg.tolist())
    src.replace_header(qc=qc)
    return src


def _without_samples(r: Recording) -> Recording:
    """``r`` with empty arrays (a header holds no samples)."""
    return replace(r, t_s=np.zeros(0), acc_g=np.zeros((0, 3), np.float32),
                   gyr_dps=None if r.gyr_dps is None else np.zeros((0, 3), np.float32))
