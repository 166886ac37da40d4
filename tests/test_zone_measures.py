"""Zone-study measures and statistics on tiny hand-made inputs (no SUMO)."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest

from atd3_sumo.envelope import TrainingEnvelope
from atd3_sumo.studies.paired_stats import (
    BETTER,
    NO_DIFFERENCE,
    UNDETERMINED,
    WORSE,
    BootstrapConfig,
    mean_ci,
    paired_difference,
    verdict,
)
from atd3_sumo.studies.zone_measures import (
    ConflictThresholds,
    Sites,
    Window,
    conflict_counts,
    crossing_times_s,
    hotspot_driving,
    learned_driving,
    min_ttc_s,
    run_measures,
    section_travel,
    throughput_veh_per_h,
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
    # 800 steps inside the window at 25 + 15 m/s, 0.1 s each: 3.2 km
    assert vehicle_km(fcd, w, DT) == pytest.approx(3.2)
    counts = conflict_counts(CONFLICTS, w, ConflictThresholds())
    assert counts == {"ttc": 2, "drac": 2, "pet": 1, "any": 4, "ssam_ttc": 1, "ssam_pet": 2}
    assert min_ttc_s(CONFLICTS, w) == 1.2
    empty = pd.DataFrame({"time_s": [], "collider": [], "victim": []})
    trace = pd.DataFrame({"time_s": [], "control": [], "chainage_m": [], "speed_mps": []})
    m = run_measures(fcd, CONFLICTS, empty, trace, SITES, w, ConflictThresholds(), 10, None, DT)
    assert m["any_conflicts"] == 4
    assert m["any_conflicts_per_1e6_veh_km"] == pytest.approx(4 / 3.2 * 1e6)
    assert m["any_conflicts_per_h"] == pytest.approx(4 / (80 / 3600))
    assert m["ssam_pet_conflicts_per_1e6_veh_km"] == pytest.approx(2 / 3.2 * 1e6)
    assert m["collisions"] == 0 and math.isnan(m["envelope_inside_share"])


def test_thresholds_come_from_the_config():
    strict = ConflictThresholds(ttc_s=1.5, drac_mps2=3.8, pet_s=1.0)
    counts = conflict_counts(CONFLICTS, Window(20.0, 100.0), strict)
    assert (counts["ttc"], counts["drac"], counts["pet"], counts["any"]) == (1, 1, 0, 2)
    with pytest.raises(ValueError, match="positive"):
        ConflictThresholds(ttc_s=0.0)
    with pytest.raises(ValueError, match="warm-up"):
        Window(60.0, 30.0)


def test_travel_time_delay_and_throughput():
    ramp_t = np.round(np.arange(300) * DT, 6)
    ramp_x = np.where(ramp_t < 5.0, np.nan, 300.0 + 20.0 * (ramp_t - 5.0))  # joins at 300 m
    fcd = _fcd({"fast": _steady(20.0), "slow": _steady(10.0),
                "ramp": (ramp_t, ramp_x, np.full(300, 20.0))})
    crossing = crossing_times_s(fcd, 500.0)
    assert crossing["fast"] == pytest.approx(25.0) and crossing["slow"] == pytest.approx(50.0)
    assert crossing["ramp"] == pytest.approx(15.0)
    assert "ramp" not in crossing_times_s(fcd, 100.0)  # it never drove the section's start
    w = Window(0.0, 40.0)
    travel = section_travel(fcd, SITES, w)
    # only 'fast' drove 100 -> 500 m and left inside the window: 20 s, 16 s at 25 m/s
    assert travel == {"section_vehicles": 1, "mean_travel_time_s": pytest.approx(20.0),
                      "mean_delay_s": pytest.approx(4.0)}
    assert throughput_veh_per_h(fcd, 500.0, w) == pytest.approx(2 / (40 / 3600))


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


def test_learned_attention_and_training_envelope():
    env = TrainingEnvelope.fit(np.array([[v, dv, g] for v in (5.0, 10.0, 15.0)
                                         for dv in (-1.0, 0.0, 1.0) for g in (10.0, 20.0)]),
                               bound_percentiles=(0.0, 100.0))
    beta = np.full((4, 10), 0.1)
    beta[0] = [0, 0, 0, 0, 0, 0, 0, 0.2, 0.3, 0.5]
    trace = pd.DataFrame({
        "time_s": [1.0, 1.0, 2.0, 3.0], "control": ["learned", "learned", "sumo", "learned"],
        "chainage_m": [350.0, 200.0, 350.0, 600.0], "speed_mps": [10.0, 25.0, 10.0, 12.0],
        "dv_mps": [0.0, 0.0, 0.0, 0.5], "gap_m": [15.0, 15.0, 15.0, 12.0],
        "attention_entropy": [0.5, 2.0, np.nan, 2.3],
        **{f"beta_{j + 1}": beta[:, j] for j in range(10)}})
    d = learned_driving(trace, SITES, Window(0.0, 10.0), 10, env, DT)
    assert d["hotspot_learned_decisions"] == 1 and d["hotspot_last3_mass"] == pytest.approx(1.0)
    assert d["hotspot_entropy_nats"] == 0.5
    assert d["learned_decisions"] == 3
    assert d["envelope_inside_share"] == pytest.approx(2 / 3)  # 25 m/s is outside
    assert d["learned_veh_km"] == pytest.approx((10 + 25 + 12) * DT / 1000)
    assert d["envelope_inside_veh_km"] == pytest.approx((10 + 12) * DT / 1000)


def test_bootstrap_intervals_and_verdicts():
    boot = BootstrapConfig(resamples=2000)
    x = np.array([1.0, 2.0, 3.0, 4.0, 10.0])
    e = mean_ci(x, boot)
    assert e.mean == 4.0 and 1.0 <= e.lo < 4.0 < e.hi <= 10.0 and e.n == 5
    assert mean_ci(x, boot) == e  # a fixed generator: reproducible
    assert mean_ci([2.0, 2.0, np.nan], boot).lo == 2.0  # NaN dropped, no spread
    single = mean_ci([3.0], boot)
    assert single.mean == 3.0 and math.isnan(single.lo)
    # paired: a constant shift is detected whatever the spread between seeds
    ref = np.array([0.0, 100.0, 5.0, 50.0])
    d = paired_difference(ref + 1.0, ref, boot)
    assert (d.mean, d.lo, d.hi) == (1.0, 1.0, 1.0)
    assert verdict(d, lower_is_better=True) == WORSE
    assert verdict(d, lower_is_better=False) == BETTER
    assert verdict(d, lower_is_better=None) == "higher"
    noisy = paired_difference(ref + np.array([1.0, -1.0, 2.0, -2.0]), ref, boot)
    assert verdict(noisy, True) == NO_DIFFERENCE
    assert verdict(mean_ci([1.0], boot), True) == UNDETERMINED
    with pytest.raises(ValueError, match="shape"):
        paired_difference([1.0, 2.0], [1.0], boot)
