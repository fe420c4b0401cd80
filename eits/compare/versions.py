"""What every comparison shares: the versions drawn in the thesis figures (raw,
calibrated, linear regression, the run's model), the bed calibration's heading window,
a processed result with its full-rate arrays, and those arrays as one
:class:`~eits.chunks.Chunks` whether the run held them whole or on disk."""

from __future__ import annotations

import contextlib
import os
import tempfile

import numpy as np

from eits import fsutil
from eits.chunks import Chunks, OnDisk
from eits.ondisk import NpyFile
from eits.params import PipelineParams
from eits.pipeline import Processed


def _base(processed: Processed) -> Chunks:
    """The run's calibrated head-frame recording with its rate before drift correction:
    ``Processed.recording`` (``keep_arrays``): an ``eits.chunks.OnDisk`` when the run was
    chunked, else the whole recording as one ``InMemory`` chunk; never corrected."""
    rec = processed.recording
    if not isinstance(rec, Chunks):
        raise ValueError("the comparison needs process(..., keep_arrays=True)")
    return rec


def _chunk_samples(processed: Processed, src: Chunks) -> int:
    """Samples a comparison holds at a time: the run's ``chunk`` setting, else the source's
    own chunks (a whole recording: all of it)."""
    return processed.run_params.chunk.samples(src.fs_hz) or src.chunk_samples


class _Scratch:
    """Where a comparison's orientations go: into memory for a whole recording (as
    today), into ``.npy`` files of a temporary folder for a :class:`Chunks` (beside the
    result's cache, else in the system's temporary folder; each file deleted when its
    orientation is scored, the folder on exit)."""

    def __init__(self, processed: Processed, src: Chunks):
        self.n = src.n_samples
        self.on_disk = isinstance(processed.recording, OnDisk)
        self._stack = contextlib.ExitStack()
        self.folder = None
        if self.on_disk:
            where = processed.interim_dir if processed.interim_dir is not None and \
                processed.interim_dir.exists() else None
            self.folder = self._stack.enter_context(fsutil.ScratchFolder(
                where or tempfile.gettempdir(), ".compare-"))

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self._stack.close()

    def new(self, name: str, dtype) -> np.ndarray | NpyFile:
        """An (N, 4) orientation to write: an array, or a new file."""
        if not self.on_disk:
            return np.empty((self.n, 4), dtype)
        safe = "".join(c if c.isalnum() else "_" for c in name)
        return NpyFile.create(f"{self.folder}/{safe}.npy", (self.n, 4), dtype)

    @staticmethod
    def done(q) -> None:
        """An orientation scored: its file deleted (memory: nothing to do)."""
        if isinstance(q, NpyFile):
            os.remove(q.path)


def _heading_window(processed: Processed) -> tuple[int, int] | None:
    """The bed calibration's samples the run's heading is referenced to (or None)."""
    hw = processed.alignment.get("heading_window")
    return (int(hw[0]), int(hw[1])) if hw else None


def _with_arrays(processed: Processed, registry=None) -> Processed:
    """``processed`` with its full-rate arrays: itself, or the same result computed again
    (``process(..., keep_arrays=True)``; an error if its inputs changed since)."""
    if isinstance(processed.recording, Chunks):
        return processed
    from eits.pipeline import process

    full = process(processed.patient.id, registry=registry, params=processed.run_params,
                   keep_arrays=True)
    if full.key != processed.key:
        raise ValueError(f"patient {processed.patient.id}: the inputs changed since "
                         f"result {processed.key}; run the report again")
    return full


# --------------------------------------------------------------------------- patient models


#: Versions of a recording the thesis figures compare (label -> drift model; "raw" is the
#: uncalibrated recording, "calibrated" the calibrated one without drift correction, and
#: "default" stands for the run's ``drift_model``).
FIGURE_VERSIONS = {"raw": None, "calibrated": "none", "linear regression": "linear_regression",
                   "default": "default"}


def _versions(p: PipelineParams) -> dict:
    """:data:`FIGURE_VERSIONS` with "default" replaced by the run's drift model's name."""
    out = {}
    for label, model in FIGURE_VERSIONS.items():
        if model == "default":
            if p.drift_model in ("none", "linear_regression"):
                continue
            out[f"{p.drift_model} (this report's model)"] = p.drift_model
        else:
            out[label] = model
    return out
