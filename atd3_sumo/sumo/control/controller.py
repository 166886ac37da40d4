"""The libsumo controller of learned drivers: one batched actor pass per 0.1 s step.

Each step (called right after ``simulationStep``, so every value read describes the state
SUMO has just reached and writes to its FCD output for the same time) runs four phases, each
on arrays over the learned vehicles in ascending id order:

1. **observe**: new learned vehicles (chosen at departure by a
   :class:`~atd3_sumo.sumo.scenario.selection.LearnedSelection`) get a slot, departed ones free
   theirs; for each, read speed, lane, lane position, allowed speed (``getAllowedSpeed``:
   the limit times its speed factor) and leader (``getLeader``'s distance + the follower's
   minGap = the bumper-to-bumper gap, as in the training data); signals, right of way and
   merges are checked (:mod:`atd3_sumo.sumo.control.right_of_way`: a red signal's stop line
   becomes a standing leader, a merging foe's distance is never taken for a gap); the
   lane's edge, chainage offset, length and dead-end flag come from a per-lane cache; the
   rolling windows of T observations (one (slots, T, 3) array, built by
   :func:`atd3_sumo.observation.make_observation`) take the new observation, except for
   drivers glancing at an advertisement, who keep their stale observations;
2. **decide**: every driver that is *ready* has its newest observation tested against the
   policy's training envelope (:class:`atd3_sumo.envelope.TrainingEnvelope`); the ready
   ones (inside, or all under ``envelope='allow'``) are decided by ONE ``Policy.act`` call;
   the fail-safes (:mod:`atd3_sumo.sumo.control.failsafe`) bound the result, with the vehicle's
   own vType parameters (accel, emergencyDecel, maxSpeed; minGap enters the gap and, times
   the factor of SUMO's collision rule in force (:mod:`atd3_sumo.sumo.control.collision_rule`), the
   gap the driver never closes below; decel the yellow rule and the count of hard braking)
   and SUMO's position update (Euler or ballistic);
3. **command**: the applied acceleration is sent with ``setAcceleration(id, a, dt)`` under
   speed mode 32 (every SUMO check off, right of way inside junctions disregarded too),
   which SUMO applies exactly: v(t+dt) = v + a·dt; a driver that is not ready is handed to
   SUMO (its own speed mode again, 31 by default: its vType's model drives);
4. **record**: the step's trace columns (one entry per learned vehicle in the network).

Life cycle (the reason is written to the trace):
- ``warmup``: a vehicle enters with an empty window; SUMO drives it for its first T steps
  while the window fills with real observations (the actor never sees invented history);
- ``no_leader``: no leader within ``lookahead_m`` (the model never saw free flow: NGSIM
  pairs have gaps under 120 m); the window is cleared, and a new leader starts a new warm-up;
- ``lane_end``: nearing the end of a lane without continuation (an acceleration lane, a
  lane that drops) SUMO drives, so that its lane-change model merges the vehicle or stops
  it at the end: from the same reach as before a link without priority (braking distance
  plus ``yield_lead_s`` plus ``yield_margin_m``); farther back the driver follows its
  leader as anywhere (SUMO changes its lane whoever drives); the window keeps filling;
- ``right_of_way``: approaching a link without priority, and through its junction, SUMO
  drives and decides the gap acceptance; ``junction_foe``: a foe inside the junction, or a
  merging foe as the leader (its distance is no bumper gap, and is not observed);
- ``out_of_envelope``: the newest observation lies outside the training envelope's box;
  ``uncertain``: an ensemble's members disagree beyond the policy's calibrated spread
  threshold (:class:`atd3_sumo.envelope.SpreadThreshold`); which of the two tests applies
  is ``ControllerConfig.envelope_rule``; SUMO drives for this step (``envelope='allow'``
  keeps learned control and only counts it);
- ``invalid_action``: the actor returned NaN or inf; SUMO drives for this step;
- ``too_close``: under the ballistic update, nearer SUMO's collision gap than any commanded
  speed can keep (:func:`~atd3_sumo.sumo.control.failsafe.can_keep_gap`: a vehicle SUMO
  braked to just beyond it and would hand back, or one cut in on that near); SUMO, whose
  models can stop within a step, drives for this step;
- where the window breaks, it is kept: after a change of leader (a cut-in, a leader that
  changes lane or turns off) or of lane (the driver's own lane change) the driver remembers
  what it saw, and the jump in gap and ΔV is what attention has to deal with, as for a
  human driver; both are counted (:attr:`LearnedDriverController.window_breaks`);
- junction-internal lanes are driven like any lane (getLeader looks across junctions, so
  crossing a junction breaks nothing); their chainage is measured too, so zones and ads
  stay continuous there.

Faults are survived and counted in :attr:`LearnedDriverController.faults`: a vehicle that
leaves (SUMO's arrived list: wherever its route ends, or removed) is dropped, and counted
as removed when SUMO listed it among the step's colliding vehicles, or when it vanishes
while being read; one off the road (teleporting) has no row for that step (SUMO's FCD has
none either); a leader that vanishes between the leader query and its speed read counts as
no leader. Every driver's allowed speed is read at every step, so a variableSpeedSign or a
lane speed set by the user's own code binds learned drivers as it binds SUMO's (the shipped
scenarios' zones act through speed-factor caps and the zone fail-safe instead, never lane
speeds).

Every libsumo call goes through ``sumo``, the handle on the simulation
(:mod:`atd3_sumo.sumo.handle`): libsumo, traci (over the socket, as a run watched in
sumo-gui, or under LIBSUMO_AS_TRACI) or a traci Connection (one API). Over the socket,
where every call is a round trip to SUMO, each learned vehicle is subscribed at registration to what
the observe phase reads of it (speed, lane, lane position, allowed speed, leader), so a step
reads them all in one round trip.
"""

from __future__ import annotations

import bisect
import math
from collections import Counter
from dataclasses import dataclass, field

import numpy as np

from atd3_sumo.models.actors import attention_entropy
from atd3_sumo.observation import N_FEATURES, make_observation
from atd3_sumo.policy_file import Policy, PolicyOutput
from atd3_sumo.sumo.control.collision_rule import CollisionRule
from atd3_sumo.sumo.control.distraction import GlanceProcess
from atd3_sumo.sumo.control.failsafe import FailSafeConfig, apply_failsafes, can_keep_gap
from atd3_sumo.sumo.control.right_of_way import (
    STOP_LINE_PREFIX,
    SignalEntries,
    link_states,
    step_reach_m,
    stops_at_signal,
    yield_reach_m,
)
from atd3_sumo.sumo.handle import round_trips, traci_exception
from atd3_sumo.sumo.scenario.description import Scenario
from atd3_sumo.sumo.scenario.geometry import Corridor
from atd3_sumo.sumo.scenario.zones import ZoneSpeedCaps, in_zone, zone_speed_limit_mps

LEARNED_SPEED_MODE = 32
"""All of SUMO's speed checks off, so setAcceleration is applied exactly."""
SUMO_SPEED_MODE = 31
"""SUMO's default: its own model drives, within its safety rules."""
OBSERVED_VARS = (0x40, 0x51, 0x56, 0x68, 0xb7)
"""TraCI variables the observe phase reads of a learned vehicle, in the order of
LearnedDriverController._getters: speed, lane, lane position, leader, allowed speed
(traci.constants VAR_SPEED, VAR_LANE_ID, VAR_LANEPOSITION, VAR_LEADER,
VAR_ALLOWED_SPEED)."""
ENVELOPE_MODES = ("handover", "allow")
"""What happens to a decision outside the training envelope: SUMO drives that step, or
learned control is kept (and counted)."""
ENVELOPE_RULES = ("auto", "box", "spread", "both")
"""Which decisions are outside: the newest observation outside the training envelope's box
('box'), the ensemble's members disagreeing beyond the policy's calibrated spread threshold
('spread', reason ``uncertain``), either ('both'); 'auto': 'spread' for a policy that has a
threshold, else 'box'."""


def envelope_rule(rule: str, policy: Policy) -> str:
    """The rule ``rule`` means for ``policy``: 'box', 'spread' or 'both'; a spread rule for
    a policy without a threshold is a ValueError saying why."""
    if rule not in ENVELOPE_RULES:
        raise ValueError(f"envelope rule {rule!r} is not one of {ENVELOPE_RULES}")
    if rule == "auto":
        return "box" if policy.spread_threshold is None else "spread"
    if rule != "box" and policy.spread_threshold is None:
        why = ("a single network has no spread" if policy.members == 1
               else "this ensemble was written without a spread threshold")
        raise ValueError(f"envelope rule {rule!r} needs an ensemble policy with a calibrated "
                         f"spread threshold: {why} (use 'box')")
    return rule


@dataclass(frozen=True)
class ControllerConfig:
    """How learned drivers are controlled."""

    lookahead_m: float = 120.0
    """A leader farther than this (bumper to bumper) is no leader: SUMO drives, m."""
    failsafe: FailSafeConfig = field(default_factory=FailSafeConfig)
    """Bounds on every learned acceleration."""
    envelope: str = "handover"
    """Decisions outside the policy's training envelope: 'handover' (SUMO drives that step,
    reason out_of_envelope or uncertain) or 'allow' (learned control, counted)."""
    envelope_rule: str = "auto"
    """Which decisions are outside (:data:`ENVELOPE_RULES`): the box of training values,
    the ensemble's spread, or both; 'auto' takes the spread where the policy has one."""
    yield_lead_s: float = 2.0
    """SUMO takes a driver over this long (at its speed) before its braking distance to a
    link without priority or to the end of a lane without continuation, s
    (:mod:`atd3_sumo.sumo.control.right_of_way`)."""
    yield_margin_m: float = 5.0
    """... plus this distance, m."""

    def __post_init__(self):
        if self.envelope not in ENVELOPE_MODES:
            raise ValueError(f"envelope mode {self.envelope!r} is not one of {ENVELOPE_MODES}")
        if self.envelope_rule not in ENVELOPE_RULES:
            raise ValueError(f"envelope rule {self.envelope_rule!r} is not one of "
                             f"{ENVELOPE_RULES}")
        if not (self.yield_lead_s >= 0 and self.yield_margin_m >= 0):
            raise ValueError(f"yield_lead_s {self.yield_lead_s} and yield_margin_m "
                             f"{self.yield_margin_m} must not be negative")


class LearnedDriverController:
    """Drives the learned vehicles (registered at departure) with one policy."""

    def __init__(self, policy: Policy, scenario: Scenario, corridor: Corridor,
                 caps: ZoneSpeedCaps, seed: int, dt_s: float = 0.1,
                 config: ControllerConfig | None = None, sumo=None,
                 collision_rule: CollisionRule | None = None, ballistic: bool = False):
        """``collision_rule``: SUMO's rule in force (None: SUMO's defaults for every vType:
        its minGap is the collision gap); ``ballistic``: SUMO's position update."""
        if abs(policy.dt_s - dt_s) > 1e-9:
            raise ValueError(f"the policy was trained at {policy.dt_s} s steps, the "
                             f"simulation steps {dt_s} s")
        if sumo is None:
            import libsumo as sumo
        self.sumo = sumo
        self.policy = policy
        self.scenario = scenario
        self.corridor = corridor
        self.caps = caps
        self.config = config or ControllerConfig()
        self.rule = envelope_rule(self.config.envelope_rule, policy)
        """The envelope rule in force: 'box', 'spread' or 'both'."""
        self.collision_rule = collision_rule or CollisionRule()
        self.ballistic = bool(ballistic)
        self.dt_s = float(dt_s)
        self.T = policy.history_steps
        self.glances = GlanceProcess(scenario.ad_segments, dt_s, seed)
        self.faults: Counter = Counter()
        """Faults survived: removed_vehicles (removed by SUMO after a collision),
        vanished_vehicles (gone while being read), off_road_vehicle_steps (teleporting),
        leader_vanished."""
        self.signals = SignalEntries()
        """Stop lines the learned vehicles passed, and those passed on red."""
        self.red_entries: list[tuple[str, str, int, float, str]] = []
        """(vehicle, signal, link index, time s, who drove: 'learned' or 'sumo') of every
        learned vehicle's passage of a stop line on red."""
        self._has_signals = sumo.trafficlight.getIDCount() > 0
        self._subscribes = round_trips(sumo)  # then read a step in one round trip
        self._error = traci_exception(sumo)
        self._time_s = math.nan  # of the step being made
        self._interval_s = self.dt_s  # until the next step
        self._lane_path: dict[str, tuple] = {}  # internal lane -> it and its internal successors
        self._lane_foes: dict[str, tuple] = {}  # internal lane -> its internal foe lanes
        self._merges: dict[tuple, bool] = {}  # (junction path, lane) -> a foe merges into it
        self._leader_decel: dict[str, float] = {}  # vehicle -> its apparent decel, m/s²
        self.window_breaks: Counter = Counter()
        """Observations after which the window was kept across a break: leader_changes
        (another leader than the step before), lane_changes (another lane of the same
        edge)."""
        # per-slot state; a vehicle keeps its slot from departure to arrival
        self._slot: dict[str, int] = {}
        self._free: list[int] = []
        self._ids: list[str] = []  # ascending
        self._order: tuple[np.ndarray, np.ndarray] | None = None  # (ids, slots), cached
        self._alloc(64)
        # per-lane cache: lane id -> code; arrays indexed by code
        self._lane_code: dict[str, int] = {}
        self._lane_cols: dict[str, list] = {"lane": [], "edge": [], "start_m": [],
                                            "length_m": [], "dead_end": [], "internal": [],
                                            "index": []}
        self._lanes: dict[str, np.ndarray] = {}

    def _alloc(self, capacity: int) -> None:
        old = getattr(self, "window", None)
        n_old = 0 if old is None else len(old)
        grown = {
            "window": np.zeros((capacity, self.T, N_FEATURES), np.float32),
            "filled": np.zeros(capacity, np.int64),
            "min_gap_m": np.zeros(capacity),
            "collision_gap_m": np.zeros(capacity),
            "decel_mps2": np.zeros(capacity),
            "emergency_decel_mps2": np.zeros(capacity),
            "accel_mps2": np.zeros(capacity),
            "yielding": np.zeros(capacity, bool),
            "max_speed_mps": np.zeros(capacity),
            "last_leader": np.full(capacity, "", dtype=object),
            "stopping_for": np.full(capacity, "", dtype=object),
            "learned_mode": np.zeros(capacity, bool),
            "own_speed_mode": np.full(capacity, SUMO_SPEED_MODE, np.int64),
            "glance_left": np.zeros(capacity, np.int64),
            "last_lane": np.full(capacity, -1, np.int64),
            "driver_z": np.zeros((capacity, max(self.policy.driver_dim, 1)), np.float32),
        }
        for name, arr in grown.items():
            if n_old:
                arr[:n_old] = getattr(self, name)
            setattr(self, name, arr)
        self._free.extend(range(capacity - 1, n_old - 1, -1))

    # -- life cycle -------------------------------------------------------------------

    @property
    def vehicles(self) -> list[str]:
        """Learned vehicles being tracked, ascending."""
        return list(self._ids)

    def register(self, vehicle: str, z: np.ndarray | None = None) -> None:
        """Start tracking a learned vehicle (idempotent); its vType's parameters are read
        now, before any zone cap changes its maximum speed. ``z``: who drives it, for a
        driver-conditioned policy (None: the unknown driver, z = 0)."""
        v = self.sumo.vehicle
        if vehicle in self._slot:
            return
        if not self._free:
            self._alloc(2 * len(self.window))
        s = self._free.pop()
        self._slot[vehicle] = s
        self.window[s] = 0.0
        self.filled[s] = 0
        self.min_gap_m[s] = v.getMinGap(vehicle)
        self.collision_gap_m[s] = self.min_gap_m[s] * self.collision_rule.factor(
            v.getTypeID(vehicle))[0]
        self.decel_mps2[s] = v.getDecel(vehicle)
        self.emergency_decel_mps2[s] = v.getEmergencyDecel(vehicle)
        self.accel_mps2[s] = v.getAccel(vehicle)
        self.max_speed_mps[s] = v.getMaxSpeed(vehicle)
        self.own_speed_mode[s] = v.getSpeedMode(vehicle)
        self.learned_mode[s] = False
        self.yielding[s] = False
        self.glance_left[s] = 0
        self.last_lane[s] = -1
        self.last_leader[s] = ""
        self.stopping_for[s] = ""
        self.driver_z[s] = 0.0 if z is None else z
        if self._subscribes:
            import traci.constants as tc

            v.subscribe(vehicle, OBSERVED_VARS, parameters={
                tc.VAR_LEADER: ("d", self.config.lookahead_m)})
        bisect.insort(self._ids, vehicle)
        self._order = None

    def forget(self, vehicle: str) -> None:
        """Stop tracking a vehicle that left the simulation (idempotent)."""
        s = self._slot.pop(vehicle, None)
        if s is None:
            return
        self._free.append(s)
        del self._ids[bisect.bisect_left(self._ids, vehicle)]
        self._order = None
        self.caps.forget(vehicle)
        self.signals.forget(vehicle)

    def release(self) -> None:
        """Give every tracked vehicle back to SUMO with the speed mode it had when it was
        registered (the vehicles stay tracked; the next step may take them again)."""
        v = self.sumo.vehicle
        for vid in self._ids:
            s = self._slot[vid]
            if self.learned_mode[s]:
                try:
                    v.setSpeedMode(vid, int(self.own_speed_mode[s]))
                except self._error:  # left the simulation since the last step
                    pass
                self.learned_mode[s] = False

    def prefill(self, vehicle: str, observations: np.ndarray) -> None:
        """Seed a driver's window with known past observations (oldest first), e.g. the
        recorded warm-up of an NGSIM replay."""
        self.register(vehicle)
        s = self._slot[vehicle]
        obs = np.asarray(observations, np.float32)[-self.T:]
        self.window[s, -len(obs):] = obs
        self.filled[s] = len(obs)

    def sync(self, arrived, learned_departed, colliding=(), driver_z=None,
             teleported=()) -> None:
        """Forget the vehicles that left in the last step (SUMO's arrived list: normal
        arrivals wherever the route ends, and vehicles SUMO removed) and register the
        learned ones that departed in it, with their driver vectors from ``driver_z``
        (vehicle -> z; absent: z = 0); a tracked vehicle among ``colliding`` (SUMO's
        colliding vehicles of the step) that left was removed after its collision; one
        that SUMO began to teleport (``teleported``: past a junction, after a collision or
        a jam) did not drive past the stop line it was approaching."""
        colliding = set(colliding)
        for vid in teleported:
            self.signals.forget(vid)
        for vid in arrived:
            self._leader_decel.pop(vid, None)
            if vid in self._slot and vid in colliding:
                self.faults["removed_vehicles"] += 1
            self.forget(vid)
        for vid in learned_departed:
            self.register(vid, None if driver_z is None else driver_z.get(vid))

    def _order_arrays(self) -> tuple[np.ndarray, np.ndarray]:
        if self._order is None:
            self._order = (np.asarray(self._ids, dtype=object),
                           np.fromiter((self._slot[v] for v in self._ids), np.int64,
                                       len(self._ids)))
        return self._order

    def _lane(self, lane: str) -> int:
        """Code of a lane, reading its edge, limit and chainage offset the first time."""
        lanes = self.sumo.lane
        code = len(self._lane_code)
        edge = lanes.getEdgeID(lane)
        start = self.corridor.edge_start_m.get(edge)
        cols = self._lane_cols
        cols["lane"].append(lane)
        cols["edge"].append(edge)
        cols["start_m"].append(math.nan if start is None else start)
        cols["length_m"].append(lanes.getLength(lane))
        cols["dead_end"].append(lane in self.corridor.dead_end_lanes)
        cols["internal"].append(lane.startswith(":"))
        cols["index"].append(int(lane.rsplit("_", 1)[1]))  # SUMO's lane ids: EDGE_INDEX
        self._lanes = {**{k: np.asarray(cols[k], dtype=object) for k in ("lane", "edge")},
                       **{k: np.asarray(cols[k]) for k in ("start_m", "length_m",
                                                         "dead_end", "internal", "index")}}
        self._lane_code[lane] = code
        return code

    # -- one step ---------------------------------------------------------------------

    def step(self, time_s: float, interval_s: float | None = None) -> dict:
        """Observe, decide and command every learned driver (after :meth:`sync`); returns
        this step's columns: the trace columns (:mod:`atd3_sumo.sumo.outputs.traces`) plus
        ``in_envelope`` (int8: 1 inside, 0 outside by the rule in force, :attr:`rule`; -1 not
        a decision) and ``hard_braking``
        (a learned decision braking harder than the vehicle type's ``decel``).
        ``interval_s``: how long the commands must last, s: the SUMO steps until the next
        call (default one step); the fail-safes bound the acceleration for that long."""
        self._time_s = time_s
        self._interval_s = self.dt_s if interval_s is None else float(interval_s)
        obs = self._observe()
        ready, reason = self._readiness(obs)
        decision = self._decide(obs, ready, reason)
        self._command(obs, decision["ready"], decision["applied"])
        return self._record(time_s, obs, decision, reason)

    def _observe(self) -> dict:
        """Read every learned vehicle and push the new observations into the windows."""
        ids, slots = self._order_arrays()
        n = len(ids)
        speed, pos, allowed = np.empty(n), np.empty(n), np.empty(n)
        dist, leader_speed = np.full(n, np.nan), np.full(n, np.nan)
        code = np.zeros(n, np.int64)
        leader = np.full(n, "", dtype=object)
        keep = np.ones(n, bool)
        get_speed, get_lane, get_pos, get_leader, get_allowed = self._getters()
        look, lanes = self.config.lookahead_m, self._lane_code
        for i, vid in enumerate(ids):
            try:
                speed[i] = get_speed(vid)
                lane = get_lane(vid)
                if not lane:  # teleporting: off the road, and not in the FCD output either
                    keep[i] = False
                    self.faults["off_road_vehicle_steps"] += 1
                    continue
                pos[i] = get_pos(vid)
                allowed[i] = get_allowed(vid)
                lead = get_leader(vid, look)
            except self._error:  # removed by SUMO or a user since the last step
                keep[i] = False
                self.faults["vanished_vehicles"] += 1
                self.forget(vid)
                continue
            c = lanes.get(lane)
            code[i] = self._lane(lane) if c is None else c
            if lead and lead[0]:
                try:
                    leader_speed[i] = get_speed(lead[0])
                except self._error:
                    self.faults["leader_vanished"] += 1
                    continue
                leader[i], dist[i] = lead[0], lead[1]
        if not keep.all():
            ids, slots, speed, pos, allowed, dist, leader_speed, code, leader = (
                a[keep] for a in (ids, slots, speed, pos, allowed, dist, leader_speed, code,
                                  leader))
        gap = dist + self.min_gap_m[slots]
        has_leader = gap <= look  # getLeader may look further than asked; NaN: none
        gap[~has_leader] = np.nan
        leader_speed[~has_leader] = np.nan
        leader[~has_leader] = ""
        if len(ids):
            lane_info = {k: a[code] for k, a in self._lanes.items()}
        else:
            lane_info = {"lane": leader, "edge": leader, "start_m": pos, "length_m": pos,
                         "dead_end": keep[:0], "internal": keep[:0], "index": code}
        to_lane_end = lane_info["length_m"] - pos
        link_leader = self._link_leaders(ids, code, lane_info["internal"], to_lane_end, leader)
        if self._has_signals:
            self._stop_lines(ids, slots, speed, leader, gap, leader_speed, link_leader)
        has_leader = np.isfinite(gap)
        cfg = self.config
        reach = yield_reach_m(speed, self.decel_mps2[slots], cfg.yield_lead_s,
                              cfg.yield_margin_m)
        junction = self._right_of_way(ids, slots, lane_info["lane"], to_lane_end <= reach,
                                      lane_info["internal"], link_leader)
        self._count_breaks(slots, code, leader)
        self.last_lane[slots] = code
        self.last_leader[slots] = leader
        chainage = lane_info["start_m"] + pos
        glancing = self._glance(slots, chainage, lane_info["index"], speed)
        # windows: new observation in, oldest out; cleared without a leader; stale while
        # glancing or while the leader is a merging foe (its distance is no bumper gap)
        seen = has_leader & ~glancing & ~link_leader
        upd = slots[seen]
        self.window[upd, :-1] = self.window[upd, 1:]
        self.window[upd, -1] = make_observation(speed[seen], leader_speed[seen], gap[seen])
        self.filled[upd] = np.minimum(self.filled[upd] + 1, self.T)
        self.filled[slots[~has_leader]] = 0
        return {"ids": ids, "slots": slots, "speed_mps": speed, "position_m": pos,
                "gap_m": gap, "dv_mps": leader_speed - speed, "leader_speed_mps": leader_speed,
                "leader": leader, "has_leader": has_leader, "chainage_m": chainage,
                "glancing": glancing, "edge": lane_info["edge"], "lane": lane_info["lane"],
                "lane_index": lane_info["index"],
                "lane_limit_mps": allowed,
                "lane_end": lane_info["dead_end"] & (to_lane_end <= reach),
                "junction": junction,
                "zone_limit_mps": zone_speed_limit_mps(self.scenario.zones, chainage)}

    def _getters(self):
        """speed, lane, lane position, leader and allowed speed of a vehicle: libsumo's
        getters, or through traci the step's subscription results (a round trip only for
        a vehicle not subscribed yet, or a leader that is not learned)."""
        v = self.sumo.vehicle
        plain = (v.getSpeed, v.getLaneID, v.getLanePosition, v.getLeader, v.getAllowedSpeed)
        if not self._subscribes:
            return plain
        results = v.getAllSubscriptionResults()

        def read(k, fallback):
            def get(vid, *args):
                r = results.get(vid)
                return fallback(vid, *args) if r is None else r[OBSERVED_VARS[k]]
            return get

        return tuple(read(k, f) for k, f in enumerate(plain))

    # -- signals, right of way, merges (atd3_sumo.sumo.control.right_of_way) -------------------

    def _path(self, lane: str) -> tuple:
        """An internal lane and the internal lanes that continue it inside its junction."""
        path = self._lane_path.get(lane)
        if path is None:
            path, nxt = [lane], lane
            while True:
                links = self.sumo.lane.getLinks(nxt)
                nxt = links[0][4] if len(links) == 1 else ""  # (lane, .., via, ..)
                if not nxt or nxt in path:
                    break
                path.append(nxt)
            path = self._lane_path[lane] = tuple(path)
        return path

    def _foes_inside(self, lane: str) -> bool:
        """Whether a vehicle is on a foe lane (crossing or merging) of an internal lane or of
        the internal lanes that continue it."""
        foes = self._lane_foes.get(lane)
        if foes is None:
            found = {f for x in self._path(lane) for f in self.sumo.lane.getInternalFoes(x)}
            foes = self._lane_foes[lane] = tuple(sorted(found))
        count = self.sumo.lane.getLastStepVehicleNumber
        return any(count(f) > 0 for f in foes)

    def _link_leaders(self, ids, code, internal, to_lane_end_m, leader) -> np.ndarray:
        """Drivers whose leader is a link leader: on a junction lane that is not on their
        own path (a merging or crossing foe; getLeader gives its distance along the paths
        after the merge point, 0 or -1 side by side, not a bumper gap), or past the merge
        with its back still inside the junction, on the lane a foe lane of their path
        merges into (getLeader maps its back into their lane and answers -1 side by side
        there too; which of the merging lanes its back is on TraCI does not say, so a
        leader that came along their own path counts as well until its back is out)."""
        out = np.zeros(len(ids), bool)
        lanes = self._lanes
        v = self.sumo.vehicle
        # only a driver within the look-ahead of its lane's end can have one
        near = (leader != "") & (internal | (to_lane_end_m <= self.config.lookahead_m))
        for i in np.flatnonzero(near):
            lead_lane, mine = v.getLaneID(leader[i]), lanes["lane"][code[i]]
            on_junction = lead_lane.startswith(":")
            # a leader wholly on a lane of its own needs no path (the common case)
            if lead_lane == mine or not on_junction and \
                    v.getLanePosition(leader[i]) >= v.getLength(leader[i]):
                continue
            path = set(self._path(mine)) if internal[i] else set()
            for link in v.getNextLinks(ids[i]):
                if link[4]:
                    path.update(self._path(link[4]))
            out[i] = lead_lane not in path if on_junction else \
                self._merges_into(path, lead_lane)
        return out

    def _merges_into(self, path: set, lane: str) -> bool:
        """Whether a foe lane of a junction path (internal lanes) leads into ``lane``: the
        path's lanes and that foe's merge there."""
        key = (frozenset(path), lane)
        merges = self._merges.get(key)
        if merges is None:
            foes = {f for x in path for f in self.sumo.lane.getInternalFoes(x)} - path
            ends = {self._path(f)[-1] for f in foes}
            merges = self._merges[key] = any(
                link[0] == lane for end in ends for link in self.sumo.lane.getLinks(end))
        return merges

    def _stop_lines(self, ids, slots, speed, leader, gap, leader_speed, link_leader) -> None:
        """A red (or stoppable yellow) signal's stop line becomes a standing leader where it
        is nearer than the real one (in place); counts passages on red."""
        v = self.sumo.vehicle
        state_of = link_states(self.sumo.trafficlight)
        n = len(ids)
        tl_id = np.full(n, "", dtype=object)
        tl_link = np.full(n, "", dtype=object)
        tl_state = np.full(n, "", dtype="<U1")
        tl_dist = np.full(n, np.inf)
        reach = step_reach_m(speed, self.accel_mps2[slots], self._interval_s)
        for i, vid in enumerate(ids.tolist()):
            nxt = v.getNextTLS(vid)
            first = nxt[0] if nxt else None
            if self.signals.update(vid, first, reach[i], state_of):
                who = "learned" if self.learned_mode[slots[i]] else "sumo"
                self.red_entries.append((vid, *self.signals.on_red[-1][1:], self._time_s,
                                         who))
            if first is not None:
                tl_id[i], tl_dist[i], tl_state[i] = first[0], first[2], first[3]
                tl_link[i] = f"{first[0]} {first[1]}"
        stop = stops_at_signal(tl_state, tl_dist, speed, self.decel_mps2[slots],
                               self.emergency_decel_mps2[slots],
                               (tl_link != "") & (self.stopping_for[slots] == tl_link))
        stop &= tl_dist <= self.config.lookahead_m
        self.stopping_for[slots] = np.where(stop, tl_link, "")
        stop &= ~(tl_dist >= gap)  # a real leader nearer than the line stays the leader
        leader[stop] = [STOP_LINE_PREFIX + x for x in tl_id[stop]]
        gap[stop] = tl_dist[stop]
        leader_speed[stop] = 0.0
        link_leader[stop] = False

    def _right_of_way(self, ids, slots, lane, within_reach, internal,
                      link_leader) -> np.ndarray:
        """Each driver's junction hand-over reason: 'right_of_way' from the approach to a
        link without priority (the lane's end ``within_reach``,
        :func:`~atd3_sumo.sumo.control.right_of_way.yield_reach_m`) until the junction is
        crossed, 'junction_foe' while a foe is inside the junction it enters or is in, or its
        leader is a link leader; ''."""
        v = self.sumo.vehicle
        reason = np.full(len(ids), "", dtype=object)
        near = ~internal & within_reach
        self.yielding[slots[~internal & ~near]] = False
        for i in np.flatnonzero(near | internal):
            s = slots[i]
            if internal[i]:
                via = lane[i]
            else:
                links = v.getNextLinks(ids[i])
                if not links:
                    continue
                first = links[0]  # (lane, priority, open, foe, via, state, direction, length)
                self.yielding[s] = not first[1] and first[5] not in "rRuyY"
                via = first[4]
            if self.yielding[s]:
                reason[i] = "right_of_way"
            elif via and self._foes_inside(via):
                reason[i] = "junction_foe"
        reason[link_leader & (reason == "")] = "junction_foe"
        return reason

    def _count_breaks(self, slots, code, leader) -> None:
        """Count the windows kept across a change of leader or of lane since last step."""
        seen = self.last_lane[slots] >= 0
        prev_leader = self.last_leader[slots]
        self.window_breaks["leader_changes"] += int(np.count_nonzero(
            seen & (prev_leader != "") & (leader != "") & (prev_leader != leader)))
        if seen.any():
            edges = self._lanes["edge"]
            before, now = self.last_lane[slots][seen], code[seen]
            self.window_breaks["lane_changes"] += int(np.count_nonzero(
                (before != now) & (edges[before] == edges[now])))

    def _glance(self, slots, chainage, lane_index, speed) -> np.ndarray:
        """Advance the glance state; draws in ascending id order (reproducible)."""
        left = self.glance_left[slots]
        glancing = left > 0
        self.glance_left[slots[glancing]] -= 1
        if not self.glances.segments:
            return glancing
        seg = self.glances.segment_index(chainage, lane_index)
        for i in np.flatnonzero(~glancing & (seg >= 0)):
            steps = self.glances.start(self.glances.segments[seg[i]], speed[i])
            if steps:
                glancing[i] = True
                self.glance_left[slots[i]] = steps - 1
        return glancing

    def _readiness(self, obs: dict) -> tuple[np.ndarray, np.ndarray]:
        """Which drivers the actor may decide, and the hand-over reason of the others."""
        warm = self.filled[obs["slots"]] >= self.T
        junction = obs["junction"]
        reason = np.select([~obs["has_leader"], obs["lane_end"], junction != "", ~warm],
                           ["no_leader", "lane_end", junction, "warmup"], "").astype(object)
        return reason == "", reason

    def _decide(self, obs: dict, ready: np.ndarray, reason: np.ndarray) -> dict:
        """Envelope test, one batched actor pass, fail-safes; updates ``reason`` in place."""
        n = len(ready)
        commanded, applied = np.full(n, np.nan), np.full(n, np.nan)
        beta = np.full((n, self.T), np.nan)
        in_envelope = np.full(n, -1, np.int8)
        k = np.flatnonzero(ready)
        states = self.window[obs["slots"][k]]
        envelope = self.policy.envelope if self.rule != "spread" else None
        handover = self.config.envelope == "handover"
        if envelope is not None and len(k):
            inside = envelope.contains(states[:, -1])
            in_envelope[k] = inside
            if handover:
                reason[k[~inside]] = "out_of_envelope"
                k, states = k[inside], states[inside]
        if len(k):
            z = self.driver_z[obs["slots"][k]] if self.policy.driver_dim else None
            out = self.policy.act(states, z)
            if self.rule != "box":  # the members' spread: one more test of the same pass
                drawn = None if z is None else z.any(axis=1)  # z = 0: the unknown driver
                sure = ~self.policy.spread_threshold.exceeds(out.spread_mps2, drawn)
                in_envelope[k] = np.where(in_envelope[k] == 0, 0, sure)
                if handover:
                    reason[k[~sure]] = "uncertain"
                    k, out = k[sure], _rows(out, sure)
            valid = np.isfinite(out.accel_mps2)
            if out.attention is not None:
                valid &= np.isfinite(out.attention).all(axis=1)
            reason[k[~valid]] = "invalid_action"
            k, accel = k[valid], out.accel_mps2[valid]
            slots = obs["slots"][k]
            # no rule where contact is the rule (the shipped scenarios): nothing to read
            collision = self._collision_rule(obs["leader"][k], slots) \
                if self.collision_gap_m[slots].any() else None
            if collision is not None and self.ballistic:
                rule_gap, _, leader_decel = collision
                keep = (rule_gap <= 0) | can_keep_gap(
                    obs["gap_m"][k], obs["speed_mps"][k], obs["leader_speed_mps"][k],
                    self._interval_s, leader_decel, rule_gap, ballistic=True)
                reason[k[~keep]] = "too_close"
                k, accel, slots = k[keep], accel[keep], slots[keep]
                collision = tuple(x[keep] for x in collision)
                valid[np.flatnonzero(valid)[~keep]] = False
            a, why = apply_failsafes(accel, obs["speed_mps"][k], obs["gap_m"][k],
                                     obs["leader_speed_mps"][k],
                                     np.minimum(obs["lane_limit_mps"][k],
                                                self.max_speed_mps[slots]),
                                     obs["zone_limit_mps"][k], self._interval_s,
                                     self.config.failsafe,
                                     self.emergency_decel_mps2[slots], self.accel_mps2[slots],
                                     collision, self.ballistic)
            commanded[k], applied[k], reason[k] = accel, a, why
            if out.attention is not None:
                beta[k] = out.attention[valid]
        ready = np.zeros(n, bool)
        ready[k] = True
        return {"ready": ready, "commanded": commanded, "applied": applied, "beta": beta,
                "in_envelope": in_envelope}

    def _collision_rule(self, leaders, slots) -> tuple:
        """(collision gap, decel, leader's apparent decel) of SUMO's rule towards each
        leader (a stop line has none: gap 0); a leader's decel is read once."""
        line = np.fromiter((x.startswith(STOP_LINE_PREFIX) for x in leaders), bool,
                           len(leaders))
        decel_of, get = self._leader_decel, self.sumo.vehicle.getApparentDecel
        leader_decel = np.array([math.nan if is_line else decel_of[x] if x in decel_of
                                 else decel_of.setdefault(x, get(x))
                                 for x, is_line in zip(leaders, line, strict=True)])
        return (np.where(line, 0.0, self.collision_gap_m[slots]), self.decel_mps2[slots],
                leader_decel)

    def _command(self, obs: dict, ready: np.ndarray, applied: np.ndarray) -> None:
        """Send the learned accelerations; hand the others to SUMO; zone caps where SUMO
        may drive."""
        v = self.sumo.vehicle
        ids, slots = obs["ids"], obs["slots"]
        mode = self.learned_mode[slots]
        for i in np.flatnonzero(ready & ~mode):
            v.setSpeedMode(ids[i], LEARNED_SPEED_MODE)
        for i in np.flatnonzero(~ready & mode):
            v.setSpeedMode(ids[i], int(self.own_speed_mode[slots[i]]))
        self.learned_mode[slots] = ready
        set_accel, dt = v.setAcceleration, self._interval_s
        for vid, a in zip(ids[ready].tolist(), applied[ready].tolist(), strict=True):
            set_accel(vid, a, dt)
        # the caps bind whenever SUMO drives; apply() is a no-op where no zone limit
        # applies to an uncapped vehicle, so only the others are visited
        caps, limit = self.caps, obs["zone_limit_mps"]
        limited = np.flatnonzero(np.isfinite(limit))
        for i in limited:
            caps.apply(ids[i], float(limit[i]))
        if caps.capped:
            visited = set(ids[limited].tolist())
            for vid in [v for v in caps.capped if v in self._slot and v not in visited]:
                caps.apply(vid, math.inf)

    def _record(self, time_s: float, obs: dict, decision: dict, reason: np.ndarray) -> dict:
        """This step's columns (see :meth:`step`)."""
        n = len(obs["ids"])
        ready, applied = decision["ready"], decision["applied"]
        in_ad = (self.glances.segment_index(obs["chainage_m"], obs["lane_index"]) >= 0
                 if self.glances.segments
                 else np.zeros(n, bool))
        with np.errstate(invalid="ignore"):
            hard = ready & (applied < -self.decel_mps2[obs["slots"]])
        return {
            "vehicle": obs["ids"], "time_s": np.full(n, round(time_s, 6)),
            "edge": obs["edge"], "lane": obs["lane"],
            "position_m": obs["position_m"], "chainage_m": obs["chainage_m"],
            "speed_mps": obs["speed_mps"], "gap_m": obs["gap_m"], "dv_mps": obs["dv_mps"],
            "leader": obs["leader"], "in_zone": in_zone(self.scenario.zones, obs["chainage_m"]),
            "in_ad": in_ad,
            "glancing": obs["glancing"], "control": np.where(ready, "learned", "sumo"),
            "accel_cmd_mps2": decision["commanded"], "accel_applied_mps2": applied,
            "beta": decision["beta"],
            # NaN for drivers SUMO drove (β is NaN there)
            "attention_entropy": attention_entropy(decision["beta"]),
            "reason": reason.astype(str), "in_envelope": decision["in_envelope"],
            "hard_braking": hard,
        }


def _rows(out: PolicyOutput, keep: np.ndarray) -> PolicyOutput:
    """The rows ``keep`` of a policy's output."""
    return PolicyOutput(*(None if a is None else a[keep]
                          for a in (out.accel_mps2, out.attention, out.spread_mps2)))
