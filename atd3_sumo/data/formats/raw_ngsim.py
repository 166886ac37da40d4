"""Loader for raw NGSIM trajectory rows, and car-following pair extraction.

Raw layout (US DOT NGSIM): one row per vehicle and 0.1 s frame, ``Vehicle_ID``,
``Frame_ID``, ``Local_Y`` (ft, front bumper along the road), ``v_Vel`` (ft/s), ``v_Acc``
(ft/s²), ``Lane_ID``, ``Preceding`` (leader's Vehicle_ID, 0 = none), and in the full layout
also ``Local_X`` (ft, lateral), ``v_Length`` (ft), ``Location`` and others. CSV files with a
header and the original header-less, whitespace-separated 18-column ``.txt`` files both work.
Rows may come in any order (they are identified by vehicle and frame); t_s = Frame_ID × 0.1 s.

Pairs follow the paper's four criteria, applied to every frame: (1) the same leader
throughout (a change of ``Preceding`` ends the pair), (2) gap < ``max_gap_m``,
(3) lateral offset < ``max_lateral_offset_m`` from ``Local_X`` -- where Local_X is absent,
the same ``Lane_ID`` instead, (4) at least ``min_pair_duration_s`` of consecutive frames.
The gap subtracts the leader's ``v_Length``, or ``default_leader_length_m`` where absent.
Which criterion and length were used is written to the report.

Drivers are 'site:period:Vehicle_ID' with the period taken from the file name (e.g.
'0400-0415'), else the file stem: a re-extraction of a period that another source also
covers (Coifman & Li's I-80 16:00-16:15) numbers its vehicles differently, so the same
physical driver can carry two ids across sources.
"""

from __future__ import annotations

import math
import re
from pathlib import Path

import numpy as np
import pandas as pd

from atd3_sumo.data.config import LoadConfig
from atd3_sumo.data.table import (
    FORWARD_DIFFERENCE,
    RECORDED,
    IngestReport,
    check_numeric_columns,
    open_text,
    read_csv_table,
    require_columns,
    validate_pairs,
)
from atd3_sumo.units import FT_TO_M

SOURCE = "ngsim_raw"
REQUIRED = ("Vehicle_ID", "Frame_ID", "Local_Y", "v_Vel", "Lane_ID", "Preceding")
KEYS = ("Vehicle_ID", "Frame_ID", "Lane_ID", "Preceding")
"""Identity and frame columns: a missing one could not be blamed on a pair later."""
NUMERIC = (*REQUIRED, "Local_X", "v_Length", "v_Acc")
"""Columns the loader computes with."""
FULL_LAYOUT = (
    "Vehicle_ID",
    "Frame_ID",
    "Total_Frames",
    "Global_Time",
    "Local_X",
    "Local_Y",
    "Global_X",
    "Global_Y",
    "v_Length",
    "v_Width",
    "v_Class",
    "v_Vel",
    "v_Acc",
    "Lane_ID",
    "Preceding",
    "Following",
    "Space_Headway",
    "Time_Headway",
)
"""Column order of the original header-less NGSIM .txt trajectory files."""
SITE_NAMES = {
    "i80": "I-80",
    "us101": "US-101",
    "lankershim": "Lankershim",
    "peachtree": "Peachtree",
}
_KNOWN = {c.lower(): c for c in (*FULL_LAYOUT, "Location")}


def read_raw_ngsim(path: Path) -> pd.DataFrame:
    """Read a raw NGSIM file (CSV with header, or header-less whitespace .txt); the columns
    it uses are numbers, or DataValidationError names the file, row and column."""
    path = Path(path)
    with open_text(path) as f:  # a binary file is named by the reader below
        first = f.readline()
    if first[:1].isdigit():
        fields = first.split()
        if len(fields) != len(FULL_LAYOUT):
            require_columns([], REQUIRED, f"{path} (header-less, {len(fields)} fields)")
        raw = read_csv_table(path, sep=r"\s+", header=None, names=list(FULL_LAYOUT))
    else:
        raw = read_csv_table(path, low_memory=False)
        # Releases differ in capitalisation only; keep the official spelling.
        raw = raw.rename(columns={c: _KNOWN.get(c.lower(), c) for c in raw.columns})
    return check_numeric_columns(raw, path, REQUIRED, NUMERIC, KEYS)


def _site_and_period(path: Path, location: str | None) -> tuple[str, str]:
    """Site from the Location column or the file name; period from the file name."""
    key = re.sub(r"[^a-z0-9]", "", (location or path.stem).lower())
    site = next((name for k, name in SITE_NAMES.items() if k in key), "unknown")
    m = re.search(r"(\d{4})[-_](\d{4})", path.stem)
    return site, f"{m.group(1)}-{m.group(2)}" if m else path.stem


def load_raw_ngsim(
    path: Path, cfg: LoadConfig | None = None, report: IngestReport | None = None
) -> pd.DataFrame:
    """Raw NGSIM rows -> car-following pairs -> validated canonical SI pair table."""
    cfg = cfg or LoadConfig()
    report = report if report is not None else IngestReport()
    path = Path(path)
    raw = read_raw_ngsim(path)
    raw["row"] = np.arange(1, len(raw) + 1)
    has_x, has_len = "Local_X" in raw, "v_Length" in raw
    lateral = (
        f"lateral criterion: |Local_X offset| < {cfg.max_lateral_offset_m} m"
        if has_x
        else "no Local_X: lateral criterion is same Lane_ID"
    )
    report.add("note", str(path), lateral)
    if not has_len:
        report.add(
            "note", str(path), f"no v_Length: default leader length {cfg.default_leader_length_m} m"
        )
    groups = raw.groupby("Location", sort=True) if "Location" in raw else [(None, raw)]
    tables = [
        _extract_pairs(part, path, location, has_x, has_len, cfg, report)
        for location, part in groups
    ]
    return validate_pairs(pd.concat(tables, ignore_index=True), cfg, report)


def _extract_pairs(
    raw: pd.DataFrame,
    path: Path,
    location: str | None,
    has_x: bool,
    has_len: bool,
    cfg: LoadConfig,
    report: IngestReport,
) -> pd.DataFrame:
    """Pairs of one site, as an unvalidated canonical table."""
    site, period = _site_and_period(path, location)
    raw = raw.sort_values(["Vehicle_ID", "Frame_ID"], kind="stable")
    lead_cols = ["Vehicle_ID", "Frame_ID", "Local_Y", "v_Vel"] + ["Local_X"] * has_x
    lead_cols += ["v_Length"] * has_len
    leaders = raw[lead_cols].rename(columns=lambda c: "L_" + c)
    m = raw.merge(
        leaders,
        how="left",
        left_on=["Preceding", "Frame_ID"],
        right_on=["L_Vehicle_ID", "L_Frame_ID"],
    )
    # Duplicated frames stay in (validation names them); only real gaps end a run.
    length_m = m["L_v_Length"] * FT_TO_M if has_len else cfg.default_leader_length_m
    gap_m = (m["L_Local_Y"] - m["Local_Y"]) * FT_TO_M - length_m
    if has_x:
        lateral_ok = (m["L_Local_X"] - m["Local_X"]).abs() * FT_TO_M < cfg.max_lateral_offset_m
    else:
        lane_of = raw.set_index(["Vehicle_ID", "Frame_ID"])["Lane_ID"]
        lane_of = lane_of[~lane_of.index.duplicated()]
        leader_lane = lane_of.reindex(pd.MultiIndex.from_arrays([m["Preceding"], m["Frame_ID"]]))
        lateral_ok = pd.Series(leader_lane.to_numpy() == m["Lane_ID"].to_numpy(), index=m.index)
    ok = (m["Preceding"] != 0) & m["L_Vehicle_ID"].notna() & (gap_m < cfg.max_gap_m) & lateral_ok
    vid, frame, lead = (m[c].to_numpy() for c in ("Vehicle_ID", "Frame_ID", "Preceding"))
    okv = ok.to_numpy()
    new_run = np.ones(len(m), dtype=bool)
    new_run[1:] = (
        (vid[1:] != vid[:-1])
        | (lead[1:] != lead[:-1])
        | (okv[1:] != okv[:-1])
        | (frame[1:] - frame[:-1] > 1)
    )
    run = np.cumsum(new_run)
    min_rows = math.ceil(cfg.min_pair_duration_s / cfg.dt_s - 1e-9)
    sizes = pd.Series(run[okv]).value_counts()
    long_runs = sizes.index[sizes >= min_rows]
    keep = okv & np.isin(run, long_runs)
    longest = int(sizes.max()) if len(sizes) else 0
    report.add(
        "note",
        str(path),
        f"{site}: {len(sizes)} follower-leader runs meet the gap/lateral/same-leader criteria, "
        f"{len(long_runs)} last >= {cfg.min_pair_duration_s} s and are kept "
        f"(longest {longest} rows)",
    )
    m = m[keep]
    t_s = np.round(m["Frame_ID"].to_numpy() * cfg.dt_s, 6)
    driver = [f"{site}:{period}:{v}" for v in m["Vehicle_ID"]]
    start_t = pd.Series(t_s, index=m.index).groupby(run[keep]).transform("first")
    return pd.DataFrame(
        {
            "driver_id": driver,
            "source": SOURCE,
            "site": site,
            "pair_id": [
                f"{d}->{p}@{s:.1f}" for d, p, s in zip(driver, m["Preceding"], start_t, strict=True)
            ],
            "leader_id": m["Preceding"].astype(str).to_numpy(),
            "t_s": t_s,
            "speed_mps": m["v_Vel"].to_numpy() * FT_TO_M,
            "leader_speed_mps": m["L_v_Vel"].to_numpy() * FT_TO_M,
            "gap_m": gap_m[keep].to_numpy(),
            "position_m": m["Local_Y"].to_numpy() * FT_TO_M,
            "leader_position_m": m["L_Local_Y"].to_numpy() * FT_TO_M,
            "leader_length_m": (
                m["L_v_Length"].to_numpy() * FT_TO_M if has_len else cfg.default_leader_length_m
            ),
            "accel_mps2": m["v_Acc"].to_numpy() * FT_TO_M if "v_Acc" in m else np.nan,
            "accel_source": RECORDED if "v_Acc" in m else FORWARD_DIFFERENCE,
            "file": str(path),
            "row": m["row"].to_numpy(),
        }
    )
