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
- ``baseline`` (with ``--baseline POLICY``): the ``learned`` run again with another policy
  (e.g. a single network against an ensemble), in the same rounds; ``over_baseline`` =
  learned / baseline;
- ``flow_kernel``: the loop Flow's TraCI kernel runs (socket TraCI to the ``sumo`` binary,
  every vehicle subscribed at departure to speed, lane, lane position and leader, one
  subscription read per step, ONE batched ``Policy.act``, ``setAcceleration`` per vehicle)
  with the learned run's outputs (see :func:`measure_flow_kernel` for what it leaves out),
  over the same steps, per trace row; its trace and FCD row counts are checked equal to
  the learned run's.

Every measurement is taken ``--repeat`` times (default 3), the rounds interleaved, and each
figure is the median; the ratios of every round are printed too, so the noise shows.
Not a test: timings depend on the machine; compare the ratios of one run.

    .venv/bin/python benchmarks/sumo_speed.py --counts 100 500 1000 --repeat 3 --json speed.json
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
    from atd3_sumo.sumo.scenario.description import load_scenario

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
    from atd3_sumo.sumo.control.controller import ControllerConfig
    from atd3_sumo.sumo.run.runner import RunConfig, run_scenario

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
    from atd3_sumo.sumo.run.runner import RunConfig, sumo_command
    from atd3_sumo.sumo.scenario.description import write_demand
    from atd3_sumo.sumo.scenario.geometry import Corridor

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


def measure_flow_kernel(n: int, duration_s: float, tmp: str, policy_path: str) -> dict:
    """The control loop Flow's TraCI kernel runs (flow/core/kernel/vehicle/traci.py), with
    the learned run's actor and outputs: socket TraCI to the ``sumo`` binary started with
    the runner's command line (FCD, SSM device, collision output, log); every vehicle
    subscribed once at departure to speed, lane, lane position and its leader (within the
    controller's lookahead); per step one read of the simulation's subscription (departed,
    arrived), one ``getCollisions``, one ``getAllSubscriptionResults``; windows built by
    ``make_observation`` in one (slots, T, 3) array, ONE ``Policy.act`` on every ready
    window (one torch thread, as in the runs), ``setAcceleration`` under speed mode 32 per
    vehicle; traces.parquet (the runner's schema, attention included), fcd.parquet,
    ssm_conflicts.csv, collisions.csv and learned_vehicles.csv written as the runner
    writes them. What it leaves out: the controller's fail-safes, envelope test,
    right-of-way, zone and glance logic, the run tally and summary.json. µs per
    vehicle-step = (the step loop + outputs finished) / trace rows, as for ``learned``."""
    import pandas as pd
    import torch
    import traci
    import traci.constants as tc

    from atd3_sumo.evaluation.attention import attention_entropy
    from atd3_sumo.observation import N_FEATURES, make_observation
    from atd3_sumo.policy_file import load_policy
    from atd3_sumo.sumo.control.controller import (
        LEARNED_SPEED_MODE,
        SUMO_SPEED_MODE,
        ControllerConfig,
    )
    from atd3_sumo.sumo.control.learned_drivers import LEARNED_VEHICLE_COLUMNS
    from atd3_sumo.sumo.outputs.fcd import fcd_rows, fcd_schema
    from atd3_sumo.sumo.outputs.safety_events import COLLISION_COLUMNS, collision_record
    from atd3_sumo.sumo.outputs.ssm import read_ssm_conflicts
    from atd3_sumo.sumo.outputs.tables import CsvToParquet
    from atd3_sumo.sumo.outputs.traces import TraceWriter
    from atd3_sumo.sumo.run.runner import DT_S, FCD_CSV, RunConfig, sumo_command
    from atd3_sumo.sumo.scenario.description import write_demand
    from atd3_sumo.sumo.scenario.geometry import Corridor
    from atd3_sumo.sumo.scenario.zones import in_zone

    torch.set_num_threads(1)
    policy = load_policy(policy_path)
    T, look = policy.history_steps, ControllerConfig().lookahead_m
    scenario = build_ring(n, Path(tmp) / f"net{n}")
    corridor = Corridor.of(scenario)
    staging = Path(tmp) / f"flow{n}"
    staging.mkdir()
    cfg = RunConfig(seed=0)
    demand = write_demand(scenario, 1.0, staging / "demand.rou.xml", duration_s,
                          corridor.edge_length_m)
    command = sumo_command(scenario, demand, staging, cfg, duration_s)
    fcd = CsvToParquet(staging / FCD_CSV, staging / "fcd.parquet", fcd_schema(),
                       transform=fcd_rows)
    writer = TraceWriter(staging / "traces", T)
    traci.start([sumo_binary("sumo"), *command[1:]])
    t0 = time.perf_counter()
    cap = 64
    window = np.zeros((cap, T, N_FEATURES), np.float32)
    filled, min_gap = np.zeros(cap, np.int64), np.zeros(cap)
    learned_mode = np.zeros(cap, bool)
    slot: dict[str, int] = {}
    free = list(range(cap - 1, -1, -1))
    order = None  # (ids ascending, their slots), rebuilt when vehicles come or go
    lane_edge: dict[str, str] = {}
    collisions, learned = [], []
    speed_key, lane_key, pos_key, leader_key = (tc.VAR_SPEED, tc.VAR_LANE_ID,
                                                tc.VAR_LANEPOSITION, tc.VAR_LEADER)
    v = traci.vehicle
    traci.simulation.subscribe([tc.VAR_DEPARTED_VEHICLES_IDS, tc.VAR_ARRIVED_VEHICLES_IDS])
    try:
        for k in range(round(duration_s / DT_S)):
            traci.simulationStep()
            t = round(k * DT_S, 6)  # the state just reached (FCD's label)
            sim = traci.simulation.getSubscriptionResults()
            for vid in sim[tc.VAR_ARRIVED_VEHICLES_IDS]:
                if vid in slot:
                    free.append(slot.pop(vid))
                    order = None
            for vid in sim[tc.VAR_DEPARTED_VEHICLES_IDS]:
                v.subscribe(vid, [speed_key, lane_key, pos_key])
                v.subscribeLeader(vid, look)
                if not free:
                    grow = cap
                    window, filled, min_gap, learned_mode = (
                        np.concatenate([a, np.zeros((grow, *a.shape[1:]), a.dtype)])
                        for a in (window, filled, min_gap, learned_mode))
                    free, cap = list(range(2 * cap - 1, cap - 1, -1)), 2 * cap
                s = slot[vid] = free.pop()
                filled[s], min_gap[s], learned_mode[s] = 0, v.getMinGap(vid), False
                # the kernel drives every vehicle as the policy's unknown driver (z = 0)
                unknown = "mean" if policy.driver_dim else ""
                learned.append((vid, v.getTypeID(vid), "vtype", t, unknown, unknown))
                order = None
            collisions += [collision_record(c, t) for c in traci.simulation.getCollisions()]
            if order is None:
                ids = sorted(slot)
                order = (np.asarray(ids, dtype=object),
                         np.fromiter((slot[i] for i in ids), np.int64, len(ids)))
            ids, slots = order
            res = v.getAllSubscriptionResults()
            m = len(ids)
            speed, pos = np.empty(m), np.empty(m)
            dist, leader_speed = np.full(m, np.nan), np.full(m, np.nan)
            lane, leader = np.empty(m, dtype=object), np.full(m, "", dtype=object)
            on_road = np.ones(m, bool)
            for i, vid in enumerate(ids):
                r = res[vid]
                lane[i] = r[lane_key]
                if not lane[i]:  # teleporting: no row, as in the learned run
                    on_road[i] = False
                    continue
                speed[i], pos[i] = r[speed_key], r[pos_key]
                lead = r.get(leader_key)
                if lead and lead[0] in res:
                    leader[i], dist[i] = lead
                    leader_speed[i] = res[lead[0]][speed_key]
            if not on_road.all():
                ids, slots, speed, pos, dist, leader_speed, lane, leader = (
                    a[on_road] for a in (ids, slots, speed, pos, dist, leader_speed, lane,
                                         leader))
            gap = dist + min_gap[slots]
            has_leader = gap <= look
            gap[~has_leader] = leader_speed[~has_leader] = np.nan
            leader[~has_leader] = ""
            seen = slots[has_leader]
            window[seen, :-1] = window[seen, 1:]
            window[seen, -1] = make_observation(speed[has_leader], leader_speed[has_leader],
                                                gap[has_leader])
            filled[seen] = np.minimum(filled[seen] + 1, T)
            filled[slots[~has_leader]] = 0
            ready = has_leader & (filled[slots] >= T)
            accel = np.full(len(ids), np.nan)
            beta = np.full((len(ids), T), np.nan)
            if ready.any():
                out = policy.act(window[slots[ready]])
                accel[ready] = out.accel_mps2
                if out.attention is not None:
                    beta[ready] = out.attention
            for vid, s in zip(ids[ready & ~learned_mode[slots]].tolist(),
                              slots[ready & ~learned_mode[slots]].tolist(), strict=True):
                v.setSpeedMode(vid, LEARNED_SPEED_MODE)
                learned_mode[s] = True
            for vid, s in zip(ids[~ready & learned_mode[slots]].tolist(),
                              slots[~ready & learned_mode[slots]].tolist(), strict=True):
                v.setSpeedMode(vid, SUMO_SPEED_MODE)
                learned_mode[s] = False
            for vid, a in zip(ids[ready].tolist(), accel[ready].tolist(), strict=True):
                v.setAcceleration(vid, a, DT_S)
            for x in lane:
                if x not in lane_edge:
                    lane_edge[x] = traci.lane.getEdgeID(x)
            edge = np.asarray([lane_edge[x] for x in lane], dtype=object)
            chainage = np.asarray([corridor.edge_start_m.get(e, np.nan) for e in edge]) + pos
            writer.append({
                "vehicle": ids, "time_s": np.full(len(ids), t), "edge": edge, "lane": lane,
                "position_m": pos, "chainage_m": chainage, "speed_mps": speed, "gap_m": gap,
                "dv_mps": leader_speed - speed, "leader": leader,
                "in_zone": in_zone(scenario.zones, chainage),
                "in_ad": np.zeros(len(ids), bool), "glancing": np.zeros(len(ids), bool),
                "control": np.where(ready, "learned", "sumo"), "accel_cmd_mps2": accel,
                "accel_applied_mps2": accel, "beta": beta,
                "attention_entropy": attention_entropy(beta),
                "reason": np.where(~has_leader, "no_leader", np.where(ready, "", "warmup"))})
            if (k + 1) % cfg.block_steps == 0:
                fcd.pump()
        wall = time.perf_counter() - t0
        finalize0 = time.perf_counter()
        writer.close()
    finally:
        traci.close()
    fcd.pump(final=True)
    (staging / FCD_CSV).unlink(missing_ok=True)
    read_ssm_conflicts(staging / "ssm.xml").to_csv(staging / "ssm_conflicts.csv", index=False)
    pd.DataFrame(collisions, columns=list(COLLISION_COLUMNS)).to_csv(
        staging / "collisions.csv", index=False)
    pd.DataFrame(learned, columns=list(LEARNED_VEHICLE_COLUMNS)).to_csv(
        staging / "learned_vehicles.csv", index=False)
    finalize = time.perf_counter() - finalize0
    import pyarrow.parquet as pq

    rows = pq.ParquetFile(writer.path).metadata.num_rows
    return {"us_per_vehicle_step": 1e6 * (wall + finalize) / rows, "rows": rows,
            "fcd_rows": pq.ParquetFile(staging / "fcd.parquet").metadata.num_rows,
            "finalize_s": finalize}


def _in_fresh_process(fn, *args):
    with multiprocessing.get_context("spawn").Pool(1) as pool:
        return pool.apply(fn, args)


def _median_run(results: list[dict]) -> dict:
    """The repeat whose µs per vehicle-step is the median (odd counts: a real run)."""
    return sorted(results, key=lambda r: r["us_per_vehicle_step"])[len(results) // 2]


def measure(n: int, args) -> dict:
    """Every measurement for one N (each in its own process, one after the other; with
    ``--repeat R`` the R rounds are interleaved and each figure is its median)."""
    rounds = {"learned": [], "runner0": [], "plain": [], "infer": [], "flow": [],
              "baseline": []}
    policy = str(args.policy)
    for _ in range(args.repeat):
        with tempfile.TemporaryDirectory() as tmp:
            rounds["learned"].append(_in_fresh_process(measure_run, n, 1.0, args.duration,
                                                       tmp, policy))
            if args.baseline:
                rounds["baseline"].append(_in_fresh_process(
                    measure_run, n, 1.0, args.duration, tmp, str(args.baseline)))
            rounds["runner0"].append(_in_fresh_process(measure_run, n, 0.0, args.duration,
                                                       tmp, policy))
            rounds["plain"].append(_in_fresh_process(measure_sumo, n, args.duration, tmp))
            rounds["infer"].append(_in_fresh_process(measure_inference, n, policy))
            rounds["flow"].append(_in_fresh_process(measure_flow_kernel, n, args.duration,
                                                    tmp, policy))
        learned, flow = rounds["learned"][-1], rounds["flow"][-1]
        if (flow["rows"], flow["fcd_rows"]) != (learned["rows"], learned["fcd_rows"]):
            raise SystemExit(f"N = {n}: the Flow kernel loop wrote {flow['rows']} trace and "
                             f"{flow['fcd_rows']} FCD rows, the learned run {learned['rows']} "
                             f"and {learned['fcd_rows']}")
    learned, runner0, plain, flow = (_median_run(rounds[k])
                                     for k in ("learned", "runner0", "plain", "flow"))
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
            "flow_kernel_us": flow["us_per_vehicle_step"],
            "flow_kernel_over_learned": flow["us_per_vehicle_step"]
            / learned["us_per_vehicle_step"],
            "ratio_to_floor_rounds": [
                r["us_per_vehicle_step"] / (p["us_per_vehicle_step"]
                                            + min(i["us_per_vehicle"].values()))
                for r, p, i in zip(rounds["learned"], rounds["plain"], rounds["infer"],
                                   strict=True)],
            "flow_kernel_over_learned_rounds": [
                f["us_per_vehicle_step"] / r["us_per_vehicle_step"]
                for f, r in zip(rounds["flow"], rounds["learned"], strict=True)],
            **({} if not args.baseline else {
                "baseline_us": _median_run(rounds["baseline"])["us_per_vehicle_step"],
                "over_baseline": learned["us_per_vehicle_step"]
                / _median_run(rounds["baseline"])["us_per_vehicle_step"],
                "over_baseline_rounds": [
                    r["us_per_vehicle_step"] / b["us_per_vehicle_step"]
                    for r, b in zip(rounds["learned"], rounds["baseline"], strict=True)]}),
            "peak_rss_mb": {"learned": learned["peak_rss_mb"],
                            "runner_share0": runner0["peak_rss_mb"],
                            "sumo": plain["peak_rss_mb"]}}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--policy", type=Path, default=SHIPPED, help="policy file (default: the "
                    "shipped one; inference cost does not depend on the weights)")
    ap.add_argument("--baseline", type=Path, help="another policy whose learned run is "
                    "measured in the same rounds (learned / baseline is printed)")
    ap.add_argument("--counts", type=int, nargs="+", default=[100, 500, 1000])
    ap.add_argument("--duration", type=float, default=20.0, help="simulated s per run")
    ap.add_argument("--repeat", type=int, default=3, help="rounds of every measurement; "
                    "each figure is the median (default %(default)s)")
    ap.add_argument("--json", type=Path, help="also write the results here")
    args = ap.parse_args()
    if args.repeat < 1:
        ap.error("--repeat must be at least 1")
    rows = []
    print("| N (inserted) | learned µs/veh-step | runner share 0 | plain sumo | inference "
          "1 / 2 threads | floor | learned / floor | Flow kernel loop | Flow kernel / learned | "
          "peak RSS learned MB | learned / floor, each round | Flow kernel / learned, "
          "each round |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|")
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
              f"{r['ratio_to_floor']:.2f} | {r['flow_kernel_us']:.1f} | "
              f"{r['flow_kernel_over_learned']:.2f} | {r['peak_rss_mb']['learned']:.0f} | "
              f"{', '.join(f'{x:.2f}' for x in r['ratio_to_floor_rounds'])} | "
              f"{', '.join(f'{x:.2f}' for x in r['flow_kernel_over_learned_rounds'])} |",
              flush=True)
    if args.baseline:
        print(f"learned with {args.policy} against {args.baseline}, µs per learned "
              "vehicle-step: " + "; ".join(
                  f"N = {r['n']}: {r['learned_us']:.1f} / {r['baseline_us']:.1f} = "
                  f"{r['over_baseline']:.2f}x (rounds "
                  + ", ".join(f"{x:.2f}" for x in r["over_baseline_rounds"]) + ")"
                  for r in rows))
    print("two intra-op threads against one, largest difference in the accelerations: "
          + ", ".join(f"N = {r['n']}: {r['two_threads_max_difference_mps2']:.2g} m/s²"
                      for r in rows))
    if args.json:
        args.json.write_text(json.dumps({"duration_s": args.duration, "repeat": args.repeat,
                                         "rows": rows},
                                        indent=2) + "\n")


if __name__ == "__main__":
    main()
