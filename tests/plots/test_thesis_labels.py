"""Thesis-form sector plot labels name the axis of rotation (thesis 3.4): a pure rotation about
y lands at the left or right, one about x at the top or bottom; the gravity form stays anatomical."""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

from eits import plots  # noqa: E402
from eits.orientation.quaternion import from_rotvec, qconj, rotate  # noqa: E402
from eits.posture import direction_deg, thesis_direction_deg, tilt_deg  # noqa: E402

Z = np.array([0.0, 0.0, 1.0])


def pure_rotation(axis: str, angles_deg) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Epoch inputs of a head turned from supine about one reference axis."""
    v = np.zeros((len(angles_deg), 3))
    v[:, "xyz".index(axis)] = np.radians(angles_deg)
    q = from_rotvec(v)  # head -> reference
    zref, up = rotate(q, Z), rotate(qconj(q), Z)
    return thesis_direction_deg(zref), direction_deg(up), tilt_deg(up)


def brightest_angle_deg(fig) -> float:
    """Polar angle (deg) of the sector the plot draws as the largest (colour 1.0)."""
    ax = fig.axes[0]
    top = np.array(plt.get_cmap("viridis")(1.0))
    for patch in ax.patches:
        if np.allclose(patch.get_facecolor(), top):
            x, y = patch.get_path().vertices.mean(axis=0)  # a cell is symmetric
            return float(np.degrees(np.arctan2(y, x)) % 360)
    raise AssertionError("no sector drawn at the top of the colour scale")


def drawn_labels(fig) -> dict:
    ax = fig.axes[0]
    return {round(float(np.degrees(t)) % 360): lab.get_text().replace("\n", " ")
            for t, lab in zip(ax.get_xticks(), ax.get_xticklabels(), strict=True)}


@pytest.mark.parametrize(("axis", "sign", "label"), [
    ("y", 1, "Y-axis (+)"), ("y", -1, "Y-axis (-)"), ("x", 1, "X-axis (+)"),
    ("x", -1, "X-axis (-)")])
def test_pure_rotation_lands_on_its_rotation_axis_label(axis, sign, label):
    d_thesis, _, tilt = pure_rotation(axis, sign * np.array([45.0, 50.0, 55.0, 80.0, 85.0]))
    fig = plots.sector_plot(d_thesis, tilt, form="thesis")
    labels = drawn_labels(fig)
    assert labels == {int(k): v for k, v in plots.sector_labels("thesis").items()}
    where = {v: k for k, v in labels.items()}
    assert brightest_angle_deg(fig) == pytest.approx(where[label], abs=1e-6)
    if axis == "y":  # thesis 3.4: the most left or the most right part of the plot
        assert where[label] in (0, 180)
    else:
        assert where[label] in (90, 270)
    plt.close(fig)


def test_gravity_form_keeps_anatomical_labels():
    _, d_gravity, tilt = pure_rotation("y", np.full(5, 60.0))
    fig = plots.sector_plot(d_gravity, tilt, form="gravity")
    labels = drawn_labels(fig)
    assert labels == {0: "left ear down", 90: "chin up", 180: "right ear down", 270: "chin down"}
    plt.close(fig)
    with pytest.raises(ValueError, match="form must be 'gravity' or 'thesis'"):
        plots.sector_labels("anatomical")
    assert "axis of ROTATION" in plots.sector_plot.__doc__
