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
# # Still periods
#
# The gyroscope's zero bias can only be measured while the head is still. The thesis picked
# these periods by hand; here they are detected automatically and reproducibly (windows of
# 0.5 s with small gyroscope and accelerometer scatter, lasting at least 1.5 s) and written to a
# CSV that a reviewer can edit and feed back.

# %% tags=["parameters"]
patient = "demo"
key = ""  # the processed result to show (set by `eits report`; empty: process or load now)
registry = ""  # the registry's path (set by `eits report`; empty: data/patients.toml)

# %%
import pandas as pd
from IPython.display import HTML, display

from eits import pipeline, plots, posture, reporting, safehtml, stationary, wording

res = pipeline.result(patient, key, registry)
periods = res.periods
sig = res.signals()
surgery_s = (pd.Timestamp(res.patient.surgery_end) - pd.Timestamp(0)).total_seconds()
display(HTML(reporting.page_header(res.patient)))

# %% [markdown]
# ## Summary

# %%
display(stationary.summary(periods, res.qc["duration_s"]))
display(HTML(reporting.periods_note(res)))

# %% [markdown]
# Where they were: a living head is never still, so on the head a period is a stretch whose
# attitude holds while breathing and the pulse move it (its mean rate is the bias); on the
# table or in the bed the sensor shows only its noise.

# %%
display(posture.period_place_table(periods, res.posture()))

# %% [markdown]
# ## Periods over the gyroscope signal (the whole recording, then its first 10 minutes)

# %%
plots.show(plots.periods_over_gyro(sig["all"], periods, t0_s=surgery_s,
                                   since="the end of surgery",
                                   title="head-frame gyroscope; still periods shaded"))

# %%
plots.show(plots.periods_over_gyro(sig["first"], periods, since="the start of the recording",
                                   bin_s=1.0, title="first 10 minutes of the recording: "
                                   "1 s means over their range"))

# %% [markdown]
# At the full rate 10 minutes are about 100 samples a pixel column and the sensor's noise
# fills them: each axis is drawn as its mean over 1 s (the line) over the range of its samples
# in that second (the light band), so the rate and each movement can be read.

# %% [markdown]
# Short pauses count as well as long ones: every period of 1.5 s or more is used.

# %%
plots.show(plots.period_durations(periods))

# %% [markdown]
# ## Warnings

# %%
display(HTML(safehtml.warnings_html(res.warnings, none="The processing raised no warning "
                                     "for this recording.")))

# %% [markdown]
# ## Provenance

# %%
display(reporting.provenance(result=res, parameters={
    "patient": patient, **wording.stationary_settings(res.params["stationary"])}))
