"""Closed-loop metrics of a policy, pooled and per site, as JSON and as a printed table."""

from __future__ import annotations

import numpy as np

from atd3_sumo.data.episode_set import EpisodeSet
from atd3_sumo.envs.rollout import rollout
from atd3_sumo.evaluation.closed_loop import score
from atd3_sumo.observation import HISTORY_STEPS
from atd3_sumo.policy_file import Policy


def evaluate_by_site(policy: Policy, episodes: EpisodeSet) -> dict:
    """``{"rmspe", "spacing_rmse_m", "collisions", "drivers", "per_driver", ..., "per_site"}``.

    Every model is warmed up on the same T = 10 observed rows and judged on the rest.
    """
    if len(episodes) == 0:
        raise ValueError("no episodes to evaluate")
    history = max(HISTORY_STEPS, policy.history_steps)
    result = rollout(policy, episodes, history, policy.accel_bounds_mps2)
    pooled = score(result, episodes, history).to_json()
    pooled["per_site"] = {}
    for site in np.unique(episodes.site):
        here = episodes.site == site
        m = score(result.subset(here), episodes.subset(here), history)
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


def model_card(policy: Policy, metrics: dict) -> str:
    """A Markdown model card from a trained policy's metadata and its test metrics."""
    md = policy.metadata
    cfg = md.get("config", {})
    spec = policy.spec
    trainer = md.get("trainer", "policy")
    name = "ATD3" if trainer == "td3" and spec.architecture == "attention" else trainer
    lines = [
        f"# {name} car-following policy",
        "",
        f"- architecture: {spec.architecture} actor, hidden {spec.hidden_size}, reads the last "
        f"{spec.history_steps} observations (V_F m/s, ΔV = V_L - V_F m/s, bumper-to-bumper gap "
        f"m), {policy.dt_s} s steps",
        f"- acceleration bounds: [{spec.accel_min_mps2}, {spec.accel_max_mps2}] m/s²",
        f"- input normalisation: mean {[round(x, 3) for x in policy.normalizer.mean]}, "
        f"std {[round(x, 3) for x in policy.normalizer.std]}",
        f"- training data digest: `{md.get('train_digest', 'n/a')}`",
        f"- seed {cfg.get('seed', 'n/a')}; {cfg.get('epochs', 'n/a')} epochs; best validation "
        f"epoch {md.get('best_epoch', 'n/a')} "
        f"(RMSPE {100 * md.get('val_rmspe', float('nan')):.2f} %)",
        f"- training wall time: {md.get('train_wall_s', float('nan')):.0f} s "
        f"(one CPU thread)",
        f"- code version: {md.get('code_version', 'n/a')}",
    ]
    lines += ["", "## Closed-loop test metrics", "",
              "Warm-up on 10 observed steps, then 400 simulated steps with only the leader "
              "replayed.", "", "```text", format_metrics(metrics, "the test split"), "```", ""]
    return "\n".join(lines)
