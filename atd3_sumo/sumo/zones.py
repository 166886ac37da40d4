"""Deceleration-zone placement: the scenario's zone moved to end a given time of driving
before the hotspot (the study that compares placements is
:mod:`atd3_sumo.studies.zone_placement`).

An offset is given in seconds of driving at the zone's speed (the paper advises zones
"0.3-second-drive distance" before a hotspot): the zone ends ``offset_s * speed_mps`` metres
before the hotspot begins. The zone keeps its length and speed.
"""

from __future__ import annotations

from dataclasses import replace

from atd3_sumo.sumo.scenario import DecelerationZone, Scenario, ScenarioError

PAPER_OFFSET_S = 0.3
"""The paper's advice: a zone 0.3 s of driving before the hotspot."""
DEFAULT_OFFSETS_S = (PAPER_OFFSET_S, 1.0, 2.0, 3.0, 5.0, 7.5, 10.0)
"""Placements a study compares by default: zone end before the hotspot, s of driving."""


def placed_zone(scenario: Scenario, offset_s: float) -> DecelerationZone:
    """The scenario's first zone moved to end ``offset_s`` of driving before the hotspot."""
    if scenario.hotspot is None or not scenario.zones:
        raise ScenarioError(f"scenario {scenario.name} needs a hotspot and a zone to place")
    if not offset_s >= 0:
        raise ValueError(f"offset {offset_s} s must not be negative")
    zone = scenario.zones[0]
    end = scenario.hotspot.position_m - offset_s * zone.speed_mps
    if end - zone.length_m < 0:
        raise ValueError(f"offset {offset_s} s puts the zone before the start of the road")
    return replace(zone, start_m=end - zone.length_m)
