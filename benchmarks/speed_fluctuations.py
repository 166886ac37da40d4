"""How much of their leader's speed fluctuations policies pass on, against the people.

Replays every episode of a split closed loop (only the leader replayed) and prints, per site
and pooled, the transfer ratio sqrt(E(follower) / E(leader)) of 1-s speed changes
(``atd3_sumo.evaluation.fluctuations``) of the recorded followers and of each policy's,
and the policy's over the people's: under 1, the policy damps what people pass on. A
driver-conditioned policy drives as its unknown driver (z = 0); with ``--own-drivers``
(training split only) every episode of a driver the policy knows is driven by that driver's
z, the others by the unknown driver (the count is printed).

    .venv/bin/python benchmarks/speed_fluctuations.py POLICY [POLICY ...]
        [--cache runs/cache_all] [--split test] [--own-drivers] [--json FILE]
"""

from __future__ import annotations

import argparse
import json
from dataclasses import asdict
from pathlib import Path

import numpy as np

from atd3_sumo.data.prepare import load_split
from atd3_sumo.driver_population import MEAN_DRIVER
from atd3_sumo.envs.rollout import rollout
from atd3_sumo.evaluation.fluctuations import transfer_ratios
from atd3_sumo.observation import warmup_steps
from atd3_sumo.policy_file import load_policy


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("policies", nargs="+", type=Path)
    ap.add_argument("--cache", type=Path, default=None, help="episode cache (default: data/cache)")
    ap.add_argument("--split", default="test", choices=("train", "validation", "test"))
    ap.add_argument("--own-drivers", action="store_true",
                    help="drive each training episode with its own driver's z")
    ap.add_argument("--json", type=Path)
    args = ap.parse_args()
    if args.own_drivers and args.split != "train":
        raise SystemExit("--own-drivers needs --split train: only training drivers have a z")
    episodes = load_split(args.split, args.cache)
    report = {}
    for path in args.policies:
        policy = load_policy(path)
        model = policy
        if args.own_drivers:
            if policy.drivers is None:
                raise SystemExit(f"{path} is not driver-conditioned: it has no drivers")
            known = set(policy.drivers.driver_ids)
            # drivers the policy was not trained on (another cache's) drive as the unknown one
            own = np.array([d in known for d in episodes.driver_id])
            print(f"{path}: {own.sum()} of {len(own)} episodes driven by their own driver's z")
            model = policy.as_drivers(np.stack([
                policy.drivers.vector(d if d in known else MEAN_DRIVER)
                for d in episodes.driver_id]))
        history = warmup_steps(policy.history_steps)
        sim = rollout(model, episodes, history, policy.accel_bounds_mps2).speed_mps
        rows = transfer_ratios(sim, episodes, history)
        report[str(path)] = [asdict(r) | {"model_over_people": r.model_over_people} for r in rows]
        print(f"{path} ({args.split} split, 1-s speed changes, follower over leader):")
        print(f"  {'site':<18}{'episodes':>9}{'people':>8}{'policy':>8}{'policy/people':>15}")
        for r in rows:
            print(f"  {r.site:<18}{r.episodes:9d}{r.people:8.3f}{r.model:8.3f}"
                  f"{r.model_over_people:15.3f}")
    if args.json:
        args.json.write_text(json.dumps(report, indent=1) + "\n")
        print(f"wrote {args.json}")


if __name__ == "__main__":
    main()
