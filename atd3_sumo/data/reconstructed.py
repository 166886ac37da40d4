"""Loader for reconstructed I-80 leader-follower pair files (feet, ft/s, ft/s²).

Layout (TeRyZh/Segment-based-Calibration-of-Car-Following-Dynamics, cf_ngsim_I80): columns
``t`` (s), ``x_follower``, ``v_follower``, ``a_follower``, ``x_leader``, ``v_leader``,
``a_leader``, ``leader_length``, ``spacing``, ``dv``; x is the front bumper, ``spacing`` is
already the bumper-to-bumper gap, ``dv`` = v_follower - v_leader (the paper's ΔV has the
opposite sign; we recompute ΔV from the speeds and check the source agrees). The recorded
follower acceleration is kept (``accel_source='recorded'``).

Identity: a ``manifest.csv`` next to the files (file, site, period, follower, leader, ...)
names each pair; without one, the file name ``<site>_<period>_f<follower>_l<leader>_t<n>.csv``
does. The driver is (site, period, follower): follower ids repeat across periods.
"""

from __future__ import annotations

import re
from functools import lru_cache
from pathlib import Path

import numpy as np
import pandas as pd

from atd3_sumo.data.config import LoadConfig
from atd3_sumo.data.table import (
    RECORDED,
    DataValidationError,
    IngestReport,
    read_source_csv,
    require_columns,
    validate_pairs,
)
from atd3_sumo.units import FT_TO_M

SOURCE = "i80_reconstructed"
COLUMNS = (
    "t",
    "x_follower",
    "v_follower",
    "a_follower",
    "x_leader",
    "v_leader",
    "leader_length",
    "spacing",
    "dv",
)
"""Columns this loader needs (``a_leader`` is present in the source but unused)."""
FILE_NAME = re.compile(
    r"^(?P<site>[A-Za-z0-9]+)_(?P<period>\d{4}-\d{4})_f(?P<follower>\d+)_l(?P<leader>\d+)_t\d+$"
)
SITE_NAMES = {"i80": "I-80", "us101": "US-101"}


@lru_cache(maxsize=64)
def _manifest(directory: Path, mtime_ns: int) -> dict[str, dict]:
    """manifest.csv rows by file name (the mtime is part of the cache key)."""
    table = pd.read_csv(directory / "manifest.csv", dtype=str)
    require_columns(table.columns, ("file", "site", "period", "follower", "leader"), str(directory))
    return {r["file"]: r for r in table.to_dict("records")}


def pair_identity(path: Path) -> dict[str, str]:
    """site, period, follower and leader of a pair file, from manifest.csv or the file name."""
    manifest_path = path.parent / "manifest.csv"
    if manifest_path.exists():
        row = _manifest(path.parent, manifest_path.stat().st_mtime_ns).get(path.name)
        if row is not None:
            return {k: str(row[k]) for k in ("site", "period", "follower", "leader")}
    m = FILE_NAME.match(path.stem)
    if m is None:
        where = "has no row for it" if manifest_path.exists() else "is absent"
        raise DataValidationError(
            f"{path}: cannot tell site, period and follower (needed for the driver id): "
            f"manifest.csv {where} and the name does not follow "
            "<site>_<period>_f<follower>_l<leader>_t<n>.csv (e.g. i80_1600-1615_f13_l15_t132.csv)"
        )
    ident = m.groupdict()
    ident["site"] = SITE_NAMES.get(ident["site"].lower(), ident["site"].upper())
    return ident


def load_reconstructed(
    path: Path, cfg: LoadConfig | None = None, report: IngestReport | None = None
) -> pd.DataFrame:
    """One pair file -> validated canonical SI pair table (ft -> m, ft/s -> m/s once here)."""
    cfg = cfg or LoadConfig()
    report = report if report is not None else IngestReport()
    path = Path(path)
    raw = read_source_csv(path, COLUMNS, COLUMNS)
    ident = pair_identity(path)
    # dv itself is not used (ΔV is recomputed), but a wrong sign means a different layout;
    # rows with NaN or inf are left to validation, which names them.
    dv_cols = raw[["dv", "v_follower", "v_leader"]].to_numpy(dtype=float)
    dv_ok = np.isclose(dv_cols[:, 0], dv_cols[:, 1] - dv_cols[:, 2], atol=1e-6)
    dv_ok |= ~np.isfinite(dv_cols).all(axis=1)
    if not dv_ok.all():
        i = int(np.argmax(~dv_ok))
        raise DataValidationError(
            f"{path}, row {i + 1}: dv is not v_follower - v_leader; the layout is not "
            "the reconstructed I-80 one"
        )
    driver = f"{ident['site']}:{ident['period']}:{ident['follower']}"
    table = pd.DataFrame(
        {
            "driver_id": driver,
            "source": SOURCE,
            "site": ident["site"],
            "pair_id": f"{driver}->{ident['leader']}@{path.stem}",
            "leader_id": ident["leader"],
            "t_s": raw["t"].astype(float),
            "speed_mps": raw["v_follower"] * FT_TO_M,
            "leader_speed_mps": raw["v_leader"] * FT_TO_M,
            "gap_m": raw["spacing"] * FT_TO_M,
            "position_m": raw["x_follower"] * FT_TO_M,
            "leader_position_m": raw["x_leader"] * FT_TO_M,
            "leader_length_m": raw["leader_length"] * FT_TO_M,
            "accel_mps2": raw["a_follower"] * FT_TO_M,
            "accel_source": RECORDED,
            "file": str(path),
            "row": np.arange(1, len(raw) + 1),
        }
    )
    return validate_pairs(table, cfg, report)
