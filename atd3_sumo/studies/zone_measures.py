"""Measures of one run of a deceleration-zone study, computed from the run's outputs.

Pure functions over small tables in SI units, so that each can be checked by hand:

- ``fcd``: one row per vehicle per step: time_s, vehicle, type, speed_mps, chainage_m
  (NaN off the main line); :func:`fcd_frame` makes it from SUMO's ``fcd.parquet``;
- ``conflicts``: SSM conflicts already de-duplicated (one per vehicle pair and episode,
  :func:`atd3_sumo.sumo.outputs.ssm.read_ssm_conflicts`): begin_s, min_ttc_s, max_drac_mps2,
  pet_s (NaN where SUMO gave no value);
- ``collisions``: time_s, collider, victim (``collisions.csv``);
- ``trace``: the learned drivers' ``traces.parquet``;
- SUMO's own measurements (:mod:`atd3_sumo.sumo.outputs.measurement_outputs`): ``e1`` (vehicles
  past the hotspot's end), ``e3`` (travel time and time loss over the section), ``edges``
  (distance driven per edge over the window), ``trips`` (tripinfo) and ``occupancy``
  (summary output: vehicles running and waiting).

``fcd`` may hold the hotspot's edges only (what the hotspot measures read).

Every measure counts only what happens inside the measurement window (the run after its
warm-up and settling time): a conflict by its begin time, a trip by its arrival, a
detector interval when it lies inside the window.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pandas as pd

from atd3_sumo.sumo.outputs.ssm import SSAM_PET_S, SSAM_TTC_S
from atd3_sumo.sumo.outputs.traces import HANDOVER_REASONS, attention_at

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


def vehicle_km(edges: pd.DataFrame) -> float:
    """Distance driven on every edge over the window (SUMO's edge data, which covers it
    exactly), km."""
    return float((edges["speed_mps"] * edges["sampled_s"]).sum() / 1000.0)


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


def time_exposed(conflicts: pd.DataFrame, window: Window) -> dict:
    """Time-exposed and time-integrated TTC (TET, s; TIT, s²; Minderhoud & Bovy 2001) of
    the conflicts that begin inside the window, summed (NaN when the engine does not
    measure them: SUMO's SSM device)."""
    out = {}
    for col, key in (("tet_s", "tet_s"), ("tit_s2", "tit_s2")):
        values = conflicts[col].to_numpy(float)[window.holds(conflicts["begin_s"])] \
            if col in conflicts else np.array([math.nan])
        out[key] = float(values.sum()) if np.isfinite(values).all() else math.nan
    return out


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


def _inside(intervals: pd.DataFrame, window: Window) -> pd.DataFrame:
    """Detector intervals that lie wholly inside the window."""
    eps = 1e-6
    return intervals[(intervals["begin_s"] >= window.start_s - eps)
                     & (intervals["end_s"] <= window.end_s + eps)]


def throughput_veh_per_h(e1: pd.DataFrame, window: Window) -> float:
    """Vehicles past the induction loops (every lane of the line) inside the window, per
    hour of the intervals counted (NaN without one)."""
    e1 = _inside(e1, window)
    if e1.empty:
        return math.nan
    hours = (e1["end_s"].max() - e1["begin_s"].min()) / 3600.0
    return float(e1["vehicles"].sum() / hours)


def section_travel(e3: pd.DataFrame, sites: Sites, window: Window) -> dict:
    """SUMO's section detector inside the window: vehicles that drove the section, their
    mean travel time and time loss (SUMO's: time lost against each vehicle's own desired
    speed), and the delay against the free speed (travel time − length / free speed), s."""
    e3 = _inside(e3, window)
    e3 = e3[e3["vehicles"] > 0]
    n = float(e3["vehicles"].sum())
    if n == 0:
        return {"section_vehicles": 0, "mean_travel_time_s": math.nan,
                "mean_time_loss_s": math.nan, "mean_delay_s": math.nan}
    w = e3["vehicles"] / n
    travel = float((e3["mean_travel_time_s"] * w).sum())
    free_s = (sites.hotspot_end_m - sites.section_start_m) / sites.free_speed_mps
    return {"section_vehicles": int(n), "mean_travel_time_s": travel,
            "mean_time_loss_s": float((e3["mean_time_loss_s"] * w).sum()),
            "mean_delay_s": travel - free_s}


def trip_delay(trips: pd.DataFrame, occupancy: pd.DataFrame, window: Window) -> dict:
    """Trips that ended inside the window: how many, their mean delay (SUMO's ``timeLoss``
    + ``departDelay``, s, so time spent waiting to be inserted counts); and from the summary
    output the mean number of vehicles waiting to be inserted (the backlog of those not yet
    on the road, whose delay no tripinfo holds yet)."""
    done = trips[window.holds(trips["arrival_s"].fillna(-math.inf))]
    delay = done["time_loss_s"] + done["depart_delay_s"]
    occ = occupancy[window.holds(occupancy["time_s"])]
    return {"trips_ended": int(len(done)),
            "trip_delay_s": float(delay.mean()) if len(done) else math.nan,
            "insertion_backlog_veh": float(occ["waiting"].mean()) if len(occ) else math.nan,
            "insertion_backlog_at_end_veh": float(occupancy["waiting"].iloc[-1])
            if len(occupancy) else math.nan}


def network_occupancy(occupancy: pd.DataFrame, window: Window) -> dict:
    """Vehicles on the road inside the window: their mean, and the drift (mean over the
    window's last third − mean over its first third, relative to the mean; near 0 when the
    run is stationary)."""
    occ = occupancy[window.holds(occupancy["time_s"])]
    if occ.empty:
        return {"running_veh": math.nan, "running_drift": math.nan}
    third = (window.end_s - window.start_s) / 3.0
    t, running = occ["time_s"].to_numpy(float), occ["running"].to_numpy(float)
    first = running[t < window.start_s + third]
    last = running[t >= window.end_s - third]
    mean = float(running.mean())
    drift = (last.mean() - first.mean()) / mean if len(first) and len(last) and mean > 0 \
        else math.nan
    return {"running_veh": mean, "running_drift": float(drift)}


def hotspot_driving(fcd: pd.DataFrame, sites: Sites, window: Window,
                    hard_mps2: float = HARD_BRAKING_MPS2) -> dict:
    """Inside the hotspot and the window: the standard deviation of speed over all
    vehicle-steps, the vehicles present, and hard-braking *events* (a vehicle's run of
    consecutive steps decelerating harder than ``hard_mps2`` counts once, where it
    begins); acceleration is the change of speed between a vehicle's consecutive rows."""
    f, same = _by_vehicle(fcd)
    v, t = f["speed_mps"].to_numpy(float), f["time_s"].to_numpy(float)
    accel = np.full(len(f), np.nan)
    # only between a vehicle's own rows (another vehicle's row at the same time: dt 0)
    accel[same] = (v - np.roll(v, 1))[same] / (t - np.roll(t, 1))[same]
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


def learned_driving(trace: pd.DataFrame, sites: Sites, window: Window,
                    history_steps: int) -> dict:
    """The learned drivers inside the window: their attention at the hotspot (mass on the
    last 3 steps, entropy), and the share of their vehicle-steps under learned control,
    with SUMO's steps by hand-over reason (shares of all learned vehicle-steps)."""
    tr = trace[window.holds(trace["time_s"])]
    att = attention_at(tr, sites.hotspot_start_m, sites.hotspot_end_m, history_steps)
    learned = tr["control"].to_numpy() == "learned"
    out = {"hotspot_learned_decisions": att["decisions"],
           "hotspot_last3_mass": _nan(att["mean_last3_mass"]),
           "hotspot_entropy_nats": _nan(att["mean_entropy"]),
           "learned_vehicle_steps": int(len(tr)),
           "learned_control_share": float(learned.mean()) if len(tr) else math.nan}
    reasons = tr.loc[~learned, "reason"].value_counts()
    for reason in HANDOVER_REASONS:
        out[f"handover_{reason}_share"] = float(reasons.get(reason, 0) / len(tr)) \
            if len(tr) else math.nan
    return out


def _nan(value) -> float:
    return math.nan if value is None else float(value)


@dataclass(frozen=True)
class SumoMeasurements:
    """SUMO's own measurement outputs of one run, as tables
    (:mod:`atd3_sumo.sumo.outputs.measurement_outputs`)."""

    e1: pd.DataFrame
    """Induction loops at the hotspot's end."""
    e3: pd.DataFrame
    """The section detector."""
    edges: pd.DataFrame
    """Edge data over the window."""
    trips: pd.DataFrame
    """Tripinfo, unfinished trips included."""
    occupancy: pd.DataFrame
    """Summary output: vehicles running and waiting."""


def run_measures(fcd: pd.DataFrame, conflicts: pd.DataFrame, collisions: pd.DataFrame,
                 trace: pd.DataFrame, measured: SumoMeasurements, sites: Sites,
                 window: Window, th: ConflictThresholds, history_steps: int) -> dict:
    """Every measure of one run, as a flat dict (counts, rates per 10⁶ veh-km and per hour,
    TET and TIT per veh-km, SI units)."""
    km = vehicle_km(measured.edges)
    out = {"measured_s": window.end_s - window.start_s, "veh_km": km}
    for k, n in conflict_counts(conflicts, window, th).items():
        out[f"{k}_conflicts"] = n
        out[f"{k}_conflicts_per_1e6_veh_km"] = per_1e6_veh_km(n, km)
        out[f"{k}_conflicts_per_h"] = n / window.hours
    for k, v in time_exposed(conflicts, window).items():
        out[k] = v
        out[f"{k}_per_veh_km"] = v / km if km > 0 else math.nan
    out["min_ttc_s"] = min_ttc_s(conflicts, window)
    out["collisions"] = collision_count(collisions, window)
    out["collisions_per_1e6_veh_km"] = per_1e6_veh_km(out["collisions"], km)
    out |= hotspot_driving(fcd, sites, window)
    out |= section_travel(measured.e3, sites, window)
    out["throughput_veh_per_h"] = throughput_veh_per_h(measured.e1, window)
    out |= trip_delay(measured.trips, measured.occupancy, window)
    out |= network_occupancy(measured.occupancy, window)
    out |= learned_driving(trace, sites, window, history_steps)
    return out
