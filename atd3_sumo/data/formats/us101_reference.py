"""Loader for the ATD3 authors' reference files (xbfu/ATD3, train40): metres but MPH.

Layout: header ``a,b,c,d`` = follower position (m, front bumper), follower speed (mph),
leader position (m, front bumper), leader speed (mph); one row per 0.1 s, no time column
(t_s = row index × 0.1 s, from 0), no vehicle lengths (leader - follower position is
front-to-front spacing, so the gap subtracts ``LoadConfig.default_leader_length_m``), no
acceleration (``accel_source='forward_difference'``). The driver is the file
('US-101:<directory>:<file stem>'); a splice (train28.csv) becomes two segments of the
same driver, so the split never puts its halves on two sides.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from atd3_sumo.data.config import LoadConfig
from atd3_sumo.data.table import FORWARD_DIFFERENCE, IngestReport, read_source_csv, validate_pairs
from atd3_sumo.units import MPH_TO_MPS

SOURCE = "us101_atd3_reference"
SITE = "US-101"
COLUMNS = ("a", "b", "c", "d")


def load_us101_reference(
    path: Path, cfg: LoadConfig | None = None, report: IngestReport | None = None
) -> pd.DataFrame:
    """One reference file -> validated canonical SI pair table (mph -> m/s once here)."""
    cfg = cfg or LoadConfig()
    report = report if report is not None else IngestReport()
    path = Path(path)
    raw = read_source_csv(path, COLUMNS, COLUMNS)
    driver = f"{SITE}:{path.parent.name}:{path.stem}"
    length = cfg.default_leader_length_m
    table = pd.DataFrame(
        {
            "driver_id": driver,
            "source": SOURCE,
            "site": SITE,
            "pair_id": driver,
            "leader_id": "",
            "t_s": np.round(np.arange(len(raw)) * cfg.dt_s, 6),
            "speed_mps": raw["b"] * MPH_TO_MPS,
            "leader_speed_mps": raw["d"] * MPH_TO_MPS,
            "gap_m": raw["c"] - raw["a"] - length,
            "position_m": raw["a"].astype(float),
            "leader_position_m": raw["c"].astype(float),
            "leader_length_m": length,
            "accel_mps2": np.nan,
            "accel_source": FORWARD_DIFFERENCE,
            "file": str(path),
            "row": np.arange(1, len(raw) + 1),
        }
    )
    report.add(
        "note", str(path), f"no vehicle lengths: gap = spacing - default leader length {length} m"
    )
    return validate_pairs(table, cfg, report)
