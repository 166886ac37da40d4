"""Measures of one run of a deceleration-zone study, computed from the run's outputs.

Pure functions over small tables in SI units, so that each can be checked by hand:

- ``fcd``: one row per vehicle per step: time_s, vehicle, type, speed_mps, chainage_m
  (NaN off the main line); :func:`fcd_frame` makes it from SUMO's ``fcd.parquet``;
- ``conflicts``: SSM conflicts already de-duplicated (one per vehicle pair and episode,
  :func:`atd3_sumo.sumo.ssm.read_ssm_conflicts`): begin_s, min_ttc_s, max_drac_mps2,
  pet_s (NaN where SUMO gave no value);
- ``collisions``: time_s, collider, victim (``collisions.csv``);
- ``trace``: the learned drivers' ``traces.parquet``.

Every measure counts only what happens inside the measurement window (the run after its
warm-up): a conflict by its begin time, a passage by the time it crosses its line.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pandas as pd

from atd3_sumo.observation import FEATURES
from atd3_sumo.sumo.ssm import SSAM_PET_S, SSAM_TTC_S
from atd3_sumo.sumo.traces import attention_at

HARD_BRAKING_MPS2 = -3.0
"""A deceleration stronger than this is hard braking, m/s²."""


@dataclass(frozen=True)
class ConflictThresholds:
    """Which de-duplicated SSM conflicts each criterion counts."""

    ttc_s: float = 3.0
    """TTC conflict: minimum TTC below this, s."""
    drac_mps2: float = 3.0
    """DRAC conflict: maximum DRAC above this, m/s²."""
    pet_s: float = 2.0
    """PET conflict: PET below this, s."""
    ssam_ttc_s: float = SSAM_TTC_S
    """FHWA SSAM's default: minimum TTC at or below this, s."""
    ssam_pet_s: float = SSAM_PET_S
    """FHWA SSAM's default: PET at or below this, s."""

    def __post_init__(self):
        values = (self.ttc_s, self.drac_mps2, self.pet_s, self.ssam_ttc_s, self.ssam_pet_s)
        if not all(v > 0 and math.isfinite(v) for v in values):
            raise ValueError(f"conflict thresholds must be positive: {self}")


@dataclass(frozen=True)
class Window:
    """The measurement window of a run, s."""

    start_s: float
    """First instant measured (the end of the warm-up), s."""
    end_s: float
    """End of the run, s."""

    def __post_init__(self):
        if not 0 <= self.start_s < self.end_s:
            raise ValueError(f"the warm-up ({self.start_s} s) must be shorter than the run "
                             f"({self.end_s} s)")

    @property
    def hours(self) -> float:
        """Length of the window, h."""
        return (self.end_s - self.start_s) / 3600.0

    def holds(self, t_s) -> np.ndarray:
        """Whether each time lies inside [start_s, end_s)."""
        t = np.asarray(t_s, dtype=float)
        return (t >= self.start_s) & (t < self.end_s)


@dataclass(frozen=True)
class Sites:
    """Where a placement study measures, by chainage along the main line, m."""

    hotspot_start_m: float
    """Where the hotspot begins, m."""
    hotspot_end_m: float
    """Where it ends: throughput is counted across this line, m."""
    section_start_m: float
    """Travel time and delay are measured from here to ``hotspot_end_m``, m (upstream of
    every zone placed, so every placement's cost falls inside)."""
    free_speed_mps: float
    """Speed that defines delay: section length / this speed is zero delay, m/s."""


def fcd_frame(raw: pd.DataFrame, edge_start_m: dict) -> pd.DataFrame:
    """SUMO's FCD table (timestep_time, vehicle_id, vehicle_type, vehicle_speed,
    vehicle_lane, vehicle_pos) as the ``fcd`` table, chainage from the edges' starts."""
    edge = raw["vehicle_lane"].astype(str).str.rsplit("_", n=1).str[0]
    start = edge.map(edge_start_m).astype(float)
    return pd.DataFrame({
        "time_s": raw["timestep_time"].to_numpy(float),
        "vehicle": raw["vehicle_id"].astype(str).to_numpy(),
        "type": raw["vehicle_type"].astype(str).to_numpy(),
        "speed_mps": raw["vehicle_speed"].to_numpy(float),
        "chainage_m": (start + raw["vehicle_pos"].astype(float)).to_numpy(),
    })


def vehicle_km(fcd: pd.DataFrame, window: Window, dt_s: float) -> float:
    """Distance driven by all vehicles inside the window, km (speed × step summed)."""
    inside = window.holds(fcd["time_s"])
    return float(fcd["speed_mps"].to_numpy()[inside].sum() * dt_s / 1000.0)


def conflict_counts(conflicts: pd.DataFrame, window: Window,
                    th: ConflictThresholds) -> dict[str, int]:
    """Conflicts that begin inside the window, by criterion ('any' = TTC, DRAC or PET)."""
    c = conflicts[window.holds(conflicts["begin_s"])]
    ttc, drac, pet = (c[k].to_numpy(float) for k in ("min_ttc_s", "max_drac_mps2", "pet_s"))
    with np.errstate(invalid="ignore"):  # NaN (no value) meets no criterion
        by = {"ttc": ttc < th.ttc_s, "drac": drac > th.drac_mps2, "pet": pet < th.pet_s}
        ssam = {"ssam_ttc": ttc <= th.ssam_ttc_s, "ssam_pet": pet <= th.ssam_pet_s}
    counts = {k: int(m.sum()) for k, m in {**by, **ssam}.items()}
    counts["any"] = int((by["ttc"] | by["drac"] | by["pet"]).sum())
    return counts


def min_ttc_s(conflicts: pd.DataFrame, window: Window) -> float:
    """Smallest TTC of the conflicts that begin inside the window, s (NaN if none)."""
    ttc = conflicts["min_ttc_s"].to_numpy(float)[window.holds(conflicts["begin_s"])]
    ttc = ttc[np.isfinite(ttc)]
    return float(ttc.min()) if len(ttc) else math.nan


def collision_count(collisions: pd.DataFrame, window: Window) -> int:
    """Colliding vehicle pairs inside the window (a pair in contact for several steps
    counts once)."""
    c = collisions[window.holds(collisions["time_s"])]
    return len({tuple(sorted(p)) for p in zip(c["collider"].astype(str),
                                               c["victim"].astype(str), strict=True)})


def per_1e6_veh_km(count: float, veh_km: float) -> float:
    """A count per million vehicle-kilometres (NaN when nothing was driven)."""
    return count / veh_km * 1e6 if veh_km > 0 else math.nan


def _by_vehicle(fcd: pd.DataFrame) -> tuple[pd.DataFrame, np.ndarray]:
    """FCD sorted by vehicle then time, and whether each row follows a row of the same
    vehicle."""
    f = fcd.sort_values(["vehicle", "time_s"], kind="stable").reset_index(drop=True)
    v = f["vehicle"].to_numpy()
    same = np.zeros(len(f), bool)
    same[1:] = v[1:] == v[:-1]
    return f, same


def crossing_times_s(fcd: pd.DataFrame, x_m: float) -> pd.Series:
    """When each vehicle first reaches chainage ``x_m``, s, interpolated between its two
    rows around it (vehicle -> time); vehicles that never cross from upstream are absent."""
    f, same = _by_vehicle(fcd)
    x, t = f["chainage_m"].to_numpy(float), f["time_s"].to_numpy(float)
    x0, t0 = np.roll(x, 1), np.roll(t, 1)
    with np.errstate(invalid="ignore"):
        hit = same & (x0 < x_m) & (x >= x_m)
    frac = (x_m - x0[hit]) / (x[hit] - x0[hit])
    times = pd.Series(t0[hit] + frac * (t[hit] - t0[hit]), index=f["vehicle"].to_numpy()[hit])
    return times.groupby(level=0).first()


def section_travel(fcd: pd.DataFrame, sites: Sites, window: Window) -> dict:
    """Vehicles that drove the whole section and left it inside the window: how many,
    their mean travel time and mean delay (travel time − length / free speed), s."""
    t_in = crossing_times_s(fcd, sites.section_start_m)
    t_out = crossing_times_s(fcd, sites.hotspot_end_m)
    both = t_in.index.intersection(t_out.index)
    t_out = t_out[both]
    tt = (t_out - t_in[both])[window.holds(t_out)]
    free_s = (sites.hotspot_end_m - sites.section_start_m) / sites.free_speed_mps
    mean = float(tt.mean()) if len(tt) else math.nan
    return {"section_vehicles": int(len(tt)), "mean_travel_time_s": mean,
            "mean_delay_s": mean - free_s}


def throughput_veh_per_h(fcd: pd.DataFrame, x_m: float, window: Window) -> float:
    """Vehicles crossing chainage ``x_m`` inside the window, per hour."""
    return float(window.holds(crossing_times_s(fcd, x_m)).sum() / window.hours)


def hotspot_driving(fcd: pd.DataFrame, sites: Sites, window: Window,
                    hard_mps2: float = HARD_BRAKING_MPS2) -> dict:
    """Inside the hotspot and the window: the standard deviation of speed over all
    vehicle-steps, the vehicles present, and hard-braking *events* (a vehicle's run of
    consecutive steps decelerating harder than ``hard_mps2`` counts once, where it
    begins); acceleration is the change of speed between a vehicle's consecutive rows."""
    f, same = _by_vehicle(fcd)
    v, t = f["speed_mps"].to_numpy(float), f["time_s"].to_numpy(float)
    accel = np.full(len(f), np.nan)
    accel[same] = ((v - np.roll(v, 1)) / (t - np.roll(t, 1)))[same]
    with np.errstate(invalid="ignore"):
        hard = accel < hard_mps2
        x = f["chainage_m"].to_numpy(float)
        here = window.holds(t) & (x >= sites.hotspot_start_m) & (x < sites.hotspot_end_m)
    begins = hard & ~(np.roll(hard, 1) & same)
    vehicles = int(f["vehicle"][here].nunique())
    events = int((begins & here).sum())
    return {"hotspot_vehicles": vehicles,
            "hotspot_speed_std_mps": float(np.std(v[here])) if here.any() else math.nan,
            "hotspot_hard_brakings": events,
            "hotspot_hard_brakings_per_1000_veh": events / vehicles * 1000 if vehicles
            else math.nan}


def learned_driving(trace: pd.DataFrame, sites: Sites, window: Window, history_steps: int,
                    envelope, dt_s: float) -> dict:
    """The learned decisions inside the window: their attention at the hotspot (mass on the
    last 3 steps, entropy), and how many of them, and of their vehicle-km, lie inside the
    policy's training envelope (NaN without one)."""
    tr = trace[window.holds(trace["time_s"])]
    att = attention_at(tr, sites.hotspot_start_m, sites.hotspot_end_m, history_steps)
    learned = tr[tr["control"] == "learned"]
    km = learned["speed_mps"].to_numpy(float) * dt_s / 1000.0
    out = {"hotspot_learned_decisions": att["decisions"],
           "hotspot_last3_mass": _nan(att["mean_last3_mass"]),
           "hotspot_entropy_nats": _nan(att["mean_entropy"]),
           "learned_decisions": int(len(learned)), "learned_veh_km": float(km.sum()),
           "envelope_inside_share": math.nan, "envelope_inside_veh_km": math.nan}
    if envelope is not None and len(learned):
        inside = envelope.contains(learned[list(FEATURES)].to_numpy(float))
        out["envelope_inside_share"] = float(inside.mean())
        out["envelope_inside_veh_km"] = float(km[inside].sum())
    return out


def _nan(value) -> float:
    return math.nan if value is None else float(value)


def run_measures(fcd: pd.DataFrame, conflicts: pd.DataFrame, collisions: pd.DataFrame,
                 trace: pd.DataFrame, sites: Sites, window: Window, th: ConflictThresholds,
                 history_steps: int, envelope, dt_s: float) -> dict:
    """Every measure of one run, as a flat dict (counts, rates per 10⁶ veh-km and per hour,
    SI units)."""
    km = vehicle_km(fcd, window, dt_s)
    out = {"measured_s": window.end_s - window.start_s, "veh_km": km}
    for k, n in conflict_counts(conflicts, window, th).items():
        out[f"{k}_conflicts"] = n
        out[f"{k}_conflicts_per_1e6_veh_km"] = per_1e6_veh_km(n, km)
        out[f"{k}_conflicts_per_h"] = n / window.hours
    out["min_ttc_s"] = min_ttc_s(conflicts, window)
    out["collisions"] = collision_count(collisions, window)
    out["collisions_per_1e6_veh_km"] = per_1e6_veh_km(out["collisions"], km)
    out |= hotspot_driving(fcd, sites, window)
    out |= section_travel(fcd, sites, window)
    out["throughput_veh_per_h"] = throughput_veh_per_h(fcd, sites.hotspot_end_m, window)
    out |= learned_driving(trace, sites, window, history_steps, envelope, dt_s)
    return out
