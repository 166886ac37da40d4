"""Q networks for TD3 / DDPG: Q(s, a) from normalised states (B, T, 3) and actions (B,)."""

from __future__ import annotations

import torch
from torch import nn

from atd3_sumo.observation import N_FEATURES


class Critic(nn.Module):
    """Q(s, a): two hidden layers over the flattened state and the action.

    Each critic owns all of its layers (the authors' code let its second critic reuse the
    first critic's action layer, which couples the twins TD3 needs independent).
    The action enters divided by ``accel_scale_mps2`` so that it is O(1) like the state.
    """

    def __init__(self, history_steps: int, hidden_size: int = 100, accel_scale_mps2: float = 3.5):
        super().__init__()
        self.history_steps = history_steps
        self.accel_scale_mps2 = accel_scale_mps2
        self.net = nn.Sequential(
            nn.Linear(history_steps * N_FEATURES + 1, hidden_size), nn.ReLU(),
            nn.Linear(hidden_size, hidden_size), nn.ReLU(),
            nn.Linear(hidden_size, 1),
        )

    def forward(self, states: torch.Tensor, accel_mps2: torch.Tensor) -> torch.Tensor:
        """Q values, shape (B,)."""
        x = states[:, -self.history_steps :].flatten(1)
        a = (accel_mps2 / self.accel_scale_mps2).reshape(-1, 1)
        return self.net(torch.cat([x, a], dim=-1)).squeeze(-1)
