"""Build every scenario under networks/: netconvert the sources, write the default routes
and the .sumocfg. Run after editing a .nod/.edg/.con file or a scenario.json:

    .venv/bin/python networks/build.py            # all scenarios
    .venv/bin/python networks/build.py highway    # one

The .sumocfg lets a user open a scenario in plain SUMO (``sumo-gui -c ...``) with the
scenario's default learned share; ``atd3-sumo run`` writes its own routes for each run.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent


def build(folder: Path) -> None:
    """Build the network, then the plain-SUMO files."""
    name = folder.name
    from atd3_sumo.sumo.binaries import sumo_binary

    cmd = [sumo_binary("netconvert"), "--node-files", f"{name}.nod.xml",
           "--edge-files", f"{name}.edg.xml", "--output-file", f"{name}.net.xml",
           "--no-turnarounds", "true", "--offset.disable-normalization", "true"]
    if (folder / f"{name}.con.xml").exists():
        cmd += ["--connection-files", f"{name}.con.xml"]
    subprocess.run(cmd, cwd=folder, check=True)
    write_plain_sumo(folder)
    print(f"built {folder}")


FLOWS_END_S = 86400.0
"""End of the plain configurations' flows, s (a day)."""


def write_plain_sumo(folder: Path) -> None:
    """The scenario as a user's own SUMO scenario: default routes (the scenario's learned
    share, learned vehicles of vType 'learned'), a .sumocfg with the settings atd3-sumo runs
    shipped scenarios with, and an overlay (.overlay.json) of its zones, ads and hotspot.
    `atd3-sumo run NAME.sumocfg --learned-vtype learned --overlay NAME.overlay.json` then
    gives the same traces as `atd3-sumo run NAME` with the same seed."""
    from atd3_sumo.sumo.scenario.description import load_scenario, write_demand
    from atd3_sumo.sumo.scenario.geometry import Corridor
    from atd3_sumo.sumo.scenario.overlay import overlay_of

    name = folder.name
    scenario = load_scenario(folder)
    corridor = Corridor.of(scenario)
    # flows run all day: the configuration's <end> ends a plain run, and a longer run (a zone
    # study's warm-up and measured time) keeps its demand
    write_demand(scenario, scenario.learned_share, folder / f"{name}.rou.xml",
                 FLOWS_END_S, corridor.edge_length_m)
    # the policy its learned drivers default to, relative to this same folder
    named = {} if scenario.policy is None else {"policy": scenario.policy}
    (folder / f"{name}.overlay.json").write_text(
        json.dumps({**overlay_of(scenario, corridor), **named}, indent=1) + "\n")
    (folder / f"{name}.sumocfg").write_text(f"""<?xml version="1.0" encoding="UTF-8"?>
<!-- Plain-SUMO view of scenario {name} (default learned share). In sumo-gui alone the
     learned vehicles are driven by their vType's IDM. With the learned drivers, run it
     through atd3-sumo, choosing vType learned and the overlay {name}.overlay.json (the
     README's "Your own network" gives the command). -->
<configuration>
    <input>
        <net-file value="{name}.net.xml"/>
        <route-files value="{name}.rou.xml"/>
    </input>
    <time>
        <begin value="0"/>
        <end value="{scenario.duration_s}"/>
        <step-length value="0.1"/>
    </time>
    <processing>
        <step-method.ballistic value="true"/>
        <collision.action value="warn"/>
        <collision.mingap-factor value="0"/>
        <collision.check-junctions value="true"/>
        <time-to-teleport value="-1"/>
    </processing>
    <random_number>
        <seed value="0"/>
    </random_number>
</configuration>
""")


if __name__ == "__main__":
    names = sys.argv[1:] or sorted(p.parent.name for p in HERE.glob("*/scenario.json"))
    for n in names:
        build(HERE / n)
