"""Learned drivers at signals, junctions and merges, on networks built here with netconvert,
against SUMO's documented semantics (getNextTLS, getNextLinks, getLeader's link leaders,
speed modes); and the user's own files and loop: arrivals anywhere on the route, a
rerouted vehicle, a truck's vType, Euler integration, a gzipped route file, a
configuration named .cfg, the LearnedDrivers API created mid-run, stepped every few SUMO
steps, read mid-run and closed."""

from __future__ import annotations

import gzip
import json
import math
import subprocess
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from atd3_sumo.cli import main
from atd3_sumo.sumo.binaries import sumo_binary
from atd3_sumo.sumo.control.failsafe import FailSafeConfig, apply_failsafes, can_keep_gap
from atd3_sumo.sumo.control.right_of_way import (
    STOP_LINE_PREFIX,
    SignalEntries,
    brake_gap_m,
    stops_at_signal,
    yield_reach_m,
)
from atd3_sumo.sumo.run.runner import RunConfig, run_sumocfg

NETWORKS = {
    # one signal on a straight road: 25 s green, 4 s yellow, 30 s red
    "signal": ("""<nodes><node id="a" x="0" y="0"/><node id="t" x="400" y="0"
                  type="traffic_light"/><node id="b" x="800" y="0"/></nodes>""",
               """<edges><edge id="a_t" from="a" to="t" speed="13.9"/>
                  <edge id="t_b" from="t" to="b" speed="13.9"/></edges>"""),
    # a priority crossing: major road w-e, minor road s-n
    "cross": ("""<nodes><node id="w" x="0" y="0"/><node id="c" x="300" y="0" type="priority"/>
                 <node id="e" x="600" y="0"/><node id="s" x="300" y="-300"/>
                 <node id="n" x="300" y="300"/></nodes>""",
              """<edges><edge id="w_c" from="w" to="c" priority="2" speed="13.9"/>
                 <edge id="c_e" from="c" to="e" priority="2" speed="13.9"/>
                 <edge id="s_c" from="s" to="c" priority="1" speed="13.9"/>
                 <edge id="c_n" from="c" to="n" priority="1" speed="13.9"/></edges>"""),
    # two roads merge into one lane: two internal lanes converge
    "merge": ("""<nodes><node id="a" x="0" y="0"/><node id="r" x="0" y="-200"/>
                 <node id="m" x="300" y="0" type="priority"/><node id="e" x="800" y="0"/>
                 </nodes>""",
              """<edges><edge id="a_m" from="a" to="m" priority="2" speed="13.9"/>
                 <edge id="r_m" from="r" to="m" priority="1" speed="13.9"/>
                 <edge id="m_e" from="m" to="e" priority="2" speed="13.9"/></edges>"""),
}
TWO_LANES = ("""<nodes><node id="a" x="0" y="0"/><node id="b" x="300" y="0"/></nodes>""",
             """<edges><edge id="ab" from="a" to="b" numLanes="2" speed="13.9"/></edges>""")
LANE_DROP = ("""<nodes><node id="a" x="0" y="0"/><node id="d" x="600" y="0"/>
                <node id="e" x="1000" y="0"/></nodes>""",
             """<edges><edge id="a_d" from="a" to="d" numLanes="2" speed="13.9"/>
                <edge id="d_e" from="d" to="e" numLanes="1" speed="13.9"/></edges>""",
             """<connections><connection from="a_d" to="d_e" fromLane="1" toLane="0"/>
                </connections>""")
"""Two lanes into one: a_d's lane 0 has no continuation (a lane that drops)."""
ROUNDABOUT_R_M = 25.0
TLS = """<additional><tlLogic id="t" type="static" programID="cycle" offset="0">
    <phase duration="25" state="G"/><phase duration="4" state="y"/><phase duration="30" state="r"/>
</tlLogic></additional>"""
CAR = ('<vType id="car" accel="2.6" decel="4.5" emergencyDecel="9" sigma="0.5" '
       'length="5" minGap="2.5"/>')


def _roundabout() -> tuple[str, str]:
    """Four arms around a one-lane roundabout of radius ROUNDABOUT_R_M."""
    ring = [(f"k{i}", ROUNDABOUT_R_M * math.cos(math.pi / 2 * i),
             ROUNDABOUT_R_M * math.sin(math.pi / 2 * i)) for i in range(4)]
    arms = [(f"o{i}", 250 * math.cos(math.pi / 2 * i), 250 * math.sin(math.pi / 2 * i))
            for i in range(4)]
    nodes = "".join(f'<node id="{n}" x="{x:.2f}" y="{y:.2f}" type="priority"/>'
                    for n, x, y in ring) + "".join(f'<node id="{n}" x="{x:.2f}" y="{y:.2f}"/>'
                                                   for n, x, y in arms)
    edges = "".join(f'<edge id="r{i}" from="k{i}" to="k{(i + 1) % 4}" priority="3" speed="8"/>'
                    f'<edge id="in{i}" from="o{i}" to="k{i}" priority="2" speed="13.9"/>'
                    f'<edge id="out{i}" from="k{i}" to="o{i}" priority="2" speed="13.9"/>'
                    for i in range(4))
    return (f"<nodes>{nodes}</nodes>",
            f'<edges>{edges}<roundabout nodes="k0 k1 k2 k3" edges="r0 r1 r2 r3"/></edges>')


def _build(folder: Path, name: str, nodes: str, edges: str, connections: str = "") -> Path:
    (folder / f"{name}.nod.xml").write_text(nodes)
    (folder / f"{name}.edg.xml").write_text(edges)
    given = []
    if connections:
        (folder / f"{name}.con.xml").write_text(connections)
        given = ["-x", f"{name}.con.xml"]
    subprocess.run([sumo_binary("netconvert"), "-n", f"{name}.nod.xml", "-e",
                    f"{name}.edg.xml", *given, "-o", f"{name}.net.xml",
                    "--no-turnarounds", "true"], cwd=folder, check=True, capture_output=True)
    return folder / f"{name}.net.xml"


CONTACT_ONLY = ('<collision.mingap-factor value="0"/><collision.check-junctions value="true"/>'
                '<time-to-teleport value="-1"/>')
"""Collision settings of most tests here: physical contact, junctions checked, no jam
teleports."""


def _config(folder: Path, name: str, routes: str, net: str | None = None, end_s: float = 300,
            ballistic: bool = True, additional: str = "", cfg_name: str | None = None,
            route_file: str | None = None, collision: str = CONTACT_ONLY) -> Path:
    """A configuration of network ``net`` (default ``name``) with the routes given;
    ``collision``: its collision options ('' : SUMO's defaults)."""
    route_file = route_file or f"{name}.rou.xml"
    if route_file.endswith(".gz"):
        with gzip.open(folder / route_file, "wt") as f:
            f.write(routes)
    else:
        (folder / route_file).write_text(routes)
    add = f'<additional-files value="{additional}"/>' if additional else ""
    step = '<step-method.ballistic value="true"/>' if ballistic else ""
    cfg = folder / (cfg_name or f"{name}.sumocfg")
    cfg.write_text(f"""<configuration>
    <input><net-file value="{net or name}.net.xml"/><route-files value="{route_file}"/>{add}
    </input>
    <time><begin value="0"/><end value="{end_s}"/><step-length value="0.1"/></time>
    <processing>{step}{collision}</processing>
</configuration>""")
    return cfg


@pytest.fixture(scope="module")
def nets(tmp_path_factory) -> Path:
    """The folder with every network built."""
    d = tmp_path_factory.mktemp("junctions")
    for name, (nodes, edges) in NETWORKS.items():
        _build(d, name, nodes, edges)
    _build(d, "roundabout", *_roundabout())
    _build(d, "lane_drop", *LANE_DROP)
    _build(d, "two_lanes", *TWO_LANES)
    (d / "signal.add.xml").write_text(TLS)
    return d


def _run(cfg: Path, out: Path, share=None, **kw) -> tuple[dict, pd.DataFrame]:
    summary = run_sumocfg(cfg, _policy(), out, RunConfig(seed=1, share=share, progress=False,
                                                         **kw), **_vtypes(share))
    return summary, pd.read_parquet(out / "traces.parquet")


def _policy():
    from atd3_sumo.policy_file import load_policy
    from atd3_sumo.shipped import POLICY_PATH

    return load_policy(POLICY_PATH)


def _vtypes(share) -> dict:
    return {} if share is not None else {"vtypes": ("learned",)}


def _control_share(summary: dict) -> float:
    return summary["learned_control_steps"] / summary["learned_vehicle_steps"]


# -- the rules, by hand ------------------------------------------------------------------

def test_signal_rule_by_hand():
    # 10 m/s: 10²/(2·4.5) = 11.1 m at decel, 100/18 = 5.6 m at emergencyDecel 9
    assert brake_gap_m(10.0, 4.5) == pytest.approx(100 / 9)
    state = np.array(list("ryyGuYry"))
    dist = np.array([6.0, 12.0, 11.0, 1.0, 6.0, 30.0, 5.0, 6.0])
    stopping = np.array([False] * 7 + [True])
    stop = stops_at_signal(state, dist, np.full(8, 10.0), np.full(8, 4.5), np.full(8, 9.0),
                           stopping)
    # red: stops while it can at 9 m/s²; yellow only where 4.5 m/s² suffices, unless the
    # driver has begun to stop for it (then while 9 m/s² suffices); green never
    assert stop.tolist() == [True, True, False, False, True, True, False, True]
    assert yield_reach_m(10.0, 4.5, 2.0, 5.0) == pytest.approx(100 / 9 + 20 + 5)


def test_signal_entries_count_passages_at_the_state_in_force():
    entries, states = SignalEntries(), {("t", 0): "r", ("t", 1): "G"}
    state_of = lambda tl, i: states[(tl, i)]  # noqa: E731
    assert not entries.update("a", ("t", 0, 0.5, "r"), 1.4, state_of)
    # the next signal changed while the line was within reach: passed, on red
    assert entries.update("a", None, 1.4, state_of)
    assert entries.on_red == [("a", "t", 0)] and entries.passed == 1
    # a change 30 m before the line is a lane change, not a passage
    entries.update("b", ("t", 1, 30.0, "G"), 1.4, state_of)
    assert not entries.update("b", ("t", 0, 29.0, "r"), 1.4, state_of)
    assert entries.passed == 1
    entries.update("b", ("t", 0, 0.4, "r"), 1.4, state_of)
    states[("t", 0)] = "G"
    assert not entries.update("b", None, 1.4, state_of) and entries.passed == 2
    # standing 0.14 m short of the line on red, then a lane change to its neighbour (another
    # link of the same signal, the line as near): no passage (ingolstadt7 showed one)
    states[("t", 0)] = states[("t", 1)] = "r"
    entries.update("c", ("t", 0, 0.14, "r"), 0.51, state_of)
    assert not entries.update("c", ("t", 1, 0.14, "r"), 0.51, state_of)
    assert entries.passed == 2 and len(entries.on_red) == 1
    # from the line onto the next signal's approach: a passage, on red
    assert entries.update("c", ("u", 0, 80.0, "G"), 0.51, state_of)
    assert entries.passed == 3 and entries.on_red[-1] == ("c", "t", 1)


def test_vehicle_limits_bound_the_command_by_hand():
    cfg = FailSafeConfig()
    inf = np.full(3, np.inf)
    applied, why = apply_failsafes(np.array([2.0, -8.0, 0.5]), np.full(3, 10.0), inf,
                                   np.full(3, 10.0), inf, inf, 0.1, cfg,
                                   emergency_decel_mps2=np.full(3, 6.0),
                                   max_accel_mps2=np.full(3, 1.0))
    # a truck (accel 1, emergencyDecel 6) cannot do 2 m/s² nor brake at 8
    assert applied.tolist() == [1.0, -6.0, 0.5]
    assert why.tolist() == ["vehicle_limit", "vehicle_limit", ""]


def test_no_command_keeps_a_gap_nearer_than_one_ballistic_step_by_hand():
    # cologne1's case: 3 mm beyond the collision gap (minGap 1.5 m) at 0.16 m/s behind a
    # standing car; a stop at the step's end still covers 0.16 * 0.1 / 2 = 8 mm
    gap = np.array([1.503, 1.503, 1.52, 1.503])
    v = np.array([0.165, 0.165, 0.165, 0.05])
    keep = can_keep_gap(gap, v, np.zeros(4), 0.1, np.full(4, 4.5), 1.5, ballistic=True)
    assert keep.tolist() == [False, False, True, True]
    # a leader still moving leaves its stopping distance, 0.5² / 9 = 28 mm
    assert can_keep_gap(1.503, 0.165, 0.5, 0.1, 4.5, 1.5, ballistic=True)
    # under Euler's update a stop at the step's end covers nothing
    assert can_keep_gap(gap, v, np.zeros(4), 0.1, np.full(4, 4.5), 1.5, ballistic=False).all()


# -- real SUMO runs on the networks built here -------------------------------------------

def _flow(fid: str, vtype: str, edges: str, vehs_per_hour: float, end_s: float,
          depart_speed: str | None = "max", extra: str = "", inside: str = "") -> str:
    """One <flow> from t = 0 to ``end_s`` over the route ``edges``."""
    speed = "" if depart_speed is None else f' departSpeed="{depart_speed}"'
    return (f'<flow id="{fid}" type="{vtype}" begin="0" end="{end_s}" '
            f'vehsPerHour="{vehs_per_hour}"{speed}{extra}><route edges="{edges}"/>{inside}'
            "</flow>")


def _learned_routes(flows: str, learned_type: str = "") -> str:
    learned = learned_type or CAR.replace('id="car"', 'id="learned"')
    return f"<routes>{CAR}{learned}{flows}</routes>"


@pytest.mark.sumo
def test_cycling_signal_every_learned_driver_stops_for_red(nets, tmp_path):
    routes = _learned_routes(
        _flow("f", "learned", "a_t t_b", 1400, 300),
        CAR.replace('id="car"', 'id="learned" speedFactor="0.9" speedDev="0"'))
    cfg = _config(nets, "signal", routes, additional="signal.add.xml")
    summary, trace = _run(cfg, tmp_path / "s")
    assert summary["signals"]["red_entries"] == 0
    assert summary["signals"]["stop_lines_passed"] >= 30  # 5 cycles
    assert summary["collisions"] == 0 and _control_share(summary) >= 0.5
    # the stop line was a standing leader, under learned control, at the lane's end
    line = trace[trace["leader"].str.startswith(STOP_LINE_PREFIX) & (trace["edge"] == "a_t")]
    assert (line["control"] == "learned").sum() > 100
    lane_length = (line["gap_m"] + line["position_m"]).to_numpy()  # a_t's, short of the node
    assert np.ptp(lane_length) < 1e-6 and 380 < lane_length[0] <= 400
    np.testing.assert_allclose(line["dv_mps"], -line["speed_mps"])
    # queued at red: some drivers stand still just before the line
    assert (line["speed_mps"] < 0.1).sum() > 50 and line["gap_m"].min() >= 0.0
    # the allowed speed is the limit times the driver's speed factor (0.9), not the limit
    learned = trace[trace["control"] == "learned"]
    assert learned["speed_mps"].max() <= 0.9 * 13.9 + 1e-6
    assert summary["interventions_vehicle_steps"]["speed_limit"] > 0


COLLISION_CASES = {
    # SUMO's defaults: Krauss' factor 1, a gap below minGap (2.5 m) is a collision
    "sumo_defaults": ("", "", 2.5),
    # the vType's own collisionMinGapFactor, high enough that the floor acts (the default
    # driver keeps more than 0.8 x 2.5 m behind a car on its own: 0.8 would test nothing)
    "vtype_factor": ("", ' collisionMinGapFactor="0.95"', 2.375),
    # the configuration's option, over every vType's own
    "option_factor": ('<collision.mingap-factor value="0.9"/>',
                      ' collisionMinGapFactor="0.2"', 2.25),
}


@pytest.mark.sumo
@pytest.mark.parametrize("case", sorted(COLLISION_CASES))
def test_learned_drivers_keep_sumos_collision_rule_at_a_queue_tail(nets, tmp_path, case):
    """Every vehicle learned, queueing at a cycling signal, under the configuration's own
    collision rule: no collision, no teleport; every gap behind a vehicle at least the rule's
    (minGap times its factor), and the floor named where it acted."""
    option, attribute, gap_m = COLLISION_CASES[case]
    learned = CAR.replace('id="car"', f'id="learned" speedFactor="0.9"{attribute}')
    cfg = _config(nets, "signal", _learned_routes(_flow("f", "learned", "a_t t_b", 1400, 300),
                                                  learned),
                  additional="signal.add.xml", collision=option,
                  cfg_name=f"signal_{case}.sumocfg", route_file=f"signal_{case}.rou.xml")
    summary, trace = _run(cfg, tmp_path / case)
    assert summary["collisions"] == 0 and summary["faults"]["teleports"] == 0
    assert summary["collision_definition"]["vtype_factors"]["learned"] == \
        pytest.approx(gap_m / 2.5)
    behind_cars = _learned_behind_cars(trace)
    assert len(behind_cars) > 1000 and behind_cars["gap_m"].min() >= gap_m
    assert summary["interventions_vehicle_steps"]["collision_gap"] > 0
    assert summary["signals"]["red_entries"] == 0 and _control_share(summary) >= 0.5


CUT_IN_SPEED_MPS, CUT_IN_EXCESS_M = 0.3, 0.012
"""The follower's speed and the cut-in's gap beyond the collision gap (minGap 2.5 m): a
commanded stop still covers 0.3 * 0.1 / 2 = 15 mm under the ballistic update, while SUMO's
Krauss can stop within 12 mm (0.3² / (2 * 0.012) = 3.75 m/s², within its decel of 4.5)."""


@pytest.mark.sumo
@pytest.mark.parametrize("case", ["ballistic", "euler", "ballistic_without_the_rule"])
def test_a_cut_in_at_the_collision_gap_is_sumos_where_no_command_keeps_it(nets, tmp_path,
                                                                         monkeypatch, case):
    """A standing car changes lanes (TraCI changeLane, lane-change mode 0: regardless of
    others) in front of a learned follower at 0.3 m/s, 12 mm beyond SUMO's collision gap.
    Under the ballistic update no commanded speed keeps that gap, so the controller leaves
    the step to SUMO (``too_close``) and SUMO stops the follower short of it. Without that
    rule (``can_keep_gap`` always true) the learned command collides there. Under Euler's
    update a stop at the step's end covers nothing: the learned driver keeps the gap."""
    import libsumo

    from atd3_sumo.sumo.control import controller
    from atd3_sumo.sumo.control.learned_drivers import LearnedDrivers

    ballistic, rule = case != "euler", case != "ballistic_without_the_rule"
    if not rule:
        monkeypatch.setattr(controller, "can_keep_gap",
                            lambda gap, *args, **kwargs: np.ones(np.shape(gap), bool))

    v, start_m, gap_m = CUT_IN_SPEED_MPS, 20.0, 2.5 + CUT_IN_EXCESS_M
    # the cut-in lands when the follower's front reaches front_m, 10 s after it departs at v
    # from start_m; the standing car's back is then gap_m ahead (cars 5 m long)
    front_m = start_m + v * 10.0
    slow = CAR.replace('sigma="0.5"', 'sigma="0"')  # no dawdling: exact positions
    vtypes = (slow + slow.replace('id="car"', f'id="learned" maxSpeed="{v}"')
              + slow.replace('id="car"', 'id="lead" maxSpeed="3"'))
    vehicles = [("f", "learned", 0, start_m, v), ("l", "lead", 0, start_m + 30, 3.0),
                ("c", "car", 1, front_m + gap_m + 5, 0.0)]
    routes = (f'<routes>{vtypes}<route id="r" edges="ab"/>' + "".join(
        f'<vehicle id="{i}" type="{t}" route="r" depart="0" departLane="{lane}" '
        f'departPos="{x}" departSpeed="{speed}"/>' for i, t, lane, x, speed in vehicles)
        + "</routes>")
    cfg = _config(nets, "two_lanes", routes, end_s=20, ballistic=ballistic, collision="",
                  cfg_name=f"cut_in_{case}.sumocfg", route_file=f"cut_in_{case}.rou.xml")
    libsumo.start(["sumo", "-c", str(cfg), "--no-step-log", "true"])
    try:
        drivers = LearnedDrivers(_policy(), vtypes=["learned"], seed=0)
        cut_s = None
        while libsumo.simulation.getTime() < 14.0 - 1e-9:
            on_road = libsumo.vehicle.getIDList()
            if "c" in on_road:
                libsumo.vehicle.setSpeed("c", 0.0)
                libsumo.vehicle.setLaneChangeMode("c", 0)
            if cut_s is None and {"c", "f"} <= set(on_road):
                # the change lands at the end of the next step, after the follower's move
                # (a state is labelled with the time before its step, as in SUMO's FCD)
                if libsumo.vehicle.getLanePosition("f") + v * 0.1 > front_m - 1e-3:
                    libsumo.vehicle.changeLane("c", 0, 5.0)
                    cut_s = libsumo.simulation.getTime()
            libsumo.simulationStep()
            drivers.step()
        trace, summary = drivers.traces(), drivers.summary()
        drivers.close()
    finally:
        libsumo.close()
    follower = trace[trace["vehicle"] == "f"].set_index("time_s")
    at_cut = follower.loc[follower.index[np.isclose(follower.index, cut_s)][0]]
    assert at_cut["leader"] == "c" and at_cut["speed_mps"] == pytest.approx(v)
    assert at_cut["gap_m"] == pytest.approx(gap_m, abs=1e-4)
    # before it the follower drove itself behind the car pulling away
    before = follower[(follower.index > 2) & (follower.index < cut_s - 0.05)]
    assert (before["control"] == "learned").all() and (before["leader"] == "l").all()
    if not rule:  # the floor brakes as hard as it may, and the car still covers 15 mm
        assert at_cut["control"] == "learned" and summary["collisions"] == 1
        return
    assert summary["collisions"] == 0 and summary["faults"]["teleports"] == 0
    assert summary["handovers_to_sumo_vehicle_steps"]["too_close"] == (1 if ballistic else 0)
    assert at_cut["reason"] == ("too_close" if ballistic else "collision_gap")
    after = follower[follower.index > cut_s + 0.05]
    assert after["gap_m"].min() >= 2.5 - 1e-6 and after["speed_mps"].iloc[-1] == 0.0


@pytest.mark.sumo
def test_minor_road_drivers_yield_to_the_major_road(nets, tmp_path):
    routes = _learned_routes(
        _flow("major", "car", "w_c c_e", 1200, 300)
        + _flow("minor", "learned", "s_c c_n", 300, 300)
        + _flow("turn", "learned", "s_c c_e", 150, 300))
    summary, trace = _run(_config(nets, "cross", routes), tmp_path / "c")
    assert summary["collisions"] == 0
    yielding = trace[trace["reason"] == "right_of_way"]
    # SUMO takes them over on the approach to the minor link, and through the junction
    assert len(yielding) > 100 and (yielding["control"] == "sumo").all()
    assert set(yielding["edge"]) <= {"s_c", ":c_0", ":c_1", ":c_2", ":c_3", ":c_4", ":c_5"}
    approach = yielding[yielding["edge"] == "s_c"]
    assert approach["position_m"].min() > 200  # not the whole road: only its end
    assert _control_share(summary) >= 0.5


def _learned_behind_cars(trace: pd.DataFrame) -> pd.DataFrame:
    """The trace's learned decisions behind a vehicle (not a stop line)."""
    return trace[(trace["control"] == "learned") & (trace["leader"] != "")
                 & ~trace["leader"].str.startswith(STOP_LINE_PREFIX)]


def _fcd_chord_check(out: Path, trace: pd.DataFrame, length_m: float = 5.0) -> int:
    """Learned decisions whose leader's back, from the FCD positions, lies farther from the
    follower's front than the gap the policy was given (a chord is never longer than the
    path): a gap that is not a bumper distance. Returns how many decisions were checked."""
    fcd = pd.read_parquet(out / "fcd.parquet")
    pos = fcd.set_index(["timestep_time", "vehicle_id"])[["vehicle_x", "vehicle_y",
                                                          "vehicle_angle"]]
    rows = _learned_behind_cars(trace)
    me = pos.loc[list(zip(rows["time_s"], rows["vehicle"], strict=True))].to_numpy()
    lead = pos.loc[list(zip(rows["time_s"], rows["leader"], strict=True))].to_numpy()
    angle = np.radians(lead[:, 2].astype(float))  # SUMO: clockwise from north
    back = lead[:, :2] - length_m * np.column_stack([np.sin(angle), np.cos(angle)])
    chord = np.hypot(*(back - me[:, :2]).T)
    assert (chord <= rows["gap_m"].to_numpy() + 0.5).all()
    return len(rows)


def _leaders_with_back_in_junction(out: Path, trace: pd.DataFrame,
                                   length_m: float = 5.0) -> int:
    """Learned decisions, of a driver not yet past the junction, behind a leader past it
    whose back is still inside it (the leader's FCD position on its lane under its length):
    getLeader maps that back into the driver's lane, and says -1 side by side."""
    fcd = pd.read_parquet(out / "fcd.parquet").set_index(["timestep_time", "vehicle_id"])
    rows = _learned_behind_cars(trace)
    lead = fcd.loc[list(zip(rows["time_s"], rows["leader"], strict=True))]
    past = ~lead["vehicle_lane"].str.startswith(":").to_numpy()
    back_inside = lead["vehicle_pos"].to_numpy() < length_m
    behind = rows["edge"].to_numpy() != lead["vehicle_edge"].to_numpy()
    return int(np.count_nonzero(past & back_inside & behind))


@pytest.mark.sumo
def test_merging_lanes_every_driver_learned(nets, tmp_path):
    routes = _learned_routes(
        _flow("main", "learned", "a_m m_e", 1100, 300)
        + _flow("ramp", "learned", "r_m m_e", 500, 300))
    summary, trace = _run(_config(nets, "merge", routes), tmp_path / "m")
    assert summary["collisions"] == 0
    handed = summary["handovers_to_sumo_vehicle_steps"]
    assert handed["right_of_way"] > 0 and handed["junction_foe"] > 0
    # SUMO's link leaders (a foe on the other merging lane) are never fed to the policy,
    # nor is a leader past the merge whose back is still inside the junction
    assert _fcd_chord_check(tmp_path / "m", trace) > 10_000
    assert _leaders_with_back_in_junction(tmp_path / "m", trace) == 0
    # fcd.parquet: a row per vehicle and step, each with its edge
    fcd = pd.read_parquet(tmp_path / "m" / "fcd.parquet")
    assert fcd["vehicle_id"].notna().all()
    assert (fcd["vehicle_edge"] == fcd["vehicle_lane"].str.rsplit("_", n=1).str[0]).all()
    assert _control_share(summary) >= 0.5


@pytest.mark.sumo
def test_a_lane_that_drops_is_sumos_only_near_its_end(nets, tmp_path):
    """On a lane without continuation the learned driver follows its leader as anywhere,
    and SUMO drives from the reach before the lane's end (its braking distance at the
    vType's decel, 4.5 m/s², plus 2 s plus 5 m): SUMO changes the lane whoever drives, and
    every vehicle reaches the road's end."""
    import sumolib

    routes = _learned_routes("".join(
        _flow(f"f{lane}", "learned", "a_d d_e", vph, 200, extra=f' departLane="{lane}"')
        for lane, vph in ((0, 600), (1, 1000))))
    summary, trace = _run(_config(nets, "lane_drop", routes, end_s=300), tmp_path / "d")
    assert summary["collisions"] == 0 and summary["faults"]["teleports"] == 0
    length_m = sumolib.net.readNet(str(nets / "lane_drop.net.xml")).getLane(
        "a_d_0").getLength()
    dropping = trace[(trace["lane"] == "a_d_0") & (trace["leader"] != "")]
    to_end_m = length_m - dropping["position_m"].to_numpy()
    within = to_end_m <= yield_reach_m(dropping["speed_mps"].to_numpy(), 4.5, 2.0, 5.0)
    np.testing.assert_array_equal(dropping["reason"] == "lane_end", within)
    assert within.sum() > 20 and (dropping.loc[within, "control"] == "sumo").all()
    # farther back, learned: also in the queue SUMO holds at the end, at walking pace
    learned = dropping["control"] == "learned"
    assert learned.sum() > 1000 and (learned & (to_end_m < 30)).sum() > 100
    fcd = pd.read_parquet(tmp_path / "d" / "fcd.parquet")
    assert set(trace["vehicle"]) <= set(fcd.loc[fcd["vehicle_edge"] == "d_e", "vehicle_id"])


@pytest.mark.sumo
def test_roundabout_every_driver_learned(nets, tmp_path):
    flows = "".join(
        _flow(f"f{i}_{d}", "learned", " ".join([f"in{i}", *(f"r{(i + m) % 4}" for m in
                                                         range(d)), f"out{(i + d) % 4}"]),
              120, 240)
        for i in range(4) for d in (1, 2, 3))
    summary, trace = _run(_config(nets, "roundabout", _learned_routes(flows), end_s=240),
                          tmp_path / "r")
    assert summary["collisions"] == 0
    assert summary["handovers_to_sumo_vehicle_steps"]["right_of_way"] > 0
    assert trace["edge"].str.startswith("r").any()  # learned drivers circulated


# -- the user's own files ----------------------------------------------------------------

@pytest.mark.sumo
def test_arrivals_anywhere_are_no_faults_and_removals_after_collisions_are(nets, tmp_path):
    routes = _learned_routes(
        _flow("f", "learned", "a_m m_e", 1200, 60, extra=' arrivalPos="random"'))
    summary, trace = _run(_config(nets, "merge", routes, end_s=120), tmp_path / "a")
    ends = trace.groupby("vehicle").last()
    assert summary["faults"]["removed_vehicles"] == 0
    # many arrived along the road, not at its end
    assert (ends["position_m"] < 400).sum() > 5 and summary["vehicles"] > 15
    # the last ones have left before the end: SUMO's rows for empty steps are not kept
    fcd = pd.read_parquet(tmp_path / "a" / "fcd.parquet")
    assert fcd["vehicle_id"].notna().all() and fcd["timestep_time"].max() < 119.0


@pytest.mark.sumo
def test_truck_vtype_bounds_the_learned_command(nets, tmp_path):
    truck = CAR.replace('id="car"', 'id="learned"').replace('accel="2.6"', 'accel="0.2"') \
        .replace('emergencyDecel="9"', 'emergencyDecel="5"')
    routes = _learned_routes(
        _flow("f", "learned", "a_m m_e", 1200, 60, depart_speed="0"), truck)
    summary, trace = _run(_config(nets, "merge", routes, end_s=120), tmp_path / "t")
    learned = trace[trace["control"] == "learned"]
    assert learned["accel_applied_mps2"].between(-5.0, 0.2 + 1e-12).all()
    bound = learned[learned["reason"] == "vehicle_limit"]
    assert len(bound) > 10 and (bound["accel_cmd_mps2"] > 0.2).all()
    np.testing.assert_allclose(bound["accel_applied_mps2"], 0.2)
    # and the speed each step moves by exactly that
    assert summary["interventions_vehicle_steps"]["vehicle_limit"] == len(bound)


@pytest.mark.sumo
def test_euler_is_warned_and_stated(nets, tmp_path):
    routes = _learned_routes(_flow("f", "learned", "a_m m_e", 900, 20, depart_speed=None))
    cfg = _config(nets, "merge", routes, end_s=30, ballistic=False, cfg_name="euler.sumocfg")
    with pytest.warns(UserWarning, match="Euler"):
        summary, _ = _run(cfg, tmp_path / "e")
    assert summary["step_method"] == "euler"


@pytest.mark.sumo
def test_gzipped_routes_and_a_cfg_of_any_name(nets, tmp_path, capsys):
    routes = _learned_routes(
        _flow("marked", "car", "a_m m_e", 900, 30,
              inside='<param key="has.atd3.device" value="true"/>')
        + _flow("plain", "car", "r_m m_e", 900, 30))
    cfg = _config(nets, "merge", routes, end_s=40, cfg_name="interchangeSim.cfg",
                  route_file="gz.rou.xml.gz")
    out = tmp_path / "g"
    assert main(["run", str(cfg), "--out", str(out), "--no-progress"]) == 0
    learned = pd.read_csv(out / "learned_vehicles.csv")
    assert len(learned) > 3 and learned["vehicle"].str.startswith("marked.").all()
    assert set(learned["selected_by"]) == {"device"}
    # a file that is not a configuration says so
    assert main(["run", str(nets / "gz.rou.xml.gz"), "--out", str(tmp_path / "x"),
                 "--share", "0.5", "--no-progress"]) == 2
    assert "is not a SUMO configuration" in capsys.readouterr().err
    assert not (tmp_path / "x").exists()


# -- the API in the user's own loop ------------------------------------------------------

def _signal_cfg(nets: Path, end_s: float = 120) -> Path:
    routes = _learned_routes(_flow("f", "car", "a_t t_b", 1400, 120))
    return _config(nets, "signal", routes, additional="signal.add.xml", end_s=end_s,
                   cfg_name="api.sumocfg", route_file="api.rou.xml")


@pytest.mark.sumo
def test_api_gives_the_clis_traces_for_the_same_seed(nets, tmp_path, policy):
    import libsumo

    from atd3_sumo.sumo.control.learned_drivers import LearnedDrivers

    cfg = _signal_cfg(nets, end_s=60)
    assert main(["run", str(cfg), "--share", "0.5", "--seed", "3", "--out",
                 str(tmp_path / "cli"), "--no-progress"]) == 0
    libsumo.start(["sumo", "-c", str(cfg), "--seed", "3", "--no-step-log", "true"])
    try:
        drivers = LearnedDrivers(policy, share=0.5, seed=3, device_param=False)
        while libsumo.simulation.getTime() < 60.0 - 1e-9:
            libsumo.simulationStep()
            drivers.step()
        api = drivers.traces()
        drivers.close()
    finally:
        libsumo.close()
    cli = pd.read_parquet(tmp_path / "cli" / "traces.parquet")
    assert len(cli) > 1000
    pd.testing.assert_frame_equal(api, cli)


@pytest.mark.sumo
def test_api_mid_run_every_few_steps_snapshots_and_close(nets, tmp_path, policy):
    import libsumo

    from atd3_sumo.sumo.control.learned_drivers import LearnedDrivers

    libsumo.start(["sumo", "-c", str(_signal_cfg(nets)), "--seed", "1",
                   "--no-step-log", "true"])
    try:
        for _ in range(200):  # 20 s of SUMO's own driving first
            libsumo.simulationStep()
        on_road = set(libsumo.vehicle.getIDList())
        traces_dir = tmp_path / "not" / "yet"
        drivers = LearnedDrivers(policy, share=1.0, seed=1, device_param=False,
                                 traces_dir=traces_dir)
        snapshot = None
        for k in range(300):
            for _ in range(3):  # the user's loop steps SUMO three times per call
                libsumo.simulationStep()
            drivers.step()
            if k == 100:
                snapshot = drivers.traces()
                assert len(snapshot) == drivers.summary()["trace_rows"]
        modes_before = {v: libsumo.vehicle.getSpeedMode(v) for v in drivers.controller.vehicles}
        path = drivers.close()
        modes_after = {v: libsumo.vehicle.getSpeedMode(v) for v in drivers.controller.vehicles}
    finally:
        libsumo.close()
    trace = pd.read_parquet(path)
    assert path.parent == traces_dir
    # it took over the vehicles already on the road at its first call
    first = trace[trace["time_s"] == trace["time_s"].min()]
    assert first["time_s"].iloc[0] == pytest.approx(20.2)  # after 200 + 3 steps
    assert len(on_road) > 5 and on_road <= set(first["vehicle"])
    # every call reads SUMO's time: 0.3 s apart; vehicles that came meanwhile were taken
    times = np.unique(trace["time_s"])
    np.testing.assert_allclose(np.diff(times), 0.3, atol=1e-6)
    assert trace["vehicle"].nunique() > len(on_road) + 10
    # the snapshot is the start of the whole trace, and the run went on after it
    pd.testing.assert_frame_equal(trace.iloc[:len(snapshot)], snapshot)
    assert len(trace) > len(snapshot)
    # close() gave every learned vehicle its own speed mode (31) back
    assert 32 in modes_before.values() and set(modes_after.values()) == {31}
    summary = drivers.summary()
    assert summary["faults"]["removed_vehicles"] == 0 and summary["collisions"] == 0
    json.dumps(summary)  # plain data


@pytest.mark.sumo
def test_rerouted_vehicle_is_followed_to_its_new_target(nets, policy):
    import libsumo

    from atd3_sumo.sumo.control.learned_drivers import LearnedDrivers

    routes = _learned_routes(_flow("f", "learned", "w_c c_e", 600, 40))
    libsumo.start(["sumo", "-c", str(_config(nets, "cross", routes, end_s=120,
                                             cfg_name="reroute.sumocfg")),
                   "--no-step-log", "true"])
    try:
        drivers = LearnedDrivers(policy, vtypes=["learned"], seed=0)
        while libsumo.simulation.getTime() < 120.0 - 1e-9:
            libsumo.simulationStep()
            if math.isclose(libsumo.simulation.getTime(), 10.0):
                libsumo.vehicle.changeTarget("f.0", "c_n")  # turn left instead
            drivers.step()
        trace = drivers.traces()
        drivers.close()
    finally:
        libsumo.close()
    rerouted = trace[trace["vehicle"] == "f.0"]
    assert rerouted["edge"].iloc[-1] == "c_n" and "c_e" not in set(rerouted["edge"])
    assert drivers.summary()["faults"]["removed_vehicles"] == 0
