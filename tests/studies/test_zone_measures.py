"""Zone-study measures on tiny hand-made inputs (no SUMO; the statistics are
tests/test_paired_stats.py's)."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest

from atd3_sumo.studies.zone_measures import (
    ConflictThresholds,
    Sites,
    SumoMeasurements,
    Window,
    conflict_counts,
    hotspot_driving,
    learned_driving,
    min_ttc_s,
    network_occupancy,
    run_measures,
    section_travel,
    throughput_veh_per_h,
    time_exposed,
    trip_delay,
    vehicle_km,
)

DT = 0.1
NAN = math.nan
SITES = Sites(hotspot_start_m=300.0, hotspot_end_m=500.0, section_start_m=100.0,
              free_speed_mps=25.0)


def _fcd(vehicles: dict) -> pd.DataFrame:
    """vehicle -> (times, chainages, speeds)."""
    parts = [pd.DataFrame({"time_s": t, "vehicle": v, "type": "sumo", "speed_mps": s,
                           "chainage_m": x}) for v, (t, x, s) in vehicles.items()]
    return pd.concat(parts, ignore_index=True)


def _steady(speed, n=1000, x0=0.0):
    t = np.round(np.arange(n) * DT, 6)
    return t, x0 + speed * t, np.full(n, float(speed))


CONFLICTS = pd.DataFrame(
    [  # begin_s, min_ttc_s, max_drac_mps2, pet_s
        (10.0, 0.5, NAN, NAN),   # before the window: not counted, its TTC is not the minimum
        (30.0, 2.0, NAN, NAN),   # TTC
        (40.0, NAN, 4.0, NAN),   # DRAC
        (50.0, 1.2, 3.5, NAN),   # TTC and DRAC (one conflict), SSAM TTC
        (60.0, NAN, NAN, 1.5),   # PET, SSAM PET
        (70.0, NAN, NAN, 4.0),   # SSAM PET only (logged because the device scans up to 5 s)
        (100.0, 1.0, NAN, NAN),  # at the end of the run: outside [start, end)
    ], columns=["begin_s", "min_ttc_s", "max_drac_mps2", "pet_s"])


def test_conflicts_per_vehicle_km_and_hour_by_hand():
    fcd = _fcd({"a": _steady(25.0), "b": _steady(15.0)})  # 0 .. 99.9 s
    w = Window(20.0, 100.0)
    # 80 s on the road at 25 and at 15 m/s: 3.2 km, as SUMO's edge data gives it
    edges = pd.DataFrame({"edge": ["e1", "e2"], "sampled_s": [80.0, 80.0],
                          "speed_mps": [25.0, 15.0]})
    assert vehicle_km(edges) == pytest.approx(3.2)
    counts = conflict_counts(CONFLICTS, w, ConflictThresholds())
    assert counts == {"ttc": 2, "drac": 2, "pet": 1, "any": 4, "ssam_ttc": 1, "ssam_pet": 2}
    assert min_ttc_s(CONFLICTS, w) == 1.2
    empty = pd.DataFrame({"time_s": [], "collider": [], "victim": []})
    trace = pd.DataFrame({"time_s": [], "control": [], "reason": [], "chainage_m": [],
                          "speed_mps": []})
    none = SumoMeasurements(
        e1=pd.DataFrame({"begin_s": [], "end_s": [], "vehicles": []}),
        e3=pd.DataFrame({"begin_s": [], "end_s": [], "vehicles": [], "mean_travel_time_s": [],
                         "mean_time_loss_s": []}), edges=edges,
        trips=pd.DataFrame({"arrival_s": [], "time_loss_s": [], "depart_delay_s": []}),
        occupancy=pd.DataFrame({"time_s": [], "running": [], "waiting": []}))
    m = run_measures(fcd, CONFLICTS, empty, trace, none, SITES, w, ConflictThresholds(), 10)
    assert m["any_conflicts"] == 4
    assert m["any_conflicts_per_1e6_veh_km"] == pytest.approx(4 / 3.2 * 1e6)
    assert m["any_conflicts_per_h"] == pytest.approx(4 / (80 / 3600))
    assert m["ssam_pet_conflicts_per_1e6_veh_km"] == pytest.approx(2 / 3.2 * 1e6)
    assert m["collisions"] == 0 and math.isnan(m["learned_control_share"])
    assert math.isnan(m["tet_s"])  # SUMO's device measures no TET
    assert math.isnan(m["throughput_veh_per_h"]) and m["section_vehicles"] == 0


def test_tet_and_tit_sum_the_conflicts_inside_the_window():
    c = CONFLICTS.assign(tet_s=[9.0, 1.0, 0.0, 2.5, 0.0, 0.0, 7.0],
                         tit_s2=[9.0, 0.5, 0.0, 2.0, 0.0, 0.0, 7.0])
    assert time_exposed(c, Window(20.0, 100.0)) == {"tet_s": 3.5, "tit_s2": 2.5}


def test_thresholds_come_from_the_config():
    strict = ConflictThresholds(ttc_s=1.5, drac_mps2=3.8, pet_s=1.0)
    counts = conflict_counts(CONFLICTS, Window(20.0, 100.0), strict)
    assert (counts["ttc"], counts["drac"], counts["pet"], counts["any"]) == (1, 1, 0, 2)
    with pytest.raises(ValueError, match="positive"):
        ConflictThresholds(ttc_s=0.0)
    with pytest.raises(ValueError, match="warm-up"):
        Window(60.0, 30.0)


def test_detectors_trips_and_occupancy_inside_the_window():
    w = Window(60.0, 180.0)
    e1 = pd.DataFrame({"begin_s": [0.0, 60, 60, 120, 120, 180],
                       "end_s": [60.0, 120, 120, 180, 180, 240],
                       "detector": ["l0", "l0", "l1", "l0", "l1", "l0"],
                       "vehicles": [99.0, 10, 5, 20, 5, 99]})
    # 40 vehicles over both lanes in the two minutes inside the window
    assert throughput_veh_per_h(e1, w) == pytest.approx(40 / (120 / 3600))
    e3 = pd.DataFrame({"begin_s": [60.0, 120.0], "end_s": [120.0, 180.0],
                       "vehicles": [10.0, 30.0], "mean_travel_time_s": [20.0, 24.0],
                       "mean_time_loss_s": [2.0, 6.0]})
    travel = section_travel(e3, SITES, w)
    # weighted by the vehicles that left: (10·20 + 30·24) / 40 = 23 s; free: 400 m / 25 m/s
    assert travel == {"section_vehicles": 40, "mean_travel_time_s": pytest.approx(23.0),
                      "mean_time_loss_s": pytest.approx(5.0),
                      "mean_delay_s": pytest.approx(23.0 - 16.0)}
    trips = pd.DataFrame({"arrival_s": [50.0, 70.0, 100.0, NAN, 190.0],
                          "time_loss_s": [1.0, 4.0, 6.0, 50.0, 1.0],
                          "depart_delay_s": [0.0, 2.0, 0.0, 3.0, 0.0]})
    occupancy = pd.DataFrame({"time_s": [50.0, 60, 100, 140, 179, 180],
                              "running": [80.0, 90, 100, 110, 120, 130],
                              "waiting": [0.0, 0, 2, 4, 6, 9]})
    d = trip_delay(trips, occupancy, w)
    # the trips ending inside: 4 + 2 and 6 + 0 s; the one still driving has no arrival yet
    assert d == {"trips_ended": 2, "trip_delay_s": pytest.approx(6.0),
                 "insertion_backlog_veh": pytest.approx(3.0),
                 "insertion_backlog_at_end_veh": 9.0}
    occ = network_occupancy(occupancy, w)
    # first third [60, 100): 90; last third [140, 180): 110 and 120
    assert occ["running_veh"] == pytest.approx(105.0)
    assert occ["running_drift"] == pytest.approx((115.0 - 90.0) / 105.0)


def test_hard_braking_counts_events_inside_the_hotspot():
    t = np.round(np.arange(200) * DT, 6)
    speed = np.full(200, 20.0)
    speed[50:56] = 20.0 - 0.4 * np.arange(1, 7)       # -4 m/s² for 6 steps: one event
    speed[56:] = speed[55]
    speed[80:84] = speed[79] - 0.4 * np.arange(1, 5)  # a second event, at 8 s and 450 m
    speed[84:] = speed[83]
    x = 300.0 + np.concatenate([[0.0], np.cumsum(speed[1:] * DT)])
    gentle = np.maximum(20.0 - 0.2 * np.arange(200), 0.0)  # -2 m/s²: not hard
    fcd = _fcd({"braker": (t, x, speed), "gentle": (t, np.full(200, 400.0), gentle),
                "outside": (t, np.full(200, 900.0), np.maximum(20 - 0.5 * np.arange(200), 0))})
    d = hotspot_driving(fcd, SITES, Window(0.0, 20.0))
    assert d["hotspot_hard_brakings"] == 2 and d["hotspot_vehicles"] == 2
    assert d["hotspot_hard_brakings_per_1000_veh"] == pytest.approx(1000.0)
    inside = np.concatenate([speed[x < 500.0], gentle])
    assert d["hotspot_speed_std_mps"] == pytest.approx(np.std(inside))
    later = hotspot_driving(fcd, SITES, Window(7.0, 20.0))  # the second event only
    assert later["hotspot_hard_brakings"] == 1


def test_learned_attention_and_control_share():
    beta = np.full((5, 10), 0.1)
    beta[0] = [0, 0, 0, 0, 0, 0, 0, 0.2, 0.3, 0.5]
    trace = pd.DataFrame({
        "time_s": [1.0, 1.0, 2.0, 3.0, 20.0],
        "control": ["learned", "learned", "sumo", "sumo", "sumo"],
        "reason": ["", "speed_limit", "no_leader", "lane_end", "no_leader"],
        "chainage_m": [350.0, 200.0, 350.0, 600.0, 350.0],
        "speed_mps": [10.0, 25.0, 10.0, 12.0, 5.0],
        "attention_entropy": [0.5, 2.0, np.nan, np.nan, np.nan],
        **{f"beta_{j + 1}": beta[:, j] for j in range(10)}})
    d = learned_driving(trace, SITES, Window(0.0, 10.0), 10)
    assert d["hotspot_learned_decisions"] == 1 and d["hotspot_last3_mass"] == pytest.approx(1.0)
    assert d["hotspot_entropy_nats"] == 0.5
    # 4 learned vehicle-steps inside the window, 2 under learned control (an intervention
    # such as the speed limit keeps the step learned); the others by hand-over reason
    assert d["learned_vehicle_steps"] == 4 and d["learned_control_share"] == 0.5
    assert d["handover_no_leader_share"] == 0.25 and d["handover_lane_end_share"] == 0.25
    assert d["handover_warmup_share"] == 0.0
