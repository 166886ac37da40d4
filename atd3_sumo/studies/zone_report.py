"""The report of a zone-placement study: per-run table, per-placement summary with
bootstrap intervals and paired differences against no zone, plots and the verdict.

Files: ``placement.csv`` (one row per run), ``summary.csv`` and ``summary.md`` (one row per
demand, share and placement), ``placement.png`` (means with 95 % intervals) and
``tradeoff.png`` (conflicts against delay). All are written to a temporary name and renamed
into place, so a report is whole or absent.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from atd3_sumo.studies.paired_stats import (
    BETTER,
    BootstrapConfig,
    Estimate,
    mean_ci,
    paired_difference,
    verdict,
)
from atd3_sumo.studies.zone_measures import ConflictThresholds
from atd3_sumo.studies.zone_placement import NO_ZONE
from atd3_sumo.sumo.zones import PAPER_OFFSET_S

HEADLINE = "any_conflicts_per_1e6_veh_km"
"""The measure the closing line ranks placements by."""


@dataclass(frozen=True)
class Measure:
    """A measure the summary aggregates."""

    column: str
    """Column of the per-run table."""
    label: str
    """Short label for tables and plots, with its unit."""
    lower_is_better: bool | None
    """Which direction is safer or cheaper (None: neither, e.g. attention)."""


def measures(th: ConflictThresholds) -> tuple[Measure, ...]:
    """The summarised measures, labelled with the thresholds that define them."""
    return (
        Measure(HEADLINE, f"conflicts (TTC<{th.ttc_s:g} s, DRAC>{th.drac_mps2:g} m/s² or "
                f"PET<{th.pet_s:g} s) /10⁶ veh-km", True),
        Measure("ttc_conflicts_per_1e6_veh_km", f"TTC<{th.ttc_s:g} s /10⁶ veh-km", True),
        Measure("drac_conflicts_per_1e6_veh_km", f"DRAC>{th.drac_mps2:g} m/s² /10⁶ veh-km",
                True),
        Measure("pet_conflicts_per_1e6_veh_km", f"PET<{th.pet_s:g} s /10⁶ veh-km", True),
        Measure("ssam_ttc_conflicts_per_1e6_veh_km", f"SSAM TTC≤{th.ssam_ttc_s:g} s /10⁶ veh-km",
                True),
        Measure("ssam_pet_conflicts_per_1e6_veh_km", f"SSAM PET≤{th.ssam_pet_s:g} s /10⁶ veh-km",
                True),
        Measure("any_conflicts_per_h", "conflicts /h", True),
        Measure("min_ttc_s", "min TTC, s", False),
        Measure("collisions", "collisions", True),
        Measure("hotspot_speed_std_mps", "hotspot speed SD, m/s", True),
        Measure("hotspot_hard_brakings_per_1000_veh", "hotspot hard brakings (<-3 m/s²) "
                "/1000 veh", True),
        Measure("mean_travel_time_s", "section travel time, s", True),
        Measure("mean_delay_s", "section delay, s", True),
        Measure("throughput_veh_per_h", "throughput past hotspot, veh/h", False),
        Measure("hotspot_last3_mass", "hotspot attention on last 3 steps", None),
        Measure("hotspot_entropy_nats", "hotspot attention entropy, nats", None),
        Measure("envelope_inside_share", "learned decisions inside training envelope", None),
    )


GROUP = ["demand_scale", "share"]


def summarise(runs: pd.DataFrame, boot: BootstrapConfig,
              th: ConflictThresholds = ConflictThresholds()) -> pd.DataFrame:
    """One row per demand, share and placement: runs, seeds, vehicle-km, and per measure
    the mean with its interval, the paired difference against no zone with its interval,
    and the verdict."""
    ok = runs[runs["status"] == "ok"]
    rows = []
    for (demand, share), group in runs.groupby(GROUP, sort=False):
        good = ok[(ok["demand_scale"] == demand) & (ok["share"] == share)]
        reference = good[good["placement"] == NO_ZONE].set_index("seed")
        for placement, p_runs in group.groupby("placement", sort=False):
            mine = good[good["placement"] == placement].set_index("seed")
            row = {"demand_scale": demand, "share": share, "placement": placement,
                   "offset_s": p_runs["offset_s"].iloc[0], "runs": len(p_runs),
                   "runs_failed": int((p_runs["status"] == "failed").sum()),
                   "seeds": len(mine),
                   "veh_km": float(mine["veh_km"].sum()) if len(mine) else 0.0}
            paired = mine.index.intersection(reference.index)
            for m in measures(th):
                if m.column not in mine:
                    continue
                est = mean_ci(mine[m.column], boot)
                row |= {m.column: est.mean, f"{m.column}_lo": est.lo, f"{m.column}_hi": est.hi}
                if placement == NO_ZONE:
                    continue
                diff = paired_difference(mine.loc[paired, m.column],
                                         reference.loc[paired, m.column], boot)
                row |= {f"{m.column}_diff": diff.mean, f"{m.column}_diff_lo": diff.lo,
                        f"{m.column}_diff_hi": diff.hi,
                        f"{m.column}_verdict": verdict(diff, m.lower_is_better)}
            rows.append(row)
    return pd.DataFrame(rows)


def best_placement(group: pd.DataFrame) -> pd.Series | None:
    """Among placements whose headline difference to no zone is 'better' (its interval
    excludes 0), the one with the fewest conflicts per vehicle-km; None if none is."""
    if f"{HEADLINE}_verdict" not in group:  # no run finished
        return None
    better = group[group[f"{HEADLINE}_verdict"] == BETTER]
    return None if better.empty else better.loc[better[HEADLINE].idxmin()]


def _ci(mean, lo, hi, digits: int = 2) -> str:
    if mean is None or (isinstance(mean, float) and math.isnan(mean)):
        return "–"
    if isinstance(lo, float) and math.isnan(lo):
        return f"{mean:.{digits}f}"
    return f"{mean:.{digits}f} [{lo:.{digits}f}, {hi:.{digits}f}]"


def _est(row, col: str, suffix: str = "") -> Estimate:
    get = row.get
    return Estimate(get(f"{col}{suffix}", math.nan), get(f"{col}{suffix}_lo", math.nan),
                    get(f"{col}{suffix}_hi", math.nan), 0)


def _cell(row, col: str, suffix: str = "") -> str:
    e = _est(row, col, suffix)
    return _ci(e.mean, e.lo, e.hi)


def closing_line(group: pd.DataFrame) -> str:
    """The one-line answer for one demand and share."""
    best = best_placement(group)
    if best is None:
        return ("No placement has fewer conflicts per vehicle-km than no zone with a 95 % "
                "interval that excludes no zone.")
    return (f"Fewest conflicts per vehicle-km with a 95 % interval that excludes no zone: "
            f"the zone ending {best['placement']} before the hotspot, "
            f"{_cell(best, HEADLINE)} per 10⁶ veh-km "
            f"(paired difference to no zone {_cell(best, HEADLINE, '_diff')}), at a section "
            f"delay of {_cell(best, 'mean_delay_s')} s "
            f"(paired difference to no zone {_cell(best, 'mean_delay_s', '_diff')} s).")


def paper_line(group: pd.DataFrame) -> str:
    """Whether the paper's 0.3 s advice holds here, with the interval that decides it."""
    row = group[group["offset_s"] == PAPER_OFFSET_S]
    if row.empty:
        return ""
    row = row.iloc[0]
    v = row.get(f"{HEADLINE}_verdict", "undetermined")
    word = {"better": "confirmed", "worse": "refuted"}.get(
        v, "neither confirmed nor refuted" + (" (no detectable difference)"
                                              if v != "undetermined" else " (too few seeds)"))
    best = best_placement(group)
    tail = "" if best is None or best["placement"] == row["placement"] else \
        f"; {best['placement']} does better"
    return (f"The paper's advice (a zone ending {PAPER_OFFSET_S:g} s before the hotspot) is "
            f"**{word}** here: conflicts per 10⁶ veh-km vs no zone "
            f"{_cell(row, HEADLINE, '_diff')} (paired, 95 % CI){tail}.")


def _md_table(header: list[str], rows: list[list[str]]) -> list[str]:
    return ["| " + " | ".join(header) + " |", "|" + "---|" * len(header),
            *("| " + " | ".join(r) + " |" for r in rows)]


def markdown(scenario, cfg, sites, duration_s: float, runs: pd.DataFrame,
             summary: pd.DataFrame, policy_name: str) -> str:
    """summary.md."""
    th = cfg.thresholds
    zone = scenario.zones[0]
    ok = runs[runs["status"] == "ok"]
    failed = runs[runs["status"] == "failed"]
    lines = [
        f"# Deceleration-zone placement: {scenario.name}", "",
        f"The scenario's zone ({zone.length_m:g} m at {zone.speed_mps:g} m/s, obeyed by every "
        f"vehicle) ends the given seconds of driving at its speed before the "
        f"{scenario.hotspot.kind} hotspot ({sites.hotspot_start_m:g}-{sites.hotspot_end_m:g} m"
        f"), or is removed (no zone). Policy {policy_name}.", "",
        f"**Trust.** {len(ok)} of {len(runs)} runs finished ({len(failed)} failed); seeds "
        f"{_seed_text(cfg.seeds)}; {duration_s:g} s per run, of which the first "
        f"{cfg.warmup_s:g} s are dropped as warm-up ({duration_s - cfg.warmup_s:g} s measured "
        f"per run); {summary['veh_km'].sum():.0f} veh-km measured in all.", "",
        f"Conflicts: SUMO's SSM device on every vehicle, de-duplicated (one per vehicle pair "
        f"and episode), counted where they begin after the warm-up: TTC < {th.ttc_s:g} s, "
        f"DRAC > {th.drac_mps2:g} m/s², PET < {th.pet_s:g} s ('conflicts' = any of them), "
        f"and FHWA SSAM's defaults TTC ≤ {th.ssam_ttc_s:g} s, PET ≤ {th.ssam_pet_s:g} s. "
        f"Hotspot: speed SD over vehicle-steps, hard-braking events (< -3 m/s², a run of "
        f"steps counts once). Travel time and delay (travel time − length / "
        f"{sites.free_speed_mps:.2f} m/s) over {sites.section_start_m:g}-"
        f"{sites.hotspot_end_m:g} m; throughput across {sites.hotspot_end_m:g} m. "
        f"Means over seeds with 95 % percentile-bootstrap intervals "
        f"({cfg.bootstrap.resamples} resamples); differences to no zone are paired by seed "
        f"(common random numbers: a seed gives the same arrivals and vehicle draws in every "
        f"placement).", ""]
    endings = []
    for (demand, share), group in summary.groupby(GROUP, sort=False):
        lines += [f"## Demand ×{demand:g}, learned share {share:g}", ""]
        lines += _md_table(
            ["placement", "runs", "veh-km", "conflicts /10⁶ veh-km", "conflicts /h",
             "min TTC, s", "collisions", "hotspot hard brakings /1000 veh", "delay, s",
             "throughput, veh/h", "attention last 3", "inside envelope"],
            [[r["placement"], f"{r['seeds']}/{r['runs']}", f"{r['veh_km']:.0f}",
              _cell(r, HEADLINE), _cell(r, "any_conflicts_per_h"), _cell(r, "min_ttc_s"),
              _cell(r, "collisions"), _cell(r, "hotspot_hard_brakings_per_1000_veh"),
              _cell(r, "mean_delay_s"), _ci(r.get("throughput_veh_per_h"),
                                            r.get("throughput_veh_per_h_lo"),
                                            r.get("throughput_veh_per_h_hi"), 0),
              _cell(r, "hotspot_last3_mass"), _cell(r, "envelope_inside_share")]
             for _, r in group.iterrows()])
        lines += ["", "Against no zone (paired difference, 95 % CI, verdict):", ""]
        ms = [m for m in measures(th) if f"{m.column}_diff" in group]
        lines += _md_table(
            ["measure", *group["placement"][group["placement"] != NO_ZONE]],
            [[m.label, *(f"{_cell(r, m.column, '_diff')} {r[m.column + '_verdict']}"
                         for _, r in group[group["placement"] != NO_ZONE].iterrows())]
             for m in ms])
        lines += ["", paper_line(group), ""]
        endings.append((demand, share, closing_line(group)))
    if len(failed):
        lines += ["## Failed runs (after one retry)", ""]
        lines += _md_table(["placement", "demand", "share", "seed", "error"],
                           [[r.placement, f"{r.demand_scale:g}", f"{r.share:g}", str(r.seed),
                             r.error.replace("|", "/")] for r in failed.itertuples()])
        lines.append("")
    if len(endings) == 1:
        lines.append(f"**{endings[0][2]}**")
    else:
        lines += [f"**Demand ×{d:g}, share {s:g}: {text}**  " for d, s, text in endings]
    return "\n".join(lines) + "\n"


def _seed_text(seeds) -> str:
    s = sorted(seeds)
    if len(s) > 2 and s[-1] - s[0] + 1 == len(s):  # distinct seeds, so a contiguous range
        return f"{s[0]}-{s[-1]} ({len(s)})"
    return ", ".join(map(str, s))


def _placement_axes(summary: pd.DataFrame):
    order = list(dict.fromkeys(summary["placement"]))
    return order, {p: i for i, p in enumerate(order)}


def plot_placements(summary: pd.DataFrame, th: ConflictThresholds, path: Path) -> None:
    """Means with 95 % intervals per placement, one panel per measure."""
    plt = _pyplot()
    shown = [m for m in measures(th) if m.column in summary]
    shown = [m for m in shown if m.column in (
        HEADLINE, "ttc_conflicts_per_1e6_veh_km", "drac_conflicts_per_1e6_veh_km",
        "pet_conflicts_per_1e6_veh_km", "min_ttc_s", "hotspot_hard_brakings_per_1000_veh",
        "hotspot_speed_std_mps", "mean_delay_s", "throughput_veh_per_h",
        "hotspot_last3_mass", "hotspot_entropy_nats", "envelope_inside_share")]
    cols = 4
    fig, axes = plt.subplots(-(-len(shown) // cols), cols, figsize=(16, 3.3 * -(-len(shown)
                                                                                // cols)),
                             squeeze=False)
    order, at = _placement_axes(summary)
    groups = list(summary.groupby(GROUP, sort=False))
    for ax, m in zip(axes.flat, shown, strict=False):
        for g, ((demand, share), group) in enumerate(groups):
            x = np.array([at[p] for p in group["placement"]]) + 0.12 * (g - (len(groups) - 1) / 2)
            y, lo, hi = (group[c].to_numpy(float) for c in (m.column, f"{m.column}_lo",
                                                             f"{m.column}_hi"))
            err = np.vstack([np.nan_to_num(y - lo), np.nan_to_num(hi - y)])
            ax.errorbar(x, y, yerr=err, fmt="o", capsize=3, ms=4,
                        label=f"demand ×{demand:g}, share {share:g}")
        ax.set_xticks(range(len(order)), order, rotation=45, fontsize=8)
        ax.set_title(m.label, fontsize=9)
        ax.grid(alpha=0.3)
    for ax in list(axes.flat)[len(shown):]:
        ax.axis("off")
    if len(groups) > 1:
        axes.flat[0].legend(fontsize=7)
    fig.suptitle("Deceleration-zone placement (zone end before the hotspot, s of driving): "
                 "means over seeds with 95 % bootstrap intervals", fontsize=10)
    fig.tight_layout()
    _save(fig, path)


def plot_tradeoff(summary: pd.DataFrame, path: Path) -> None:
    """Conflicts per 10⁶ veh-km against section delay, each placement with its intervals."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(7, 5))
    for (demand, share), group in summary.groupby(GROUP, sort=False):
        x, xlo, xhi = (group[c].to_numpy(float) for c in ("mean_delay_s", "mean_delay_s_lo",
                                                           "mean_delay_s_hi"))
        y, ylo, yhi = (group[c].to_numpy(float) for c in (HEADLINE, f"{HEADLINE}_lo",
                                                           f"{HEADLINE}_hi"))
        ax.errorbar(x, y, xerr=np.vstack([np.nan_to_num(x - xlo), np.nan_to_num(xhi - x)]),
                    yerr=np.vstack([np.nan_to_num(y - ylo), np.nan_to_num(yhi - y)]),
                    fmt="o", capsize=3, label=f"demand ×{demand:g}, share {share:g}")
        for xi, yi, p in zip(x, y, group["placement"], strict=True):
            ax.annotate(p, (xi, yi), textcoords="offset points", xytext=(5, 4), fontsize=8)
    ax.set_xlabel("section delay, s per vehicle (the zone's cost)")
    ax.set_ylabel("SSM conflicts per 10⁶ veh-km")
    ax.set_title("Safety against delay, per placement (95 % intervals over seeds)", fontsize=10)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    _save(fig, path)


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(fig, path: Path) -> None:
    import matplotlib.pyplot as plt

    tmp = path.with_name(f".{path.name}.tmp.png")
    fig.savefig(tmp, dpi=110)
    plt.close(fig)
    os.replace(tmp, path)


def _write_text(path: Path, text: str) -> None:
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(text)
    os.replace(tmp, path)


def write_report(out_dir: Path, scenario, cfg, sites, duration_s: float, runs: pd.DataFrame,
                 summary: pd.DataFrame, policy_name: str) -> None:
    """Write every report file into ``out_dir``."""
    out_dir.mkdir(parents=True, exist_ok=True)
    _write_text(out_dir / "placement.csv", runs.to_csv(index=False))
    _write_text(out_dir / "summary.csv", summary.to_csv(index=False))
    _write_text(out_dir / "summary.md", markdown(scenario, cfg, sites, duration_s, runs,
                                                 summary, policy_name))
    if HEADLINE in summary:  # some run finished
        plot_placements(summary, cfg.thresholds, out_dir / "placement.png")
        plot_tradeoff(summary, out_dir / "tradeoff.png")
