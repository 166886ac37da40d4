"""Speed of learned control in SUMO against its floor, with N learned vehicles really present.

For each N a single-lane ring sized to N (20 m of road per vehicle, so every vehicle fits
and has a leader; built with netconvert in a temporary folder) holds N vehicles from t = 0.
Measured, each in its own fresh process (so its peak RSS is its own):

- ``learned``: ``run_scenario`` at share 1.0 under ``--envelope allow`` (every decision is
  learned control), all outputs streamed and converted (FCD, SSM, collisions, traces);
  µs per learned vehicle-step = (the step loop + turning outputs into their final form) /
  trace rows;
- ``runner_share0``: the same run with no learned driver (the runner's own overhead shows
  against plain SUMO), per FCD row;
- ``sumo``: the plain ``sumo`` binary with the same network, demand and outputs (the
  runner's own command line), per vehicle-step, its start-up removed (a 1-step run);
- ``inference``: ``Policy.act`` alone on a batch of N, with 1 and 2 intra-op threads
  (runs use one: two change the actor's float results in the last bits at some N, so a run
  would no longer repeat exactly);
- ``floor`` = sumo + the faster inference; ``ratio`` = learned / floor;
- ``flow``: a Flow-style loop (socket TraCI, per-vehicle getters, one actor call per
  vehicle, B = 1, no outputs) at N <= 500, over fewer steps (it is slow).

Every measurement is taken ``--repeat`` times (default 3), the rounds interleaved, and each
figure is the median; the ratio of every round is printed too, so the noise shows.
Not a test: timings depend on the machine; compare the ratios of one run.

    .venv/bin/python benchmarks/sumo_speed.py --counts 100 500 1000 --json speed.json
"""

from __future__ import annotations

import argparse
import json
import math
import multiprocessing
import resource
import subprocess
import tempfile
import time
from pathlib import Path

import numpy as np

from atd3_sumo.shipped import NETWORKS_DIR, POLICY_PATH
from atd3_sumo.sumo.binaries import sumo_binary

SHIPPED = POLICY_PATH
SPACING_M = 20.0
"""Ring length per vehicle, m (a 6.5 m car and its minGap need 6.5 m standing)."""


def build_ring(n: int, folder: Path):
    """A single-lane ring of n * SPACING_M metres holding n vehicles at t = 0."""
    from atd3_sumo.sumo.scenario import load_scenario

    folder.mkdir(parents=True, exist_ok=True)
    r = n * SPACING_M / (2 * math.pi)

    def half(a0):
        pts = [(r * math.cos(a), r * math.sin(a)) for a in np.linspace(a0, a0 + math.pi, 97)]
        return " ".join(f"{x:.3f},{y:.3f}" for x, y in pts)

    (folder / "ring.nod.xml").write_text(
        f'<nodes><node id="E" x="{r:.3f}" y="0" type="priority"/>'
        f'<node id="W" x="{-r:.3f}" y="0" type="priority"/></nodes>\n')
    (folder / "ring.edg.xml").write_text(
        f'<edges><edge id="top" from="E" to="W" numLanes="1" speed="30" shape="{half(0)}"/>'
        f'<edge id="bottom" from="W" to="E" numLanes="1" speed="30" '
        f'shape="{half(math.pi)}"/></edges>\n')
    netconvert = sumo_binary("netconvert")
    subprocess.run([netconvert, "--node-files", "ring.nod.xml", "--edge-files", "ring.edg.xml",
                    "--output-file", "ring.net.xml", "--no-turnarounds", "true",
                    "--offset.disable-normalization", "true"], cwd=folder, check=True,
                   capture_output=True)
    shipped = json.loads((NETWORKS_DIR / "ring" / "scenario.json").read_text())
    half_m = math.pi * r
    scenario = {**shipped, "name": f"ring{n}", "description": f"benchmark ring for {n}",
                "initial_vehicles": [{"route": "ring", "count": n, "span_m": 1.9 * half_m,
                                      "lanes": 1, "depart_speed": "0"}]}
    (folder / "scenario.json").write_text(json.dumps(scenario))
    return load_scenario(folder)


def _peak_rss_mb(who=resource.RUSAGE_SELF) -> float:
    return resource.getrusage(who).ru_maxrss / 1024.0


def measure_run(n: int, share: float, duration_s: float, tmp: str, policy_path: str) -> dict:
    """One runner run (in a fresh process): µs per row, inserted vehicles, peak RSS."""
    from atd3_sumo.policy_file import load_policy
    from atd3_sumo.sumo.controller import ControllerConfig
    from atd3_sumo.sumo.runner import RunConfig, run_scenario

    scenario = build_ring(n, Path(tmp) / f"net{n}")
    out = Path(tmp) / f"run{n}_{share}"
    s = run_scenario(scenario, load_policy(policy_path), out,
                     RunConfig(seed=0, share=share, duration_s=duration_s, progress=False,
                               controller=ControllerConfig(envelope="allow")))
    import pyarrow.parquet as pq

    fcd_rows = pq.ParquetFile(out / "fcd.parquet").metadata.num_rows
    rows = s["learned_vehicle_steps"] if share > 0 else fcd_rows
    return {"us_per_vehicle_step": 1e6 * (s["wall_time_s"] + s["output_finalize_s"]) / rows,
            "inserted": s["vehicles"], "max_learned_at_once": s["max_learned_at_once"],
            "fcd_rows": fcd_rows, "rows": rows, "finalize_s": s["output_finalize_s"],
            "peak_rss_mb": _peak_rss_mb()}


def measure_sumo(n: int, duration_s: float, tmp: str) -> dict:
    """The plain sumo binary with the runner's command line (same outputs)."""
    from atd3_sumo.sumo.geometry import Corridor
    from atd3_sumo.sumo.runner import RunConfig, sumo_command
    from atd3_sumo.sumo.scenario import write_demand

    scenario = build_ring(n, Path(tmp) / f"net{n}")
    staging = Path(tmp) / f"sumo{n}"
    staging.mkdir()
    demand = write_demand(scenario, 1.0, staging / "demand.rou.xml", duration_s,
                          Corridor.of(scenario).edge_length_m)
    walls = {}
    for d in (0.1, duration_s):
        cmd = sumo_command(scenario, demand, staging, RunConfig(seed=0), d)
        t0 = time.perf_counter()
        subprocess.run([sumo_binary("sumo"), *cmd[1:]], check=True, capture_output=True)
        walls[d] = time.perf_counter() - t0
    steps = round(duration_s / 0.1)
    return {"us_per_vehicle_step": 1e6 * (walls[duration_s] - walls[0.1]) / (n * (steps - 1)),
            "peak_rss_mb": _peak_rss_mb(resource.RUSAGE_CHILDREN)}


def measure_inference(n: int, policy_path: str, seconds: float = 1.0) -> dict:
    """Policy.act alone on a batch of n plausible states, 1 and 2 intra-op threads: µs per
    vehicle for each, and how far the two threads' accelerations differ from one's."""
    import torch

    from atd3_sumo.policy_file import load_policy

    policy = load_policy(policy_path)
    rng = np.random.default_rng(0)
    states = np.stack([10 + rng.normal(0, 2, (n, policy.history_steps)),
                       rng.normal(0, 1, (n, policy.history_steps)),
                       20 + rng.normal(0, 5, (n, policy.history_steps))], -1)
    out, accel = {}, {}
    for threads in (1, 2):
        torch.set_num_threads(threads)
        accel[threads] = policy.act(states).accel_mps2
        for _ in range(5):
            policy.act(states)
        reps, t0 = 0, time.perf_counter()
        while time.perf_counter() - t0 < seconds:
            policy.act(states)
            reps += 1
        out[f"threads_{threads}_us_per_vehicle"] = 1e6 * (time.perf_counter() - t0) / (reps * n)
    return {"us_per_vehicle": out,
            "two_threads_max_difference_mps2": float(np.abs(accel[2] - accel[1]).max())}


def measure_flow(n: int, steps: int, tmp: str, policy_path: str) -> dict:
    """A Flow-style control loop: socket TraCI, per-vehicle getters and commands, one actor
    call per vehicle (B = 1), no outputs."""
    import traci

    from atd3_sumo.observation import make_observation
    from atd3_sumo.policy_file import load_policy
    from atd3_sumo.sumo.geometry import Corridor
    from atd3_sumo.sumo.scenario import write_demand

    policy = load_policy(policy_path)
    scenario = build_ring(n, Path(tmp) / f"net{n}")
    demand = write_demand(scenario, 1.0, Path(tmp) / f"flow{n}.rou.xml", steps * 0.1 + 1,
                          Corridor.of(scenario).edge_length_m)
    traci.start([sumo_binary("sumo"), "--net-file", str(scenario.net_path), "--route-files",
                 str(demand), "--step-length", "0.1", "--step-method.ballistic", "true",
                 "--seed", "0", "--no-step-log", "true"])
    windows: dict[str, list] = {}
    vehicle_steps, t0 = 0, time.perf_counter()
    try:
        for _ in range(steps):
            traci.simulationStep()
            for vid in traci.vehicle.getIDList():
                speed = traci.vehicle.getSpeed(vid)
                lead = traci.vehicle.getLeader(vid, 120.0)
                vehicle_steps += 1
                if not lead:
                    continue
                gap = lead[1] + traci.vehicle.getMinGap(vid)
                w = windows.setdefault(vid, [])
                w.append(make_observation(speed, traci.vehicle.getSpeed(lead[0]), gap))
                del w[:-policy.history_steps]
                if len(w) == policy.history_steps:
                    a = float(policy.act(np.stack(w)[None]).accel_mps2[0])
                    traci.vehicle.setSpeedMode(vid, 32)
                    traci.vehicle.setAcceleration(vid, a, 0.1)
        wall = time.perf_counter() - t0
    finally:
        traci.close()
    return {"us_per_vehicle_step": 1e6 * wall / vehicle_steps, "vehicle_steps": vehicle_steps}


def _in_fresh_process(fn, *args):
    with multiprocessing.get_context("spawn").Pool(1) as pool:
        return pool.apply(fn, args)


def _median_run(results: list[dict]) -> dict:
    """The repeat whose µs per vehicle-step is the median (odd counts: a real run)."""
    return sorted(results, key=lambda r: r["us_per_vehicle_step"])[len(results) // 2]


def measure(n: int, args) -> dict:
    """Every measurement for one N (each in its own process, one after the other; with
    ``--repeat R`` the R rounds are interleaved and each figure is its median)."""
    rounds = {"learned": [], "runner0": [], "plain": [], "infer": [], "flow": []}
    policy = str(args.policy)
    for _ in range(args.repeat):
        with tempfile.TemporaryDirectory() as tmp:
            rounds["learned"].append(_in_fresh_process(measure_run, n, 1.0, args.duration,
                                                       tmp, policy))
            rounds["runner0"].append(_in_fresh_process(measure_run, n, 0.0, args.duration,
                                                       tmp, policy))
            rounds["plain"].append(_in_fresh_process(measure_sumo, n, args.duration, tmp))
            rounds["infer"].append(_in_fresh_process(measure_inference, n, policy))
            if n <= args.flow_max:
                rounds["flow"].append(_in_fresh_process(measure_flow, n, args.flow_steps, tmp,
                                                        policy))
    learned, runner0, plain = (_median_run(rounds[k]) for k in ("learned", "runner0", "plain"))
    flow = _median_run(rounds["flow"]) if rounds["flow"] else None
    infer = {k: float(np.median([r["us_per_vehicle"][k] for r in rounds["infer"]]))
             for k in rounds["infer"][0]["us_per_vehicle"]}
    best_infer = min(infer.values())
    floor = plain["us_per_vehicle_step"] + best_infer
    return {"n": n, "inserted": learned["inserted"],
            "learned_at_once": learned["max_learned_at_once"],
            "learned_us": learned["us_per_vehicle_step"],
            "learned_finalize_s": learned["finalize_s"],
            "runner_share0_us": runner0["us_per_vehicle_step"],
            "sumo_us": plain["us_per_vehicle_step"], "inference_us": infer,
            "two_threads_max_difference_mps2": max(
                r["two_threads_max_difference_mps2"] for r in rounds["infer"]),
            "floor_us": floor, "ratio_to_floor": learned["us_per_vehicle_step"] / floor,
            "flow_us": None if flow is None else flow["us_per_vehicle_step"],
            "flow_over_learned": (None if flow is None
                                  else flow["us_per_vehicle_step"]
                                  / learned["us_per_vehicle_step"]),
            "ratio_to_floor_rounds": [
                r["us_per_vehicle_step"] / (p["us_per_vehicle_step"]
                                            + min(i["us_per_vehicle"].values()))
                for r, p, i in zip(rounds["learned"], rounds["plain"], rounds["infer"],
                                   strict=True)],
            "peak_rss_mb": {"learned": learned["peak_rss_mb"],
                            "runner_share0": runner0["peak_rss_mb"],
                            "sumo": plain["peak_rss_mb"]}}


def _fmt(x, spec=".1f"):
    return "-" if x is None else format(x, spec)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--policy", type=Path, default=SHIPPED, help="policy file (default: the "
                    "shipped one; inference cost does not depend on the weights)")
    ap.add_argument("--counts", type=int, nargs="+", default=[100, 500, 1000])
    ap.add_argument("--duration", type=float, default=20.0, help="simulated s per run")
    ap.add_argument("--flow-steps", type=int, default=50, help="steps of the Flow-style loop")
    ap.add_argument("--flow-max", type=int, default=500, help="largest N for the Flow loop")
    ap.add_argument("--repeat", type=int, default=3, help="rounds of every measurement; "
                    "each figure is the median (default %(default)s)")
    ap.add_argument("--json", type=Path, help="also write the results here")
    args = ap.parse_args()
    if args.repeat < 1:
        ap.error("--repeat must be at least 1")
    rows = []
    print("| N (inserted) | learned µs/veh-step | runner share 0 | plain sumo | inference "
          "1 / 2 threads | floor | learned / floor | Flow loop | Flow / learned | "
          "peak RSS learned MB | learned / floor, each round |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for n in args.counts:
        r = measure(n, args)
        if r["inserted"] != n or r["learned_at_once"] != n:
            raise SystemExit(f"N = {n}: only {r['inserted']} inserted, {r['learned_at_once']} "
                             "learned at once")
        rows.append(r)
        inf = r["inference_us"]
        print(f"| {n} ({r['inserted']}) | {r['learned_us']:.1f} | {r['runner_share0_us']:.1f} "
              f"| {r['sumo_us']:.1f} | {inf['threads_1_us_per_vehicle']:.1f} / "
              f"{inf['threads_2_us_per_vehicle']:.1f} | {r['floor_us']:.1f} | "
              f"{r['ratio_to_floor']:.2f} | {_fmt(r['flow_us'])} | "
              f"{_fmt(r['flow_over_learned'])} | {r['peak_rss_mb']['learned']:.0f} | "
              f"{', '.join(f'{x:.2f}' for x in r['ratio_to_floor_rounds'])} |", flush=True)
    print("two intra-op threads against one, largest difference in the accelerations: "
          + ", ".join(f"N = {r['n']}: {r['two_threads_max_difference_mps2']:.2g} m/s²"
                      for r in rows))
    if args.json:
        args.json.write_text(json.dumps({"duration_s": args.duration, "repeat": args.repeat,
                                         "flow_steps": args.flow_steps, "rows": rows},
                                        indent=2) + "\n")


if __name__ == "__main__":
    main()
