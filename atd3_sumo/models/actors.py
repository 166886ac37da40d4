"""Actor networks: states (B, T, 3), already normalised -> acceleration (B,) in m/s².

Every actor returns ``(accel_mps2, attention)`` where attention is β of shape (B, T) for
attention models and None otherwise. The driver-conditioned attention actor
('attention-driver') also takes a driver vector z (B, D); z = 0 is the unknown driver (the
population's prior mean), and every other actor takes no z. Architectures are built from an
:class:`ActorSpec` through :data:`ARCHITECTURES`, so a policy file can rebuild any of them
by name.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
import torch
from torch import nn

from atd3_sumo.observation import HISTORY_STEPS, N_FEATURES

COMBINES = ("mean", "median")
"""How an ensemble joins its members' accelerations into one decision."""


@dataclass(frozen=True)
class ActorSpec:
    """Everything needed to rebuild an actor network (weights aside)."""

    architecture: str = "attention"
    """Key of :data:`ARCHITECTURES`: 'attention', 'attention-driver', 'mlp', 'mlp-affine' or
    'gru'."""
    hidden_size: int = 100
    """Width of the hidden layer / recurrent state."""
    history_steps: int = HISTORY_STEPS
    """Observations the actor reads, newest last (1 = current observation only)."""
    accel_min_mps2: float = -7.5
    """Strongest deceleration the actor can command (negative), m/s²."""
    accel_max_mps2: float = 3.5
    """Strongest acceleration the actor can command, m/s²."""
    ensemble_size: int = 1
    """Members joined into one decision (1: a single network): the acceleration is the
    members' ``ensemble_combine``; for attention actors β is their mean (still a
    distribution)."""
    ensemble_combine: str = "mean"
    """How an ensemble joins its members' accelerations: 'mean' or 'median' (for an even
    number of members the lower of the two middle ones, torch's median: of four, the
    second lowest)."""
    driver_dim: int = 0
    """Length D of each member's driver vector z ('attention-driver' only, which needs
    D >= 1; 0 for every other architecture)."""

    def __post_init__(self):
        if self.architecture not in ARCHITECTURES:
            raise ValueError(f"unknown architecture {self.architecture!r}; "
                             f"known: {sorted(ARCHITECTURES)}")
        if not self.accel_min_mps2 < 0 < self.accel_max_mps2:
            raise ValueError("acceleration bounds must satisfy accel_min < 0 < accel_max")
        if self.hidden_size < 1 or self.history_steps < 1 or self.ensemble_size < 1:
            raise ValueError("hidden_size, history_steps and ensemble_size must be positive")
        if self.ensemble_combine not in COMBINES:
            raise ValueError(f"ensemble_combine must be one of {COMBINES}, got "
                             f"{self.ensemble_combine!r}")
        if (self.architecture == "attention-driver") != (self.driver_dim > 0):
            raise ValueError("driver_dim must be at least 1 for the 'attention-driver' "
                             f"architecture and 0 for any other, got {self.driver_dim} for "
                             f"{self.architecture!r}")


def bounded_accel(u: torch.Tensor, accel_min_mps2: float, accel_max_mps2: float) -> torch.Tensor:
    """Squash a pre-activation into [accel_min, accel_max] with tanh, keeping 0 at 0.

    Braking and accelerating have different physical limits, so each sign has its scale.
    """
    z = torch.tanh(u)
    return torch.where(z >= 0, z * accel_max_mps2, z * -accel_min_mps2)


def affine_accel(u: torch.Tensor, accel_min_mps2: float, accel_max_mps2: float) -> torch.Tensor:
    """Squash a pre-activation with tanh and map [-1, 1] linearly onto [accel_min, accel_max]:
    the action rescaling of gymnasium Box spaces in Stable-Baselines3 (0 is not kept at 0)."""
    return accel_min_mps2 + 0.5 * (torch.tanh(u) + 1.0) * (accel_max_mps2 - accel_min_mps2)


def attention_entropy(beta: np.ndarray) -> np.ndarray:
    """Shannon entropy of attention weights over the last axis, nats (ln T when uniform;
    NaN rows give NaN)."""
    b = np.clip(beta, 1e-12, 1.0)
    return -np.sum(b * np.log(b), axis=-1)


def _tanh_in_place(x: torch.Tensor) -> torch.Tensor:
    """tanh of ``x``, written into ``x``, for tensors that need no gradient.

    On the CPU through NumPy: torch 2.13's float tanh is not vectorised (about 3 ns per
    element on this project's machines against 0.3 ns for NumPy's), and an attention
    actor's decision is more than a third tanh. The two agree to 1 ulp.
    """
    if x.device.type == "cpu" and x.is_contiguous():
        a = x.numpy()
        np.tanh(a, out=a)
        return x
    return x.tanh_()


class AttentionActor(nn.Module):
    """The ATD3 actor (paper Eqs. 10-14).

    h_j = tanh(obs_j U + h_{j-1} W), h_0 = 0; score_j = W2 tanh(W1 [h_f; h_j]) with h_f the
    final hidden state; β = softmax_j(score); c = Σ_j β_j h_j; a = tanh(c W_c) · bound.

    With ``spec.driver_dim`` = D > 0 (the 'attention-driver' architecture) the driver vector
    z is read twice: beside every observation by the encoder, [obs_j; z], so that what the
    driver attends to may depend on who drives, and beside the context by the head, [c; z].

    Where gradients are needed (training) the recurrence is torch's fused RNN. A decision
    that needs none (evaluation, SUMO) steps the same weights itself, in place, with a
    vectorised tanh (:func:`_tanh_in_place`): about twice as fast on the CPU, equal to the
    fused pass to about 1e-6 m/s² (tests/models/test_actors.py).
    """

    def __init__(self, spec: ActorSpec):
        super().__init__()
        self.spec = spec
        h, d = spec.hidden_size, spec.driver_dim
        # time-major, so that both passes hold the hidden states as (T, B, H)
        self.encoder = nn.RNN(N_FEATURES + d, h, nonlinearity="tanh")
        self.w1 = nn.Linear(2 * h, h)
        self.w2 = nn.Linear(h, 1, bias=False)
        self.head = nn.Linear(h + d, 1)

    def forward(self, states: torch.Tensor, z: torch.Tensor | None = None):
        obs = states[:, -self.spec.history_steps :].transpose(0, 1)  # (T, B, 3)
        d = self.spec.driver_dim
        if d and z is None:
            z = obs.new_zeros(obs.shape[1], d)
        elif z is not None and not d:
            raise ValueError("this actor is not driver-conditioned: it takes no z")
        if torch.is_grad_enabled():
            hidden = self._encode_fused(obs, z)
            tanh = torch.tanh
        else:
            hidden = self._encode_in_place(obs, z)
            tanh = _tanh_in_place
        t, b, h = hidden.shape
        # W1 [h_f; h_j] = W1_f h_f + W1_j h_j + b: the h_f half once per state, not per step
        w_final, w_step = self.w1.weight[:, :h], self.w1.weight[:, h:]
        pre = (hidden.reshape(t * b, h) @ w_step.T).view(t, b, h)
        pre += torch.addmm(self.w1.bias, hidden[-1], w_final.T)
        scores = (tanh(pre).reshape(t * b, h) @ self.w2.weight.T).view(t, b)
        beta = torch.softmax(scores, dim=0)
        context = hidden[0] * beta[0, :, None]  # Σ_j β_j h_j, a step at a time: no (T, B, H)
        for j in range(1, t):                      # temporary, and torch's einsum over a
            context.addcmul_(hidden[j], beta[j, :, None])  # batch of 1,000 loops in C++
        if d:
            context = torch.cat([context, z], dim=-1)
        accel = bounded_accel(self.head(context).squeeze(-1),
                              self.spec.accel_min_mps2, self.spec.accel_max_mps2)
        return accel, beta.T

    def _encode_fused(self, obs: torch.Tensor, z: torch.Tensor | None) -> torch.Tensor:
        """Hidden states (T, B, H) through torch's RNN (differentiable)."""
        if z is not None:
            obs = torch.cat([obs, z[None].expand(obs.shape[0], -1, -1)], dim=-1)
        return self.encoder(obs)[0]

    def _encode_in_place(self, obs: torch.Tensor, z: torch.Tensor | None) -> torch.Tensor:
        """The same hidden states, the recurrence stepped in one buffer (no gradient)."""
        rnn, f = self.encoder, obs.shape[-1]
        w_in, w_rec = rnn.weight_ih_l0, rnn.weight_hh_l0
        bias = rnn.bias_ih_l0 + rnn.bias_hh_l0
        if z is not None:  # z is the same at every step: its projection once per state
            bias = torch.addmm(bias, z, w_in[:, f:].T)
        hidden = obs @ w_in[:, :f].T
        hidden += bias
        _tanh_in_place(hidden[0])
        for j in range(1, len(hidden)):
            hidden[j].addmm_(hidden[j - 1], w_rec.T)
            _tanh_in_place(hidden[j])
        return hidden


class MLPActor(nn.Module):
    """One hidden layer over the flattened last ``history_steps`` observations (ANN, ANNRT)."""

    squash = staticmethod(bounded_accel)

    def __init__(self, spec: ActorSpec):
        super().__init__()
        self.spec = spec
        self.net = nn.Sequential(
            nn.Linear(spec.history_steps * N_FEATURES, spec.hidden_size), nn.ReLU(),
            nn.Linear(spec.hidden_size, 1),
        )

    def forward(self, states: torch.Tensor):
        x = states[:, -self.spec.history_steps :].flatten(1)
        u = self.net(x).squeeze(-1)
        return self.squash(u, self.spec.accel_min_mps2, self.spec.accel_max_mps2), None


class AffineMLPActor(MLPActor):
    """The MLP with :func:`affine_accel` output: the actor of Stable-Baselines3's TD3 with one
    hidden layer (``net_arch=[hidden]``), so its weights drive a project policy exactly
    (see :mod:`atd3_sumo.models.sb3_policy`)."""

    squash = staticmethod(affine_accel)


class GRUActor(nn.Module):
    """A GRU over the last ``history_steps`` observations, read out from its final state."""

    def __init__(self, spec: ActorSpec):
        super().__init__()
        self.spec = spec
        self.gru = nn.GRU(N_FEATURES, spec.hidden_size, batch_first=True)
        self.head = nn.Linear(spec.hidden_size, 1)

    def forward(self, states: torch.Tensor):
        _, h = self.gru(states[:, -self.spec.history_steps :])
        u = self.head(h[-1]).squeeze(-1)
        return bounded_accel(u, self.spec.accel_min_mps2, self.spec.accel_max_mps2), None


ARCHITECTURES: dict[str, type[nn.Module]] = {
    "attention": AttentionActor,
    "attention-driver": AttentionActor,
    "mlp": MLPActor,
    "mlp-affine": AffineMLPActor,
    "gru": GRUActor,
}


class EnsembleActor(nn.Module):
    """K actors of one architecture deciding together.

    Averaging independently trained members cancels part of each one's idiosyncratic error
    (variance) without changing what a decision is: one acceleration (the members' mean or
    median, ``spec.ensemble_combine``), and one β over the T observations (their mean, still
    a distribution). The members' disagreement is their spread
    (:meth:`member_outputs`).

    The members run one after another, each through its own network's pass. A single
    batched pass over a member axis (the members' weights stacked, one batched matrix
    product per recurrent step) was measured slower at 1,000 vehicles (55 against 39 ms for
    four members of hidden 32, 145 against 118 ms for hidden 64; an experiment since
    removed), and K members need K members' matrix products either way, which are now most
    of a decision (benchmarks/ensemble_pass.py times the members against one network).
    A driver-conditioned
    ensemble reads z of length K·D: member k reads its slice ``z[:, k·D:(k+1)·D]``, since
    every member learned its own vector for each driver.
    """

    def __init__(self, spec: ActorSpec):
        super().__init__()
        single = replace(spec, ensemble_size=1)
        self.spec = spec
        self.single = single
        self.members = nn.ModuleList(ARCHITECTURES[spec.architecture](single)
                                     for _ in range(spec.ensemble_size))

    def forward(self, states: torch.Tensor, z: torch.Tensor | None = None):
        accel, beta = self.member_outputs(states, z)
        return self.join(accel), None if beta is None else beta.mean(dim=0)

    def join(self, accel: torch.Tensor) -> torch.Tensor:
        """The decision of the members' accelerations (K, B): their ``ensemble_combine``.
        The median of an even K is the lower middle value, not the mean of the two: the
        shipped files were chosen and measured so (of four, the second lowest, a cautious
        choice; docs/default_driver.md measures the mean of the two middle ones)."""
        if self.spec.ensemble_combine == "mean":
            return accel.mean(dim=0)
        return accel.median(dim=0).values

    def member_outputs(self, states: torch.Tensor, z: torch.Tensor | None = None):
        """Every member's acceleration (K, B), m/s², and β (K, B, T) or None."""
        d = self.single.driver_dim
        if z is not None and not d:
            raise ValueError("this actor is not driver-conditioned: it takes no z")
        outs = [m(states) if z is None else m(states, z[:, k * d:(k + 1) * d])
                for k, m in enumerate(self.members)]
        return (torch.stack([a for a, _ in outs]),
                None if outs[0][1] is None else torch.stack([b for _, b in outs]))


def build_actor(spec: ActorSpec) -> nn.Module:
    """A freshly initialised actor of the given spec."""
    if spec.ensemble_size > 1:
        return EnsembleActor(spec)
    return ARCHITECTURES[spec.architecture](spec)


def ensemble_of(actors: list[nn.Module], spec: ActorSpec,
                combine: str = "mean") -> EnsembleActor:
    """One ensemble from trained single actors of ``spec`` (weights copied)."""
    ensemble = EnsembleActor(replace(spec, ensemble_size=len(actors), ensemble_combine=combine))
    for member, actor in zip(ensemble.members, actors, strict=True):
        member.load_state_dict(actor.state_dict())
    return ensemble
