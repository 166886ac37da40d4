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
- ``safe_speed``: keep v(t+dt) <= the speed from which the follower can still stop behind
  its leader if the leader brakes at ``emergency_decel_mps2`` (Gipps' safe speed with a
  reaction time of one step); the follower brakes at that rate too, or at its own vType's
  emergencyDecel if that is weaker.

Limits are not emergencies, so a limit bound never asks for more than ``limit_decel_mps2``
of braking; the safe speed may ask for up to ``emergency_decel_mps2``. A stopped car does not
reverse (v(t+dt) >= 0, as in the replay physics): that is physics, not an intervention.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

REASONS = ("zone_limit", "speed_limit", "safe_speed")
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
    limit_decel_mps2: float = 3.0
    """Strongest braking used to get back under a speed limit, m/s² (positive)."""
    obey_speed_limit: bool = True
    """Whether learned drivers keep to the lane's legal speed limit."""


def safe_speed_mps(gap_m, leader_speed_mps, dt_s: float, cfg: FailSafeConfig,
                   follower_decel_mps2=None) -> np.ndarray:
    """Highest speed v from which the follower, braking at b_f after one step, stops
    ``safe_gap_m`` behind a leader braking at b_l = ``emergency_decel_mps2``:
    v·dt + v²/(2 b_f) = room + v_l²/(2 b_l). b_f = b_l unless ``follower_decel_mps2`` (per
    follower, m/s²) is weaker."""
    b_l = cfg.emergency_decel_mps2
    b_f = b_l if follower_decel_mps2 is None else np.minimum(follower_decel_mps2, b_l)
    room = np.maximum(np.asarray(gap_m) - cfg.safe_gap_m, 0.0)
    # (b_f / b_l) is exactly 1 when both brake alike: the same floats as b_f = b_l
    leader_term = (b_f / b_l) * np.asarray(leader_speed_mps) ** 2
    return -b_f * dt_s + np.sqrt((b_f * dt_s) ** 2 + leader_term + 2 * b_f * room)


def apply_failsafes(accel_mps2, speed_mps, gap_m, leader_speed_mps, lane_limit_mps,
                    zone_limit_mps, dt_s: float, cfg: FailSafeConfig,
                    emergency_decel_mps2=None, max_accel_mps2=None):
    """Bound commanded accelerations (B,); returns (applied (B,), reason (B,) str, '' = none).
    ``lane_limit_mps``: the vehicle's allowed speed (the legal limit times its speed factor,
    or its maxSpeed, if lower); ``emergency_decel_mps2``: each vehicle's own strongest
    braking (its vType's emergencyDecel), which bounds the command and caps the
    fail-safe's; None = ``cfg.emergency_decel_mps2``; ``max_accel_mps2``: each vehicle's
    vType accel (None: unbounded)."""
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
    bound_of = {
        "zone_limit": np.maximum((np.asarray(zone_limit_mps, dtype=np.float64) - v) / dt_s,
                                 -cfg.limit_decel_mps2),
        "speed_limit": np.maximum((lane - v) / dt_s, -cfg.limit_decel_mps2),
        "safe_speed": np.maximum((safe_speed_mps(gap_m, leader_speed_mps, dt_s, cfg, b) - v)
                                 / dt_s, -b),
    }
    bounds = np.stack([bound_of[r] for r in REASONS])
    tightest = bounds.argmin(axis=0)
    bound = bounds.min(axis=0)
    hit = bound < possible
    applied = np.where(hit, bound, possible)
    applied = np.maximum(applied, -v / dt_s)  # no reversing
    reason = np.where(hit, np.asarray(REASONS)[tightest],
                      np.where(possible != cmd, VEHICLE_LIMIT, ""))
    return applied, reason
