"""Shared fixtures: a stand-in policy file (IDM-imitating attention actor, seeded)."""

from __future__ import annotations

import pytest


@pytest.fixture(scope="session")
def stand_in_policy_path(tmp_path_factory):
    """A policy file fitted in a few seconds to IDM (atd3_sumo.sumo.stand_in_policy)."""
    from atd3_sumo.sumo.stand_in_policy import write_idm_policy

    return write_idm_policy(tmp_path_factory.mktemp("policy") / "stand_in.pt", seed=0)


@pytest.fixture(scope="session")
def stand_in_policy(stand_in_policy_path):
    """The stand-in policy, loaded from its file as a user would."""
    from atd3_sumo.policy_file import load_policy

    return load_policy(stand_in_policy_path)
