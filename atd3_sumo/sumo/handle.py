"""The handle a user holds on a running SUMO simulation, and what it tells about itself.

Four kinds reach :class:`~atd3_sumo.sumo.control.learned_drivers.LearnedDrivers`: the
``libsumo`` module (in process), the ``traci`` module over TraCI's socket, the ``traci``
module under ``LIBSUMO_AS_TRACI`` (libsumo's functions under traci's name) and a
``traci.connection.Connection`` (a labelled or second client, as sumo-rl holds). They share
one API of domains (``sumo.vehicle``, ``sumo.simulation``, ...); they differ in whether a
call is a round trip to another process, and in where their exception class lives (a
Connection carries none).
"""

from __future__ import annotations


def round_trips(sumo) -> bool:
    """Whether every call on ``sumo`` is a round trip over TraCI's socket (the pure-Python
    traci client, as a module or a Connection), so that reading many values at once through
    subscriptions pays; False in process (libsumo, also as traci under LIBSUMO_AS_TRACI)."""
    from traci.domain import Domain

    return isinstance(sumo.vehicle, Domain)


def traci_exception(sumo) -> type[Exception]:
    """The class of the errors ``sumo`` raises for a failed command (a vehicle that left,
    an unknown id): libsumo's own in process, traci's over the socket."""
    own = getattr(sumo, "TraCIException", None)
    if own is not None:
        return own
    from traci.exceptions import TraCIException

    return TraCIException
