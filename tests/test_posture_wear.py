"""The worn window: statuses, off-head spells, windows from the end of surgery, epoch length."""

from __future__ import annotations

import json
import warnings

import numpy as np
import pandas as pd
import pytest

from eits import posture
from eits import wear as E

START = pd.Timestamp("2026-03-02 10:00:00")  # recording start (sensor on a table)
SURGERY_END = pd.Timestamp("2026-03-02 11:30:00")
REMOVAL = SURGERY_END + pd.Timedelta(hours=24)
SPELL = (SURGERY_END + pd.Timedelta(hours=5), SURGERY_END + pd.Timedelta(hours=11))


def _cool(target: np.ndarray, start_c: float, tau_s: float = 900.0) -> np.ndarray:
    """First-order sensor temperature following ``target`` (1 s steps)."""
    a = np.exp(-1.0 / tau_s)
    out = np.empty_like(target)
    x = start_c
    for i, v in enumerate(target):
        x = a * x + (1 - a) * v
        out[i] = x
    return out


def day(pre_h=1.5, spell=SPELL, after_h=2.0, table_up=(1.0, 0.0, 0.0), spell_up=(0, 0, 1.0),
        seed=0):
    """A synthetic day on 1 s epochs: the sensor on its side on a table at 22 degC before
    surgery (taped on 10 min before the end), worn supine with micro-motion at skin
    temperature, a face-up off-head spell on the pillow (cooling, gyroscope noise only),
    re-taped, removed at 24 h and left on a table. Returns the table and the truth status."""
    rng = np.random.default_rng(seed)
    t_rel = np.arange(int((pre_h + 24 + after_h) * 3600))
    clock = START + pd.to_timedelta(t_rel, unit="s")
    n = len(t_rel)
    status = np.full(n, "worn", dtype=object)
    status[clock < SURGERY_END] = "before surgery"
    status[clock >= REMOVAL] = "after removal"
    off = np.zeros(n, dtype=bool)
    if spell is not None:
        off = (clock >= spell[0]) & (clock < spell[1])
        status[off] = "off head"
    on_head = (clock >= SURGERY_END - pd.Timedelta(minutes=10)) & (clock < REMOVAL) & ~off
    up = np.tile([0.0, 0.0, 1.0], (n, 1))
    up[~on_head] = np.asarray(spell_up, float) / np.linalg.norm(spell_up)
    up[~on_head & (clock < SURGERY_END)] = table_up
    up[~on_head & (clock >= REMOVAL)] = table_up
    # worn: breathing-sized micro-motion; off: gyroscope noise only
    speed = np.where(on_head, np.abs(rng.normal(0.5, 0.25, n)), 0.12 + rng.normal(0, 0.003, n))
    handling = np.zeros(n, dtype=bool)  # a minute of handling at every change
    for edge in np.flatnonzero(np.diff(on_head.astype(int))):
        handling[max(edge - 30, 0):edge + 30] = True
    speed[handling] = 25.0
    wob = rng.normal(0, 0.05, (n, 3)) * handling[:, None]
    up = up + wob
    up /= np.linalg.norm(up, axis=1, keepdims=True)
    temp = _cool(np.where(on_head, 34.0, 22.0), 22.0)
    t0 = (START - pd.Timestamp("1970-01-01")).total_seconds()
    df = pd.DataFrame({"t_s": t0 + t_rel, "up_x": up[:, 0], "up_y": up[:, 1], "up_z": up[:, 2],
                       "zref_x": -up[:, 0], "zref_y": -up[:, 1], "zref_z": up[:, 2],
                       "speed_dps": speed, "valid": True, "temp_c": temp})
    df.attrs["epoch_s"] = 1.0
    return df, status


def epochs_of(df, **kw):
    kw.setdefault("removed", REMOVAL)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", E.WearWarning)
        return posture.Epochs.from_table(df, SURGERY_END, eye="right", **kw)


def coarsen(df: pd.DataFrame, k: int) -> pd.DataFrame:
    """The same day on k-times longer epochs (means of the 1 s epochs)."""
    g = np.arange(len(df)) // k
    out = df.groupby(g).mean(numeric_only=True)
    out["t_s"] = df["t_s"].to_numpy()[::k][:len(out)]
    out["valid"] = True
    out = out.reset_index(drop=True)
    out.attrs["epoch_s"] = float(k)
    return out


@pytest.fixture(scope="module")
def worn_day():
    df, truth = day()
    return df, truth, epochs_of(df)


def test_statuses_match_the_day_and_spell_edges_within_2_min(worn_day):
    df, truth, ep = worn_day
    st = ep.df["status"].astype(str).to_numpy()
    agree = (st == truth).mean()
    assert agree > 0.998, agree
    spells = posture.off_head(ep)
    assert len(spells) == 1 and spells.source.iloc[0] == "detected"
    assert abs((spells.start.iloc[0] - SPELL[0]).total_seconds()) <= 120
    assert abs((spells.end.iloc[0] - SPELL[1]).total_seconds()) <= 120
    assert spells.duration_min.iloc[0] == pytest.approx(360, abs=2)
    assert "cool" in spells.reason.iloc[0] or "cold" in spells.reason.iloc[0]


def test_face_up_spell_is_not_compliant(worn_day):
    _, _, ep = worn_day
    comp = posture.compliance(ep)
    # the worn day is supine; the face-up spell (supine-looking) is out of the denominator
    assert comp.loc["all", "worn_h"] == pytest.approx(18, abs=0.05)
    assert comp.loc["all", "within_30_deg_pct"] > 99
    s = posture.summary(ep)
    assert s["off_head_h"] == pytest.approx(6, abs=0.05)
    assert s["worn_h"] == pytest.approx(comp.loc["all", "worn_h"])
    # scored as if worn, as before: 6 h off the head would have counted as 6 h supine
    naive = ep.df[(ep.df.hours_since_surgery >= 0) & (ep.df.hours_since_surgery < 24)]
    assert len(naive) / 3600 == pytest.approx(24, abs=0.01)


def test_pre_surgery_hours_are_not_in_the_first_3_h(worn_day):
    _, _, ep = worn_day
    w = posture.windows(ep)
    h = ep.df["hours_since_surgery"].to_numpy()
    assert w["first 3 h"].any() and (h[w["first 3 h"]] >= 0).all()
    comp = posture.compliance(ep)
    assert comp.loc["first 3 h", "worn_h"] == pytest.approx(3, abs=0.02)
    # the sensor lay on its side before surgery (tilt 90): none of that is in any window
    assert comp.loc["first 3 h", "within_30_deg_pct"] > 99
    s = posture.summary(ep)
    assert s["before_surgery_h"] == pytest.approx(1.5, abs=1e-6)
    assert s["compliance_first_pct"] > 99


def test_removal_and_after_removal_are_excluded(worn_day):
    _, _, ep = worn_day
    after = ep.df["clock"] >= REMOVAL
    assert (ep.df.loc[after, "status"] == "after removal").all()
    assert not ep.df.loc[after, "included"].any()
    for name, mask in posture.windows(ep, hours=True).items():
        assert not (mask & after.to_numpy()).any(), name
    s = posture.summary(ep)
    assert s["after_removal_h"] == pytest.approx(2, abs=1e-6)
    assert s["removal_source"] == "registry" and s["removal_is_default"] is False
    assert s["removal_time"] == REMOVAL.isoformat()
    # hour k windows stop at the removal
    assert "hour 23" in posture.windows(ep, hours=True)
    assert "hour 24" not in posture.windows(ep, hours=True)


def test_removal_detected_or_defaulted_when_the_registry_has_none(worn_day):
    df, _, _ = worn_day
    with warnings.catch_warnings():
        warnings.simplefilter("error", E.WearWarning)  # a detected removal needs no warning
        ep = posture.Epochs.from_table(df, SURGERY_END)
    assert ep.removal_source == "detected"
    assert abs((ep.removal - REMOVAL).total_seconds()) <= 120
    # the recording ends while worn: nothing to detect, the default with a warning
    short = df[pd.to_datetime(df.t_s, unit="s") < REMOVAL - pd.Timedelta(hours=1)]
    with pytest.warns(E.WearWarning, match="sensor_removed"):
        ep2 = posture.Epochs.from_table(short, SURGERY_END)
    assert ep2.removal_source == "default" and ep2.removal == REMOVAL
    assert posture.summary(ep2)["removal_is_default"] is True


def test_registry_off_head_windows_win(worn_day):
    df, _, _ = worn_day
    reg = [(SURGERY_END + pd.Timedelta(hours=2), SURGERY_END + pd.Timedelta(hours=2.5)),
           (SPELL[0] - pd.Timedelta(minutes=20), SPELL[0] + pd.Timedelta(hours=1))]
    ep = epochs_of(df, off_head=reg)
    sp = posture.off_head(ep)
    assert list(sp.source) == ["registry", "registry"]  # the overlapping detection dropped
    assert sp.duration_min.tolist() == pytest.approx([30, 80])
    clock = ep.df["clock"]
    in_reg = (clock >= reg[0][0]) & (clock < reg[0][1])
    assert (ep.df.loc[in_reg, "status"] == "off head").all()
    # the registry window (worn epochs by the data) is out of the denominators
    assert posture.compliance(ep).loc["all", "worn_h"] == pytest.approx(24 - 0.5 - 1.333, abs=0.05)


def test_entry_gives_night_removal_and_off_head():
    from types import SimpleNamespace

    df, _ = day(spell=None)
    entry = SimpleNamespace(surgery_end=SURGERY_END, operated_eye="left",
                            night=("01:00", "03:00"), sensor_removed=REMOVAL,
                            off_head=[(SURGERY_END + pd.Timedelta(hours=1),
                                       SURGERY_END + pd.Timedelta(hours=2))])
    ep = posture.Epochs.from_table(df, entry)
    assert ep.night == ("01:00", "03:00") and ep.removal_source == "registry"
    assert posture.compliance(ep).loc["night", "worn_h"] == pytest.approx(2, abs=1e-6)
    assert posture.summary(ep)["off_head_h"] == pytest.approx(1, abs=1e-6)
    assert "graft_quadrant" in ep.df


def test_epoch_length_2_s_gives_the_same_minutes(worn_day):
    df, _, ep1 = worn_day
    ep2 = epochs_of(coarsen(df, 2))
    assert ep2.epoch_s == 2.0
    s1, s2 = posture.summary(ep1), posture.summary(ep2)
    for key in ("worn_h", "off_head_h", "before_surgery_h", "after_removal_h", "hours_recorded"):
        assert s2[key] == pytest.approx(s1[key], abs=2 / 60), key
    c1, c2 = posture.compliance(ep1), posture.compliance(ep2)
    assert np.allclose(c1["worn_h"], c2["worn_h"], atol=2 / 60)
    h1, h2 = posture.hourly(ep1), posture.hourly(ep2)
    assert np.allclose(h1["worn_min"], h2["worn_min"], atol=2)


def test_epoch_length_scales_episodes_and_categories():
    n = 7200
    up = np.tile([0.0, 0.0, 1.0], (n, 1))
    up[600:900] = [0.0, -0.8, 0.6]  # 5 min chin down (tilt 53 deg)
    rng = np.random.default_rng(2)
    df = pd.DataFrame({"t_s": 1e9 + np.arange(n), "up_x": up[:, 0], "up_y": up[:, 1],
                       "up_z": up[:, 2], "zref_x": 0.0, "zref_y": 0.0, "zref_z": 1.0,
                       "speed_dps": np.abs(rng.normal(0.5, 0.25, n)), "valid": True,
                       "temp_c": 34.0})
    t0 = pd.to_datetime(1e9, unit="s")
    for k in (1, 2, 5):
        ep = posture.Epochs.from_table(coarsen(df, k) if k > 1 else df, t0,
                                       removed=t0 + pd.Timedelta(hours=24))
        eps = posture.episodes(ep)
        assert len(eps) == 1 and eps.duration_min.iloc[0] == pytest.approx(5, abs=k / 60), k
        assert posture.category_time(ep).hours.sum() == pytest.approx(2, abs=1e-9), k


def test_head_down_still_is_off_head_and_warm_still_head_is_worn():
    df, _ = day(spell=None)
    rows = (pd.to_datetime(df.t_s, unit="s") >= SURGERY_END + pd.Timedelta(hours=4)) & \
        (pd.to_datetime(df.t_s, unit="s") < SURGERY_END + pd.Timedelta(hours=4.5))
    df.loc[rows, ["up_x", "up_y", "up_z"]] = [0.0, -1.0, 0.0]  # top of the head down
    df.loc[rows, "speed_dps"] = 0.12  # noise only, but warm (34 degC)
    ep = epochs_of(df)
    sp = posture.off_head(ep)
    assert len(sp) == 1 and "no head holds" in sp.reason.iloc[0]
    assert sp.duration_min.iloc[0] == pytest.approx(30, abs=1)
    # the same still stretch supine at skin temperature: a resting head, worn
    df.loc[rows, ["up_x", "up_y", "up_z"]] = [0.0, 0.0, 1.0]
    assert len(posture.off_head(epochs_of(df))) == 0


def test_sensor_warming_after_taping_is_worn():
    """A patient lying motionless while the freshly taped sensor warms from 22 degC."""
    df, _ = day(spell=None)
    clock = pd.to_datetime(df.t_s, unit="s")
    rows = (clock >= SURGERY_END) & (clock < SURGERY_END + pd.Timedelta(hours=1))
    df.loc[rows, "speed_dps"] = 0.12
    assert df.loc[rows, "temp_c"].iloc[0] < 28
    ep = epochs_of(df)
    assert ep.df.loc[rows.to_numpy(), "included"].all()


def test_mount_change_is_detected_and_warned():
    df, _ = day(spell=None)
    clock = pd.to_datetime(df.t_s, unit="s")
    later = clock >= SURGERY_END + pd.Timedelta(hours=6)
    df.loc[later & (clock < REMOVAL), ["up_x", "up_y", "up_z"]] = [0.0, -np.sin(np.radians(40)),
                                                               np.cos(np.radians(40))]
    still = (clock >= SURGERY_END + pd.Timedelta(hours=5.5)) & \
        (clock < SURGERY_END + pd.Timedelta(hours=6.5))
    df.loc[still, "speed_dps"] = 0.12  # both sides of the jump still, no rotation between
    with pytest.warns(E.WearWarning, match="mount changed"):
        ep = posture.Epochs.from_table(df, SURGERY_END, removed=REMOVAL)
    assert len(ep.mount_changes) == 1
    assert ep.mount_changes.jump_deg.iloc[0] == pytest.approx(40, abs=1)
    assert posture.summary(ep)["mount_changes"] == 1
    mc = ep.mount_changes.iloc[0]
    assert not ep.df.loc[(ep.df.clock >= mc.start) & (ep.df.clock < mc.end), "included"].any()
    # a registered remount: expected, no warning
    with warnings.catch_warnings():
        warnings.simplefilter("error", E.WearWarning)
        ep2 = posture.Epochs.from_table(df, SURGERY_END, removed=REMOVAL,
                                        remounts=[SURGERY_END + pd.Timedelta(hours=6, minutes=3)])
    assert ep2.mount_changes.registered.tolist() == [True]


def test_a_registry_patient_entry():
    import dataclasses

    from eits.config import PatientEntry

    names = {f.name for f in dataclasses.fields(PatientEntry)}
    if not {"sensor_removed", "off_head"} <= names:
        pytest.skip("PatientEntry has no sensor_removed / off_head yet")
    df, _ = day()
    base = dict(id="p", recording=None, sensor=1, surgery_end=SURGERY_END,
                operated_eye="right", night=("22:00", "06:00"))
    ep = posture.Epochs.from_table(df, PatientEntry(**base, sensor_removed=REMOVAL))
    assert ep.removal_source == "registry" and ep.night == ("22:00", "06:00")
    with pytest.warns(E.WearWarning, match="sensor_removed"):  # entry.removed is a default
        ep = posture.Epochs.from_table(df.iloc[:20 * 3600], PatientEntry(**base))
    assert ep.removal_source == "default"
    assert posture.summary(ep)["removal_is_default"] is True


def test_summary_is_strict_json_and_gaps_are_true(worn_day):
    _, _, ep = worn_day
    gaps = pd.DataFrame({"duration_s": [2.5, 10.0, -0.1]})
    s = posture.summary(ep, {"n_blocks_skipped": 3, "clipped_acc": [1, 0, 0],
                             "clipped_gyr": [0, 2, 0]}, gaps=gaps)
    json.dumps(s, allow_nan=False)
    assert s["gaps"] == 3 and s["gaps_total_s"] == pytest.approx(12.5)
    assert s["skipped_blocks"] == 3 and s["clipped_samples"] == 3
    unknown = posture.summary(ep)
    assert unknown["gaps"] is None and unknown["skipped_blocks"] is None
    for v in s.values():
        assert v is None or isinstance(v, bool | int | float | str), v


def test_summary_of_a_day_without_night_has_none_not_nan():
    df, _ = day(pre_h=0.0, spell=None, after_h=0.0)
    short = df[pd.to_datetime(df.t_s, unit="s") < SURGERY_END + pd.Timedelta(hours=6)]
    ep = epochs_of(short)
    s = posture.summary(ep)
    assert s["compliance_night_pct"] is None  # 11:30-17:30 has no night
    json.dumps(s, allow_nan=False)


def test_export_epochs_columns(worn_day):
    _, _, ep = worn_day
    ex = posture.export_epochs(ep)
    assert list(ex.columns) == list(posture.EXPORT_COLUMNS)
    assert len(ex) == len(ep.df)
    assert set(ex["status"]) == set(E.STATUSES) - {"excluded"}
    assert ex["included"].sum() == ep.df["included"].sum()
    assert set(ex["category"]) <= set(posture.CATEGORIES)
    assert ex["tilt_from_supine_deg"].iloc[0] == pytest.approx(90, abs=1)  # on its side


def test_bad_input_is_named():
    df, _ = day(spell=None, pre_h=0.0, after_h=0.0)
    with pytest.raises(KeyError, match="speed_dps"):
        posture.Epochs.from_table(df.drop(columns="speed_dps"), SURGERY_END)
    with pytest.raises(ValueError, match="epoch_s"):
        posture.Epochs.from_table(df, SURGERY_END, epoch_s=2.0)
    with pytest.raises(ValueError, match="ends before it starts"):
        epochs_of(df, off_head=[(SPELL[1], SPELL[0])])
    with pytest.raises(TypeError):
        E.WearParams(cold_degc=30)  # a misspelt parameter raises
