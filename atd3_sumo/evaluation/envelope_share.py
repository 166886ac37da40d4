"""Share of a run's learned decisions that lie inside the policy's training envelope.

A decision is a trace row the learned driver controlled (``control == "learned"``) or one
the controller handed to SUMO for the envelope: outside the box (``reason ==
"out_of_envelope"``) or with an ensemble's members in disagreement (``"uncertain"``). So
the share means the same whether the controller hands those steps over or keeps them,
under every envelope rule. ``benchmarks/envelope_share.py`` prints it for a run folder.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from atd3_sumo.envelope import TrainingEnvelope
from atd3_sumo.observation import FEATURES

ENVELOPE_REASONS = ("out_of_envelope", "uncertain")
"""The controller's hand-over reasons for a decision outside the envelope."""


def learned_decisions(trace: pd.DataFrame) -> pd.DataFrame:
    """The rows where a learned driver decided, or would have but for the envelope."""
    return trace[(trace["control"] == "learned") | trace["reason"].isin(ENVELOPE_REASONS)]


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
