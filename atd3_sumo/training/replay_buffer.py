"""Fixed-size circular replay buffer of (s, a, r, s', terminal) transitions (numpy storage).

With a privileged critic each transition also carries ``extras`` and ``next_extras``:
information the critic may see and the actor never does (see TD3Config.privileged_critic).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import torch


class Batch(NamedTuple):
    """A minibatch as torch tensors; states are in SI units (normalise before the networks)."""

    states: torch.Tensor
    """(B, T, 3)."""
    actions: torch.Tensor
    """(B,), m/s²."""
    rewards: torch.Tensor
    """(B,)."""
    next_states: torch.Tensor
    """(B, T, 3)."""
    terminals: torch.Tensor
    """(B,), 1.0 where the transition ended in a collision."""
    extras: torch.Tensor
    """(B, E) critic-only features at s (E = 0 without a privileged critic)."""
    next_extras: torch.Tensor
    """(B, E) critic-only features at s'."""


class ReplayBuffer:
    """Circular queue: when full, the oldest transitions are overwritten."""

    def __init__(self, capacity: int, history: int, n_features: int = 3, n_extras: int = 0):
        if capacity < 1:
            raise ValueError("replay buffer capacity must be positive")
        self.capacity = int(capacity)
        state = (capacity, history, n_features)
        self._arrays = {
            "states": np.zeros(state, dtype=np.float32),
            "actions": np.zeros(capacity, dtype=np.float32),
            "rewards": np.zeros(capacity, dtype=np.float32),
            "next_states": np.zeros(state, dtype=np.float32),
            "terminals": np.zeros(capacity, dtype=np.float32),
            "extras": np.zeros((capacity, n_extras), dtype=np.float32),
            "next_extras": np.zeros((capacity, n_extras), dtype=np.float32),
        }
        self.cursor = 0
        self.size = 0

    def __len__(self) -> int:
        return self.size

    def add(self, states, actions, rewards, next_states, terminals, extras=None,
            next_extras=None) -> None:
        """Append a batch of n transitions (n may exceed the free space: it wraps around)."""
        n = len(actions)
        idx = (self.cursor + np.arange(n)) % self.capacity
        given = {"states": states, "actions": actions, "rewards": rewards,
                 "next_states": next_states, "terminals": terminals,
                 "extras": extras, "next_extras": next_extras}
        for name, values in given.items():
            if values is not None:
                self._arrays[name][idx] = values
        self.cursor = int((self.cursor + n) % self.capacity)
        self.size = int(min(self.size + n, self.capacity))

    def sample(self, batch_size: int, rng: np.random.Generator) -> Batch:
        """A uniform minibatch (with replacement)."""
        if self.size == 0:
            raise RuntimeError("cannot sample from an empty replay buffer")
        idx = rng.integers(0, self.size, size=batch_size)
        return Batch(**{k: torch.from_numpy(a[idx]) for k, a in self._arrays.items()})

    def state_dict(self) -> dict:
        """Contents for a resumable checkpoint."""
        n = self.size
        return {"capacity": self.capacity, "cursor": self.cursor, "size": n,
                **{k: torch.from_numpy(a[:n].copy()) for k, a in self._arrays.items()}}

    def load_state_dict(self, d: dict) -> None:
        """Restore :meth:`state_dict` output."""
        if d["capacity"] != self.capacity:
            raise ValueError(f"buffer capacity {d['capacity']} != {self.capacity}")
        n = d["size"]
        for k, a in self._arrays.items():
            a[:n] = d[k].numpy()
        self.cursor, self.size = d["cursor"], n
