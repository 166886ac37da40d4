"""Loader for OpenACC's published campaign files (JRC, CC BY 4.0; SI units, 10 Hz).

Layout (Makridis et al. 2021, the campaigns' notes): metadata rows ``key,value,...``
(``Date``, ``Vehicle_order``, ``Number_of_vehicles``, ``ACC``, ``Distance_setting``; padded
with empty fields) before a header line that starts with ``Time``; then one row per 0.1 s:
``Time`` (s, a clock common to the platoon), per vehicle i (1 leads the platoon)
``Speed{i}`` (Doppler, m/s), ``Lat/Lon/Alt{i}``, ``E{i}``, ``N{i}``, ``U{i}`` (m, a local
ENU plane common to all vehicles), ``VE/VN/VU{i}`` (m/s); then ``IVS{i}``, the
bumper-to-bumper gap (m) of vehicle i+1 behind vehicle i; then ``Driver{i}``: ``Human`` or
``ACC``, row by row. Plain ``.csv`` or gzipped ``.csv.gz``.

Pairs: leader i, follower i+1, gap ``IVS{i}``. Only rows whose FOLLOWER is driven by a
human are kept: ACC-driven rows are another kind of driver, read and counted in the report
but left out. A pair is cut into stretches wherever its follower changes hands or one of
its cells is empty (parts OpenACC cut as too noisy, blank rows); validation splits a
stretch further at jumps in ``Time``. Positions: the follower's path length in the
horizontal ENU plane (measured apart from the Doppler speeds, so validation's unit check
compares two instruments); the leader's is the follower's + IVS + the default leader length
(IVS is already bumper to bumper; the files give no vehicle lengths). Accelerations are
forward differences of ``Speed``. The driver is '<site>:<file stem>:<follower position>':
a car in another file (another trip or platoon) may have had another driver.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from atd3_sumo.data.config import LoadConfig
from atd3_sumo.data.table import (
    FORWARD_DIFFERENCE,
    DataValidationError,
    IngestReport,
    check_numeric_columns,
    file_stem,
    open_text,
    read_csv_table,
    validate_pairs,
)

SOURCE = "openacc"
HUMAN = "Human"
"""``Driver{i}`` value of a manually driven vehicle."""
FIRST_KEY = "Date"
"""First field of an OpenACC file's first line."""
MAX_METADATA_ROWS = 10
"""Lines searched for the ``Time`` header (OpenACC writes 5 metadata rows)."""
CAMPAIGN_SITES = {"VC": "OpenACC motorway", "ASta": "OpenACC track"}
"""Site of a place code in OpenACC trip names: Vicolungo (trips 'JRC-VC', 'VC-JRC' on the
Ispra-Vicolungo motorway) and the AstaZero test track ('ASta_...')."""
DEFAULT_SITE = "OpenACC"
"""Site of a campaign not in :data:`CAMPAIGN_SITES`."""


def campaign_site(name: str) -> str:
    """Site of an OpenACC file or run name, from the place codes of its trip (the first
    '_' field, '-' separated): 'JRC-VC_280219_part2' -> 'OpenACC motorway'."""
    places = str(name).split("_")[0].split("-")
    return next((CAMPAIGN_SITES[p] for p in places if p in CAMPAIGN_SITES), DEFAULT_SITE)


def metadata_rows(path: Path) -> int | None:
    """Number of lines before the ``Time`` header when the file starts as OpenACC's do
    (first field ``Date``), else None."""
    with open_text(path) as f:
        for n, line in enumerate(f):
            first = line.split(",", 1)[0].strip().strip('"')
            if n == 0 and first != FIRST_KEY:
                return None
            if first == "Time":
                return n
            if n >= MAX_METADATA_ROWS:
                return None
    return None


def load_openacc(
    path: Path, cfg: LoadConfig | None = None, report: IngestReport | None = None
) -> pd.DataFrame:
    """One OpenACC campaign file -> validated canonical SI pair table of its human followers."""
    cfg = cfg or LoadConfig()
    report = report if report is not None else IngestReport()
    path = Path(path)
    skip = metadata_rows(path)
    if skip is None:
        raise DataValidationError(
            f"{path}: not an OpenACC file (first field {FIRST_KEY!r}, then a 'Time' header line "
            f"within {MAX_METADATA_ROWS} lines)"
        )
    # Blank rows stay in as empty rows: the data row numbers stay right, and pairs cut there.
    raw = read_csv_table(path, skiprows=skip, skip_blank_lines=False, low_memory=False)
    n = sum(1 for c in raw.columns if c.startswith("Speed"))
    if n < 2:
        raise DataValidationError(f"{path}: {n} Speed{{i}} column(s), a pair needs two vehicles")
    numeric = ["Time", *(f"Speed{i}" for i in range(1, n + 1))]
    numeric += [f"{k}{i}" for k in ("E", "N") for i in range(2, n + 1)]  # followers' paths
    numeric += [f"IVS{i}" for i in range(1, n)]
    required = [*numeric, *(f"Driver{i}" for i in range(1, n + 1))]
    raw = check_numeric_columns(raw, path, required, numeric)
    stem, site = file_stem(path), campaign_site(file_stem(path))
    length = cfg.default_leader_length_m
    report.add("note", str(path), f"IVS is the bumper-to-bumper gap; leader position = follower "
               f"ENU path length + IVS + default leader length {length} m")
    tables = [_pair(raw, i, stem, site, length, path, report) for i in range(1, n)]
    return validate_pairs(pd.concat(tables, ignore_index=True), cfg, report)


def _pair(raw: pd.DataFrame, leader: int, stem: str, site: str, length_m: float, path: Path,
          report: IngestReport) -> pd.DataFrame:
    """Unvalidated canonical table of leader ``leader`` and follower ``leader + 1``: one
    pair id per stretch of complete rows with a human follower."""
    f = leader + 1
    cells = raw[["Time", f"Speed{leader}", f"Speed{f}", f"IVS{leader}", f"E{f}", f"N{f}"]]
    who = raw[f"Driver{f}"].astype("string").str.strip().fillna("").to_numpy(dtype=str)
    complete = np.isfinite(cells.to_numpy(dtype=float)).all(axis=1) & (who != "")
    human = complete & (who == HUMAN)
    other = complete & ~human
    left_out = [
        f"{int(rows.sum())} row(s) in {int(_starts(rows).sum())} stretch(es) {why}"
        for rows, why in (
            (other, f"with the follower driven by {'/'.join(sorted(set(who[other])))}"),
            (~complete, "with an empty cell (cut by OpenACC as too noisy, or blank)"),
        )
        if rows.any()
    ]
    if left_out:
        report.add("note", str(path), f"pair {leader}->{f}: " + "; ".join(left_out)
                   + " left out: episodes are human car following and never cross them")
    # Horizontal path length: steps next to an incomplete row are 0, never inside a stretch.
    step = np.hypot(np.diff(raw[f"E{f}"].to_numpy()), np.diff(raw[f"N{f}"].to_numpy()))
    position = np.concatenate([[0.0], np.nancumsum(step)])[human]
    t = raw["Time"].to_numpy(dtype=float)
    start = _starts(human)
    t0 = t[start][np.cumsum(start)[human] - 1]
    gap = raw[f"IVS{leader}"].to_numpy(dtype=float)[human]
    driver = f"{site}:{stem}:{f}"
    return pd.DataFrame(
        {
            "driver_id": driver,
            "source": SOURCE,
            "site": site,
            "pair_id": [f"{driver}->{leader}@{s:.1f}" for s in t0],
            "leader_id": str(leader),
            "t_s": t[human],
            "speed_mps": raw[f"Speed{f}"].to_numpy(dtype=float)[human],
            "leader_speed_mps": raw[f"Speed{leader}"].to_numpy(dtype=float)[human],
            "gap_m": gap,
            "position_m": position,
            "leader_position_m": position + gap + length_m,
            "leader_length_m": length_m,
            "accel_mps2": np.nan,
            "accel_source": FORWARD_DIFFERENCE,
            "file": str(path),
            "row": np.flatnonzero(human) + 1,
        }
    )


def _starts(mask: np.ndarray) -> np.ndarray:
    """True where a run of True in ``mask`` begins."""
    return mask & ~np.concatenate([[False], mask[:-1]])
