# ---
# jupyter:
#   jupytext:
#     formats: py:percent
#   kernelspec:
#     display_name: Python (eits)
#     language: python
#     name: eits
# ---

# %% [markdown]
# # The study
#
# Every registered patient on one page: data quality first (so a bad recording is found
# before any analysis), then the cohort (Table 1), the patients' headline figures, the
# cohort's figures and the provenance. `eits study` (`make study`) writes this page with
# `patients.csv` beside it (every column in `docs/exports.md`, "Study table") and each
# table below as a CSV of what it shows ("Study page tables"). A cohort row gives the
# median [interquartile range] over the patients with a report, and their number n.

# %% tags=["parameters"]
study_dir = "reports/study"  # folder with patients.csv and provenance.json (set by eits study)
reports_dir = "reports"  # the reports folder holding each patient's reports/<id>/
registry = ""  # the study's registry (set by eits study; empty: data/patients.toml)

# %%
from IPython.display import HTML, Markdown, display

from eits.study import page, page_tables

c = page.load_cohort(study_dir, reports_dir, registry=registry or None)
tables = page_tables.page_tables(c)
page_tables.write_tables(tables, study_dir)
display(HTML(page.header_html(c.simulated)))
display(Markdown(page.counts_text(c.table)))

# %% [markdown]
# ## Data quality, worst first
# Levels: *failed* (no report: the error is shown), *bad* (too little worn time, no sensor
# calibration, or the drift model fell back to no correction), *check* (skipped blocks,
# clipping, long gaps or off-head time, an assumed removal time, drift-model fallbacks,
# warnings), *ok*. The thresholds are the study parameters in the provenance below.

# %%
display(HTML(page_tables.table_html(tables["quality"])))
display(HTML(page_tables.table_html(tables["calibration"])))

# %% [markdown]
# ## The cohort
# Table 1: the patients with a report, all and by outcome group, from the registry's study
# variables (`age_band`, `sex`, `eye` or `operated_eye`) and the end of surgery.

# %%
display(HTML(page_tables.table_html(tables["characteristics"])))

# %% [markdown]
# ## Patients
# Compliance is the % of worn time within the headline angle of supine; each patient's id
# opens its report. `patients.csv` holds every column (movement, calibration, outcomes,
# checksums) with full precision.

# %%
display(HTML(page_tables.table_html(tables["compliance"])))
display(HTML(page_tables.table_html(tables["movement"])))

# %% [markdown]
# ## Compliance per patient

# %%
fig = page.fig_compliance(c.table, c.headline_deg)

# %% [markdown]
# ## The cohort hour by hour
# Median over patients and the interquartile band of each hour's compliance; *patients* is
# the number of patients with worn time in the hour.

# %%
fig = page.fig_hourly(c.hourly, c.headline_deg)
display(HTML(page_tables.table_html(tables["hourly"])))

# %% [markdown]
# ## The cohort day by day
# For patients with more than one day of wear (day 1 = the first 24 h after the end of
# surgery): each patient's share of the day's recorded time within the regimen's angle (grey
# lines), the median over patients and the interquartile band; *n* is the number of
# patients with recorded time in the day. Unrecorded time is counted neither way.

# %%
if len(c.days):
    fig = page.fig_days(c.table, c.days)
    for name in ("daily", "daily_hours"):
        display(HTML(page_tables.table_html(tables[name])))
else:
    display(Markdown("One day of wear for every patient: the hourly figures above are the day."))

# %% [markdown]
# ## Where the heads pointed
# Time per ring (tilt from supine) and sector (direction of tilt, gravity form) of all
# patients' worn epochs pooled, in % of the pooled time.

# %%
fig = page.fig_sector(c.sectors)

# %% [markdown]
# ## Compliance by outcome
# Descriptive only: the number of patients of each group is in its label; no test is made.

# %%
fig = page.fig_outcome(c.table, c.params.outcome)
display(HTML(page_tables.table_html(tables["outcome"])))

# %% [markdown]
# ## Provenance

# %%
display(HTML(page_tables.table_html(tables["provenance"])))
display(HTML(page_tables.table_html(tables["parameters"])))
