"""Where a learned vehicle-step's time goes: each phase of one learned run, timed.

The learned run of ``sumo_speed.py`` (a ring holding N learned vehicles, share 1.0,
``--envelope allow``, every output streamed) with a wall clock around each phase: SUMO's
step (FCD and SSM included), the controller's observe / decide (with the actor's
inference inside it) / command / record, the run tally, the trace writer and the FCD
conversion. A clock per call, not a profiler: per-call overhead is about a microsecond a
call, and the phases are called once per step, so the figures are the run's own.

    .venv/bin/python benchmarks/step_phases.py --n 1000
"""

from __future__ import annotations

import argparse
import tempfile
import time
from collections import Counter
from pathlib import Path

from sumo_speed import SHIPPED, measure_run  # the sibling script (benchmarks/ is on sys.path)

PHASES = {
    "SUMO's step (FCD, SSM)": ("libsumo", "simulationStep"),
    "controller: observe": ("atd3_sumo.sumo.controller:LearnedDriverController", "_observe"),
    "controller: decide (inference included)": (
        "atd3_sumo.sumo.controller:LearnedDriverController", "_decide"),
    "  of which inference (Policy.act)": ("atd3_sumo.policy_file:Policy", "act"),
    "controller: readiness": ("atd3_sumo.sumo.controller:LearnedDriverController",
                              "_readiness"),
    "controller: command": ("atd3_sumo.sumo.controller:LearnedDriverController", "_command"),
    "controller: record": ("atd3_sumo.sumo.controller:LearnedDriverController", "_record"),
    "run tally": ("atd3_sumo.sumo.outputs:RunTally", "add"),
    "trace writer": ("atd3_sumo.sumo.outputs:TraceWriter", "append"),
    "FCD conversion": ("atd3_sumo.sumo.outputs:CsvToParquet", "pump"),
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


if __name__ == "__main__":
    main()
