"""A user's own SUMO scenario: a motorway with an on-ramp and an off-ramp built here with
SUMO's netconvert, two vTypes and a vTypeDistribution, a flow marked with has.atd3.device
and a variableSpeedSign, run as it is through `atd3-sumo run x.sumocfg` and through the
LearnedDrivers API in a libsumo loop written here; the shipped scenarios' .sumocfg path
gives the same traces as their scenario path."""

from __future__ import annotations

import json
import math
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from atd3_sumo.cli import main
from atd3_sumo.sumo.binaries import sumo_binary
from atd3_sumo.sumo.run.gui import FOCUSED_RGBA, SPREAD_RGBA, SUMO_DRIVEN_RGBA, attention_colours
from atd3_sumo.sumo.scenario.description import NETWORKS_DIR
from atd3_sumo.sumo.scenario.selection import LearnedSelection, share_draw
from atd3_sumo.sumo.scenario.sumocfg import SumoConfigError, read_sumocfg, scan_routes

VSS_SPEED_MPS = 8.0
"""The variableSpeedSign's speed on the weaving section b_c."""

NODES = """<nodes>
    <node id="a" x="0" y="0"/><node id="b" x="500" y="0"/><node id="c" x="900" y="0"/>
    <node id="d" x="1400" y="0"/><node id="r" x="200" y="-120"/><node id="o" x="1200" y="-120"/>
</nodes>"""
EDGES = """<edges>
    <edge id="a_b" from="a" to="b" numLanes="2" speed="15"/>
    <edge id="r_b" from="r" to="b" numLanes="1" speed="12"/>
    <edge id="b_c" from="b" to="c" numLanes="3" speed="15"/>
    <edge id="c_d" from="c" to="d" numLanes="2" speed="15"/>
    <edge id="c_o" from="c" to="o" numLanes="1" speed="10"/>
</edges>"""
CONNECTIONS = """<connections>
    <connection from="r_b" to="b_c" fromLane="0" toLane="0"/>
    <connection from="a_b" to="b_c" fromLane="0" toLane="1"/>
    <connection from="a_b" to="b_c" fromLane="1" toLane="2"/>
    <connection from="b_c" to="c_o" fromLane="0" toLane="0"/>
    <connection from="b_c" to="c_d" fromLane="1" toLane="0"/>
    <connection from="b_c" to="c_d" fromLane="2" toLane="1"/>
</connections>"""
ROUTES = """<routes>
    <vType id="car" carFollowModel="IDM" accel="1.5" decel="3.0" emergencyDecel="9.0"
           minGap="2.0" length="4.5" maxSpeed="30" speedFactor="1" speedDev="0"/>
    <vType id="truck" carFollowModel="IDM" accel="1.0" decel="2.5" emergencyDecel="6.0"
           minGap="3.0" length="10.0" maxSpeed="22" speedFactor="1" speedDev="0"/>
    <vType id="bus" length="12.0"/>
    <vTypeDistribution id="mix" vTypes="car truck" probabilities="0.7 0.3"/>
    <route id="main" edges="a_b b_c c_d"/>
    <route id="in" edges="r_b b_c c_d"/>
    <route id="out" edges="a_b b_c c_o"/>
    <flow id="main" type="mix" route="main" begin="0" end="120" vehsPerHour="1500"
          departLane="best" departSpeed="max"/>
    <flow id="in" type="car" route="in" begin="0" end="120" vehsPerHour="400"
          departLane="0" departSpeed="max"/>
    <flow id="out" type="truck" route="out" begin="0" end="120" vehsPerHour="300"
          departLane="0" departSpeed="max">
        <param key="has.atd3.device" value="true"/>
    </flow>
</routes>"""
VSS = f"""<additional>
    <variableSpeedSign id="weave" lanes="b_c_0 b_c_1 b_c_2">
        <step time="0" speed="{VSS_SPEED_MPS}"/>
    </variableSpeedSign>
</additional>"""


def _config(folder: Path, step_length: float = 0.1, net: str = "ramps.net.xml",
            contact_only: bool = True) -> Path:
    cfg = folder / f"ramps_{step_length:g}{'' if contact_only else '_mingap'}.sumocfg"
    mingap = '<collision.mingap-factor value="0"/>' if contact_only else ""
    cfg.write_text(f"""<configuration>
    <input><net-file value="{net}"/><route-files value="ramps.rou.xml"/>
           <additional-files value="vss.add.xml"/></input>
    <time><begin value="0"/><end value="150"/><step-length value="{step_length}"/></time>
    <processing>{mingap}<collision.check-junctions value="true"/>
        <step-method.ballistic value="true"/>
        <time-to-teleport value="-1"/></processing>
    <output><tripinfo-output value="tripinfo.xml"/></output>
    <random_number><seed value="7"/></random_number>
</configuration>""")
    return cfg


@pytest.fixture(scope="module")
def ramps(tmp_path_factory) -> Path:
    """The motorway folder, built with netconvert; returns its .sumocfg."""
    d = tmp_path_factory.mktemp("ramps")
    for name, text in (("ramps.nod.xml", NODES), ("ramps.edg.xml", EDGES),
                       ("ramps.con.xml", CONNECTIONS), ("ramps.rou.xml", ROUTES),
                       ("vss.add.xml", VSS)):
        (d / name).write_text(text)
    subprocess.run([sumo_binary("netconvert"), "-n", "ramps.nod.xml",
                    "-e", "ramps.edg.xml", "-x", "ramps.con.xml", "-o", "ramps.net.xml",
                    "--no-turnarounds", "true"], cwd=d, check=True, capture_output=True)
    return _config(d)


@pytest.mark.sumo
def test_sumocfg_run_drives_exactly_the_selected_vehicles_and_obeys_the_vss(ramps, tmp_path,
                                                                          capsys):
    out = tmp_path / "out"
    assert main(["run", str(ramps), "--learned-vtype", "car", "--out", str(out),
                 "--no-progress"]) == 0
    summary = json.loads((out / "summary.json").read_text())
    trace = pd.read_parquet(out / "traces.parquet")
    learned = pd.read_csv(out / "learned_vehicles.csv")
    # vType car (directly and drawn from the distribution) + the flow marked as a device
    fcd = pd.read_parquet(out / "fcd.parquet")
    fcd_type = fcd["vehicle_type"].str.split("@").str[0]
    expected = set(fcd.loc[fcd_type == "car", "vehicle_id"]) | {
        v for v in fcd["vehicle_id"] if v.startswith("out.")}
    assert set(trace["vehicle"]) == set(learned["vehicle"]) == expected
    assert set(learned["selected_by"]) == {"vtype", "device"}
    assert (learned.loc[learned["vehicle"].str.startswith("out."), "vtype"] == "truck").all()
    assert summary["learned_selected_by"]["device"] == learned["vehicle"].str.startswith(
        "out.").sum()
    assert summary["seed"] == 7  # the configuration's own
    # the run went through the ramps: junctions, lane changes, the off-ramp
    assert {"r_b", "b_c", "c_d", "c_o"} <= set(trace["edge"])
    assert summary["window_breaks"]["lane_changes"] > 0
    assert summary["window_breaks"]["leader_changes"] > 0
    assert (trace["control"] == "learned").mean() > 0.3
    # the variableSpeedSign binds learned drivers once they are on its lanes (they brake
    # from 15 to 8 m/s at 3 m/s² at most: within 27 m)
    weave = trace[(trace["edge"] == "b_c") & (trace["position_m"] > 30.0)]
    assert len(weave) > 100 and weave["speed_mps"].max() <= VSS_SPEED_MPS + 1e-6
    assert summary["collisions_involving_learned"] == 0
    assert summary["collision_definition"] | {"vtype_factors": None} == {
        "action": "teleport", "mingap_factor": 0.0, "check_junctions": True,
        "time_to_teleport_s": -1.0, "rule": "physical contact (collision.mingap-factor 0)",
        "vtype_factors": None}
    # the configuration's own output still works, written where it says
    assert (ramps.parent / "tripinfo.xml").is_file()
    assert "tripinfo-output" in summary["outputs_left_to_the_configuration"]


@pytest.mark.sumo
def test_api_in_a_users_own_libsumo_loop(ramps, tmp_path, policy):
    import libsumo

    from atd3_sumo.sumo.control.learned_drivers import LearnedDrivers

    libsumo.start(["sumo", "-c", str(ramps), "--end", "60", "--no-step-log", "true"])
    try:
        drivers = LearnedDrivers(policy, vtypes=["car"], seed=7, device_param=False)
        departed_cars = set()
        while libsumo.simulation.getTime() < 60.0 - 1e-9:
            libsumo.simulationStep()
            departed_cars |= {v for v in libsumo.simulation.getDepartedIDList()
                              if libsumo.vehicle.getTypeID(v) == "car"}
            drivers.step()
    finally:
        libsumo.close()
    trace, summary = drivers.traces(), drivers.summary()
    assert set(trace["vehicle"]) == departed_cars and len(departed_cars) > 5
    assert summary["learned_vehicles"] == len(departed_cars)
    assert summary["trace_rows"] == len(trace)
    assert summary["collisions_involving_learned"] == 0
    # one row per learned vehicle per step, decisions with attention over T observations
    assert not trace.duplicated(["vehicle", "time_s"]).any()
    decided = trace[trace["control"] == "learned"]
    beta = decided[[f"beta_{j}" for j in range(1, policy.history_steps + 1)]].to_numpy()
    assert len(decided) and np.allclose(beta.sum(axis=1), 1.0, atol=1e-5)


@pytest.mark.sumo
def test_share_selection_is_seeded_per_vehicle(ramps, tmp_path):
    runs = {}
    for name, seed in (("a", 1), ("b", 1), ("c", 2)):
        out = tmp_path / name
        assert main(["run", str(ramps), "--share", "0.5", "--seed", str(seed), "--duration",
                     "40", "--out", str(out), "--no-progress"]) == 0
        runs[name] = pd.read_csv(out / "learned_vehicles.csv")
    a, b, c = (set(runs[k].loc[runs[k]["selected_by"] == "share", "vehicle"]) for k in "abc")
    assert a == b and a != c and a
    # the draw is the vehicle's own: every drawn vehicle's number is under the share
    assert all(share_draw(1, v) < 0.5 for v in a)


@pytest.mark.sumo
@pytest.mark.parametrize("name", ["highway", "motorway", "ring"])
def test_shipped_scenario_as_sumocfg_gives_the_same_traces(name, tmp_path):
    folder = NETWORKS_DIR / name
    assert main(["run", name, "--duration", "30", "--seed", "3", "--out",
                 str(tmp_path / "scenario"), "--no-progress"]) == 0
    assert main(["run", str(folder / f"{name}.sumocfg"), "--learned-vtype", "learned",
                 "--overlay", str(folder / f"{name}.overlay.json"), "--duration", "30",
                 "--seed", "3", "--out", str(tmp_path / "sumocfg"), "--no-progress"]) == 0
    a = pd.read_parquet(tmp_path / "scenario" / "traces.parquet")
    b = pd.read_parquet(tmp_path / "sumocfg" / "traces.parquet")
    assert len(a) > 100
    pd.testing.assert_frame_equal(a, b)


@pytest.mark.sumo
def test_bad_user_scenarios_get_clear_errors(ramps, tmp_path, capsys):
    def error(*args) -> str:
        assert main(["run", *map(str, args), "--out", str(tmp_path / "x"),
                     "--no-progress"]) == 2
        return capsys.readouterr().err

    assert "step length 1 s" in error(_config(ramps.parent, 1.0), "--learned-vtype", "car")
    assert "no vehicle, flow or trip uses vType 'bus'" in error(ramps, "--learned-vtype", "bus")
    assert "vType 'van' is not defined" in error(ramps, "--learned-vtype", "van")
    # SUMO's own message is passed on
    missing_net = _config(tmp_path, 0.1, net=str(ramps.parent / "nope.net.xml"))
    for f in ("ramps.rou.xml", "vss.add.xml"):
        (tmp_path / f).write_text((ramps.parent / f).read_text())
    said = error(missing_net, "--learned-vtype", "car")
    assert "SUMO could not load" in said and "nope.net.xml" in said
    overlay = tmp_path / "overlay.json"
    for item, message in (({"edge": "nowhere", "pos_m": 1, "length_m": 10},
                           "edge 'nowhere' is not in the network"),
                          ({"edge": "a_b", "pos_m": 900, "length_m": 10}, "off edge 'a_b'"),
                          ({"lane": "a_b_7", "pos_m": 9, "length_m": 10},
                           "lane 'a_b_7' is not in the network")):
        overlay.write_text(json.dumps({"ad_segments": [item]}))
        assert message in error(ramps, "--learned-vtype", "car", "--overlay", overlay)
    overlay.write_text(json.dumps({"policy": "missing.pt"}))
    said = error(ramps, "--learned-vtype", "car", "--overlay", overlay)
    assert f"names policy {(tmp_path / 'missing.pt').resolve()}, which does not exist" in said
    assert not (tmp_path / "x").exists()  # nothing written half-way


@pytest.mark.sumo
def test_collision_settings_are_honoured_and_stated(ramps, tmp_path):
    cfg = _config(ramps.parent, contact_only=False)  # SUMO's default: gaps under minGap count
    assert main(["run", str(cfg), "--learned-vtype", "car", "--duration", "20", "--out",
                 str(tmp_path / "m"), "--no-progress"]) == 0
    summary = json.loads((tmp_path / "m" / "summary.json").read_text())
    definition = summary["collision_definition"]
    assert definition["mingap_factor"] == -1.0 and "collisionMinGapFactor" in definition["rule"]
    # car and truck name IDM (0.5), bus no model (Krauss, 1)
    assert definition["vtype_factors"] == {"bus": 1.0, "car": 0.5, "truck": 0.5}


@pytest.mark.sumo
def test_the_overlay_names_the_policy_and_policy_overrides_it(ramps, tmp_path, capsys):
    from atd3_sumo.shipped import POLICY_PATH

    (tmp_path / "drivers").mkdir()
    mine = tmp_path / "drivers" / "mine.pt"
    shutil.copy(POLICY_PATH.with_name("atd3_ngsim.pt"), mine)
    overlay = tmp_path / "o.json"
    overlay.write_text(json.dumps({"policy": "drivers/mine.pt"}))  # relative to the overlay
    run = ["run", str(ramps), "--learned-vtype", "car", "--overlay", str(overlay),
           "--duration", "5", "--no-progress"]
    assert main([*run, "--out", str(tmp_path / "a")]) == 0
    assert f"learned drivers: {mine.resolve()} (named by the scenario" in capsys.readouterr().err
    mine.unlink()  # a named policy gone missing: --policy stands in
    assert main([*run, "--policy", str(POLICY_PATH), "--out", str(tmp_path / "b")]) == 0
    assert "learned drivers:" not in capsys.readouterr().err
    # the same run with the file the overlay names, and another with the default: the named
    # policy drove (drawn drivers come from its population, not the default's)
    a, b = (json.loads((tmp_path / x / "summary.json").read_text()) for x in "ab")
    assert (a["learned_drivers"]["population"], b["learned_drivers"]["population"]) == (171, 179)
    # and the summary tells the two files apart
    assert a["policy"]["train_digest"] != b["policy"]["train_digest"]


@pytest.mark.sumo
def test_overlay_zone_binds_on_a_user_network(ramps, tmp_path):
    overlay = tmp_path / "zone.json"
    overlay.write_text(json.dumps({"corridor": ["a_b", "b_c", "c_d"], "zones": [
        {"edge": "a_b", "pos_m": 300, "length_m": 150, "speed_mps": 6.0}],
        "hotspot": {"edge": "b_c", "pos_m": 0, "length_m": 100}}))
    out = tmp_path / "z"
    assert main(["run", str(ramps), "--learned-vtype", "car", "--overlay", str(overlay),
                 "--duration", "150", "--out", str(out), "--no-progress"]) == 0
    trace = pd.read_parquet(out / "traces.parquet")
    # past its first 20 m (a driver entering from SUMO's control may carry a little more)
    inside = trace[trace["in_zone"] & (trace["control"] == "learned")
                   & trace["chainage_m"].between(320.0, 450.0)]
    assert len(inside) > 50 and inside["speed_mps"].max() <= 6.0 + 1e-6
    assert (trace.loc[trace["edge"] == "r_b", "chainage_m"].isna()).all()  # off the corridor
    # the zone capped SUMO's drivers without renaming their vTypes (no 'car@main.3' copies)
    # in the user's own outputs
    import xml.etree.ElementTree as ET

    types = {t.get("vType") for t in ET.parse(ramps.parent / "tripinfo.xml").iter("tripinfo")}
    assert types and types <= {"car", "truck", "bus"}
    fcd = pd.read_parquet(out / "fcd.parquet")
    assert set(fcd["vehicle_type"]) <= {"car", "truck", "bus"}


def test_sumocfg_reading(tmp_path):
    cfg = tmp_path / "x.sumocfg"
    cfg.write_text('<configuration><input><net-file value="n.net.xml"/></input></configuration>')
    c = read_sumocfg(cfg)
    assert c.step_length_s == 1.0 and c.begin_s == 0.0 and c.end_s is None
    with pytest.raises(SumoConfigError, match=r'step-length value="0.1"'):
        c.check_step_length(0.1)
    cfg.write_text("<routes/>")
    with pytest.raises(SumoConfigError, match="not <configuration>"):
        read_sumocfg(cfg)
    with pytest.raises(FileNotFoundError):
        read_sumocfg(tmp_path / "none.sumocfg")
    routes = tmp_path / "r.rou.xml"
    routes.write_text(ROUTES)
    scan = scan_routes([routes])
    assert scan.used_vtypes() == {"car", "truck"} and "bus" in scan.vtypes
    assert scan.device_ids == {"out"} and scan.distributions["mix"] == ("car", "truck")


def test_selection_share_validated():
    with pytest.raises(ValueError, match="outside"):
        LearnedSelection(share=1.5)
    draws = np.array([share_draw(0, f"f.{k}") for k in range(4000)])
    assert abs(draws.mean() - 0.5) < 0.02 and ((draws >= 0) & (draws < 1)).all()


def test_attention_colours():
    T = 10
    c = attention_colours(np.array([0.0, math.log(T), np.nan, 0.5 * math.log(T)]), T)
    assert c[0] == FOCUSED_RGBA and c[1] == SPREAD_RGBA and c[2] == SUMO_DRIVEN_RGBA
    assert c[3] == tuple(round((a + b) / 2) for a, b in zip(FOCUSED_RGBA, SPREAD_RGBA,
                                                             strict=True))


def test_gui_command_and_its_errors(monkeypatch, tmp_path):
    import socket

    from atd3_sumo.sumo.run.gui import GuiError, gui_command

    # a display that answers: an X server's socket, made here
    x11 = tmp_path / "X11"
    x11.mkdir()
    server = socket.socket(socket.AF_UNIX)
    server.bind(str(x11 / "X0"))
    server.listen(1)
    monkeypatch.setattr("atd3_sumo.sumo.run.gui.X11_SOCKETS", str(x11 / "X{}"))
    monkeypatch.setenv("DISPLAY", ":0")
    cmd = gui_command(["sumo", "-c", "x.sumocfg", "--seed", "1"])
    server.close()
    assert Path(cmd[0]).name == "sumo-gui" and Path(cmd[0]).is_file()
    assert cmd[1:5] == ["-c", "x.sumocfg", "--seed", "1"]
    assert cmd[5:] == ["--start", "true", "--quit-on-end", "true"]
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    for display, said in (("", "neither DISPLAY"), (":97", "does not answer")):
        monkeypatch.setenv("DISPLAY", display)
        with pytest.raises(GuiError, match=said):
            gui_command(["sumo"])
    # a usage error, told at once: exit code 2, nothing written
    out = tmp_path / "g"
    assert main(["run", "ring", "--gui", "--duration", "5", "--out", str(out)]) == 2
    assert not out.exists()


def drive_ramps(sumo, cfg, policy, label=None):
    """LearnedDrivers on the ramps for 30 s through the handle ``sumo`` (the module that
    starts SUMO; ``label``: drive the labelled traci Connection it opens instead), colouring
    on, as in sumo-gui; returns (traces, the handle driven)."""
    from functools import partial

    from atd3_sumo import LearnedDrivers

    start = [sumo_binary("sumo"), "-c", str(cfg), "--end", "30", "--no-step-log", "true"]
    if label is None:
        sumo.start(start)
        handle = sumo
    else:
        sumo.start(start, label=label)
        handle = sumo.getConnection(label)
    try:
        drivers = LearnedDrivers(policy, vtypes=["car"], seed=7, sumo=handle,
                                 colour=partial(attention_colours, history_steps=10))
        while handle.simulation.getTime() < 30.0 - 1e-9:
            handle.simulationStep()
            drivers.step()
        if label is not None or sumo.__name__ == "traci":
            vid = drivers.controller.vehicles[0]
            assert handle.vehicle.getColor(vid) in {*attention_colours(
                np.linspace(0, math.log(10), 200), 10), SUMO_DRIVEN_RGBA}
        subscribed = {vid: handle.vehicle.getSubscriptionResults(vid)
                      for vid in drivers.controller.vehicles}
        drivers.close()
    finally:
        handle.close()
    return drivers.traces(), subscribed


@pytest.mark.sumo
def test_api_object_alive_at_exit_removes_its_traces_quietly(ramps, policy_path):
    """A script that ends with its LearnedDrivers still referenced (here from a module
    cleared after atd3_sumo's, as a library's callback list would hold it) removes the
    folder its traces were written to, without an error at the interpreter's exit. (Which
    module CPython tears down first is its own; on 3.11 a __del__ found shutil gone here.)"""
    script = ("import json, libsumo\n"
              "from atd3_sumo import load_policy\n"
              "from atd3_sumo.sumo.control.learned_drivers import LearnedDrivers\n"
              f"libsumo.start(['sumo', '-c', {str(ramps)!r}, '--end', '5', "
              "'--no-step-log', 'true'])\n"
              f"drivers = LearnedDrivers(load_policy({str(policy_path)!r}), vtypes=['car'])\n"
              "for _ in range(50):\n"
              "    libsumo.simulationStep()\n"
              "    drivers.step()\n"
              "print(drivers.close().parent)\n"
              "libsumo.close()\n"
              "json.kept = drivers\n")
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                          cwd=Path(__file__).resolve().parents[2])
    assert done.returncode == 0, done.stderr[-3000:]
    folder = Path(done.stdout.strip().splitlines()[-1])
    assert folder.name.startswith("atd3-traces-") and not folder.exists()
    assert "Exception ignored" not in done.stderr, done.stderr[-3000:]


def _drive_in_a_fresh_process(handle: str, ramps, policy_path, out: Path) -> dict:
    """:func:`drive_ramps` through ``handle`` ('libsumo', 'traci', 'connection' or
    'libsumo_as_traci') in an interpreter of its own; its traces are written to ``out``,
    and it returns the subscription results of each learned vehicle."""
    sumo, label = {"libsumo": ("libsumo", None), "traci": ("traci", None),
                   "connection": ("traci", "atd3-test"),
                   "libsumo_as_traci": ("traci", None)}[handle]
    script = (f"import json, sys, importlib.util, {sumo}; from atd3_sumo import load_policy\n"
              f"spec = importlib.util.spec_from_file_location('t', {__file__!r})\n"
              f"t = importlib.util.module_from_spec(spec); spec.loader.exec_module(t)\n"
              f"tr, sub = t.drive_ramps({sumo}, {str(ramps)!r}, "
              f"load_policy({str(policy_path)!r}), {label!r})\n"
              f"tr.to_parquet({str(out)!r})\n"
              f"print(json.dumps({{'libsumo': {sumo}.__name__ == 'libsumo' or "
              f"{sumo}.isLibsumo(), 'sub': {{v: sorted(r) for v, r in sub.items()}}}}))\n")
    env = {**os.environ}
    env.pop("LIBSUMO_AS_TRACI", None)
    if handle == "libsumo_as_traci":
        env["LIBSUMO_AS_TRACI"] = "quiet"  # read when traci is first imported
    done = subprocess.run([sys.executable, "-c", script], env=env, capture_output=True,
                          text=True, cwd=Path(__file__).resolve().parents[2])
    assert done.returncode == 0, done.stderr[-3000:]
    said = json.loads(done.stdout.strip().splitlines()[-1])
    assert said["libsumo"] == (handle in ("libsumo", "libsumo_as_traci")), handle
    return said["sub"]


@pytest.mark.sumo
def test_every_handle_a_sumo_user_holds_gives_libsumos_traces(ramps, policy_path, tmp_path):
    """libsumo, the traci module over the socket (the sumo-gui path), a labelled traci
    Connection (sumo-rl's, a second client's) and the traci module under LIBSUMO_AS_TRACI
    drive the same loop to the same traces; over the socket each learned vehicle is read
    through one subscription, in process through none. Each runs in a fresh interpreter, as
    a user's script does (torch's last digits may differ in a process that has run other
    work first)."""
    from atd3_sumo.sumo.control.controller import OBSERVED_VARS

    traces, subscribed = {}, {}
    for name in ("libsumo", "traci", "connection", "libsumo_as_traci"):
        out = tmp_path / f"{name}.parquet"
        subscribed[name] = _drive_in_a_fresh_process(name, ramps, policy_path, out)
        traces[name] = pd.read_parquet(out)
    assert len(traces["libsumo"]) > 100
    for name in ("traci", "connection", "libsumo_as_traci"):
        pd.testing.assert_frame_equal(traces["libsumo"], traces[name], obj=name)
    wanted = sorted(str(x) for x in OBSERVED_VARS)
    for name in ("traci", "connection"):
        assert subscribed[name] and all(
            sorted(map(str, r)) == wanted for r in subscribed[name].values())
    assert not any(subscribed["libsumo"].values()) and \
        not any(subscribed["libsumo_as_traci"].values())


@pytest.mark.sumo
def test_lane_placed_ad_is_seen_from_its_lane_and_the_scenario_is_read_once(
        ramps, tmp_path, monkeypatch, config_reads):
    import sumolib

    from atd3_sumo.sumo.scenario import geometry

    reads = []
    real = sumolib.net.readNet
    monkeypatch.setattr(sumolib.net, "readNet", lambda *a, **k: reads.append(a) or real(*a, **k))
    geometry._read_net.cache_clear()
    overlay = tmp_path / "ad.json"
    overlay.write_text(json.dumps({"ad_segments": [
        {"lane": "a_b_1", "pos_m": 50, "length_m": 400, "glances_per_passage": 30}]}))
    out = tmp_path / "ad"
    assert main(["run", str(ramps), "--learned-vtype", "car", "--overlay", str(overlay),
                 "--duration", "60", "--out", str(out), "--no-progress"]) == 0
    assert len(reads) == 1  # overlay, corridor and controller share one reading
    # so do the run's checks, its layout and SUMO's launch: the configuration is parsed once
    assert [Path(c) for c in config_reads] == [ramps.resolve()]
    trace = pd.read_parquet(out / "traces.parquet")
    stretch = trace[(trace["edge"] == "a_b") & trace["position_m"].between(50, 450)]
    assert set(stretch["lane"]) == {"a_b_0", "a_b_1"}
    assert (stretch["in_ad"] == (stretch["lane"] == "a_b_1")).all()
    # glances start only beside the ad's lane (one may outlast a lane change)
    starts = trace[trace["glancing"] & ~trace.groupby("vehicle")["glancing"].shift(
        fill_value=False)]
    assert len(starts) > 5 and (starts["lane"] == "a_b_1").all()
