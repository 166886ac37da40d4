"""Cost of an ensemble's decision against one of its members and against a single network,
on one torch thread (as runs use it).

For N states (random, inside the training box) it times ``Policy.act`` of the ensemble
(:class:`~atd3_sumo.models.actors.EnsembleActor`: the members' accelerations, their
combination and spread), one member alone, and a single network of another file
(``--single``, default the NGSIM-only file, the default of the previous release). Each
figure is the median of ``--repeat`` timings of ``--calls`` calls; the rounds are
interleaved so that the noise of a busy machine falls on all alike.

    .venv/bin/python benchmarks/ensemble_pass.py [--policy P] [--single P] [--n 1000]
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from atd3_sumo.policy_file import load_policy
from atd3_sumo.shipped import POLICY_PATH
from atd3_sumo.torch_threads import one_torch_thread


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--policy", type=Path, default=POLICY_PATH)
    ap.add_argument("--single", type=Path, default=POLICY_PATH.with_name("atd3_ngsim.pt"))
    ap.add_argument("--n", type=int, nargs="+", default=[100, 1000])
    ap.add_argument("--calls", type=int, default=50)
    ap.add_argument("--repeat", type=int, default=7)
    args = ap.parse_args()
    ensemble, single = load_policy(args.policy), load_policy(args.single)
    if ensemble.members < 2:
        raise SystemExit(f"{args.policy} is a single network, not an ensemble")
    rng = np.random.default_rng(0)
    for n in args.n:
        states = np.stack([rng.uniform(2, 25, (n, 10)), rng.normal(0, 1, (n, 10)),
                           rng.uniform(3, 60, (n, 10))], axis=-1)
        member = ensemble.member(0)
        models = {f"ensemble ({args.policy.name})": ensemble, "one member": member,
                  f"single network ({args.single.name})": single}
        zs = {name: np.zeros((n, m.driver_dim), np.float32) if m.driver_dim else None
              for name, m in models.items()}
        times = {k: [] for k in models}
        with one_torch_thread():
            for name, m in models.items():
                m.act(states, zs[name])  # warm-up
            for _ in range(args.repeat):
                for name, m in models.items():
                    t0 = time.perf_counter()
                    for _ in range(args.calls):
                        m.act(states, zs[name])
                    times[name].append((time.perf_counter() - t0) / args.calls / n * 1e6)
        base = float(np.median(times[f"single network ({args.single.name})"]))
        print(f"N = {n}, {ensemble.members} members of hidden {ensemble.spec.hidden_size}, "
              "µs per vehicle (median of rounds), and against the single network:")
        for name, t in times.items():
            print(f"  {name:<40}{np.median(t):8.2f} µs  {np.median(t) / base:5.2f}x")


if __name__ == "__main__":
    main()
