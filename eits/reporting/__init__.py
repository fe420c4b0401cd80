"""Reports: a patient's report folder built from its stored results, and the notebook
runner that every page (patient, calibration, study) goes through.

The rooms: :mod:`~eits.reporting.runner` (run a notebook, render offline HTML,
provenance), :mod:`~eits.reporting.index` (the patient index page and the HTML helpers
pages share), :mod:`~eits.reporting.publish` (a folder put in place whole, recovery,
currency) and :mod:`~eits.reporting.build` (:func:`build_patient_report`: compute, then
render).
"""

from eits.reporting.build import build_patient_report, report_key
from eits.reporting.index import (
    DRIFT_PAGE,
    PATIENT_NOTEBOOKS,
    TITLES,
    build_index,
    html_table,
    page_header,
)
from eits.reporting.publish import MARKER, OWNED, STUDY_DIR, is_current, publish
from eits.reporting.runner import (
    KERNEL,
    NOTEBOOKS,
    REPO_ROOT,
    ReportError,
    Shown,
    git_commit,
    make_offline,
    notebook_parameters,
    notebook_path,
    periods_note,
    print_css,
    provenance,
    run_notebook,
    without_paths,
)

__all__ = ["build_patient_report", "report_key", "DRIFT_PAGE", "PATIENT_NOTEBOOKS", "TITLES",
           "build_index", "html_table", "page_header", "print_css", "MARKER", "OWNED",
           "STUDY_DIR", "is_current", "publish", "KERNEL", "NOTEBOOKS", "REPO_ROOT",
           "ReportError", "Shown", "git_commit", "make_offline", "notebook_parameters",
           "notebook_path", "periods_note", "provenance", "run_notebook", "without_paths"]
