"""The NGSIM replay scenario: a recorded leader in SUMO and one learned follower.

It reproduces, inside SUMO, the offline closed-loop replay (:mod:`atd3_sumo.envs.batched_replay`)
of one episode: the leader's speed is set to the recorded one at every step (speed mode
32, so exactly), the follower is a learned driver whose window is prefilled with the
episode's recorded warm-up, both start from the recorded state at the end of the warm-up
(row T-1), and ballistic integration moves both by the trapezoid of their speeds, as the
replay physics does. Step 0 inserts the two vehicles (``--insertion-checks none``: the
recorded gap may be shorter than SUMO's own insertion rules allow); after step k the
simulation is at episode row T-1+k.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from atd3_sumo.data.episode_set import EpisodeSet
from atd3_sumo.observation import make_observation
from atd3_sumo.sumo.run.runner import DT_S, StepHook
from atd3_sumo.sumo.scenario.description import LEARNED_TYPE, SUMO_TYPE, Scenario, ScenarioError

FOLLOWER = "follower"
LEADER = "leader"
START_POS_M = 50.0
"""Follower's front bumper at the start, m from the start of the road."""


def load_replay_episode(scenario: Scenario, episode_csv: str | Path | None = None,
                        index: int | None = None) -> EpisodeSet:
    """The episode a replay scenario names (or the given file / index), as a 1-episode set."""
    from atd3_sumo.data.prepare import load_episodes

    csv = Path(episode_csv) if episode_csv else scenario.directory / scenario.replay.get(
        "episode_csv", "")
    k = int(scenario.replay.get("episode_index", 0) if index is None else index)
    if not csv.is_file():
        raise FileNotFoundError(f"replay episode file {csv} does not exist (pass --episode, "
                                "an NGSIM reconstructed I-80 pair file)")
    episodes = load_episodes([csv])
    if not 0 <= k < len(episodes):
        raise ValueError(f"{csv} has {len(episodes)} episodes; index {k} is out of range")
    return episodes.subset([k])


class ReplayHook(StepHook):
    """Inserts the pair, prefills the follower's window, replays the leader's speed."""

    def __init__(self, scenario: Scenario, episodes: EpisodeSet, history_steps: int):
        if not scenario.replay:
            raise ScenarioError(f"scenario {scenario.name} is not a replay scenario")
        if len(episodes) != 1:
            raise ValueError("a replay scenario drives exactly one episode")
        self.route = next(iter(scenario.routes))
        self.T = history_steps
        self.leader_speed = np.asarray(episodes.leader_speed_mps[0], dtype=np.float64)
        self.speed = np.asarray(episodes.speed_mps[0], dtype=np.float64)
        self.gap = np.asarray(episodes.gap_m[0], dtype=np.float64)
        k = self.T - 1
        self.leader_length_m = float(episodes.leader_position_m[0, k] - episodes.position_m[0, k]
                                     - self.gap[k])
        if not self.leader_length_m > 0:
            raise ValueError("episode leader length (position difference - gap) is not positive")

    @property
    def steps(self) -> int:
        """Simulation steps: the insertion step plus one per simulated episode row."""
        return len(self.speed) - self.T + 1

    @property
    def duration_s(self) -> float:
        """Simulated time covering the episode, s."""
        return self.steps * DT_S

    def sumo_args(self) -> list[str]:
        return ["--insertion-checks", "none"]

    def before_step(self, k: int) -> None:
        import libsumo

        row = self.T - 1 + k
        if k == 0:
            x0 = START_POS_M + self.gap[row] + self.leader_length_m
            libsumo.vehicle.add(LEADER, self.route, SUMO_TYPE, depart="now", departLane="0",
                                departPos=f"{x0:.6f}", departSpeed=f"{self.leader_speed[row]:.6f}")
            libsumo.vehicle.add(FOLLOWER, self.route, LEARNED_TYPE, depart="now",
                                departLane="0", departPos=f"{START_POS_M:.6f}",
                                departSpeed=f"{self.speed[row]:.6f}")
        elif row < len(self.leader_speed):
            libsumo.vehicle.setSpeed(LEADER, float(self.leader_speed[row]))

    def after_step(self, k: int, controller) -> None:
        import libsumo

        if k == 0:
            libsumo.vehicle.setLength(LEADER, self.leader_length_m)
            libsumo.vehicle.setSpeedMode(LEADER, 32)
            libsumo.vehicle.setLaneChangeMode(LEADER, 0)
            # rows 0..T-2 from the record; row T-1 is what the controller reads from SUMO
            warmup = make_observation(self.speed[: self.T - 1], self.leader_speed[: self.T - 1],
                                      self.gap[: self.T - 1])
            controller.prefill(FOLLOWER, warmup)
