"""Steps per second of the replay VectorEnv against gymnasium's SyncVectorEnv of single envs.

Both step the same episodes with the same draws (tests/envs/test_gym_envs.py checks they agree
step for step); the VectorEnv does it in one numpy update per step. Timings are noisy on a
shared machine: the two are interleaved, repeated, and compared by the ratio of their best.

    .venv/bin/python benchmarks/vector_env_speed.py [--num-envs 64] [--steps 400] [--repeats 3]
"""

from __future__ import annotations

import argparse
import time

import gymnasium as gym
import numpy as np

import atd3_sumo.envs  # noqa: F401  (registers the environment)
from atd3_sumo.data.synthetic import synthetic_episodes
from atd3_sumo.envs.registration import ENV_ID


def steps_per_second(envs, steps: int) -> float:
    """Environment steps (sub-environments × vector steps) per second, zero actions."""
    envs.reset(seed=0)
    action = np.zeros(envs.action_space.shape, dtype=np.float32)
    t = time.perf_counter()
    for _ in range(steps):
        envs.step(action)
    return envs.num_envs * steps / (time.perf_counter() - t)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--num-envs", type=int, default=64)
    ap.add_argument("--steps", type=int, default=400)
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()
    episodes = synthetic_episodes(32, 410, seed=0)
    modes = {"vector_entry_point": "VectorEnv", "sync": "SyncVectorEnv"}
    best = {name: 0.0 for name in modes.values()}
    for _ in range(args.repeats):
        for mode, name in modes.items():
            envs = gym.make_vec(ENV_ID, num_envs=args.num_envs, vectorization_mode=mode,
                                data=episodes)
            best[name] = max(best[name], steps_per_second(envs, args.steps))
    for name, sps in best.items():
        print(f"{name:14s} {sps:10.0f} steps/s")
    print(f"VectorEnv / SyncVectorEnv: {best['VectorEnv'] / best['SyncVectorEnv']:.1f}x "
          f"({args.num_envs} envs, best of {args.repeats})")


if __name__ == "__main__":
    main()
