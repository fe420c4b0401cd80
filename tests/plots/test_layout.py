"""A long trace is drawn as its min/max envelope per pixel column: every peak and every gap
survive, and a short trace is drawn whole."""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")

import numpy as np  # noqa: E402

from eits import plots  # noqa: E402


def test_envelope_keeps_every_spike_and_the_extremes_of_each_column():
    rng = np.random.default_rng(1)
    t_s = np.arange(200_000) / 100.0
    y = rng.normal(0, 1, len(t_s))
    spikes = [123, 77_777, 199_999]
    y[spikes] = [40.0, -55.0, 30.0]
    k = plots.envelope_index(t_s, y, columns=1000)
    assert len(k) <= 2 * 1000 and np.all(np.diff(k) > 0)
    assert set(spikes) <= set(k.tolist())
    col = np.minimum((t_s / t_s[-1] * 1000).astype(int), 999)
    for c in (0, 500, 999):  # each column's own minimum and maximum are drawn
        sel = np.flatnonzero(col == c)
        assert sel[np.argmin(y[sel])] in k and sel[np.argmax(y[sel])] in k


def test_envelope_keeps_gaps_and_follows_time_not_sample_count():
    t_s = np.r_[np.arange(50_000), 10**6 + np.arange(50_000)].astype(float)  # a long gap
    y = np.sin(t_s / 100.0)
    y[20_000:21_000] = np.nan
    k = plots.envelope_index(t_s, y, columns=500)
    assert np.isnan(y[k]).any()  # the NaN stretch still breaks the line
    assert np.isnan(y[k]).sum() <= 2  # one NaN per column it touches
    # columns of equal time: the first 50 000 s fill 24 of the 500 columns (not half)
    assert (k < 50_000).sum() <= 3 * 24


def test_short_trace_is_drawn_whole():
    t_s = np.arange(100.0)
    assert plots.envelope_index(t_s, np.cos(t_s), columns=1000).tolist() == list(range(100))
