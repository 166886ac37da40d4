"""Fixed-size circular replay buffer of (s, a, r, s', terminal) transitions (numpy storage)."""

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


class ReplayBuffer:
    """Circular queue: when full, the oldest transitions are overwritten."""

    def __init__(self, capacity: int, history: int, n_features: int = 3):
        if capacity < 1:
            raise ValueError("replay buffer capacity must be positive")
        self.capacity = int(capacity)
        self.states = np.zeros((capacity, history, n_features), dtype=np.float32)
        self.next_states = np.zeros_like(self.states)
        self.actions = np.zeros(capacity, dtype=np.float32)
        self.rewards = np.zeros(capacity, dtype=np.float32)
        self.terminals = np.zeros(capacity, dtype=np.float32)
        self.cursor = 0
        self.size = 0

    def __len__(self) -> int:
        return self.size

    def add(self, states, actions, rewards, next_states, terminals) -> None:
        """Append a batch of n transitions (n may exceed the free space: it wraps around)."""
        n = len(actions)
        idx = (self.cursor + np.arange(n)) % self.capacity
        self.states[idx] = states
        self.actions[idx] = actions
        self.rewards[idx] = rewards
        self.next_states[idx] = next_states
        self.terminals[idx] = terminals
        self.cursor = int((self.cursor + n) % self.capacity)
        self.size = int(min(self.size + n, self.capacity))

    def sample(self, batch_size: int, rng: np.random.Generator) -> Batch:
        """A uniform minibatch (with replacement)."""
        if self.size == 0:
            raise RuntimeError("cannot sample from an empty replay buffer")
        idx = rng.integers(0, self.size, size=batch_size)
        return Batch(*(torch.from_numpy(a[idx]) for a in
                       (self.states, self.actions, self.rewards, self.next_states, self.terminals)))

    def state_dict(self) -> dict:
        """Contents for a resumable checkpoint."""
        n = self.size
        return {"capacity": self.capacity, "cursor": self.cursor, "size": n,
                **{k: torch.from_numpy(getattr(self, k)[:n].copy())
                   for k in ("states", "actions", "rewards", "next_states", "terminals")}}

    def load_state_dict(self, d: dict) -> None:
        """Restore :meth:`state_dict` output."""
        if d["capacity"] != self.capacity:
            raise ValueError(f"buffer capacity {d['capacity']} != {self.capacity}")
        n = d["size"]
        for k in ("states", "actions", "rewards", "next_states", "terminals"):
            getattr(self, k)[:n] = d[k].numpy()
        self.cursor, self.size = d["cursor"], n
