"""What reading a scenario costs, and how often a zone study reads it.

A configuration is parsed by SUMO itself (``sumo -c CFG --save-configuration``, one process
per reading). Since the scenario is read once into a ``SumoScenario``, a study's set-up
reads it once and each warm-up and placement run once, from the files its worker gets; the
layout of every placement is derived from that reading. Before (commit a00c13c) the set-up
read it 3 times (its checks, the layout, the bundle), a warm-up once and a placement run 3
times (its layout, its detectors' additional files, the run).

    python benchmarks/scenario_reads.py [--scenario highway] [--repeats 10]
"""

from __future__ import annotations

import argparse
import statistics
import time

from atd3_sumo.studies.zone_placement import StudyConfig
from atd3_sumo.sumo.scenario.scenario_files import ScenarioFiles
from atd3_sumo.sumo.scenario.sumocfg import read_sumocfg

BEFORE = {"set-up": 3, "warm-up": 1, "placement run": 3}
"""Readings per stage before the scenario was read once (by the code of a00c13c)."""
AFTER = {"set-up": 1, "warm-up": 1, "placement run": 1}
"""Readings per stage now (counted by tests/studies/test_zone_study.py and
tests/sumo/test_user_scenario.py)."""


def _median_s(fn, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default="highway")
    ap.add_argument("--repeats", type=int, default=10)
    args = ap.parse_args()
    files = ScenarioFiles.resolve(args.scenario)
    parse_s = _median_s(lambda: read_sumocfg(files.config), args.repeats)
    read_s = _median_s(files.read, args.repeats)
    cfg = StudyConfig()
    warmups = len(cfg.seeds) * len(cfg.demand_scales) * len(cfg.shares)
    runs = warmups * len(cfg.placements_s)
    count = {"set-up": 1, "warm-up": warmups, "placement run": runs}
    before = sum(BEFORE[k] * n for k, n in count.items())
    after = sum(AFTER[k] * n for k, n in count.items())
    print(f"{args.scenario}: SUMO parses the configuration in {parse_s * 1e3:.0f} ms "
          f"(median of {args.repeats}); reading the whole scenario takes "
          f"{read_s * 1e3:.0f} ms")
    print(f"the default study ({warmups} warm-ups, {runs} placement runs) reads it {after} "
          f"times (before: {before}): {(before - after) * parse_s:.1f} s saved")


if __name__ == "__main__":
    main()
