"""The libsumo controller of learned drivers: one batched actor pass per 0.1 s step.

Each step (called right after ``simulationStep``, so every value read describes the state
SUMO has just reached and writes to its FCD output for the same time) runs four phases, each
on arrays over the learned vehicles in ascending id order:

1. **observe**: new learned vehicles (chosen at departure by a
   :class:`~atd3_sumo.sumo.selection.LearnedSelection`) get a slot, departed ones free
   theirs; for each, read speed, lane, lane position and leader (``getLeader``'s distance +
   the follower's minGap = the bumper-to-bumper gap, as in the training data); the lane's
   edge, chainage offset, legal limit and dead-end flag come from a per-lane cache; the
   rolling windows of T observations (one (slots, T, 3) array, built by
   :func:`atd3_sumo.observation.make_observation`) take the new observation, except for
   drivers glancing at an advertisement, who keep their stale observations;
2. **decide**: every driver that is *ready* has its newest observation tested against the
   policy's training envelope (:class:`atd3_sumo.envelope.TrainingEnvelope`); the ready
   ones (inside, or all under ``envelope='allow'``) are decided by ONE ``Policy.act`` call;
   the fail-safes (:mod:`atd3_sumo.sumo.failsafe`) bound the result, with the vehicle's
   own vType parameters (maxSpeed, emergencyDecel; minGap enters the gap, decel the count of
   hard braking);
3. **command**: the applied acceleration is sent with ``setAcceleration(id, a, dt)`` under
   speed mode 32 (every SUMO check off, right of way inside junctions disregarded too),
   which SUMO applies exactly: v(t+dt) = v + a·dt; a driver that is not ready is handed to
   SUMO (speed mode 31, the vType's IDM drives);
4. **record**: the step's trace columns (one entry per learned vehicle in the network).

Life cycle (the reason is written to the trace):
- ``warmup``: a vehicle enters with an empty window; SUMO drives it for its first T steps
  while the window fills with real observations (the actor never sees invented history);
- ``no_leader``: no leader within ``lookahead_m`` (the model never saw free flow: NGSIM
  pairs have gaps under 120 m); the window is cleared, and a new leader starts a new warm-up;
- ``lane_end``: on a lane without continuation (an acceleration lane) SUMO drives, so that
  its lane-change model merges the vehicle; the window keeps filling meanwhile;
- ``out_of_envelope``: the newest observation lies outside the training envelope; SUMO
  drives for this step (``envelope='allow'`` keeps learned control and only counts it);
- ``invalid_action``: the actor returned NaN or inf; SUMO drives for this step;
- where the window breaks, it is kept: after a change of leader (a cut-in, a leader that
  changes lane or turns off) or of lane (the driver's own lane change) the driver remembers
  what it saw, and the jump in gap and ΔV is what attention has to deal with, as for a
  human driver; both are counted (:attr:`LearnedDriverController.window_breaks`);
- junction-internal lanes are driven like any lane (getLeader looks across junctions, so
  crossing a junction breaks nothing); their chainage is measured too, so zones and ads
  stay continuous there.

Faults are survived and counted in :attr:`LearnedDriverController.faults`: a vehicle removed
by SUMO (a collision under ``collision.action remove``) or a user is dropped, and counted
when it leaves away from its route's end or vanishes while being read; one off the road
(teleporting) has no row for that step (SUMO's FCD has none either); a leader that vanishes
between the leader query and its speed read counts as no leader. The legal speed of every
lane in use is read at every step, so a variableSpeedSign or a lane speed set by the user's
own code binds learned drivers as it binds SUMO's (the shipped scenarios' zones act through
vehicle caps and the zone fail-safe instead, never lane speeds).

Every libsumo call goes through ``sumo``, the module driving the simulation: libsumo, or
traci for a run watched in sumo-gui (the two share one API).
"""

from __future__ import annotations

import bisect
import math
from collections import Counter
from dataclasses import dataclass, field

import numpy as np

from atd3_sumo.evaluation.attention import attention_entropy
from atd3_sumo.observation import N_FEATURES, make_observation
from atd3_sumo.policy_file import Policy
from atd3_sumo.sumo.distraction import GlanceProcess
from atd3_sumo.sumo.failsafe import FailSafeConfig, apply_failsafes
from atd3_sumo.sumo.geometry import Corridor
from atd3_sumo.sumo.scenario import Scenario, zone_speed_limit_mps
from atd3_sumo.sumo.sumo_drivers import MaxSpeedCaps

LEARNED_SPEED_MODE = 32
"""All of SUMO's speed checks off, so setAcceleration is applied exactly."""
SUMO_SPEED_MODE = 31
"""SUMO's default: its own model drives, within its safety rules."""
ENVELOPE_MODES = ("handover", "allow")
"""What happens to a decision outside the training envelope: SUMO drives that step, or
learned control is kept (and counted)."""


@dataclass(frozen=True)
class ControllerConfig:
    """How learned drivers are controlled."""

    lookahead_m: float = 120.0
    """A leader farther than this (bumper to bumper) is no leader: SUMO drives, m."""
    failsafe: FailSafeConfig = field(default_factory=FailSafeConfig)
    """Bounds on every learned acceleration."""
    envelope: str = "handover"
    """Decisions outside the policy's training envelope: 'handover' (SUMO drives that step,
    reason out_of_envelope) or 'allow' (learned control, counted)."""

    def __post_init__(self):
        if self.envelope not in ENVELOPE_MODES:
            raise ValueError(f"envelope mode {self.envelope!r} is not one of {ENVELOPE_MODES}")


class LearnedDriverController:
    """Drives the learned vehicles (registered at departure) with one policy."""

    def __init__(self, policy: Policy, scenario: Scenario, corridor: Corridor,
                 caps: MaxSpeedCaps, seed: int, dt_s: float = 0.1,
                 config: ControllerConfig | None = None, sumo=None):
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
        self.dt_s = float(dt_s)
        self.T = policy.history_steps
        self.glances = GlanceProcess(scenario.ad_segments, dt_s, seed)
        self.faults: Counter = Counter()
        """Faults survived: removed_vehicles (arrived away from their route's end),
        vanished_vehicles (gone while being read), off_road_vehicle_steps (teleporting),
        leader_vanished."""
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
                                            "max_mps": [], "length_m": [], "dead_end": []}
        self._lanes: dict[str, np.ndarray] = {}

    def _alloc(self, capacity: int) -> None:
        old = getattr(self, "window", None)
        n_old = 0 if old is None else len(old)
        grown = {
            "window": np.zeros((capacity, self.T, N_FEATURES), np.float32),
            "filled": np.zeros(capacity, np.int64),
            "min_gap_m": np.zeros(capacity),
            "decel_mps2": np.zeros(capacity),
            "emergency_decel_mps2": np.zeros(capacity),
            "max_speed_mps": np.zeros(capacity),
            "last_leader": np.full(capacity, "", dtype=object),
            "learned_mode": np.zeros(capacity, bool),
            "glance_left": np.zeros(capacity, np.int64),
            "last_lane": np.full(capacity, -1, np.int64),
            "last_pos_m": np.zeros(capacity),
            "last_speed_mps": np.zeros(capacity),
        }
        self._route_end = getattr(self, "_route_end", {})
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

    def register(self, vehicle: str) -> None:
        """Start tracking a learned vehicle (idempotent); its vType's parameters are read
        now, before any zone cap changes its maximum speed."""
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
        self.decel_mps2[s] = v.getDecel(vehicle)
        self.emergency_decel_mps2[s] = v.getEmergencyDecel(vehicle)
        self.max_speed_mps[s] = v.getMaxSpeed(vehicle)
        self.learned_mode[s] = False
        self.glance_left[s] = 0
        self.last_lane[s] = -1
        self.last_leader[s] = ""
        self._route_end[vehicle] = v.getRoute(vehicle)[-1]
        bisect.insort(self._ids, vehicle)
        self._order = None

    def forget(self, vehicle: str) -> None:
        """Stop tracking a vehicle that left the simulation (idempotent)."""
        s = self._slot.pop(vehicle, None)
        if s is None:
            return
        del self._route_end[vehicle]
        self._free.append(s)
        del self._ids[bisect.bisect_left(self._ids, vehicle)]
        self._order = None
        self.caps.forget(vehicle)

    def prefill(self, vehicle: str, observations: np.ndarray) -> None:
        """Seed a driver's window with known past observations (oldest first), e.g. the
        recorded warm-up of an NGSIM replay."""
        self.register(vehicle)
        s = self._slot[vehicle]
        obs = np.asarray(observations, np.float32)[-self.T:]
        self.window[s, -len(obs):] = obs
        self.filled[s] = len(obs)

    def sync(self, arrived, learned_departed) -> None:
        """Forget the vehicles that arrived in the last step and register the learned ones
        that departed in it."""
        for vid in arrived:
            if vid in self._slot and not self._at_route_end(vid):
                self.faults["removed_vehicles"] += 1
            self.forget(vid)
        for vid in learned_departed:
            self.register(vid)

    def _at_route_end(self, vehicle: str) -> bool:
        """Whether a vehicle that arrived was last seen about to leave its route's last
        edge (a normal arrival) rather than somewhere along it (removed by SUMO, e.g. after
        a collision, or by a user)."""
        s = self._slot[vehicle]
        code = self.last_lane[s]
        if code < 0:
            return True  # arrived before it was ever read: nothing to tell
        lanes = self._lanes
        reach = self.last_pos_m[s] + 2 * self.last_speed_mps[s] * self.dt_s + 0.5
        return lanes["edge"][code] == self._route_end[vehicle] and \
            reach >= lanes["length_m"][code]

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
        cols["max_mps"].append(lanes.getMaxSpeed(lane))
        cols["length_m"].append(lanes.getLength(lane))
        cols["dead_end"].append(lane in self.corridor.dead_end_lanes)
        self._lanes = {**{k: np.asarray(cols[k], dtype=object) for k in ("lane", "edge")},
                       **{k: np.asarray(cols[k]) for k in ("start_m", "max_mps", "length_m",
                                                         "dead_end")}}
        self._lane_code[lane] = code
        return code

    # -- one step ---------------------------------------------------------------------

    def step(self, time_s: float) -> dict:
        """Observe, decide and command every learned driver (after :meth:`sync`); returns
        this step's columns: the trace columns (:mod:`atd3_sumo.sumo.outputs`) plus
        ``in_envelope`` (int8: 1 inside, 0 outside, -1 not a decision) and ``hard_braking``
        (a learned decision braking harder than the vehicle type's ``decel``)."""
        obs = self._observe()
        ready, reason = self._readiness(obs)
        decision = self._decide(obs, ready, reason)
        self._command(obs, decision["ready"], decision["applied"])
        return self._record(time_s, obs, decision, reason)

    def _observe(self) -> dict:
        """Read every learned vehicle and push the new observations into the windows."""
        sumo = self.sumo
        v = sumo.vehicle
        ids, slots = self._order_arrays()
        n = len(ids)
        speed, pos = np.empty(n), np.empty(n)
        dist, leader_speed = np.full(n, np.nan), np.full(n, np.nan)
        code = np.zeros(n, np.int64)
        leader = np.full(n, "", dtype=object)
        keep = np.ones(n, bool)
        get_speed, get_lane, get_pos, get_leader = (v.getSpeed, v.getLaneID,
                                                    v.getLanePosition, v.getLeader)
        look, lanes = self.config.lookahead_m, self._lane_code
        for i, vid in enumerate(ids):
            try:
                speed[i] = get_speed(vid)
                lane = get_lane(vid)
                pos[i] = get_pos(vid)
                lead = get_leader(vid, look) if lane else None
            except sumo.TraCIException:  # removed by SUMO or a user since the last step
                keep[i] = False
                self.faults["vanished_vehicles"] += 1
                self.forget(vid)
                continue
            if not lane:  # teleporting: off the road, and not in the FCD output either
                keep[i] = False
                self.faults["off_road_vehicle_steps"] += 1
                continue
            c = lanes.get(lane)
            code[i] = self._lane(lane) if c is None else c
            if lead and lead[0]:
                try:
                    leader_speed[i] = get_speed(lead[0])
                except sumo.TraCIException:
                    self.faults["leader_vanished"] += 1
                    continue
                leader[i], dist[i] = lead[0], lead[1]
        if not keep.all():
            ids, slots, speed, pos, dist, leader_speed, code, leader = (
                a[keep] for a in (ids, slots, speed, pos, dist, leader_speed, code, leader))
        gap = dist + self.min_gap_m[slots]
        has_leader = gap <= look  # getLeader may look further than asked; NaN: none
        gap[~has_leader] = np.nan
        leader_speed[~has_leader] = np.nan
        leader[~has_leader] = ""
        self._count_breaks(slots, code, leader)
        self.last_lane[slots], self.last_pos_m[slots], self.last_speed_mps[slots] = \
            code, pos, speed
        self.last_leader[slots] = leader
        if len(ids):
            used = np.unique(code)  # legal speeds now (a variableSpeedSign changes them)
            self._lanes["max_mps"][used] = [sumo.lane.getMaxSpeed(lane)
                                            for lane in self._lanes["lane"][used]]
            lane_info = {k: a[code] for k, a in self._lanes.items()}
        else:
            lane_info = {"lane": leader, "edge": leader, "start_m": pos, "max_mps": pos,
                         "length_m": pos, "dead_end": keep[:0]}
        chainage = lane_info["start_m"] + pos
        glancing = self._glance(slots, chainage, speed)
        # windows: new observation in, oldest out; cleared without a leader; stale while glancing
        upd = slots[has_leader & ~glancing]
        self.window[upd, :-1] = self.window[upd, 1:]
        self.window[upd, -1] = make_observation(speed[has_leader & ~glancing],
                                                leader_speed[has_leader & ~glancing],
                                                gap[has_leader & ~glancing])
        self.filled[upd] = np.minimum(self.filled[upd] + 1, self.T)
        self.filled[slots[~has_leader]] = 0
        return {"ids": ids, "slots": slots, "speed_mps": speed, "position_m": pos,
                "gap_m": gap, "dv_mps": leader_speed - speed, "leader_speed_mps": leader_speed,
                "leader": leader, "has_leader": has_leader, "chainage_m": chainage,
                "glancing": glancing, "edge": lane_info["edge"], "lane": lane_info["lane"],
                "lane_limit_mps": lane_info["max_mps"], "dead_end": lane_info["dead_end"],
                "zone_limit_mps": zone_speed_limit_mps(self.scenario.zones, chainage)}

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

    def _glance(self, slots, chainage, speed) -> np.ndarray:
        """Advance the glance state; draws in ascending id order (reproducible)."""
        left = self.glance_left[slots]
        glancing = left > 0
        self.glance_left[slots[glancing]] -= 1
        if not self.glances.segments:
            return glancing
        seg = self.glances.segment_index(chainage)
        for i in np.flatnonzero(~glancing & (seg >= 0)):
            steps = self.glances.start(self.glances.segments[seg[i]], speed[i])
            if steps:
                glancing[i] = True
                self.glance_left[slots[i]] = steps - 1
        return glancing

    def _readiness(self, obs: dict) -> tuple[np.ndarray, np.ndarray]:
        """Which drivers the actor may decide, and the hand-over reason of the others."""
        warm = self.filled[obs["slots"]] >= self.T
        reason = np.select([~obs["has_leader"], obs["dead_end"], ~warm],
                           ["no_leader", "lane_end", "warmup"], "").astype(object)
        return reason == "", reason

    def _decide(self, obs: dict, ready: np.ndarray, reason: np.ndarray) -> dict:
        """Envelope test, one batched actor pass, fail-safes; updates ``reason`` in place."""
        n = len(ready)
        commanded, applied = np.full(n, np.nan), np.full(n, np.nan)
        beta = np.full((n, self.T), np.nan)
        in_envelope = np.full(n, -1, np.int8)
        k = np.flatnonzero(ready)
        states = self.window[obs["slots"][k]]
        envelope = self.policy.envelope
        if envelope is not None and len(k):
            inside = envelope.contains(states[:, -1])
            in_envelope[k] = inside
            if self.config.envelope == "handover":
                reason[k[~inside]] = "out_of_envelope"
                k, states = k[inside], states[inside]
        if len(k):
            out = self.policy.act(states)
            valid = np.isfinite(out.accel_mps2)
            if out.attention is not None:
                valid &= np.isfinite(out.attention).all(axis=1)
            reason[k[~valid]] = "invalid_action"
            k, accel = k[valid], out.accel_mps2[valid]
            slots = obs["slots"][k]
            a, why = apply_failsafes(accel, obs["speed_mps"][k], obs["gap_m"][k],
                                     obs["leader_speed_mps"][k],
                                     np.minimum(obs["lane_limit_mps"][k],
                                                self.max_speed_mps[slots]),
                                     obs["zone_limit_mps"][k], self.dt_s,
                                     self.config.failsafe,
                                     self.emergency_decel_mps2[slots])
            commanded[k], applied[k], reason[k] = accel, a, why
            if out.attention is not None:
                beta[k] = out.attention[valid]
        ready = np.zeros(n, bool)
        ready[k] = True
        return {"ready": ready, "commanded": commanded, "applied": applied, "beta": beta,
                "in_envelope": in_envelope}

    def _command(self, obs: dict, ready: np.ndarray, applied: np.ndarray) -> None:
        """Send the learned accelerations; hand the others to SUMO; zone caps where SUMO
        may drive."""
        v = self.sumo.vehicle
        ids, slots = obs["ids"], obs["slots"]
        mode = self.learned_mode[slots]
        for i in np.flatnonzero(ready & ~mode):
            v.setSpeedMode(ids[i], LEARNED_SPEED_MODE)
        for i in np.flatnonzero(~ready & mode):
            v.setSpeedMode(ids[i], SUMO_SPEED_MODE)
        self.learned_mode[slots] = ready
        set_accel, dt = v.setAcceleration, self.dt_s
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
        in_zone = np.zeros(n, bool)
        for z in self.scenario.zones:
            in_zone |= (obs["chainage_m"] >= z.start_m) & (obs["chainage_m"] < z.end_m)
        in_ad = (self.glances.segment_index(obs["chainage_m"]) >= 0 if self.glances.segments
                 else np.zeros(n, bool))
        with np.errstate(invalid="ignore"):
            hard = ready & (applied < -self.decel_mps2[obs["slots"]])
        return {
            "vehicle": obs["ids"], "time_s": np.full(n, round(time_s, 6)),
            "edge": obs["edge"], "lane": obs["lane"],
            "position_m": obs["position_m"], "chainage_m": obs["chainage_m"],
            "speed_mps": obs["speed_mps"], "gap_m": obs["gap_m"], "dv_mps": obs["dv_mps"],
            "leader": obs["leader"], "in_zone": in_zone, "in_ad": in_ad,
            "glancing": obs["glancing"], "control": np.where(ready, "learned", "sumo"),
            "accel_cmd_mps2": decision["commanded"], "accel_applied_mps2": applied,
            "beta": decision["beta"],
            # NaN for drivers SUMO drove (β is NaN there)
            "attention_entropy": attention_entropy(decision["beta"]),
            "reason": reason.astype(str), "in_envelope": decision["in_envelope"],
            "hard_braking": hard,
        }
