"""Peak memory of a long run: `atd3-sumo run` on the shipped highway with its demand scaled
(default 1.2x, 3 hours), in a subprocess whose resident memory is sampled as it runs.

Traces and FCD are streamed to disk, so resident memory must stay flat in run length: the
samples show it over simulated time, and the peak is the child's maximum RSS.

    .venv/bin/python benchmarks/sumo_memory.py [--hours 3] [--demand-scale 1.2] [--json F]

Not a test: it takes long (a 3-hour run at about 10-20x real time on a 2-core machine).
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from atd3_sumo.sumo.scenario import NETWORKS_DIR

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


def rss_mb(pid: int) -> float | None:
    """Resident memory of a process, MB (None once it has exited)."""
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024.0
    except (FileNotFoundError, ProcessLookupError):
        return None
    return None


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--hours", type=float, default=3.0)
    ap.add_argument("--demand-scale", type=float, default=1.2)
    ap.add_argument("--every", type=float, default=5.0, help="sampling period, wall s")
    ap.add_argument("--stop-after", type=float, help="wall s after which the run is sent "
                    "SIGINT (it stops cleanly and keeps what it did)")
    ap.add_argument("--json", type=Path, help="write the samples and the peak here")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        scenario = scaled_highway(Path(tmp) / "scenario", args.demand_scale)
        out = Path(tmp) / "run"
        cmd = [sys.executable, "-c", "import sys, atd3_sumo.cli as c; sys.exit(c.main())",
               "run", str(scenario), "--duration", str(args.hours * 3600), "--no-progress",
               "--out", str(out)]
        env = {**os.environ, "PYTHONPATH": str(ROOT)}
        t0 = time.monotonic()
        proc = subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                text=True)
        samples = []
        while proc.poll() is None:
            if args.stop_after and time.monotonic() - t0 > args.stop_after:
                proc.send_signal(signal.SIGINT)
            rss = rss_mb(proc.pid)
            if rss is not None:
                samples.append((round(time.monotonic() - t0, 1), round(rss, 1)))
                print(f"sample wall {samples[-1][0]} s RSS {samples[-1][1]} MB", flush=True)
            time.sleep(args.every)
        stdout, stderr = proc.communicate()
        if proc.returncode not in (0, 130):  # 130: stopped by --stop-after
            raise SystemExit(f"run failed ({proc.returncode}): {stderr[-2000:]}")
        summary = json.loads((out / "summary.json").read_text())
        sizes = {p.name: p.stat().st_size for p in out.iterdir()}
    peak = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024.0
    n = len(samples)
    marks = {f"{q}%": samples[min(n - 1, n * q // 100)] for q in (10, 25, 50, 75, 100)} if n \
        else {}
    simulated_h = summary["completed_steps"] * 0.1 / 3600
    result = {"hours": args.hours, "simulated_hours": simulated_h,
              "interrupted": summary["interrupted"], "demand_scale": args.demand_scale,
              "peak_rss_mb": peak, "rss_at_wall_share": marks,
              "trace_rows": summary["trace_rows"], "vehicles": summary["vehicles"],
              "wall_s": summary["wall_time_s"], "output_bytes": sizes, "samples": samples}
    print(f"{simulated_h:.2f} of {args.hours:g} h at {args.demand_scale:g}x demand: "
          f"{summary['vehicles']} vehicles, "
          f"{summary['trace_rows']:,} trace rows, wall {summary['wall_time_s']:.0f} s, "
          f"peak RSS {peak:.0f} MB")
    print("RSS (wall s, MB) at 10/25/50/75/100 % of the run: "
          + ", ".join(f"{k} {v}" for k, v in marks.items()))
    if args.json:
        args.json.write_text(json.dumps(result, indent=1) + "\n")


if __name__ == "__main__":
    main()
