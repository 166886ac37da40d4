"""Every driver scored while unseen, and whether an ensemble's spread says where it errs.

An ensemble cross-validated over drivers (:mod:`atd3_sumo.training.ensemble`) holds each
training driver out of one member. :func:`unseen_scores` scores every driver of an episode
set with a model that never trained on it: a training driver by the member that left it
out, a driver no member saw (validation, test) by the whole ensemble; every driver drives
as the unknown driver (z = 0), beside IDM-CMA on the same episodes. Where a site has a
handful of drivers (OpenACC), this is leave-one-fold-out cross-validation over drivers
instead of one test driver.

:func:`spread_vs_error` rolls an ensemble out (closed loop, the leader replayed) and asks
whether the members' spread predicts the error: per episode, its mean spread against its
RMSPE (Spearman's rho per site), and per decision, the spread inside and outside another
policy's training box (e.g. the NGSIM-only file's).
"""

from __future__ import annotations

import numpy as np
from scipy.stats import spearmanr

from atd3_sumo.data.episode_set import EpisodeSet
from atd3_sumo.envelope import TrainingEnvelope
from atd3_sumo.envs.rollout import rollout, rollout_with_spread
from atd3_sumo.observation import warmup_steps
from atd3_sumo.physics import rmspe
from atd3_sumo.policy_file import Policy
from atd3_sumo.scoring import evaluate, score


def held_out_by(policy: Policy) -> dict[str, int]:
    """Training driver -> the member of ``policy`` that was trained without it (empty for a
    policy that is no cross-validated ensemble)."""
    return {d: k for k, m in enumerate(policy.metadata.get("members", []))
            for d in m.get("held_out_drivers", [])}


def unseen_scores(policy: Policy, episodes: EpisodeSet, idm) -> list[dict]:
    """One row per driver of ``episodes``: who scored it unseen ('member k' or 'ensemble';
    'seen' where ``policy`` trained on the driver with every network it has), its RMSPE,
    IDM-CMA's (``idm``, a driver model) and their ratio, and collisions."""
    history = warmup_steps(policy.history_steps)
    held = held_out_by(policy)
    known = set(policy.drivers.driver_ids) if policy.drivers is not None else set()
    drivers = np.asarray(episodes.driver_id).astype(str)
    scorer = {d: (f"member {held[d]}" if d in held else "seen" if d in known else "ensemble"
                  if policy.members > 1 else "policy") for d in np.unique(drivers)}
    idm_metrics = evaluate(idm, episodes, history, policy.accel_bounds_mps2)
    rows = []
    for who in sorted(set(scorer.values())):
        mask = np.isin(drivers, [d for d, w in scorer.items() if w == who])
        model = policy.member(int(who.split()[1])) if who.startswith("member") else policy
        part = episodes.subset(np.flatnonzero(mask))
        result = rollout(model, part, history, policy.accel_bounds_mps2)
        metrics = score(result, part, history)
        for d, value in metrics.per_driver_rmspe.items():
            mine = part.driver_id.astype(str) == d
            rows.append({"driver": d, "site": str(part.site[mine][0]), "scored_by": who,
                         "episodes": int(mine.sum()), "rmspe": value,
                         "idm_rmspe": idm_metrics.per_driver_rmspe[d],
                         "ratio": value / idm_metrics.per_driver_rmspe[d],
                         "collisions": int(result.collided[mine].sum())})
    return sorted(rows, key=lambda r: (r["site"], r["driver"]))


def site_summary(rows: list[dict]) -> dict:
    """Per site over its unseen drivers (``rows`` of :func:`unseen_scores`, 'seen' left
    out): drivers, mean and worst ratio to IDM-CMA, collisions."""
    out = {}
    for site in sorted({r["site"] for r in rows}):
        mine = [r for r in rows if r["site"] == site and r["scored_by"] != "seen"]
        if mine:
            ratios = [r["ratio"] for r in mine]
            out[site] = {"drivers": len(mine), "mean_ratio": float(np.mean(ratios)),
                         "worst_ratio": float(np.max(ratios)),
                         "worst_driver": mine[int(np.argmax(ratios))]["driver"],
                         "collisions": int(sum(r["collisions"] for r in mine))}
    return out


def spread_vs_error(policy: Policy, episodes: EpisodeSet,
                    box: TrainingEnvelope | None = None) -> dict:
    """Does the members' spread predict the error? Per site: Spearman's rho (and p) of each
    episode's mean spread against its RMSPE; per decision, the share above the policy's
    threshold; with ``box``, the same inside and outside it."""
    history = warmup_steps(policy.history_steps)
    result, spread = rollout_with_spread(policy, episodes, history, policy.accel_bounds_mps2)
    threshold = (policy.spread_threshold.threshold_mps2 if policy.spread_threshold
                 else np.nan)
    obs_speed = episodes.speed_mps[:, history:]
    error = np.array([rmspe(result.speed_mps[i], obs_speed[i]) for i in range(len(episodes))])
    newest = result.observations[:, history - 1:-1]  # each decision's newest observation
    inside = box.contains(newest) if box is not None else None
    out = {"threshold_mps2": threshold, "sites": {}}
    for site in sorted(set(episodes.site.astype(str))):
        m = episodes.site.astype(str) == site
        per_episode = spread[m].mean(axis=1)
        rho, p = (spearmanr(per_episode, error[m]) if m.sum() > 2 else (np.nan, np.nan))
        row = {"episodes": int(m.sum()), "drivers": len(set(episodes.driver_id[m])),
               "spearman_rho": float(rho), "spearman_p": float(p),
               "mean_spread_mps2": float(spread[m].mean()),
               "share_above_threshold": float(np.mean(spread[m] > threshold))}
        if inside is not None:
            for name, where in (("inside_box", inside[m]), ("outside_box", ~inside[m])):
                row[name] = {"decisions": int(where.sum()),
                             "mean_spread_mps2": float(spread[m][where].mean())
                             if where.any() else np.nan,
                             "share_above_threshold": float(np.mean(
                                 spread[m][where] > threshold)) if where.any() else np.nan}
        out["sites"][site] = row
    return out
