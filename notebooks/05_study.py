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
# before any analysis), then the table of headline figures, the cohort's figures and the
# provenance. `eits study` (`make study`) writes this page with `patients.csv` beside it;
# every column is described in `docs/exports.md` ("Study table").

# %% tags=["parameters"]
study_dir = "reports/study"  # folder with patients.csv and provenance.json (set by eits study)
reports_dir = "reports"  # the reports folder holding each patient's reports/<id>/

# %%
from IPython.display import HTML, Markdown, display

from eits.study import page

c = page.load_cohort(study_dir, reports_dir)
t = c.table
if c.simulated:
    display(HTML(page.simulated_html(c.simulated)))
display(Markdown(page.counts_text(t)))

# %% [markdown]
# ## Data quality, worst first
# Levels: *failed* (no report: the error is shown), *bad* (too little worn time, no sensor
# calibration, or the drift model fell back to no correction), *check* (skipped blocks,
# clipping, long gaps or off-head time, an assumed removal time, drift-model fallbacks,
# warnings), *ok*. The thresholds are the study parameters in the provenance below.

# %%
display(HTML(page.quality_shown(c.quality).to_html()))

# %% [markdown]
# ## Patients
# Compliance is the % of worn time within the headline angle of supine; links open each
# patient's report. The main columns are shown; `patients.csv` holds every column (data
# quality, movement, calibration, outcomes, checksums).

# %%
display(HTML(page.table_html(t)))

# %% [markdown]
# ## Compliance per patient

# %%
fig = page.fig_compliance(t, c.headline_deg)

# %% [markdown]
# ## The cohort hour by hour
# Median over patients and the interquartile band of each hour's compliance; `patients` is
# the number of patients with worn time in the hour.

# %%
fig = page.fig_hourly(c.hourly, c.headline_deg)
display(HTML(page.hourly_shown(c.hourly).to_html()))

# %% [markdown]
# ## Where the heads pointed
# Time per ring (tilt from supine) and sector (direction of tilt, gravity form) of all
# patients' worn epochs pooled, in % of the pooled time.

# %%
fig = page.fig_sector(c.sectors)

# %% [markdown]
# ## Compliance by outcome
# Descriptive only: the numbers of patients in each group are in the labels; no test is made.

# %%
fig = page.fig_outcome(t, c.params.outcome)
display(c.outcome.set_index("group").round(1))

# %% [markdown]
# ## Provenance

# %%
display(HTML(page.provenance_html(c.provenance)))
