"""Page 03's tables and notes: thesis tables 1-2 of a patient from the periods after the end
of surgery only, and the note on a calibrated score worse than the raw one only when it is."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from eits import wording


def fit_rows(n=10, t0_s=1.7e9, surgery_after_s=3 * 3600.0):
    """A fit's alpha/beta rows over ``n`` periods every hour from the start, and the
    surgery's end between them."""
    rng = np.random.default_rng(6)
    start = t0_s + 3600.0 * np.arange(n)
    periods = pd.DataFrame({"t_start_s": start, "t_end_s": start + 300.0})
    beta = pd.DataFrame(rng.normal(0, 1e-4, (n, 3)), columns=["beta_x", "beta_y", "beta_z"])
    bias = rng.normal(0, 0.2, (n, 3))
    mid = (start + 150.0 - t0_s)[:, None]
    alpha = pd.DataFrame(bias - beta.to_numpy() * mid, columns=["alpha_x", "alpha_y", "alpha_z"])
    return alpha, beta, periods, bias, t0_s + surgery_after_s + 60.0


def test_tables_1_2_hold_only_the_periods_after_surgery_with_the_bias_they_measured():
    alpha, beta, periods, bias, surgery_s = fit_rows()
    t0_s = periods["t_start_s"].iloc[0]
    out = wording.period_alpha_beta(alpha, beta, periods, t0_s=t0_s, surgery_end_s=surgery_s,
                                    first=None)
    after = periods["t_start_s"].to_numpy() >= surgery_s
    assert len(out) == after.sum() < len(periods)
    assert (out["start (h since the end of surgery)"] >= 0).all()
    np.testing.assert_allclose(out["alpha x (deg/s)"], alpha["alpha_x"][after])
    # alpha + beta * t_bar gives back the bias each period measured
    np.testing.assert_allclose(out[[f"bias {a} at the period (deg/s)" for a in "xyz"]],
                               bias[after], atol=1e-9)
    with pytest.raises(ValueError, match="one fit's rows"):
        wording.period_alpha_beta(alpha.iloc[:-1], beta, periods, t0_s=t0_s,
                                  surgery_end_s=surgery_s)


def pooled(raw_deg, cal_deg):
    rows = [{"model": m, "scoring": "in-sample", "period": "all", "roll_deg": 0.1,
             "pitch_deg": 0.1, "yaw_deg": v - 0.2, "sum_deg": v}
            for m, v in (("raw", raw_deg), ("calibrated", cal_deg))]
    return pd.DataFrame(rows)


def test_the_calibrated_worse_than_raw_note_appears_only_when_it_is_worse():
    assert wording.calibrated_worse_note(pooled(10.0, 5.0)) == ""
    note = wording.calibrated_worse_note(pooled(5.0, 10.0))
    assert "10.0 deg against 5.0 deg" in note and "yaw" in note
    assert wording.calibrated_worse_note(pooled(5.0, 10.0).iloc[1:]) == ""
