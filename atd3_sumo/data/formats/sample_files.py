"""Small synthetic source files in each layout, for loader tests and examples.

Trajectories are smooth and self-consistent: positions are the trapezoid integral of the
speeds, so a correct loader finds no splice and speed / (Δposition/Δt) = 1 in SI.
(:mod:`atd3_sumo.data.synthetic` makes ready episodes instead; this module makes files.)
"""

from __future__ import annotations

import gzip
from pathlib import Path

import numpy as np
import pandas as pd

from atd3_sumo.units import DT_S, FT_TO_M, MPH_TO_MPS

FT_PER_M = 1.0 / FT_TO_M


def platoon(
    n_rows: int,
    n_vehicles: int = 2,
    gap_m: float = 20.0,
    length_m: float = 4.5,
    seed: int = 0,
    speed_mps: float = 12.0,
) -> dict[str, np.ndarray]:
    """SI trajectories of a single-lane platoon, leader first: arrays (n_vehicles, n_rows).

    Keys 'position_m' (front bumper), 'speed_mps', 'accel_mps2' (forward difference, last
    step repeated), 't_s' (n_rows,). Vehicle k starts ``gap_m`` bumper to bumper behind
    vehicle k-1; every vehicle is ``length_m`` long; speeds wander within ``speed_mps`` ±
    0.5 m/s, so gaps stay within gap_m ± 5 m.
    """
    rng = np.random.default_rng(seed)
    t = np.arange(n_rows) * DT_S
    speed = speed_mps + 0.5 * np.sin(0.2 * t + rng.uniform(0, 2 * np.pi, size=(n_vehicles, 1)))
    start = -np.arange(n_vehicles)[:, None] * (gap_m + length_m)
    step = 0.5 * (speed[:, 1:] + speed[:, :-1]) * DT_S
    position = start + np.concatenate([np.zeros((n_vehicles, 1)), np.cumsum(step, 1)], 1)
    accel = np.diff(speed, axis=1) / DT_S
    accel = np.concatenate([accel, accel[:, -1:]], axis=1)
    return {"t_s": t, "position_m": position, "speed_mps": speed, "accel_mps2": accel}


def write_reconstructed(
    path: Path,
    n_rows: int = 500,
    length_m: float = 4.5,
    t0_s: float = 10.0,
    seed: int = 0,
    speed_mps: float = 12.0,
    m_per_unit: float = FT_TO_M,
) -> Path:
    """A reconstructed I-80 pair file (feet, ft/s, ft/s²; net spacing; dv = v_F - v_L), or
    the same columns in another length unit (``m_per_unit`` 1: metres, as OpenACC's)."""
    p = platoon(n_rows, 2, length_m=length_m, seed=seed, speed_mps=speed_mps)
    (x_l, x_f), (v_l, v_f), (a_l, a_f) = (
        p[k] * (1.0 / m_per_unit) for k in ("position_m", "speed_mps", "accel_mps2")
    )
    length_u = length_m * (1.0 / m_per_unit)
    pd.DataFrame(
        {
            "t": np.round(t0_s + p["t_s"], 6),
            "x_follower": x_f,
            "v_follower": v_f,
            "a_follower": a_f,
            "x_leader": x_l,
            "v_leader": v_l,
            "a_leader": a_l,
            "leader_length": length_u,
            "spacing": x_l - x_f - length_u,
            "dv": v_f - v_l,
        }
    ).to_csv(path, index=False)
    return Path(path)


def write_us101(path: Path, n_rows: int = 500, length_m: float = 4.5, seed: int = 0) -> Path:
    """An ATD3 reference file: header a,b,c,d = x_F (m), v_F (mph), x_L (m), v_L (mph)."""
    p = platoon(n_rows, 2, length_m=length_m, seed=seed)
    (x_l, x_f), (v_l, v_f) = p["position_m"], p["speed_mps"] / MPH_TO_MPS
    pd.DataFrame({"a": x_f, "b": v_f, "c": x_l, "d": v_l}).to_csv(path, index=False)
    return Path(path)


def write_raw_ngsim(
    path: Path, n_rows: int = 300, n_vehicles: int = 3, length_m: float = 5.0, full: bool = True
) -> Path:
    """Raw NGSIM rows of a single-lane platoon (vehicle 1 leads 2, 2 leads 3, ...), in feet.

    Frames start at 100 (t = 10 s). ``full=True`` writes the full official column layout
    (Local_X, v_Length, ...); otherwise the subset Vehicle_ID, Frame_ID, Local_Y, v_Vel,
    v_Acc, Lane_ID, Preceding, Following.
    """
    p = platoon(n_rows, n_vehicles, length_m=length_m)
    ids = np.arange(1, n_vehicles + 1)
    frames = np.tile(np.arange(n_rows) + 100, n_vehicles)
    rows = pd.DataFrame(
        {
            "Vehicle_ID": np.repeat(ids, n_rows),
            "Frame_ID": frames,
            "Total_Frames": n_rows,
            "Global_Time": frames * 100,
            "Local_X": 6.0,
            "Local_Y": (p["position_m"] * FT_PER_M + 500.0).ravel(),
            "Global_X": 0.0,
            "Global_Y": 0.0,
            "v_Length": length_m * FT_PER_M,
            "v_Width": 6.0,
            "v_Class": 2,
            "v_Vel": (p["speed_mps"] * FT_PER_M).ravel(),
            "v_Acc": (p["accel_mps2"] * FT_PER_M).ravel(),
            "Lane_ID": 2,
            "Preceding": np.repeat(ids - 1, n_rows),
            "Following": np.repeat(np.where(ids < n_vehicles, ids + 1, 0), n_rows),
            "Space_Headway": 0.0,
            "Time_Headway": 0.0,
        }
    )
    if not full:
        subset = ["Vehicle_ID", "Frame_ID", "Local_Y", "v_Vel", "v_Acc", "Lane_ID"]
        rows = rows[[*subset, "Preceding", "Following"]]
    rows.to_csv(path, index=False)
    return Path(path)


def openacc_rows(n_rows: int = 500, n_vehicles: int = 3, speed_mps: float = 30.0,
                 t0_s: float = 1000.0, seed: int = 0) -> pd.DataFrame:
    """Data rows of an OpenACC campaign file (SI): a platoon on a straight road heading
    30° north of east, every driver ``Human``; edit them, then :func:`write_openacc`."""
    p = platoon(n_rows, n_vehicles, speed_mps=speed_mps, seed=seed)
    east, north = np.cos(np.pi / 6), np.sin(np.pi / 6)
    columns: dict[str, np.ndarray | float | str] = {"Time": np.round(t0_s + p["t_s"], 6)}
    for i in range(n_vehicles):
        x, v = p["position_m"][i], p["speed_mps"][i]
        for name, value in (("Speed", v), ("Lat", 0.79), ("Lon", 0.15), ("Alt", 290.0),
                            ("E", x * east), ("N", x * north), ("U", 0.0), ("VE", v * east),
                            ("VN", v * north), ("VU", 0.0)):
            columns[f"{name}{i + 1}"] = value
    for i in range(1, n_vehicles):
        columns[f"IVS{i}"] = p["position_m"][i - 1] - p["position_m"][i] - 4.5
    for i in range(1, n_vehicles + 1):
        columns[f"Driver{i}"] = "Human"
    return pd.DataFrame(columns)


def write_openacc(path: Path, rows: pd.DataFrame, acc: int = 0) -> Path:
    """An OpenACC campaign file: the 5 metadata rows (padded with empty fields to the
    data's width, as OpenACC's are), then ``rows``; gzipped when ``path`` ends in '.gz'.
    A row of NaN becomes a row of empty cells."""
    width = rows.shape[1]
    n = sum(c.startswith("Speed") for c in rows.columns)
    meta = [["Date", "28", "2", "2019"], ["Vehicle_order", *(f"car{i}" for i in range(1, n + 1))],
            ["Number_of_vehicles", str(n)], ["ACC", str(acc)], ["Distance_setting", "min"]]
    text = "".join(",".join(m + [""] * (width - len(m))) + "\n" for m in meta)
    text += rows.to_csv(index=False)
    with (gzip.open(path, "wt") if str(path).endswith(".gz") else open(path, "w")) as f:
        f.write(text)
    return Path(path)


def write_plain(path: Path, n_rows: int = 500, drivers: tuple[str, ...] = ("anna",),
                speed_mps: float = 12.0, dt_s: float = DT_S, seed: int = 0) -> Path:
    """A plain leader-follower file (SI names and units), one pair per driver, with the
    optional leader, acceleration, position and leader-length columns; rows ``dt_s``
    apart (other than 0.1 s only to test that such a file is refused)."""
    parts = []
    for k, driver in enumerate(drivers):
        p = platoon(n_rows, 2, speed_mps=speed_mps, seed=seed + k)
        (x_l, x_f), (v_l, v_f) = p["position_m"], p["speed_mps"]
        parts.append(pd.DataFrame({
            "driver": driver,
            "t_s": np.round(np.arange(n_rows) * dt_s, 6),
            "follower_speed_mps": v_f,
            "leader_speed_mps": v_l,
            "gap_m": x_l - x_f - 4.5,
            "leader": f"car-ahead-of-{driver}",
            "follower_accel_mps2": p["accel_mps2"][1],
            "follower_position_m": x_f,
            "leader_position_m": x_l,
            "leader_length_m": 4.5,
        }))
    pd.concat(parts).to_csv(path, index=False)
    return Path(path)
