"""Roads built with netconvert for tests, libsumo started on them, and cars held at set
speeds: for checks of what SUMO itself reports against a hand calculation."""

from __future__ import annotations

import subprocess
from pathlib import Path

from atd3_sumo.sumo.binaries import sumo_binary

DT_S = 0.1
CAR = 'length="5" minGap="2.5" sigma="0" maxSpeed="30" accel="3" decel="9" emergencyDecel="9"'


def build_road(d: Path, nodes: str, edges: str, connections: str = "") -> Path:
    """``d/n.net.xml`` from netconvert node, edge and connection XML fragments."""
    (d / "n.nod.xml").write_text(f"<nodes>{nodes}</nodes>")
    (d / "n.edg.xml").write_text(f"<edges>{edges}</edges>")
    (d / "n.con.xml").write_text(f"<connections>{connections}</connections>")
    subprocess.run([sumo_binary("netconvert"), "-n", "n.nod.xml", "-e", "n.edg.xml",
                    "-x", "n.con.xml", "-o", "n.net.xml"], cwd=d, check=True,
                   capture_output=True)
    return d / "n.net.xml"


def start_sumo(net: Path, routes: str):
    """libsumo running ``routes`` on ``net`` (0.1 s steps, collisions only warned)."""
    import libsumo

    rou = net.with_name("n.rou.xml")
    rou.write_text(f'<routes><vType id="car" {CAR}/>{routes}</routes>')
    libsumo.start([sumo_binary("sumo"), "-n", str(net), "-r", str(rou), "--step-length",
                   str(DT_S), "--collision.action", "warn", "--no-step-log", "true",
                   "--no-warnings", "true"])
    return libsumo


def drive_at(sumo, speeds: dict[str, float]) -> None:
    """Each vehicle at its speed, whatever is ahead, and no lane change of its own."""
    for vid, v in speeds.items():
        sumo.vehicle.setSpeedMode(vid, 0)
        sumo.vehicle.setLaneChangeMode(vid, 0)
        sumo.vehicle.setSpeed(vid, v)
