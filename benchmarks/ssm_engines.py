"""The two conflict engines on one run: SUMO's SSM device against the leader-pair meter.

Runs a shipped scenario twice with the same seed (the traffic is the same: the SSM device
does not act on it), once per ``--ssm-engine``, and compares their conflicts pair by pair:
how many of the device's conflicting pairs the meter finds, whether their minimum TTCs
agree, what the others look like (how many of the device's pairs have a vehicle between
them that the meter found in conflict with both: a queue, in which the device also pairs a
vehicle with the one beyond its leader), the encounter types each engine gives, the
meter's TET and TIT, and the wall time of each run.

    .venv/bin/python benchmarks/ssm_engines.py --scenario highway --duration 600
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

import pandas as pd

from atd3_sumo.policy_file import load_policy
from atd3_sumo.shipped import POLICY_PATH
from atd3_sumo.sumo.run.runner import SSM_ENGINES, RunConfig, SSMConfig, run_scenario
from atd3_sumo.sumo.scenario.description import load_scenario


def compare(scenario: str, duration_s: float, seed: int) -> dict:
    """Run both engines; their conflicts joined by pair."""
    policy = load_policy(POLICY_PATH)
    runs = {}
    with tempfile.TemporaryDirectory() as tmp:
        for engine in SSM_ENGINES:
            t0 = time.perf_counter()
            summary = run_scenario(load_scenario(scenario), policy, Path(tmp) / engine,
                                   RunConfig(seed=seed, duration_s=duration_s, progress=False,
                                             ssm=SSMConfig(engine=engine)))
            runs[engine] = {"wall_s": time.perf_counter() - t0, "ssm": summary["ssm"],
                            "conflicts": pd.read_csv(Path(tmp) / engine / "ssm_conflicts.csv")}
    # pairs by membership (SUMO logs PET- or DRAC-only conflicts with a NaN TTC)
    by_pair = {e: r["conflicts"].groupby(["vehicle_a", "vehicle_b"])["min_ttc_s"].min()
               for e, r in runs.items()}
    sumo_pairs, following_pairs = (set(by_pair[e].index) for e in SSM_ENGINES)
    common = sorted(sumo_pairs & following_pairs)
    both = pd.concat({e: by_pair[e].loc[common] for e in SSM_ENGINES}, axis=1)
    sumo_only = by_pair["sumo"].loc[sorted(sumo_pairs - following_pairs)]
    partners: dict[str, set[str]] = {}
    for a, b in following_pairs:
        partners.setdefault(a, set()).add(b)
        partners.setdefault(b, set()).add(a)
    types = {e: r["conflicts"].groupby(["vehicle_a", "vehicle_b"])["encounter_type"].first()
             for e, r in runs.items()}
    meter = runs["following"]["conflicts"]
    return {
        "scenario": scenario, "duration_s": duration_s, "seed": seed,
        "wall_s": {e: round(r["wall_s"], 1) for e, r in runs.items()},
        "conflicts": {e: int(len(r["conflicts"])) for e, r in runs.items()},
        "pairs": {e: int(len(p)) for e, p in by_pair.items()},
        "pairs_in_both": len(common),
        "max_min_ttc_difference_s": float((both["sumo"] - both["following"]).abs().max())
        if common else None,
        "sumo_only_min_ttc_s": sumo_only.describe().to_dict() if len(sumo_only) else None,
        "sumo_only_with_a_vehicle_between": sum(
            bool(partners.get(a, set()) & partners.get(b, set())) for a, b in sumo_only.index),
        "following_only_pairs": len(following_pairs - sumo_pairs),
        "encounter_types": {e: {str(k): int(n) for k, n in r["conflicts"]["encounter_type"]
                                .value_counts(dropna=False).items()} for e, r in runs.items()},
        "types_in_both (sumo -> following)": {
            f"{a} -> {b}": int(n) for (a, b), n in pd.crosstab(
                types["sumo"].loc[common], types["following"].loc[common]).stack().items()}
        if common else None,
        "following_tet_s_tit_s2": {
            kind: {f"{c}_{stat}": round(float(group[c].agg(stat)), 3)
                   for c in ("tet_s", "tit_s2") for stat in ("sum", "median")}
            for kind, group in meter.groupby("encounter_type")},
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default="highway")
    ap.add_argument("--duration", type=float, default=600.0, help="simulated s")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    print(json.dumps(compare(args.scenario, args.duration, args.seed), indent=1))


if __name__ == "__main__":
    main()
