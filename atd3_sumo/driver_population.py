"""The drivers a driver-conditioned policy knows: one vector z per training driver.

A driver-conditioned actor (:class:`~atd3_sumo.models.actors.AttentionActor` with
``driver_dim`` D > 0) is trained as an auto-decoder: every training driver owns a learned
z in R^D, under a Gaussian prior N(0, I) kept by a penalty on |z|², and a share of the
training rollouts is driven with z = 0, so z = 0 is a trained "unknown driver" (the prior
mean). A policy file keeps the learned vectors, which are the population SUMO draws from
(the empirical set of real drivers, not a fitted distribution: each draw is a driver that
was seen).
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass

import numpy as np

MEAN_DRIVER = "mean"
"""Name of z = 0, the prior mean (the unknown driver), wherever a driver is named."""
PROTOCOLS = ("population", "personal", "oracle")
"""What an evaluation knows of a driver, from nothing to the scored data itself
(:mod:`atd3_sumo.evaluation.driver_protocols`)."""
DRIVER_MODES = ("population", MEAN_DRIVER)
"""How a driver-conditioned policy's learned vehicles get their drivers, unless pinned:
each draws a training driver ('population'), or all are the unknown driver ('mean')."""


@dataclass(frozen=True)
class DriverPopulation:
    """The training drivers' vectors, in a fixed order."""

    driver_ids: tuple[str, ...]
    """Training driver ids (site:period:vehicle), in the order of :attr:`z`."""
    sites: tuple[str, ...]
    """Road of each driver, e.g. 'I-80'."""
    z: np.ndarray
    """Driver vectors, (N, D), float32."""

    def __post_init__(self):
        z = np.asarray(self.z, dtype=np.float32)
        object.__setattr__(self, "z", z)
        if z.ndim != 2 or z.shape[0] != len(self.driver_ids) or z.shape[1] < 1:
            raise ValueError(f"z must be (drivers, D >= 1) with one row per driver id, got "
                             f"{z.shape} for {len(self.driver_ids)} ids")
        if len(self.sites) != len(self.driver_ids):
            raise ValueError("one site per driver id is needed")
        if len(set(self.driver_ids)) != len(self.driver_ids) or MEAN_DRIVER in self.driver_ids:
            raise ValueError(f"driver ids must be unique and not {MEAN_DRIVER!r}")
        if not np.all(np.isfinite(z)):
            raise ValueError("driver vectors must be finite")

    @property
    def dim(self) -> int:
        """D, the length of a driver vector."""
        return int(self.z.shape[1])

    def __len__(self) -> int:
        return len(self.driver_ids)

    def vector(self, driver: str) -> np.ndarray:
        """z of a named training driver, or of :data:`MEAN_DRIVER` (zeros); (D,)."""
        if driver == MEAN_DRIVER:
            return np.zeros(self.dim, dtype=np.float32)
        try:
            return self.z[self.driver_ids.index(driver)]
        except ValueError:
            raise ValueError(f"unknown driver {driver!r}: name one of the policy's "
                             f"{len(self)} training drivers (e.g. {self.driver_ids[0]!r}) or "
                             f"{MEAN_DRIVER!r}") from None

    def draw(self, seed: int, key: str) -> str:
        """One training driver, drawn uniformly, reproducibly from (seed, key) alone: the
        same key (a vehicle id) gets the same driver in every run with that seed."""
        digest = hashlib.sha256(f"{int(seed)}\0{key}".encode()).digest()
        return self.driver_ids[int.from_bytes(digest[:8], "little") % len(self)]

    def sample(self, rng: np.random.Generator, n: int) -> np.ndarray:
        """``n`` vectors drawn with replacement from the drivers, (n, D)."""
        return self.z[rng.integers(0, len(self), size=n)]

    def to_dict(self) -> dict:
        """Plain lists (a policy file is loaded with ``weights_only``)."""
        return {"driver_ids": list(self.driver_ids), "sites": list(self.sites),
                "z": self.z.tolist()}

    @classmethod
    def from_dict(cls, d: dict) -> DriverPopulation:
        """Inverse of :meth:`to_dict`."""
        return cls(tuple(map(str, d["driver_ids"])), tuple(map(str, d["sites"])),
                   np.asarray(d["z"], dtype=np.float32))
