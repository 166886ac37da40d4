"""Which vehicles are learned drivers: chosen once per vehicle, at its departure.

Three ways, combinable (a vehicle is learned if any of them says so):

- by vType: every vehicle of the named vTypes (as SUMO's own simpla selects);
- by SUMO's device convention: ``<param key="has.atd3.device" value="true"/>`` on the
  vehicle's vType (read from SUMO), or on the vehicle or its flow in the route files (SUMO
  answers a ``has.*.device`` query with whether the device exists, so those params are
  read from the files: :func:`atd3_sumo.sumo.scenario.sumocfg.scan_routes`);
- by share: a seeded fraction of all the other vehicles. The draw of a vehicle depends only
  on the seed and its id, never on the order of departures or on the rest of the run, so a
  vehicle is learned in every placement of a paired study or in none (common random
  numbers).

The selection reads the vehicle's vType id at departure: SUMO renames it to '<type>@<id>'
once a vehicle's own parameters are changed (a zone cap, for instance).
"""

from __future__ import annotations

import hashlib
import math
from dataclasses import dataclass

DEVICE_PARAM = "has.atd3.device"
"""The vehicle or vType parameter that marks learned drivers (value 'true')."""


@dataclass(frozen=True)
class LearnedSelection:
    """How learned drivers are chosen among the departing vehicles."""

    vtypes: tuple[str, ...] = ()
    """vType ids whose every vehicle is learned."""
    share: float | None = None
    """Seeded fraction of the remaining vehicles that are learned too; None = none."""
    seed: int = 0
    """Seed of the share draw."""
    device_param: bool = True
    """Whether the ``has.atd3.device`` parameter marks learned drivers."""

    def __post_init__(self):
        object.__setattr__(self, "vtypes", tuple(self.vtypes))
        if self.share is not None and (math.isnan(self.share) or not 0.0 <= self.share <= 1.0):
            raise ValueError(f"learned share {self.share} is outside [0, 1]")

    def reason(self, sumo, vehicle: str, marked=frozenset()) -> str:
        """Why a vehicle that just departed is learned ('vtype', 'device', 'share'), or ''
        if it is not. ``sumo``: the libsumo or traci module driving the simulation;
        ``marked``: vehicle and flow ids whose route-file entry carries the device param."""
        vtype = sumo.vehicle.getTypeID(vehicle)
        if vtype in self.vtypes:
            return "vtype"
        if self.device_param and (
                vehicle in marked or vehicle.rpartition(".")[0] in marked
                or sumo.vehicletype.getParameter(vtype, DEVICE_PARAM).lower() == "true"):
            return "device"
        if self.share is not None and share_draw(self.seed, vehicle) < self.share:
            return "share"
        return ""


def share_draw(seed: int, vehicle: str) -> float:
    """A uniform number in [0, 1) fixed by the seed and the vehicle id alone."""
    digest = hashlib.blake2b(f"{int(seed)}:{vehicle}".encode(), digest_size=8).digest()
    return int.from_bytes(digest, "big") / 2.0**64
