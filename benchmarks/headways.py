"""Time headways in a shipped scenario against recorded drivers (KS distance).

``--site highway`` (the default): the shipped highway against NGSIM I-80's training
drivers, followers at 5-15 m/s. ``--site motorway``: the shipped motorway (120 km/h)
against OpenACC's motorway drivers (every split: the site records 4), followers at
20-40 m/s; it needs a cache prepared with OpenACC (``--cache``).

Runs the scenario with the same seed, demand and duration, through the
learned-driver API in a plain libsumo loop: with its learned vType driven by the policy
(the shipped 20 %; SUMO's IDM drivers beside them are a source too, as what the same
flow leaves any driver), and with every vehicle SUMO's IDM (share 0). With ``--population P`` (a
driver-conditioned policy) two more runs: its learned vehicles each drawn from its training
drivers (the population), and all of them its unknown driver (``--drivers mean``, the same
network as one homogeneous driver). Every vehicle's time gap is sampled once a second where
it follows in the site's speed band (:mod:`atd3_sumo.sumo.outputs.headways`); the learned
drivers' samples, SUMO's IDM drivers' (share 0 run) and the recorded followers are compared
by their Kolmogorov-Smirnov distance to the recorded ones.

    .venv/bin/python benchmarks/headways.py [--site highway|motorway] [--cache DIR]
        [--policy P] [--population P] [--duration 900] [--demand-scale 1]
        [--json runs/headways.json] [--figure docs/figures/headways.png]
"""

from __future__ import annotations

import argparse
import json
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from atd3_sumo.shipped import POLICY_PATH
from atd3_sumo.sumo.outputs.headways import (
    HeadwayConfig,
    HeadwaySampler,
    episode_headways,
    ks_distance,
    plot_headways,
)
from atd3_sumo.sumo.scenario.description import load_scenario

ROOT = Path(__file__).resolve().parents[1]
SHIPPED = POLICY_PATH
LEARNED_VTYPE = "learned"


@dataclass(frozen=True)
class Site:
    """A shipped scenario and the recorded drivers its headways are held against."""

    sumocfg: Path
    """The scenario's configuration."""
    reference_site: str
    """Site of the recorded drivers in the episode cache."""
    reference: str
    """Who the recorded drivers are, as printed."""
    source: str
    """Short name of their source, as printed after "KS to"."""
    splits: tuple[str, ...]
    """Splits whose drivers are the reference."""
    speed_range_mps: tuple[float, float]
    """Follower speeds sampled, m/s."""
    json_name: str
    """Default name of the JSON report under runs/."""
    figure_name: str
    """Default name of the figure under docs/figures/."""


SITES = {
    "highway": Site(ROOT / "networks" / "highway" / "highway.sumocfg", "I-80",
                    "NGSIM I-80 training drivers", "NGSIM", ("train",), (5.0, 15.0),
                    "headways.json", "headways.png"),
    "motorway": Site(ROOT / "networks" / "motorway" / "motorway.sumocfg", "OpenACC motorway",
                     "OpenACC motorway drivers", "OpenACC", ("train", "validation", "test"),
                     (20.0, 40.0), "headways_motorway.json", "headways_motorway.png"),
}


def sample_run(sumocfg: Path, policy, learned: bool, duration_s: float, demand_scale: float,
               seed: int, cfg: HeadwayConfig,
               drivers_mode: str = "population") -> dict[str, np.ndarray]:
    """One run of a scenario: time gaps of the learned drivers and of SUMO's, s."""
    import libsumo

    from atd3_sumo.sumo.binaries import sumo_binary
    from atd3_sumo.sumo.control.learned_drivers import LearnedDrivers

    libsumo.start([sumo_binary("sumo"), "-c", str(sumocfg), "--seed", str(seed), "--scale",
                   repr(demand_scale), "--end", repr(duration_s), "--no-step-log", "true",
                   "--no-warnings", "true"])
    try:
        drivers = LearnedDrivers(policy, vtypes=[LEARNED_VTYPE], seed=seed,
                                 drivers=drivers_mode) if learned else None
        sampler = HeadwaySampler(cfg)
        while libsumo.simulation.getTime() < duration_s - 1e-9:
            libsumo.simulationStep()
            if drivers is not None:
                drivers.step()
            sampler.step()
        ids = set(drivers.learned_vehicles()["vehicle"]) if drivers is not None else set()
        if drivers is not None:
            drivers.close()
    finally:
        libsumo.close()
    return {"learned": sampler.headways(ids), "sumo": sampler.headways(exclude=ids)}


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--site", choices=sorted(SITES), default="highway",
                    help="scenario and recorded drivers (default: highway against NGSIM I-80)")
    ap.add_argument("--cache", type=Path, help="episode cache (default: data/cache)")
    ap.add_argument("--policy", type=Path, help="policy of the learned drivers (default: "
                    "the one the scenario names, else the shipped default)")
    ap.add_argument("--population", type=Path, help="a driver-conditioned policy: adds its "
                    "population and its unknown driver as two more sources")
    ap.add_argument("--duration", type=float, default=900.0, help="simulated s (default 900)")
    ap.add_argument("--demand-scale", type=float, default=1.0, help="factor on the demand")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--json", type=Path, help="default: runs/headways.json "
                    "(runs/headways_motorway.json for the motorway)")
    ap.add_argument("--figure", type=Path, help="default: docs/figures/headways.png "
                    "(docs/figures/headways_motorway.png)")
    args = ap.parse_args(argv)
    site = SITES[args.site]
    # the policy the scenario names, else the default
    args.policy = args.policy or load_scenario(site.sumocfg.parent).policy_path or SHIPPED
    args.json = args.json or ROOT / "runs" / site.json_name
    args.figure = args.figure or ROOT / "docs" / "figures" / site.figure_name

    from atd3_sumo.data.episode_set import EpisodeSet
    from atd3_sumo.data.prepare import load_split
    from atd3_sumo.policy_file import load_policy

    cfg = HeadwayConfig(speed_range_mps=site.speed_range_mps)
    recorded = EpisodeSet.concat([load_split(s, args.cache) for s in site.splits])
    recorded = recorded.where_site(site.reference_site)
    if not len(recorded):
        raise SystemExit(f"no {site.reference_site} episodes in the cache: prepare one with its "
                         "source (atd3-sumo data prepare --source ../shared/ngsim --source "
                         "../shared/openacc --cache runs/cache_all) and pass --cache")
    ref = site.reference
    reference = episode_headways(recorded, cfg)
    if not len(reference):
        lo, hi = site.speed_range_mps
        raise SystemExit(f"the {ref} never follow at {lo:g}-{hi:g} m/s: no reference")
    policy = load_policy(args.policy)
    learned_run = sample_run(site.sumocfg, policy, True, args.duration, args.demand_scale,
                             args.seed, cfg)
    sumo_run = sample_run(site.sumocfg, policy, False, args.duration, args.demand_scale,
                          args.seed, cfg)
    # SUMO's drivers in the learned run share its demand: what the flow leaves any driver
    samples = {ref: reference,
               f"learned drivers ({args.policy.stem})": learned_run["learned"],
               "SUMO's IDM beside the learned drivers": learned_run["sumo"],
               "SUMO's IDM (share 0)": sumo_run["sumo"]}
    if args.population is not None:
        population = load_policy(args.population)
        if population.drivers is None:
            raise SystemExit(f"{args.population} is not a driver-conditioned policy")
        for mode, label in (("population", "population, drivers drawn"),
                            ("mean", "population's unknown driver, all alike")):
            run = sample_run(site.sumocfg, population, True, args.duration, args.demand_scale,
                             args.seed, cfg, mode)
            samples[f"{label} ({args.population.stem})"] = run["learned"]
    empty = [name for name, h in samples.items() if not len(h)]
    if empty:
        lo, hi = site.speed_range_mps
        raise SystemExit(f"no car-following samples at {lo:g}-{hi:g} m/s from {empty}: a "
                         "longer --duration or a higher --demand-scale gives some")
    result = {"config": {"site": args.site, "reference": ref,
                         "speed_range_mps": cfg.speed_range_mps,
                         "max_headway_s": cfg.max_headway_s,
                         "sample_every_s": cfg.sample_every_s, "duration_s": args.duration,
                         "demand_scale": args.demand_scale, "seed": args.seed,
                         "policy": str(args.policy), "population": str(args.population)},
              "sources": {name: {"samples": int(len(h)), "median_s": float(np.median(h)),
                                 "p10_s": float(np.quantile(h, 0.1)),
                                 "p90_s": float(np.quantile(h, 0.9)),
                                 "ks_to_reference": 0.0 if name == ref
                                 else ks_distance(h, reference)}
                          for name, h in samples.items()}}
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps(result, indent=2))
    args.figure.parent.mkdir(parents=True, exist_ok=True)
    plot_headways(samples, ref, args.figure, cfg)
    for name, r in result["sources"].items():
        print(f"{name:58s} n={r['samples']:6d}  median {r['median_s']:.2f} s  "
              f"10-90 % [{r['p10_s']:.2f}, {r['p90_s']:.2f}] s  KS to {site.source} "
              f"{r['ks_to_reference']:.3f}")
    print(f"wrote {os.path.relpath(args.json)}, {os.path.relpath(args.figure)}")


if __name__ == "__main__":
    main()
