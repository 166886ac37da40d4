"""Deceleration zones: the speed limit they set along the main line, how that limit binds
vehicles that SUMO drives, and the zone's placement before the hotspot.

- :func:`zone_speed_limit_mps`: the limit at a chainage (the learned drivers' zone
  fail-safe, :mod:`atd3_sumo.sumo.control.failsafe`, keeps under it);
- :class:`ZoneSpeedCaps`: a vehicle SUMO drives (every vehicle that is not learned, and a
  learned one whenever the controller hands it over) has its chosen speed factor lowered so
  that its desired speed stays under the limit, and restored once it has passed. The
  speed factor is the vehicle's own value: unlike ``setMaxSpeed`` it makes no copy of the
  vehicle's vType, so the user's tripinfo and emission outputs keep their type ids;
- :func:`placed_zone`: the scenario's zone moved to end a given time of driving before the
  hotspot (the study that compares placements is :mod:`atd3_sumo.studies.zone_placement`).
  An offset is given in seconds of driving at the zone's speed (the paper advises zones
  "0.3-second-drive distance" before a hotspot): the zone ends ``offset_s * speed_mps``
  metres before the hotspot begins. The zone keeps its length and speed.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from atd3_sumo.sumo.scenario.description import DecelerationZone, Scenario, ScenarioError

PAPER_OFFSET_S = 0.3
"""The paper's advice: a zone 0.3 s of driving before the hotspot."""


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


def zone_speed_limit_mps(zones, x_m):
    """The strictest deceleration-zone limit at chainage ``x_m`` (inf where none applies);
    a float for a scalar, an array for an array of chainages.

    Inside a zone: its speed. Upstream: the braking envelope sqrt(v_z² + 2 b d) (d the
    distance to the zone), so a vehicle that keeps under it decelerates at b at most and
    enters at the zone speed instead of braking at the zone's edge. Off the main line
    (NaN chainage) no zone applies.
    """
    x = np.asarray(x_m, dtype=np.float64)
    limit = np.full(x.shape, math.inf)
    for z in zones:
        upstream = x < z.end_m  # False for NaN
        d = np.maximum(z.start_m - x[upstream], 0.0)
        limit[upstream] = np.minimum(limit[upstream],
                                     np.sqrt(z.speed_mps**2 + 2.0 * z.approach_decel_mps2 * d))
    return float(limit) if limit.ndim == 0 else limit


def in_zone(zones, x_m) -> np.ndarray:
    """Whether each chainage lies inside a zone (NaN: off the main line, never)."""
    x = np.asarray(x_m, dtype=np.float64)
    inside = np.zeros(x.shape, bool)
    for z in zones:
        inside |= (x >= z.start_m) & (x < z.end_m)
    return inside


class ZoneSpeedCaps:
    """Zone caps on the desired speed of vehicles SUMO drives, through their speed factor,
    set only when they change."""

    def __init__(self, zones, sumo=None):
        if sumo is None:
            import libsumo as sumo
        self.sumo = sumo
        self.zones = tuple(zones)
        self._original: dict[str, float] = {}
        self._current: dict[str, float] = {}

    @property
    def capped(self):
        """Vehicles whose speed factor is lowered now (an update may release them)."""
        return self._original.keys()

    def limits_mps(self, x_m: np.ndarray) -> np.ndarray:
        """The zone limit at each chainage (NaN: off the main line, inf), m/s: one
        vectorised call per step for every vehicle :meth:`apply` then caps."""
        return np.atleast_1d(zone_speed_limit_mps(self.zones, np.asarray(x_m, float)))

    def apply(self, vehicle: str, limit: float) -> None:
        """Cap (or release) one vehicle under the zone limit ``limit`` (m/s) on its lane: a
        no-op where no zone limit applies (inf) and the vehicle is not capped."""
        v = self.sumo.vehicle
        original = self._original.get(vehicle)
        if original is None and math.isinf(limit):
            return
        factor = v.getSpeedFactor(vehicle) if original is None else original
        lane_limit = self.sumo.lane.getMaxSpeed(v.getLaneID(vehicle))
        target = min(factor, limit / lane_limit)
        if original is None:
            if target >= factor:  # the envelope does not bind yet
                return
            self._original[vehicle] = factor
        if self._current.get(vehicle) != target:
            v.setSpeedFactor(vehicle, target)
            self._current[vehicle] = target
        if target == factor:  # released: forget until the next zone
            self.forget(vehicle)

    def forget(self, vehicle: str) -> None:
        """Drop a vehicle that left the simulation."""
        self._original.pop(vehicle, None)
        self._current.pop(vehicle, None)
