"""Corridor geometry: where a vehicle is along a scenario's main line, in metres.

Zones, ad segments and the hotspot are placed by chainage. It is measured along the
``mainline`` edges in driving order, including the junction-internal lanes between them
(their lengths come from the built network, so chainage is the distance a vehicle drives).
A vehicle on an edge off the main line (an on-ramp) has no chainage (NaN): zones and ad
segments apply to the main line only.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from atd3_sumo.sumo.scenario import Scenario, ScenarioError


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
    """Lanes without any outgoing connection on an edge that is not a route's last edge
    (acceleration lanes): there, SUMO's lane-change model must move the vehicle over."""

    def at(self, edge_id: str, lane_pos_m: float) -> float:
        """Chainage of a lane position, or NaN off the main line."""
        start = self.edge_start_m.get(edge_id)
        return math.nan if start is None else start + lane_pos_m

    @classmethod
    def of(cls, scenario: Scenario) -> Corridor:
        """Measured on the scenario's built network (read with sumolib)."""
        import sumolib

        net = sumolib.net.readNet(str(scenario.net_path), withInternal=True)
        lengths = {e.getID(): e.getLanes()[0].getLength() for e in net.getEdges(True)}
        starts, offset = {}, 0.0
        main = list(scenario.mainline)
        for k, eid in enumerate(main):
            if not net.hasEdge(eid):
                raise ScenarioError(f"scenario {scenario.name}: main-line edge {eid!r} is not "
                                    f"in {scenario.net_path.name}")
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
        last_edges = {spec["edges"][-1] for spec in scenario.routes.values()}
        dead_ends = frozenset(
            lane.getID() for e in net.getEdges(False) if e.getID() not in last_edges
            for lane in e.getLanes() if not lane.getOutgoing())
        return cls(starts, lengths, offset, dead_ends)

    def in_any(self, x_m: float, spans) -> bool:
        """Whether chainage ``x_m`` lies in one of the (start_m, end_m) spans."""
        return any(a.start_m <= x_m < a.end_m for a in spans)
