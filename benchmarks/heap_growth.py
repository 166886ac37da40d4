"""What the resident memory of a long learned run consists of, sampled from inside it.

Runs the shipped highway (flows scaled by ``--demand-scale``, conflicts from leader pairs,
so SUMO's SSM device holds nothing) in this process and, every ``--every`` seconds of wall
time, prints the resident memory beside glibc's own account of its heap (``mallinfo2``:
the live part, which SUMO and Python share, and the freed part it keeps) and pyarrow's live
allocations. ``--trim`` calls ``malloc_trim(0)`` after every sample, to see how much of the
kept part can be given back. Linux with glibc only.

    .venv/bin/python benchmarks/heap_growth.py --hours 1 --demand-scale 1.2 [--trim]
"""

from __future__ import annotations

import argparse
import ctypes
import json
import tempfile
import threading
import time
from pathlib import Path

from sumo_memory import rss_mb, scaled_highway  # the sibling script (benchmarks/ is on sys.path)


class _MallInfo2(ctypes.Structure):
    _fields_ = [(name, ctypes.c_size_t) for name in (
        "arena", "ordblks", "smblks", "hblks", "hblkhd", "usmblks", "fsmblks", "uordblks",
        "fordblks", "keepcost")]


def sample(libc, t0: float) -> dict:
    """Resident memory and glibc's heap account now, MB."""
    import os

    import pyarrow as pa

    info = libc.mallinfo2()
    mb = 2.0**20
    return {"wall_s": round(time.perf_counter() - t0), "rss_mb": round(rss_mb(os.getpid())[0]),
            "heap_live_mb": round(info.uordblks / mb), "heap_free_kept_mb":
            round(info.fordblks / mb), "mmapped_mb": round(info.hblkhd / mb),
            "arrow_live_mb": round(pa.total_allocated_bytes() / mb)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--hours", type=float, default=1.0)
    ap.add_argument("--demand-scale", type=float, default=1.2)
    ap.add_argument("--every", type=float, default=30.0, help="sampling period, wall s")
    ap.add_argument("--trim", action="store_true", help="malloc_trim(0) after every sample")
    args = ap.parse_args()
    from atd3_sumo.policy_file import load_policy
    from atd3_sumo.shipped import POLICY_PATH
    from atd3_sumo.sumo.run.runner import RunConfig, SSMConfig, run_scenario
    from atd3_sumo.sumo.scenario.description import load_scenario

    libc = ctypes.CDLL("libc.so.6")
    libc.mallinfo2.restype = _MallInfo2
    done = threading.Event()
    t0 = time.perf_counter()

    def sampler():
        while not done.wait(args.every):
            print(json.dumps(sample(libc, t0)), flush=True)
            if args.trim:
                libc.malloc_trim(0)

    threading.Thread(target=sampler, daemon=True).start()
    with tempfile.TemporaryDirectory() as tmp:
        scenario = load_scenario(scaled_highway(Path(tmp) / "scenario", args.demand_scale))
        run_scenario(scenario, load_policy(POLICY_PATH), Path(tmp) / "run",
                     RunConfig(seed=0, duration_s=args.hours * 3600, progress=False,
                               ssm=SSMConfig(engine="following")))
        done.set()
        print(json.dumps(sample(libc, t0)), flush=True)


if __name__ == "__main__":
    main()
