"""Share of a run's learned decisions that lie inside the policy's training envelope.

Reads a run folder's ``traces.parquet`` (or ``traces.csv``) and tests the observation of
every learned decision (speed_mps, dv_mps, gap_m) with ``TrainingEnvelope.contains``. A
decision is a row the learned driver controlled (``control == "learned"``) or one the
controller handed to SUMO because it was outside the envelope (``reason ==
"out_of_envelope"``), so the share means the same whether the controller hands those
steps over or keeps them. Also breaks the outside rows down by feature and gives the
learned drivers' collisions from ``summary.json``.

    .venv/bin/python benchmarks/envelope_share.py RUN_DIR [--policy P]

The policy defaults to the shipped one (its envelope is what the share is measured against).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import pandas as pd

from atd3_sumo.envelope import TrainingEnvelope
from atd3_sumo.observation import FEATURES

SHIPPED = Path(__file__).resolve().parents[1] / "policies" / "atd3_ngsim.pt"
OUT_OF_ENVELOPE = "out_of_envelope"
"""The controller's hand-over reason for a decision outside the envelope."""


def learned_decisions(trace: pd.DataFrame) -> pd.DataFrame:
    """The rows where a learned driver decided, or would have but for the envelope."""
    return trace[(trace["control"] == "learned") | (trace["reason"] == OUT_OF_ENVELOPE)]


def envelope_share(trace: pd.DataFrame, envelope: TrainingEnvelope) -> dict:
    """Inside share of a trace's learned decisions, and per feature the share below and
    above the envelope's bounds (NaN share when there is no decision)."""
    rows = learned_decisions(trace)
    obs = rows[list(FEATURES)].to_numpy(dtype=np.float64)
    n = len(obs)
    out = {"decisions": n,
           "inside_share": float(envelope.contains(obs).mean()) if n else float("nan")}
    for j, name in enumerate(FEATURES):
        out[f"{name}_below"] = float((obs[:, j] < envelope.low[j]).mean()) if n else float("nan")
        out[f"{name}_above"] = float((obs[:, j] > envelope.high[j]).mean()) if n else float("nan")
    return out


def read_trace(run_dir: Path) -> pd.DataFrame:
    """A run folder's trace, Parquet or CSV."""
    for name, reader in (("traces.parquet", pd.read_parquet), ("traces.csv", pd.read_csv)):
        if (run_dir / name).is_file():
            return reader(run_dir / name)
    raise FileNotFoundError(f"{run_dir} holds no traces.parquet or traces.csv")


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
