"""Where a learned vehicle-step's time goes: each phase of one learned run, timed.

The learned run of ``sumo_speed.py`` (a ring holding N learned vehicles, share 1.0,
``--envelope allow``, every output streamed) with a wall clock around each phase: SUMO's
step (FCD and SSM included), the controller's observe / decide (with the actor's
inference inside it) / command / record, the run tally, the trace writer and the FCD
conversion. A clock per call, not a profiler: per-call overhead is about a microsecond a
call, and the phases are called once per step, so the figures are the run's own.

Then the cost of one libsumo getter on the same ring, through libsumo's Python wrapper
(which the controller calls) and through the C++ function beneath it: what bypassing the
wrapper would save.

    .venv/bin/python benchmarks/step_phases.py --n 1000
"""

from __future__ import annotations

import argparse
import math
import tempfile
import time
from collections import Counter
from pathlib import Path

from sumo_speed import (  # the sibling script (benchmarks/ is on sys.path)
    SHIPPED,
    build_ring,
    measure_run,
)

CONTROLLER = "atd3_sumo.sumo.control.controller:LearnedDriverController"
PHASES = {
    "SUMO's step (FCD, SSM)": ("libsumo", "simulationStep"),
    "controller: observe": (CONTROLLER, "_observe"),
    "controller: decide (inference included)": (CONTROLLER, "_decide"),
    "  of which inference (Policy.act)": ("atd3_sumo.policy_file:Policy", "act"),
    "controller: readiness": (CONTROLLER, "_readiness"),
    "controller: command": (CONTROLLER, "_command"),
    "controller: record": (CONTROLLER, "_record"),
    "run tally": ("atd3_sumo.sumo.control.run_tally:RunTally", "add"),
    "trace writer": ("atd3_sumo.sumo.outputs.traces:TraceWriter", "append"),
    "FCD conversion": ("atd3_sumo.sumo.outputs.tables:CsvToParquet", "pump"),
}


def _resolve(where: str):
    import importlib

    module, _, attr = where.partition(":")
    obj = importlib.import_module(module)
    return getattr(obj, attr) if attr else obj


def timed_run(n: int, duration_s: float) -> tuple[dict, Counter]:
    """One learned run with every phase of :data:`PHASES` under a clock."""
    spent: Counter = Counter()
    for label, (where, name) in PHASES.items():
        owner = _resolve(where)
        inner = getattr(owner, name)

        def clocked(*args, _inner=inner, _label=label, **kwargs):
            t0 = time.perf_counter()
            try:
                return _inner(*args, **kwargs)
            finally:
                spent[_label] += time.perf_counter() - t0

        setattr(owner, name, clocked)
    with tempfile.TemporaryDirectory() as tmp:
        result = measure_run(n, 1.0, duration_s, tmp, str(SHIPPED))
    return result, spent


def getter_cost_us(n: int) -> dict:
    """µs per ``getSpeed`` call over the N vehicles of the ring (best of 5 passes), through
    libsumo's wrapper and unwrapped."""
    import libsumo

    from atd3_sumo.sumo.scenario.description import write_demand
    from atd3_sumo.sumo.scenario.geometry import Corridor

    with tempfile.TemporaryDirectory() as tmp:
        scenario = build_ring(n, Path(tmp) / "net")
        demand = write_demand(scenario, 1.0, Path(tmp) / "demand.rou.xml", 10.0,
                              Corridor.of(scenario).edge_length_m)
        libsumo.start(["sumo", "--net-file", str(scenario.net_path), "--route-files",
                       str(demand), "--step-length", "0.1", "--no-step-log", "true"])
        try:
            libsumo.simulationStep()
            ids = libsumo.vehicle.getIDList()
            out = {}
            for name, get in (("wrapped", libsumo.vehicle.getSpeed),
                              ("unwrapped", libsumo._libsumo.vehicle_getSpeed)):
                best = math.inf
                for _ in range(5):
                    t0 = time.perf_counter()
                    for vid in ids:
                        get(vid)
                    best = min(best, time.perf_counter() - t0)
                out[name] = 1e6 * best / len(ids)
        finally:
            libsumo.close()
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=1000, help="learned vehicles on the ring")
    ap.add_argument("--duration", type=float, default=20.0, help="simulated s")
    args = ap.parse_args()
    result, spent = timed_run(args.n, args.duration)
    rows = result["rows"]
    print(f"N = {args.n}: {result['us_per_vehicle_step']:.1f} µs per learned vehicle-step "
          f"({rows:,} vehicle-steps)")
    print("| phase | µs per learned vehicle-step |\n|---|---|")
    for label in PHASES:
        print(f"| {label} | {1e6 * spent[label] / rows:.2f} |")
    accounted = sum(v for k, v in spent.items() if not k.startswith("  "))
    rest = result["us_per_vehicle_step"] - 1e6 * accounted / rows
    print(f"| the rest (the runner's loop, departures and arrivals, collisions) | {rest:.2f} |")
    cost = getter_cost_us(args.n)
    print(f"getSpeed on {args.n} vehicles: {cost['wrapped']:.2f} µs through libsumo's wrapper, "
          f"{cost['unwrapped']:.2f} µs unwrapped")


if __name__ == "__main__":
    main()
