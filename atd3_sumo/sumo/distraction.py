"""Glances away from the road while passing an advertisement segment.

A driver inside an ad segment starts a glance with a hazard per metre driven of
``glances_per_passage / length_m`` (so a full passage draws ``glances_per_passage``
glances on average, whatever the speed); a glance lasts a lognormal time with the
segment's mean and SD, rounded up to whole steps, and may outlast the segment.

- A learned driver perceives nothing new while glancing: its window keeps the stale
  observations and the actor keeps deciding from them (:mod:`atd3_sumo.sumo.controller`).
- A SUMO-driven vehicle gets the SUMO-native counterpart: its driverstate device's
  awareness drops to ``GLANCE_AWARENESS`` during a glance (perception errors of gap and
  speed difference grow as awareness falls) and returns to 1 afterwards.

Each glance process draws from its own seeded generator, in sorted vehicle order, so a
run's glances are reproducible.
"""

from __future__ import annotations

import math

import numpy as np

GLANCE_AWARENESS = 0.1
"""Driverstate awareness of a glancing SUMO driver (SUMO's minAwareness default)."""


class GlanceProcess:
    """Glance state of every vehicle that has entered an ad segment."""

    def __init__(self, segments, dt_s: float, seed: int):
        self.segments = tuple(segments)
        self.dt_s = float(dt_s)
        self.rng = np.random.default_rng(seed)
        self._glance_steps_left: dict[str, int] = {}
        self.glances_started = 0

    def segment_at(self, x_m: float):
        """The ad segment containing chainage ``x_m``, or None."""
        if math.isnan(x_m):
            return None
        return next((a for a in self.segments if a.start_m <= x_m < a.end_m), None)

    def update(self, vehicle: str, x_m: float, speed_mps: float) -> bool:
        """Advance one step for a vehicle at chainage ``x_m``; True while it is glancing."""
        left = self._glance_steps_left.get(vehicle, 0)
        if left > 0:
            self._glance_steps_left[vehicle] = left - 1
            return True
        seg = self.segment_at(x_m)
        if seg is None or seg.glances_per_passage <= 0:
            return False
        hazard = seg.glances_per_passage / seg.length_m * max(speed_mps, 0.0) * self.dt_s
        if self.rng.random() >= -math.expm1(-hazard):
            return False
        sigma2 = math.log1p((seg.glance_sd_s / seg.glance_mean_s) ** 2)
        duration = self.rng.lognormal(math.log(seg.glance_mean_s) - sigma2 / 2, math.sqrt(sigma2))
        self._glance_steps_left[vehicle] = max(math.ceil(duration / self.dt_s), 1) - 1
        self.glances_started += 1
        return True

    def forget(self, vehicle: str) -> None:
        """Drop a vehicle that left the simulation."""
        self._glance_steps_left.pop(vehicle, None)
