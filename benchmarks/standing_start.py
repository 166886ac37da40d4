"""Do learned drivers close up to a standing car? Every training driver, at rest behind one.

On a ring of learned cars a jam ends only if drivers at rest close up to a standing leader
and start again; a population whose drivers stay put keeps the whole ring standing. This
script replays, closed loop, one 31-s episode per driver of a policy's population (and its
unknown driver, z = 0): the follower at rest, its leader at rest ``--gap`` metres ahead for
the whole episode, and reports per gap how many drivers closed up by more than 1 m, their
median top speed and the median gap they end at. With ``--leader-accel`` the leader pulls
away instead (from rest after 2 s, up to 8 m/s) and the report is when each follower passes
1 m/s.

    .venv/bin/python benchmarks/standing_start.py POLICY [POLICY ...] [--gap 6 10 20 35]
        [--leader-accel 0]
"""

from __future__ import annotations

import argparse
from dataclasses import replace
from pathlib import Path

import numpy as np

from atd3_sumo.data.synthetic import synthetic_episodes
from atd3_sumo.driver_population import MEAN_DRIVER
from atd3_sumo.envs.rollout import rollout
from atd3_sumo.observation import warmup_steps
from atd3_sumo.policy_file import load_policy

ROWS = 310
"""Rows of each episode (0.1 s each): the observed warm-up, then the simulated rest."""
HOLD_S = 2.0
"""A leader that pulls away does so this long after the episode starts, s."""
LEADER_TOP_MPS = 8.0
"""Speed at which a leader that pulls away stops accelerating, m/s."""


def standing_episodes(n: int, gap_m: float, leader_accel_mps2: float, dt_s: float = 0.1):
    """``n`` identical episodes: follower at rest ``gap_m`` behind a leader at rest that,
    with ``leader_accel_mps2`` > 0, pulls away after ``HOLD_S``."""
    t = np.arange(ROWS) * dt_s
    leader = np.clip((t - HOLD_S) * leader_accel_mps2, 0.0, LEADER_TOP_MPS)
    zeros = np.zeros((n, ROWS))
    return replace(synthetic_episodes(n, n_steps=ROWS), speed_mps=zeros, accel_mps2=zeros,
                   leader_speed_mps=np.tile(leader, (n, 1)), gap_m=np.full((n, ROWS), gap_m))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("policies", nargs="+", type=Path)
    ap.add_argument("--gap", type=float, nargs="+", default=[6.0, 10.0, 20.0, 35.0],
                    help="initial gaps, m (default 6 10 20 35)")
    ap.add_argument("--leader-accel", type=float, default=0.0,
                    help="the leader pulls away at this m/s² (default 0: it stays)")
    args = ap.parse_args()
    if min(args.gap) <= 0 or args.leader_accel < 0:
        raise SystemExit("--gap must be > 0 and --leader-accel >= 0")
    for path in args.policies:
        policy = load_policy(path)
        if policy.drivers is None:
            raise SystemExit(f"{path} is not driver-conditioned: it has no population")
        z = np.vstack([policy.drivers.vector(MEAN_DRIVER)[None], policy.drivers.z])
        history = warmup_steps(policy.history_steps)
        print(f"{path}: {len(z) - 1} training drivers and the unknown driver")
        for gap in args.gap:
            eps = standing_episodes(len(z), gap, args.leader_accel)
            sim = rollout(policy.as_drivers(z), eps, history, policy.accel_bounds_mps2)
            simulated_s = (ROWS - history) * eps.dt_s
            if args.leader_accel > 0:
                passed = sim.speed_mps > 1.0
                # simulated step i is the episode's row history + i
                start_s = np.where(passed.any(1),
                                   (history + passed.argmax(1)) * eps.dt_s - HOLD_S, np.inf)
                print(f"  gap {gap:5.1f} m: never passed 1 m/s {int(np.isinf(start_s).sum())}"
                      f"/{len(z)}; median {np.median(start_s):.1f} s after the leader "
                      f"started (unknown driver {start_s[0]:.1f} s)")
            else:
                closed = sim.gap_m[:, -1] < gap - 1.0
                print(f"  gap {gap:5.1f} m: closed up > 1 m in {simulated_s:.0f} s "
                      f"{int(closed.sum())}/{len(z)}"
                      f"; median top speed {np.median(sim.speed_mps.max(1)):.2f} m/s, final "
                      f"gap {np.median(sim.gap_m[:, -1]):.1f} m")


if __name__ == "__main__":
    main()
