"""Run outputs: attention traces, FCD, SSM conflicts (de-duplicated), collisions, and the
counts a run summary reports.

``traces.parquet`` has one row per learned vehicle per step. It joins with ``fcd.parquet``
(SUMO's FCD output, SUMO's own column names, written for the same instant the controller
reads) on trace ``(vehicle, time_s)`` = FCD ``(vehicle_id, timestep_time)``::

    trace.merge(fcd, left_on=["vehicle", "time_s"], right_on=["vehicle_id", "timestep_time"])

Columns (SI units in the names):

vehicle, time_s, edge, lane, position_m (on the lane), chainage_m (along the main line,
NaN off it), speed_mps, gap_m (bumper to bumper, NaN without leader), dv_mps (leader minus
follower), leader (its id; ``tls:<signal id>`` where a red or stoppable yellow signal's
stop line was the standing leader, :mod:`atd3_sumo.sumo.right_of_way`), accel_cmd_mps2
(the actor's command, NaN when SUMO drives), accel_applied_mps2 (after the fail-safes),
beta_1..beta_T (attention, oldest first), attention_entropy (nats), in_zone, in_ad,
glancing, control ('learned' or 'sumo'), reason ('' or the fail-safe intervention /
hand-over reason: :data:`INTERVENTION_REASONS`, :data:`HANDOVER_REASONS`).

Every table is written as the run goes (:class:`StreamedTable`: Parquet row groups, or CSV
blocks, every few hundred steps, with a fixed schema), so memory stays flat in run length.
"""

from __future__ import annotations

import io
import math
import xml.etree.ElementTree as ET
from collections import Counter
from pathlib import Path

import numpy as np
import pandas as pd

TRACE_COLUMNS = ("vehicle", "time_s", "edge", "lane", "position_m", "chainage_m", "speed_mps",
                 "gap_m", "dv_mps", "leader", "accel_cmd_mps2", "accel_applied_mps2")
TRACE_FLAGS = ("attention_entropy", "in_zone", "in_ad", "glancing", "control", "reason")
HANDOVER_REASONS = ("warmup", "no_leader", "lane_end", "right_of_way", "junction_foe",
                    "out_of_envelope", "invalid_action")
"""Reasons for which SUMO drives a learned vehicle for a step."""
INTERVENTION_REASONS = ("vehicle_limit", "speed_limit", "zone_limit", "safe_speed")
"""Reasons for which a fail-safe bounded a learned acceleration (atd3_sumo.sumo.failsafe)."""
SSAM_TTC_S = 1.5
"""FHWA SSAM (Gettman et al. 2008) conflict threshold: TTC <= 1.5 s."""
SSAM_PET_S = 5.0
"""FHWA SSAM conflict threshold: PET <= 5 s."""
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


class StreamedTable:
    """One output table written block by block with a fixed schema: a Parquet file (one
    row group per block) or a CSV file (header once). The file exists, with its schema,
    once :meth:`close` has run, even when no row was written. :meth:`snapshot` reads every
    row so far while writing goes on (the rows so far are finished as a part file, which
    :meth:`close` merges back)."""

    def __init__(self, path: Path, schema, csv: bool = False):
        self.path = Path(path)
        self.schema = schema
        self.csv = csv
        self.rows = 0
        self._writer = None
        self._parts: list[Path] = []

    def _open(self):
        if self.csv:
            import pyarrow.csv as pc

            return pc.CSVWriter(str(self.path), self.schema)
        import pyarrow as pa
        import pyarrow.parquet as pq

        # dictionary encoding pays for the repetitive strings only; tried on the float
        # columns it costs more than half of the write time
        strings = [f.name for f in self.schema
                   if pa.types.is_string(f.type) or pa.types.is_large_string(f.type)]
        return pq.ParquetWriter(str(self.path), self.schema, use_dictionary=strings)

    def write(self, table) -> None:
        """Append a pyarrow Table (cast to the schema; column order is the schema's)."""
        if self._writer is None:
            self._writer = self._open()
        if table.num_rows:
            self._writer.write_table(table.select(self.schema.names).cast(self.schema))
            self.rows += table.num_rows

    def _read(self, path: Path):
        import pyarrow.csv as pc
        import pyarrow.parquet as pq

        if self.csv:
            types = {f.name: f.type for f in self.schema}
            return pc.read_csv(str(path), convert_options=pc.ConvertOptions(
                column_types=types, strings_can_be_null=True)).cast(self.schema)
        return pq.read_table(str(path))

    def _end_part(self) -> None:
        """Finish the open file as the next part."""
        if self._writer not in (None, False):
            self._writer.close()
            part = self.path.with_name(f".{self.path.name}.part{len(self._parts)}")
            self.path.rename(part)
            self._parts.append(part)
            self._writer = None

    def snapshot(self):
        """Every row written so far, as a pyarrow Table; writing may go on."""
        import pyarrow as pa

        if self._writer is False:
            return self._read(self.path)
        self._end_part()
        return pa.concat_tables([self.schema.empty_table()]
                                + [self._read(p) for p in self._parts])

    def close(self) -> None:
        """Finish the file (idempotent)."""
        if self._parts:
            self._end_part()
            parts, self._parts = self._parts, []
            self._writer = self._open()
            for part in parts:
                if self.csv:
                    self._writer.write_table(self._read(part))
                else:
                    import pyarrow.parquet as pq

                    f = pq.ParquetFile(str(part))
                    for g in range(f.num_row_groups):
                        self._writer.write_table(f.read_row_group(g))
                part.unlink()
        if self._writer is None:
            self._writer = self._open()
        if self._writer is not False:
            self._writer.close()
            self._writer = False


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


class CsvToParquet:
    """Converts a CSV file that SUMO is still writing (``--fcd-output x.csv``) into a
    Parquet file as it grows: each :meth:`pump` reads the complete lines added since the
    last one and writes them as one row group. SUMO's own Parquet writer keeps the whole
    file in memory until the run ends; this keeps memory flat."""

    def __init__(self, source: Path, target: Path, schema, delimiter: str = ";",
                 transform=None):
        self.source = Path(source)
        self.table = StreamedTable(target, schema)
        self.delimiter = delimiter
        self.transform = transform or (lambda table: table)
        """pyarrow Table -> Table, applied to every block before it is written."""
        self._offset = 0
        self._header = b""

    def pump(self, final: bool = False) -> None:
        """Convert the complete lines written so far (``final``: everything, then close)."""
        import pyarrow.csv as pc

        if self.source.is_file():
            with self.source.open("rb") as f:
                f.seek(self._offset)
                chunk = f.read()
            if not final:
                chunk = chunk[: chunk.rfind(b"\n") + 1]
            self._offset += len(chunk)
            if not self._header:
                cut = chunk.find(b"\n") + 1
                self._header, chunk = chunk[:cut], chunk[cut:]
            if chunk.strip():
                types = {f.name: f.type for f in self.table.schema}
                self.table.write(self.transform(pc.read_csv(
                    io.BytesIO(self._header + chunk),
                    parse_options=pc.ParseOptions(delimiter=self.delimiter),
                    convert_options=pc.ConvertOptions(column_types=types,
                                                      strings_can_be_null=True))))
        if final:
            self.table.close()


def fcd_schema():
    """Schema of ``fcd.parquet``: the one SUMO 1.28 gives its own Parquet FCD output."""
    import pyarrow as pa

    f32, f64, s = pa.float32(), pa.float64(), pa.string()
    return pa.schema([("timestep_time", f64), ("vehicle_id", s), ("vehicle_x", f64),
                      ("vehicle_y", f64), ("vehicle_angle", f32), ("vehicle_type", s),
                      ("vehicle_speed", f32), ("vehicle_pos", f32), ("vehicle_lane", s),
                      ("vehicle_edge", s), ("vehicle_slope", f32)])


def fcd_rows(table):
    """SUMO's FCD CSV block as fcd.parquet keeps it: the rows SUMO writes for a time step
    with no vehicle are dropped, and ``vehicle_edge`` (which SUMO leaves empty for vehicles
    on lanes) is the edge of ``vehicle_lane``."""
    import pyarrow.compute as pc

    table = table.filter(pc.is_valid(table["vehicle_id"]))
    edge = pc.replace_substring_regex(table["vehicle_lane"], pattern=r"_[0-9]+$",
                                      replacement="")
    return table.set_column(table.schema.get_field_index("vehicle_edge"), "vehicle_edge",
                            pc.coalesce(table["vehicle_edge"], edge))


def event_starts(prev_ids, prev_flags, ids, flags) -> np.ndarray:
    """Which rows of a step start an *event*: a contiguous run of steps of one vehicle with
    the same non-empty flag (a reason string). ``ids`` (and ``prev_ids``, the previous
    step's) are in ascending order; a vehicle absent from the previous step, or there with
    another flag, starts a new event. Returns a bool mask over ``ids``."""
    ids, flags = np.asarray(ids), np.asarray(flags)
    started = flags != ""
    prev_ids = np.asarray(prev_ids)
    if not len(prev_ids) or not len(ids):
        return started
    at = np.minimum(np.searchsorted(prev_ids, ids), len(prev_ids) - 1)
    continued = (prev_ids[at] == ids) & (np.asarray(prev_flags)[at] == flags)
    return started & ~continued


class RunTally:
    """What a run summary counts, accumulated step by step (the trace itself is streamed
    to disk, not kept): vehicle-steps and events per reason, learned-control steps, the
    envelope test of every decision, hard braking of learned drivers."""

    def __init__(self):
        self.vehicle_steps = 0
        self.learned_control_steps = 0
        self.max_at_once = 0
        self.reason_steps: Counter = Counter()
        self.reason_events: Counter = Counter()
        self.decisions_tested = 0
        self.decisions_inside = 0
        self.hard_braking_steps = 0
        self.hard_braking_events = 0
        self._prev = (np.array([], str), np.array([], str), np.array([], str))

    def add(self, cols: dict) -> None:
        """Count one step's columns (controller order: ascending vehicle id)."""
        ids = np.asarray(cols["vehicle"], dtype=str)
        reason = np.asarray(cols["reason"], dtype=str)
        self.vehicle_steps += len(ids)
        self.max_at_once = max(self.max_at_once, len(ids))
        self.learned_control_steps += int(np.count_nonzero(cols["control"] == "learned"))
        prev_ids, prev_reason, prev_brake = self._prev
        self.reason_steps.update(reason[reason != ""].tolist())
        new = event_starts(prev_ids, prev_reason, ids, reason)
        self.reason_events.update(reason[new].tolist())
        env = np.asarray(cols.get("in_envelope", np.full(len(ids), -1)))
        self.decisions_tested += int(np.count_nonzero(env >= 0))
        self.decisions_inside += int(np.count_nonzero(env == 1))
        brake = np.where(np.asarray(cols.get("hard_braking", np.zeros(len(ids), bool))),
                         "hard_braking", "")
        self.hard_braking_steps += int(np.count_nonzero(brake != ""))
        self.hard_braking_events += int(np.count_nonzero(
            event_starts(prev_ids, prev_brake, ids, brake)))
        self._prev = (ids, reason, brake)

    def reasons(self) -> dict:
        """Handovers to SUMO and fail-safe interventions, as vehicle-steps and as events."""
        def pick(counter, names):
            return {r: int(counter.get(r, 0)) for r in names}

        return {
            "handovers_to_sumo_vehicle_steps": pick(self.reason_steps, HANDOVER_REASONS),
            "handovers_to_sumo_events": pick(self.reason_events, HANDOVER_REASONS),
            "interventions_vehicle_steps": pick(self.reason_steps, INTERVENTION_REASONS),
            "interventions_events": pick(self.reason_events, INTERVENTION_REASONS),
        }


def tally_trace(trace: pd.DataFrame) -> RunTally:
    """A :class:`RunTally` of a whole trace read back from disk (step by step, as a run
    counts it), e.g. to count events in a trace written by an earlier run."""
    tally = RunTally()
    for _, step in trace.sort_values(["time_s", "vehicle"]).groupby("time_s", sort=True):
        tally.add({c: step[c].to_numpy() for c in ("vehicle", "reason", "control")})
    return tally


def _value(el) -> float:
    if el is None or el.get("value") in (None, "NA"):
        return math.nan
    return float(el.get("value"))


SSM_CONFLICT_COLUMNS = ["begin_s", "end_s", "vehicle_a", "vehicle_b", "min_ttc_s",
                        "max_drac_mps2", "pet_s"]


def read_ssm_conflicts(path: Path) -> pd.DataFrame:
    """Conflicts of an SSM output, one row per conflict.

    Both vehicles of a conflict carry an SSM device and each logs it: records of the same
    (unordered) pair whose time intervals overlap are merged into one conflict, keeping the
    smallest TTC and PET and the largest DRAC.
    """
    cols = SSM_CONFLICT_COLUMNS
    if not Path(path).is_file():
        return pd.DataFrame(columns=cols)
    rows = []
    try:
        for _, el in ET.iterparse(path):
            if el.tag != "conflict":
                continue
            a, b = sorted((el.get("ego"), el.get("foe")))
            rows.append((float(el.get("begin")), float(el.get("end")), a, b,
                         _value(el.find("minTTC")), _value(el.find("maxDRAC")),
                         _value(el.find("PET"))))
            el.clear()
    except ET.ParseError:  # an interrupted run: SUMO did not close the file
        pass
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


def ssm_summary(conflicts: pd.DataFrame, ttc_threshold_s: float, drac_threshold_mps2: float,
                pet_threshold_s: float, pet_measured: bool = True) -> dict:
    """Headline safety measures of a run, each named for what it counts.

    SUMO logs a conflict (one record, de-duplicated across the two vehicles) while any
    measure crosses its threshold (the run's SSMConfig, passed here): TTC below
    ``ttc_threshold_s``, DRAC above ``drac_threshold_mps2``, or PET below
    ``pet_threshold_s``. ``conflicts_logged`` counts every record; ``conflicts_by_ttc``,
    ``..._by_drac`` and ``..._by_pet`` those in which that measure crossed its threshold (a
    conflict can count under several). ``ssam`` applies the FHWA SSAM thresholds
    (TTC <= 1.5 s, PET <= 5 s) to the logged records; a PET above ``pet_threshold_s`` is
    never logged, so the SSAM PET count is null unless ``pet_threshold_s`` >= 5 s.
    ``pet_measured`` False (conflicts of leader pairs): both PET counts are null.
    """
    ttc, drac, pet = (conflicts[c].astype(float) for c in ("min_ttc_s", "max_drac_mps2",
                                                           "pet_s"))
    return {
        "thresholds": {"ttc_s": ttc_threshold_s, "drac_mps2": drac_threshold_mps2,
                       "pet_s": pet_threshold_s},
        "conflicts_logged": int(len(conflicts)),
        "conflicts_by_ttc": int((ttc < ttc_threshold_s).sum()),
        "conflicts_by_drac": int((drac > drac_threshold_mps2).sum()),
        "conflicts_by_pet": int((pet < pet_threshold_s).sum()) if pet_measured else None,
        "min_ttc_s": float(ttc.min()) if ttc.notna().any() else None,
        "ssam": {
            "ttc_at_most_1.5s_conflicts": int((ttc <= SSAM_TTC_S).sum()),
            "pet_at_most_5s_conflicts": (int((pet <= SSAM_PET_S).sum())
                                         if pet_measured and pet_threshold_s >= SSAM_PET_S
                                         else None),
        },
    }


COLLISION_COLUMNS = ("time_s", "collider", "victim", "collider_type", "victim_type",
                     "collider_speed_mps", "victim_speed_mps", "type", "lane", "position_m")


def collision_record(c, time_s: float) -> dict:
    """One libsumo Collision as a plain dict with :data:`COLLISION_COLUMNS`."""
    values = (round(time_s, 6), c.collider, c.victim, c.colliderType, c.victimType,
              c.colliderSpeed, c.victimSpeed, c.type, c.lane, c.pos)
    return dict(zip(COLLISION_COLUMNS, values, strict=True))


def emergency_braking_warnings(log_path: Path) -> int:
    """SUMO's 'performs emergency braking' warnings in its message log (SUMO-driven
    vehicles braking beyond their vType's decel)."""
    if not Path(log_path).is_file():
        return 0
    with Path(log_path).open(errors="replace") as f:
        return sum("emergency braking" in line for line in f)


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
