"""The epoch length (eits.epochs.epoch_length): the table's own, measured, or given; never
a guessed 1 s (issue 23: silent 1.0 fallbacks)."""

from __future__ import annotations

import pandas as pd
import pytest

from eits.epochs import epoch_length


def test_the_epoch_length_is_the_tables_own_or_measured_or_given():
    df = pd.DataFrame({"t_s": [0.0, 5.0, 10.0]})
    assert epoch_length(df) == 5.0  # measured from t_s
    df.attrs["epoch_s"] = 5.0
    assert epoch_length(df, 5.0) == 5.0
    with pytest.raises(ValueError, match="5 s epochs, but epoch_s=1"):
        epoch_length(df, 1.0)
    one = pd.DataFrame({"t_s": [0.0]})
    assert epoch_length(one, 30.0) == 30.0
    with pytest.raises(ValueError, match="without its epoch length"):
        epoch_length(one)  # no guess
