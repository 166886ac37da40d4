"""Transfer of the leader's speed fluctuations to the follower: hand calculations."""

from dataclasses import replace

import numpy as np
import pytest

from atd3_sumo.data.synthetic import synthetic_episodes
from atd3_sumo.evaluation.fluctuations import POOLED, transfer_ratios

HISTORY = 10


def _episodes():
    """Two sites; over 30 rows the leader swings ±1 m/s every 10 rows (1 s), the recorded
    follower of site A by ±2 m/s, of site B by ±0.5 m/s."""
    eps = synthetic_episodes(2, n_steps=30, seed=1)
    swing = np.where((np.arange(30) // 10) % 2 == 0, 1.0, -1.0)
    leader = np.tile(10.0 + swing, (2, 1))
    follower = np.stack([10.0 + 2.0 * swing, 10.0 + 0.5 * swing])
    return replace(eps, leader_speed_mps=leader, speed_mps=follower,
                   site=np.array(["A", "B"]))


def test_transfer_ratios_by_hand():
    eps = _episodes()
    # a model that moves as much as the leader: transfer 1 at both sites
    rows = {r.site: r for r in transfer_ratios(eps.leader_speed_mps[:, HISTORY:], eps, HISTORY)}
    assert rows["A"].people == pytest.approx(2.0) and rows["B"].people == pytest.approx(0.5)
    assert rows["A"].model == pytest.approx(1.0)
    assert rows["A"].model_over_people == pytest.approx(0.5)
    # pooled: sqrt((4 + 0.25) E / (2 E)) for the people, whatever E
    assert rows[POOLED].people == pytest.approx(np.sqrt(4.25 / 2)) and rows[POOLED].episodes == 2
    # a model that holds its speed passes nothing on
    held = transfer_ratios(np.full((2, 20), 10.0), eps, HISTORY)
    assert all(r.model == 0.0 for r in held)


def test_transfer_ratios_refuse_misfits():
    eps = _episodes()
    with pytest.raises(ValueError, match="do not fit"):
        transfer_ratios(np.zeros((2, 19)), eps, HISTORY)
    still = replace(eps, leader_speed_mps=np.full((2, 30), 10.0))
    with pytest.raises(ValueError, match="never change"):
        transfer_ratios(np.zeros((2, 20)), still, HISTORY)
