"""Shared fixtures: the shipped ATD3 policy, loaded from its file as a user would."""

from __future__ import annotations

import pytest

from atd3_sumo.cli.sumo_cmd import SHIPPED_POLICY


@pytest.fixture(scope="session")
def policy_path():
    """The shipped default policy file (policies/atd3_distilled_v3.pt)."""
    assert SHIPPED_POLICY.is_file(), f"{SHIPPED_POLICY} is missing"
    return SHIPPED_POLICY


@pytest.fixture(scope="session")
def policy(policy_path):
    """The shipped policy."""
    from atd3_sumo.policy_file import load_policy

    return load_policy(policy_path)


@pytest.fixture
def config_reads(monkeypatch):
    """Every time this process has SUMO parse a configuration (``sumo -c CFG
    --save-configuration``, :func:`atd3_sumo.sumo.scenario.sumocfg.read_sumocfg`): the
    configuration files, in order."""
    import subprocess

    reads, real = [], subprocess.run

    def run(args, *a, **k):
        if "--save-configuration" in args:
            reads.append(args[args.index("-c") + 1])
        return real(args, *a, **k)

    monkeypatch.setattr(subprocess, "run", run)
    return reads
