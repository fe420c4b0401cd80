"""Figures: each function takes data and returns a matplotlib Figure."""

from __future__ import annotations

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd

from eits.io import Recording


def _t_rel(rec: Recording, t_s) -> np.ndarray:
    return np.asarray(t_s) - rec.t_s[0]


def periods_over_gyro(rec: Recording, periods: pd.DataFrame, rotations: pd.DataFrame | None =
                      None, *, max_points: int = 200_000, title: str = "") -> plt.Figure:
    """Gyroscope per axis with the still periods shaded (and protocol rotations labelled)."""
    fig, ax = plt.subplots(figsize=(11, 3.8))
    step = max(1, rec.n_samples // max_points)
    t = _t_rel(rec, rec.t_s[::step])
    for i, (axis, c) in enumerate(zip("xyz", ("tab:blue", "tab:red", "tab:green"), strict=True)):
        ax.plot(t, rec.gyr_dps[::step, i], lw=0.6, color=c, label=f"gyr {axis}")
    for p in periods.itertuples():
        ax.axvspan(p.t_start_s - rec.t_s[0], p.t_end_s - rec.t_s[0], color="0.85", lw=0)
    if rotations is not None:
        for r in rotations.itertuples():
            x = 0.5 * (r.t_start_s + r.t_end_s) - rec.t_s[0]
            ax.annotate(f"{r.nominal_deg:+.0f} {r.axis}", (x, ax.get_ylim()[1]), ha="center",
                        va="top", fontsize=8)
    ax.set_xlabel("time from start (s)")
    ax.set_ylabel("angular rate (deg/s)")
    ax.set_title(title or "gyroscope; still periods shaded")
    ax.legend(loc="lower right", fontsize=8, ncols=3)
    fig.tight_layout()
    return fig


def acc_norm_residuals(poses: pd.DataFrame, offset_g, gain) -> plt.Figure:
    """|a| - 1 g of the still windows before and after accelerometer calibration (mg)."""
    a = poses[["ax", "ay", "az"]].to_numpy()
    before = 1000 * (np.linalg.norm(a, axis=1) - 1)
    after = 1000 * (np.linalg.norm((a - np.asarray(offset_g)) / np.asarray(gain), axis=1) - 1)
    fig, ax = plt.subplots(figsize=(7, 3))
    ax.plot(before, ".", ms=3, label=f"raw (rms {np.sqrt(np.mean(before**2)):.2f} mg)")
    ax.plot(after, ".", ms=3, label=f"calibrated (rms {np.sqrt(np.mean(after**2)):.2f} mg)")
    ax.axhline(0, color="k", lw=0.5)
    ax.set_xlabel("still window (1 s)")
    ax.set_ylabel("|a| - 1 g (mg)")
    ax.legend(fontsize=8)
    fig.tight_layout()
    return fig


def rotation_angles(rotations: pd.DataFrame) -> plt.Figure:
    """Integrated angle minus nominal for each protocol rotation, raw and calibrated."""
    fig, ax = plt.subplots(figsize=(7, 3))
    x = np.arange(len(rotations))
    ax.bar(x - 0.2, rotations["error_before_deg"], 0.4, label="raw gyro")
    ax.bar(x + 0.2, rotations["error_after_deg"], 0.4, label="calibrated")
    ax.set_xticks(x, [f"{r.nominal_deg:+.0f} {r.axis}" for r in rotations.itertuples()])
    ax.axhline(0, color="k", lw=0.5)
    ax.set_ylabel("integrated - nominal (deg)")
    ax.legend(fontsize=8)
    fig.tight_layout()
    return fig
