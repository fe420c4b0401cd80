"""The study level: every registered patient in one table, one data-quality page and
cohort figures (``eits study``, notebook 05).

:func:`run_study` brings every patient's report up to date and writes ``reports/study/``:

1. For each registered patient, :func:`~eits.study.run.report_state` compares the key in its
   ``reports/<id>/summary.json`` with :func:`current_key`, the cache key the pipeline would
   compute now (:func:`eits.pipeline.cache_key`: the recording's SHA-256, the registry
   entry, the calibration file, the reviewed periods file, the parameters and the code),
   found by hashing the recording without decoding it. A report is *missing*, *stale* (the
   keys differ) or *current*.
2. Missing and stale reports are built in parallel over patients
   (:func:`eits.reporting.build_patient_report` in a process pool of ``jobs`` processes).
   A patient whose report fails is recorded with its error (one line) and its key in
   ``reports/study/failed.json``; it is not retried until its key changes (or with
   ``retry_failed``), so a second run with nothing changed reprocesses nothing.
3. :func:`patients_table` builds one row per patient from its ``summary.json``, its
   exports (``quality.json``, ``hourly.csv``, ``episodes.csv``; :mod:`eits.exports`) and
   its registry ``study`` table (the outcomes); a failed patient is a row with its error.
   The table is written to ``patients.csv``; notebook 05 (parameterised, no logic) reads
   it with :func:`load_cohort` and shows the data-quality overview (:func:`quality_overview`,
   GGIR's data-quality report as the model), Table 1 of the cohort, the patients' tables
   closed by the cohort's median [IQR], the cohort figures and the provenance, each table
   written beside the page as the CSV of what it shows (:mod:`~eits.study.page_tables`).
4. The study folder is assembled in a temporary folder and published whole
   (:func:`eits.reporting.publish`).

Every column of ``patients.csv`` is in ``docs/exports.md`` ("Study table").

The rooms: :mod:`~eits.study.settings` (the settings, files and columns),
:mod:`~eits.study.table` (the table and the data-quality overview),
:mod:`~eits.study.run` (the plan, the parallel build, publishing),
:mod:`~eits.study.page` (the cohort and its figures for notebook 05) and
:mod:`~eits.study.page_tables` (the page's tables, their headers with units and CSVs).
"""

from eits.reporting import STUDY_DIR
from eits.study.page import Cohort, cohort_hourly, load_cohort, outcome_groups
from eits.study.run import current_key, plan, provenance, report_state, run_study
from eits.study.settings import STUDY_FILES, StudyParams
from eits.study.table import patients_table, quality_overview

__all__ = ["StudyParams", "Cohort", "current_key", "report_state", "plan", "run_study",
           "patients_table", "quality_overview", "cohort_hourly", "outcome_groups",
           "load_cohort", "provenance", "STUDY_FILES", "STUDY_DIR"]
