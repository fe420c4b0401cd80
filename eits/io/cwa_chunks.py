"""A ``.cwa`` file read in chunks of blocks, in bounded memory (issue 24).

:class:`CwaChunks` runs every stage of :func:`eits.io.read_cwa` that works on whole blocks
(header, screening, consistency, order, the sample clock, the tables and the QC) once, on
the blocks' header fields alone (30 bytes a block, 0.75 bytes a sample), then decodes
samples only when asked: :meth:`CwaChunks.select` for any range of samples,
:meth:`CwaChunks.chunks` (and :func:`iter_chunks`) for consecutive ranges of whole blocks.
Each is a :class:`~eits.io.Recording` with the exact sample times of the whole file (the
same clock, :mod:`eits.io._clock`), its blocks and segments cut as
:meth:`Recording.select` cuts them; concatenated, the chunks are the whole read.

The file is mapped one range at a time (screening: :data:`SCREEN_BLOCKS` blocks; a chunk:
the blocks it spans), so its pages leave the process's resident set with each range.
What the whole read adds that the plan cannot know before the samples are decoded: the
clipping counts (``qc["clipped_acc"]`` / ``["clipped_gyr"]``: the chunk's own) and its
warning.
"""

from __future__ import annotations

import hashlib
import os
from collections.abc import Iterator
from dataclasses import replace

import numpy as np

from eits.io.cwa import (
    BLOCK_BYTES,
    CwaFormatError,
    ReadParams,
    _decode_samples,
    _plan,
    _Screen,
    _screen_blocks,
    warn_messages,
)
from eits.io.recording import Recording, clip_tables

#: Blocks screened per mapped range of the file (8 MB).
SCREEN_BLOCKS = 1 << 14
#: Samples per chunk by default (1.5 h at 200 Hz: 33 MB of samples and times).
CHUNK_SAMPLES = 1 << 20


class CwaChunks:
    """A ``.cwa`` file planned once and decoded a range at a time.

    Attributes
    ----------
    recording : Recording
        The whole file without its samples: ``blocks``, ``segments``, ``device``, ``qc``
        (clipping counts None) and ``source``; ``t_s``, ``acc_g``, ``gyr_dps`` are empty.
    n_samples : int
    """

    def __init__(self, path: str | os.PathLike, params: ReadParams | None = None):
        self.path = os.fspath(path)
        p = params or ReadParams()
        try:
            size = os.path.getsize(self.path)
            raw = np.memmap(self.path, dtype=np.uint8, mode="r") if size else \
                np.zeros(0, np.uint8)
        except OSError as exc:
            raise CwaFormatError(self.path, None, f"cannot open the file: {exc.strerror}") \
                from exc
        digest = hashlib.new(p.content_hash) if p.content_hash else None

        def screen(buf, data_start):
            return buf, self._screen(raw, buf, data_start, digest)

        plan = _plan(self.path, raw, p, screen, lambda n: None)
        self._plan = plan
        self._data_start = int(plan.rec.qc["data_start_bytes"])
        plan.rec.qc["content_hash"] = f"{p.content_hash}:{digest.hexdigest()}" if digest \
            else None
        warn_messages(self.path, plan.rec.qc["warnings"])
        self.recording = plan.rec
        self.n_samples = int(plan.n_per.sum())

    def _screen(self, raw, buf, data_start: int, digest) -> _Screen:
        """:func:`eits.io.cwa._screen_blocks` range by range, each range its own map of
        the file (and the file hashed on the way, header and tail included)."""
        n_blocks = buf.size // BLOCK_BYTES
        if digest is not None:
            digest.update(memoryview(np.asarray(raw[:data_start])))
        parts = []
        for b0 in range(0, n_blocks, SCREEN_BLOCKS):
            nb = min(SCREEN_BLOCKS, n_blocks - b0)
            part = np.memmap(self.path, dtype=np.uint8, mode="r",
                             offset=data_start + b0 * BLOCK_BYTES, shape=(nb * BLOCK_BYTES,))
            if digest is not None:
                digest.update(memoryview(part))
            parts.append(_screen_blocks(self.path, np.asarray(part), data_start + b0 *
                                        BLOCK_BYTES, first_block=b0))
            del part
        if digest is not None:
            digest.update(memoryview(np.asarray(raw[data_start + n_blocks * BLOCK_BYTES:])))
        return _Screen.concatenate(parts)

    def _blocks_of(self, k0: int, k1: int) -> tuple[int, int]:
        """The used blocks (indices in sample order) holding samples ``k0:k1``."""
        start = self._plan.start
        b0 = max(0, int(np.searchsorted(start, k0, side="right")) - 1)
        return b0, max(b0, int(np.searchsorted(start, k1, side="left")))

    def select(self, k0: int, k1: int) -> Recording:
        """Samples ``k0:k1`` decoded, as :meth:`Recording.select` of the whole read."""
        pl = self._plan
        k0, k1 = max(0, int(k0)), min(self.n_samples, int(k1))
        if k1 <= k0:
            raise ValueError(f"{self.path}: samples {k0}:{k1} hold none of the file's "
                             f"{self.n_samples}")
        b0, b1 = self._blocks_of(k0, k1)
        pos = pl.pos[b0:b1]
        lo, hi = int(pos.min()), int(pos.max()) + 1
        span = np.memmap(self.path, dtype=np.uint8, mode="r",
                         offset=self._data_start + lo * BLOCK_BYTES,
                         shape=((hi - lo) * BLOCK_BYTES,))
        first = int(pl.start[b0])
        try:
            acc, gyr, ca, cg, _, _ = _decode_samples(
                np.asarray(span), pos - lo, pl.start[b0:b1] - first, pl.n_per[b0:b1],
                pl.packing[b0:b1], pl.light_scale[b0:b1], pl.rate[b0:b1], pl.seq[b0:b1],
                pl.swap_n, gyro=pl.gyro)
        finally:
            del span
        cut = slice(k0 - first, k1 - first)
        whole = self.recording
        blocks, segments = clip_tables(whole.blocks, whole.segments, k0, k1)
        qc = {**whole.qc, "clipped_acc": ca.tolist(), "clipped_gyr": cg.tolist()}
        return replace(whole, t_s=pl.clock.fill(k0, k1), acc_g=np.ascontiguousarray(acc[cut]),
                       gyr_dps=None if gyr is None else np.ascontiguousarray(gyr[cut]),
                       blocks=blocks, segments=segments, qc=qc,
                       history=whole.history + (f"samples {k0}:{k1}",))

    def chunks(self, chunk_samples: int = CHUNK_SAMPLES) -> Iterator[Recording]:
        """Consecutive chunks of whole blocks, each about ``chunk_samples`` samples (at
        least one block), first to last."""
        if chunk_samples <= 0:
            raise ValueError(f"chunk_samples = {chunk_samples}: must be > 0")
        start = self._plan.start
        k0 = 0
        while k0 < self.n_samples:
            b = int(np.searchsorted(start, k0 + chunk_samples, side="left"))
            k1 = int(start[b]) if b < start.size else self.n_samples
            yield self.select(k0, k1)
            k0 = k1


def iter_chunks(path: str | os.PathLike, chunk_samples: int = CHUNK_SAMPLES,
                params: ReadParams | None = None) -> Iterator[Recording]:
    """The file's samples in consecutive chunks of whole blocks (:meth:`CwaChunks.chunks`),
    each a :class:`~eits.io.Recording` with the whole read's sample times."""
    yield from CwaChunks(path, params).chunks(chunk_samples)
