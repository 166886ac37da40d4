"""Closed-loop metrics of a policy, pooled and per site, as JSON and as a printed table."""

from __future__ import annotations

import numpy as np

from atd3_sumo.data.episode_set import EpisodeSet
from atd3_sumo.evaluation.closed_loop import evaluate
from atd3_sumo.observation import HISTORY_STEPS
from atd3_sumo.policy_file import Policy


def evaluate_by_site(policy: Policy, episodes: EpisodeSet) -> dict:
    """``{"rmspe", "spacing_rmse_m", "collisions", "drivers", "per_driver", ..., "per_site"}``.

    Every model is warmed up on the same T = 10 observed rows and judged on the rest.
    """
    if len(episodes) == 0:
        raise ValueError("no episodes to evaluate")
    history = max(HISTORY_STEPS, policy.history_steps)
    pooled = evaluate(policy, episodes, history, policy.accel_bounds_mps2).to_json()
    pooled["per_site"] = {}
    for site in np.unique(episodes.site):
        m = evaluate(policy, episodes.where_site(site), history, policy.accel_bounds_mps2)
        pooled["per_site"][str(site)] = {k: v for k, v in m.to_json().items() if k != "per_driver"}
    return pooled


def format_metrics(metrics: dict, what: str) -> str:
    """A small text table: one line per site, then the pooled line."""
    lines = [f"closed-loop metrics on {what}:",
             f"  {'site':10s} {'drivers':>7s} {'episodes':>8s} {'RMSPE %':>8s} "
             f"{'spacing RMSE m':>14s} {'collisions':>10s}"]
    rows = [*metrics.get("per_site", {}).items(), ("all", metrics)]
    for site, m in rows:
        lines.append(f"  {site:10s} {m['drivers']:7d} {m['episodes']:8d} {100 * m['rmspe']:8.2f} "
                     f"{m['spacing_rmse_m']:14.2f} {m['collisions']:10d}")
    return "\n".join(lines)
