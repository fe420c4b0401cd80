"""Figures: each figure function takes data and returns a matplotlib Figure, drawn once
on its page by :func:`show`.

The rooms: :mod:`~eits.plots.layout` (showing a figure, trace reduction, fixed margins,
time axes, the displayed text size), :mod:`~eits.plots.colors` (one colour per model and
per axis), :mod:`~eits.plots.signals` (still periods, calibration, drift models, errors,
bench scores) and :mod:`~eits.plots.posture` (sector plots, the tilt timeline, wear cues,
episodes). The cohort's figures are the study page's (:mod:`eits.study.page`).
"""

from eits.plots.colors import AXIS_COLORS, MODEL_COLORS, model_color, model_id
from eits.plots.layout import (
    MIN_FONT_PT,
    NOTEBOOK_COLUMN_PX,
    PNG_COMPRESS_LEVEL,
    TRACE_COLUMNS,
    displayed_font_pt,
    envelope_index,
    png_cropped,
    show,
    time_axis,
)
from eits.plots.posture import (
    GRAVITY_LABELS,
    STATUS_SHADES,
    THESIS_LABELS,
    episode_durations,
    hour_sector_days,
    sector_caption,
    sector_grid,
    sector_labels,
    sector_max_pct,
    sector_multiples,
    sector_pair,
    sector_plot,
    tilt_timeline,
    wear_cues,
    window_title,
)
from eits.plots.signals import (
    acc_norm_residuals,
    bias_models,
    error_over_time,
    euler_panels,
    model_colors,
    period_durations,
    periods_over_gyro,
    rmse_benches,
    rmse_vs_time,
    rotation_angles,
)

__all__ = ["AXIS_COLORS", "MODEL_COLORS", "model_color", "model_id", "MIN_FONT_PT",
           "NOTEBOOK_COLUMN_PX", "displayed_font_pt", "PNG_COMPRESS_LEVEL", "TRACE_COLUMNS",
           "envelope_index", "png_cropped", "show", "time_axis", "GRAVITY_LABELS",
           "STATUS_SHADES", "THESIS_LABELS", "episode_durations", "hour_sector_days",
           "sector_caption",
           "sector_grid", "sector_labels", "sector_max_pct", "sector_multiples", "sector_pair",
           "sector_plot", "tilt_timeline", "wear_cues", "window_title", "acc_norm_residuals",
           "bias_models", "error_over_time", "euler_panels", "model_colors", "period_durations",
           "periods_over_gyro", "rmse_benches", "rmse_vs_time", "rotation_angles"]
