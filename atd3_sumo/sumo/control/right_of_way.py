"""Signals, right of way and merges for learned drivers, by SUMO's own semantics.

A learned driver is commanded under speed mode 32, which turns off every check SUMO's own
drivers make at junctions (TraCI "Change Vehicle State", speed mode bits 3-5: right of way
towards approaching foes, braking for a red light, foes inside the intersection). The
controller makes those checks itself, with what TraCI documents:

- **signals** (``vehicle.getNextTLS``: the next signal's id, link index, distance and state):
  a red (``r``) or red-yellow (``u``) link is a standing leader at the stop line, as long as
  the driver can still stop at its vType's emergencyDecel; a yellow (``y``/``Y``) one is, if
  it can stop at its vType's ``decel`` (SUMO's own yellow rule: brake if braking is
  comfortable, else pass). A driver that has begun to stop for a link keeps stopping for it
  until it turns green (while stopping is possible at all): otherwise a driver could creep
  on towards a yellow line until stopping is no longer comfortable, and then pass it on the
  red that follows. The learned driver keeps control and sees the stop line as the
  standing tail of a queue (NGSIM's drivers saw many); the safe-speed fail-safe guarantees
  the stop;
- **right of way** (``vehicle.getNextLinks``: per upcoming link, whether it has priority):
  a driver approaching a link without priority (a minor road, a roundabout entry, a
  permissive green ``g``, a zipper, an all-way stop) within its braking distance at
  ``decel`` plus ``yield_lead_s`` of driving is handed to SUMO, which decides the gap
  acceptance, until it has crossed the junction (reason ``right_of_way``);
- **foes in the junction**: a driver approaching on a priority link, or inside a junction,
  while a vehicle occupies one of its junction lane's foe lanes (``lane.getInternalFoes``),
  is SUMO's for the step (reason ``junction_foe``), as SUMO's bit 5 would make it yield to
  a foe already inside; so is a driver whose ``getLeader`` answer is a *link leader*: a
  vehicle on another, merging junction lane, whose distance is SUMO's estimate along the
  paths after the merge point (0 or -1 when the two are side by side), not a bumper gap;
  and so is a leader past a merge whose back is still inside the junction (getLeader maps
  that back into the driver's lane, -1 side by side again). Such a step is not observed by
  the learned driver (its window stays as it was).

:class:`SignalEntries` counts entries into a signalised junction on red: a vehicle whose
next signal link changes from one step to the next has passed its stop line in that step,
and the link's state in force during the step (read after it) tells the colour it passed at.
"""

from __future__ import annotations

import numpy as np

RED_STATES = frozenset("ru")
"""Signal link states that forbid passing: red, red-yellow."""
YELLOW_STATES = frozenset("yY")
"""Signal link states that ask to stop where stopping is comfortable: yellow."""
STOP_LINE_PREFIX = "tls:"
"""The trace's ``leader`` of a step whose leader was a signal's stop line: tls:<signal id>."""


def brake_gap_m(speed_mps, decel_mps2):
    """Distance to stop from ``speed_mps`` braking at ``decel_mps2``: v²/(2b), m."""
    v = np.asarray(speed_mps, dtype=np.float64)
    return v * v / (2.0 * np.asarray(decel_mps2, dtype=np.float64))


def stops_at_signal(state, dist_m, speed_mps, decel_mps2, emergency_decel_mps2,
                    stopping=False) -> np.ndarray:
    """Whether a driver treats its next signal's stop line as a standing leader (arrays
    over drivers; ``state`` one character each): red or red-yellow while it can still stop
    at ``emergency_decel_mps2``, yellow while it can stop at ``decel_mps2``, or, for a
    driver already ``stopping`` for this link, at ``emergency_decel_mps2``."""
    state = np.asarray(state, dtype="<U1")
    dist = np.asarray(dist_m, dtype=np.float64)
    red = np.isin(state, sorted(RED_STATES))
    yellow = np.isin(state, sorted(YELLOW_STATES))
    possible = brake_gap_m(speed_mps, emergency_decel_mps2) <= dist
    comfortable = brake_gap_m(speed_mps, decel_mps2) <= dist
    return ((red | (yellow & np.asarray(stopping))) & possible) | (yellow & comfortable)


LINE_TOLERANCE_M = 0.5
"""How much farther than before a signal's line may be, read from a neighbouring lane, for
:class:`SignalEntries` to take a change of link as a lane change, m (lanes' stop lines of
one edge are level, up to their geometry's rounding)."""


def step_reach_m(speed_mps, accel_mps2, dt_s: float):
    """The farthest a vehicle can travel in the coming ``dt_s`` (at its vType's accel), plus
    0.5 m: how near a stop line must be for :class:`SignalEntries` to count a passage, m."""
    return (speed_mps + accel_mps2 * dt_s) * dt_s + 0.5


def link_states(trafficlight):
    """A function (signal id, link index) -> that link's state now, each signal's state
    read once (make one per step)."""
    states: dict[str, str] = {}

    def state_of(tl: str, index: int) -> str:
        if tl not in states:
            states[tl] = trafficlight.getRedYellowGreenState(tl)
        return states[tl][index]

    return state_of


def yield_reach_m(speed_mps, decel_mps2, lead_s: float, margin_m: float):
    """How far before a link without priority (or the end of a lane without continuation)
    SUMO takes the driver over: its braking distance at ``decel_mps2`` plus ``lead_s`` of
    driving plus ``margin_m``, m."""
    v = np.asarray(speed_mps, dtype=np.float64)
    return brake_gap_m(v, decel_mps2) + v * lead_s + margin_m


class SignalEntries:
    """Counts vehicles passing a signal's stop line on red (or red-yellow).

    Call :meth:`update` every step with each vehicle's first ``getNextTLS`` entry (or None)
    read after the step. A vehicle whose entry changed, while the previous one was within
    a step's travel, passed that stop line during the step, at the state its link showed
    then (``state_of(tls, index)``, read after the step: SUMO switches its signals before
    it moves the vehicles). A change farther from the line is a lane change or a new route,
    not a passage; so is a change to another link of the same signal no farther away than
    the line was: a lane change in front of it (each lane has its own link index), which
    SUMO also makes standing, a few decimetres short of the line."""

    def __init__(self):
        self.passed = 0
        """Stop lines passed."""
        self.on_red: list[tuple[str, str, int]] = []
        """(vehicle, signal id, link index) of every passage on red or red-yellow."""
        self._last: dict[str, tuple[str, int, float, float]] = {}

    def update(self, vehicle: str, next_tls, reach_m: float, state_of) -> bool:
        """Record a vehicle's next-signal entry ``next_tls`` ((id, link index, distance m,
        state) or None) and the farthest it can travel in the coming step, ``reach_m``;
        returns whether it passed a stop line on red in the step just made."""
        before = self._last.pop(vehicle, None)
        now = None if next_tls is None else (next_tls[0], int(next_tls[1]))
        if now is not None:
            distance_m = float(next_tls[2])
            self._last[vehicle] = (*now, distance_m - reach_m, distance_m)
        if before is None or before[:2] == now or before[2] > 0:
            return False
        if now is not None and now[0] == before[0] and distance_m <= before[3] + LINE_TOLERANCE_M:
            return False  # the same signal's line, still ahead: a lane change before it
        self.passed += 1
        if state_of(*before[:2]) in RED_STATES:
            self.on_red.append((vehicle, *before[:2]))
            return True
        return False

    def forget(self, vehicle: str) -> None:
        """Drop a vehicle that left the simulation (it passed no stop line by leaving)."""
        self._last.pop(vehicle, None)
