"""Day by day: compliance with the prescribed regimen per day of wear and per clock hour, so
that "declining over the days, worst around midnight" is visible at a glance."""

from __future__ import annotations

import matplotlib.pyplot as plt
import numpy as np

from eits.plots.layout import MIN_FONT_PT


def regimen_trend(ep, regimen, days=None) -> plt.Figure:
    """Two panels: the % of each day's recorded time within the regimen's angle (bars,
    labelled with the hours met of the hours prescribed), and the same % per clock hour
    over every day (a line, nights shaded). ``ep``: :class:`eits.posture.Epochs`;
    ``regimen``: :class:`eits.config.regimen.Regimen`; ``days``: its
    :func:`eits.regimen.days_table` when already made."""
    from eits import regimen as rg

    days = rg.days_table(ep, regimen) if days is None else days
    fs = max(MIN_FONT_PT + 1, 9.0)
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(10.0, 3.2),
                                 gridspec_kw={"width_ratios": [1, 1.4]})
    x = days["day"].to_numpy()
    y = days["within_regimen_pct"].to_numpy(np.float64)
    a1.bar(x, np.nan_to_num(y), color="#009E73", width=0.7)
    for xi, yi, r in zip(x, y, days.itertuples(), strict=True):
        text = "no data" if not np.isfinite(yi) else f"{yi:.0f} %"
        met = f"{r.hours_met}/{int(round(r.prescribed_h))} h met" if r.prescribed_h else ""
        a1.text(xi, (0 if not np.isfinite(yi) else yi) + 2, f"{text}\n{met}", ha="center",
                va="bottom", fontsize=fs - 1)
    a1.set_xticks(x, [f"day {k}" for k in x], fontsize=fs)
    a1.set_xlim(0.4, max(3, len(x)) + 0.6)  # one day is a bar, not a block
    a1.set_ylim(0, 125)
    a1.set_yticks([0, 25, 50, 75, 100])
    a1.tick_params(labelsize=fs)
    a1.set_ylabel(f"% of recorded time\nwithin {regimen.within_deg:g} deg", fontsize=fs)
    a1.set_title("per day of wear", fontsize=fs + 1)
    d = ep.df[ep.df["included"].to_numpy(bool) & (ep.df["hours_since_surgery"] >= 0)]
    hour = d["clock"].dt.hour.to_numpy()
    within = d["tilt_deg"].to_numpy() < regimen.within_deg
    n = np.bincount(hour, minlength=24)
    pct = np.where(n > 0, 100 * np.bincount(hour, within, minlength=24) / np.maximum(n, 1),
                   np.nan)
    night = np.bincount(hour, d["night"].to_numpy(bool), minlength=24) > 0.5 * n
    for h in np.flatnonzero(night & (n > 0)):
        a2.axvspan(h - 0.5, h + 0.5, color="#3d5a80", alpha=0.12, lw=0)
    a2.plot(np.arange(24), pct, "o-", color="#0072B2", ms=3.5)
    a2.set_xlim(-0.5, 23.5)
    a2.set_xticks(range(0, 24, 3), [f"{h:02d}:00" for h in range(0, 24, 3)], fontsize=fs)
    a2.set_ylim(0, 105)
    a2.tick_params(labelsize=fs)
    a2.set_title("per clock hour, every day together (night shaded)", fontsize=fs + 1)
    a2.set_ylabel(f"% within {regimen.within_deg:g} deg", fontsize=fs)
    a2.grid(alpha=0.3)
    fig.suptitle(f"Regimen: {regimen.describe()}", fontsize=fs + 1)
    fig.tight_layout()
    return fig


def regimen_grid(hours, days, regimen, *, title: str = "") -> plt.Figure:
    """Which hours met the regimen, day by day: one row per day of wear (day 1 at the top),
    one cell per hour since the end of surgery within the day (hour 0-23, its clock time
    above), coloured by its status (:data:`eits.regimen.HOUR_STATUSES`,
    :data:`~eits.plots.colors.REGIMEN_COLORS`, a mark in the cells not met or
    undetermined), each row closed by its hours met of the hours prescribed; hours after
    the prescription are left white. ``hours``, ``days``: :func:`eits.regimen.hours_table`
    and :func:`eits.regimen.days_table` of the same epochs and ``regimen``."""
    from matplotlib.patches import Patch, Rectangle

    from eits.plots.colors import REGIMEN_COLORS, REGIMEN_MARKS

    fs = max(MIN_FONT_PT + 1, 9.0)
    n_days = max(len(days), 1)
    row_in, top_in, bottom_in = 0.27, 0.62, 0.78  # above: title and clock; below: legend
    fig = plt.figure(figsize=(10.0, n_days * row_in + top_in + bottom_in))
    w_in, h_in = fig.get_size_inches()
    ax = fig.add_axes((0.75 / w_in, bottom_in / h_in, (w_in - 2.05) / w_in,
                       n_days * row_in / h_in))
    for r in hours.itertuples():
        y = r.day - 1
        x = r.hour - 24 * y
        ax.add_patch(Rectangle((x, y), 1, 1, facecolor=REGIMEN_COLORS[r.status],
                               edgecolor="white", lw=1.2))
        if REGIMEN_MARKS[r.status]:
            ax.text(x + 0.5, y + 0.5, REGIMEN_MARKS[r.status], ha="center", va="center",
                    fontsize=fs, color="k")
    for d in days.itertuples():
        y = d.day - 1
        text = (f"{d.hours_met}/{int(round(d.prescribed_h))} h met" if d.prescribed_h > 0
                else "not prescribed")
        ax.text(24.3, y + 0.5, text, ha="left", va="center", fontsize=fs)
    ax.set_xlim(0, 24)
    ax.set_ylim(n_days, 0)
    ax.set_yticks(np.arange(n_days) + 0.5, [f"day {k}" for k in days["day"]], fontsize=fs)
    ticks = np.arange(0, 24, 3)
    ax.set_xticks(ticks, [f"{h}" for h in ticks], fontsize=fs)
    ax.set_xlabel("hours into the day of wear (day 1 starts at the end of surgery, day 2 "
                  "24 h later, ...); clock time above", fontsize=fs)
    start = hours["start"].iloc[0] if len(hours) else None
    if start is not None:
        sec = ax.secondary_xaxis("top")
        sec.set_xticks(ticks, [(start + np.timedelta64(int(h), "h")).strftime("%H:%M")
                                     for h in ticks], fontsize=fs)
        sec.tick_params(length=0)
    ax.tick_params(length=0)
    for s in ax.spines.values():
        s.set_visible(False)
    fig.legend(handles=[Patch(facecolor=REGIMEN_COLORS[s], edgecolor="0.6",
                              label=f"{s} {REGIMEN_MARKS[s]}".strip())
                        for s in REGIMEN_COLORS],
               loc="lower center", ncols=4, fontsize=fs, frameon=False,
               bbox_to_anchor=(0.5, 0.0))
    fig.suptitle(title or f"Prescribed hours met, day by day ({regimen.describe()})",
                 fontsize=fs + 1, y=1 - 0.05 / h_in, va="top")
    return fig
