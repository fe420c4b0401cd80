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
# # Sensor calibration from the cube recording
#
# The sensor, taped to a cube, is turned 360 deg about z and back, 90 deg about y and back and
# 90 deg about x and back, with still pauses in between (thesis section 3.1). The pauses give the
# gyroscope bias; each turn gives the gyroscope gain (thesis eq. 1, gain = integrated angle /
# true angle, undone by dividing); all still poses give the accelerometer offset and gain by a
# sphere fit.

# %% tags=["parameters"]
sensor = "5963777"  # device id registered in data/patients.toml, or a cube .cwa path
save = True  # write data/sensors/<device_id>.toml

# %%
import warnings

from IPython.display import Markdown, display

from eits import calibration, plots, reporting

with warnings.catch_warnings(record=True) as caught:
    warnings.simplefilter("always")
    rec, result, saved = calibration.calibrate_sensor(sensor, save=save)
cal = result.calibration
display(reporting.provenance({"sensor": sensor, "save": save},
                             {rec.source: cal.source_sha256}))

# %% [markdown]
# ## Detected still pauses and turns

# %%
fig = plots.periods_over_gyro(rec, result.periods, result.rotations,
                              title=f"sensor {cal.device_id}: gyroscope, still pauses shaded")

# %% [markdown]
# Each labelled turn was found automatically between two still pauses; smaller motions after a
# turn (setting the cube on its face) count with that turn.

# %% [markdown]
# ## Integrated angles

# %%
display(result.rotations[["rotation", "axis", "nominal_deg", "integrated_raw_deg",
                          "integrated_deg", "gain", "off_axis_deg", "error_before_deg",
                          "error_after_deg"]].round(4))
fig = plots.rotation_angles(result.rotations)

# %% [markdown]
# ## Calibration values and their spread

# %%
display(calibration.summary_table(cal).round(6))
display(Markdown(f"Gyroscope: {cal.gyr_method}.  \nAccelerometer: {cal.acc_method}.  \n"
                 f"Written to: `{saved}`." if saved else "Not saved."))

# %% [markdown]
# ## Residuals before and after

# %%
display(Markdown(
    f"|a| - 1 g over the still windows: {cal.residuals['acc_norm_rms_mg_before']:.2f} mg rms raw, "
    f"{cal.residuals['acc_norm_rms_mg_after']:.2f} mg rms calibrated."))
fig = plots.acc_norm_residuals(result.poses, cal.acc_offset_g, cal.acc_gain)

# %% [markdown]
# ## Warnings

# %%
display(Markdown("\n".join(f"- **warning:** {w.message}" for w in caught) or "None."))
