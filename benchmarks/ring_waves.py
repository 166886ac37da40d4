"""Stop-and-go waves on the ring: learned drivers alone (share 1) against SUMO's IDM (share 0).

A car-following model must also make the right traffic. On a ring without any bottleneck,
dense traffic breaks into stop-and-go waves whose jam fronts travel upstream at roughly
15-20 km/h (Sugiyama et al. 2008, 22 vehicles on 230 m; Treiber & Kesting, *Traffic Flow
Dynamics*, ch. 18). This script runs the ring scenario twice with the same seed and
duration (every vehicle learned, then every vehicle SUMO's IDM), reads each run's FCD
output and measures, after a transient:

- the speed field: every step, the vehicles' speeds interpolated around the ring (periodic)
  onto a regular grid of positions;
- whether waves form: the spread of speeds around the ring (SD over positions, averaged
  over time) of at least ``WAVE_SD_MPS``; stop-and-go when, in addition, the slowest point
  of the ring runs under ``STOP_SPEED_MPS`` on average;
- the wave speed: how far the speed pattern moves in a time lag, from the circular
  cross-correlation of the field with itself a lag later, over a range of lags; a line
  through the origin fitted to shift against lag gives the speed (negative = upstream,
  against the driving direction).

Writes ``ring_waves.json`` (both figures) into --out and the space-time plot to --figure.

    .venv/bin/python benchmarks/ring_waves.py [--policy P] [--duration 600] [--transient 180]
        [--out runs/ring_waves] [--figure docs/figures/ring_spacetime.png]
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import pandas as pd

SHIPPED = Path(__file__).resolve().parents[1] / "policies" / "atd3_ngsim.pt"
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


def plot(fields: dict, measures: dict, path: Path) -> None:
    """Space-time speed fields side by side (time across, position along the ring up)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(fields), figsize=(6 * len(fields), 4), sharey=True)
    vmax = max(float(f[2].max()) for f in fields.values())
    for ax, (name, (times, grid, field)) in zip(np.atleast_1d(axes), fields.items(),
                                                strict=True):
        image = ax.imshow(field.T, origin="lower", aspect="auto", cmap="RdYlGn", vmin=0,
                          vmax=vmax, extent=(times[0], times[-1], grid[0], grid[-1]))
        m = measures[name]
        wave = (f"waves travel {m['wave_speed_kmh']:+.1f} km/h" if m["waves"]
                else "no waves")
        ax.set_title(f"{name}: mean {m['mean_speed_mps']:.2f} m/s, SD around the ring "
                     f"{m['speed_sd_mps']:.2f} m/s\n{wave}", fontsize=9)
        ax.set_xlabel("time, s")
    np.atleast_1d(axes)[0].set_ylabel("position along the ring, m (driving direction up)")
    fig.colorbar(image, ax=axes, label="speed, m/s")
    fig.savefig(path, dpi=110, bbox_inches="tight")
    plt.close(fig)


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--policy", type=Path, default=SHIPPED, help="policy of the learned "
                    "drivers (default: the shipped one)")
    ap.add_argument("--scenario", default="ring", help="ring scenario (default: ring)")
    ap.add_argument("--duration", type=float, default=600.0, help="simulated s (default 600)")
    ap.add_argument("--transient", type=float, default=180.0,
                    help="s dropped at the start of each run (default 180)")
    ap.add_argument("--seed", type=int, default=0, help="seed (default 0)")
    ap.add_argument("--out", type=Path, default=Path("runs/ring_waves"), help="output folder")
    ap.add_argument("--figure", type=Path, default=None,
                    help="space-time plot (default: OUT/ring_spacetime.png)")
    args = ap.parse_args(argv)
    if not 0 <= args.transient < args.duration:
        raise SystemExit("--transient must lie in [0, --duration)")
    from atd3_sumo.policy_file import load_policy
    from atd3_sumo.sumo.geometry import Corridor
    from atd3_sumo.sumo.runner import RunConfig, run_scenario
    from atd3_sumo.sumo.scenario import load_scenario

    scenario = load_scenario(args.scenario)
    corridor = Corridor.of(scenario)
    policy = load_policy(args.policy)
    measures, fields = {}, {}
    for name, share in (("learned", 1.0), ("SUMO IDM", 0.0)):
        run_dir = args.out / ("learned" if share else "idm")
        run_scenario(scenario, policy, run_dir, RunConfig(seed=args.seed, share=share,
                                                          duration_s=args.duration,
                                                          progress=False))
        measures[name], fields[name] = measure_run(run_dir, corridor, args.transient)
    report = {"scenario": scenario.name, "circumference_m": corridor.total_m,
              "vehicles": sum(g.count for g in scenario.initial_vehicles),
              "policy": str(args.policy), "seed": args.seed, "duration_s": args.duration,
              "transient_s": args.transient, "wave_sd_threshold_mps": WAVE_SD_MPS,
              "stop_speed_mps": STOP_SPEED_MPS, "learned": measures["learned"],
              "idm": measures["SUMO IDM"]}
    (args.out / "ring_waves.json").write_text(json.dumps(report, indent=2) + "\n")
    figure = args.figure or args.out / "ring_spacetime.png"
    figure.parent.mkdir(parents=True, exist_ok=True)
    plot(fields, measures, figure)
    print(f"{scenario.name}: {report['vehicles']} vehicles on {corridor.total_m:.0f} m, "
          f"{args.duration:g} s, transient {args.transient:g} s dropped")
    print(f"{'drivers':10s} {'mean m/s':>9s} {'SD m/s':>7s} {'jam m/s':>8s} {'waves':>6s} "
          f"{'stop&go':>8s} {'wave km/h':>10s} {'fit R2':>7s}")
    for name, m in measures.items():
        print(f"{name:10s} {m['mean_speed_mps']:9.2f} {m['speed_sd_mps']:7.2f} "
              f"{m['jam_speed_mps']:8.2f} {str(m['waves']):>6s} {str(m['stop_and_go']):>8s} "
              f"{m['wave_speed_kmh']:10.1f} {m['wave_fit_r2']:7.3f}")
    print(f"wrote {args.out / 'ring_waves.json'}, {figure}")


if __name__ == "__main__":
    main()
