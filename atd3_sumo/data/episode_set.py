"""Fixed-length car-following episodes as aligned numpy arrays (SI units).

Every per-step array has shape (N episodes, L steps) and row i of every array describes the
same episode; step spacing is ``dt_s``. The gap is bumper to bumper.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass, fields
from pathlib import Path

import numpy as np

STEP_ARRAYS = (
    "speed_mps",
    "leader_speed_mps",
    "gap_m",
    "accel_mps2",
    "position_m",
    "leader_position_m",
)
EPISODE_ARRAYS = ("episode_id", "driver_id", "site", "source", "t0_s")


@dataclass(frozen=True)
class EpisodeSet:
    """N episodes of L steps each."""

    speed_mps: np.ndarray
    """Follower speed, m/s, (N, L)."""
    leader_speed_mps: np.ndarray
    """Leader speed, m/s, (N, L)."""
    gap_m: np.ndarray
    """Bumper-to-bumper gap (leader rear minus follower front), m, (N, L)."""
    accel_mps2: np.ndarray
    """Follower acceleration, m/s², (N, L): recorded where the source has it, else the
    forward difference of speed (the pair table's accel_source column says which)."""
    position_m: np.ndarray
    """Follower front-bumper position along the road, m, (N, L)."""
    leader_position_m: np.ndarray
    """Leader front-bumper position along the road, m, (N, L)."""
    episode_id: np.ndarray
    """Unique episode name, str, (N,)."""
    driver_id: np.ndarray
    """Driver identity (site:period:vehicle), str, (N,): the unit of the train/test split."""
    site: np.ndarray
    """Road, e.g. 'I-80' or 'US-101', str, (N,)."""
    source: np.ndarray
    """Source layout the episode came from, str, (N,)."""
    t0_s: np.ndarray
    """Time of the first step in the source's clock, s, (N,)."""
    dt_s: float = 0.1
    """Step length, s."""

    def __post_init__(self):
        shape = np.shape(self.speed_mps)
        if len(shape) != 2:
            raise ValueError(f"per-step arrays must be (N, L), got {shape}")
        for name in STEP_ARRAYS:
            if np.shape(getattr(self, name)) != shape:
                raise ValueError(f"{name} has shape {np.shape(getattr(self, name))}, want {shape}")
        for name in EPISODE_ARRAYS:
            if np.shape(getattr(self, name)) != shape[:1]:
                raise ValueError(
                    f"{name} has shape {np.shape(getattr(self, name))}, want {shape[:1]}"
                )

    @property
    def dv_mps(self) -> np.ndarray:
        """ΔV = V_L - V_F, m/s, (N, L)."""
        return self.leader_speed_mps - self.speed_mps

    @property
    def n_steps(self) -> int:
        """L, steps per episode."""
        return int(np.shape(self.speed_mps)[1])

    def __len__(self) -> int:
        return int(np.shape(self.speed_mps)[0])

    def digest(self) -> str:
        """SHA-256 of the per-step arrays and episode ids: names exactly this data."""
        h = hashlib.sha256()
        for name in (*STEP_ARRAYS, "episode_id"):
            h.update(np.ascontiguousarray(getattr(self, name)).astype(str if name == "episode_id"
                                                                       else np.float64).tobytes())
        return h.hexdigest()

    def subset(self, index) -> EpisodeSet:
        """Episodes selected by an index array or boolean mask."""
        index = np.asarray(index)
        kw = {f.name: getattr(self, f.name)[index] for f in fields(self) if f.name != "dt_s"}
        return EpisodeSet(**kw, dt_s=self.dt_s)

    def steps(self, start: int, stop: int | None = None) -> EpisodeSet:
        """Rows ``start`` .. ``stop`` - 1 of every episode (the clock moves with ``start``)."""
        stop = self.n_steps if stop is None else stop
        if not 0 <= start < stop <= self.n_steps:
            raise ValueError(f"rows {start}..{stop} are not inside episodes of "
                             f"{self.n_steps} rows")
        kw = {name: getattr(self, name)[:, start:stop] for name in STEP_ARRAYS}
        kw |= {name: getattr(self, name) for name in EPISODE_ARRAYS}
        kw["t0_s"] = self.t0_s + start * self.dt_s
        return EpisodeSet(**kw, dt_s=self.dt_s)

    def where_site(self, site: str) -> EpisodeSet:
        """Episodes of one site."""
        return self.subset(self.site == site)

    @classmethod
    def concat(cls, sets: list[EpisodeSet]) -> EpisodeSet:
        """Join episode sets of the same length and step."""
        if not sets:
            raise ValueError("nothing to concatenate")
        if len({s.n_steps for s in sets}) > 1 or len({s.dt_s for s in sets}) > 1:
            raise ValueError("episode sets differ in length or step")
        kw = {
            f.name: np.concatenate([getattr(s, f.name) for s in sets])
            for f in fields(cls)
            if f.name != "dt_s"
        }
        return cls(**kw, dt_s=sets[0].dt_s)

    def save(self, path: str | Path) -> None:
        """Write to a compressed .npz file."""
        arrays = {f.name: getattr(self, f.name) for f in fields(self) if f.name != "dt_s"}
        for name in EPISODE_ARRAYS[:-1]:
            arrays[name] = np.asarray(arrays[name]).astype(str)
        np.savez_compressed(path, dt_s=np.float64(self.dt_s), **arrays)

    @classmethod
    def load(cls, path: str | Path) -> EpisodeSet:
        """Read a file written by :meth:`save`."""
        with np.load(path, allow_pickle=False) as z:
            missing = [f.name for f in fields(cls) if f.name not in z.files]
            if missing:
                raise ValueError(f"{path}: not an episode file, missing {missing}")
            kw = {f.name: z[f.name] for f in fields(cls) if f.name != "dt_s"}
            return cls(**kw, dt_s=float(z["dt_s"]))
