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
