"""Safety of learned drivers at signals, junctions and merges on a SUMO configuration,
beside SUMO's own drivers in the same run.

Runs the configuration with libsumo and
:class:`~atd3_sumo.sumo.control.learned_drivers.LearnedDrivers` (a seeded share of
learned drivers) and counts, for learned and for SUMO-driven vehicles alike, the passages
of a signal's stop line on red or red-yellow
(:class:`~atd3_sumo.sumo.control.right_of_way.SignalEntries`, every vehicle read every step; a
vehicle SUMO teleports, e.g. past the junction after a collision, is no passage; a learned
driver counts as learned whoever controls it then, and ``red_entries_under_learned_control``
counts, from the controller, those made while the learned policy was in control) and the
collisions; for the learned drivers also the share of their vehicle-steps under learned
control (of all, and of those following a leader after the warm-up) and the hand-overs
and fail-safe interventions by reason. The step length is 0.1 s, overriding the
configuration where it says otherwise.

Each configuration runs twice, and the two are reported apart:
- ``own_rule``: under the configuration's own collision settings (by SUMO's default a gap
  below the follower's minGap times its model's collisionMinGapFactor is a collision, and
  the collider is teleported): what a user of that configuration sees;
- ``physical_contact``: collisions only on contact (``--collision.mingap-factor 0``),
  junction overlaps checked (``--collision.check-junctions``), collisions only warned.

    .venv/bin/python benchmarks/junction_safety.py CFG [--share 0.3] [--seed 0]
        [--duration 900] [--rules own_rule physical_contact] [--envelope-rule auto]
        [--json out.json]
"""

from __future__ import annotations

import argparse
import json
import time
from collections import Counter
from pathlib import Path

from atd3_sumo.policy_file import load_policy
from atd3_sumo.shipped import POLICY_PATH
from atd3_sumo.sumo.control.controller import ENVELOPE_RULES, ControllerConfig
from atd3_sumo.sumo.control.learned_drivers import LearnedDrivers
from atd3_sumo.sumo.control.right_of_way import SignalEntries, link_states, step_reach_m
from atd3_sumo.torch_threads import one_torch_thread

RULES = {"own_rule": [],
         "physical_contact": ["--collision.mingap-factor", "0", "--collision.check-junctions",
                              "true", "--collision.action", "warn"]}
"""The collision settings of each run: the configuration's own, or physical contact."""


def measure(cfg: Path, share: float, seed: int, duration_s: float | None,
            policy_path: Path = POLICY_PATH, rule: str = "own_rule",
            envelope_rule: str = "auto") -> dict:
    """One run's counts (see the module docstring) under the collision settings ``rule``
    and the learned drivers' ``envelope_rule``."""
    import libsumo

    command = ["sumo", "-c", str(cfg), "--seed", str(seed), "--step-length", "0.1",
               *RULES[rule], "--no-step-log", "true", "--duration-log.disable", "true",
               "--no-warnings", "true"]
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
            drivers = LearnedDrivers(policy, share=share, seed=seed, device_param=False,
                                     config=ControllerConfig(envelope_rule=envelope_rule))
            v = libsumo.vehicle
            learned = set()
            while libsumo.simulation.getMinExpectedNumber() > 0 and (
                    end is None or libsumo.simulation.getTime() < end - 1e-6):
                libsumo.simulationStep()
                drivers.step()
                learned.update(drivers.controller.vehicles)
                for vid in (*libsumo.simulation.getArrivedIDList(),
                            *libsumo.simulation.getStartingTeleportIDList()):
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
            following = _learned_while_following(drivers.traces())
            definition = drivers.collision_rule.describe()
            drivers.close()
        finally:
            libsumo.close()
    steps = summary["learned_vehicle_steps"]
    return {
        "configuration": str(cfg), "share": share, "seed": seed, "rule": rule,
        "envelope_rule": summary["envelope"].get("rule"),
        "collision_definition": definition, "step_method": summary["step_method"],
        "vehicles": summary["vehicles"], "learned_vehicles": summary["learned_vehicles"],
        "stop_lines_passed": entries.passed,
        "red_entries_learned": red_by["learned"], "red_entries_sumo": red_by["sumo"],
        "red_entries_under_learned_control":
            summary["signals"]["red_entries_under_learned_control"],
        "collisions": summary["collisions"],
        "collisions_involving_learned": summary["collisions_involving_learned"],
        **collisions,
        "learned_control_share": summary["learned_control_steps"] / steps if steps else None,
        "learned_control_share_while_following": following,
        "handovers_to_sumo_vehicle_steps": summary["handovers_to_sumo_vehicle_steps"],
        "interventions_vehicle_steps": summary["interventions_vehicle_steps"],
        "teleports": summary["faults"]["teleports"],
        "wall_time_s": time.perf_counter() - wall0,
    }


def _collisions_by_type(records: list[dict], learned: set) -> dict:
    """Colliding pairs by SUMO's collision type ('collision' on a lane, 'junction' for
    overlapping vehicles inside a junction, ...), all and with a learned vehicle; and the
    pairs whose collider (the follower, teleported under the default action) was learned."""
    first: dict[tuple, dict] = {}
    for c in records:
        first.setdefault(tuple(sorted((c["collider"], c["victim"]))), c)
    by_type, with_learned = Counter(c["type"] for c in first.values()), Counter(
        c["type"] for pair, c in first.items() if learned.intersection(pair))
    return {"collision_pairs_by_type": dict(by_type),
            "collision_pairs_involving_learned_by_type": dict(with_learned),
            "collision_pairs_learned_collider": sum(c["collider"] in learned
                                                    for c in first.values())}


def _learned_while_following(trace) -> float | None:
    """Learned vehicle-steps over those with a leader (a vehicle or a red stop line), the
    warm-up excluded."""
    following = (trace["leader"] != "") & (trace["reason"] != "warmup")
    n = int(following.sum())
    return float(((trace["control"] == "learned") & following).sum() / n) if n else None


def libsumo_begin(cfg: Path) -> float:
    """The configuration's begin time, s (0 when it sets none)."""
    from atd3_sumo.sumo.scenario.sumocfg import read_sumocfg

    return read_sumocfg(cfg).begin_s


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("cfg", type=Path, help="a SUMO configuration")
    ap.add_argument("--share", type=float, default=0.3, help="learned share (default 0.3)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--duration", type=float, default=None,
                    help="simulated s from the configuration's begin (default: its end)")
    ap.add_argument("--policy", type=Path, default=POLICY_PATH)
    ap.add_argument("--rules", nargs="+", choices=sorted(RULES), default=list(RULES),
                    help="collision settings to run under (default: both, one run each)")
    ap.add_argument("--envelope-rule", default="auto", choices=ENVELOPE_RULES,
                    help="the learned drivers' envelope rule (default auto)")
    ap.add_argument("--json", type=Path, help="also write the result here")
    args = ap.parse_args(argv)
    result = {rule: measure(args.cfg.resolve(), args.share, args.seed, args.duration,
                            args.policy, rule, args.envelope_rule) for rule in args.rules}
    text = json.dumps(result, indent=2)
    print(text)
    if args.json:
        args.json.write_text(text + "\n")


if __name__ == "__main__":
    main()
