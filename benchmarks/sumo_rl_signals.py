"""A signal controller's waiting time and queue among SUMO's drivers and among learned drivers.

Two controllers of one RESCO network of sumo-rl (default cologne1, one signal): sumo-rl's
fixed-time programs (``fixed_ts=True``) and a DQN agent of Stable-Baselines3 trained as
people train it, with sumo-rl's defaults (1-s SUMO steps, SUMO's own drivers, training
seeds 1000, 1001, ... one per episode). Each is evaluated on the SUMO seeds 0..N-1 (disjoint
from the training ones) in sumo-rl's own setting (1-s steps, SUMO's drivers) and through
:func:`atd3_sumo.integrations.sumo_rl.learned_sumo_rl_env` at 0.1-s steps with learned
drivers at each share (0 = SUMO's drivers at 0.1-s steps, 1.0 = every vehicle learned).
The measures are sumo-rl's own system metrics from its info dict, averaged over the
episode's decision steps (every ``delta_time`` = 5 s): ``system_mean_waiting_time`` (s, mean
over the vehicles in the network of SUMO's waiting time, the time a vehicle has spent
below 0.1 m/s since it last moved) and ``system_total_stopped`` (vehicles below 0.1 m/s).
Means over seeds with Student-t 95 % intervals, and paired differences by seed (share F
against share 0, DQN against fixed time) with their t intervals and sign-flip p
(:mod:`atd3_sumo.paired_stats`).

    LIBSUMO_AS_TRACI=1 nice .venv/bin/python benchmarks/sumo_rl_signals.py [--network cologne1]
        [--seeds 5] [--episode-s 900] [--train-steps 20000] [--shares 0 0.3 1]
        [--out runs/sumo_rl_signals]

Writes ``runs.jsonl`` (one line per evaluated episode, as it goes), ``results.json`` and
``results.md`` (the tables printed) to ``--out``, and the trained agent as ``dqn.zip``
(``--agent DQN.zip`` evaluates a saved one instead of training).
"""

from __future__ import annotations

import os

# before anything imports traci or sumo_rl: sumo-rl drives SUMO in process (libsumo)
os.environ.setdefault("LIBSUMO_AS_TRACI", "1")

import argparse  # noqa: E402
import json  # noqa: E402
import math  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

MEASURES = {"system_mean_waiting_time": "mean waiting time (s)",
            "system_total_stopped": "vehicles stopped"}
GRIDLOCK_S = 60.0
"""An episode whose vehicles' mean waiting time at its end exceeds this (s) is counted as
gridlocked (sumo-rl turns SUMO's teleports off, so a blocked junction never clears)."""
SUMO_RL = "sumo-rl (1 s, SUMO's drivers)"
TRAIN_SEED0 = 1000


def condition_name(share: float | None) -> str:
    return SUMO_RL if share is None else f"0.1 s, learned share {share:g}"


def plain_env(net: dict, episode_s: int, seed, fixed: bool):
    """sumo-rl's own SumoEnvironment, as people train and test in it."""
    from atd3_sumo.integrations.sumo_rl import _import_sumo_rl

    sumo_rl_env = _import_sumo_rl()
    return sumo_rl_env.SumoEnvironment(
        **{**net, "num_seconds": episode_s}, single_agent=True, sumo_seed=seed,
        fixed_ts=fixed, sumo_warnings=False, additional_sumo_cmd="--no-step-log true")


def train_dqn(net: dict, episode_s: int, steps: int, out: Path):
    """DQN on sumo-rl's single-agent env (sumo-rl's defaults), one training seed per
    episode; returns the model and its wall time (s)."""
    import gymnasium as gym
    from stable_baselines3 import DQN

    class SeedPerEpisode(gym.Wrapper):
        def __init__(self, env):
            super().__init__(env)
            self.next_seed = TRAIN_SEED0

        def reset(self, *, seed=None, options=None):
            self.next_seed += 1
            return self.env.reset(seed=self.next_seed - 1, options=options)

    env = SeedPerEpisode(plain_env(net, episode_s, TRAIN_SEED0, fixed=False))
    # settings like those of sumo-rl's DQN examples: learn from the first decision, one
    # update per decision, a small epsilon
    model = DQN("MlpPolicy", env, learning_rate=1e-3, learning_starts=0, train_freq=1,
                target_update_interval=500, exploration_initial_eps=0.05,
                exploration_final_eps=0.01, verbose=0, seed=0, device="cpu")
    t0 = time.perf_counter()
    model.learn(total_timesteps=steps)
    wall = time.perf_counter() - t0
    env.close()
    model.save(out / "dqn.zip")
    return model, wall


def episode(net: dict, episode_s: int, seed: int, share: float | None, model) -> dict:
    """One evaluation episode: the measures' means over its decision steps, and the
    learned drivers' summary."""
    from atd3_sumo.integrations.sumo_rl import learned_sumo_rl_env

    fixed = model is None
    if share is None:
        env = plain_env(net, episode_s, seed, fixed)
    else:
        env = learned_sumo_rl_env(**{**net, "num_seconds": episode_s}, share=share,
                                  sumo_seed=seed, fixed_ts=fixed, sumo_warnings=False,
                                  keep_traces=False)
    t0 = time.perf_counter()
    obs, _ = env.reset()
    infos, done = [], False
    while not done:
        action = 0 if fixed else int(model.predict(obs, deterministic=True)[0])
        obs, reward, terminated, truncated, info = env.step(action)
        if not np.all(np.isfinite(obs)) or not math.isfinite(reward):
            raise RuntimeError(f"non-finite observation or reward at {info['step']} s")
        infos.append(info)
        done = terminated or truncated
    env.close()
    row = {m: float(np.mean([i[m] for i in infos])) for m in MEASURES}
    row["final_waiting_time"] = float(infos[-1]["system_mean_waiting_time"])
    row["wall_s"] = time.perf_counter() - t0
    if share is not None:
        s = env.learned_episodes[-1].summary
        row.update({k: s[k] for k in ("vehicles", "learned_vehicles", "learned_control_steps",
                                      "collisions", "collisions_involving_learned")},
                   teleports=s["faults"]["teleports"])
    return row


def fmt(e, digits=2) -> str:
    f = f"{{:.{digits}f}}"
    if math.isnan(e.lo):
        return f.format(e.mean)
    return f"{f.format(e.mean)} [{f.format(e.lo)}, {f.format(e.hi)}]"


def tables(rows: list[dict], shares: list[float], seeds: list[int]) -> str:
    from atd3_sumo.paired_stats import mean_ci, paired_difference

    def values(ctrl, cond, m):
        by_seed = {r["seed"]: r[m] for r in rows
                   if r["controller"] == ctrl and r["condition"] == cond}
        return np.array([by_seed.get(s, math.nan) for s in seeds])

    conds = [SUMO_RL] + [condition_name(f) for f in shares]
    ctrls = ["fixed-time", "DQN"]
    out = []
    for m, label in MEASURES.items():
        out += [f"\n{label}: mean over {len(seeds)} seeds [95 % t interval]\n",
                "| condition | " + " | ".join(ctrls) + " | DQN − fixed-time (paired, p) |",
                "|---|---|---|---|"]
        for c in conds:
            cells = [fmt(mean_ci(values(k, c, m))) for k in ctrls]
            d = paired_difference(values("DQN", c, m), values("fixed-time", c, m))
            out.append(f"| {c} | " + " | ".join(cells) + f" | {fmt(d)}, p {d.p:.3g} |")
        ref = condition_name(shares[0])
        out += [f"\n{label}: paired difference by seed against {ref}\n",
                "| condition | " + " | ".join(f"{k} (p)" for k in ctrls) + " |",
                "|---|---|---|"]
        for c in conds:
            if c == ref:
                continue
            cells = []
            for k in ctrls:
                d = paired_difference(values(k, c, m), values(k, ref, m))
                cells.append(f"{fmt(d)}, p {d.p:.3g}")
            out.append(f"| {c} | " + " | ".join(cells) + " |")
    out += [f"\nper seed: mean waiting time (s); * = gridlocked (mean waiting time above "
            f"{GRIDLOCK_S:g} s at the episode's end)\n",
            "| condition | controller | " + " | ".join(f"seed {s}" for s in seeds) + " |",
            "|---|---|" + "---|" * len(seeds)]
    for c in conds:
        for k in ctrls:
            by_seed = {r["seed"]: r for r in rows if r["controller"] == k and r["condition"] == c}
            cells = [f"{by_seed[s]['system_mean_waiting_time']:.2f}"
                     + ("*" if by_seed[s]["final_waiting_time"] > GRIDLOCK_S else "")
                     if s in by_seed else "" for s in seeds]
            out.append(f"| {c} | {k} | " + " | ".join(cells) + " |")
    learned = [r for r in rows if "learned_vehicles" in r]
    if learned:
        out += ["\nlearned drivers (sums over all episodes of a condition)\n",
                "| condition | controller | vehicles | learned vehicles | learned control steps "
                "| collisions | involving learned | teleports |",
                "|---|---|---|---|---|---|---|---|"]
        for c in conds[1:]:
            for k in ctrls:
                rs = [r for r in learned if r["condition"] == c and r["controller"] == k]
                sums = [sum(r[x] for r in rs) for x in (
                    "vehicles", "learned_vehicles", "learned_control_steps", "collisions",
                    "collisions_involving_learned", "teleports")]
                out.append(f"| {c} | {k} | " + " | ".join(str(x) for x in sums) + " |")
    return "\n".join(out)


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--network", default="cologne1", help="a RESCO network of sumo-rl")
    ap.add_argument("--seeds", type=int, default=5, help="evaluation SUMO seeds 0..N-1")
    ap.add_argument("--episode-s", type=int, default=900,
                    help="simulated seconds per episode, training and evaluation")
    ap.add_argument("--train-steps", type=int, default=20_000,
                    help="DQN agent steps (one per delta_time = 5 simulated s)")
    ap.add_argument("--shares", type=float, nargs="+", default=[0.0, 0.3, 1.0],
                    help="learned shares at 0.1-s steps; the first is the paired reference")
    ap.add_argument("--agent", type=Path, default=None,
                    help="a DQN agent saved by an earlier run (its dqn.zip) instead of training")
    ap.add_argument("--out", type=Path, default=Path("runs/sumo_rl_signals"))
    args = ap.parse_args(argv)
    import torch

    torch.set_num_threads(1)
    from atd3_sumo.integrations.sumo_rl import resco_network

    args.out.mkdir(parents=True, exist_ok=True)
    net = resco_network(args.network)
    seeds = list(range(args.seeds))
    t0 = time.perf_counter()
    if args.agent is None:
        model, train_wall = train_dqn(net, args.episode_s, args.train_steps, args.out)
        trained = (f"DQN {args.train_steps} steps on {args.network} ({args.episode_s} s "
                   f"episodes, 1-s steps, SUMO's drivers) in {train_wall:.0f} s")
    else:
        from stable_baselines3 import DQN

        model, train_wall = DQN.load(args.agent, device="cpu"), None
        trained = f"DQN loaded from {args.agent}"
    print(trained, flush=True)
    rows = []
    with open(args.out / "runs.jsonl", "w") as log:
        for seed in seeds:
            for share in [None, *args.shares]:
                for ctrl, m in (("fixed-time", None), ("DQN", model)):
                    row = {"controller": ctrl, "condition": condition_name(share),
                           "seed": seed, **episode(net, args.episode_s, seed, share, m)}
                    rows.append(row)
                    log.write(json.dumps(row) + "\n")
                    log.flush()
                    print(json.dumps(row), flush=True)
    text = (f"{args.network}, {args.episode_s} s episodes from {net['begin_time']} s, seeds "
            f"{seeds[0]}-{seeds[-1]}; {trained}; "
            f"all in {time.perf_counter() - t0:.0f} s\n" + tables(rows, args.shares, seeds))
    print(text)
    (args.out / "results.md").write_text(text + "\n")
    (args.out / "results.json").write_text(json.dumps(
        {"network": args.network, "episode_s": args.episode_s, "seeds": seeds,
         "agent": str(args.agent) if args.agent else None, "train_steps": args.train_steps,
         "train_wall_s": train_wall, "shares": args.shares,
         "runs": rows}, indent=2) + "\n")
    print(f"results in {args.out}")


if __name__ == "__main__":
    main()
