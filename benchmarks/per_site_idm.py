"""Policies against IDM calibrated per site as well as pooled, on each site's test drivers.

IDM-CMA, the baseline of ``atd3-sumo evaluate --driver population``, is calibrated by CMA-ES
on all training episodes together. With several sources (NGSIM's congested freeway,
OpenACC's motorway and test track) one IDM for all may be a weak baseline at some site, so
this script also calibrates one IDM per site, on that site's training episodes only
(cached in the episode cache, as the pooled one), and scores every model on each site's
test drivers: closed loop, only the leader replayed, the policies as the unknown driver
(z = 0), RMSPE of speed pooled over the site's test steps.

    .venv/bin/python benchmarks/per_site_idm.py POLICY [POLICY ...] [--cache runs/cache_all]
        [--json runs/per_site_idm.json]
"""

from __future__ import annotations

import argparse
import json
from dataclasses import asdict
from pathlib import Path

from atd3_sumo.data.prepare import load_split
from atd3_sumo.observation import HISTORY_STEPS
from atd3_sumo.policy_file import load_policy
from atd3_sumo.scoring import evaluate
from atd3_sumo.training.idm_calibration import IDMDriver, calibrate_cma_cached


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("policies", nargs="+", type=Path)
    ap.add_argument("--cache", type=Path, default=Path("runs/cache_all"))
    ap.add_argument("--json", type=Path)
    args = ap.parse_args()
    train, test = load_split("train", args.cache), load_split("test", args.cache)
    pooled = calibrate_cma_cached(train, args.cache)
    models = {"IDM-CMA (pooled)": IDMDriver(pooled)}
    if len({p.resolve() for p in args.policies}) < len(args.policies):
        raise SystemExit("a policy is named twice")
    # labelled by the path as given: runs/*/policy.pt share a file name
    policies = {str(p): load_policy(p) for p in args.policies}
    out = {}
    print("RMSPE of speed % on each site's test drivers (x: ratio to IDM-CMA calibrated on "
          "that site / on all sites)")
    for site in sorted(set(test.site.tolist())):
        own = calibrate_cma_cached(train.where_site(site), args.cache)
        eps = test.where_site(site)
        row = {name: evaluate(m, eps, HISTORY_STEPS).rmspe
               for name, m in {**models, "IDM-CMA (site)": IDMDriver(own), **policies}.items()}
        out[site] = {"test_drivers": len(set(eps.driver_id.tolist())), "rmspe": row,
                     "idm_site_params": asdict(own), "idm_pooled_params": asdict(pooled)}
        print(f"{site} ({out[site]['test_drivers']} test drivers):")
        for name, value in row.items():
            print(f"  {name:<40}{100 * value:7.2f} %  x{value / row['IDM-CMA (site)']:.2f} / "
                  f"x{value / row['IDM-CMA (pooled)']:.2f}")
    if args.json:
        args.json.write_text(json.dumps(out, indent=1, default=str) + "\n")
        print(f"wrote {args.json}")


if __name__ == "__main__":
    main()
