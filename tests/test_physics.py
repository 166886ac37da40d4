"""Physics and metrics against hand calculations."""

import numpy as np
import pytest

from atd3_sumo.physics import (
    IDMParams,
    following_ttc_drac,
    idm_accel,
    kinematic_step,
    merge_ttc_drac,
    observed_accel,
    rmspe,
    speed_change_energy,
    speed_reward,
)


def test_kinematic_step_by_hand():
    # V_F 10 m/s, a = 2 m/s², dt 0.1: V_F' = 10.2; V_L' = 11 -> ΔV' = 0.8;
    # ΔS' = 20 + (ΔV 1.0 + 0.8)/2 * 0.1 = 20.09
    v, gap, dv = kinematic_step(np.array(10.0), np.array(20.0), np.array(1.0), np.array(11.0),
                                np.array(2.0), 0.1)
    assert v == pytest.approx(10.2) and dv == pytest.approx(0.8) and gap == pytest.approx(20.09)


def test_kinematic_step_does_not_reverse():
    v, _, _ = kinematic_step(np.array([0.3]), np.array([5.0]), np.array([0.0]), np.array([0.0]),
                             np.array([-7.5]), 0.1)
    assert v[0] == 0.0


def test_following_ttc_drac_by_hand():
    # closing at 5 m/s on a 20 m gap: 4 s to collision, 25 / 40 m/s² to avoid it
    ttc, drac = following_ttc_drac([20.0, 20.0, 20.0, 0.0], [15.0, 10.0, 8.0, 5.0],
                                   [10.0, 10.0, 10.0, 0.0])
    assert ttc[0] == pytest.approx(4.0) and drac[0] == pytest.approx(0.625)
    # equal speeds, an opening gap, and a gap already closed: no collision course
    assert np.isinf(ttc[1:]).all() and (drac[1:] == 0).all()


def test_merge_ttc_drac_by_hand():
    """Distances to the merge point d (front), lengths 5 m; the follower is the farther."""
    d_f = [25.1, 30.0, 27.0, 30.0, 30.0, 10.0]
    d_l = [20.0, 28.0, 2.0, 28.0, 3.0, 1.0]
    v_f = [25.0, 20.0, 20.0, 0.0, 20.0, 10.0]
    v_l = [15.0, 20.0, 10.0, 20.0, 0.0, 1.0]
    ttc, drac = merge_ttc_drac(d_f, d_l, [5.0] * 6, [5.0] * 6, v_f, v_l)
    # side by side upstream, 0.1 m apart in projection: the follower's rear clears the point
    # (30.1 / 25 = 1.204 s) before the leader's front reaches it (20 / 15 = 1.333 s): no
    # collision (the projected gap would say 0.1 / 10 = 0.01 s)
    assert np.isinf(ttc[0]) and drac[0] == 0
    # both hold the point at once: entries 1.5 s and 1.4 s, the leader leaves at 1.65 s;
    # TTC = 1.5 s, DRAC = 2 (20 · 1.65 − 30) / 1.65²
    assert ttc[1] == pytest.approx(1.5) and drac[1] == pytest.approx(6 / 1.65**2)
    # the leader's rear leaves (0.7 s) before the follower arrives (1.35 s): following on
    # the lane, gap 27 − 2 − 5 = 20 m closing at 10 m/s
    assert ttc[2] == pytest.approx(2.0) and drac[2] == pytest.approx(2.5)
    # a standing follower, and a leader standing before the point while the follower
    # passes through: no collision course
    assert np.isinf(ttc[3:5]).all() and (drac[3:5] == 0).all()
    # both at the point after 1 s, the slow leader holds it until 6 s: stopping before the
    # point (10² / (2 · 10) = 5 m/s²) is the way out
    assert ttc[5] == pytest.approx(1.0) and drac[5] == pytest.approx(5.0)


def test_rmspe_by_hand():
    # errors 1 and -1 over speeds 10 and 10: sqrt(2 / 200) = 0.1
    assert rmspe(np.array([11.0, 9.0]), np.array([10.0, 10.0])) == pytest.approx(0.1)
    with pytest.raises(ValueError):
        rmspe(np.zeros(3), np.zeros(3))


def test_speed_change_energy_by_hand_numpy_and_torch():
    import torch

    # speeds 0, 1, 3, 6 over a lag of 2 steps: changes 3 and 5, energy 9 + 25 = 34
    v = np.array([[0.0, 1.0, 3.0, 6.0], [2.0, 2.0, 2.0, 2.0]])
    assert speed_change_energy(v, 2).tolist() == [34.0, 0.0]
    assert speed_change_energy(torch.tensor(v), 2).tolist() == [34.0, 0.0]
    for lag in (0, 4):
        with pytest.raises(ValueError, match="lag_steps"):
            speed_change_energy(v, lag)


def test_reward_prefers_closer_speed_and_guards_standstill():
    r = speed_reward(np.array([10.1, 11.0, 0.5]), np.array([10.0, 10.0, 0.0]))
    assert r[0] > r[1]
    assert np.isfinite(r).all()
    # 1 % error -> -log(0.01) = 4.605
    assert r[0] == pytest.approx(-np.log(0.01 + 1e-8), rel=1e-6)


def test_observed_accel_replays_speed_exactly():
    # follower 10, 10.5, 10.2, 9.0 m/s -> a = 5, -3, -12 m/s² (forward differences)
    v = np.array([10.0, 10.5, 10.2, 9.0])
    a = observed_accel(v, 0.1)
    assert a == pytest.approx([5.0, -3.0, -12.0])
    # replayed through kinematic_step behind a leader at 11, 11, 10, 10 m/s from a 20 m gap
    leader = np.array([11.0, 11.0, 10.0, 10.0])
    speed, gap, dv = np.array(v[0]), np.array(20.0), np.array(leader[0] - v[0])
    gaps = []
    for k in range(3):
        speed, gap, dv = kinematic_step(speed, gap, dv, np.array(leader[k + 1]), np.array(a[k]),
                                        0.1)
        assert speed == pytest.approx(v[k + 1]) and dv == pytest.approx(leader[k + 1] - v[k + 1])
        gaps.append(float(gap))
    # ΔV 1, 0.5, -0.2, 1.0: gap 20 + 0.075 = 20.075, + 0.015 = 20.09, + 0.04 = 20.13
    assert gaps == pytest.approx([20.075, 20.09, 20.13])


def test_idm_equilibrium_and_free_road():
    p = IDMParams()
    # free road, at rest: full acceleration
    assert idm_accel(np.array(0.0), np.array(0.0), np.array(1e6), p) == pytest.approx(
        p.max_accel_mps2, rel=1e-6)
    # at the desired speed with a huge gap: zero acceleration
    assert idm_accel(np.array(p.desired_speed_mps), np.array(0.0), np.array(1e9), p) == \
        pytest.approx(0.0, abs=1e-6)
    # closing in fast on a short gap: hard braking
    assert idm_accel(np.array(20.0), np.array(-10.0), np.array(10.0), p) < -5.0
