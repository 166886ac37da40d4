"""Deceleration-zone placement study: the same scenario with its zone at several distances
upstream of the hotspot, one SUMO run each (sequentially, in this process: libsumo holds one
simulation at a time), and a report comparing their safety and attention at the hotspot.

An offset is given in seconds of driving at the zone's speed (the paper advises zones
"0.3-second-drive distance" before a hotspot): the zone ends ``offset_s * speed_mps`` metres
before the hotspot begins. The zone keeps its length and speed.
"""

from __future__ import annotations

import shutil
import tempfile
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
import pandas as pd

from atd3_sumo.policy_file import Policy
from atd3_sumo.sumo.outputs import attention_at
from atd3_sumo.sumo.runner import RunConfig, run_scenario
from atd3_sumo.sumo.scenario import Scenario, ScenarioError

PAPER_OFFSET_S = 0.3
"""The paper's advice: a zone 0.3 s of driving before the hotspot."""


@dataclass(frozen=True)
class PlacementConfig:
    """A placement study."""

    offsets_s: tuple[float, ...] = (PAPER_OFFSET_S, 2.0, 5.0, 10.0)
    """Zone end to hotspot start, in seconds of driving at the zone speed."""
    include_no_zone: bool = True
    """Also run without any zone, as the reference."""
    run: RunConfig = field(default_factory=lambda: RunConfig(progress=False))
    """Settings shared by every run (seed, share, duration)."""


def placed_zone(scenario: Scenario, offset_s: float):
    """The scenario's first zone moved to end ``offset_s`` of driving before the hotspot."""
    if scenario.hotspot is None or not scenario.zones:
        raise ScenarioError(f"scenario {scenario.name} needs a hotspot and a zone to place")
    if offset_s < 0:
        raise ValueError(f"offset {offset_s} s must not be negative")
    zone = scenario.zones[0]
    end = scenario.hotspot.position_m - offset_s * zone.speed_mps
    if end - zone.length_m < 0:
        raise ValueError(f"offset {offset_s} s puts the zone before the start of the road")
    return replace(zone, start_m=end - zone.length_m)


def placement_study(scenario: Scenario, policy: Policy, out_dir: str | Path,
                    cfg: PlacementConfig | None = None) -> pd.DataFrame:
    """Run every placement; writes runs/<label>/..., placement.csv, placement.md and
    placement.png into ``out_dir`` (all at once, at the end); returns the table."""
    cfg = cfg or PlacementConfig()
    placements = [(f"offset_{o:g}s", o, placed_zone(scenario, o)) for o in cfg.offsets_s]
    if cfg.include_no_zone:
        placements.insert(0, ("no_zone", None, None))
    out_dir = Path(out_dir).resolve()
    out_dir.parent.mkdir(parents=True, exist_ok=True)
    staging = Path(tempfile.mkdtemp(dir=out_dir.parent, prefix=f".{out_dir.name}.partial-"))
    h = scenario.hotspot
    rows = []
    try:
        for label, offset, zone in placements:
            variant = scenario.with_zones([] if zone is None else [zone])
            run_dir = staging / "runs" / label
            summary = run_scenario(variant, policy, run_dir, cfg.run)
            trace = pd.read_parquet(run_dir / "traces.parquet") if not cfg.run.csv \
                else pd.read_csv(run_dir / "traces.csv")
            att = attention_at(trace, h.position_m, h.position_m + h.length_m,
                               policy.history_steps)
            rows.append({
                "placement": label,
                "offset_s": offset,
                "offset_m": None if zone is None else h.position_m - zone.end_m,
                "zone_start_m": None if zone is None else zone.start_m,
                "collisions": summary["collisions"],
                "conflicts": summary["ssm"]["conflicts_logged"],
                "min_ttc_s": summary["ssm"]["min_ttc_s"],
                "drac_over_3_conflicts": summary["ssm"]["conflicts_by_drac"],
                "hotspot_decisions": att["decisions"],
                "hotspot_mean_entropy": att["mean_entropy"],
                "hotspot_last3_mass": att["mean_last3_mass"],
            })
        table = pd.DataFrame(rows)
        table.to_csv(staging / "placement.csv", index=False)
        (staging / "placement.md").write_text(_markdown(scenario, cfg, table))
        _plot(table, staging / "placement.png")
        if out_dir.exists():
            shutil.rmtree(out_dir)
        staging.rename(out_dir)
    finally:
        if staging.exists():
            shutil.rmtree(staging)
    return table


def _markdown(scenario: Scenario, cfg: PlacementConfig, table: pd.DataFrame) -> str:
    run = cfg.run
    head = (f"# Deceleration-zone placement: {scenario.name}\n\n"
            f"Hotspot ({scenario.hotspot.kind}) at {scenario.hotspot.position_m} m; zone "
            f"{scenario.zones[0].length_m} m at {scenario.zones[0].speed_mps} m/s; seed "
            f"{run.seed}, learned share "
            f"{scenario.learned_share if run.share is None else run.share}, "
            f"{scenario.duration_s if run.duration_s is None else run.duration_s} s per run. "
            "SSM conflicts are de-duplicated (one per vehicle pair and episode); "
            "attention over learned decisions within the hotspot.\n\n")
    cols = list(table.columns)
    lines = ["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
    for r in table.itertuples(index=False):
        lines.append("| " + " | ".join("" if v is None or v != v else
                                       (f"{v:.3f}" if isinstance(v, float) else str(v))
                                       for v in r) + " |")
    return head + "\n".join(lines) + "\n"


def _plot(table: pd.DataFrame, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 4, figsize=(15, 3.6))
    x = list(range(len(table)))
    panels = (("conflicts", "TTC < 3 s conflicts (pairs)"),
              ("drac_over_3_conflicts", "conflicts with DRAC > 3 m/s²"),
              ("min_ttc_s", "min TTC, s (none: no conflict)"),
              ("hotspot_last3_mass",
               "learned drivers' attention on\nthe last 3 steps at the hotspot"))
    for ax, (col, title) in zip(axes, panels, strict=True):
        values = pd.to_numeric(table[col], errors="coerce")
        ax.bar(x, values.fillna(0.0), color="tab:blue")
        for i in np.flatnonzero(values.isna().to_numpy()):  # no bar must not read as zero
            ax.text(i, 0.0, "none", ha="center", va="bottom", fontsize=8)
        ax.set_ylim(0, values.max() * 1.15 if values.max() > 0 else 1.0)
        ax.set_xticks(x, table["placement"], rotation=45, fontsize=8)
        ax.set_title(title, fontsize=9)
    fig.suptitle("Deceleration-zone placement: zone end before the hotspot, seconds of driving "
                 "at the zone speed", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
