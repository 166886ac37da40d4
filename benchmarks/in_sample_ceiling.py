"""How well one shared model can fit the test drivers when it is fitted to them.

Not a result any deployable model can have: both models below are fitted to the test
drivers' own data, and scored on the same test episodes (10 observed + 400 simulated
steps). It bounds what training on other drivers can reach with the same model:

- one IDM for all test drivers, calibrated by CMA-ES on the test episodes (the deployable
  IDM-CMA is calibrated on the training drivers);
- the shipped recipe (:class:`~atd3_sumo.training.closed_loop.ClosedLoopConfig`, seed 0),
  trained on windows cut from every recorded row of the test drivers and selected on the
  test episodes (normaliser and envelope from the training split, as shipped).

Compare with IDM-CMA and the shipped policy in docs/fidelity.md's per-site table, and with
IDM-oracle (one IDM per test driver), which removes what a shared model cannot.

    .venv/bin/python benchmarks/in_sample_ceiling.py [--updates 1200] [--hidden H] [--json FILE]
"""

from __future__ import annotations

import argparse
import json
from dataclasses import replace
from pathlib import Path

import numpy as np


def per_site(model, episodes, history: int) -> dict:
    """RMSPE per site, % (10 + 400 protocol), and collisions."""
    from atd3_sumo.envs.rollout import rollout
    from atd3_sumo.evaluation.report import score_by_site

    bounds = getattr(model, "accel_bounds_mps2", (-np.inf, np.inf))
    m = score_by_site(rollout(model, episodes, history, bounds), episodes, history)
    return {**{s: 100 * v["rmspe"] for s, v in m["per_site"].items()},
            "collisions": m["collisions"]}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--updates", type=int, default=1200, help="Adam updates of the recipe")
    ap.add_argument("--hidden", type=int, help="the actor's hidden size (default: the "
                    "recipe's)")
    ap.add_argument("--json", type=Path, help="also write the results here")
    args = ap.parse_args()
    from atd3_sumo.data.prepare import load_split
    from atd3_sumo.observation import warmup_steps
    from atd3_sumo.training.closed_loop import (
        ClosedLoopConfig,
        recording_windows,
        train_closed_loop,
    )
    from atd3_sumo.training.idm_calibration import IDMDriver, calibrate_cma

    train, test = load_split("train"), load_split("test")
    config = ClosedLoopConfig()
    config = replace(config, phases=((config.phases[0][0], args.updates),))
    if args.hidden:
        config = replace(config, actor=replace(config.actor, hidden_size=args.hidden))
    history = warmup_steps(config.actor.history_steps)
    idm = calibrate_cma(test, history=history)
    results = {"shared IDM fitted to the test drivers": per_site(
        IDMDriver(idm.params), test, history)}
    fitted = train_closed_loop(config, recording_windows("test", config.window_stride_steps),
                               train, test)
    results["shipped recipe fitted to the test drivers"] = per_site(
        fitted.policy, test, history)
    for name, r in results.items():
        print(f"{name}: " + ", ".join(f"{k} {v:.2f} %" for k, v in r.items()
                                      if k != "collisions") + f", {r['collisions']} collisions")
    if args.json:
        args.json.write_text(json.dumps({"updates": args.updates,
                                         "hidden": config.actor.hidden_size,
                                         "results": results},
                                        indent=1) + "\n")


if __name__ == "__main__":
    main()
