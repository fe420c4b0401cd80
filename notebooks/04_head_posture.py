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
# # Head posture after DMEK
#
# Where the head was relative to gravity, and for how long. The air bubble under the graft rises
# to the highest point of the anterior chamber, so what matters is the angle between the eye's
# axis and the vertical (the tilt from supine) and the direction of that tilt; rotation about
# the vertical does not matter. Tilt comes from gravity in the head frame (drift-free); the
# thesis's sector plot (its eq. 7) is shown beside it.

# %% tags=["parameters"]
patient = "demo"
key = ""  # the processed result to show (set by `eits report`; empty: process or load now)

# %%
from IPython.display import Markdown, display

from eits import pipeline, plots, posture, reporting

res = pipeline.load(patient, key) if key else pipeline.process(patient)
ep = res.posture()
s = reporting.Shown(res.summary())
display(reporting.provenance(result=res, parameters={
    "patient": patient, "surgery_end": res.patient.surgery_end,
    "operated_eye": res.patient.operated_eye,
    "drift_model": res.params["drift_model"]}))

# %% [markdown]
# ## Compliance: % of time within each angle of supine

# %%
display(posture.compliance(ep).round(1))
display(Markdown(
    f"**{s['compliance_all_pct']:.1f} %** of the recorded {s['hours_recorded']:.1f} h within "
    f"{s['headline_deg']:g} deg of supine; {s['compliance_first_pct']:.1f} % in the first "
    f"{ep.params.first_hours:g} h and {s['compliance_rest_pct']:.1f} % after; "
    f"{s['compliance_day_pct']:.1f} % by day and {s['compliance_night_pct']:.1f} % at night. "
    f"Median tilt {s['tilt_median_deg']:.1f} deg, mean {s['tilt_mean_deg']:.1f} deg."))

# %% [markdown]
# ## Tilt over 24 hours

# %%
fig = plots.tilt_timeline(ep)

# %% [markdown]
# ## Hour by hour
# Minutes out of tolerance, minutes upright (hours with more than 10 minutes upright are
# flagged, as in SUPER-DMEK) and position shifts.

# %%
hr = posture.hourly(ep)
display(hr.round(1).set_index("hour"))
fig = plots.hourly_heatmap(hr)

# %% [markdown]
# ## Deviation episodes (beyond the headline angle for 1 minute or more)

# %%
eps = posture.episodes(ep)
display(Markdown(f"{s['episodes']} episodes, {s['episodes_total_min']:.0f} min in total, the "
                 f"longest {s['episodes_longest_min']:.1f} min."))
display(eps.assign(start=eps["start"].dt.strftime("%Y-%m-%d %H:%M:%S")).round(1))
fig = plots.episode_durations(eps)

# %% [markdown]
# ## Posture categories and movement

# %%
display(posture.category_time(ep).round(2))
display(Markdown(
    f"Angular speed: median {s['speed_median_dps']:.1f}, 95th percentile "
    f"{s['speed_p95_dps']:.1f}, 99th {s['speed_p99_dps']:.1f} deg/s. "
    f"{s['position_shifts_per_h']:.1f} position shifts per hour; {s['immobility_bouts']} "
    f"immobility bouts (< 5 deg for >= 5 min) totalling {s['immobility_total_h']:.1f} h."))

# %% [markdown]
# ## Graft support
# For each tilt the bubble moves away from the lowest part of the cornea; the table gives the
# time each graft quadrant of the operated eye was that lowest part (tilts of 15 deg or more).

# %%
g = posture.graft_time(ep)
display(g.round(2) if g is not None else Markdown("Operated eye not given in the registry."))

# %% [markdown]
# ## Sector plots
# Rings: tilt from supine < 30, 30-60, 60-90, > 90 deg; 12 sectors of 30 deg centred on the head
# axes; colour: time relative to the largest sector. The thesis form projects the head's z axis
# on the reference plane, so every change of heading (turning in bed, being wheeled, walking, or
# gyroscope drift) turns it; the gravity form is the tilt relative to gravity in head
# coordinates and is the same whatever the heading, which is why the two differ.

# %%
for w in ep.windows[:3]:
    fig = plots.sector_pair(ep.window(w), title=w)

# %%
fig = plots.sector_plot(ep.window("all")["direction_deg"], ep.window("all")["tilt_deg"],
                        absolute=True, title="gravity form, % of time (all)")

# %% [markdown]
# Each hour since surgery (gravity form):

# %%
fig = plots.sector_multiples(ep, [f"hour {k}" for k in range(24)])

# %% [markdown]
# ## Wear and data quality

# %%
oh = posture.off_head(ep)
display(Markdown(
    f"- gaps: {len(res.gaps)} ({res.gaps['duration_s'].clip(lower=0).sum():.1f} s)\n"
    f"- skipped blocks: {res.qc.get('n_blocks_skipped', 0)}\n"
    f"- clipped samples (acc, gyro per axis): {res.qc.get('clipped_acc')}, "
    f"{res.qc.get('clipped_gyr')}\n"
    f"- probably off the head (still, below {ep.params.off_head_temp_c:g} deg C): "
    f"{oh['duration_min'].sum():.0f} min in {len(oh)} periods\n"
    f"- sensor calibration: {'applied' if res.qc.get('calibrated') else 'NONE (warning)'}\n"
    f"- drift model: {res.qc.get('drift_model')}"))
display(Markdown("\n".join(f"- **warning:** {w}" for w in [*res.warnings, *ep.warnings])
                 or "No warnings."))
