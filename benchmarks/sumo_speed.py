"""Speed of learned control in SUMO: vehicle-steps per second with N learned drivers,
against the same scenario driven entirely by SUMO's own IDM, in the same process.

The highway scenario's flows are replaced by N vehicles standing in its two main-line
lanes at t = 0 (so N is known); every run writes the usual outputs (FCD, SSM, traces).
Not a test: timings depend on the machine.

    .venv/bin/python benchmarks/sumo_speed.py [--policy P] [--counts 100 500] [--duration 20]

The policy defaults to the shipped one (inference cost does not depend on the weights).
"""

from __future__ import annotations

import argparse
import tempfile
from dataclasses import replace
from pathlib import Path

import pandas as pd

from atd3_sumo.policy_file import load_policy
from atd3_sumo.sumo.runner import RunConfig, run_scenario
from atd3_sumo.sumo.scenario import NETWORKS_DIR, PlacedVehicles, load_scenario

SHIPPED = NETWORKS_DIR.parent / "policies" / "atd3_ngsim.pt"


def vehicle_steps_per_s(scenario, policy, share: float, duration_s: float, out: Path):
    summary = run_scenario(scenario, policy, out, RunConfig(seed=0, share=share,
                                                            duration_s=duration_s,
                                                            progress=False))
    rows = len(pd.read_parquet(out / "fcd.parquet"))
    return rows / summary["wall_time_s"], summary


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--policy", type=Path, default=SHIPPED, help="policy file (default: the "
                    "shipped one)")
    ap.add_argument("--counts", type=int, nargs="+", default=[100, 500])
    ap.add_argument("--duration", type=float, default=20.0)
    args = ap.parse_args()
    policy = load_policy(args.policy)
    base = load_scenario("highway")
    print(f"policy: {args.policy}")
    print("| learned drivers | learned veh-steps/s | SUMO IDM veh-steps/s | ratio | "
          "learned real-time factor |")
    print("|---|---|---|---|---|")
    with tempfile.TemporaryDirectory() as tmp:
        for n in args.counts:
            scenario = replace(base, flows=(), zones=(), ad_segments=(), initial_vehicles=(
                PlacedVehicles(route="main", count=n, span_m=1700.0, lanes=2,
                               depart_speed="0"),))
            learned, s = vehicle_steps_per_s(scenario, policy, 1.0, args.duration,
                                             Path(tmp) / f"l{n}")
            idm, _ = vehicle_steps_per_s(scenario, policy, 0.0, args.duration,
                                         Path(tmp) / f"s{n}")
            print(f"| {n} | {learned:,.0f} | {idm:,.0f} | {learned / idm:.2f} | "
                  f"{s['real_time_factor']:.2f} |")


if __name__ == "__main__":
    main()
