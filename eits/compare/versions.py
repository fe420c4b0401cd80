"""What every comparison shares: the versions drawn in the thesis figures (raw,
calibrated, linear regression, the run's model), the bed calibration's heading window and
a processed result with its full-rate arrays."""

from __future__ import annotations

from eits.params import PipelineParams
from eits.pipeline import Processed


def _heading_window(processed: Processed) -> tuple[int, int] | None:
    """The bed calibration's samples the run's heading is referenced to (or None)."""
    hw = processed.alignment.get("heading_window")
    return (int(hw[0]), int(hw[1])) if hw else None


def _with_arrays(processed: Processed, registry=None) -> Processed:
    """``processed`` with its full-rate arrays: itself, or the same result computed again
    (``process(..., keep_arrays=True)``; an error if its inputs changed since)."""
    if processed.recording is not None and processed.gyr_uncorrected is not None:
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
