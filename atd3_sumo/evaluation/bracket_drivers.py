"""Two trivial drivers that bracket every model: constant speed, and the data itself.

- :class:`ConstantSpeedDriver` keeps a = 0: the floor any model must beat.
- :class:`ObservedReplayDriver` commands the observed accelerations
  a(t) = (V_obs(t+1) - V_obs(t)) / dt: its RMSPE must be ~0, which checks the replay
  environment, the warm-up alignment and the metrics at once.
"""

from __future__ import annotations

import numpy as np

from atd3_sumo.data.episode_set import EpisodeSet
from atd3_sumo.observation import HISTORY_STEPS
from atd3_sumo.physics import observed_accel


class ConstantSpeedDriver:
    """a = 0 m/s² for everyone."""

    def __call__(self, states: np.ndarray) -> np.ndarray:
        return np.zeros(len(states))


class ObservedReplayDriver:
    """Replays the episodes' observed accelerations, one decision row per call.

    Drive exactly these ``episodes`` in order with one call per step (as
    :func:`atd3_sumo.scoring.rollout` does).
    """

    def __init__(self, episodes: EpisodeSet, history: int = HISTORY_STEPS):
        self._accel = observed_accel(np.asarray(episodes.speed_mps, dtype=np.float64),
                                     episodes.dt_s)
        self._row = history - 1

    def __call__(self, states: np.ndarray) -> np.ndarray:
        if len(states) != len(self._accel):
            raise ValueError("ObservedReplayDriver drives exactly the episodes it was made from")
        a = self._accel[:, self._row]
        self._row += 1
        return a
