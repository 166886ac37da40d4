"""Safety of learned drivers at signals, junctions and merges on a SUMO configuration,
beside SUMO's own drivers in the same run.

Runs the configuration with libsumo and :class:`~atd3_sumo.sumo.learned_drivers.LearnedDrivers`
(a seeded share of learned drivers) and counts, for learned and for SUMO-driven vehicles
alike, the passages of a signal's stop line on red or red-yellow
(:class:`~atd3_sumo.sumo.right_of_way.SignalEntries`, every vehicle read every step) and the
collisions; for the learned drivers also the share of their vehicle-steps under learned
control and the hand-overs by reason. Physical-contact collisions are asked for
(``--collision.mingap-factor 0``) and the step length is 0.1 s, overriding the
configuration where it says otherwise; junction collisions are checked.

    .venv/bin/python benchmarks/junction_safety.py CFG [--share 0.3] [--seed 0]
        [--duration 900] [--json out.json]
"""

from __future__ import annotations

import argparse
import json
import time
from collections import Counter
from pathlib import Path

from atd3_sumo.policy_file import load_policy
from atd3_sumo.shipped import POLICY_PATH
from atd3_sumo.sumo.learned_drivers import LearnedDrivers
from atd3_sumo.sumo.right_of_way import SignalEntries, link_states, step_reach_m
from atd3_sumo.torch_threads import one_torch_thread


def measure(cfg: Path, share: float, seed: int, duration_s: float | None,
            policy_path: Path = POLICY_PATH) -> dict:
    """One run's counts (see the module docstring)."""
    import libsumo

    command = ["sumo", "-c", str(cfg), "--seed", str(seed), "--step-length", "0.1",
               "--collision.mingap-factor", "0", "--collision.check-junctions", "true",
               "--collision.action", "warn", "--no-step-log", "true",
               "--duration-log.disable", "true", "--no-warnings", "true"]
    end = None if duration_s is None else libsumo_begin(cfg) + duration_s
    if end is not None:
        command += ["--end", str(end)]
    policy = load_policy(policy_path)
    entries = SignalEntries()
    red_by = {"learned": 0, "sumo": 0}
    wall0 = time.perf_counter()
    with one_torch_thread():
        libsumo.start(command)
        try:
            drivers = LearnedDrivers(policy, share=share, seed=seed, device_param=False)
            v = libsumo.vehicle
            learned = set()
            while libsumo.simulation.getMinExpectedNumber() > 0 and (
                    end is None or libsumo.simulation.getTime() < end - 1e-6):
                libsumo.simulationStep()
                drivers.step()
                learned.update(drivers.controller.vehicles)
                for vid in libsumo.simulation.getArrivedIDList():
                    entries.forget(vid)
                state_of = link_states(libsumo.trafficlight)
                for vid in v.getIDList():
                    if not v.getLaneID(vid):
                        continue
                    nxt = v.getNextTLS(vid)
                    reach = step_reach_m(v.getSpeed(vid), v.getAccel(vid), drivers.dt_s)
                    if entries.update(vid, nxt[0] if nxt else None, reach, state_of):
                        red_by["learned" if vid in learned else "sumo"] += 1
            summary = drivers.summary()
            collisions = _collisions_by_type(drivers.collisions, learned)
            drivers.close()
        finally:
            libsumo.close()
    steps = summary["learned_vehicle_steps"]
    return {
        "configuration": str(cfg), "share": share, "seed": seed,
        "vehicles": summary["vehicles"], "learned_vehicles": summary["learned_vehicles"],
        "stop_lines_passed": entries.passed,
        "red_entries_learned": red_by["learned"], "red_entries_sumo": red_by["sumo"],
        "collisions": summary["collisions"],
        "collisions_involving_learned": summary["collisions_involving_learned"],
        **collisions,
        "learned_control_share": summary["learned_control_steps"] / steps if steps else None,
        "handovers_to_sumo_vehicle_steps": summary["handovers_to_sumo_vehicle_steps"],
        "interventions_vehicle_steps": summary["interventions_vehicle_steps"],
        "teleports": summary["faults"]["teleports"],
        "wall_time_s": time.perf_counter() - wall0,
    }


def _collisions_by_type(records: list[dict], learned: set) -> dict:
    """Colliding pairs by SUMO's collision type ('collision' on a lane, 'junction' for
    overlapping vehicles inside a junction, ...), all and with a learned vehicle."""
    first: dict[tuple, str] = {}
    for c in records:
        first.setdefault(tuple(sorted((c["collider"], c["victim"]))), c["type"])
    by_type, with_learned = Counter(first.values()), Counter(
        kind for pair, kind in first.items() if learned.intersection(pair))
    return {"collision_pairs_by_type": dict(by_type),
            "collision_pairs_involving_learned_by_type": dict(with_learned)}


def libsumo_begin(cfg: Path) -> float:
    """The configuration's begin time, s (0 when it sets none)."""
    from atd3_sumo.sumo.sumocfg import read_sumocfg

    return read_sumocfg(cfg).begin_s


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("cfg", type=Path, help="a SUMO configuration")
    ap.add_argument("--share", type=float, default=0.3, help="learned share (default 0.3)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--duration", type=float, default=None,
                    help="simulated s from the configuration's begin (default: its end)")
    ap.add_argument("--policy", type=Path, default=POLICY_PATH)
    ap.add_argument("--json", type=Path, help="also write the result here")
    args = ap.parse_args(argv)
    result = measure(args.cfg.resolve(), args.share, args.seed, args.duration, args.policy)
    text = json.dumps(result, indent=2)
    print(text)
    if args.json:
        args.json.write_text(text + "\n")


if __name__ == "__main__":
    main()
