"""Scenario effects on vehicles that SUMO's own car-following model moves.

That is every vehicle that is not a learned driver, and a learned vehicle whenever the
controller has handed it to SUMO (warm-up, no leader, acceleration lane):

- deceleration zones: the vehicle's desired speed is capped at the zone limit (with its
  braking envelope upstream, :class:`~atd3_sumo.sumo.scenario.zones.ZoneSpeedCaps`) and restored
  once it has passed; SUMO's model then brakes within its own ``decel``;
- ad segments (SUMO-driven vehicles only, and only those that carry SUMO's driverstate
  device, as the shipped scenarios' 'sumo' vType does): glances lower the driverstate
  awareness (:mod:`atd3_sumo.sumo.control.distraction`).
"""

from __future__ import annotations

import math

from atd3_sumo.sumo.control.distraction import GLANCE_AWARENESS, GlanceProcess
from atd3_sumo.sumo.handle import traci_exception
from atd3_sumo.sumo.scenario.description import Scenario
from atd3_sumo.sumo.scenario.geometry import Corridor
from atd3_sumo.sumo.scenario.zones import ZoneSpeedCaps

AWARENESS_PARAM = "device.driverstate.awareness"


class SumoDriverEffects:
    """Applies zones and ad-segment glances to SUMO-driven vehicles each step."""

    def __init__(self, scenario: Scenario, corridor: Corridor, caps: ZoneSpeedCaps,
                 dt_s: float, seed: int, sumo=None):
        self.sumo = caps.sumo if sumo is None else sumo
        self._error = traci_exception(self.sumo)
        self.corridor = corridor
        self.caps = caps
        self.glances = GlanceProcess(scenario.ad_segments, dt_s, seed)
        self._aware: dict[str, bool] = {}
        # Only main-line edges that can hold a vehicle affected by a zone (or its braking
        # envelope, up to a 40 m/s approach) or an ad segment are scanned.
        spans = [(a.start_m, a.end_m) for a in scenario.ad_segments]
        spans += [(z.start_m - (40.0**2 - z.speed_mps**2) / (2 * z.approach_decel_mps2),
                   z.end_m + 1.0) for z in scenario.zones]
        self.edges = sorted(
            e for e, start in corridor.edge_start_m.items()
            if any(start < hi and start + corridor.edge_length_m[e] > lo for lo, hi in spans))
        self._seen: set[str] = set()
        self._sumo_ids: set[str] = set()
        self._distractible: set[str] = set()

    def sync(self, arrived, sumo_departed) -> None:
        """Forget the vehicles that arrived in the last step; track the SUMO-driven ones
        that departed in it (those with a driverstate device can be distracted)."""
        for vid in arrived:
            self.forget(vid)
        self._sumo_ids.update(sumo_departed)
        if self.glances.segments:
            get = self.sumo.vehicle.getParameter
            self._distractible.update(v for v in sumo_departed
                                      if get(v, "has.driverstate.device") == "true")

    def step(self) -> None:
        """Update every SUMO-driven vehicle on the scanned edges."""
        sumo = self.sumo
        v = sumo.vehicle
        present = {vid for edge in self.edges for vid in sumo.edge.getLastStepVehicleIDs(edge)
                   if vid in self._sumo_ids}
        order = sorted(present | self._seen)
        # NaN for a vehicle that left the scanned edges: released
        xs = [self.corridor.at(v.getRoadID(vid), v.getLanePosition(vid)) if vid in present
              else math.nan for vid in order]
        for vid, x, limit in zip(order, xs, self.caps.limits_mps(xs).tolist(), strict=True):
            try:
                self.caps.apply(vid, limit)
                glancing = self.glances.update(vid, x, v.getLaneIndex(vid), v.getSpeed(vid)) \
                    if vid in present and vid in self._distractible else False
                if self._aware.get(vid, True) == glancing:
                    v.setParameter(vid, AWARENESS_PARAM,
                                   str(GLANCE_AWARENESS if glancing else 1.0))
                    self._aware[vid] = not glancing
            except self._error:  # arrived during the step
                self.forget(vid)
                continue
        self._seen = present

    def forget(self, vehicle: str) -> None:
        """Drop everything kept about a vehicle that left the simulation."""
        self._sumo_ids.discard(vehicle)
        self._distractible.discard(vehicle)
        self.caps.forget(vehicle)
        self.glances.forget(vehicle)
        self._aware.pop(vehicle, None)
