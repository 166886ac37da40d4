"""Glances away from the road while passing an advertisement segment.

A driver inside an ad segment starts a glance with a hazard per metre driven of
``glances_per_passage / length_m`` (so a full passage draws ``glances_per_passage``
glances on average, whatever the speed); a glance lasts a lognormal time with the
segment's mean and SD, rounded up to whole steps, and may outlast the segment.

- A learned driver perceives nothing new while glancing: its window keeps the stale
  observations and the actor keeps deciding from them (:mod:`atd3_sumo.sumo.control.controller`).
- A SUMO-driven vehicle gets the SUMO-native counterpart: its driverstate device's
  awareness drops to ``GLANCE_AWARENESS`` during a glance (perception errors of gap and
  speed difference grow as awareness falls) and returns to 1 afterwards.

Each glance process draws from its own seeded generator, in sorted vehicle order, so a
run's glances are reproducible. The SUMO side keeps its glance state here, per vehicle
(:meth:`GlanceProcess.update`); the learned drivers' controller keeps it in its slot arrays
and draws through :meth:`GlanceProcess.start`.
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

    def segment_at(self, x_m: float, lane_index: int):
        """The ad segment containing chainage ``x_m`` seen from lane ``lane_index``, or
        None."""
        if math.isnan(x_m):
            return None
        return next((a for a in self.segments if a.start_m <= x_m < a.end_m
                     and a.lane_index in (None, lane_index)), None)

    def segment_index(self, x_m: np.ndarray, lane_index: np.ndarray) -> np.ndarray:
        """Index of the (first) ad segment containing each chainage and seen from each lane
        index, -1 where none."""
        x = np.asarray(x_m, dtype=np.float64)
        index = np.full(x.shape, -1)
        for k in range(len(self.segments) - 1, -1, -1):  # the first match wins
            a = self.segments[k]
            seen = True if a.lane_index is None else np.asarray(lane_index) == a.lane_index
            index[(x >= a.start_m) & (x < a.end_m) & seen] = k
        return index

    def start(self, segment, speed_mps: float) -> int:
        """Draw whether a driver in ``segment`` at ``speed_mps`` starts a glance this step:
        its length in steps (>= 1), or 0 for none."""
        if segment.glances_per_passage <= 0:
            return 0
        hazard = segment.glances_per_passage / segment.length_m * max(speed_mps, 0.0) \
            * self.dt_s
        if self.rng.random() >= -math.expm1(-hazard):
            return 0
        sigma2 = math.log1p((segment.glance_sd_s / segment.glance_mean_s) ** 2)
        duration = self.rng.lognormal(math.log(segment.glance_mean_s) - sigma2 / 2,
                                      math.sqrt(sigma2))
        self.glances_started += 1
        return max(math.ceil(duration / self.dt_s), 1)

    def update(self, vehicle: str, x_m: float, lane_index: int, speed_mps: float) -> bool:
        """Advance one step for a vehicle at chainage ``x_m`` on lane ``lane_index``; True
        while it is glancing."""
        left = self._glance_steps_left.get(vehicle, 0)
        if left > 0:
            self._glance_steps_left[vehicle] = left - 1
            return True
        seg = self.segment_at(x_m, lane_index)
        steps = 0 if seg is None else self.start(seg, speed_mps)
        if steps:
            self._glance_steps_left[vehicle] = steps - 1
        return steps > 0

    def forget(self, vehicle: str) -> None:
        """Drop a vehicle that left the simulation."""
        self._glance_steps_left.pop(vehicle, None)
