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
# between periods. Each runs with this report's orientation estimator; the thesis's Madgwick
# filter runs beside them with the report's model (VQF and Fusion are compared in
# `make bench`, `benchmarks/RESULTS.md`). The thesis's figures
# (figs. 5 and 10-16, tables 1-2) are reproduced on the bench recordings of this sensor and on
# the patient's first 3 hours.

# %% tags=["parameters"]
patient = "demo"
key = ""  # the processed result to show (set by `eits report`; empty: process or load now)
registry = ""  # the registry's path (set by `eits report`; empty: data/patients.toml)
bench = "auto"  # bench recordings for eq. 6 ("auto": every one of the sensor; empty: none)

# %%
import pandas as pd
from IPython.display import HTML, Markdown, display

from eits import compare, pipeline, plots, reporting, safehtml, wording

res = pipeline.result(patient, key, registry)
benches = (compare.benches_for(res.patient, res.registry) if bench == "auto"
           else [b for b in [bench] if b])
truth = res.patient.truth or None  # the truth's file: loaded only to compute the comparison
compute = not key  # `eits report` computed it before this page started: read it only
cmp = compare.comparison(res, truth=truth, registry=res.registry, compute=compute)
surgery_s = (pd.Timestamp(res.patient.surgery_end) - pd.Timestamp(0)).total_seconds()
since = "the end of surgery"
display(HTML(reporting.page_header(res.patient)))

# %% [markdown]
# ## The models side by side on this recording

# %%
display(wording.model_table(cmp["table"]))
display(Markdown(
    "Heading and tilt error are measured against the simulated truth, and *sector diff.* is "
    "the share of time the model's sector plot puts in another cell than the truth's; the "
    "range of yaw needs no truth: the range the yaw angle covers over the recording, which "
    "heading drift inflates." if truth is not None else
    "No ground truth for this patient: the range of yaw (over the recording) is the drift "
    "indicator; heading drift inflates it."))

# %%
if cmp["series"]:
    plots.show(plots.error_over_time(cmp["series"], t0_s=surgery_s, since=since))

# %% [markdown]
# ## Bias estimated by each model

# %%
plots.show(plots.bias_models(cmp["bias_t_s"], cmp["biases"], step=1, t0_s=surgery_s,
                             since=since))

# %% [markdown]
# ## The thesis form of the sector plot (thesis eq. 7) beside the gravity form
# The thesis form projects the head's z axis on the reference plane, so every change of
# heading (turning in bed, being wheeled, walking, or gyroscope drift) turns it; the gravity
# form (page 04) is the tilt relative to gravity in head coordinates and is the same whatever
# the heading, which is why the two differ. Thesis-form labels name the axis of rotation
# (thesis 3.4). One colour scale per figure, in % of the window's worn time.

# %%
ep = res.posture()
for w in ep.windows[:3]:
    plots.show(plots.sector_pair(ep.window(w), title=plots.window_title(ep, w)))

# %% [markdown]
# ### The first 3 hours after surgery (thesis figs. 14-16)
# Raw, calibrated, linear regression and this report's model; thesis form above, gravity form
# below; one colour scale for all eight plots, in % of the first 3 h.

# %%
first = compare.first_hours_sectors(res)
versions = compare.versions_in(first)
thesis = [(f"{v}, thesis form", first[f"{v}|thesis_direction_deg"], first[f"{v}|tilt_deg"],
           "thesis") for v in versions]
gravity = [(f"{v}, gravity form", first[f"{v}|direction_deg"], first[f"{v}|tilt_deg"],
            "gravity") for v in versions]
top = plots.sector_max_pct(thesis + gravity, ep.params.sectors, ep.params.rings_deg)
for panels in (thesis, gravity):
    plots.show(plots.sector_grid(panels, ncols=2, vmax_pct=top, sectors=ep.params.sectors,
                                 rings_deg=ep.params.rings_deg))

# %% [markdown]
# ## Thesis tables 1 and 2 on this recording: alpha and beta of the linear regression
# The linear regression fits a line to the gyroscope's rate over each still period (thesis
# eqs. 2-4; `b_i`, `t_i` the rate and time of the period's samples, bars their means):
#
# ```
#     b     = alpha + beta * t                                          (2)
#     alpha = b_bar - beta * t_bar                                      (3)
#     beta  = sum (t_i - t_bar)(b_i - b_bar) / sum (t_i - t_bar)^2      (4)
# ```
#
# Here, as in the thesis, `t` runs from the start of the recording, so **alpha is the
# period's line taken back to the start of the recording**, not the bias the period
# measured: for a period hours in, a beta of a thousandth of a deg/s per s becomes several
# deg/s of alpha. The bias each period measured is `b_bar = alpha + beta * t_bar`, in the
# last three columns. Only the periods after the end of surgery are listed (the first 12;
# before it the sensor is on the table or in the bed); start in hours since the end of
# surgery; alpha and the bias in deg/s, beta in deg/s per s.

# %%
display(wording.period_alpha_beta(cmp["alpha"], cmp["beta"], res.periods,
                                  t0_s=float(res.arrays["first_t_s"][0]),
                                  surgery_end_s=surgery_s).style.format("{:.3g}"))

# %% [markdown]
# ## Thesis eq. 6 on the bench recordings (known starting position every hour)
# Each reference period is scored twice: in sample, as the thesis did (the model was fitted on
# all still periods, including that one), and out of sample (fitted without the still periods
# overlapping it or every second reference period, two interleaved folds, so the model has not
# seen it and NMNI does not zero it; its neighbours stay in the fit). Per recording: the
# RMSE against hours from the start (thesis fig. 13), roll, pitch and yaw of the raw,
# calibrated and corrected recording (thesis figs. 5, 10-12) and tables 1-2 for its hourly
# reference periods.
#
# Eq. 6 is the thesis's RMSE (eq. 5) with the known angle of a reference period, 0 deg
# (the sensor is back in its starting position), over the `n` samples `y_i` of the period,
# for roll, pitch and yaw; the figures sum the three:
#
# ```
#     RMSE = sqrt( sum_i (y_i - y_hat_i)^2 / n )                       (5)
#          = sqrt( sum_i y_i^2 / n )          with y_hat_i = 0          (6)
# ```
#
# **Yaw is unwrapped** before it is scored: a heading that drifted by a whole turn is 360 deg
# off, not 0 (scored wrapped, as a plain reading of eq. 6 would, the raw gyroscope can score
# better than the calibrated one purely because its drift wrapped around). Each estimate's
# heading is unwrapped relative to this report's own model, whose drift difference unwraps
# without ambiguity (`eits.evaluation.rmse_eq6`); roll and pitch are the wrapped angles.

# %%
if not benches:
    display(Markdown("No bench recording of this sensor is registered."))
all_scores, figs = {}, {}
for b in benches:
    scores = compare.bench_scores(b, registry=res.registry, params=res.run_params,
                                  compute=compute)
    bf = compare.bench_figures(b, registry=res.registry, params=res.run_params,
                               compute=compute)
    all_scores[b], figs[b] = scores, bf
    display(Markdown(f"### Bench recording `{b}` ({bf['hours']:.1f} h)"))
    display(wording.pooled_scores(scores).style.format("{:.3f}", na_rep="-"))
    # the figures here, before the tables of this recording
    plots.show(plots.rmse_vs_time(scores, title=f"{b}: RMSE per reference period "
                                  "(thesis fig. 13)"))
    plots.show(plots.euler_panels(bf["t_s"], bf["euler"], title=f"{b}: roll, pitch and yaw "
                                  "(thesis figs. 5, 10-12)",
                                  reference_start_h=bf["alpha"]["start (h from the start)"]))
    display(Markdown(wording.calibrated_worse_note(scores)))
    display(bf["alpha"].style.format("{:.4g}").set_caption(
        f"Table 1 ({b}): alpha per reference period (deg/s)"))
    display(bf["beta"].style.format("{:.3g}").set_caption(
        f"Table 2 ({b}): beta per reference period (deg/s per s)"))

# %% [markdown]
# ### The bench recordings side by side
# As the thesis compared its 7 h and 8 h recordings of the same sensor: the RMSE per
# reference period, and alpha and beta at the same hours of each recording.

# %%
if len(benches) > 1:
    for scoring in ("in-sample", "out-of-sample"):
        plots.show(plots.rmse_benches(all_scores, scoring))  # before the tables
    display(wording.benches_side_by_side({b: f["alpha"] for b, f in figs.items()}
                                         ).style.format("{:.4g}", na_rep="").set_caption(
        "Table 1 side by side: alpha (deg/s)"))
    display(wording.benches_side_by_side({b: f["beta"] for b, f in figs.items()}
                                         ).style.format("{:.3g}", na_rep="").set_caption(
        "Table 2 side by side: beta (deg/s per s)"))
else:
    display(Markdown("Only one bench recording of this sensor: nothing to set beside it."))

# %% [markdown]
# ## The model this report uses
# `temperature_interp` (set in `eits.params.PipelineParams.drift_model`): on the simulated
# bench and patients it has the smallest heading error. The bias follows the recorded
# temperature between still periods (the sensor warms on the forehead, cools when the patient
# sits up) and the slow wander that temperature does not explain is interpolated from the
# periods on either side; inside still periods the rate is integrated as zero (NMNI).

# %%
display(HTML(safehtml.warnings_html(res.warnings, none="The processing raised no "
                                     "warning for this recording.")))

# %% [markdown]
# ## Provenance

# %%
display(reporting.provenance(result=res, parameters={
    "patient": patient, "bench": ", ".join(benches),
    "drift_model": res.params["drift_model"]}))
