"""The per-vehicle calls of the learned drivers' step, bound once per run.

libsumo's Python layer wraps every C++ function in a Python function that only forwards
its arguments (``vehicle.getSpeed(id)`` calls ``_libsumo.vehicle_getSpeed(id)``). Measured
on the 1000-vehicle benchmark ring, ``getSpeed`` costs 0.34 µs through the wrapper and
0.20 µs without it; the controller makes five such calls per learned vehicle-step, and the
conflict meter two or three per vehicle. With libsumo they call the functions beneath the
wrappers; with traci (a run watched in sumo-gui) traci's methods.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

_RAW = {"speed": "vehicle_getSpeed", "lane": "vehicle_getLaneID",
        "lane_position": "vehicle_getLanePosition", "leader": "vehicle_getLeader",
        "set_acceleration": "vehicle_setAcceleration"}
_WRAPPED = {"speed": "getSpeed", "lane": "getLaneID", "lane_position": "getLanePosition",
            "leader": "getLeader", "set_acceleration": "setAcceleration"}


@dataclass(frozen=True)
class VehicleCalls:
    """The vehicle functions the controller calls for every learned vehicle and step."""

    speed: Callable[[str], float]
    """Vehicle id -> speed, m/s."""
    lane: Callable[[str], str]
    """Vehicle id -> lane id ('' while teleporting)."""
    lane_position: Callable[[str], float]
    """Vehicle id -> position of the front bumper along its lane, m."""
    leader: Callable[[str, float], object]
    """(vehicle id, look-ahead m) -> (leader id, gap minus minGap m); no leader: a falsy
    value or an empty leader id."""
    set_acceleration: Callable[[str, float, float], None]
    """(vehicle id, acceleration m/s², duration s)."""


def vehicle_calls(sumo) -> VehicleCalls:
    """The calls of ``sumo`` (the libsumo or traci module): libsumo's unwrapped functions
    where it has them, the module's own methods otherwise."""
    raw = getattr(sumo, "_libsumo", None)
    if raw is not None and all(hasattr(raw, name) for name in _RAW.values()):
        return VehicleCalls(**{k: getattr(raw, name) for k, name in _RAW.items()})
    return VehicleCalls(**{k: getattr(sumo.vehicle, name) for k, name in _WRAPPED.items()})
