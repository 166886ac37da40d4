"""Peak memory of a long run: `atd3-sumo run` on the shipped highway with its demand scaled
(default 1.2x, 3 hours), in a subprocess whose resident memory is sampled as it runs.

Traces and FCD are streamed to disk, so resident memory must stay flat in run length: the
samples show it over wall time, and the peak is the child's own high-water mark (VmHWM; the
children's ru_maxrss would count the parent's size at the fork).

``--plain-sumo`` runs the plain ``sumo`` binary instead, on the runner's own command line
(same network, demand, seed and outputs; no Python, no learned control): SUMO's own share of
the memory. ``--sumo-option NAME VALUE`` then changes one of its options (e.g.
``--sumo-option device.ssm.range 20``), to measure what an SSM setting costs.

    .venv/bin/python benchmarks/sumo_memory.py [--hours 3] [--demand-scale 1.2] [--json F]
    .venv/bin/python benchmarks/sumo_memory.py --hours 1 --demand-scale 1

(the last: `atd3-sumo run highway --duration 3600` with default options, the shipped highway
at its own demand, conflicts by the meter of :mod:`atd3_sumo.sumo.outputs.following_conflicts`;
``--ssm-engine sumo`` measures SUMO's SSM device instead)
    .venv/bin/python benchmarks/sumo_memory.py --plain-sumo [--sumo-option NAME VALUE ...]

Not a test: it takes long (a 3-hour run at about 10-20x real time on a 2-core machine).
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from atd3_sumo.sumo.run.runner import SSM_ENGINES, SSMConfig
from atd3_sumo.sumo.scenario.description import NETWORKS_DIR

ROOT = Path(__file__).resolve().parents[1]


def scaled_highway(folder: Path, scale: float) -> Path:
    """The shipped highway with every flow's rate times ``scale`` (a scenario folder)."""
    d = json.loads((NETWORKS_DIR / "highway" / "scenario.json").read_text())
    d["network"] = str(NETWORKS_DIR / "highway" / d["network"])
    d["name"] = f"highway_x{scale:g}"
    for f in d["flows"]:
        f["vehs_per_hour"] = f["vehs_per_hour"] * scale
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "scenario.json").write_text(json.dumps(d, indent=1))
    return folder


def plain_sumo_command(scenario_dir: Path, out: Path, duration_s: float,
                       options: list[tuple[str, str]]) -> list[str]:
    """The runner's SUMO command line for a default run of the scenario (share, seed 0,
    outputs into ``out``), for the sumo binary itself, with ``options`` replaced."""
    from atd3_sumo.sumo.binaries import sumo_binary
    from atd3_sumo.sumo.run.runner import RunConfig, sumo_command
    from atd3_sumo.sumo.scenario.description import load_scenario, write_demand
    from atd3_sumo.sumo.scenario.geometry import Corridor

    scenario = load_scenario(scenario_dir)
    out.mkdir(parents=True)
    demand = write_demand(scenario, scenario.learned_share, out / "demand.rou.xml",
                          duration_s, Corridor.of(scenario).edge_length_m)
    cmd = [sumo_binary("sumo"), *sumo_command(scenario, demand, out, RunConfig(), duration_s)[1:]]
    for name, value in options:
        flag = f"--{name.removeprefix('--')}"
        if flag not in cmd:
            raise SystemExit(f"{flag} is not on the runner's SUMO command line")
        cmd[cmd.index(flag) + 1] = value
    return cmd


def last_fcd_time_s(path: Path) -> float:
    """Simulated time of the last complete row of SUMO's FCD CSV, s (0 without one)."""
    with path.open("rb") as f:
        f.seek(max(0, f.seek(0, os.SEEK_END) - 4096))
        rows = f.read().splitlines()[1:-1] or [b"0"]  # the first and last may be partial
    try:
        return float(rows[-1].split(b";")[0])
    except ValueError:  # only the header so far
        return 0.0


def rss_mb(pid: int) -> tuple[float, float] | None:
    """Resident memory of a process and its high-water mark so far, MB (None once it has
    exited)."""
    try:
        status = dict(line.split(":", 1)
                      for line in Path(f"/proc/{pid}/status").read_text().splitlines())
        return tuple(int(status[k].split()[0]) / 1024.0 for k in ("VmRSS", "VmHWM"))
    except (FileNotFoundError, ProcessLookupError, KeyError):  # exited, or a zombie
        return None


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--hours", type=float, default=3.0)
    ap.add_argument("--demand-scale", type=float, default=1.2)
    ap.add_argument("--every", type=float, default=5.0, help="sampling period, wall s")
    ap.add_argument("--stop-after", type=float, help="wall s after which the run is sent "
                    "SIGINT (it stops cleanly and keeps what it did)")
    ap.add_argument("--json", type=Path, help="write the samples and the peak here")
    ap.add_argument("--no-ssm", action="store_true", help="the learned run without SUMO's SSM "
                    "device (`atd3-sumo run --no-ssm`)")
    ap.add_argument("--ssm-engine", choices=SSM_ENGINES, default=SSMConfig.engine,
                    help="who measures conflicts in the learned run (`atd3-sumo run "
                    "--ssm-engine`; default: the run's own default, %(default)s)")
    ap.add_argument("--plain-sumo", action="store_true", help="run the plain sumo binary on "
                    "the runner's command line instead (SUMO's own share of the memory)")
    ap.add_argument("--sumo-option", nargs=2, action="append", default=[],
                    metavar=("NAME", "VALUE"), help="with --plain-sumo: replace the value of "
                    "one option of that command line (repeatable)")
    args = ap.parse_args()
    if args.sumo_option and not args.plain_sumo:
        ap.error("--sumo-option needs --plain-sumo")
    with tempfile.TemporaryDirectory() as tmp:
        scenario = scaled_highway(Path(tmp) / "scenario", args.demand_scale)
        out = Path(tmp) / "run"
        if args.plain_sumo:
            cmd = plain_sumo_command(scenario, out, args.hours * 3600, args.sumo_option)
        else:
            cmd = [sys.executable, "-c", "import sys, atd3_sumo.cli as c; sys.exit(c.main())",
                   "run", str(scenario), "--duration", str(args.hours * 3600),
                   "--no-progress", "--out", str(out), "--ssm-engine", args.ssm_engine,
                   *(["--no-ssm"] if args.no_ssm else [])]
        env = {**os.environ, "PYTHONPATH": str(ROOT)}
        t0 = time.monotonic()
        proc = subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                text=True)
        samples, peak = [], 0.0
        while proc.poll() is None:
            if args.stop_after and time.monotonic() - t0 > args.stop_after:
                proc.send_signal(signal.SIGINT)
            mem = rss_mb(proc.pid)
            if mem is not None:
                peak = max(peak, mem[1])
                samples.append((round(time.monotonic() - t0, 1), round(mem[0], 1)))
                print(f"sample wall {samples[-1][0]} s RSS {samples[-1][1]} MB", flush=True)
            time.sleep(args.every)
        stdout, stderr = proc.communicate()
        if proc.returncode not in (0, 130, -signal.SIGINT):  # 130: stopped by --stop-after
            raise SystemExit(f"run failed ({proc.returncode}): {stderr[-2000:]}")
        if args.plain_sumo:
            from atd3_sumo.sumo.run.runner import FCD_CSV

            run = {"simulated_s": last_fcd_time_s(out / FCD_CSV),
                   "interrupted": proc.returncode != 0, "command": cmd}
        else:
            summary = json.loads((out / "summary.json").read_text())
            run = {"simulated_s": summary["completed_steps"] * 0.1,
                   "interrupted": summary["interrupted"], "trace_rows": summary["trace_rows"],
                   "vehicles": summary["vehicles"], "wall_s": summary["wall_time_s"],
                   "ssm": summary["ssm"]}
        sizes = {p.name: p.stat().st_size for p in out.iterdir()}
    n = len(samples)
    marks = {f"{q}%": samples[min(n - 1, n * q // 100)] for q in (10, 25, 50, 75, 100)} if n \
        else {}
    simulated_h = run["simulated_s"] / 3600
    result = {"hours": args.hours, "simulated_hours": simulated_h,
              "demand_scale": args.demand_scale, "plain_sumo": args.plain_sumo,
              "peak_rss_mb": peak, "rss_at_wall_share": marks, **run,
              "output_bytes": sizes, "samples": samples}
    what = "plain sumo" if args.plain_sumo else (f"{run['vehicles']} vehicles, "
                                                 f"{run['trace_rows']:,} trace rows")
    print(f"{simulated_h:.2f} of {args.hours:g} h at {args.demand_scale:g}x demand: {what}, "
          f"wall {samples[-1][0] if n else 0:.0f} s, peak RSS {peak:.0f} MB")
    print("RSS (wall s, MB) at 10/25/50/75/100 % of the run: "
          + ", ".join(f"{k} {v}" for k, v in marks.items()))
    if args.json:
        args.json.write_text(json.dumps(result, indent=1) + "\n")


if __name__ == "__main__":
    main()
