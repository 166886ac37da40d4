"""Wave detection and wave speed of atd3_sumo.evaluation.ring_waves, on synthetic fields."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from atd3_sumo.evaluation.ring_waves import (
    STOP_SPEED_MPS,
    ring_positions,
    speed_field,
    wave_measures,
    wave_speed,
)
from atd3_sumo.sumo.scenario.description import load_scenario
from atd3_sumo.sumo.scenario.geometry import Corridor

L_M = 230.0


def travelling_jam(c_mps: float, depth_mps: float = 4.0, vehicles: int = 22,
                   duration_s: float = 100.0, seed: int = 0):
    """Vehicles at random places every 0.1 s, their speed a Gaussian dip (a jam) of
    ``depth_mps`` below 6 m/s that moves at ``c_mps`` around a ring of L_M."""
    rng = np.random.default_rng(seed)
    t = np.repeat(np.arange(0.0, duration_s, 0.1), vehicles)
    x = rng.uniform(0.0, L_M, len(t))
    d = (x - 50.0 - c_mps * t + L_M / 2) % L_M - L_M / 2
    return t, x, 6.0 - depth_mps * np.exp(-d**2 / (2 * 15.0**2))


@pytest.mark.parametrize("c_mps", [-5.0, -1.5, 3.0, -12.0])
def test_wave_speed_of_a_travelling_jam(c_mps):
    _, _, field = speed_field(*travelling_jam(c_mps), L_M)
    m = wave_measures(field, dx_m=1.0, dt_s=0.1)
    assert m["waves"]
    assert m["wave_speed_mps"] == pytest.approx(c_mps, abs=0.1)
    assert m["wave_speed_kmh"] == pytest.approx(3.6 * m["wave_speed_mps"])
    assert m["wave_fit_r2"] > 0.99


def test_stop_and_go_needs_the_jam_to_nearly_stop():
    _, _, mild = speed_field(*travelling_jam(-5.0, depth_mps=3.0), L_M)
    _, _, deep = speed_field(*travelling_jam(-5.0, depth_mps=5.9), L_M)
    assert not wave_measures(mild, 1.0, 0.1)["stop_and_go"]
    deep_m = wave_measures(deep, 1.0, 0.1)
    assert deep_m["stop_and_go"] and deep_m["jam_speed_mps"] < STOP_SPEED_MPS


def test_uniform_flow_has_no_waves():
    t = np.repeat(np.arange(0.0, 60.0, 0.1), 22)
    x = np.tile(np.linspace(0.0, L_M, 22, endpoint=False), 600) + 4.0 * t  # all at 4 m/s
    _, _, field = speed_field(t, x, np.full(len(t), 4.0), L_M)
    m = wave_measures(field, 1.0, 0.1)
    assert not m["waves"] and not m["stop_and_go"] and np.isnan(m["wave_speed_mps"])
    assert m["mean_speed_mps"] == pytest.approx(4.0)


def test_speed_field_interpolates_around_the_ring():
    # two vehicles: 2 m/s at 10 m, 6 m/s at 110 m; across the seam (110 -> 240 = 10 + L)
    # the speed falls linearly back to 2 m/s
    times, grid, field = speed_field([0, 0], [10.0, 110.0], [2.0, 6.0], L_M, dx_m=10.0)
    assert times.tolist() == [0.0] and len(grid) == 23
    assert field[0, 6] == pytest.approx(4.0)  # 60 m: half way between the two
    assert field[0, 17] == pytest.approx(6.0 - 4.0 * 60 / 130)  # 170 m, past the leader
    assert field[0, 0] == pytest.approx(2.0 + 4.0 * 10 / 130)  # 0 m, just before 10 m


def test_wave_speed_needs_a_long_enough_field():
    with pytest.raises(ValueError, match="no usable lag"):
        wave_speed(np.zeros((5, 230)), dx_m=1.0, dt_s=0.1)


def test_ring_positions_follow_the_ring():
    corridor = Corridor.of(load_scenario("ring"))
    assert corridor.total_m == pytest.approx(230.0, abs=0.5)  # Sugiyama et al. (2008)
    fcd = pd.DataFrame({"timestep_time": [0.0, 0.0, 0.0], "vehicle_id": ["a", "b", "c"],
                        "vehicle_lane": ["top_0", ":W_0_0", "bottom_0"],
                        "vehicle_pos": [5.0, 0.1, 7.0], "vehicle_speed": [1.0, 2.0, 3.0]})
    pos = ring_positions(fcd, corridor)
    assert pos["x_m"].tolist() == pytest.approx([5.0, corridor.edge_start_m[":W_0"] + 0.1,
                                                 corridor.edge_start_m["bottom"] + 7.0])
    with pytest.raises(ValueError, match="off the ring"):
        ring_positions(fcd.assign(vehicle_lane="elsewhere_0"), corridor)
