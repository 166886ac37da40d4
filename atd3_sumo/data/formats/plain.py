"""Loader for the plain leader-follower format: a user's own trajectories, SI, 0.1 s.

Layout (docs/data_formats.md): a CSV (or ``.csv.gz``) with a header and one row per 0.1 s
step of a follower behind its leader. Required columns: ``driver`` (who drives the
follower, any text), ``t_s`` (s), ``follower_speed_mps``, ``leader_speed_mps`` (m/s),
``gap_m`` (bumper to bumper, m). Optional: ``site`` (default: the name of the file's
folder), ``leader`` (leader id: a change starts a new pair), ``follower_accel_mps2``
(recorded; default: forward differences of the speed), ``follower_position_m`` and
``leader_position_m`` (front bumpers along the road, both or neither; then the gap must be
leader_position - follower_position - leader_length), ``leader_length_m`` (default
``LoadConfig.default_leader_length_m``). Units are named in the columns and never
converted: a column in another unit is refused, naming the SI name it should have.

Without positions, the follower's is the trapezoid integral of its speed and the leader's
the follower's + gap + leader length, so validation's check of leader speed against
Δposition/Δt tests that the gap changes as the speeds say. A driver is '<site>:<driver>':
the same ``driver`` value in two files of one site is one person, kept on one side of the
split. Rows of a pair must be in time order (they may interleave with other pairs').
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from atd3_sumo.data.config import LoadConfig
from atd3_sumo.data.table import (
    FORWARD_DIFFERENCE,
    RECORDED,
    DataValidationError,
    IngestReport,
    check_numeric_columns,
    file_stem,
    read_csv_table,
    validate_pairs,
)

SOURCE = "plain"
REQUIRED = ("driver", "t_s", "follower_speed_mps", "leader_speed_mps", "gap_m")
POSITIONS = ("follower_position_m", "leader_position_m")
NUMERIC = (*REQUIRED[1:], "follower_accel_mps2", *POSITIONS, "leader_length_m")
DOC = "docs/data_formats.md"
"""Where the format is described, for error messages."""


def is_plain_header(header: set[str]) -> bool:
    """A header of this format: a ``driver`` column and a follower speed (in any unit, so
    that a wrong one is named by the loader rather than the file skipped)."""
    return "driver" in header and any(c.startswith("follower_speed") for c in header)


def _require_si_columns(columns: list[str], path: Path) -> None:
    """Raise naming every missing required column, and any column that holds it in
    another unit (``gap_ft`` for ``gap_m``)."""
    missing = [c for c in REQUIRED if c not in columns]
    if not missing:
        return
    other_units = [
        f"{c!r} is not SI: convert it to {need!r}"
        for need in missing
        for c in columns
        if "_" in need and c.startswith(need.rsplit("_", 1)[0] + "_")
    ]
    raise DataValidationError(
        f"{path}: missing column(s) {missing} of the plain leader-follower format ({DOC}: "
        f"{', '.join(REQUIRED)}; SI units, named in the column)"
        + "".join(f"; {h}" for h in other_units) + f"; found {columns}"
    )


def load_plain(
    path: Path, cfg: LoadConfig | None = None, report: IngestReport | None = None
) -> pd.DataFrame:
    """One plain-format file -> validated canonical SI pair table (nothing to convert)."""
    cfg = cfg or LoadConfig()
    report = report if report is not None else IngestReport()
    path = Path(path)
    raw = read_csv_table(path, dtype=str)  # numbers are checked column by column below
    raw.columns = [str(c).strip() for c in raw.columns]
    _require_si_columns(list(raw.columns), path)
    raw = check_numeric_columns(raw, path, REQUIRED, NUMERIC)
    blank = raw["driver"].isna()
    if blank.any():
        raise DataValidationError(f"{path}, row {int(np.argmax(blank)) + 1}, column 'driver': "
                                  "empty (every row needs its driver)")
    given = [c for c in POSITIONS if c in raw]
    if len(given) == 1:
        raise DataValidationError(f"{path}: {given[0]!r} without its partner: give both of "
                                  f"{list(POSITIONS)} or neither")
    site = raw["site"].fillna(path.parent.name) if "site" in raw else path.parent.name
    leader = raw["leader"].fillna("") if "leader" in raw else ""
    length = raw["leader_length_m"] if "leader_length_m" in raw else cfg.default_leader_length_m
    driver = site + ":" + raw["driver"].str.strip()
    pair_id = driver + "->" + leader + "@" + file_stem(path)
    if given:
        position, leader_position = raw[POSITIONS[0]], raw[POSITIONS[1]]
    else:
        v, t = raw["follower_speed_mps"], raw["t_s"]
        by_pair = pair_id.to_numpy()
        step = 0.5 * (v + v.groupby(by_pair).shift()) * t.groupby(by_pair).diff()
        position = step.fillna(0.0).groupby(by_pair).cumsum()
        leader_position = position + raw["gap_m"] + length
        report.add("note", str(path), "no positions: follower position = integral of its speed, "
                   "leader position = follower position + gap + leader length")
    if "leader_length_m" not in raw:
        report.add("note", str(path), f"no leader_length_m: default leader length "
                   f"{cfg.default_leader_length_m} m")
    recorded = "follower_accel_mps2" in raw
    table = pd.DataFrame(
        {
            "driver_id": driver,
            "source": SOURCE,
            "site": site,
            "pair_id": pair_id,
            "leader_id": leader,
            "t_s": raw["t_s"],
            "speed_mps": raw["follower_speed_mps"],
            "leader_speed_mps": raw["leader_speed_mps"],
            "gap_m": raw["gap_m"],
            "position_m": position,
            "leader_position_m": leader_position,
            "leader_length_m": length,
            "accel_mps2": raw["follower_accel_mps2"] if recorded else np.nan,
            "accel_source": RECORDED if recorded else FORWARD_DIFFERENCE,
            "file": str(path),
            "row": np.arange(1, len(raw) + 1),
        }
    )
    return validate_pairs(table, cfg, report)
