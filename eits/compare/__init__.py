"""Comparisons across models and recordings, above the pipeline: every bias model (and VQF,
Fusion) on a patient's recording, and thesis eq. 6 on the bench recordings.

Everything here runs the one chain (:func:`eits.chain.orient`) with the run's
:class:`~eits.params.PipelineParams`, so the comparison sees the same still periods,
drift parameters and orientation settings as the report's own result; only the bias model
(or the filter) differs. :mod:`eits.evaluation` keeps the metrics. Results are cached by
:func:`eits.store.stage_key`: beside the patient's processed result, and per bench
recording.

The rooms: :mod:`~eits.compare.patient` (the models on a patient's recording),
:mod:`~eits.compare.bench` (eq. 6 on the bench recordings), :mod:`~eits.compare.first_hours`
(the thesis's first-hours sector data) and :mod:`~eits.compare.versions` (what they share).
"""

from eits.compare.bench import (
    bench_figures,
    bench_for,
    bench_params,
    bench_scores,
    bench_status,
    benches_for,
    score_models,
)
from eits.compare.first_hours import first_hours_sectors, versions_in
from eits.compare.patient import compare_models, comparison, is_cached
from eits.compare.versions import FIGURE_VERSIONS

__all__ = ["bench_figures", "bench_for", "bench_params", "bench_scores", "bench_status",
           "benches_for", "score_models", "first_hours_sectors", "versions_in",
           "compare_models", "comparison", "is_cached", "FIGURE_VERSIONS"]
