"""Car-following conflicts measured from leader pairs (``--ssm-engine following``) against
SUMO's SSM device and a hand calculation, on a road built here: a fast Krauss driver that
brakes late closes on a car standing on the lane."""

from __future__ import annotations

import json
import subprocess
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from atd3_sumo.cli import main
from atd3_sumo.sumo.binaries import sumo_binary
from atd3_sumo.sumo.outputs.following_conflicts import FollowingConflicts
from atd3_sumo.sumo.run.runner import SSMConfig
from tests.sumo_roads import DT_S, build_road, drive_at, start_sumo

pytestmark = pytest.mark.sumo

LEADER_LENGTH_M = 5.0
ROUTES = f"""<routes>
    <vType id="late" carFollowModel="Krauss" sigma="0" tau="1" accel="3" decel="9"
           emergencyDecel="9" minGap="2.5" length="5" maxSpeed="20"/>
    <vType id="parked" length="{LEADER_LENGTH_M:g}" minGap="2.5"/>
    <route id="r" edges="a_b"/>
    <vehicle id="standing" type="parked" route="r" depart="0" departPos="400" departSpeed="0">
        <stop lane="a_b_0" endPos="405" duration="1000"/>
    </vehicle>
    <vehicle id="fast" type="late" route="r" depart="0" departPos="0" departSpeed="20"/>
</routes>"""


@pytest.fixture(scope="module")
def road(tmp_path_factory) -> Path:
    d = tmp_path_factory.mktemp("road")
    (d / "road.nod.xml").write_text('<nodes><node id="a" x="0" y="0"/>'
                                    '<node id="b" x="1000" y="0"/></nodes>')
    (d / "road.edg.xml").write_text('<edges><edge id="a_b" from="a" to="b" numLanes="1" '
                                    'speed="30"/></edges>')
    (d / "road.rou.xml").write_text(ROUTES)
    subprocess.run([sumo_binary("netconvert"), "-n", "road.nod.xml", "-e", "road.edg.xml",
                    "-o", "road.net.xml"], cwd=d, check=True, capture_output=True)
    cfg = d / "road.sumocfg"
    cfg.write_text("""<configuration>
    <input><net-file value="road.net.xml"/><route-files value="road.rou.xml"/></input>
    <time><begin value="0"/><end value="40"/><step-length value="0.1"/></time>
    <processing><collision.mingap-factor value="0"/></processing>
    <output><precision value="6"/></output>
</configuration>""")
    return cfg


def _run(cfg: Path, out: Path, engine: str, policy_path) -> tuple[dict, pd.DataFrame]:
    assert main(["run", str(cfg), "--share", "0", "--policy", str(policy_path),
                 "--ssm-engine", engine, "--out", str(out), "--no-progress"]) == 0
    return (json.loads((out / "summary.json").read_text()),
            pd.read_csv(out / "ssm_conflicts.csv"))


def test_following_conflict_matches_sumo_and_the_hand_calculation(road, tmp_path,
                                                                  policy_path):
    summary, conflicts = _run(road, tmp_path / "following", "following", policy_path)
    sumo_summary, sumo_conflicts = _run(road, tmp_path / "sumo", "sumo", policy_path)
    assert summary["ssm"]["engine"] == "following" and sumo_summary["ssm"]["engine"] == "sumo"
    assert not (tmp_path / "following" / "ssm.xml").exists()  # SUMO's device was off
    assert len(conflicts) == len(sumo_conflicts) == 1
    c = conflicts.iloc[0]
    assert (c.vehicle_a, c.vehicle_b) == ("fast", "standing") and np.isnan(c.pet_s)
    # the same minimum TTC as SUMO's device
    assert c.min_ttc_s == pytest.approx(sumo_conflicts.iloc[0].min_ttc_s, abs=1e-6)
    # and as the FCD gives it: bumper gap / closing speed, smallest over the approach
    fcd = pd.read_parquet(tmp_path / "following" / "fcd.parquet")
    wide = fcd.pivot(index="timestep_time", columns="vehicle_id",
                     values=["vehicle_pos", "vehicle_speed"]).dropna()
    gap = wide["vehicle_pos"]["standing"] - LEADER_LENGTH_M - wide["vehicle_pos"]["fast"]
    closing = wide["vehicle_speed"]["fast"] - wide["vehicle_speed"]["standing"]
    ttc = (gap / closing)[(closing > 0) & (gap <= SSMConfig().range_m)]
    assert c.min_ttc_s == pytest.approx(ttc.min(), rel=1e-4)
    assert c.min_ttc_s < 3.0 and c.max_drac_mps2 == pytest.approx(
        (closing**2 / (2 * gap))[ttc.index].max(), rel=1e-4)
    # TET and TIT (Minderhoud & Bovy 2001) over the same steps; SUMO's device has neither
    exposed = ttc[ttc < 3.0]
    assert c.tet_s == pytest.approx(0.1 * len(exposed), abs=1e-6)
    assert c.tit_s2 == pytest.approx(((3.0 - exposed) * 0.1).sum(), rel=1e-4)
    assert c.encounter_type == sumo_conflicts.iloc[0].encounter_type == "following"
    assert sumo_conflicts[["tet_s", "tit_s2"]].isna().all(axis=None)
    # the encounter: from the first step within range to the end of the run (the fast car
    # stays behind the standing one)
    assert c.begin_s == pytest.approx(ttc.index.min(), abs=0.05)
    assert c.end_s == pytest.approx(fcd["timestep_time"].max(), abs=0.05)
    # PET is not measured from leader pairs: null, not zero
    assert summary["ssm"]["conflicts_by_pet"] is None
    assert summary["ssm"]["ssam"]["pet_at_most_5s_conflicts"] is None
    assert sumo_summary["ssm"]["conflicts_by_pet"] == 0


def test_bad_ssm_engine_is_refused(capsys):
    with pytest.raises(ValueError, match="SSM engine 'x'"):
        SSMConfig(engine="x")
    with pytest.raises(SystemExit):
        main(["run", "ring", "--ssm-engine", "x"])
    assert "invalid choice: 'x'" in capsys.readouterr().err


# --- the meter driven directly through libsumo, on roads built here -------------------

@pytest.fixture(scope="module")
def straight(tmp_path_factory) -> Path:
    return build_road(tmp_path_factory.mktemp("straight"),
                    '<node id="a" x="0" y="0"/><node id="b" x="1000" y="0"/>',
                    '<edge id="a_b" from="a" to="b" numLanes="1" speed="30"/>')


def test_tet_and_tit_of_a_closing_pair_by_hand(straight):
    """A follower at 15 m/s closes on a leader at 10 m/s (0.5 m a step: TTC falls 0.1 s a
    step) until 5.25 m behind, then takes its speed: TET and TIT as Minderhoud & Bovy define
    them."""
    sumo = start_sumo(straight, '<route id="r" edges="a_b"/>'
                  '<vehicle id="lead" type="car" route="r" depart="0" departPos="100.25" '
                  'departSpeed="10"/>'
                  '<vehicle id="follow" type="car" route="r" depart="0" departPos="0" '
                  'departSpeed="15"/>')
    try:
        sumo.simulationStep()
        drive_at(sumo, {"lead": 10.0, "follow": 15.0})
        meter = FollowingConflicts(50.0, 3.0, 3.0, sumo)
        ttc = []
        for _ in range(300):
            sumo.simulationStep()
            meter.step(sumo.simulation.getTime())
            gap = sumo.vehicle.getLanePosition("lead") - 5 - \
                sumo.vehicle.getLanePosition("follow")
            closing = sumo.vehicle.getSpeed("follow") - sumo.vehicle.getSpeed("lead")
            if gap <= 50:
                ttc.append(gap / closing if closing > 0 else np.inf)
            if gap < 5.5:
                sumo.vehicle.setSpeed("follow", 10.0)
        conflicts = meter.close()
    finally:
        sumo.close()
    assert len(conflicts) == 1
    c = conflicts.iloc[0]
    assert (c.vehicle_a, c.vehicle_b, c.encounter_type) == ("follow", "lead", "following")
    exposed = np.array([t for t in ttc if t < 3.0])
    assert c.tet_s == pytest.approx(DT_S * len(exposed), abs=1e-9)
    assert c.tit_s2 == pytest.approx(np.sum(3.0 - exposed) * DT_S, rel=1e-6)
    assert c.min_ttc_s == pytest.approx(min(ttc), rel=1e-6)
    # closed form: gaps 14.75, 14.25, ..., 5.25 m below TTC* = 3 s, TTC 2.95, 2.85, ...,
    # 1.05 s: 20 steps, TET = 2 s, TIT = (0.05 + 0.15 + ... + 1.95) · 0.1 = 2 s²
    assert c.tet_s == pytest.approx(2.0, abs=1e-6)
    assert c.tit_s2 == pytest.approx(2.0, abs=1e-6)


@pytest.mark.parametrize("slow_pos, slow_speed, conflict", [(-25, 10.0, True), (-30, 5.0, False)])
def test_merge_at_a_junction(tmp_path, slow_pos, slow_speed, conflict):
    """Two roads join into one lane, a fast car farther from the merge than a car on the
    other road. Arriving together (both would hold the merge point at once) is a merging
    conflict, TTC = the later arrival; when the fast car clears the point before the other
    gets there, it is none, though by distance it is 'behind' (a projected gap would give
    a TTC near 0)."""
    net = build_road(tmp_path, '<node id="a" x="0" y="0"/><node id="r" x="0" y="-100"/>'
                   '<node id="m" x="200" y="0" type="priority"/><node id="o" x="600" y="0"/>',
                   '<edge id="a_m" from="a" to="m" numLanes="1" speed="30" priority="2"/>'
                   '<edge id="r_m" from="r" to="m" numLanes="1" speed="30" priority="1"/>'
                   '<edge id="m_o" from="m" to="o" numLanes="1" speed="30"/>')
    sumo = start_sumo(net, '<route id="main" edges="a_m m_o"/><route id="ramp" edges="r_m m_o"/>'
                  '<vehicle id="fast" type="car" route="main" depart="0" departPos="-45" '
                  'departSpeed="15"/>'
                  f'<vehicle id="slow" type="car" route="ramp" depart="0" '
                  f'departPos="{slow_pos}" departSpeed="{slow_speed}"/>')
    speeds = {"fast": 15.0, "slow": slow_speed}
    try:
        sumo.simulationStep()
        drive_at(sumo, speeds)
        meter = FollowingConflicts(50.0, 3.0, 3.0, sumo)
        for _ in range(11):
            sumo.simulationStep()
            meter.step(sumo.simulation.getTime())
        # by hand, at the last step: each car's distance to m_o (to the end of its road,
        # then through the junction) and its time to get there and to clear it (5 m long)
        arrive, clear = {}, {}
        for vid, v in speeds.items():
            lane = sumo.vehicle.getLaneID(vid)
            d = sumo.lane.getLength(lane) - sumo.vehicle.getLanePosition(vid) \
                + sumo.lane.getLinks(lane)[0][7]
            arrive[vid], clear[vid] = d / v, (d + 5) / v
        conflicts = meter.close()
    finally:
        sumo.close()
    together = arrive["fast"] < clear["slow"] and arrive["slow"] < clear["fast"]
    assert together == conflict
    pair = conflicts[(conflicts.vehicle_a == "fast") & (conflicts.vehicle_b == "slow")]
    if not conflict:
        assert arrive["fast"] < 3 and pair.empty
        return
    c = pair.iloc[0]
    assert c.encounter_type == "merging" and c.tet_s > 0
    assert c.min_ttc_s == pytest.approx(max(arrive.values()), abs=1e-6)


def test_merge_from_an_acceleration_lane_and_a_lane_change(tmp_path):
    """On a road whose lane 0 ends, a car changes from it in front of a faster one
    (merging); another changes from lane 2 to lane 1 in front of a faster one
    (lane_change). Each pair's TTC at the change is the gap over the closing speed."""
    net = build_road(tmp_path, '<node id="a" x="0" y="0"/><node id="b" x="400" y="0"/>'
                   '<node id="c" x="700" y="0"/>',
                   '<edge id="a_b" from="a" to="b" numLanes="3" speed="30"/>'
                   '<edge id="b_c" from="b" to="c" numLanes="2" speed="30"/>',
                   '<connection from="a_b" to="b_c" fromLane="1" toLane="0"/>'
                   '<connection from="a_b" to="b_c" fromLane="2" toLane="1"/>')
    cars = {"merger": (0, 100, 10), "behind_merger": (1, 85, 15),
            "changer": (2, 300, 10), "behind_changer": (1, 285, 15)}
    sumo = start_sumo(net, '<route id="r" edges="a_b b_c"/>' + "".join(
        f'<vehicle id="{v}" type="car" route="r" depart="0" departLane="{lane}" '
        f'departPos="{pos}" departSpeed="{speed}"/>' for v, (lane, pos, speed) in cars.items()))
    try:
        sumo.simulationStep()
        drive_at(sumo, {v: float(c[2]) for v, c in cars.items()})
        meter = FollowingConflicts(50.0, 3.0, 3.0, sumo)
        for _ in range(3):
            sumo.simulationStep()
            meter.step(sumo.simulation.getTime())
        assert meter.open_encounters == 0  # nobody follows anybody within range yet
        sumo.vehicle.changeLane("merger", 1, 10.0)
        sumo.vehicle.changeLane("changer", 1, 10.0)
        sumo.simulationStep()
        meter.step(sumo.simulation.getTime())
        assert {sumo.vehicle.getLaneIndex(v) for v in cars} == {1}
        at_change = {v: (sumo.vehicle.getLanePosition(v), sumo.vehicle.getSpeed(v))
                     for v in cars}
        for _ in range(5):
            sumo.simulationStep()
            meter.step(sumo.simulation.getTime())
        conflicts = meter.close().set_index(["vehicle_a", "vehicle_b"])
    finally:
        sumo.close()
    for lead, fol, kind in (("merger", "behind_merger", "merging"),
                            ("changer", "behind_changer", "lane_change")):
        c = conflicts.loc[tuple(sorted((lead, fol)))]
        (x_l, v_l), (x_f, v_f) = at_change[lead], at_change[fol]
        assert c.encounter_type == kind
        assert c.min_ttc_s <= (x_l - 5 - x_f) / (v_f - v_l) + 1e-9 < 3


def test_memory_is_kept_only_for_vehicles_on_the_road(straight):
    """A dense flow passes: the meter keeps an encounter per related pair and a few values
    per vehicle on the road, nothing of vehicles gone."""
    sumo = start_sumo(straight, '<route id="r" edges="a_b"/><flow id="f" type="car" route="r" '
                  'begin="0" end="120" vehsPerHour="2400" departSpeed="max"/>')
    try:
        meter = FollowingConflicts(50.0, 3.0, 3.0, sumo)
        most = 0
        while sumo.simulation.getMinExpectedNumber() > 0:
            sumo.simulationStep()
            meter.step(sumo.simulation.getTime())
            n = sumo.vehicle.getIDCount()
            assert meter.vehicles_kept == n and meter.open_encounters < max(n, 1)
            most = max(most, meter.open_encounters)
        assert most > 10  # pairs were followed
        sumo.simulationStep()
        meter.step(sumo.simulation.getTime())
        assert meter.vehicles_kept == meter.open_encounters == 0
    finally:
        sumo.close()
