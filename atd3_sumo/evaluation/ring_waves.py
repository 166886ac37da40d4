"""Stop-and-go waves on a ring road, measured from a run's FCD output.

On a ring without any bottleneck, dense traffic breaks into stop-and-go waves whose jam
fronts travel upstream at roughly 15-20 km/h (Sugiyama et al. 2008, 22 vehicles on 230 m;
Treiber & Kesting, *Traffic Flow Dynamics*, ch. 18). After a transient, measured are:

- the speed field: every step, the vehicles' speeds interpolated around the ring (periodic)
  onto a regular grid of positions;
- whether waves form: the spread of speeds around the ring (SD over positions, averaged
  over time) of at least ``WAVE_SD_MPS``; stop-and-go when, in addition, the slowest point
  of the ring runs under ``STOP_SPEED_MPS`` on average;
- the wave speed: how far the speed pattern moves in a time lag, from the circular
  cross-correlation of the field with itself a lag later, over a range of lags; a line
  through the origin fitted to shift against lag gives the speed (negative = upstream,
  against the driving direction).

``benchmarks/ring_waves.py`` compares learned drivers with SUMO's IDM by these measures.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

WAVE_SD_MPS = 0.5
"""Speed spread around the ring (SD over positions, time-averaged) from which the flow is
said to carry waves, m/s."""
STOP_SPEED_MPS = 1.0
"""Waves are stop-and-go when the slowest point of the ring is under this on average, m/s."""
MPS_TO_KMH = 3.6


def ring_positions(fcd: pd.DataFrame, corridor) -> pd.DataFrame:
    """FCD rows as (time_s, vehicle, x_m, speed_mps), x_m the position along the ring."""
    edge = fcd["vehicle_lane"].str.rsplit("_", n=1).str[0]
    start = edge.map(corridor.edge_start_m)
    if start.isna().any():
        raise ValueError(f"FCD rows off the ring's main line: {sorted(set(edge[start.isna()]))}")
    return pd.DataFrame({"time_s": fcd["timestep_time"].to_numpy(),
                         "vehicle": fcd["vehicle_id"].to_numpy(),
                         "x_m": (start + fcd["vehicle_pos"]).to_numpy() % corridor.total_m,
                         "speed_mps": fcd["vehicle_speed"].to_numpy()})


def speed_field(time_s, x_m, speed_mps, circumference_m: float, dx_m: float = 1.0):
    """Speeds interpolated around the ring at every time: (times (nt,), grid (nx,) m,
    field (nt, nx) m/s). Between two vehicles the speed is linear in position."""
    t = np.asarray(time_s, dtype=np.float64)
    x = np.mod(np.asarray(x_m, dtype=np.float64), circumference_m)
    v = np.asarray(speed_mps, dtype=np.float64)
    grid = np.arange(0.0, circumference_m, dx_m)
    order = np.lexsort((x, t))
    t, x, v = t[order], x[order], v[order]
    times, first = np.unique(t, return_index=True)
    bounds = [*first[1:], len(t)]
    field = np.empty((len(times), len(grid)))
    for k, (a, b) in enumerate(zip(first, bounds, strict=True)):
        field[k] = np.interp(grid, x[a:b], v[a:b], period=circumference_m)
    return times, grid, field


def wave_speed(field: np.ndarray, dx_m: float, dt_s: float, lags_s=(1, 2, 3, 4, 5, 6),
               max_speed_mps: float = 15.0) -> dict:
    """Drift speed of the pattern of a periodic space-time field (nt, nx), m/s.

    For each lag, the best shift (with sub-cell parabolic refinement) of the circular
    cross-correlation between the field's anomalies at t and t + lag, averaged over t,
    searched within ``max_speed_mps`` * lag; the speed is the slope of a line through the
    origin fitted to shift against lag, ``r2`` its coefficient of determination.
    """
    anomaly = field - field.mean(axis=1, keepdims=True)
    spectrum = np.fft.rfft(anomaly, axis=1)
    nx = field.shape[1]
    lags, shifts = [], []
    for lag_s in lags_s:
        k = int(round(lag_s / dt_s))
        if k <= 0 or k >= len(field):
            continue
        # corr[s] = mean_t sum_x a_t(x) a_{t+lag}(x + s): a pattern moving at c peaks at c*lag
        corr = np.fft.irfft((np.conj(spectrum[:-k]) * spectrum[k:]).mean(axis=0), n=nx)
        reach = min(int(max_speed_mps * k * dt_s / dx_m), nx // 2 - 1)
        cells = np.arange(-reach, reach + 1)
        values = corr[cells % nx]
        j = int(np.argmax(values))
        offset = 0.0
        if 0 < j < len(cells) - 1:
            lo, mid, hi = values[j - 1], values[j], values[j + 1]
            denominator = lo - 2 * mid + hi
            offset = 0.5 * (lo - hi) / denominator if denominator < 0 else 0.0
        lags.append(k * dt_s)
        shifts.append((cells[j] + offset) * dx_m)
    lags_a, shifts_a = np.asarray(lags), np.asarray(shifts)
    if len(lags_a) == 0:
        raise ValueError("no usable lag: the field is shorter than the smallest lag")
    speed = float(lags_a @ shifts_a / (lags_a @ lags_a))
    residual = float(((shifts_a - speed * lags_a) ** 2).sum())
    spread = float(((shifts_a - shifts_a.mean()) ** 2).sum())
    return {"speed_mps": speed, "r2": 1.0 - residual / spread if spread > 0 else float("nan"),
            "lags_s": lags_a.tolist(), "shifts_m": shifts_a.tolist()}


def wave_measures(field: np.ndarray, dx_m: float, dt_s: float) -> dict:
    """Waves or not, stop-and-go or not, and their speed (NaN without waves)."""
    sd = float(field.std(axis=1).mean())
    jam = float(field.min(axis=1).mean())
    waves = sd >= WAVE_SD_MPS
    out = {"mean_speed_mps": float(field.mean()), "speed_sd_mps": sd,
           "jam_speed_mps": jam, "waves": bool(waves),
           "stop_and_go": bool(waves and jam < STOP_SPEED_MPS),
           "wave_speed_mps": float("nan"), "wave_speed_kmh": float("nan"),
           "wave_fit_r2": float("nan")}
    if waves:
        w = wave_speed(field, dx_m, dt_s)
        out |= {"wave_speed_mps": w["speed_mps"], "wave_speed_kmh": w["speed_mps"] * MPS_TO_KMH,
                "wave_fit_r2": w["r2"]}
    return out


def measure_run(run_dir: Path, corridor, transient_s: float, dx_m: float = 1.0):
    """(measures, (times, grid, field)) of a run folder's FCD after ``transient_s``."""
    fcd = pd.read_parquet(run_dir / "fcd.parquet")
    pos = ring_positions(fcd[fcd["timestep_time"] >= transient_s], corridor)
    if pos.empty:
        raise ValueError(f"{run_dir}: no FCD row after the {transient_s} s transient")
    times, grid, field = speed_field(pos["time_s"], pos["x_m"], pos["speed_mps"],
                                     corridor.total_m, dx_m)
    dt = float(np.median(np.diff(times))) if len(times) > 1 else 0.1
    return wave_measures(field, dx_m, dt), (times, grid, field)
