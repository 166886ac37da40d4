"""Gymnasium registration of the replay environments (run by ``import atd3_sumo.envs``).

Gymnasium >= 1.0 has no plugin entry points: a package registers its environments when it
is imported. The entry points are strings, so registering imports neither the
environments nor torch; ``gymnasium.make`` imports them on first use.
"""

from __future__ import annotations

ENV_ID = "atd3_sumo/NGSIMCarFollowing-v0"
"""``gymnasium.make(ENV_ID, data=...)``, ``gymnasium.make_vec(ENV_ID, num_envs=N, data=...)``."""


def register_envs() -> None:
    """Register :data:`ENV_ID` with its single and its vector entry point (idempotent)."""
    import gymnasium

    if ENV_ID not in gymnasium.registry:
        gymnasium.register(
            ENV_ID,
            entry_point="atd3_sumo.envs.replay_env:CarFollowingReplayEnv",
            vector_entry_point="atd3_sumo.envs.vector_env:CarFollowingReplayVectorEnv",
        )
