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

# %%
from IPython.display import Markdown, display

from eits import pipeline, plots, reporting, stationary

res = pipeline.process(patient, keep_arrays=True)
rec, periods = res.recording, res.periods
display(reporting.provenance({"patient": patient, **res.params["stationary"]}, res.inputs))

# %% [markdown]
# ## Summary

# %%
summary = stationary.summary(periods, rec.duration_s)
display(summary)
csv = res.interim_dir / "periods.csv"
stationary.write_periods(periods, csv)
display(Markdown(f"The periods are written to `data/interim/{patient}/periods.csv` for review; "
                 "`eits.stationary.read_periods` reads an edited copy back."))

# %% [markdown]
# ## Periods over the gyroscope signal (24 h, then the first 10 minutes)

# %%
fig = plots.periods_over_gyro(rec, periods, title="head-frame gyroscope; still periods shaded")

# %%
first = rec.select(0, int(600 * rec.fs_hz))
fig = plots.periods_over_gyro(first, periods[periods.start < first.n_samples],
                              title="first 10 minutes: bed calibration and first movements")

# %% [markdown]
# Short pauses count as well as long ones: every period of 1.5 s or more is used.

# %%
fig = plots.period_durations(periods)

# %% [markdown]
# ## Warnings

# %%
display(Markdown("\n".join(f"- **warning:** {w}" for w in res.warnings) or "None."))
