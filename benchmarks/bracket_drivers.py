"""Closed-loop RMSPE of the two trivial drivers on the prepared test split, per site.

    python benchmarks/bracket_drivers.py [--split test]
"""

import argparse

from atd3_sumo.data.prepare import load_split
from atd3_sumo.evaluation.bracket_drivers import ConstantSpeedDriver, ObservedReplayDriver
from atd3_sumo.scoring import evaluate


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--split", default="test")
    args = parser.parse_args()
    episodes = load_split(args.split)
    print(f"{'site':8s} {'episodes':>8s} {'constant speed %':>17s} {'observed replay %':>18s}")
    for site in ["all", *sorted(set(episodes.site))]:
        eps = episodes if site == "all" else episodes.where_site(site)
        const = evaluate(ConstantSpeedDriver(), eps).rmspe
        replay = evaluate(ObservedReplayDriver(eps), eps).rmspe
        print(f"{site:8s} {len(eps):8d} {100 * const:17.2f} {100 * replay:18.2e}")


if __name__ == "__main__":
    main()
