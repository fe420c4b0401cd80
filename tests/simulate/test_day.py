"""Real study days: table before surgery, off-head spells with re-taping, removal."""

from __future__ import annotations

import numpy as np
import pytest

from eits.orientation.quaternion import qconj, qmul, rotvec
from eits.simulate import POSTURES, STATUSES, PatientParams, Truth, simulate_patient
from eits.simulate.truth import write_simulation

PRE_H, SURGERY_MIN, SPELL, REMOVAL_H, AFTER_H = 0.5, 15.0, (0.5, 0.4), 1.5, 0.3
DAY = PatientParams(duration_h=1.5, fs_hz=50.0, checkup_h=0.3, toilet_visits=0, meal_clock_h=(),
                    pre_surgery_h=PRE_H, surgery_min=SURGERY_MIN, removal_h=REMOVAL_H,
                    after_removal_h=AFTER_H, off_head_spells=(SPELL,), table_face="down")


@pytest.fixture(scope="module")
def day():
    return simulate_patient(DAY, seed=11, keep_full=True)


def _run(truth, status):
    st = truth.states()
    return st[st.status == status]


def test_states_in_order_with_their_durations(day):
    st = day.truth.states()
    assert list(st.status) == ["before surgery", "before surgery", "worn", "off head", "worn",
                               "after removal"]
    assert list(st["mount"]) == [-1, 0, 0, -1, 1, -1]
    before = _run(day.truth, "before surgery").duration_s.sum()
    assert before == pytest.approx(PRE_H * 3600, abs=2)
    table = st.iloc[0].duration_s  # on the table until taped on (6 s to pick it up and tape it)
    assert table == pytest.approx(PRE_H * 3600 - SURGERY_MIN * 60 + 6, abs=2)
    assert _run(day.truth, "off head").duration_s.sum() == pytest.approx(SPELL[1] * 3600, abs=2)
    worn = _run(day.truth, "worn").duration_s.sum()
    assert worn == pytest.approx((REMOVAL_H - SPELL[1]) * 3600, abs=2)
    after = _run(day.truth, "after removal").duration_s.sum()
    assert after == pytest.approx(AFTER_H * 3600, abs=15)  # read out a few s after the end
    # removal at removal_h after the end of surgery
    removal = _run(day.truth, "after removal").t_start_s.iloc[0] - day.truth.t0_epoch_s
    assert removal == pytest.approx((PRE_H + REMOVAL_H) * 3600, abs=1)
    rec = day.recording
    assert rec.t_s[-1] - rec.t_s[0] == pytest.approx((PRE_H + REMOVAL_H + AFTER_H) * 3600, abs=2)


def test_no_head_orientation_off_the_head(day):
    tr = day.truth
    status = tr.status_at(tr.t_s)
    nan = np.isnan(tr.q_head).any(axis=1)
    on_head = tr.mount_index[tr._second(tr.t_s)] >= 0
    assert np.array_equal(nan, ~on_head)
    assert not nan[status == "worn"].any()
    assert nan[status == "after removal"].all()
    assert set(POSTURES[c] for c in tr.posture[tr.status == STATUSES.index("off head")]) == {
        "off head"}
    worn = tr.worn_only()
    assert not np.isnan(worn.q_head).any() and len(worn.t_s) < len(tr.t_s)
    assert set(worn.status_at(worn.t_s)) == {"worn"}


def test_table_before_surgery_is_still_room_temperature_face_down(day):
    rec, tr = day.recording, day.truth
    t = rec.t_s - rec.t_s[0]
    sl = (t > 60) & (t < PRE_H * 3600 - SURGERY_MIN * 60 - 60)
    acc = rec.acc_g[sl]
    assert acc[:, 2].mean() < -0.95  # face down: sensor z points to the floor
    assert np.abs(acc[:, :2].mean(axis=0)).max() < 0.1
    gyr_sd = rec.gyr_dps[sl].std(axis=0)
    noise = day.truth.errors.gyr_noise_dps_per_sqrt_hz * np.sqrt(DAY.fs_hz)
    assert np.all(gyr_sd < 1.5 * noise)  # no rotation, noise only
    temp = tr.temp_c[60 : int(PRE_H * 3600 - SURGERY_MIN * 60)]
    assert np.all(np.abs(temp - 22.0) < 0.1)
    # warming up on the head in the operating room
    assert tr.temp_c[int(PRE_H * 3600) - 5] > 28


def test_off_head_spell_face_up_still_and_cooling(day):
    rec, tr = day.recording, day.truth
    t0 = (PRE_H + SPELL[0]) * 3600
    t1 = t0 + SPELL[1] * 3600
    t = rec.t_s - rec.t_s[0]
    sl = (t > t0 + 30) & (t < t1 - 30)
    acc = rec.acc_g[sl]
    assert acc[:, 2].mean() > 0.95  # face up on the pillow
    tilt = np.degrees(np.arccos(np.clip(acc[:, 2].mean() / np.linalg.norm(acc.mean(0)), -1, 1)))
    assert tilt < DAY.pillow_tilt_deg + 5  # the pillow's slant plus the accelerometer offsets
    # still: one truly motionless stretch covers the spell
    still = tr.still[(tr.still.t_start_s < rec.t_s[0] + t0 + 30)
                     & (tr.still.t_end_s > rec.t_s[0] + t1 - 30)]
    assert len(still) == 1
    temp = tr.temp_c[int(t0) : int(t1)]
    assert temp[0] > 31 and temp[-1] < 22.5  # skin to room in the 24 min spell
    assert np.all(np.diff(temp) <= 1e-9)  # cools monotonically
    k = int(np.argmax(temp - 22.0 < (temp[0] - 22.0) * np.exp(-1)))
    assert 240 < k < 900  # time constant of minutes
    # warms again once re-taped
    assert tr.temp_c[int(t1) + 1200] > tr.temp_c[int(t1)] + 5


def test_retaped_at_a_new_angle_then_bed_calibration(day):
    tr = day.truth
    assert tr.mounts.shape == (2, 4)
    change = np.degrees(np.linalg.norm(rotvec(qmul(qconj(tr.mounts[0]), tr.mounts[1]))))
    assert change > 1.0
    for m in tr.mounts:
        assert 3 - 1e-6 <= np.degrees(np.linalg.norm(rotvec(m))) <= DAY.mount_max_deg + 1e-6
    t1 = (PRE_H + SPELL[0] + SPELL[1]) * 3600
    ev = tr.events
    cal = ev[(ev.kind == "bed_calibration") & (ev.t0_s > t1 - 10)].iloc[0]
    assert cal.t0_s == pytest.approx(t1, abs=1)
    remount = ev[ev.kind == "remount"].iloc[0]
    assert remount.angle_deg == pytest.approx(np.degrees(np.linalg.norm(rotvec(tr.mounts[1]))))
    # the calibration's supine still window, then the nod (rotation about head x)
    t = tr.still.t_start_s - tr.t0_epoch_s
    t_end = tr.still.t_end_s - tr.t0_epoch_s
    win = tr.still[(t <= t1 + 1) & (t_end >= t1 + DAY.calib_still_s - 1)]
    assert len(win) == 1
    k = np.searchsorted(tr.t_s - tr.t0_epoch_s, [t1 + 5, t1 + DAY.calib_still_s - 5,
                                                 t1 + DAY.calib_still_s + 3.75])
    q_still, q_nod = tr.q_head[k[0]], tr.q_head[k[2]]
    assert abs(np.degrees(2 * np.arccos(min(1.0, abs(float(np.dot(tr.q_head[k[1]], q_still))))))
               ) < 0.5
    nod = np.degrees(rotvec(qmul(qconj(q_still.astype(np.float64)), q_nod.astype(np.float64))))
    assert abs(nod[0]) > 5 and abs(nod[0]) > 3 * np.abs(nod[1:]).max()


def test_sensor_is_head_times_mount_in_force(day):
    """The recorded motion is the head's through the mount in force, at every time."""
    tr, rec = day.truth, day.recording
    k = np.searchsorted(rec.t_s, tr.t_s)
    ok = ~np.isnan(tr.q_head).any(axis=1)
    q_s = qmul(tr.q_head[ok].astype(np.float64), tr.mount_at(tr.t_s[ok]))
    d = rotvec(qmul(qconj(q_s), day.q_sensor[k[ok]]))
    assert np.degrees(np.linalg.norm(d, axis=1)).max() < 0.01


def test_truth_round_trip_keeps_the_states(day, tmp_path):
    _, path = write_simulation(day, tmp_path / "d.cwa")
    back = Truth.load(path)
    assert np.array_equal(back.status, day.truth.status)
    assert np.array_equal(back.mount_index, day.truth.mount_index)
    np.testing.assert_allclose(back.mounts, day.truth.mounts)
    assert back.t0_epoch_s == day.truth.t0_epoch_s
    assert not list(tmp_path.glob(".*tmp"))  # no temporary file left behind


def test_ordinary_day_is_worn_throughout():
    tr = simulate_patient(PatientParams(duration_h=0.2, fs_hz=50.0, checkup_h=0.1), seed=2).truth
    assert set(tr.states().status) == {"worn"}
    assert not np.isnan(tr.q_head).any()
    assert tr.mounts.shape == (1, 4)


@pytest.mark.parametrize("kwargs, name", [
    ({"fs_hz": 0}, "fs_hz"), ({"pre_surgery_h": -1}, "pre_surgery_h"),
    ({"after_removal_h": 1.0}, "after_removal_h"), ({"table_face": "sideways"}, "table_face"),
    ({"off_head_spells": ((1.0, 0.0),)}, "off_head_spells"),
    ({"off_head_spells": "soon"}, "off_head_spells"), ({"removal_h": 0.001}, "removal_h"),
])
def test_bad_parameters_name_the_field(kwargs, name):
    with pytest.raises(ValueError, match=name):
        PatientParams(**kwargs)


def test_spell_outside_the_wear_time_is_refused():
    p = PatientParams(duration_h=1.0, fs_hz=25.0, off_head_spells=((0.9, 0.5),))
    with pytest.raises(ValueError, match=r"off_head_spells: spell \(0.9 h, 0.5 h\)"):
        simulate_patient(p, seed=1)
    with pytest.raises(TypeError):
        PatientParams(off_head_spell=((1.0, 0.5),))  # misspelt name


def test_a_living_head_breathes_and_a_sensor_off_it_does_not():
    from eits.simulate.physio import Physiology

    p = PatientParams(duration_h=1.0, fs_hz=50.0, removal_h=1.0, after_removal_h=0.1,
                      off_head_spells=((0.3, 0.2, "warm pillow"),), still_sleep=((0.6, 0.3),),
                      breath_amp_deg=0.2, breath_hz=0.3)
    sim = simulate_patient(p, seed=4, keep_full=True)
    tr = sim.truth
    t = sim.recording.t_s - sim.recording.t_s[0]
    sleep = (t > 0.62 * 3600) & (t < 0.88 * 3600)
    off = (t > 0.32 * 3600) & (t < 0.48 * 3600)
    w = sim.gyr_true_dps
    # breathing: the nod's rate 2 pi f A = 0.38 deg/s at its peak, on the head only
    assert 0.15 < w[sleep, 0].std() < 0.4 and np.abs(w[off]).max() == 0.0
    # the truth's head orientation nods by the amplitude about the still pose
    k = (tr.t_s - tr.t_s[0] > 0.62 * 3600) & (tr.t_s - tr.t_s[0] < 0.88 * 3600)
    ang = 2 * np.degrees(np.arctan2(tr.q_head[k, 1], tr.q_head[k, 0]))
    assert 0.3 < np.ptp(ang - np.median(ang)) < 0.6
    # the warm pillow keeps the sensor warm (a cooling pillow approaches the room)
    temp = np.interp(t, tr.bias_t_s - tr.bias_t_s[0], tr.temp_c)
    assert temp[off].min() > 29.0 and temp[off][-1] >= temp[off][0] - 0.2
    assert tr.params["physiology"]["breath_amp_deg"] == 0.2
    with pytest.raises(ValueError, match="breath_amp_deg"):
        PatientParams(breath_amp_deg=5.0)
    with pytest.raises(ValueError, match="where must be one of"):
        PatientParams(off_head_spells=((1.0, 0.5, "sofa"),))
    assert Physiology.draw(np.random.default_rng(0)).breath_amp_deg < 0.3
