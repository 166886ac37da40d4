"""Run outputs: attention traces, SSM conflicts (de-duplicated), collisions.

``traces.parquet`` has one row per learned vehicle per step; ``(vehicle, time_s)`` joins
with SUMO's FCD output (``timestep_time``, ``vehicle_id``), which is written for the same
instant the controller reads. Columns (SI units in the names):

vehicle, time_s, edge, lane, position_m (on the lane), chainage_m (along the main line,
NaN off it), speed_mps, gap_m (bumper to bumper, NaN without leader), dv_mps (leader minus
follower), leader, accel_cmd_mps2 (the actor's command, NaN when SUMO drives),
accel_applied_mps2 (after the fail-safes), beta_1..beta_T (attention, oldest first),
attention_entropy (nats), in_zone, in_ad, glancing, control ('learned' or 'sumo'),
reason ('' or the fail-safe / hand-over reason).
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pandas as pd

TRACE_COLUMNS = ("vehicle", "time_s", "edge", "lane", "position_m", "chainage_m", "speed_mps",
                 "gap_m", "dv_mps", "leader", "accel_cmd_mps2", "accel_applied_mps2")
TRACE_FLAGS = ("attention_entropy", "in_zone", "in_ad", "glancing", "control", "reason")
HANDOVER_REASONS = ("warmup", "no_leader", "lane_end")
"""Reasons for which SUMO drives a learned vehicle."""
DRAC_THRESHOLD_MPS2 = 3.0
"""A conflict whose DRAC exceeds this is counted as serious (SUMO's default threshold)."""


def trace_columns(history_steps: int) -> list[str]:
    """Column names of a trace, in order."""
    return [*TRACE_COLUMNS, *(f"beta_{j}" for j in range(1, history_steps + 1)), *TRACE_FLAGS]


class TraceRecorder:
    """Collects the controller's per-step columns."""

    def __init__(self, history_steps: int):
        self.T = history_steps
        self._steps: list[dict] = []

    def append(self, cols: dict) -> None:
        """Add one step's columns (as returned by the controller)."""
        if len(cols["vehicle"]):
            self._steps.append(cols)

    def frame(self) -> pd.DataFrame:
        """All rows, in step then vehicle order."""
        if not self._steps:
            return pd.DataFrame({c: pd.Series(dtype=float) for c in trace_columns(self.T)})
        out = {}
        for name in (*TRACE_COLUMNS, *TRACE_FLAGS):
            out[name] = np.concatenate([np.asarray(s[name]) for s in self._steps])
        beta = np.concatenate([s["beta"] for s in self._steps])
        for j in range(self.T):
            out[f"beta_{j + 1}"] = beta[:, j]
        return pd.DataFrame(out)[trace_columns(self.T)]


def write_table(df: pd.DataFrame, stem: Path, csv: bool) -> Path:
    """Write ``stem.parquet`` (or ``stem.csv``); returns the path."""
    path = stem.with_suffix(".csv" if csv else ".parquet")
    if csv:
        df.to_csv(path, index=False)
    else:
        df.to_parquet(path, index=False)
    return path


def _value(el) -> float:
    if el is None or el.get("value") in (None, "NA"):
        return math.nan
    return float(el.get("value"))


def read_ssm_conflicts(path: Path) -> pd.DataFrame:
    """Conflicts of an SSM output, one row per conflict.

    Both vehicles of a conflict carry an SSM device and each logs it: records of the same
    (unordered) pair whose time intervals overlap are merged into one conflict, keeping the
    smallest TTC and PET and the largest DRAC.
    """
    cols = ["begin_s", "end_s", "vehicle_a", "vehicle_b", "min_ttc_s", "max_drac_mps2", "pet_s"]
    if not Path(path).is_file():
        return pd.DataFrame(columns=cols)
    rows = []
    for _, el in ET.iterparse(path):
        if el.tag != "conflict":
            continue
        a, b = sorted((el.get("ego"), el.get("foe")))
        rows.append((float(el.get("begin")), float(el.get("end")), a, b,
                     _value(el.find("minTTC")), _value(el.find("maxDRAC")),
                     _value(el.find("PET"))))
        el.clear()
    merged = []
    for _, group in pd.DataFrame(rows, columns=cols).groupby(["vehicle_a", "vehicle_b"]):
        group = group.sort_values("begin_s")
        current = None
        for r in group.itertuples(index=False):
            if current is not None and r.begin_s <= current["end_s"]:
                current["end_s"] = max(current["end_s"], r.end_s)
                current["min_ttc_s"] = np.fmin(current["min_ttc_s"], r.min_ttc_s)
                current["max_drac_mps2"] = np.fmax(current["max_drac_mps2"], r.max_drac_mps2)
                current["pet_s"] = np.fmin(current["pet_s"], r.pet_s)
            else:
                current = r._asdict()
                merged.append(current)
    return pd.DataFrame(merged, columns=cols)


def ssm_summary(conflicts: pd.DataFrame) -> dict:
    """Headline safety measures of a run."""
    ttc = conflicts["min_ttc_s"].dropna()
    return {
        "conflicts": int(len(conflicts)),
        "min_ttc_s": float(ttc.min()) if len(ttc) else None,
        "ttc_conflicts": int(len(ttc)),
        "drac_over_3_conflicts": int((conflicts["max_drac_mps2"] > DRAC_THRESHOLD_MPS2).sum()),
    }


COLLISION_COLUMNS = ("time_s", "collider", "victim", "collider_type", "victim_type",
                     "collider_speed_mps", "victim_speed_mps", "type", "lane", "position_m")


def collision_record(c, time_s: float) -> dict:
    """One libsumo Collision as a plain dict with :data:`COLLISION_COLUMNS`."""
    values = (round(time_s, 6), c.collider, c.victim, c.colliderType, c.victimType,
              c.colliderSpeed, c.victimSpeed, c.type, c.lane, c.pos)
    return dict(zip(COLLISION_COLUMNS, values, strict=True))


def attention_at(trace: pd.DataFrame, lo_m: float, hi_m: float, history_steps: int) -> dict:
    """Mean attention entropy and mass on the last 3 steps of learned decisions made with
    chainage in [lo_m, hi_m)."""
    rows = trace[(trace["control"] == "learned") & (trace["chainage_m"] >= lo_m)
                 & (trace["chainage_m"] < hi_m)]
    last3 = [f"beta_{j}" for j in range(max(history_steps - 2, 1), history_steps + 1)]
    if rows.empty:
        return {"decisions": 0, "mean_entropy": None, "mean_last3_mass": None}
    return {"decisions": int(len(rows)),
            "mean_entropy": float(rows["attention_entropy"].mean()),
            "mean_last3_mass": float(rows[last3].sum(axis=1).mean())}
