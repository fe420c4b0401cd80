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


def _hours(rec_t0: float, t_s) -> np.ndarray:
    return (np.asarray(t_s) - rec_t0) / 3600.0


def period_durations(periods: pd.DataFrame) -> plt.Figure:
    """Histogram of still-period durations (log bins)."""
    fig, ax = plt.subplots(figsize=(7, 3))
    d = periods["duration_s"].to_numpy()
    if len(d):
        bins = np.logspace(np.log10(max(d.min(), 0.5)), np.log10(d.max() * 1.01), 30)
        ax.hist(d, bins=bins, color="tab:blue")
        ax.set_xscale("log")
    ax.set_xlabel("still period duration (s)")
    ax.set_ylabel("periods")
    fig.tight_layout()
    return fig


def bias_models(t_s: np.ndarray, biases: dict[str, np.ndarray], *, step: int = 2000,
                truth: tuple | None = None) -> plt.Figure:
    """Bias series of several models per axis over the recording (deg/s against hours)."""
    fig, axes = plt.subplots(3, 1, figsize=(11, 7), sharex=True)
    h = _hours(t_s[0], t_s[::step])
    for name, b in biases.items():
        for i, ax in enumerate(axes):
            ax.plot(h, b[::step, i], lw=0.8, label=name)
    if truth is not None:
        th, tb = truth
        for i, ax in enumerate(axes):
            ax.plot(th, tb[:, i], "k--", lw=0.8, label="truth")
    for i, ax in enumerate(axes):
        ax.set_ylabel(f"bias {'xyz'[i]} (deg/s)")
    axes[0].legend(fontsize=7, ncols=4)
    axes[-1].set_xlabel("hours from start")
    fig.tight_layout()
    return fig


def error_over_time(series: dict[str, pd.DataFrame], column: str = "heading_err_deg",
                    step: int = 10) -> plt.Figure:
    """Error against truth over time for several methods (deg against hours)."""
    fig, ax = plt.subplots(figsize=(11, 3.5))
    for name, e in series.items():
        ax.plot(_hours(e.t_s.iloc[0], e.t_s.to_numpy()[::step]), e[column].to_numpy()[::step],
                lw=0.7, label=name)
    ax.set_xlabel("hours from start")
    ax.set_ylabel(column.replace("_err_deg", " error (deg)"))
    ax.legend(fontsize=7, ncols=4)
    fig.tight_layout()
    return fig


def rmse_vs_time(scores: pd.DataFrame) -> plt.Figure:
    """Summed eq. 6 RMSE per reference period against elapsed time (thesis fig. 13)."""
    fig, axes = plt.subplots(1, 2, figsize=(11, 3.8), sharey=True)
    per = scores[scores.period.astype(str) != "all"]
    for ax, scoring in zip(axes, ("in-sample", "out-of-sample"), strict=True):
        for name, g in per[per.scoring == scoring].groupby("model", sort=False):
            ax.plot(g.t_start_s / 3600, g.sum_deg, "o-", ms=3, label=name)
        ax.set_yscale("log")
        ax.set_title(f"{scoring}")
        ax.set_xlabel("elapsed time (h)")
    axes[0].set_ylabel("RMSE roll + pitch + yaw (deg)")
    axes[1].legend(fontsize=7)
    fig.tight_layout()
    return fig
