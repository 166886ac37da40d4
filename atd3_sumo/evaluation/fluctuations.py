"""How much of the leader's speed fluctuations a follower passes on, in closed-loop replay.

A follower that moves less than its leader over a second damps the leader's disturbance;
NGSIM's drivers pass on about as much as their leaders move (I-80: 1.02). The measure, per
site: the *transfer ratio* sqrt(E(follower) / E(leader)), E the energy of the speeds'
changes over a lag (:func:`atd3_sumo.physics.speed_change_energy`, pooled over the site's
episodes), once for the recorded follower (the people) and once for a driver model that
follows the same replayed leaders in closed loop; ``model / people`` under 1 says the model
damps what people pass on.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from atd3_sumo.data.episode_set import EpisodeSet
from atd3_sumo.physics import SPEED_CHANGE_LAG_S, speed_change_energy

POOLED = "pooled"
"""Name of the row over every site's episodes."""


@dataclass(frozen=True)
class TransferRatios:
    """Leader-to-follower transfer of speed changes at one site (or pooled)."""

    site: str
    """Site name, or :data:`POOLED`."""
    episodes: int
    """Episodes pooled."""
    people: float
    """Recorded follower over leader, sqrt(E_follower / E_leader)."""
    model: float
    """Simulated follower over the same leader."""

    @property
    def model_over_people(self) -> float:
        """How much of the people's transfer the model keeps (1: the same)."""
        return self.model / self.people


def transfer_ratios(sim_speed_mps: np.ndarray, episodes: EpisodeSet, history: int,
                    lag_s: float = SPEED_CHANGE_LAG_S) -> list[TransferRatios]:
    """Per site and pooled, over the simulated rows: ``sim_speed_mps`` (N, L - history) of a
    rollout of ``episodes`` whose first ``history`` rows were observed."""
    sim = np.asarray(sim_speed_mps, dtype=np.float64)
    if sim.shape != (len(episodes), episodes.n_steps - history):
        raise ValueError(f"simulated speeds {sim.shape} do not fit {len(episodes)} episodes "
                         f"of {episodes.n_steps} rows after {history} observed")
    lag = round(lag_s / episodes.dt_s)
    energies = {name: speed_change_energy(v, lag) for name, v in
                (("sim", sim), ("people", episodes.speed_mps[:, history:]),
                 ("leader", episodes.leader_speed_mps[:, history:]))}
    groups = [(site, episodes.site == site) for site in sorted(set(episodes.site.tolist()))]
    out = []
    for site, mask in [*groups, (POOLED, np.ones(len(episodes), dtype=bool))]:
        leader = energies["leader"][mask].sum()
        if leader <= 0 or energies["people"][mask].sum() <= 0:
            raise ValueError(f"the leaders or the recorded followers of {site} never change "
                             "speed: no transfer to measure")
        out.append(TransferRatios(site, int(mask.sum()),
                                  float(np.sqrt(energies["people"][mask].sum() / leader)),
                                  float(np.sqrt(energies["sim"][mask].sum() / leader))))
    return out
