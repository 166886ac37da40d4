"""Corridor geometry: where a vehicle is along a scenario's main line, in metres.

Zones, ad segments and the hotspot are placed by chainage. It is measured along the
``mainline`` edges in driving order, including the junction-internal lanes between them
(their lengths come from the built network, so chainage is the distance a vehicle drives).
A vehicle on an edge off the main line (an on-ramp) has no chainage (NaN): zones and ad
segments apply to the main line only.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from itertools import pairwise
from pathlib import Path

from atd3_sumo.sumo.scenario.description import Scenario, ScenarioError


def read_net(path):
    """A SUMO network read with sumolib (internal lanes too), once per file version: the
    overlay, the corridor and the controller's set-up share the one reading."""
    p = Path(path).resolve()
    return _read_net(str(p), p.stat().st_mtime_ns)


@functools.lru_cache(maxsize=2)
def _read_net(path: str, mtime_ns: int):
    import sumolib

    return sumolib.net.readNet(path, withInternal=True)


@dataclass(frozen=True)
class Corridor:
    """Where vehicles are along the main line, and which lanes end without continuation."""

    edge_start_m: dict
    """Edge id (internal ones ':node_k' too) -> chainage of its start, m."""
    edge_length_m: dict
    """Every edge of the network -> length of its first lane, m."""
    total_m: float
    """Length of the whole main line, m (a ring's circumference)."""
    dead_end_lanes: frozenset
    """Lanes without any outgoing connection on an edge that has some (acceleration lanes,
    lanes that end before a junction): there, SUMO's lane-change model must move the vehicle
    over. An edge without any continuation is where routes end, not a dead end."""

    def at(self, edge_id: str, lane_pos_m: float) -> float:
        """Chainage of a lane position, or NaN off the main line."""
        start = self.edge_start_m.get(edge_id)
        return math.nan if start is None else start + lane_pos_m

    @classmethod
    def of(cls, scenario: Scenario) -> Corridor:
        """Measured on the scenario's built network (read with sumolib)."""
        net = read_net(scenario.net_path)
        lengths = {e.getID(): e.getLanes()[0].getLength() for e in net.getEdges(True)}
        starts, offset = {}, 0.0
        main = list(scenario.mainline)
        _check_edges(scenario, net)
        for k, eid in enumerate(main):
            starts[eid] = offset
            offset += lengths[eid]
            following = main[k + 1] if k + 1 < len(main) else None
            if following is None and main[0] in {e.getID() for e in
                                                 net.getEdge(eid).getOutgoing()}:
                following = main[0]  # a ring closes on itself
            if following is None:
                continue
            conns = net.getEdge(eid).getOutgoing().get(net.getEdge(following), [])
            if not conns:
                raise ScenarioError(f"scenario {scenario.name}: main-line edges {eid} -> "
                                    f"{following} are not connected")
            via = conns[0].getViaLaneID()
            if via:
                internal = via.rsplit("_", 1)[0]
                starts[internal] = offset
                offset += net.getLane(via).getLength()
        dead_ends = frozenset(
            lane.getID() for e in net.getEdges(False) if e.getOutgoing()
            for lane in e.getLanes() if not lane.getOutgoing())
        check_chainages(scenario, offset)
        return cls(starts, lengths, offset, dead_ends)


def _check_edges(scenario: Scenario, net) -> None:
    """Main-line and route edges exist in the network, and each route's edges connect."""
    where = f"scenario {scenario.name} ({scenario.net_path.name})"
    for eid in scenario.mainline:
        if not net.hasEdge(eid):
            raise ScenarioError(f"{where}: main-line edge {eid!r} is not in the network")
    for rid, spec in scenario.routes.items():
        edges = list(spec["edges"])
        for eid in edges:
            if not net.hasEdge(eid):
                raise ScenarioError(f"{where}: route {rid!r} has edge {eid!r}, which is not in "
                                    "the network")
        pairs = list(pairwise(edges))
        if spec.get("repeat"):
            pairs.append((edges[-1], edges[0]))
        for a, b in pairs:
            if net.getEdge(b) not in net.getEdge(a).getOutgoing():
                raise ScenarioError(f"{where}: route {rid!r} goes from edge {a!r} to {b!r}, "
                                    "which are not connected")


def check_chainages(scenario: Scenario, total_m: float) -> None:
    """Zones, ad segments and the hotspot lie on the main line (0 .. total_m)."""
    spans = [(f"zone {z.start_m:g}..{z.end_m:g} m", z.end_m) for z in scenario.zones]
    spans += [(f"ad segment {a.start_m:g}..{a.end_m:g} m", a.end_m) for a in scenario.ad_segments]
    if scenario.hotspot is not None:
        h = scenario.hotspot
        spans.append((f"hotspot {h.position_m:g}..{h.position_m + h.length_m:g} m",
                      h.position_m + h.length_m))
    for what, end_m in spans:
        if end_m > total_m + 1e-6:
            raise ScenarioError(f"scenario {scenario.name}: {what} ends beyond the end of the "
                                f"main line ({total_m:.1f} m)")
