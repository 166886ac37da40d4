"""Closed-loop metrics of a policy, pooled and per site, as JSON and as a printed table."""

from __future__ import annotations

from collections import Counter

import numpy as np

from atd3_sumo.data.episode_set import EpisodeSet
from atd3_sumo.envs.rollout import Rollout, rollout
from atd3_sumo.observation import warmup_steps
from atd3_sumo.policy_file import Policy
from atd3_sumo.scoring import score


def evaluate_by_site(policy: Policy, episodes: EpisodeSet) -> dict:
    """``{"rmspe", "rmspe_ci95", "spacing_rmse_m", "collisions", "drivers", "per_driver", ...,
    "per_site", "episode_rows"}``.

    Every model is warmed up on the same observed rows (:func:`warmup_steps`) and judged on
    the rest.
    """
    if len(episodes) == 0:
        raise ValueError("no episodes to evaluate")
    history = warmup_steps(policy.history_steps)
    return score_by_site(rollout(policy, episodes, history, policy.accel_bounds_mps2),
                         episodes, history)


def score_by_site(result: Rollout, episodes: EpisodeSet, history: int) -> dict:
    """The metrics of :func:`evaluate_by_site` for a rollout of any driver model."""
    pooled = score(result, episodes, history).to_json()
    pooled["per_site"] = {}
    for site in np.unique(episodes.site):
        here = episodes.site == site
        m = score(result.subset(here), episodes.subset(here), history)
        pooled["per_site"][str(site)] = {k: v for k, v in m.to_json().items() if k != "per_driver"}
    pooled["warmup_steps"], pooled["simulated_steps"] = history, episodes.n_steps - history
    return pooled


def format_metrics(metrics: dict, what: str) -> str:
    """A small text table: one line per site, then the pooled line."""
    lines = [f"closed-loop metrics on {what}:",
             f"  {'site':10s} {'drivers':>7s} {'episodes':>8s} {'RMSPE %':>8s} "
             f"{'95 % CI (drivers)':>18s} {'spacing RMSE m':>14s} {'collisions':>10s}"]
    rows = [*metrics.get("per_site", {}).items(), ("all", metrics)]
    for site, m in rows:
        lo, hi = (100 * x for x in m["rmspe_ci95"])
        lines.append(f"  {site:10s} {m['drivers']:7d} {m['episodes']:8d} {100 * m['rmspe']:8.2f} "
                     f"{f'[{lo:.2f}, {hi:.2f}]':>18s} {m['spacing_rmse_m']:14.2f} "
                     f"{m['collisions']:10d}")
    return "\n".join(lines)


TRAINER_NAMES = {
    "closed-loop rollouts (differentiable replay)": "ATD3 actor, closed-loop trained",
    "td3": "ATD3 (TD3)",
    "ddpg": "DDPG",
}


def model_card(policy: Policy, metrics: dict) -> str:
    """A Markdown model card from a trained policy's metadata and its test metrics."""
    md = policy.metadata
    ensemble = md.get("members")  # a cross-validated ensemble: one recipe, K members
    distilled = md.get("distillation") if ensemble else None  # students of an ensemble's
    if distilled:                                               # members: the teacher's recipe
        cfg = md["teacher"]["config"]["member"]
    else:
        cfg = md.get("config", {}).get("member", {}) if ensemble else md.get("config", {})
    spec = policy.spec
    trainer = md.get("trainer", "policy")
    name = TRAINER_NAMES.get(trainer, trainer)
    if md.get("started_from"):
        name += f", started from the {TRAINER_NAMES.get(md['started_from'], md['started_from'])}"
    if policy.drivers is not None:
        name += ", driver-conditioned (a population of drivers)"
    stages = md.get("stages") or [{"trainer": trainer, "wall_s": md.get("train_wall_s")}]
    if "best_update" in md or ensemble:
        of = distilled["updates"] if distilled else sum(u for _, u in cfg.get("phases", []))
        kept = (f"update {md['best_update']} of {md.get('updates_done', '?')}" if not ensemble
                else "updates " + ", ".join(str(m["best_update"]) for m in ensemble)
                + f" of {of}, each by its held-out fold")
        rows = ("every recorded row of the training drivers" if cfg.get("all_rows")
                else "the training episodes")
        recipe = (f"phases (rollout steps, updates) {cfg.get('phases')}, batch "
                  f"{cfg.get('batch_size')}, lr {cfg.get('learning_rate')}, loss "
                  f"{cfg.get('loss')}, windows every {cfg.get('window_stride_steps')} rows of "
                  f"{rows}, weighting '{cfg.get('weighting', 'rows')}'"
                  + (" (the normaliser's rows weighed the same way)"
                     if cfg.get("weighted_normalizer") else ""))
        if distilled:
            recipe = (f"distilled from {md['teacher']['file']}: {distilled['updates']} updates "
                      f"of {distilled['batch_size']} rollouts of {distilled['rollout_steps']} "
                      f"steps, half driven by the member and half by the student, lr "
                      f"{distilled['learning_rate']}, attention weight "
                      f"{distilled['attention_weight']}; the members' recipe: {recipe}")
    else:
        kept = (f"epoch {md.get('best_epoch')}" if md.get("best_epoch", -1) >= 0
                else "the starting actor (no TD3 epoch beat it on validation)")
        recipe = (f"{cfg.get('epochs')} epochs, actor lr {cfg.get('actor_lr')}, critic lr "
                  f"{cfg.get('critic_lr')}, γ {cfg.get('gamma')}, τ {cfg.get('tau')}, critic "
                  f"warm-up {cfg.get('critic_warmup_epochs', 0)} epochs, anchor weight "
                  f"{cfg.get('anchor_weight', 0.0)}")
    lines = [
        f"# {name}: car-following policy",
        "",
        f"- architecture: {spec.architecture} actor, hidden {spec.hidden_size}"
        + (f", an ensemble of {spec.ensemble_size} members ({spec.ensemble_combine} "
           "acceleration, mean β)" if spec.ensemble_size > 1 else "")
        + f", reads the last {spec.history_steps} observations (V_F m/s, ΔV = V_L - V_F m/s, "
        f"bumper-to-bumper gap m), {policy.dt_s} s steps",
        f"- acceleration bounds: [{spec.accel_min_mps2}, {spec.accel_max_mps2}] m/s²",
        f"- input normalisation: mean {[round(x, 3) for x in policy.normalizer.mean]}, "
        f"std {[round(x, 3) for x in policy.normalizer.std]}",
        f"- training data digest: `{md.get('train_digest', 'n/a')}`",
        f"- recipe: {recipe}; seed "
        + (", ".join(str(m["seed"]) for m in ensemble) if ensemble else
           f"{cfg.get('seed', 'n/a')}"),
        f"- kept: {kept} (validation RMSPE {100 * md.get('val_rmspe', float('nan')):.2f} %, "
        f"{md.get('val_collisions', 'n/a')} validation collisions)",
        "- training wall time: " + "; ".join(f"{s['trainer']} {s['wall_s']:.0f} s"
                                            for s in stages if s.get("wall_s") is not None)
        + (f"; the teacher's members, summed {md['teacher']['train_time_s']:.0f} s"
           if distilled and md["teacher"].get("train_time_s") is not None else ""),
        f"- code version: {md.get('code_version', 'n/a')}",
    ]
    if ensemble:
        c = md["calibration"]
        scores = "; ".join(f"{k}: {100 * v['rmspe_driver_mean']:.2f} % (collisions "
                           f"{v['collisions']})" for k, v in c["validation"].items())
        t = c["spread_threshold"]
        made = (f"{len(ensemble)} members, each trained without one of {len(ensemble)} folds "
                "of the training drivers (stratified by site) and kept at the update that "
                "drove its fold best (the mean of the fold drivers' RMSPEs): every choice "
                "a member made was made on drivers it never trained on.")
        if distilled:
            made = (f"{len(ensemble)} students of hidden {spec.hidden_size}: student k learnt "
                    f"to decide and attend as member k of {md['teacher']['file']} does, on "
                    "the states of closed-loop rollouts over member k's training drivers "
                    "(driven as their own driver, a drawn one or the unknown one; half by "
                    "the member, half by the student, with the members' barrier on its "
                    "gaps), and was kept at the "
                    "update that drove member k's held-out fold (as the unknown driver and as "
                    "drawn drivers) with the fewest collisions nearest its member's decisions "
                    "(RMS difference on the fold: "
                    + ", ".join(f"{m['fold_imitation_mse'] ** 0.5:.3f}" for m in ensemble)
                    + " m/s²; collisions as drawn drivers: "
                    + ", ".join(str(m["fold_drawn_collisions"]) for m in ensemble)
                    + "): a driver held out of a member is unseen by its student too. " + made)
        lines += ["", "## Ensemble", "", made, "",
                  "| member | seed | held-out drivers | kept update | fold RMSPE (driver "
                  "mean) | fold collisions | training s |", "|---|---|---|---|---|---|---|"]
        lines += [f"| {k} | {m['seed']} | {len(m['held_out_drivers'])} | {m['best_update']} | "
                  f"{100 * (m['fold_rmspe_driver_mean'] or float('nan')):.2f} % | "
                  f"{m['fold_collisions']} | {m['train_time_s']:.0f} |"
                  for k, m in enumerate(ensemble)]
        drawn = ("" if t.get("drawn_threshold_mps2") is None else
                 f" driven by the unknown driver, and {t['drawn_threshold_mps2']:.3f} m/s² on "
                 "as many of those driven by drawn training drivers (the threshold of a "
                 "training driver's decision)")
        lines += ["", f"On the validation split (drivers no member saw), the members' "
                  f"accelerations joined by their mean or median scored (mean of the "
                  f"validation drivers' RMSPEs) {scores}: the file joins them by "
                  f"**{c['combine']}**. The spread (standard deviation of the members' "
                  f"accelerations) exceeds {t['threshold_mps2']:.3f} m/s² on "
                  f"{100 - t['percentile']:g} % of the {t['rows']} decisions of the "
                  f"closed-loop validation rollouts{drawn}: in SUMO, a decision above it "
                  "is handed to SUMO as `uncertain` (`--envelope-rule`)."]
    if policy.drivers is not None:
        pop = policy.drivers
        sites = ", ".join(f"{n} on {site}" for site, n in
                          sorted(Counter(pop.sites).items()))
        lines += ["", "## Drivers", "",
                  f"A driver-conditioned actor: besides the observations it reads a driver "
                  f"vector z of {pop.dim} numbers"
                  + (f" ({spec.driver_dim} per member: each member learned its own vector "
                     "per driver, and a driver held out of a member is, to it, the unknown "
                     "driver)" if ensemble else "")
                  + f". Each of the {len(pop)} training drivers "
                  f"({sites}) has its own z, learned with the actor (an auto-decoder, prior "
                  f"weight {cfg.get('driver_prior_weight')} on |z|²); "
                  f"{100 * cfg.get('unknown_driver_share', 0):.0f} % of the training "
                  "rollouts were driven with z = 0, the unknown driver (the prior mean).",
                  "",
                  "- evaluation without a known driver, and SUMO with `--drivers mean`: z = 0;",
                  "- SUMO by default: each learned vehicle draws one of the training "
                  "drivers, fixed by the run's seed and its vehicle id; a vehicle's or "
                  "vType's `atd3.driver` parameter pins one (an id of `policy.drivers`, or "
                  "`mean`);",
                  "- `atd3-sumo evaluate --driver personal|oracle` fits z to observed "
                  "driving (the actor frozen)."]
    if policy.envelope is not None:
        lines += ["", "## Training envelope", "",
                  "Decisions outside it are handed to SUMO by default (`--envelope allow` "
                  "keeps learned control and counts them).", "", "```text",
                  policy.envelope.describe(), "```"]
    lines += ["", "## Closed-loop test metrics", "",
              f"Warm-up on {metrics.get('warmup_steps', '?')} observed steps, then "
              f"{metrics.get('simulated_steps', '?')} simulated steps with only the leader "
              "replayed; 95 % intervals resample test drivers.", "", "```text",
              format_metrics(metrics, "the test split"), "```", ""]
    return "\n".join(lines)
