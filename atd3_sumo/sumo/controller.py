"""The libsumo controller of learned drivers: one batched actor pass per 0.1 s step.

Each step (called right after ``simulationStep``, so every value read describes the state
SUMO has just reached and writes to its FCD output for the same time):

1. new learned vehicles (vType 'learned') are registered, departed ones dropped;
2. for each, read speed, leader (``getLeader``'s distance + the follower's minGap = the
   bumper-to-bumper gap, as in the training data), lane, position, chainage;
3. its rolling window of T observations (built by :func:`atd3_sumo.observation.make_observation`)
   takes the new observation, unless the driver is glancing at an advertisement, in which
   case it keeps its stale observations;
4. every driver that is *ready* is decided by ONE ``Policy.act`` call; the fail-safes
   (:mod:`atd3_sumo.sumo.failsafe`) bound the result; the applied acceleration is sent with
   ``setAcceleration(id, a, dt)`` under speed mode 32 (every SUMO check off, right of way
   inside junctions disregarded too), which SUMO applies exactly: v(t+dt) = v + a·dt;
5. a driver that is not ready is handed to SUMO (speed mode 31, the vType's IDM drives).

Life cycle (the reason is written to the trace):
- ``warmup``: a vehicle enters with an empty window; SUMO drives it for its first T steps
  while the window fills with real observations (the actor never sees invented history);
- ``no_leader``: no leader within ``lookahead_m`` (the model never saw free flow: NGSIM
  pairs have gaps under 120 m); the window is cleared, and a new leader starts a new warm-up;
- ``lane_end``: on a lane without continuation (an acceleration lane) SUMO drives, so that
  its lane-change model merges the vehicle; the window keeps filling meanwhile;
- a change of leader or of lane keeps the window: the driver remembers what it saw, and
  the jump in gap and ΔV is what attention has to deal with;
- junction-internal lanes are driven like any lane (getLeader looks across junctions);
  their chainage is measured too, so zones and ads stay continuous there.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from atd3_sumo.evaluation.attention import attention_entropy
from atd3_sumo.observation import N_FEATURES, make_observation
from atd3_sumo.policy_file import Policy
from atd3_sumo.sumo.distraction import GlanceProcess
from atd3_sumo.sumo.failsafe import FailSafeConfig, apply_failsafes
from atd3_sumo.sumo.geometry import Corridor
from atd3_sumo.sumo.scenario import LEARNED_TYPE, Scenario, zone_speed_limit_mps
from atd3_sumo.sumo.sumo_drivers import MaxSpeedCaps

LEARNED_SPEED_MODE = 32
"""All of SUMO's speed checks off, so setAcceleration is applied exactly."""
SUMO_SPEED_MODE = 31
"""SUMO's default: its own model drives, within its safety rules."""


@dataclass(frozen=True)
class ControllerConfig:
    """How learned drivers are controlled."""

    lookahead_m: float = 120.0
    """A leader farther than this (bumper to bumper) is no leader: SUMO drives, m."""
    failsafe: FailSafeConfig = field(default_factory=FailSafeConfig)
    """Bounds on every learned acceleration."""


@dataclass
class _Driver:
    window: np.ndarray
    """(T, 3) observations, oldest first; only the last ``filled`` rows are real."""
    filled: int = 0
    min_gap_m: float = 0.0
    learned_mode: bool = False


class LearnedDriverController:
    """Drives every vehicle of the 'learned' vType with one policy."""

    def __init__(self, policy: Policy, scenario: Scenario, corridor: Corridor,
                 caps: MaxSpeedCaps, seed: int, dt_s: float = 0.1,
                 config: ControllerConfig | None = None):
        if abs(policy.dt_s - dt_s) > 1e-9:
            raise ValueError(f"the policy was trained at {policy.dt_s} s steps, the "
                             f"simulation steps {dt_s} s")
        self.policy = policy
        self.scenario = scenario
        self.corridor = corridor
        self.caps = caps
        self.config = config or ControllerConfig()
        self.dt_s = float(dt_s)
        self.T = policy.history_steps
        self.glances = GlanceProcess(scenario.ad_segments, dt_s, seed)
        self.drivers: dict[str, _Driver] = {}

    # -- life cycle -------------------------------------------------------------------

    def register(self, vehicle: str) -> None:
        """Start tracking a learned vehicle (idempotent)."""
        import libsumo

        if vehicle not in self.drivers:
            self.drivers[vehicle] = _Driver(np.zeros((self.T, N_FEATURES), np.float32),
                                            min_gap_m=libsumo.vehicle.getMinGap(vehicle))

    def prefill(self, vehicle: str, observations: np.ndarray) -> None:
        """Seed a driver's window with known past observations (oldest first), e.g. the
        recorded warm-up of an NGSIM replay."""
        self.register(vehicle)
        d = self.drivers[vehicle]
        obs = np.asarray(observations, np.float32)[-self.T:]
        d.window[-len(obs):] = obs
        d.filled = len(obs)

    def _sync(self) -> None:
        import libsumo

        for vid in libsumo.simulation.getArrivedIDList():
            if self.drivers.pop(vid, None) is not None:
                self.glances.forget(vid)
                self.caps.forget(vid)
        for vid in libsumo.simulation.getDepartedIDList():
            if libsumo.vehicle.getTypeID(vid) == LEARNED_TYPE:
                self.register(vid)

    # -- one step ---------------------------------------------------------------------

    def step(self, time_s: float) -> dict:
        """Observe, decide and command every learned driver; returns this step's trace
        columns (one entry per learned vehicle in the network)."""
        import libsumo

        v = libsumo.vehicle
        self._sync()
        ids = sorted(self.drivers)
        n = len(ids)
        cols = {
            "edge": [], "lane": [], "position_m": np.empty(n), "chainage_m": np.empty(n),
            "speed_mps": np.empty(n), "gap_m": np.full(n, np.nan), "dv_mps": np.full(n, np.nan),
            "leader": [], "in_zone": np.zeros(n, bool), "in_ad": np.zeros(n, bool),
            "glancing": np.zeros(n, bool),
        }
        leader_speed = np.full(n, np.nan)
        lane_limit = np.empty(n)
        zone_limit = np.empty(n)
        reason = np.full(n, "", dtype=object)
        ready = np.zeros(n, bool)
        for i, vid in enumerate(ids):
            d = self.drivers[vid]
            speed = v.getSpeed(vid)
            edge, lane = v.getRoadID(vid), v.getLaneID(vid)
            pos = v.getLanePosition(vid)
            x = self.corridor.at(edge, pos)
            lead = v.getLeader(vid, self.config.lookahead_m)
            leader_id = ""
            if lead and lead[0]:
                gap = lead[1] + d.min_gap_m
                if gap <= self.config.lookahead_m:  # getLeader may look further than asked
                    leader_id = lead[0]
                    leader_speed[i] = v.getSpeed(leader_id)
                    cols["gap_m"][i] = gap
                    cols["dv_mps"][i] = leader_speed[i] - speed
            glancing = self.glances.update(vid, x, speed)
            if not leader_id:
                d.filled = 0
            elif not glancing:
                d.window[:-1] = d.window[1:]
                d.window[-1] = make_observation(speed, leader_speed[i], cols["gap_m"][i])
                d.filled = min(d.filled + 1, self.T)
            if not leader_id:
                reason[i] = "no_leader"
            elif lane in self.corridor.dead_end_lanes:
                reason[i] = "lane_end"
            elif d.filled < self.T:
                reason[i] = "warmup"
            else:
                ready[i] = True
            cols["edge"].append(edge)
            cols["lane"].append(lane)
            cols["leader"].append(leader_id)
            cols["position_m"][i] = pos
            cols["chainage_m"][i] = x
            cols["speed_mps"][i] = speed
            cols["in_zone"][i] = self.corridor.in_any(x, self.scenario.zones)
            cols["in_ad"][i] = self.glances.segment_at(x) is not None
            cols["glancing"][i] = glancing
            lane_limit[i] = libsumo.lane.getMaxSpeed(lane)
            zone_limit[i] = zone_speed_limit_mps(self.scenario.zones, x)

        commanded = np.full(n, np.nan)
        applied = np.full(n, np.nan)
        beta = np.full((n, self.T), np.nan)
        k = np.flatnonzero(ready)
        if len(k):
            out = self.policy.act(np.stack([self.drivers[ids[j]].window for j in k]))
            a, why = apply_failsafes(out.accel_mps2, cols["speed_mps"][k], cols["gap_m"][k],
                                     leader_speed[k], lane_limit[k], zone_limit[k],
                                     self.dt_s, self.config.failsafe)
            commanded[k], applied[k], reason[k] = out.accel_mps2, a, why
            if out.attention is not None:
                beta[k] = out.attention
        for i, vid in enumerate(ids):
            d = self.drivers[vid]
            if ready[i]:
                if not d.learned_mode:
                    v.setSpeedMode(vid, LEARNED_SPEED_MODE)
                    d.learned_mode = True
                v.setAcceleration(vid, float(applied[i]), self.dt_s)
            elif d.learned_mode:
                v.setSpeedMode(vid, SUMO_SPEED_MODE)
                d.learned_mode = False
            self.caps.update(vid, cols["chainage_m"][i])  # binds whenever SUMO drives
        entropy = attention_entropy(beta)  # NaN for drivers SUMO drove (β is NaN there)
        cols.update({
            "vehicle": ids, "time_s": np.full(n, round(time_s, 6)),
            "control": np.where(ready, "learned", "sumo"),
            "accel_cmd_mps2": commanded, "accel_applied_mps2": applied,
            "beta": beta, "attention_entropy": entropy, "reason": reason.astype(str),
        })
        return cols
