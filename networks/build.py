"""Build every scenario under networks/: netconvert the sources, write the default routes
and the .sumocfg. Run after editing a .nod/.edg/.con file or a scenario.json:

    .venv/bin/python networks/build.py            # all scenarios
    .venv/bin/python networks/build.py highway    # one

The .sumocfg lets a user open a scenario in plain SUMO (``sumo-gui -c ...``) with the
scenario's default learned share; ``atd3-sumo run`` writes its own routes for each run.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent


def netconvert_binary() -> str:
    import sumo

    return str(Path(sumo.SUMO_HOME) / "bin" / "netconvert")


def build(folder: Path) -> None:
    from atd3_sumo.sumo.geometry import Corridor
    from atd3_sumo.sumo.scenario import load_scenario, write_demand

    name = folder.name
    cmd = [netconvert_binary(), "--node-files", f"{name}.nod.xml",
           "--edge-files", f"{name}.edg.xml", "--output-file", f"{name}.net.xml",
           "--no-turnarounds", "true", "--offset.disable-normalization", "true"]
    if (folder / f"{name}.con.xml").exists():
        cmd += ["--connection-files", f"{name}.con.xml"]
    subprocess.run(cmd, cwd=folder, check=True)
    scenario = load_scenario(folder)
    corridor = Corridor.of(scenario)
    write_demand(scenario, scenario.learned_share, folder / f"{name}.rou.xml",
                 scenario.duration_s, corridor.edge_length_m)
    (folder / f"{name}.sumocfg").write_text(f"""<?xml version="1.0" encoding="UTF-8"?>
<!-- Plain-SUMO view of scenario {name} (default learned share; learned vehicles are
     driven by their vType's IDM here, as no controller is attached). -->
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
        <time-to-teleport value="-1"/>
    </processing>
    <random_number>
        <seed value="0"/>
    </random_number>
</configuration>
""")
    print(f"built {folder}")


if __name__ == "__main__":
    names = sys.argv[1:] or sorted(p.parent.name for p in HERE.glob("*/scenario.json"))
    for n in names:
        build(HERE / n)
