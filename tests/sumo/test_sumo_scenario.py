"""Scenario files, zone limits, fail-safes and the glance process (no SUMO run needed)."""

from __future__ import annotations

import json
import math
import shutil
import xml.etree.ElementTree as ET
from dataclasses import replace

import numpy as np
import pytest

from atd3_sumo.sumo.control.distraction import GlanceProcess
from atd3_sumo.sumo.control.failsafe import (
    FailSafeConfig,
    apply_failsafes,
    safe_speed_mps,
    stopping_distance_m,
)
from atd3_sumo.sumo.scenario.description import (
    NETWORKS_DIR,
    AdSegment,
    DecelerationZone,
    ScenarioError,
    load_scenario,
    write_demand,
)
from atd3_sumo.sumo.scenario.geometry import Corridor
from atd3_sumo.sumo.scenario.zones import zone_speed_limit_mps


@pytest.mark.parametrize("name", ["highway", "motorway", "ring", "ngsim_replay"])
def test_shipped_scenarios_load(name):
    s = load_scenario(name)
    assert s.net_path.is_file()
    assert (s.directory / f"{name}.sumocfg").is_file()
    assert Corridor.of(s).total_m > 0


@pytest.mark.parametrize("name", ["highway", "motorway"])
def test_merge_scenarios_are_first_class_data(name):
    """The hotspot is the merge, the zone ends 0.3 s before it, the study's zones stay clear
    of the ad."""
    _merge_scenario(name)


def _merge_scenario(name):
    import sumolib

    from atd3_sumo.studies.zone_placement import STUDY_OFFSETS_S

    s = load_scenario(name)
    corridor = Corridor.of(s)
    net = sumolib.net.readNet(str(s.net_path))
    # the lane that ends where its road goes on, read from the network's connections: the
    # merge's acceleration lane
    ending = {lane.getID() for e in net.getEdges() if e.getOutgoing()
              for lane in e.getLanes() if not lane.getOutgoing()}
    assert len(ending) == 1 and corridor.dead_end_lanes == ending
    # the hotspot is the merge: it spans the acceleration lane's edge
    merge = net.getLane(ending.pop()).getEdge().getID()
    assert s.hotspot.position_m == pytest.approx(corridor.edge_start_m[merge], abs=0.5)
    assert s.hotspot.length_m == pytest.approx(corridor.edge_length_m[merge], abs=0.5)
    # the zone ends the paper's "0.3-second-drive distance" at zone speed before the hotspot
    z = s.zones[0]
    assert s.hotspot.position_m - z.end_m == pytest.approx(0.3 * z.speed_mps, abs=0.01)
    # ... and every placement of the zone study stays clear of the ad
    assert z.end_m - max(STUDY_OFFSETS_S) * z.speed_mps - z.length_m > s.ad_segments[0].end_m
    return s, net, z


def test_highway_lies_in_ngsims_regime(policy):
    s, net, z = _merge_scenario("highway")
    # NGSIM's regime: no lane lets a learned driver (who keeps to the limit) leave the
    # speed range it was trained on, and the zone speed lies inside it too
    top = policy.envelope.high[0]
    assert max(lane.getSpeed() for e in net.getEdges() for lane in e.getLanes()) <= top
    assert policy.envelope.low[0] < z.speed_mps < top


def _flow_rates(path):
    return {f.get("id"): float(f.get("vehsPerHour"))
            for f in ET.parse(path).getroot().iter("flow")}


def test_demand_scale_scales_every_flow(tmp_path):
    s = load_scenario("highway")
    assert s.demand_scale == 1.0
    base = _flow_rates(write_demand(s, 0.2, tmp_path / "a.rou.xml", 60.0))
    assert base == {f.id: f.vehs_per_hour for f in s.flows}
    scaled = _flow_rates(write_demand(replace(s, demand_scale=1.2), 0.2, tmp_path / "b.rou.xml",
                                      60.0))
    assert scaled == {k: pytest.approx(1.2 * v) for k, v in base.items()}
    ring = load_scenario("ring")  # placed vehicles are a count, not a flow: unscaled
    lengths = Corridor.of(ring).edge_length_m
    placed = [ET.parse(write_demand(replace(ring, demand_scale=k), 1.0, tmp_path / f"r{k}.xml",
                                    60.0, lengths)).getroot().findall("vehicle")
              for k in (1.0, 2.0)]
    assert len(placed[0]) == len(placed[1]) == ring.initial_vehicles[0].count
    for bad in (0.0, -1.0, math.nan, math.inf):
        with pytest.raises(ScenarioError, match="demand_scale"):
            replace(s, demand_scale=bad)


def _copy(tmp_path, edit):
    d = tmp_path / "hw"
    shutil.copytree(NETWORKS_DIR / "highway", d)
    raw = json.loads((d / "scenario.json").read_text())
    edit(raw)
    (d / "scenario.json").write_text(json.dumps(raw))
    return d


@pytest.mark.parametrize("edit, message", [
    (lambda r: r.update(zonez=[]), "unknown keys"),
    (lambda r: r.update(learned_share=1.5), "outside"),
    (lambda r: r["zones"][0].update(speed_mps=-1), "positive"),
    (lambda r: r["flows"][0].update(route="nowhere"), "unknown route"),
    (lambda r: r.update(network="missing.net.xml"), "build it"),
    (lambda r: r["ad_segments"][0].update(glance_rate=2), "unknown keys"),
    (lambda r: r.update(demand_scale=0), "demand_scale"),
    (lambda r: r.update(policy=3), "policy must be a path"),
])
def test_bad_scenarios_are_refused(tmp_path, edit, message):
    with pytest.raises(ScenarioError, match=message):
        load_scenario(_copy(tmp_path, edit))


def test_a_scenario_names_its_policy_relative_to_its_folder(tmp_path):
    from atd3_sumo.shipped import POLICY_PATH

    motorway = POLICY_PATH.with_name("atd3_ngsim_openacc.pt")
    # no shipped scenario needs a file of its own: every one takes the default
    assert all(load_scenario(name).policy_path is None
               for name in ("highway", "motorway", "ring", "ngsim_replay"))
    shutil.copy(motorway, tmp_path / "mine.pt")
    d = _copy(tmp_path, lambda r: r.update(policy="../mine.pt"))
    assert load_scenario(d).policy_path == (tmp_path / "mine.pt").resolve()
    # a copied folder whose policy is not beside it still loads: --policy may stand in
    (tmp_path / "mine.pt").unlink()
    assert not load_scenario(d).policy_path.exists()


def test_bad_json_and_unknown_name(tmp_path):
    (tmp_path / "scenario.json").write_text("{not json")
    with pytest.raises(ScenarioError, match="not valid JSON"):
        load_scenario(tmp_path)
    with pytest.raises(ScenarioError, match="shipped scenarios"):
        load_scenario("no_such_scenario")


def test_zone_limit_has_a_braking_envelope():
    z = DecelerationZone(start_m=1000, length_m=200, speed_mps=20, approach_decel_mps2=1.5)
    assert zone_speed_limit_mps([z], 1100) == 20
    assert math.isinf(zone_speed_limit_mps([z], 1200))  # downstream
    assert math.isinf(zone_speed_limit_mps([z], math.nan))  # off the main line
    assert zone_speed_limit_mps([z], 900) == pytest.approx(math.sqrt(400 + 2 * 1.5 * 100))


def test_failsafes_name_their_reason():
    cfg = FailSafeConfig()
    applied, reason = apply_failsafes(
        accel_mps2=[1.0, 2.0, 1.0, 0.5, -3.0],
        speed_mps=[20.0, 27.7, 20.0, 20.0, 0.1],
        gap_m=[50.0, 80.0, 80.0, 1.0, 10.0],
        leader_speed_mps=[20.0, 27.7, 20.0, 5.0, 0.0],
        lane_limit_mps=[30.0, 27.78, 30.0, 30.0, 30.0],
        zone_limit_mps=[np.inf, np.inf, 19.0, np.inf, np.inf],
        dt_s=0.1, cfg=cfg)
    assert list(reason) == ["", "speed_limit", "zone_limit", "safe_speed", ""]
    assert applied[0] == 1.0
    assert 27.7 + applied[1] * 0.1 == pytest.approx(27.78)
    assert applied[2] == -cfg.limit_decel_mps2  # a limit never asks for emergency braking
    assert applied[3] == -cfg.emergency_decel_mps2
    assert applied[4] == pytest.approx(-1.0)  # no reversing, not an intervention


def test_a_weaker_vehicle_brakes_within_its_own_emergency_decel():
    cfg = FailSafeConfig(emergency_decel_mps2=7.5, safe_gap_m=0.5)
    # by hand, Euler: the leader at 10 m/s braking at 7.5 covers 0.1·(13·10 - 0.75·91) =
    # 6.175 m; v'²/(2·5) + v'·0.05 + 5·0.01/8 = (20.5 - 0.5) + 6.175
    v = (-0.5 + math.sqrt(0.25 + 40 * (26.175 - 0.00625))) / 2
    assert safe_speed_mps(20.5, 16.0, 10.0, 0.1, 7.5, 5.0, 0.5) == pytest.approx(v)  # 15.93
    # ballistic: the leader covers 10²/15 m, the step (16 + v')/2·0.1
    v = (-0.5 + math.sqrt(0.25 + 40 * (20 + 100 / 15 - 0.8))) / 2
    assert safe_speed_mps(20.5, 16.0, 10.0, 0.1, 7.5, 5.0, 0.5, ballistic=True) == \
        pytest.approx(v)
    applied, reason = apply_failsafes([0.0, 0.0], [20.0, 20.0], [1.0, 1.0], [0.0, 0.0],
                                      [30.0, 30.0], [np.inf, np.inf], 0.1, cfg,
                                      emergency_decel_mps2=[5.0, 9.0])
    assert list(reason) == ["safe_speed", "safe_speed"]
    assert list(applied) == [-5.0, -7.5]


def test_stopping_distances_by_hand():
    # Euler: 0.1·(1.0 + 0.25) for v = 1, b = 2.5 (speeds 0.75, 0.5, 0.25, 0)
    assert stopping_distance_m(1.0, 2.5, 0.1, ballistic=False) == pytest.approx(0.15)
    assert stopping_distance_m(1.0, 2.5, 0.1, ballistic=True) == pytest.approx(0.2)
    assert stopping_distance_m(0.0, 7.5, 0.1, ballistic=False) == 0.0


@pytest.mark.parametrize("ballistic", [False, True])
@pytest.mark.parametrize("leader_brakes_mps2", [4.5, 7.5])
def test_the_collision_gap_holds_whatever_the_leader_does(ballistic, leader_brakes_mps2):
    """A follower (decel 4.5 m/s²) that always asks for full throttle, bounded by the
    fail-safes, never closes below SUMO's collision gap (2.5 m) while the leader brakes at
    most at its own decel (4.5 m/s², what SUMO's models assume), and never below the plain
    safe speed's 0.5 m when it brakes at 7.5 m/s²: whether the leader cruises, accelerates,
    slows, or brakes fully after 0-3 s, from every start from which that is possible
    (speeds 0-30 m/s, gaps 2.5-80 m), each step integrated by SUMO's update in force."""
    cfg, dt, decel, floor = FailSafeConfig(), 0.1, 4.5, 2.5
    grid = np.array(np.meshgrid(np.linspace(0, 30, 11), np.linspace(0, 30, 11),
                                [2.5, 2.6, 3.0, 5.0, 10.0, 20.0, 80.0], [0, 1, 5, 30],
                                [0.0, 1.5, -2.0, 3.0])).reshape(5, -1)
    v, vl, gap, brake_at, lead_accel = grid
    possible = v <= safe_speed_mps(gap, v, vl, dt, decel, decel,
                                   floor + cfg.collision_margin_m, ballistic)
    v, vl, gap, brake_at, lead_accel = (a[possible] for a in grid)
    n, inf = len(v), np.full(len(v), np.inf)
    rule = (np.full(n, floor), np.full(n, decel), np.full(n, decel))
    worst, b = np.inf, leader_brakes_mps2
    for k in range(300):
        a, _ = apply_failsafes(np.full(n, 3.0), v, gap, vl, inf, inf, dt, cfg,
                               collision=rule, ballistic=ballistic)
        v2 = v + a * dt
        al = np.where(k >= brake_at, -b, lead_accel)
        vl2 = np.maximum(vl + al * dt, 0.0)
        if ballistic:  # a leader stopping within the step covers v²/(2b)
            lead = np.where(vl + al * dt < 0, vl * vl / (2 * b), (vl + vl2) / 2 * dt)
            gap = gap + lead - (v + v2) / 2 * dt
        else:
            gap = gap + (vl2 - v2) * dt
        v, vl = v2, vl2
        worst = min(worst, float(gap.min()))
    assert n > 1000 and worst >= (floor if b == decel else cfg.safe_gap_m)


def test_the_collision_gap_is_its_own_intervention():
    """A follower creeping at 0.5 m/s 2.55 m behind a standing car: the plain safe speed
    (0.5 m) lets it speed up, SUMO's collision gap (minGap 2.5 m) does not: that change is
    'collision_gap'; a gap of 0 (physical contact counts) adds no rule."""
    cfg = FailSafeConfig()
    args = ([1.0, 1.0], [0.5, 0.5], [2.55, 2.55], [0.0, 0.0], [30.0, 30.0], [np.inf, np.inf],
            0.1, cfg)
    applied, reason = apply_failsafes(*args, collision=([0.0, 2.5], [4.5, 4.5], [4.5, 4.5]))
    assert list(reason) == ["", "collision_gap"]
    assert applied[0] == 1.0 and applied[1] < 0
    # closer than the plain safe speed allows too: named safe_speed, as before
    applied, reason = apply_failsafes([0.5], [3.0], [0.6], [0.0], [30.0], [np.inf], 0.1, cfg,
                                      collision=([2.5], [4.5], [4.5]))
    assert list(reason) == ["safe_speed"]


def test_glances_match_the_literature_defaults():
    """A full passage draws glances_per_passage glances of mean glance_mean_s (Beijer 2004)."""
    ad = AdSegment(start_m=0, length_m=300)
    proc = GlanceProcess([ad], dt_s=0.1, seed=7)
    steps_glancing, speed = 0, 25.0
    for vid in range(2000):
        x = 0.0
        while x < ad.end_m:
            steps_glancing += proc.update(str(vid), x, 0, speed)
            x += speed * 0.1
    per_passage = proc.glances_started / 2000
    assert per_passage == pytest.approx(ad.glances_per_passage, rel=0.1)
    # durations round up to whole steps (+0.05 s on average); glances cut by the segment end
    # do not count fully, so the measured mean sits a little under mean + 0.05 s
    mean_s = steps_glancing * 0.1 / proc.glances_started
    assert 0.45 < mean_s < ad.glance_mean_s + 0.1


def test_motorway_lies_in_the_default_policys_regime(policy):
    """The motorway's limit (120 km/h) and zone speed lie inside the envelope of the default
    (trained on NGSIM + OpenACC), and beyond the NGSIM-only alternative's."""
    from atd3_sumo.policy_file import load_policy
    from atd3_sumo.shipped import POLICY_PATH

    s, net, z = _merge_scenario("motorway")
    ngsim = load_policy(POLICY_PATH.with_name("atd3_ngsim.pt"))
    top = max(lane.getSpeed() for e in net.getEdges() for lane in e.getLanes())
    assert top <= policy.envelope.high[0] and policy.envelope.low[0] < z.speed_mps < top
    assert ngsim.envelope.high[0] < z.speed_mps
