"""Figures: each function takes data and returns a matplotlib Figure."""

from __future__ import annotations

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd

from eits.evaluation import rms
from eits.io import Recording


def _t_rel(rec: Recording, t_s) -> np.ndarray:
    return np.asarray(t_s) - rec.t_s[0]


def periods_over_gyro(rec, periods: pd.DataFrame, rotations: pd.DataFrame | None =
                      None, *, max_points: int = 200_000, title: str = "") -> plt.Figure:
    """Gyroscope per axis with the still periods shaded (and protocol rotations labelled).

    ``rec`` is a Recording or anything with ``t_s``, ``gyr_dps`` and ``n_samples`` (the
    cached :class:`eits.pipeline.Signals`).
    """
    fig, ax = plt.subplots(figsize=(11, 3.8))
    step = max(1, rec.n_samples // max_points)
    t = _t_rel(rec, rec.t_s[::step])
    for i, (axis, c) in enumerate(zip("xyz", ("tab:blue", "tab:red", "tab:green"), strict=True)):
        ax.plot(t, rec.gyr_dps[::step, i], lw=0.6, color=c, label=f"gyr {axis}")
    t_end = rec.t_s[-1]
    for p in periods.itertuples():
        if p.t_end_s >= rec.t_s[0] and p.t_start_s <= t_end:  # only the stretch shown
            ax.axvspan(p.t_start_s - rec.t_s[0], min(p.t_end_s, t_end) - rec.t_s[0],
                       color="0.85", lw=0)
    ax.set_xlim(0, t_end - rec.t_s[0])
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
                    step: int = 10, max_rms_deg: float = 30.0) -> plt.Figure:
    """Error against truth over time for several methods (deg against hours).

    Methods whose RMS error exceeds ``max_rms_deg`` are left out (their error wraps around
    +-180 deg and hides the others); the title says which.
    """
    fig, ax = plt.subplots(figsize=(11, 3.5))
    left_out = [k for k, e in series.items() if rms(e[column]) > max_rms_deg]
    if left_out:
        ax.set_title(f"left out (RMS > {max_rms_deg:g} deg): {', '.join(left_out)}", fontsize=8)
    for name, e in series.items():
        if name in left_out:
            continue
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


# =========================================================================== posture figures
GRAVITY_LABELS = {0: "left ear down", 90: "chin up", 180: "right ear down", 270: "chin down"}
#: Thesis form (thesis 3.4): "The labels 'X-axis' and 'Y-axis' refer to the rotational axis",
#: so a pure rotation about y lands left or right, one about x at the top or bottom. The head
#: z axis projected on the reference xy plane, at polar angle theta from reference x: a turn
#: from supine by +a about y puts it at (sin a, 0), theta = 0; by +a about x at (0, -sin a),
#: theta = 270; the sign is the sense of the rotation.
THESIS_LABELS = {0: "Y-axis (+)", 90: "X-axis (-)", 180: "Y-axis (-)", 270: "X-axis (+)"}


def sector_labels(form: str = "gravity") -> dict:
    """The labels of a sector plot form, ``{polar angle in deg: text}`` (what
    :func:`sector_plot` draws): anatomical for "gravity", the axis of rotation for "thesis"."""
    if form not in ("gravity", "thesis"):
        raise ValueError(f"sector plot form must be 'gravity' or 'thesis', found {form!r}")
    return dict(GRAVITY_LABELS if form == "gravity" else THESIS_LABELS)


def sector_plot(direction_deg, tilt_deg, *, form: str = "gravity", sectors: int = 12,
                rings_deg=(30.0, 60.0, 90.0), absolute: bool = False, ax=None,
                title: str = "") -> plt.Figure:
    """Polar sector plot (thesis 3.4): rings by tilt from supine, sectors by direction.

    Counts are normalised to the largest cell (thesis), with a colour scale; with
    ``absolute`` the cells show the % of time instead. ``form`` picks the labels
    (:func:`sector_labels`): "gravity" (anatomical: chin up/down, left/right ear down) or
    "thesis", labelled as the thesis does with the axis of ROTATION (section 3.4): a pure
    rotation about y shows at the left or right ('Y-axis (+)' at 0 deg, '(-)' at 180 deg),
    one about x at the bottom or top ('X-axis (+)' at 270 deg, '(-)' at 90 deg). Angle 0 is
    to the right, counter-clockwise. Sectors are centred on the axes.
    """
    from eits.posture import sector_histogram

    h = sector_histogram(direction_deg, tilt_deg, sectors, rings_deg)
    total = max(h.sum(), 1)
    val = 100 * h / total if absolute else h / max(h.max(), 1)
    if ax is None:
        fig = plt.figure(figsize=(4.6, 4.6))
        ax = fig.add_subplot(projection="polar")
    else:
        fig = ax.figure
    width = 2 * np.pi / sectors
    theta = np.arange(sectors) * width
    radii = np.arange(len(rings_deg) + 2)
    cmap = plt.get_cmap("viridis")
    vmax = val.max() if val.max() > 0 else 1
    for r in range(len(rings_deg) + 1):
        ax.bar(theta, np.ones(sectors), width=width, bottom=radii[r],
               color=cmap(val[r] / vmax), edgecolor="white", linewidth=0.5, align="center")
        if absolute:
            for k in range(sectors):
                if val[r, k] >= 0.5:
                    ax.text(theta[k], radii[r] + 0.5, f"{val[r, k]:.0f}", ha="center",
                            va="center", fontsize=6, color="w" if val[r, k] < 0.6 * vmax
                            else "k")
    labels = sector_labels(form)
    ax.set_xticks(np.radians(list(labels)), list(labels.values()), fontsize=7)
    ax.set_yticks(radii[1:-1], [f"{r:g}" for r in rings_deg], fontsize=6)
    ax.set_ylim(0, radii[-1])
    ax.grid(False)
    sm = plt.cm.ScalarMappable(cmap=cmap, norm=plt.Normalize(0, vmax))
    fig.colorbar(sm, ax=ax, shrink=0.6, pad=0.12,
                 label="% of time" if absolute else "relative to the largest sector")
    ax.set_title(title, fontsize=9)
    return fig


def sector_pair(ep_df: pd.DataFrame, title: str = "", absolute: bool = False) -> plt.Figure:
    """The thesis form and the gravity form side by side for the same epochs."""
    fig = plt.figure(figsize=(10, 4.6))
    a1 = fig.add_subplot(1, 2, 1, projection="polar")
    a2 = fig.add_subplot(1, 2, 2, projection="polar")
    sector_plot(ep_df["thesis_direction_deg"], ep_df["tilt_deg"], form="thesis", ax=a1,
                title="thesis form (head z on the reference xy plane;\nlabels: axis of rotation)",
                absolute=absolute)
    sector_plot(ep_df["direction_deg"], ep_df["tilt_deg"], form="gravity", ax=a2,
                title="gravity form (tilt relative to gravity)", absolute=absolute)
    fig.suptitle(title)
    fig.tight_layout()
    return fig


def sector_multiples(ep, windows: list[str], form: str = "gravity", ncols: int = 6
                     ) -> plt.Figure:
    """Small multiples of sector plots, one per window (e.g. each hour)."""
    n = len(windows)
    nrows = -(-n // ncols)
    fig = plt.figure(figsize=(2.6 * ncols, 2.7 * nrows))
    col = "direction_deg" if form == "gravity" else "thesis_direction_deg"
    for i, w in enumerate(windows):
        ax = fig.add_subplot(nrows, ncols, i + 1, projection="polar")
        d = ep.window(w)
        from eits.posture import sector_histogram

        h = sector_histogram(d[col], d["tilt_deg"], ep.params.sectors, ep.params.rings_deg)
        val = h / max(h.max(), 1)
        width = 2 * np.pi / ep.params.sectors
        theta = np.arange(ep.params.sectors) * width
        for r in range(h.shape[0]):
            ax.bar(theta, np.ones(len(theta)), width=width, bottom=r, align="center",
                   color=plt.get_cmap("viridis")(val[r]), edgecolor="white", linewidth=0.3)
        ax.set_xticks([])
        ax.set_yticks([])
        ax.set_title(w, fontsize=8)
    fig.tight_layout()
    return fig


def tilt_timeline(ep, thresholds=(15, 30, 45, 60, 90)) -> plt.Figure:
    """Tilt from supine over the recording (1 s epochs) with threshold bands, night shaded,
    upright epochs marked."""
    d = ep.df
    fig, ax = plt.subplots(figsize=(12, 3.6))
    h = d["hours_since_surgery"].to_numpy()
    night = d["night"].to_numpy()
    s = np.flatnonzero(np.diff(np.concatenate([[0], night.astype(int), [0]])))
    for a, b in zip(s[::2], s[1::2], strict=True):
        ax.axvspan(h[a], h[b - 1], color="0.88", lw=0, label="night" if a == s[0] else None)
    colors = plt.get_cmap("RdYlGn_r")(np.linspace(0.1, 0.9, len(thresholds)))
    lo = 0
    for t, c in zip(thresholds, colors, strict=True):
        ax.axhspan(lo, t, color=c, alpha=0.12, lw=0)
        ax.axhline(t, color=c, lw=0.6)
        lo = t
    ax.plot(h, d["tilt_deg"], lw=0.4, color="k")
    up = d["category"].to_numpy() == 4
    ax.plot(h[up], np.full(up.sum(), 178.0), "|", color="tab:red", ms=4, label="upright")
    ax.set_ylim(0, 180)
    ax.set_xlim(h[0], h[-1])
    ax.set_xlabel("hours since the end of surgery")
    ax.set_ylabel("tilt from supine (deg)")
    ax.legend(loc="upper right", fontsize=7)
    fig.tight_layout()
    return fig


def hourly_heatmap(hourly: pd.DataFrame) -> plt.Figure:
    """The hourly table as a heatmap: % within each threshold, minutes upright."""
    import seaborn as sns

    cols = [c for c in hourly.columns if c.startswith("within")] + ["minutes upright"]
    data = hourly.set_index("hour")[cols].T
    fig, ax = plt.subplots(figsize=(12, 2.8))
    sns.heatmap(data, ax=ax, cmap="viridis", annot=True, fmt=".0f", annot_kws={"fontsize": 6},
                cbar=False)
    ax.set_xlabel("hour since the end of surgery")
    ax.set_ylabel("")
    fig.tight_layout()
    return fig


def episode_durations(episodes: pd.DataFrame) -> plt.Figure:
    """Histogram of deviation-episode durations (min)."""
    fig, ax = plt.subplots(figsize=(6, 2.5))
    ax.hist(episodes["duration_min"], bins=20, color="tab:blue")
    ax.set_xlabel("episode duration (min)")
    ax.set_ylabel("episodes")
    fig.tight_layout()
    return fig
