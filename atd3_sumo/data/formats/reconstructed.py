"""Loader for leader-follower pair files: reconstructed I-80 (feet) and OpenACC (metres).

Layout (TeRyZh/Segment-based-Calibration-of-Car-Following-Dynamics, cf_ngsim_I80 and
oa_cf_pairs): columns ``t`` (s), ``x_follower``, ``v_follower``, ``a_follower``,
``x_leader``, ``v_leader``, ``a_leader``, ``leader_length``, ``spacing``, ``dv``; x is the
front bumper, ``spacing`` is already the bumper-to-bumper gap, ``dv`` = v_follower -
v_leader (the paper's ΔV has the opposite sign; we recompute ΔV from the speeds and check
the source agrees). The recorded follower acceleration is kept (``accel_source='recorded'``).

Units: lengths in ft (NGSIM's I-80 files) or m, per file: the ``units`` column of
``manifest.csv`` when it has one, else ``LoadConfig.pair_units`` (``--units``), else ft.
Speeds and accelerations follow the length unit (ft/s, ft/s² or m/s, m/s²).

Identity: a ``manifest.csv`` next to the files names each pair, with NGSIM's columns (file,
site, period, follower, leader, ...) or the OpenACC extraction's (path, src, run,
follower_position, leader_position, units, acc_engaged, dataset; the site comes from the
campaign in ``src``, see :func:`atd3_sumo.data.formats.openacc.campaign_site`); without one, the
file name ``<site>_<period>_f<follower>_l<leader>_t<n>.csv`` does. The driver is (site,
period, follower): follower ids repeat across periods, and an OpenACC car may have had
another driver in another platoon. Files whose manifest row has ``dataset`` 'openacc' are
the layout ``openacc_pairs``; those whose follower drove with ACC (``acc_engaged`` True)
are left out, reported.
"""

from __future__ import annotations

import re
from functools import lru_cache
from pathlib import Path

import numpy as np
import pandas as pd

from atd3_sumo.data.config import PAIR_UNIT_SCALE_M, LoadConfig
from atd3_sumo.data.formats.openacc import campaign_site
from atd3_sumo.data.table import (
    RECORDED,
    DataValidationError,
    IngestReport,
    file_stem,
    read_csv_table,
    read_source_csv,
    require_columns,
    validate_pairs,
)

SOURCE = "i80_reconstructed"
OPENACC_SOURCE = "openacc_pairs"
"""Layout of pair files that their manifest marks as OpenACC's (``dataset`` 'openacc')."""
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
MANIFEST_ALIASES = {
    "file": "path",
    "period": "run",
    "follower": "follower_position",
    "leader": "leader_position",
}
"""NGSIM manifest column -> the OpenACC extraction's name for it."""


@lru_cache(maxsize=64)
def _manifest(directory: Path, mtime_ns: int) -> dict[str, dict]:
    """manifest.csv rows by file stem, in NGSIM's column names (the mtime is part of the
    cache key)."""
    table = read_csv_table(directory / "manifest.csv", dtype=str)
    table = table.rename(columns={a: c for c, a in MANIFEST_ALIASES.items() if c not in table})
    if "site" not in table and "src" in table:
        table["site"] = table["src"].map(campaign_site)
    require_columns(table.columns, ("file", "site", "period", "follower", "leader"), str(directory))
    table = table.where(table.notna(), "")  # an empty cell declares nothing
    return {file_stem(r["file"]): r for r in table.to_dict("records")}


def manifest_row(path: Path) -> dict | None:
    """The row of ``manifest.csv`` beside ``path`` that names it, or None."""
    manifest_path = path.parent / "manifest.csv"
    if not manifest_path.exists():
        return None
    return _manifest(path.parent, manifest_path.stat().st_mtime_ns).get(file_stem(path))


def pair_layout(path: Path) -> str:
    """:data:`OPENACC_SOURCE` when the manifest row says ``dataset`` 'openacc', else
    :data:`SOURCE`."""
    row = manifest_row(Path(path))
    return OPENACC_SOURCE if row and row.get("dataset", "").lower() == "openacc" else SOURCE


def pair_identity(path: Path) -> dict[str, str]:
    """site, period, follower and leader of a pair file, from manifest.csv or the file name."""
    row = manifest_row(path)
    if row is not None:
        return {k: str(row[k]) for k in ("site", "period", "follower", "leader")}
    m = FILE_NAME.match(file_stem(path))
    if m is None:
        where = "has no row for it" if (path.parent / "manifest.csv").exists() else "is absent"
        raise DataValidationError(
            f"{path}: cannot tell site, period and follower (needed for the driver id): "
            f"manifest.csv {where} and the name does not follow "
            "<site>_<period>_f<follower>_l<leader>_t<n>.csv (e.g. i80_1600-1615_f13_l15_t132.csv)"
        )
    ident = m.groupdict()
    ident["site"] = SITE_NAMES.get(ident["site"].lower(), ident["site"].upper())
    return ident


def pair_units(path: Path, cfg: LoadConfig) -> tuple[str, str]:
    """Length unit of a pair file and who said so: its manifest row's ``units``, else
    ``cfg.pair_units``, else ft ('' for that default)."""
    declared = (manifest_row(path) or {}).get("units", "").strip()
    if declared:
        unit, where = declared, "manifest.csv units"
    elif cfg.pair_units:
        unit, where = cfg.pair_units, "--units"
    else:
        return "ft", ""
    if unit not in PAIR_UNIT_SCALE_M:
        raise DataValidationError(
            f"{path}: units {unit!r} ({where}) is not one of {sorted(PAIR_UNIT_SCALE_M)}"
        )
    return unit, where


def load_reconstructed(
    path: Path, cfg: LoadConfig | None = None, report: IngestReport | None = None
) -> pd.DataFrame:
    """One pair file -> validated canonical SI pair table (ft -> m, ft/s -> m/s once here,
    unless the file is declared in metres)."""
    cfg = cfg or LoadConfig()
    report = report if report is not None else IngestReport()
    path = Path(path)
    raw = read_source_csv(path, COLUMNS, COLUMNS)
    ident = pair_identity(path)
    unit, declared_by = pair_units(path, cfg)
    scale = PAIR_UNIT_SCALE_M[unit]
    if declared_by:  # NGSIM's undeclared feet stay as quiet as before
        report.add("note", str(path), f"lengths in {unit} ({declared_by})")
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
            "source": pair_layout(path),
            "site": ident["site"],
            "pair_id": f"{driver}->{ident['leader']}@{file_stem(path)}",
            "leader_id": ident["leader"],
            "t_s": raw["t"].astype(float),
            "speed_mps": raw["v_follower"] * scale,
            "leader_speed_mps": raw["v_leader"] * scale,
            "gap_m": raw["spacing"] * scale,
            "position_m": raw["x_follower"] * scale,
            "leader_position_m": raw["x_leader"] * scale,
            "leader_length_m": raw["leader_length"] * scale,
            "accel_mps2": raw["a_follower"] * scale,
            "accel_source": RECORDED,
            "file": str(path),
            "row": np.arange(1, len(raw) + 1),
        }
    )
    if str((manifest_row(path) or {}).get("acc_engaged", "")).lower() == "true":
        report.add("skipped_file", str(path), "follower drove with ACC (manifest.csv "
                   "acc_engaged): left out, only human car following is learned")
        table = table.iloc[:0]
    return validate_pairs(table, cfg, report)
