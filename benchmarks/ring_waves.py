"""Stop-and-go waves on the ring: learned drivers alone (share 1) against SUMO's IDM (share 0).

A car-following model must also make the right traffic. This script runs the ring scenario
twice with the same seed and duration (every vehicle learned, then every vehicle SUMO's
IDM; with ``--population P``, a driver-conditioned policy, a third run in which every
vehicle is one of its training drivers, drawn by seed and vehicle id) and measures each
run's waves after a transient with ``atd3_sumo.evaluation.ring_waves``
(their spread around the ring, whether they stop and go, their speed).

Writes ``ring_waves.json`` (both figures) into --out and the space-time plot to --figure.

    .venv/bin/python benchmarks/ring_waves.py [--policy P] [--duration 600] [--transient 180]
        [--out runs/ring_waves] [--figure docs/figures/ring_spacetime.png]
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from atd3_sumo.evaluation.ring_waves import STOP_SPEED_MPS, WAVE_SD_MPS, measure_run
from atd3_sumo.shipped import POLICY_PATH

SHIPPED = POLICY_PATH


def plot(fields: dict, measures: dict, path: Path) -> None:
    """Space-time speed fields side by side (time across, position along the ring up)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(fields), figsize=(6 * len(fields), 4), sharey=True)
    vmax = max(float(f[2].max()) for f in fields.values())
    for ax, (name, (times, grid, field)) in zip(np.atleast_1d(axes), fields.items(),
                                                strict=True):
        image = ax.imshow(field.T, origin="lower", aspect="auto", cmap="RdYlGn", vmin=0,
                          vmax=vmax, extent=(times[0], times[-1], grid[0], grid[-1]))
        m = measures[name]
        wave = (f"waves travel {m['wave_speed_kmh']:+.1f} km/h" if m["waves"]
                else "no waves")
        ax.set_title(f"{name}: mean {m['mean_speed_mps']:.2f} m/s, SD around the ring "
                     f"{m['speed_sd_mps']:.2f} m/s\n{wave}", fontsize=9)
        ax.set_xlabel("time, s")
    np.atleast_1d(axes)[0].set_ylabel("position along the ring, m (driving direction up)")
    fig.colorbar(image, ax=axes, label="speed, m/s")
    fig.savefig(path, dpi=110, bbox_inches="tight")
    plt.close(fig)


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--policy", type=Path, default=SHIPPED, help="policy of the learned "
                    "drivers (default: the shipped one)")
    ap.add_argument("--population", type=Path, help="a driver-conditioned policy: a third "
                    "run with its population of drivers")
    ap.add_argument("--scenario", default="ring", help="ring scenario (default: ring)")
    ap.add_argument("--duration", type=float, default=600.0, help="simulated s (default 600)")
    ap.add_argument("--transient", type=float, default=180.0,
                    help="s dropped at the start of each run (default 180)")
    ap.add_argument("--seed", type=int, default=0, help="seed (default 0)")
    ap.add_argument("--out", type=Path, default=Path("runs/ring_waves"), help="output folder")
    ap.add_argument("--figure", type=Path, default=None,
                    help="space-time plot (default: OUT/ring_spacetime.png)")
    args = ap.parse_args(argv)
    if not 0 <= args.transient < args.duration:
        raise SystemExit("--transient must lie in [0, --duration)")
    from atd3_sumo.policy_file import load_policy
    from atd3_sumo.sumo.run.runner import RunConfig, run_scenario
    from atd3_sumo.sumo.scenario.description import load_scenario
    from atd3_sumo.sumo.scenario.geometry import Corridor

    scenario = load_scenario(args.scenario)
    corridor = Corridor.of(scenario)
    policy = load_policy(args.policy)
    measures, fields = {}, {}
    runs = [("learned", policy, 1.0, "learned"), ("SUMO IDM", policy, 0.0, "idm")]
    if args.population is not None:
        runs.append(("population", load_policy(args.population), 1.0, "population"))
    for name, driving, share, folder in runs:
        run_dir = args.out / folder
        run_scenario(scenario, driving, run_dir, RunConfig(seed=args.seed, share=share,
                                                           duration_s=args.duration,
                                                           progress=False))
        measures[name], fields[name] = measure_run(run_dir, corridor, args.transient)
    report = {"scenario": scenario.name, "circumference_m": corridor.total_m,
              "vehicles": sum(g.count for g in scenario.initial_vehicles),
              "policy": str(args.policy), "seed": args.seed, "duration_s": args.duration,
              "transient_s": args.transient, "wave_sd_threshold_mps": WAVE_SD_MPS,
              "stop_speed_mps": STOP_SPEED_MPS, "learned": measures["learned"],
              "idm": measures["SUMO IDM"], "population": measures.get("population"),
              "population_policy": None if args.population is None else str(args.population)}
    (args.out / "ring_waves.json").write_text(json.dumps(report, indent=2) + "\n")
    figure = args.figure or args.out / "ring_spacetime.png"
    figure.parent.mkdir(parents=True, exist_ok=True)
    plot(fields, measures, figure)
    print(f"{scenario.name}: {report['vehicles']} vehicles on {corridor.total_m:.0f} m, "
          f"{args.duration:g} s, transient {args.transient:g} s dropped")
    print(f"{'drivers':10s} {'mean m/s':>9s} {'SD m/s':>7s} {'jam m/s':>8s} {'waves':>6s} "
          f"{'stop&go':>8s} {'wave km/h':>10s} {'fit R2':>7s}")
    for name, m in measures.items():
        print(f"{name:10s} {m['mean_speed_mps']:9.2f} {m['speed_sd_mps']:7.2f} "
              f"{m['jam_speed_mps']:8.2f} {str(m['waves']):>6s} {str(m['stop_and_go']):>8s} "
              f"{m['wave_speed_kmh']:10.1f} {m['wave_fit_r2']:7.3f}")
    print(f"wrote {args.out / 'ring_waves.json'}, {figure}")


if __name__ == "__main__":
    main()
