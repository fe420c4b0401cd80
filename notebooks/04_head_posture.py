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
# the vertical does not matter. Tilt and direction come from gravity in the head frame (the
# gravity form, free of heading drift). The thesis's heading-dependent sector plot (its eq. 7)
# is on page 03, with the drift comparison, for a recording with a gyroscope (only a gyroscope
# gives the heading).

# %% tags=["parameters"]
patient = "demo"
key = ""  # the processed result to show (set by `eits report`; empty: process or load now)
registry = ""  # the registry's path (set by `eits report`; empty: data/patients.toml)

# %%
import pandas as pd
from IPython.display import HTML, Markdown, display

from eits import pipeline, plots, posture, regimen, reporting, safehtml, wording

pd.set_option("display.max_colwidth", None)  # definitions are read in full
pd.set_option("display.max_rows", None)  # every hour and episode of the whole wear
res = pipeline.result(patient, key, registry)
ep = res.posture()
s = reporting.Shown(posture.summary(ep, res.qc, gaps=res.gaps))
display(HTML(reporting.page_header(res.patient)))
display(HTML(reporting.html_table(wording.patient_facts(res.patient, ep))))

# %% [markdown]
# ## Words used on this page
# - **Tilt from supine**: the angle between the forehead's axis and the vertical (0 deg lying
#   face up, 90 deg on the side or sitting up, 180 deg face down).
# - **Direction of tilt**, named by the lowest side of the head: *left ear down*, *right ear
#   down*, *chin down* (the head tilted forward, as when sitting up) and *chin up* (tilted
#   back). The sector plots use these four names.
# - **Worn time**: the time the sensor was on the head between the end of surgery and its
#   removal; every percentage on this page is of worn time.
# - The posture categories are defined once, in their table below.

# %% [markdown]
# ## Compliance: % of worn time within each angle of supine

# %%
display(wording.compliance_table(ep))
display(Markdown(
    f"Median tilt {s['tilt_median_deg']:.1f} deg, mean {s['tilt_mean_deg']:.1f} deg. "
    + wording.sector_reading(ep, share=False)))

# %% [markdown]
# ## Day by day
# Each day of wear (day 1 = the first 24 h after the end of surgery, day 2 the next 24 h,
# ...) and the night inside it ("night k": the night-window epochs of day k): worn time,
# the share within the regimen's angle and within 30 deg, the deviation episodes that
# start in it and the time each graft quadrant was unsupported (`daily.csv` has every
# column; the hours met are on the index page).

# %%
days = regimen.days_table(ep, res.regimen())
display(wording.day_by_day_table(days, res.regimen().within_deg) if len(days) > 1 else
        Markdown("One day of wear: the compliance table above is the day's."))

# %% [markdown]
# ## Tilt over the wear
# Hours since the end of surgery below, clock time above; the stretches that are not counted
# are shaded (before surgery, off the head, excluded, after removal); the night is the band
# at the top.

# %%
plots.show(plots.tilt_timeline(ep))

# %% [markdown]
# ## Sector plots (gravity form)
# The centre is the time within 30 deg of supine, as one cell with its percentage (at a few
# degrees of tilt the direction means nothing); beyond it, rings of tilt (30-60, 60-90,
# > 90 deg, their edges on the scale under each plot) in 12 sectors of 30 deg centred on the
# head axes, named by the lowest side of the head. Each cell: % of the window's worn time;
# ONE colour scale for the cells beyond the centre of all plots of a figure.

# %%
names = ep.windows[:3] + ["day", "night"]
panels = [(plots.window_title(ep, w), ep.window(w)["direction_deg"], ep.window(w)["tilt_deg"])
          for w in names]
plots.show(plots.sector_grid(panels, ncols=3, sectors=ep.params.sectors,
                             rings_deg=ep.params.rings_deg))

# %% [markdown]
# Each hour since the end of surgery over the whole wear, day by day (same centre, rings and
# sectors as above; colour: % of that hour's worn time, one scale for all hours of all days):

# %%
for fig in plots.hour_sector_days(ep):  # figures of 12 hours: each fits a printed page
    plots.show(fig)

# %% [markdown]
# ## Hour by hour
# Minutes out of tolerance (beyond the headline angle), minutes upright (hours with more than
# 10 minutes upright are flagged, as in SUPER-DMEK), position shifts and the minutes inside the
# night window (the night of the compliance table: the hours at its edges hold part of it).

# %%
display(wording.hourly_table(ep))

# %% [markdown]
# ## Deviation episodes (beyond the headline angle for 1 minute or more)
# Numbered in order of start: the numbers of the index page and of `episodes.csv`.

# %%
table = wording.episodes_table(ep)
display(Markdown(f"{s['episodes']} episodes, {s['episodes_total_min']:.0f} min in total, the "
                 f"longest {s['episodes_longest_min']:.1f} min."))
display(table)
if len(table):
    plots.show(plots.episode_durations(posture.episodes(ep)))

# %% [markdown]
# ## Posture categories and movement
# Each epoch gets one category from the direction of gravity in head coordinates; the table
# says how each is defined.

# %%
display(wording.category_table(ep))
display(Markdown(
    ("Angular speed" if res.has_gyroscope else "Angular speed (no gyroscope: how fast "
     "gravity's direction turns, blind to a turn about the vertical; 0.2-0.9 deg/s at rest)")
    + f": median {s['speed_median_dps']:.1f}, 95th percentile "
    f"{s['speed_p95_dps']:.1f}, 99th {s['speed_p99_dps']:.1f} deg/s. "
    f"{s['position_shifts_per_h']:.1f} position shifts per hour; {s['immobility_bouts']} "
    f"immobility bouts (< 5 deg for >= 5 min) totalling {s['immobility_total_h']:.1f} h."))

# %% [markdown]
# ## Graft support
# For each tilt the bubble moves away from the lowest part of the cornea; the table gives the
# time each graft quadrant of the operated eye was that lowest part (tilts of 15 deg or more),
# with the direction of tilt that does it.

# %%
g = wording.graft_table(ep, eye=res.patient.operated_eye, supported_row=False)
display(g if g is not None else Markdown("Operated eye not given in the registry."))
gmin = ep.params.graft_min_tilt_deg
display(Markdown(f"The rest of the time (tilt below {gmin:g} deg"
                 + (f": the 'within {gmin:g} deg' column of the compliance table"
                    if gmin in ep.params.thresholds_deg else "")
                 + ") the whole graft is supported."))

# %% [markdown]
# ## Wear and data quality

# %%
oh = posture.off_head(ep)
dq = posture.data_quality(ep)
display(Markdown(
    f"- worn and counted: {dq['worn_h']:.1f} h; before surgery {dq['before_surgery_h']:.1f} h, "
    f"after removal {dq['after_removal_h']:.1f} h, off the head {dq['off_head_h']:.2f} h, "
    f"excluded {dq['excluded_h']:.2f} h (none of these counted)\n"
    f"- gaps: {len(res.gaps)} ({res.gaps['duration_s'].clip(lower=0).sum():.1f} s)\n"
    f"- skipped blocks: {res.qc.get('n_blocks_skipped', 0)}\n"
    + (f"- clipped samples (accelerometer, gyroscope): {sum(res.qc.get('clipped_acc') or [0])}, "
       f"{sum(res.qc.get('clipped_gyr') or [0])}\n" if res.has_gyroscope else
       f"- clipped samples (accelerometer): {sum(res.qc.get('clipped_acc') or [0])}; no "
       "gyroscope: the gravity form only, from the accelerometer\n") +
    f"- off the head: {oh['duration_min'].sum():.0f} min in {len(oh)} spell(s)\n"
    f"- sensor calibration: {'applied' if res.qc.get('calibrated') else 'NONE (warning)'}\n"
    f"- drift model: {safehtml.md(res.qc.get('drift_model'))}"))
if len(oh):
    display(oh.assign(start=oh["start"].astype(str), end=oh["end"].astype(str)).rename(
        columns={"duration_min": "duration (min)"}).round(1).set_index("start"))
if len(ep.review):
    display(Markdown(f"Counted as worn on mixed evidence, for review: {len(ep.review)} "
                     f"stretch(es), {ep.review['duration_min'].sum():.0f} min"))
    display(ep.review.assign(start=ep.review["start"].astype(str),
                             end=ep.review["end"].astype(str)).rename(
        columns={"duration_min": "duration (min)"}).round(1).set_index("start"))

# %% [markdown]
# Why a stretch counts as off the head: a living head shows breathing and its pulse above
# the sensor's own noise (micro-motion R), and stays warm; a sensor on a pillow or a table
# shows neither. A still stretch without micro-motion is off the head; one with weak
# micro-motion needs a cold or cooling sensor or a head-down attitude as well, else it is
# counted as worn and flagged for review.

# %%
plots.show(plots.wear_cues(ep))
display(HTML(safehtml.warnings_html([*res.warnings, *ep.warnings], none="No warnings.")))

# %% [markdown]
# ## Provenance

# %%
display(reporting.provenance(result=res, parameters={
    "patient": patient, "surgery_end": res.patient.surgery_end,
    "operated_eye": res.patient.operated_eye,
    "drift_model": res.params["drift_model"]}))
