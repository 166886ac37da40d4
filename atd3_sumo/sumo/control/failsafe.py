"""Fail-safes between what a learned driver commands and what its vehicle does.

All interventions happen here, vectorised over the batch, and each one names its reason
(written to the trace and counted in the summary). The learned acceleration passes
unchanged unless the vehicle cannot do it or one of the upper bounds below is tighter:

- ``vehicle_limit``: the vehicle's own vType bounds the command to [-emergencyDecel,
  accel] (a truck marked learned accelerates like a truck; braking beyond ``decel`` is
  allowed and counted as hard braking, as SUMO's own drivers may brake up to
  emergencyDecel);
- ``speed_limit``: keep v(t+dt) <= the lane's legal limit (SUMO ignores limits for a
  vehicle whose speed mode lets the controller's acceleration through exactly);
- ``zone_limit``: keep v(t+dt) <= the deceleration-zone limit (its braking envelope
  upstream, its speed inside);
- ``safe_speed``: keep v(t+dt) <= the speed from which the follower can still stop
  ``safe_gap_m`` behind its leader if the leader brakes at ``emergency_decel_mps2`` (Gipps'
  safe speed with a reaction time of one step, the stopping distances those of SUMO's
  position update in force: Euler or ballistic); the follower brakes at that rate too, or
  at its own vType's emergencyDecel if that is weaker;
- ``collision_gap``: keep v(t+dt) <= SUMO's own kind of safe speed towards a vehicle
  ahead: the one from which the follower, braking at its vType's ``decel`` after one step,
  stops at SUMO's collision gap (its vType's minGap times the factor SUMO applies,
  :mod:`atd3_sumo.sumo.control.collision_rule`, plus ``collision_margin_m``) behind a leader
  braking at the leader's own (apparent) decel, as SUMO's car-following models assume.
  A rule SUMO imposes, not what the policy learned (it sees bumper-to-bumper gaps, as in
  NGSIM, where people stand closer than a typical minGap); braking at ``decel`` suffices,
  so SUMO's own model can stop the vehicle whenever it is handed over. Named only where
  the plain safe speed would not have changed the command.

Limits are not emergencies, so a limit bound never asks for more than ``limit_decel_mps2``
of braking; the safe speed may ask for up to ``emergency_decel_mps2``. A stopped car does not
reverse (v(t+dt) >= 0, as in the replay physics): that is physics, not an intervention.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

REASONS = ("zone_limit", "speed_limit", "safe_speed", "collision_gap")
"""Intervention reasons of the upper bounds, in the order in which a tie is attributed (a
zone cap that SUMO applied to the vehicle shows in its allowed speed too)."""
VEHICLE_LIMIT = "vehicle_limit"
"""Intervention reason: the command was beyond what the vehicle's vType can do."""


@dataclass(frozen=True)
class FailSafeConfig:
    """Bounds applied to every learned acceleration."""

    emergency_decel_mps2: float = 7.5
    """Braking assumed of the leader in the safe speed, and the strongest braking the
    fail-safe applies, m/s² (positive)."""
    safe_gap_m: float = 0.5
    """Gap the safe speed keeps when both cars have stopped, m."""
    collision_margin_m: float = 0.02
    """Kept above SUMO's collision gap, m: floating point, and the ballistic update's stop
    within a step (tests/sumo/test_sumo_scenario.py sweeps the starts and leader behaviours)."""
    limit_decel_mps2: float = 3.0
    """Strongest braking used to get back under a speed limit, m/s² (positive)."""
    obey_speed_limit: bool = True
    """Whether learned drivers keep to the lane's legal speed limit."""


def stopping_distance_m(speed_mps, decel_mps2, dt_s: float, ballistic: bool) -> np.ndarray:
    """Distance a vehicle covers braking at ``decel_mps2`` from ``speed_mps`` from the next
    step on, m: v²/(2b) under the ballistic update; under Euler's (x += v(t+dt)·dt) the
    exact sum dt·Σ_k max(v - k·b·dt, 0), which is shorter."""
    v, b = np.asarray(speed_mps, dtype=np.float64), np.asarray(decel_mps2, dtype=np.float64)
    if ballistic:
        return v * v / (2 * b)
    n = np.floor(v / (b * dt_s) + 1e-12)
    return dt_s * (n * v - b * dt_s * n * (n + 1) / 2)


def safe_speed_mps(gap_m, speed_mps, leader_speed_mps, dt_s: float, leader_decel_mps2,
                   follower_decel_mps2, stop_gap_m, ballistic: bool = False) -> np.ndarray:
    """Highest speed v' for the next step from which the follower, braking at b_f after
    it, stops ``stop_gap_m`` behind a leader that brakes at b_l from now on (all per
    follower, m, m/s, m/s²): step(v') + D_f(v') = gap - stop_gap + D_l, with D_l the
    leader's :func:`stopping_distance_m`, the step v'·dt (Euler) or (v + v')/2·dt
    (ballistic), and D_f = v'²/(2 b_f) - v'·dt/2 + b_f·dt²/8 (Euler: a bound of the exact
    sum from above) or v'²/(2 b_f) (ballistic)."""
    b = np.asarray(follower_decel_mps2, dtype=np.float64)
    room = _room_m(gap_m, leader_speed_mps, dt_s, leader_decel_mps2, stop_gap_m, ballistic)
    # v'²/(2b) + v'·dt/2 + (own - room) = 0, own: what does not depend on v'
    own = np.asarray(speed_mps) * dt_s / 2 if ballistic else b * dt_s ** 2 / 8
    return -b * dt_s / 2 + np.sqrt(np.maximum((b * dt_s) ** 2 / 4 + 2 * b * (room - own), 0.0))


def _room_m(gap_m, leader_speed_mps, dt_s, leader_decel_mps2, stop_gap_m, ballistic):
    """What the follower may still cover before it is ``stop_gap_m`` behind a leader that
    brakes at its decel from now on, m."""
    return np.maximum(np.asarray(gap_m) - stop_gap_m, 0.0) + stopping_distance_m(
        leader_speed_mps, leader_decel_mps2, dt_s, ballistic)


def can_keep_gap(gap_m, speed_mps, leader_speed_mps, dt_s: float, leader_decel_mps2,
                 stop_gap_m, ballistic: bool) -> np.ndarray:
    """Whether some commanded speed keeps the follower ``stop_gap_m`` behind its leader
    this step (all per follower, m, m/s, m/s²). Under Euler's update a stop at the step's
    end covers nothing, so always; under the ballistic update it still covers v·dt/2, since
    a commanded speed cannot stop within the step (SUMO's own models can: their speed may
    be negative to say so). A vehicle SUMO hands back that near its collision gap, or one
    cut in on that near, cannot be kept from it by any command."""
    if not ballistic:
        return np.ones(np.shape(gap_m), bool)
    room = _room_m(gap_m, leader_speed_mps, dt_s, leader_decel_mps2, stop_gap_m, ballistic)
    return room >= np.asarray(speed_mps) * dt_s / 2


def apply_failsafes(accel_mps2, speed_mps, gap_m, leader_speed_mps, lane_limit_mps,
                    zone_limit_mps, dt_s: float, cfg: FailSafeConfig,
                    emergency_decel_mps2=None, max_accel_mps2=None, collision=None,
                    ballistic: bool = False):
    """Bound commanded accelerations (B,); returns (applied (B,), reason (B,) str, '' = none).
    ``lane_limit_mps``: the vehicle's allowed speed (the legal limit times its speed factor,
    or its maxSpeed, if lower); ``emergency_decel_mps2``: each vehicle's own strongest
    braking (its vType's emergencyDecel), which bounds the command and caps the
    fail-safe's; None = ``cfg.emergency_decel_mps2``; ``max_accel_mps2``: each vehicle's
    vType accel (None: unbounded); ``collision``: SUMO's collision rule towards the vehicle
    ahead, (gap_m, decel_mps2, leader_decel_mps2) per vehicle: the gap below which SUMO
    counts a collision (0: physical contact, which the plain safe speed keeps), the
    follower's and the leader's decel (None: no such rule); ``ballistic``: SUMO's
    position update (else Euler's)."""
    b = cfg.emergency_decel_mps2 if emergency_decel_mps2 is None else \
        np.minimum(emergency_decel_mps2, cfg.emergency_decel_mps2)
    cmd = np.asarray(accel_mps2, dtype=np.float64)
    top = np.inf if max_accel_mps2 is None else np.asarray(max_accel_mps2, dtype=np.float64)
    low = -np.inf if emergency_decel_mps2 is None else \
        -np.asarray(emergency_decel_mps2, dtype=np.float64)
    possible = np.clip(cmd, low, top)
    v = np.asarray(speed_mps, dtype=np.float64)
    lane = np.asarray(lane_limit_mps, dtype=np.float64)
    if not cfg.obey_speed_limit:
        lane = np.full_like(v, np.inf)
    safe = safe_speed_mps(gap_m, v, leader_speed_mps, dt_s, cfg.emergency_decel_mps2, b,
                          cfg.safe_gap_m, ballistic)
    bound_of = {
        "zone_limit": np.maximum((np.asarray(zone_limit_mps, dtype=np.float64) - v) / dt_s,
                                 -cfg.limit_decel_mps2),
        "speed_limit": np.maximum((lane - v) / dt_s, -cfg.limit_decel_mps2),
        "safe_speed": np.maximum((safe - v) / dt_s, -b),
        "collision_gap": np.full_like(v, np.inf),
    }
    if collision is not None:
        rule_gap, decel, leader_decel = (np.asarray(x, dtype=np.float64) for x in collision)
        ruled = rule_gap > 0
        decel = np.minimum(decel, b)
        sumo_safe = safe_speed_mps(gap_m, v, leader_speed_mps, dt_s, leader_decel, decel,
                                   rule_gap + cfg.collision_margin_m, ballistic)
        bound_of["collision_gap"] = np.where(ruled, np.maximum((sumo_safe - v) / dt_s, -b),
                                             np.inf)
    bounds = np.stack([bound_of[r] for r in REASONS])
    tightest = np.asarray(REASONS)[bounds.argmin(axis=0)]
    # the collision floor is named only where the plain safe speed would not have acted
    tightest[(tightest == "collision_gap") & (possible > bound_of["safe_speed"])] = "safe_speed"
    bound = bounds.min(axis=0)
    hit = bound < possible
    applied = np.where(hit, bound, possible)
    applied = np.maximum(applied, -v / dt_s)  # no reversing
    reason = np.where(hit, tightest, np.where(possible != cmd, VEHICLE_LIMIT, ""))
    return applied, reason
