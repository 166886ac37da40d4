"""Scenario effects on vehicles that SUMO's own car-following model moves.

That is every vehicle that is not a learned driver, and a learned vehicle whenever the
controller has handed it to SUMO (warm-up, no leader, acceleration lane):

- deceleration zones: the vehicle's maximum speed is capped at the zone limit (with its
  braking envelope upstream, :func:`~atd3_sumo.sumo.scenario.zone_speed_limit_mps`) and
  restored once it has passed; SUMO's model then brakes within its own ``decel``;
- ad segments (SUMO-driven vehicles only, and only those that carry SUMO's driverstate
  device, as the shipped scenarios' 'sumo' vType does): glances lower the driverstate
  awareness (:mod:`atd3_sumo.sumo.distraction`).
"""

from __future__ import annotations

import math

from atd3_sumo.sumo.distraction import GLANCE_AWARENESS, GlanceProcess
from atd3_sumo.sumo.geometry import Corridor
from atd3_sumo.sumo.scenario import Scenario, zone_speed_limit_mps

AWARENESS_PARAM = "device.driverstate.awareness"


class MaxSpeedCaps:
    """Zone caps on vehicles' maximum speed, set only when they change."""

    def __init__(self, zones, sumo=None):
        if sumo is None:
            import libsumo as sumo
        self.sumo = sumo
        self.zones = tuple(zones)
        self._original: dict[str, float] = {}
        self._current: dict[str, float] = {}

    @property
    def capped(self):
        """Vehicles whose maximum speed is capped now (an update may release them)."""
        return self._original.keys()

    def update(self, vehicle: str, x_m: float) -> None:
        """Cap (or release) one vehicle at chainage ``x_m``."""
        self.apply(vehicle, zone_speed_limit_mps(self.zones, x_m))

    def apply(self, vehicle: str, limit: float) -> None:
        """Cap (or release) one vehicle under the zone limit ``limit`` (m/s) at its place: a
        no-op where no zone limit applies (inf) and the vehicle is not capped."""
        libsumo = self.sumo
        original = self._original.get(vehicle)
        if original is None:
            if math.isinf(limit):
                return
            original = libsumo.vehicle.getMaxSpeed(vehicle)
            if limit >= original:  # the envelope does not bind yet
                return
            self._original[vehicle] = original
        target = min(limit, original)
        if self._current.get(vehicle) != target:
            libsumo.vehicle.setMaxSpeed(vehicle, target)
            self._current[vehicle] = target
        if target == original:  # released: forget until the next zone
            self.forget(vehicle)

    def forget(self, vehicle: str) -> None:
        """Drop a vehicle that left the simulation."""
        self._original.pop(vehicle, None)
        self._current.pop(vehicle, None)


class SumoDriverEffects:
    """Applies zones and ad-segment glances to SUMO-driven vehicles each step."""

    def __init__(self, scenario: Scenario, corridor: Corridor, caps: MaxSpeedCaps,
                 dt_s: float, seed: int, sumo=None):
        self.sumo = caps.sumo if sumo is None else sumo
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
        libsumo = self.sumo
        v = libsumo.vehicle
        present = {vid for edge in self.edges for vid in libsumo.edge.getLastStepVehicleIDs(edge)
                   if vid in self._sumo_ids}
        for vid in sorted(present | self._seen):
            if vid not in present:  # left the scanned edges: release
                x = math.nan
            else:
                x = self.corridor.at(v.getRoadID(vid), v.getLanePosition(vid))
            try:
                self.caps.update(vid, x)
                glancing = self.glances.update(vid, x, v.getSpeed(vid)) \
                    if vid in present and vid in self._distractible else False
                if self._aware.get(vid, True) == glancing:
                    v.setParameter(vid, AWARENESS_PARAM,
                                   str(GLANCE_AWARENESS if glancing else 1.0))
                    self._aware[vid] = not glancing
            except libsumo.TraCIException:  # arrived during the step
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
