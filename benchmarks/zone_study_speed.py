"""Speed of the zone-placement study on Ray: the same small study with 1 and with 2
workers, in one invocation, each from an empty cache (a local Ray started for each, its
start-up included: what a user waits for). Not a test: timings depend on the machine.

    .venv/bin/python benchmarks/zone_study_speed.py [--seeds 4] [--measure 60] [--workers 1 2]
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import pandas as pd

from atd3_sumo.cli.sumo_cmd import SHIPPED_POLICY
from atd3_sumo.studies.ray_runs import ParallelConfig
from atd3_sumo.studies.zone_placement import StudyConfig, placement_study
from atd3_sumo.sumo.scenario.scenario_files import ScenarioFiles


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--policy", type=Path, default=SHIPPED_POLICY)
    ap.add_argument("--seeds", type=int, default=4)
    ap.add_argument("--measure", type=float, default=60.0)
    ap.add_argument("--workers", type=int, nargs="+", default=[1, 2])
    args = ap.parse_args()
    cfg = StudyConfig(offsets_s=(0.3,), seeds=tuple(range(args.seeds)), warmup_s=60.0,
                      settle_s=0.0, measured_s=args.measure)
    scenario = ScenarioFiles.resolve("highway")
    runs = len(cfg.placements_s) * args.seeds
    print(f"highway, {args.seeds} warm-ups of {cfg.warmup_s:g} s, then {len(cfg.placements_s)} "
          f"placements x {args.seeds} seeds = {runs} runs of {args.measure:g} s")
    print("| workers | wall time, s | SUMO time per run, s | speed-up vs first |")
    print("|---|---|---|---|")
    results, first = {}, None
    with tempfile.TemporaryDirectory() as tmp:
        for w in args.workers:
            t0 = time.perf_counter()
            r = placement_study(scenario, args.policy, Path(tmp) / f"w{w}", cfg,
                                ParallelConfig(workers=w, progress=False))
            wall = time.perf_counter() - t0
            first = first or wall
            results[w] = r.runs.drop(columns=["wall_time_s"])
            print(f"| {w} | {wall:.1f} | {r.runs['wall_time_s'].mean():.1f} | "
                  f"{first / wall:.2f} |")
    same = all(results[w].equals(results[args.workers[0]]) for w in args.workers)
    print(f"identical measures across worker counts: {same}")
    pd.testing.assert_frame_equal(results[args.workers[0]], results[args.workers[-1]])


if __name__ == "__main__":
    main()
