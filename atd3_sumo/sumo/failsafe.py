"""Fail-safes between what a learned driver commands and what its vehicle does.

All interventions happen here, vectorised over the batch, and each one names its reason
(written to the trace and counted in the summary). The learned acceleration passes
unchanged unless one of the upper bounds below is tighter:

- ``speed_limit``: keep v(t+dt) <= the lane's legal limit (SUMO ignores limits for a
  vehicle whose speed mode lets the controller's acceleration through exactly);
- ``zone_limit``: keep v(t+dt) <= the deceleration-zone limit (its braking envelope
  upstream, its speed inside);
- ``safe_speed``: keep v(t+dt) <= the speed from which the follower can still stop behind
  its leader if the leader brakes at ``emergency_decel_mps2`` (Gipps' safe speed with a
  reaction time of one step).

Limits are not emergencies, so a limit bound never asks for more than ``limit_decel_mps2``
of braking; the safe speed may ask for up to ``emergency_decel_mps2``. A stopped car does not
reverse (v(t+dt) >= 0, as in the replay physics): that is physics, not an intervention.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

REASONS = ("speed_limit", "zone_limit", "safe_speed")
"""Intervention reasons, in the order in which a tie is attributed."""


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


def safe_speed_mps(gap_m, leader_speed_mps, dt_s: float, cfg: FailSafeConfig) -> np.ndarray:
    """Highest speed from which the follower stops ``safe_gap_m`` behind a braking leader."""
    b = cfg.emergency_decel_mps2
    room = np.maximum(np.asarray(gap_m) - cfg.safe_gap_m, 0.0)
    return -b * dt_s + np.sqrt((b * dt_s) ** 2 + np.asarray(leader_speed_mps) ** 2 + 2 * b * room)


def apply_failsafes(accel_mps2, speed_mps, gap_m, leader_speed_mps, lane_limit_mps,
                    zone_limit_mps, dt_s: float, cfg: FailSafeConfig):
    """Bound commanded accelerations (B,); returns (applied (B,), reason (B,) str, '' = none)."""
    v = np.asarray(speed_mps, dtype=np.float64)
    lane = np.asarray(lane_limit_mps, dtype=np.float64)
    if not cfg.obey_speed_limit:
        lane = np.full_like(v, np.inf)
    bounds = np.stack([
        np.maximum((lane - v) / dt_s, -cfg.limit_decel_mps2),
        np.maximum((np.asarray(zone_limit_mps, dtype=np.float64) - v) / dt_s,
                   -cfg.limit_decel_mps2),
        np.maximum((safe_speed_mps(gap_m, leader_speed_mps, dt_s, cfg) - v) / dt_s,
                   -cfg.emergency_decel_mps2),
    ])
    cmd = np.asarray(accel_mps2, dtype=np.float64)
    tightest = bounds.argmin(axis=0)
    bound = bounds.min(axis=0)
    hit = bound < cmd
    applied = np.where(hit, bound, cmd)
    applied = np.maximum(applied, -v / dt_s)  # no reversing
    reason = np.where(hit, np.asarray(REASONS)[tightest], "")
    return applied, reason
