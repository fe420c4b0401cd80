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
# # Gyroscope drift correction
#
# After sensor calibration, what still turns the estimated head slowly is the gyroscope's zero
# bias, which changes with temperature and wanders. Each model below estimates it from the still
# periods of this recording: the thesis's linear regression (section 3.2, the mean of the
# neighbouring periods in between, fig. 8), the same fits interpolated in time, NMNI (no motion,
# no integration), a temperature model, and the temperature model with its residual interpolated
# between periods. VQF, with its own bias estimation, runs beside them.

# %% tags=["parameters"]
patient = "demo"
key = ""  # the processed result to show (set by `eits report`; empty: process or load now)
bench = "auto"  # bench recordings for eq. 6 ("auto": every one of the sensor; empty: none)

# %%
import pandas as pd
from IPython.display import Markdown, display

from eits import compare, pipeline, plots, reporting
from eits.simulate import Truth

res = pipeline.load(patient, key) if key else pipeline.process(patient)
benches = compare.benches_for(res.patient) if bench == "auto" else [b for b in [bench] if b]
truth = Truth.load(res.patient.truth) if res.patient.truth else None
cmp = compare.comparison(res, truth=truth)
display(reporting.provenance(result=res, parameters={
    "patient": patient, "bench": ", ".join(benches),
    "drift_model": res.params["drift_model"]}))

# %% [markdown]
# ## The models side by side on this recording

# %%
display(cmp["table"].round(3).set_index("method"))
display(Markdown(
    "Heading and tilt error are measured against the simulated truth; `yaw_span_deg` needs no "
    "truth: the range the yaw angle covers over the recording, which heading drift inflates."
    if truth is not None else
    "No ground truth for this patient: `yaw_span_deg` (the range of the yaw angle over the "
    "recording) is the drift indicator; heading drift inflates it."))

# %%
if cmp["series"]:
    fig = plots.error_over_time(cmp["series"])

# %% [markdown]
# ## Bias estimated by each model

# %%
fig = plots.bias_models(cmp["bias_t_s"], cmp["biases"], step=1)

# %% [markdown]
# ## Thesis tables 1 and 2: alpha and beta of the linear regression per still period
# The first 12 of the periods (alpha in deg/s, beta in deg/s per second); t in s from the start.

# %%
display(pd.concat([cmp["alpha"], cmp["beta"]], axis=1).head(12).style.format("{:.3g}"))

# %% [markdown]
# ## Thesis eq. 6 on the bench recording (known starting position every hour)
# Each reference period is scored twice: in sample, as the thesis did (the model was fitted on
# all still periods, including that one), and out of sample (fitted without the still periods
# overlapping it, so the model has not seen it and NMNI does not zero it). Figure: RMSE against
# elapsed time (thesis fig. 13).

# %%
if not benches:
    display(Markdown("No bench recording of this sensor is registered."))
for b in benches:
    scores = compare.bench_scores(b, params=res.run_params)
    display(Markdown(f"### Bench recording `{b}`"))
    pooled = scores[scores.period == "all"].pivot(index="model", columns="scoring",
                                                  values="sum_deg")
    display(pooled.round(3))
    fig = plots.rmse_vs_time(scores)

# %% [markdown]
# ## The model this report uses
# `temperature_interp` (set in `eits.params.PipelineParams.drift_model`): on the simulated
# bench and patients it has the smallest heading error. The bias follows the recorded
# temperature between still periods (the sensor warms on the forehead, cools when the patient
# sits up) and the slow wander that temperature does not explain is interpolated from the
# periods on either side; inside still periods the rate is integrated as zero (NMNI).

# %%
display(Markdown("\n".join(f"- **warning:** {w}" for w in res.warnings) or "No warnings."))
