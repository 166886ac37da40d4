"""Attention traces: their schema, and the writer that streams them to disk.

``traces.parquet`` has one row per learned vehicle per step. It joins with ``fcd.parquet``
(SUMO's FCD output, SUMO's own column names, written for the same instant the controller
reads) on trace ``(vehicle, time_s)`` = FCD ``(vehicle_id, timestep_time)``::

    trace.merge(fcd, left_on=["vehicle", "time_s"], right_on=["vehicle_id", "timestep_time"])

Columns (SI units in the names):

vehicle, time_s, edge, lane, position_m (on the lane), chainage_m (along the main line,
NaN off it), speed_mps, gap_m (bumper to bumper, NaN without leader), dv_mps (leader minus
follower), leader (its id; ``tls:<signal id>`` where a red or stoppable yellow signal's
stop line was the standing leader, :mod:`atd3_sumo.sumo.control.right_of_way`), accel_cmd_mps2
(the actor's command, NaN when SUMO drives), accel_applied_mps2 (after the fail-safes),
beta_1..beta_T (attention, oldest first: the actor's weights on its encoded
observations, not the action's measured sensitivity to them; how far they agree is
what ``atd3-sumo attention`` reports, :mod:`atd3_sumo.evaluation.attention_faithfulness`),
attention_entropy (nats), in_zone, in_ad,
glancing, control ('learned' or 'sumo'), reason ('' or the fail-safe intervention /
hand-over reason: :data:`INTERVENTION_REASONS`, :data:`HANDOVER_REASONS`).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from atd3_sumo.sumo.outputs.tables import StreamedTable

TRACE_COLUMNS = ("vehicle", "time_s", "edge", "lane", "position_m", "chainage_m", "speed_mps",
                 "gap_m", "dv_mps", "leader", "accel_cmd_mps2", "accel_applied_mps2")
TRACE_FLAGS = ("attention_entropy", "in_zone", "in_ad", "glancing", "control", "reason")
HANDOVER_REASONS = ("warmup", "no_leader", "lane_end", "right_of_way", "junction_foe",
                    "out_of_envelope", "uncertain", "invalid_action", "too_close")
"""Reasons for which SUMO drives a learned vehicle for a step."""
INTERVENTION_REASONS = ("vehicle_limit", "speed_limit", "zone_limit", "safe_speed",
                        "collision_gap")
"""Reasons for which a fail-safe bounded a learned acceleration
(atd3_sumo.sumo.control.failsafe)."""
_STRING_COLUMNS = {"vehicle", "edge", "lane", "leader", "control", "reason"}
_BOOL_COLUMNS = {"in_zone", "in_ad", "glancing"}


def trace_columns(history_steps: int) -> list[str]:
    """Column names of a trace, in order."""
    return [*TRACE_COLUMNS, *(f"beta_{j}" for j in range(1, history_steps + 1)), *TRACE_FLAGS]


def trace_schema(history_steps: int):
    """The fixed Arrow schema of a trace: strings, float64 quantities, bool flags."""
    import pyarrow as pa

    def kind(name):
        if name in _STRING_COLUMNS:
            return pa.large_string()
        return pa.bool_() if name in _BOOL_COLUMNS else pa.float64()

    return pa.schema([(c, kind(c)) for c in trace_columns(history_steps)])


class TraceWriter:
    """Streams the controller's per-step columns into ``traces.parquet`` (or ``.csv``),
    one block every ``block_steps`` steps."""

    def __init__(self, stem: Path, history_steps: int, csv: bool = False,
                 block_steps: int = 200):
        self.T = history_steps
        self.table = StreamedTable(stem.with_suffix(".csv" if csv else ".parquet"),
                                   trace_schema(history_steps), csv)
        self.block_steps = int(block_steps)
        self._steps: list[dict] = []

    @property
    def path(self) -> Path:
        """The trace file."""
        return self.table.path

    def append(self, cols: dict) -> None:
        """Add one step's columns (as returned by the controller)."""
        if len(cols["vehicle"]):
            self._steps.append(cols)
        if len(self._steps) >= self.block_steps:
            self.flush()

    def flush(self) -> None:
        """Write the buffered steps as one block."""
        import pyarrow as pa

        if not self._steps:
            return
        out = {name: np.concatenate([np.asarray(s[name]) for s in self._steps])
               for name in (*TRACE_COLUMNS, *TRACE_FLAGS)}
        beta = np.concatenate([s["beta"] for s in self._steps])
        for j in range(self.T):
            out[f"beta_{j + 1}"] = beta[:, j]
        self._steps = []
        self.table.write(pa.table({c: pa.array(out[c], type=self.table.schema.field(c).type)
                                   for c in self.table.schema.names}))

    def snapshot(self):
        """Every row so far, as a pandas DataFrame; writing goes on."""
        self.flush()
        return self.table.snapshot().to_pandas()

    def close(self) -> None:
        """Write what is buffered and finish the file."""
        self.flush()
        self.table.close()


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
