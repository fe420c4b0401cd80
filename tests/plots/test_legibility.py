"""Figures a reader can read (issue 27): the clinical sector plot (one central cell holding
the time within 30 deg), one fixed colour per model and per axis on every figure, and no
text under 8 pt at the size a page displays the figure."""

from __future__ import annotations

import re
from pathlib import Path

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402
import pytest  # noqa: E402
from matplotlib.colors import to_hex  # noqa: E402
from matplotlib.patches import PathPatch  # noqa: E402

from eits import plots  # noqa: E402
from eits.plots.colors import AXIS_COLORS, MODEL_COLORS, model_id  # noqa: E402

RNG = np.random.default_rng(27)
TEMPLATE = Path(plots.__file__).parents[1] / "reporting" / "templates" / "index.html.j2"


def epochs(n=5000, within=0.7):
    """Directions (deg) and tilts (deg): ``within`` of them under 30 deg, the rest beyond."""
    k = int(n * within)
    tilt = np.r_[RNG.uniform(0, 29.9, k), RNG.uniform(31, 120, n - k)]
    return RNG.uniform(-180, 180, n), tilt


def centre_texts(fig):
    return [t for ax in fig.axes for t in ax.texts if t.get_gid() == "centre-pct"]


def test_clinical_sector_plot_has_one_central_cell_holding_the_time_within_30_deg():
    direction, tilt = epochs(within=0.637)
    fig = plots.sector_plot(direction, tilt, absolute=True)
    within_pct = 100 * np.mean(tilt < 30)
    (centre,) = centre_texts(fig)
    assert centre.get_text() == f"{within_pct:.0f} %"
    ax = fig.axes[0]
    cells = [p for p in ax.patches + ax.artists if isinstance(p, PathPatch)]
    # 3 rings of 12 wedges beyond 30 deg, and the centre: no wedge inside 30 deg
    assert len(cells) == 3 * 12 + 1
    inner = [c for c in cells if np.hypot(*c.get_path().vertices.T).max() < 1.5]
    assert len(inner) == 1 and to_hex(inner[0].get_facecolor()) == to_hex(
        plots.posture.CENTRE_FACE)
    plt.close(fig)


def test_grid_panels_each_show_their_own_time_within_30_deg():
    a, b = epochs(within=0.9), epochs(within=0.4)
    fig = plots.sector_grid([("A", *a), ("B", *b)], ncols=2)
    texts = [t.get_text() for t in centre_texts(fig)]
    assert texts == [f"{100 * np.mean(a[1] < 30):.0f} %", f"{100 * np.mean(b[1] < 30):.0f} %"]
    plt.close(fig)


def test_thesis_form_keeps_its_twelve_inner_wedges():
    direction, tilt = epochs()
    fig = plots.sector_plot(direction, tilt, form="thesis")
    ax = fig.axes[0]
    cells = [p for p in ax.patches + ax.artists if isinstance(p, PathPatch)]
    assert len(cells) == 4 * 12 and not centre_texts(fig)
    plt.close(fig)


# --------------------------------------------------------------------------- the figures
MODELS = ["calibrated only", "linear_regression", "linear_interp", "nmni", "temperature",
          "temperature_interp", "Madgwick (beta 0.1), temperature_interp"]


def _t(n=4000, hours=8.0):
    return 1.7e9 + np.linspace(0, hours * 3600, n)


def _series():
    t = _t()
    return {m: pd.DataFrame({"t_s": t, "heading_err_deg": RNG.normal(0, 3 + i, len(t))})
            for i, m in enumerate(MODELS)}


def _scores(models=("raw", "calibrated", "linear_regression", "temperature_interp")):
    rows = []
    for m in models:
        for scoring in ("in-sample", "out-of-sample"):
            for k in range(6):
                rows.append({"model": m, "scoring": scoring, "period": k,
                             "t_start_s": 3600.0 * k, "roll_deg": 0.1, "pitch_deg": 0.1,
                             "yaw_deg": 1.0 + k, "sum_deg": 1.2 + k})
            rows.append({"model": m, "scoring": scoring, "period": "all", "t_start_s": np.nan,
                         "roll_deg": 0.1, "pitch_deg": 0.1, "yaw_deg": 3.0, "sum_deg": 3.2})
    return pd.DataFrame(rows)


def _euler():
    t = _t(3000, 7.0)
    versions = ["raw", "calibrated", "linear regression",
                "temperature_interp (this report's model)"]
    return t, {v: np.column_stack([np.zeros(len(t)), np.zeros(len(t)),
                                   ((t - t[0]) * 0.01 * (i + 1) + 180) % 360 - 180])
               for i, v in enumerate(versions)}


def _rec():
    t = _t(20000, 0.2)
    gyr = RNG.normal(0, 1, (len(t), 3))
    gyr[5000:5400, 2] += 90
    periods = pd.DataFrame({"t_start_s": [t[0], t[6000]], "t_end_s": [t[4000], t[9000]]})
    rot = pd.DataFrame({"t_start_s": [t[5000]], "t_end_s": [t[5400]], "nominal_deg": [360.0],
                        "axis": ["z"]})
    from types import SimpleNamespace

    return SimpleNamespace(t_s=t, gyr_dps=gyr, n_samples=len(t)), periods, rot


def model_figures():
    """Every figure that draws models, on synthetic inputs."""
    t, eul = _euler()
    biases = {m: RNG.normal(0, 0.01, (len(_t()), 3)) for m in MODELS[1:6]}
    return {
        "error_over_time": plots.error_over_time(_series(), max_rms_deg=1e9),
        "bias_models": plots.bias_models(_t(), biases, step=1),
        "rmse_vs_time": plots.rmse_vs_time(_scores()),
        "rmse_benches": plots.rmse_benches({"a": _scores(), "b": _scores()}),
        "euler_panels": plots.euler_panels(t, eul, reference_start_h=np.arange(7.0)),
    }


def other_figures():
    rec, periods, rot = _rec()
    direction, tilt = epochs()
    ep_df = pd.DataFrame({"direction_deg": direction, "thesis_direction_deg": direction,
                          "tilt_deg": tilt})
    poses = pd.DataFrame(RNG.normal(0, 0.01, (40, 3)) + [0, 0, 1], columns=["ax", "ay", "az"])
    rotations = pd.DataFrame({"nominal_deg": [360.0, -90.0], "axis": ["z", "y"],
                              "error_before_deg": [3.0, -1.0], "error_after_deg": [0.1, 0.0]})
    return {
        "periods_over_gyro": plots.periods_over_gyro(rec, periods, rot, moves="face"),
        "sector_grid": plots.sector_grid([("A", direction, tilt)] * 5, ncols=3),
        "sector_pair": plots.sector_pair(ep_df, title="all worn time"),
        "period_durations": plots.period_durations(
            pd.DataFrame({"duration_s": RNG.uniform(2, 900, 50)})),
        "acc_norm_residuals": plots.acc_norm_residuals(poses, [0, 0, 0], [1, 1, 1]),
        "rotation_angles": plots.rotation_angles(rotations),
        "episode_durations": plots.episode_durations(
            pd.DataFrame({"duration_min": RNG.uniform(1, 30, 20)})),
    }


def test_every_model_has_one_colour_on_every_figure():
    seen = {}
    for name, fig in model_figures().items():
        for ax in fig.axes:
            for line in ax.get_lines():
                label = line.get_label()
                if label.startswith("_"):
                    continue
                assert to_hex(line.get_color()) == to_hex(MODEL_COLORS[model_id(label)]), \
                    (name, label)
                seen.setdefault(model_id(label), set()).add(to_hex(line.get_color()))
        for leg in [*fig.legends, *(ax.get_legend() for ax in fig.axes if ax.get_legend())]:
            for text, handle in zip(leg.get_texts(), leg.legend_handles, strict=True):
                assert to_hex(handle.get_color()) == to_hex(
                    MODEL_COLORS[model_id(text.get_text())]), (name, text.get_text())
        plt.close(fig)
    assert {"none", "linear_regression", "temperature_interp", "raw"} <= set(seen)
    assert all(len(c) == 1 for c in seen.values())  # one colour per model across figures
    assert len(set(MODEL_COLORS.values())) >= len(MODEL_COLORS) - 1  # (madgwick = offline)


def test_axes_have_their_fixed_colours():
    rec, periods, rot = _rec()
    fig = plots.periods_over_gyro(rec, periods, rot)
    drawn = {line.get_label(): to_hex(line.get_color()) for line in fig.axes[0].get_lines()}
    assert drawn == {f"gyr {a}": to_hex(c) for a, c in AXIS_COLORS.items()}
    plt.close(fig)


def test_an_unknown_model_has_no_colour_rather_than_a_made_up_one():
    with pytest.raises(KeyError, match="MODEL_COLORS"):
        model_id("kalman_magic")


def index_sector_px() -> float:
    """The width (CSS px) the index page gives its sector plot: its ``em`` at 16 px."""
    m = re.search(r'alt="sector plot[^"]*"[^>]*style="width:([0-9.]+)em', TEMPLATE.read_text())
    assert m, "the index's sector plot has no width in em"
    return 16 * float(m.group(1))


@pytest.mark.parametrize("which", ["models", "others"])
def test_no_text_under_8_pt_where_the_notebook_pages_show_the_figures(which):
    figs = model_figures() if which == "models" else other_figures()
    small = {}
    for name, fig in figs.items():
        pt = plots.displayed_font_pt(fig)
        if pt < plots.MIN_FONT_PT - 1e-9:
            small[name] = round(pt, 2)
        plt.close(fig)
    assert not small, small


def test_no_text_under_8_pt_in_the_index_sector_plot():
    direction, tilt = epochs()
    fig = plots.sector_plot(direction, tilt, absolute=True, title="all worn time: 24.0 h worn")
    # the index draws it at 90 dpi, cropped; the scale depends on the width only
    assert plots.displayed_font_pt(fig, display_px=index_sector_px()) >= plots.MIN_FONT_PT
    plt.close(fig)
