"""Share of a run's learned decisions that lie inside the policy's training envelope.

Reads a run folder's ``traces.parquet`` (or ``traces.csv``) and prints
``atd3_sumo.evaluation.envelope_share`` of its learned decisions (speed_mps, dv_mps, gap_m
tested with ``TrainingEnvelope.contains``), the outside rows broken down by feature, and
the learned drivers' collisions from ``summary.json``.

    .venv/bin/python benchmarks/envelope_share.py RUN_DIR [--policy P]

The policy defaults to the shipped one (its envelope is what the share is measured against).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from atd3_sumo.evaluation.envelope_share import envelope_share, read_trace
from atd3_sumo.shipped import POLICY_PATH

SHIPPED = POLICY_PATH


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("run_dir", type=Path, help="output folder of `atd3-sumo run` or `demo`")
    ap.add_argument("--policy", type=Path, default=SHIPPED,
                    help="policy whose envelope is used (default: the shipped one)")
    args = ap.parse_args(argv)
    from atd3_sumo.policy_file import load_policy

    envelope = load_policy(args.policy).envelope
    result = envelope_share(read_trace(args.run_dir), envelope)
    summary_path = args.run_dir / "summary.json"
    if summary_path.is_file():
        summary = json.loads(summary_path.read_text())
        result |= {k: summary.get(k) for k in ("scenario", "duration_s", "learned_vehicles",
                                               "collisions", "collisions_involving_learned")}
    print(f"envelope ({args.policy.name}):\n{envelope.describe()}")
    print(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
