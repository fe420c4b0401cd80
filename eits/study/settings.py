"""What a study run reads and writes: its settings, its files and the columns of
``patients.csv`` (each documented in ``docs/exports.md``, "Study table")."""

from __future__ import annotations

from dataclasses import dataclass

#: The study page's tables, each written beside it as ``<name>.csv`` (the table as the
#: page shows it, :mod:`eits.study.page_tables`; docs/exports.md, "Study page tables").
TABLE_FILES = ("characteristics.csv", "quality.csv", "calibration.csv", "compliance.csv",
               "movement.csv", "hourly.csv", "outcome.csv", "provenance.csv",
               "parameters.csv")
#: The study page's day-by-day tables (% within the regimen's angle, hours met), written
#: (and shown) only when a patient has more than one day of wear
#: (:func:`eits.study.page.cohort_days`).
DAILY_TABLE_FILES = ("daily.csv", "daily_hours.csv")
#: Files a study run writes into ``reports/study/``, each recorded in the folder's manifest
#: (group :data:`OWNED`), and :data:`DAILY_TABLE_FILES` for more than one day of wear; only
#: those are ever replaced or deleted.
STUDY_FILES = ("index.html", "patients.csv", "failed.json", "provenance.json",
               ".eits-study", *TABLE_FILES)
OWNED = "study"
_MARKER = ".eits-study"
#: The de-identified export a study run writes into ``reports/study/`` with ``deidentify``
#: (``eits study --deidentify``, registry ``[study] deidentify = true``): one file to hand
#: out (docs/exports.md, "De-identified export").
DEIDENTIFIED_FILE = "deidentified.zip"

#: Columns of ``patients.csv`` copied from each patient's ``summary.json`` (same name).
SUMMARY_COLUMNS = (
    "compliance_all_pct", "compliance_first_pct", "compliance_rest_pct",
    "compliance_day_pct", "compliance_night_pct", "episodes", "episodes_total_min",
    "episodes_longest_min", "upright_hours_flagged", "tilt_median_deg",
    "speed_median_dps", "speed_p95_dps", "position_shifts_per_h", "immobility_bouts",
    "immobility_total_h", "hours_recorded", "worn_h", "off_head_h", "off_head_spells",
    "off_head_spells_registry", "excluded_h", "mount_changes", "fault_min", "faults",
    "wear_review_stretches",
    "wear_review_min", "gaps", "gaps_total_s",
    "skipped_blocks", "clipped_samples", "gyroscope", "surgery_end", "removal_time",
    "removal_source", "regimen", "regimen_recorded_pct", "regimen_hours_met",
    "regimen_hours_not_met", "regimen_days", "regimen_days_met", "regimen_excess_min",
)
#: Per-day columns of ``patients.csv``, ``day_<k>_<name>`` for each day of wear k (from
#: 1) of :func:`eits.regimen.days_table`, with their page header: the share of the day's
#: recorded time within the regimen's angle and the prescribed hours met.
DAY_COLUMNS = {"within_regimen_pct": ("within the regimen (%)", 1),
               "hours_met": ("hours met (n)", 0)}
#: The number of days of wear with recorded time, ``patients.csv`` column ``wear_days``.
WEAR_DAYS = "wear_days"


def day_column(day: int, name: str) -> str:
    """The ``patients.csv`` column of day ``day`` (from 1) of :data:`DAY_COLUMNS` ``name``:
    ``day_2_within_regimen_pct``."""
    return f"day_{day}_{name}"


def day_of_column(column: str) -> tuple[int, str] | None:
    """(day, name) of a per-day column (:func:`day_column`), None for another column."""
    head, _, rest = column.partition("_")
    k, _, name = rest.partition("_")
    return (int(k), name) if head == "day" and k.isdigit() and name in DAY_COLUMNS else None


#: Columns of ``patients.csv`` copied from each patient's ``quality.json`` (same name).
QUALITY_COLUMNS = ("calibrated", "calibration_gyr_method", "calibration_acc_method",
                   "drift_model", "drift_fallbacks", "protocol_mismatch", "warnings_count")
#: The study page's header (with its unit) and format of each column it shows from
#: ``patients.csv`` and the data-quality overview: ``column -> (header, format)``, the
#: format a number of decimals, ``"text"`` or ``"yes/no"`` (a flag). The one mapping the
#: page's headers come from; the CSV exports keep the names of docs/exports.md.
LABELS = {
    "patient": ("patient", "text"), "status": ("report", "text"),
    "level": ("level", "text"), "issues": ("issues", "text"),
    "compliance_all_pct": ("whole worn window (%)", 1),
    "compliance_first_pct": ("first 3 h (%)", 1),
    "compliance_rest_pct": ("3 h to removal (%)", 1),
    "compliance_day_pct": ("day (%)", 1), "compliance_night_pct": ("night (%)", 1),
    "episodes": ("deviation episodes (n)", 0), "episodes_total_min": ("in episodes (min)", 0),
    "episodes_longest_min": ("longest episode (min)", 0),
    "episodes_longest_hours_since_surgery": ("longest episode began (h after surgery)", 1),
    "upright_min": ("upright (min)", 0), "tilt_median_deg": ("median tilt (deg)", 1),
    "position_shifts_per_h": ("position shifts (per h)", 1),
    "hours_recorded": ("recorded (h)", 1), "worn_h": ("worn (h)", 1),
    "off_head_h": ("off the head (h)", 2), "gaps": ("gaps (n)", 0),
    "gaps_total_s": ("in gaps (s)", 0), "skipped_blocks": ("skipped blocks (n)", 0),
    "clipped_samples": ("clipped samples (n)", 0),
    "fault_min": ("sensor faults (min)", 0),
    "wear_review_min": ("worn on mixed evidence (min)", 0),
    "calibrated": ("sensor calibrated", "yes/no"), "gyroscope": ("gyroscope", "yes/no"),
    "calibration_gyr_method": ("gyroscope calibration", "text"),
    "calibration_acc_method": ("accelerometer calibration", "text"),
    "drift_model": ("drift model", "text"), "drift_fallbacks": ("drift-model fallbacks (n)", 0),
    "warnings_count": ("warnings (n)", 0),
    "protocol_mismatch": ("differs from the protocol", "text"),
    "study_graft_detachment": ("graft detached", "yes/no"),
    "study_rebubbling": ("rebubbled", "yes/no"),
    "regimen_days_met": ("days met (n)", 0), "regimen_days": ("days prescribed (n)", 0),
    WEAR_DAYS: ("days recorded (n)", 0),
}
#: How an outcome reads in a group's name ("graft detached: yes"); another key reads as
#: its name with spaces.
OUTCOME_LABELS = {"graft_detachment": "graft detached", "rebubbling": "rebubbled",
                  "age_band": "age band", "outcome_notes": "outcome notes"}

#: Outcome keys of the registry's ``[patients.<id>.study]`` table, as ``study_<key>``.
OUTCOME_KEYS = ("graft_detachment", "rebubbling", "outcome_notes", "age_band", "sex", "eye")


@dataclass(frozen=True)
class StudyParams:
    """Parameters of a study run and its data-quality flags.

    Attributes
    ----------
    jobs : int, default 2
        Patients processed at once (processes, not threads).
    retry_failed : bool, default False
        Build again the reports of patients that failed with the same key before.
    cohort_hours : int, default 24
        Hours since surgery shown in the cohort's hourly compliance figure.
    outcome : str, default "graft_detachment"
        Registry study key that groups patients in the compliance-by-outcome figure.
    min_worn_h : float, default 12
        Less worn time than this is a severe data-quality issue, h.
    max_off_head_h : float, default 1
        More off-head time than this is a data-quality issue, h.
    max_gaps_s : float, default 60
        More time in gaps than this is a data-quality issue, s.
    deidentify : bool, default False
        Also write the de-identified export :data:`DEIDENTIFIED_FILE` (so does the
        registry's ``[study] deidentify = true``).
    """

    jobs: int = 2
    retry_failed: bool = False
    cohort_hours: int = 24
    outcome: str = "graft_detachment"
    min_worn_h: float = 12.0
    max_off_head_h: float = 1.0
    max_gaps_s: float = 60.0
    deidentify: bool = False

    def __post_init__(self):
        if isinstance(self.jobs, bool) or not isinstance(self.jobs, int) or self.jobs < 1:
            raise ValueError(f"StudyParams.jobs = {self.jobs!r}: give a whole number >= 1")
        if self.outcome not in OUTCOME_KEYS and not self.outcome.startswith("cov_"):
            raise ValueError(f"StudyParams.outcome = {self.outcome!r}: choose one of "
                             f"{list(OUTCOME_KEYS)} or cov_<covariate>")
