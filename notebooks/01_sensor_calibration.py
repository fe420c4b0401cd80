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
# The sensor, taped to a cube, is turned following a declared protocol with still pauses in
# between: by default the thesis one (section 3.1: 360 deg about z and back, 90 deg about y and
# back, 90 deg about x and back), or 360 deg about every axis ("full_turns", as the thesis
# discussion recommends). The pauses give the gyroscope bias; all turns about an axis give its
# gain by thesis eq. 1, undone by dividing the rate by it:
#
# ```
#     gain = phi_sensor / phi_actual                                    (1)
# ```
#
# with `phi_sensor` the angle integrated from the bias-corrected gyroscope over the turn and
# `phi_actual` the declared angle of the turn; all still poses give the accelerometer offset
# and gain by a sphere fit.

# %% tags=["parameters"]
sensor = "5963777"  # device id registered in data/patients.toml, or a cube .cwa path
protocol = ""  # empty: the registry's cube_protocol (else the thesis one); or thesis, full_turns
save = False  # write data/sensors/<device_id>.toml; only make calibration passes True
registry = ""  # the registry's path (empty: data/patients.toml)

# %%
from IPython.display import HTML, Markdown, display

from eits import calibration, config, plots, reporting, safehtml

run = calibration.run_calibration(sensor, protocol=protocol, save=save,
                                  registry=config.load_registry(registry or None,
                                                                check_files=False))
cal = run.result.calibration
display(Markdown(run.verdict.markdown()))
display(reporting.provenance({
    "sensor": run.sensor, "protocol": protocol or "the registry's (cube_protocol)",
    "calibration file": (f"written to data/sensors/{cal.device_id}.toml" if save
                         else "not written (a look at the recording only)")},
    {run.cube_path: cal.source_sha256}))

# %% [markdown]
# ## Detected still pauses and turns

# %%
plots.show(plots.periods_over_gyro(run.recording, run.result.periods, run.result.rotations,
                                   title=f"sensor {cal.device_id}: gyroscope, still pauses "
                                   "shaded", moves="face"))

# %% [markdown]
# Each turn of the protocol ("turn 1" to "turn 6", as numbered in the table below) was found
# automatically between two still pauses. The other motions between pauses, marked "face 1"
# and on, are the cube being set down on another of its faces: they give the accelerometer
# its still poses for the sphere fit; they are not turns, so no angle of theirs is scored.

# %% [markdown]
# ## Integrated angles
#
# Raw, after the bias correction only, and after both bias and gain correction (the last
# should equal the declared angle).

# %%
display(run.turns_table().set_index("turn").round(4))
plots.show(plots.rotation_angles(run.result.rotations))

# %% [markdown]
# ## Calibration values and their spread

# %%
display(calibration.summary_table(cal).set_index("quantity").round(6))
display(Markdown(run.summary_markdown()))

# %% [markdown]
# ## Residuals before and after

# %%
display(Markdown(
    f"|a| - 1 g over the still windows: {cal.residuals['acc_norm_rms_mg_before']:.2f} mg rms raw, "
    f"{cal.residuals['acc_norm_rms_mg_after']:.2f} mg rms calibrated."))
plots.show(plots.acc_norm_residuals(run.result.poses, cal.acc_offset_g, cal.acc_gain))

# %% [markdown]
# ## Warnings

# %%
display(HTML(safehtml.warnings_html(run.warnings, none="The calibration raised no "
                                     "warning: every check above passed.")))
