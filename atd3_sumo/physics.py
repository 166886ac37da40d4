"""Car-following physics as pure, vectorised numpy functions (SI units throughout).

The kinematic point-mass update is the paper's Eq. (1); the reward is the negative
log relative speed error (Eq. 15, sign chosen so that it is maximised); RMSPE is Eq. (16).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

SPEED_FLOOR_MPS = 1.0
"""Denominator floor for relative speed errors: NGSIM has stand-still samples (V_obs = 0)."""
REWARD_EPS = 1e-8
"""Inside the log of the reward, so that an exact match gives a finite reward (18.4)."""


def kinematic_step(
    speed_mps: np.ndarray,
    gap_m: np.ndarray,
    dv_mps: np.ndarray,
    leader_speed_next_mps: np.ndarray,
    accel_mps2: np.ndarray,
    dt_s: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """One step of the point-mass model (paper Eq. 1).

    V_F' = max(V_F + a dt, 0)  (a stopped car does not reverse);
    ΔV' = V_L' - V_F';  ΔS' = ΔS + (ΔV + ΔV')/2 · dt  (trapezoid, as SUMO's ballistic update).
    Returns (speed', gap', dv') in m/s, m, m/s. Works on numpy arrays and on torch tensors
    (differentiably), so closed-loop training and evaluation share this one update.
    """
    speed_next = (speed_mps + accel_mps2 * dt_s).clip(min=0.0)
    dv_next = leader_speed_next_mps - speed_next
    gap_next = gap_m + 0.5 * (dv_mps + dv_next) * dt_s
    return speed_next, gap_next, dv_next


def speed_reward(sim_speed_mps: np.ndarray, obs_speed_mps: np.ndarray) -> np.ndarray:
    """Reward r = -log(|V_sim - V_obs| / max(V_obs, floor) + eps); higher is better."""
    rel = np.abs(sim_speed_mps - obs_speed_mps) / np.maximum(obs_speed_mps, SPEED_FLOOR_MPS)
    return -np.log(rel + REWARD_EPS)


def rmspe(sim_speed_mps: np.ndarray, obs_speed_mps: np.ndarray) -> float:
    """Pooled root mean square percentage error of speed, as a fraction (0.0755 = 7.55 %)."""
    sim = np.asarray(sim_speed_mps, dtype=float)
    obs = np.asarray(obs_speed_mps, dtype=float)
    den = float(np.sum(obs**2))
    if den <= 0.0:
        raise ValueError("RMSPE is undefined when every observed speed is zero")
    return float(np.sqrt(np.sum((sim - obs) ** 2) / den))


SPEED_CHANGE_LAG_S = 1.0
"""Lag over which a follower's speed changes are compared with its leader's (replay) or the
recorded follower's (the closed-loop loss's fluctuation term), s."""


def speed_change_energy(speed_mps, lag_steps: int):
    """Σ over each row of (v(t + lag) - v(t))², m²/s², (N,) from speeds (N, S): how much a
    driver's speed moves over ``lag_steps``. Numpy arrays or torch tensors alike (the
    closed-loop loss takes gradients through it)."""
    if not 1 <= lag_steps < speed_mps.shape[-1]:
        raise ValueError(f"lag_steps must be in [1, {speed_mps.shape[-1]}), got {lag_steps}")
    return ((speed_mps[..., lag_steps:] - speed_mps[..., :-lag_steps]) ** 2).sum(-1)


def following_ttc_drac(gap_m, follower_speed_mps, leader_speed_mps):
    """Time to collision and deceleration rate to avoid the crash of a follower closing on
    its leader at constant speeds (SUMO's SSM definitions for a following situation).

    TTC = gap / (v_f - v_l) s and DRAC = (v_f - v_l)² / (2 gap) m/s² while closing
    (v_f > v_l, gap > 0); otherwise TTC = inf and DRAC = 0 (no collision course). ``gap_m``
    is bumper to bumper, m; speeds in m/s. Returns (ttc_s, drac_mps2).
    """
    gap = np.asarray(gap_m, dtype=float)
    closing = np.asarray(follower_speed_mps, dtype=float) - np.asarray(leader_speed_mps,
                                                                       dtype=float)
    on_course = (closing > 0) & (gap > 0)
    with np.errstate(divide="ignore", invalid="ignore"):
        ttc = np.where(on_course, gap / closing, np.inf)
        drac = np.where(on_course, closing**2 / (2 * gap), 0.0)
    return ttc, drac


def merge_ttc_drac(follower_to_merge_m, leader_to_merge_m, follower_length_m,
                   leader_length_m, follower_speed_mps, leader_speed_mps):
    """Time to collision and deceleration rate to avoid it of two vehicles approaching a
    merge (the start of the lane both enter) from different lanes, at constant speeds.

    Each vehicle holds the merge point from its entry e = d / v to its exit
    x = (d + length) / v (d its front's distance to the point, m; never, at v <= 0); the
    follower is the one farther away. Their paths meet only from the merge point on, so:

    - both hold it at once (e_f < x_l and e_l < x_f): they collide there, TTC = the later
      entry, max(e_f, e_l); DRAC = the follower's constant deceleration to enter only as
      the leader's rear leaves, 2 (v_f x_l − d_f) / x_l², or to stop before the point,
      v_f² / (2 d_f), where it would stop before x_l;
    - the leader's rear leaves first (x_l <= e_f): it is then an ordinary leader on the
      lane, gap g = d_f − d_l − length_l, and :func:`following_ttc_drac` applies;
    - otherwise the follower passes through first, and the other then trails it slower:
      TTC = inf, DRAC = 0.

    (The projected gap alone would give a TTC near 0 for two vehicles side by side far
    upstream of the point, on lanes that have not met yet.) Returns (ttc_s, drac_mps2).
    """
    d_f, d_l = (np.asarray(a, dtype=float) for a in (follower_to_merge_m, leader_to_merge_m))
    len_f, len_l = (np.asarray(a, dtype=float) for a in (follower_length_m, leader_length_m))
    v_f, v_l = (np.asarray(a, dtype=float) for a in (follower_speed_mps, leader_speed_mps))
    with np.errstate(divide="ignore", invalid="ignore"):
        e_f, x_f = (np.where(v_f > 0, d / v_f, np.inf) for d in (d_f, d_f + len_f))
        e_l, x_l = (np.where(v_l > 0, d / v_l, np.inf) for d in (d_l, d_l + len_l))
        both = (e_f < x_l) & (e_l < x_f)
        late = 2.0 * (v_f * x_l - d_f) / x_l**2
        stop = np.where(d_f > 0, v_f**2 / (2.0 * d_f), np.inf)
        drac_both = np.where(v_f * x_l <= 2.0 * d_f, late, stop)
    ttc, drac = following_ttc_drac(d_f - d_l - len_l, v_f, v_l)
    after = x_l <= e_f
    ttc = np.where(both, np.maximum(e_f, e_l), np.where(after, ttc, np.inf))
    drac = np.where(both, drac_both, np.where(after, drac, 0.0))
    return ttc, drac


def observed_accel(speed_mps: np.ndarray, dt_s: float) -> np.ndarray:
    """Forward-difference acceleration a(t) = (V(t+1) - V(t)) / dt along the last axis.

    The result has one element fewer than the input; replaying it through
    :func:`kinematic_step` reproduces the observed speeds exactly.
    """
    return np.diff(speed_mps, axis=-1) / dt_s


@dataclass(frozen=True)
class IDMParams:
    """Intelligent Driver Model parameters (Treiber, Hennecke & Helbing 2000)."""

    desired_speed_mps: float = 33.3
    """v0: speed on a free road, m/s."""
    time_headway_s: float = 1.5
    """T: desired time gap to the leader, s."""
    min_gap_m: float = 2.0
    """s0: jam distance, bumper to bumper, m."""
    max_accel_mps2: float = 1.0
    """a: maximum acceleration, m/s²."""
    comfort_decel_mps2: float = 1.5
    """b: comfortable deceleration (positive), m/s²."""
    delta: float = 4.0
    """acceleration exponent, dimensionless."""

    def as_array(self) -> np.ndarray:
        """The six parameters in declaration order."""
        return np.array(
            [
                self.desired_speed_mps,
                self.time_headway_s,
                self.min_gap_m,
                self.max_accel_mps2,
                self.comfort_decel_mps2,
                self.delta,
            ]
        )


def idm_accel(
    speed_mps: np.ndarray, dv_mps: np.ndarray, gap_m: np.ndarray, params: IDMParams
) -> np.ndarray:
    """IDM acceleration, m/s². ``dv_mps`` is V_L - V_F (the paper's sign).

    a = a_max [1 - (v/v0)^δ - (s*/s)^2],  s* = s0 + max(0, v T - v ΔV / (2 sqrt(a b))).
    The gap is floored at 0.1 m so that a collision state gives a finite hard brake.
    """
    p = params
    closing = -dv_mps  # V_F - V_L, positive when closing in
    s_star = p.min_gap_m + np.maximum(
        0.0,
        speed_mps * p.time_headway_s
        + speed_mps * closing / (2.0 * np.sqrt(p.max_accel_mps2 * p.comfort_decel_mps2)),
    )
    free = (np.maximum(speed_mps, 0.0) / p.desired_speed_mps) ** p.delta
    return p.max_accel_mps2 * (1.0 - free - (s_star / np.maximum(gap_m, 0.1)) ** 2)
