"""Per-site closed-loop RMSPE of every (method, seed) a benchmark run left, mean ± std.

    python benchmarks/per_site.py runs/benchmark [--markdown]

Re-scores the saved models (and calibrated IDM parameters) on the prepared test split, one
site at a time, and gives each method's ratio to the CMA-ES-calibrated IDM on that site.
"""

import argparse
import json
from pathlib import Path

import numpy as np

from atd3_sumo.data.prepare import load_split
from atd3_sumo.evaluation.benchmark import IDM_METHODS, METHODS
from atd3_sumo.evaluation.closed_loop import evaluate
from atd3_sumo.observation import HISTORY_STEPS
from atd3_sumo.physics import IDMParams
from atd3_sumo.policy_file import load_policy
from atd3_sumo.training.idm_calibration import IDMDriver


def driver_of(bench: Path, run: dict):
    """The trained model of one benchmark run record."""
    method, seed = run["row"]["method"], run["row"]["seed"]
    if method in IDM_METHODS:
        return IDMDriver(IDMParams(**run["record"]["params"]))
    return load_policy(bench / "models" / f"{method}-seed{seed}.pt")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("bench", type=Path, help="benchmark output directory")
    args = parser.parse_args()
    test = load_split("test")
    sites = sorted(set(test.site))
    scores: dict[str, dict[str, list[float]]] = {}
    for path in sorted((args.bench / "runs").glob("*.json")):
        run = json.loads(path.read_text())
        driver = driver_of(args.bench, run)
        per_site = scores.setdefault(run["row"]["method"], {s: [] for s in sites})
        for site in sites:
            eps = test.where_site(site)
            per_site[site].append(100 * evaluate(driver, eps, HISTORY_STEPS).rmspe)
    idm = {s: np.mean(scores["IDM-CMA"][s]) for s in sites} if "IDM-CMA" in scores else None
    head = " | ".join(f"{s} RMSPE % | ×IDM-CMA" if idm else f"{s} RMSPE %" for s in sites)
    print(f"| method | seeds | {head} |")
    print("|---|---|" + "---|" * (len(sites) * (2 if idm else 1)))
    for method in (m for m in METHODS if m in scores):
        cells = []
        for s in sites:
            v = np.array(scores[method][s])
            cells.append(f"{v.mean():.2f} ± {v.std(ddof=1) if len(v) > 1 else 0:.2f}")
            if idm:
                cells.append(f"{v.mean() / idm[s]:.2f}")
        print(f"| {method} | {len(scores[method][sites[0]])} | " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main()
