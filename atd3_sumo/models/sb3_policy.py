"""Stable-Baselines3 agents as project policies.

An SB3 TD3 (or DDPG) agent trained on ``atd3_sumo/NGSIMCarFollowing-v0`` with one hidden
actor layer (``policy_kwargs={"net_arch": [H]}``) becomes a :class:`~atd3_sumo.policy_file.Policy`
that decides exactly as the agent does: the same weights in an ``mlp-affine`` actor, behind
the environment's observation normaliser, with the training episodes' envelope. It is saved
as a policy file that ``evaluate``, ``attention`` and the SUMO runs read. Stable-Baselines3
itself is not imported here: the agent's networks are read as the torch modules they are.
"""

from __future__ import annotations

from torch import nn

from atd3_sumo import __version__
from atd3_sumo.envelope import TrainingEnvelope
from atd3_sumo.models.actors import ActorSpec, build_actor
from atd3_sumo.observation import N_FEATURES
from atd3_sumo.policy_file import Policy


def policy_from_sb3(model, env, metadata: dict | None = None) -> Policy:
    """The project policy of an SB3 TD3/DDPG ``model`` trained on the replay ``env`` (the
    gymnasium environment, single or vector, whose normaliser and episodes it learnt on).

    Raises ValueError when the agent's networks or spaces are not ones a policy can carry.
    """
    base = getattr(env, "unwrapped", env)
    if not all(hasattr(base, a) for a in ("normalizer", "history", "accel_bounds_mps2",
                                          "episodes")):
        raise ValueError(f"{type(base).__name__} is not an atd3_sumo replay environment "
                         "(gymnasium.make('atd3_sumo/NGSIMCarFollowing-v0', data=...))")
    T, (a_min, a_max) = base.history, base.accel_bounds_mps2
    actor = getattr(model, "actor", None)
    if actor is None or not hasattr(actor, "mu"):
        raise ValueError(f"{type(model).__name__} has no deterministic actor: use SB3's TD3 "
                         "or DDPG")
    obs_shape, act = tuple(model.observation_space.shape), model.action_space
    if obs_shape != (T, N_FEATURES):
        raise ValueError(f"the agent observes {obs_shape}, the environment ({T}, {N_FEATURES})")
    if act.shape != (1,) or (float(act.low[0]), float(act.high[0])) != (a_min, a_max):
        raise ValueError(f"the agent's actions {act} are not the environment's "
                         f"accelerations [{a_min}, {a_max}] m/s²")
    if type(actor.features_extractor).__name__ != "FlattenExtractor":
        raise ValueError(f"the agent's features extractor is "
                         f"{type(actor.features_extractor).__name__}, not SB3's FlattenExtractor")
    layers = list(actor.mu)
    kinds = [type(m) for m in layers]
    if kinds != [nn.Linear, nn.ReLU, nn.Linear, nn.Tanh]:
        raise ValueError("the agent's actor must have one ReLU hidden layer "
                         "(policy_kwargs={'net_arch': [H]}), got "
                         f"{' -> '.join(k.__name__ for k in kinds)}")
    hidden, out = layers[0], layers[2]
    spec = ActorSpec("mlp-affine", hidden_size=hidden.out_features, history_steps=T,
                     accel_min_mps2=float(a_min), accel_max_mps2=float(a_max))
    net = build_actor(spec)
    net.load_state_dict({"net.0.weight": hidden.weight, "net.0.bias": hidden.bias,
                         "net.2.weight": out.weight, "net.2.bias": out.bias})
    md = {"trainer": f"stable-baselines3 {type(model).__name__}",
          "train_digest": base.episodes.digest(), "code_version": __version__,
          **(metadata or {})}
    return Policy(net, spec, base.normalizer, md, float(base.episodes.dt_s),
                  TrainingEnvelope.of(base.episodes))
