"""The report of a zone-placement study: per-run table, per-placement summary with
t intervals, paired differences against no zone with sign-flip p-values and Holm's
correction across placements, the power line, plots and the (labelled) answer.

Files: ``placement.csv`` (one row per run), ``occupancy.csv`` (vehicles running and
waiting over time, per run), ``summary.csv`` and ``summary.md`` (one row per demand, share
and placement), ``placement.png`` (means with 95 % intervals), ``tradeoff.png`` (conflicts
against delay) and ``occupancy.png`` (whether the runs were stationary). All are written
to a temporary name and renamed into place, so a report is whole or absent.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from atd3_sumo.figures import new_figure, save_png
from atd3_sumo.interrupt import write_text_atomically
from atd3_sumo.paired_stats import (
    BETTER,
    Estimate,
    StatsConfig,
    holm,
    mean_ci,
    paired_difference,
    seeds_for_power,
    verdict,
)
from atd3_sumo.studies.zone_measures import ConflictThresholds
from atd3_sumo.sumo.scenario.zones import PAPER_OFFSET_S

NO_ZONE = "no zone"
"""Label of the reference placement (the study's runs without a zone)."""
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
        Measure("tet_s_per_veh_km", f"TET (TTC<{th.ttc_s:g} s), s /veh-km", True),
        Measure("tit_s2_per_veh_km", f"TIT (TTC<{th.ttc_s:g} s), s² /veh-km", True),
        Measure("any_conflicts_per_h", "conflicts /h", True),
        Measure("min_ttc_s", "min TTC, s", False),
        Measure("collisions", "collisions", True),
        Measure("hotspot_speed_std_mps", "hotspot speed SD, m/s", True),
        Measure("hotspot_hard_brakings_per_1000_veh", "hotspot hard brakings (<-3 m/s²) "
                "/1000 veh", True),
        Measure("mean_travel_time_s", "section travel time, s", True),
        Measure("mean_delay_s", "section delay, s", True),
        Measure("mean_time_loss_s", "section time loss (SUMO), s", True),
        Measure("trip_delay_s", "trip delay (timeLoss + departDelay), s", True),
        Measure("insertion_backlog_veh", "vehicles waiting to be inserted", True),
        Measure("throughput_veh_per_h", "throughput past hotspot, veh/h", False),
        Measure("running_veh", "vehicles on the road", None),
        Measure("running_drift", "drift of vehicles on the road (last − first third)", None),
        Measure("hotspot_last3_mass", "hotspot attention on last 3 steps", None),
        Measure("hotspot_entropy_nats", "hotspot attention entropy, nats", None),
        Measure("learned_control_share", "learned vehicle-steps under learned control", None),
    )


GROUP = ["demand_scale", "share"]


def summarise(runs: pd.DataFrame, stats: StatsConfig,
              th: ConflictThresholds = ConflictThresholds()) -> pd.DataFrame:
    """One row per demand, share and placement: runs, seeds, vehicle-km, and per measure
    the mean with its t interval, the paired difference against no zone with its t
    interval, its sign-flip p and Holm's p across the group's placements, the verdict (a
    difference counts when Holm's p < 1 − level); for the headline also the seeds a 20 %
    change would need at 80 % power (``StatsConfig``) and the interval's half-width
    relative to the no-zone mean."""
    ok = runs[runs["status"] == "ok"]
    rows = []
    for (demand, share), group in runs.groupby(GROUP, sort=False):
        good = ok[(ok["demand_scale"] == demand) & (ok["share"] == share)]
        reference = good[good["placement"] == NO_ZONE].set_index("seed")
        block = []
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
                est = mean_ci(mine[m.column], stats)
                row |= {m.column: est.mean, f"{m.column}_lo": est.lo, f"{m.column}_hi": est.hi}
                if placement == NO_ZONE:
                    continue
                diff = paired_difference(mine.loc[paired, m.column],
                                         reference.loc[paired, m.column], stats)
                row |= {f"{m.column}_diff": diff.mean, f"{m.column}_diff_lo": diff.lo,
                        f"{m.column}_diff_hi": diff.hi, f"{m.column}_diff_sd": diff.sd,
                        f"{m.column}_p": diff.p}
            block.append(row)
        _holm_and_verdicts(block, th, stats)
        rows += block
    return pd.DataFrame(rows)


def _holm_and_verdicts(block: list[dict], th: ConflictThresholds, stats: StatsConfig) -> None:
    """Holm's correction across one group's placements, per measure; the verdicts, the
    power line and the half-width of the headline."""
    compared = [r for r in block if r["placement"] != NO_ZONE]
    reference = next((r for r in block if r["placement"] == NO_ZONE), {})
    for m in measures(th):
        if not compared or f"{m.column}_p" not in compared[0]:
            continue
        adjusted = holm([r[f"{m.column}_p"] for r in compared])
        for r, p_holm in zip(compared, adjusted, strict=True):
            r[f"{m.column}_p_holm"] = float(p_holm)
            diff = Estimate(r[f"{m.column}_diff"], r[f"{m.column}_diff_lo"],
                            r[f"{m.column}_diff_hi"], r["seeds"])
            r[f"{m.column}_verdict"] = verdict(diff, m.lower_is_better, float(p_holm), stats)
    base = reference.get(HEADLINE, math.nan)
    for r in compared:
        if f"{HEADLINE}_diff_sd" not in r:
            continue
        r[f"{HEADLINE}_seeds_for_power"] = seeds_for_power(
            r[f"{HEADLINE}_diff_sd"], stats.power_effect * base, stats)
        r[f"{HEADLINE}_diff_halfwidth_rel"] = (
            (r[f"{HEADLINE}_diff_hi"] - r[f"{HEADLINE}_diff_lo"]) / 2.0 / base
            if base and math.isfinite(base) else math.nan)


def best_placement(group: pd.DataFrame) -> pd.Series | None:
    """Among placements whose headline difference to no zone is 'better' (its interval
    excludes 0 and Holm's p < 1 − level), the one with the fewest conflicts per
    vehicle-km; None if none is."""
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


def _p(value) -> str:
    return "–" if value is None or not math.isfinite(float(value)) else f"{float(value):.3g}"


def closing_line(group: pd.DataFrame) -> str:
    """The one-line answer for one demand and share: a placement only when its difference
    survives Holm's correction, else the lowest mean, labelled exploratory."""
    best = best_placement(group)
    if best is not None:
        return (f"Fewest conflicts per vehicle-km among the placements better than no zone "
                f"after Holm's correction: the zone ending {best['placement']} before the "
                f"hotspot, {_cell(best, HEADLINE)} per 10⁶ veh-km (paired difference to no "
                f"zone {_cell(best, HEADLINE, '_diff')}, p_holm {_p(best[f'{HEADLINE}_p_holm'])}"
                f"), at a section delay of {_cell(best, 'mean_delay_s')} s (paired "
                f"difference {_cell(best, 'mean_delay_s', '_diff')} s).")
    zoned = group[(group["placement"] != NO_ZONE) & group[HEADLINE].notna()] \
        if HEADLINE in group else group.iloc[0:0]
    if zoned.empty:
        return "No placement finished a run: no answer."
    low = zoned.loc[zoned[HEADLINE].idxmin()]
    return (f"Exploratory only (no placement differs from no zone after Holm's correction): "
            f"the lowest mean is the zone ending {low['placement']} before the hotspot, "
            f"{_cell(low, HEADLINE)} per 10⁶ veh-km (paired difference to no zone "
            f"{_cell(low, HEADLINE, '_diff')}, p {_p(low.get(f'{HEADLINE}_p'))}, p_holm "
            f"{_p(low.get(f'{HEADLINE}_p_holm'))}).")


def paper_line(group: pd.DataFrame) -> str:
    """Whether the paper's 0.3 s advice holds here, with the interval and p that decide."""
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
            f"{_cell(row, HEADLINE, '_diff')} (paired, 95 % CI; p_holm "
            f"{_p(row.get(f'{HEADLINE}_p_holm'))}){tail}.")


def power_line(group: pd.DataFrame, stats: StatsConfig) -> str:
    """How many seeds would detect the configured relative change of the headline at the
    configured power, from the observed paired spread (the placement needing the most)."""
    col = f"{HEADLINE}_seeds_for_power"
    if col not in group or group[col].isna().all():
        return ("Power: not estimable (no paired spread yet: at least 2 seeds of every "
                "placement are needed).")
    need = group.loc[group[col].notna()]
    worst = need.loc[need[col].idxmax()]
    seeds = int(group["seeds"].max())
    fewest, most = int(need[col].min()), int(worst[col])
    needed = f"{most} seeds" if len(need) == 1 else \
        f"{fewest}-{most} seeds ({worst['placement']} the most)"
    return (f"Power: to detect a {stats.power_effect:.0%} change in conflicts per 10⁶ veh-km "
            f"against no zone at {stats.power:.0%} power (two-sided paired t, α "
            f"{stats.alpha:g}), the observed paired spread needs {needed}; this study ran "
            f"{seeds}.")


def share_lines(summary: pd.DataFrame) -> list[str]:
    """Per demand, the headline verdict of each placement at each learned share, and
    whether the verdict changes with the share (the driver model as a factor)."""
    col = f"{HEADLINE}_verdict"
    if col not in summary or summary["share"].nunique() < 2:
        return []
    out = []
    for demand, d in summary[summary["placement"] != NO_ZONE].groupby("demand_scale",
                                                                       sort=False):
        shares = list(dict.fromkeys(d["share"]))
        table = d.pivot(index="placement", columns="share", values=col)
        table = table.reindex(index=list(dict.fromkeys(d["placement"])), columns=shares)
        changes = [p for p, r in table.iterrows() if r.nunique(dropna=False) > 1]
        out += [f"### The driver model as a factor (demand ×{demand:g})", ""]
        out += _md_table(["placement", *(f"share {s:g}" for s in shares)],
                         [[p, *(str(v) for v in r)] for p, r in table.iterrows()])
        out += ["", ("The verdict on conflicts per 10⁶ veh-km changes with the learned share "
                     f"for: {', '.join(changes)}." if changes else
                     "The verdict on conflicts per 10⁶ veh-km is the same at every learned "
                     "share."), ""]
    return out


def _md_table(header: list[str], rows: list[list[str]]) -> list[str]:
    return ["| " + " | ".join(header) + " |", "|" + "---|" * len(header),
            *("| " + " | ".join(r) + " |" for r in rows)]


def markdown(layout, cfg, sites, runs: pd.DataFrame, summary: pd.DataFrame,
             policy_name: str) -> str:
    """summary.md."""
    th = cfg.thresholds
    zone = layout.zones[0]
    ok = runs[runs["status"] == "ok"]
    failed = runs[runs["status"] == "failed"]
    engine = ("SUMO's SSM device" if cfg.ssm.engine == "sumo" else
              "atd3-sumo's conflict meter (following, merging and lane-change conflicts, "
              "flat memory; no PET)")
    drift = ok["running_drift"].abs().max() if "running_drift" in ok else math.nan
    lines = [
        f"# Deceleration-zone placement: {layout.name}", "",
        f"The overlay's zone ({zone.length_m:g} m at {zone.speed_mps:g} m/s, obeyed by every "
        f"vehicle) ends the given seconds of driving at its speed before the "
        f"{layout.hotspot.kind} hotspot ({sites.hotspot_start_m:g}-{sites.hotspot_end_m:g} m "
        f"along the corridor), or is removed (no zone). Policy {policy_name}.", "",
        f"**Trust.** {len(ok)} of {len(runs)} runs finished ({len(failed)} failed); seeds "
        f"{_seed_text(cfg.seeds)}. Each seed warmed up once for {cfg.warmup_s:g} s without a "
        f"zone; every placement started from that saved state (the same vehicles at the same "
        f"places), dropped {cfg.settle_s:g} s, then measured {cfg.measured_s:g} s; "
        f"{summary['veh_km'].sum():.0f} veh-km measured in all. Vehicles on the road drifted "
        f"by at most {_p(drift)} of their mean between the first and last third of a "
        f"measured window (occupancy.png).", "", *_stationarity(ok),
        f"Conflicts: {engine}, one per vehicle pair and encounter, counted where they begin "
        f"inside the window: TTC < {th.ttc_s:g} s, DRAC > {th.drac_mps2:g} m/s², PET < "
        f"{th.pet_s:g} s ('conflicts' = any of them), FHWA SSAM's TTC ≤ {th.ssam_ttc_s:g} s "
        f"and PET ≤ {th.ssam_pet_s:g} s, and TET / TIT (Minderhoud & Bovy 2001). Hotspot: "
        f"speed SD over vehicle-steps, hard-braking events (< -3 m/s², a run of steps counts "
        f"once). SUMO's detectors: travel time, time loss and delay (travel time − length / "
        f"{sites.free_speed_mps:.2f} m/s) over {sites.section_start_m:g}-"
        f"{sites.hotspot_end_m:g} m (E3), throughput across {sites.hotspot_end_m:g} m (E1); "
        f"trip delay = tripinfo timeLoss + departDelay of the trips ending in the window, and "
        f"the vehicles waiting to be inserted. Means over seeds with Student-t 95 % "
        f"intervals; differences to no zone paired by seed, with t intervals, exact "
        f"sign-flip p-values and Holm's correction across the placements (a verdict needs "
        f"the interval to exclude 0 and p_holm < {cfg.stats.alpha:g}).", ""]
    endings = []
    for (demand, share), group in summary.groupby(GROUP, sort=False):
        lines += [f"## Demand ×{demand:g}, learned share {share:g}", ""]
        lines += _md_table(
            ["placement", "runs", "veh-km", "conflicts /10⁶ veh-km", "TET s /veh-km",
             "min TTC, s", "collisions", "hotspot hard brakings /1000 veh", "delay, s",
             "trip delay, s", "throughput, veh/h", "learned control"],
            [[r["placement"], f"{r['seeds']}/{r['runs']}", f"{r['veh_km']:.0f}",
              _cell(r, HEADLINE), _cell(r, "tet_s_per_veh_km"), _cell(r, "min_ttc_s"),
              _cell(r, "collisions"), _cell(r, "hotspot_hard_brakings_per_1000_veh"),
              _cell(r, "mean_delay_s"), _cell(r, "trip_delay_s"),
              _ci(r.get("throughput_veh_per_h"), r.get("throughput_veh_per_h_lo"),
                  r.get("throughput_veh_per_h_hi"), 0),
              _cell(r, "learned_control_share")]
             for _, r in group.iterrows()])
        lines += ["", "Against no zone (paired difference, 95 % t interval, p_holm, verdict):",
                  ""]
        ms = [m for m in measures(th) if f"{m.column}_diff" in group]
        zoned = group[group["placement"] != NO_ZONE]
        lines += _md_table(
            ["measure", *zoned["placement"]],
            [[m.label, *(f"{_cell(r, m.column, '_diff')}, p_holm "
                         f"{_p(r.get(m.column + '_p_holm'))}, {r.get(m.column + '_verdict')}"
                         for _, r in zoned.iterrows())] for m in ms])
        rel = zoned.get(f"{HEADLINE}_diff_halfwidth_rel")
        if rel is not None and rel.notna().any():
            lines += ["", f"Half-width of the headline difference's interval, relative to the "
                          f"no-zone mean: {', '.join(f'{p} {v:.0%}' for p, v in zip(zoned['placement'], rel, strict=True) if math.isfinite(v))}."]  # noqa: E501
        lines += ["", paper_line(group), "", power_line(group, cfg.stats), ""]
        endings.append((demand, share, closing_line(group)))
    lines += share_lines(summary)
    if len(failed):
        lines += ["## Failed runs", ""]
        lines += _md_table(["placement", "demand", "share", "seed", "error"],
                           [[r.placement, f"{r.demand_scale:g}", f"{r.share:g}", str(r.seed),
                             r.error.replace("|", "/")] for r in failed.itertuples()])
        lines.append("")
    if len(endings) == 1:
        lines.append(endings[0][2])
    else:
        lines += [f"Demand ×{d:g}, share {s:g}: {text}  " for d, s, text in endings]
    return "\n".join(lines) + "\n"


DRIFT_LIMIT = 0.1
"""A run whose vehicles on the road drift by more than this share of their mean between
the first and last third of its window is not in a steady state."""


def _stationarity(ok: pd.DataFrame) -> list[str]:
    """A warning when some runs were not stationary: vehicles queued to be inserted (the
    demand exceeds what the network carries), or the vehicles on the road drifted (a
    breakdown, a queue building up inside the network)."""
    if ok.empty or "running_drift" not in ok:
        return []
    drifting = ok[ok["running_drift"].abs() > DRIFT_LIMIT]
    backlog = ok[ok["insertion_backlog_at_end_veh"] > 0]
    if drifting.empty and backlog.empty:
        return []
    said = []
    if len(backlog):
        said.append(f"{len(backlog)} of {len(ok)} runs ended with vehicles waiting to be "
                    f"inserted (up to {backlog['insertion_backlog_at_end_veh'].max():.0f}): "
                    "the demand exceeds what the network carries, so they measure a growing "
                    "queue (lower `--demand-scale`)")
    if len(drifting):
        which = ", ".join(f"{r.placement} seed {r.seed}" for r in drifting.itertuples())
        said.append(f"{len(drifting)} of {len(ok)} runs drifted by more than "
                    f"{DRIFT_LIMIT:.0%} in vehicles on the road ({which}): traffic broke down "
                    "or recovered inside the window, so their measures mix two regimes")
    return ["**Not a steady state everywhere.** " + "; ".join(said) + ".", ""]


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
    shown = [m for m in measures(th) if m.column in summary]
    shown = [m for m in shown if m.column in (
        HEADLINE, "ttc_conflicts_per_1e6_veh_km", "drac_conflicts_per_1e6_veh_km",
        "pet_conflicts_per_1e6_veh_km", "min_ttc_s", "hotspot_hard_brakings_per_1000_veh",
        "hotspot_speed_std_mps", "mean_delay_s", "throughput_veh_per_h",
        "tet_s_per_veh_km", "trip_delay_s", "learned_control_share")]
    cols = 4
    rows = -(-len(shown) // cols)
    fig, axes = new_figure(rows, cols, figsize=(16, 3.3 * rows), squeeze=False)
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
                 "means over seeds with 95 % t intervals", fontsize=10)
    fig.tight_layout()
    save_png(fig, path, dpi=110)


def plot_tradeoff(summary: pd.DataFrame, path: Path) -> None:
    """Conflicts per 10⁶ veh-km against section delay, each placement with its intervals."""
    fig, ax = new_figure(figsize=(7, 5))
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
    save_png(fig, path, dpi=110)


def plot_occupancy(occupancy: pd.DataFrame, path: Path) -> None:
    """Vehicles on the road and waiting to be inserted over time, the mean over seeds per
    placement, one panel per demand and share: flat lines mean a stationary run."""
    groups = list(occupancy.groupby(GROUP, sort=False))
    fig, axes = new_figure(len(groups), 2, figsize=(12, 3.3 * len(groups)), squeeze=False)
    for row, ((demand, share), g) in zip(axes, groups, strict=True):
        for placement, p in g.groupby("placement", sort=False):
            mean = p.groupby("time_s")[["running", "waiting"]].mean()
            row[0].plot(mean.index, mean["running"], label=placement, lw=1)
            row[1].plot(mean.index, mean["waiting"], label=placement, lw=1)
        for ax, what in zip(row, ("vehicles on the road", "vehicles waiting to be inserted"),
                            strict=True):
            ax.set_title(f"{what} (demand ×{demand:g}, share {share:g})", fontsize=9)
            ax.set_xlabel("simulated time, s")
            ax.grid(alpha=0.3)
        row[0].legend(fontsize=7)
    fig.suptitle("Stationarity: mean over seeds per placement, from the saved state on",
                 fontsize=10)
    fig.tight_layout()
    save_png(fig, path, dpi=110)


def write_report(out_dir: Path, layout, cfg, sites, runs: pd.DataFrame,
                 occupancy: pd.DataFrame, summary: pd.DataFrame, policy_name: str) -> None:
    """Write every report file into ``out_dir`` (made if missing)."""
    write_text_atomically(out_dir / "placement.csv", runs.to_csv(index=False))
    write_text_atomically(out_dir / "occupancy.csv", occupancy.to_csv(index=False))
    write_text_atomically(out_dir / "summary.csv", summary.to_csv(index=False))
    write_text_atomically(out_dir / "summary.md",
                          markdown(layout, cfg, sites, runs, summary, policy_name))
    if HEADLINE in summary:  # some run finished
        plot_placements(summary, cfg.thresholds, out_dir / "placement.png")
        plot_tradeoff(summary, out_dir / "tradeoff.png")
    if len(occupancy):
        plot_occupancy(occupancy, out_dir / "occupancy.png")
