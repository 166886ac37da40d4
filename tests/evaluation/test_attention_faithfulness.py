"""β against the action's sensitivity: the measures by hand, rank correlation, sampling
(the `attention` command's report: tests/cli/test_learn_cli.py)."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from scipy.stats import spearmanr

from atd3_sumo.data.synthetic import synthetic_episodes
from atd3_sumo.evaluation.attention_faithfulness import (
    FaithfulnessConfig,
    faithfulness_findings,
    faithfulness_table,
    rank_correlation,
)
from atd3_sumo.models.actors import ActorSpec, build_actor
from atd3_sumo.observation import fit_normalizer
from atd3_sumo.policy_file import Policy


def _policy(architecture="attention", seed=0):
    torch.manual_seed(seed)
    spec = ActorSpec(architecture=architecture, hidden_size=16)
    return Policy(build_actor(spec), spec, fit_normalizer(synthetic_episodes(4, 60, seed=1)))


def _states(n=3, s=7, seed=2):
    rng = np.random.default_rng(seed)
    obs = np.stack([rng.uniform(5, 20, (n, s, 10)), rng.normal(0, 1.5, (n, s, 10)),
                    rng.uniform(5, 40, (n, s, 10))], axis=-1)
    return obs.astype(np.float32)


def test_rank_correlation_is_spearman_and_nan_for_constant_rows():
    rng = np.random.default_rng(0)
    a, b = rng.normal(size=(50, 10)), rng.normal(size=(50, 10))
    b[:5] = np.round(b[:5])  # ties
    want = [spearmanr(x, y).statistic for x, y in zip(a, b, strict=True)]
    np.testing.assert_allclose(rank_correlation(a, b), want, atol=1e-12)
    assert np.isnan(rank_correlation(np.ones((1, 10)), a[:1])).all()
    assert rank_correlation(a[:1], a[:1] * 3 + 1)[0] == pytest.approx(1.0)


def test_occlusion_and_gradient_x_input_match_hand_calculations():
    """Occlusion: the policy's own action with observation j set to the normaliser mean (SI);
    gradient × input: the directional finite difference along the normalised input."""
    policy = _policy()
    states = _states()
    table = faithfulness_table(policy, states, np.array([7, 8, 9]))
    row = table.iloc[4]  # episode 0, step 4
    s = states[0, 4]
    a0 = policy.act(s[None]).accel_mps2[0]
    occ = []
    for j in range(10):
        x = s.copy()
        x[j] = policy.normalizer.mean
        occ.append(abs(policy.act(x[None]).accel_mps2[0] - a0))
    occ = np.asarray(occ)
    got = row[[f"occlusion_{j + 1}" for j in range(10)]].to_numpy(float)
    np.testing.assert_allclose(got, occ / occ.sum(), atol=1e-5)
    # gradient × input at j: d/dε a(z + ε e_j ⊙ z) at 0, e_j selecting observation j
    z = torch.from_numpy(policy.normalizer(s[None]))
    gxi = []
    for j in range(10):
        mask = torch.zeros_like(z)
        mask[:, j] = z[:, j]
        eps = 1e-3
        with torch.no_grad():
            up, _ = policy.actor(z + eps * mask)
            down, _ = policy.actor(z - eps * mask)
        gxi.append(abs(float(up - down) / (2 * eps)))
    gxi = np.asarray(gxi)
    got = row[[f"grad_x_input_{j + 1}" for j in range(10)]].to_numpy(float)
    np.testing.assert_allclose(got, gxi / gxi.sum(), atol=2e-3)
    beta = policy.act(s[None]).attention[0]
    assert row["rho_occlusion"] == pytest.approx(spearmanr(beta, occ).statistic, abs=1e-6)
    assert row["driver_id"] == 7 and row["step"] == 4


def test_findings_shares_sampling_and_bad_input():
    policy = _policy()
    states = _states(n=4, s=25)
    cfg = FaithfulnessConfig(max_decisions=40, batch_size=16)
    table = faithfulness_table(policy, states, np.array([1, 1, 2, 3]), cfg)
    assert len(table) == 40 and set(table.driver_id) == {1, 2, 3}
    shares = table[[f"occlusion_{j + 1}" for j in range(10)]].to_numpy()
    np.testing.assert_allclose(shares.sum(1), 1.0, atol=1e-9)
    f = faithfulness_findings(table, cfg)
    assert f["decisions"] == 40 and f["drivers"] == 3
    assert sum(f["mean_beta_oldest_first"]) == pytest.approx(1.0)
    for name in ("occlusion", "grad_x_input"):
        m = f[name]
        assert -1 <= m["rho_median"] <= 1 and 0 <= m["top1_agreement"] <= 1
        lo, hi = m["rho_driver_ci"]
        assert lo <= m["rho_driver_mean"] <= hi
    # the same seed, the same numbers
    again = faithfulness_table(_policy(), states, np.array([1, 1, 2, 3]), cfg)
    assert again.equals(table)
    with pytest.raises(ValueError, match="no attention"):
        faithfulness_table(_policy("mlp"), states, np.arange(4), cfg)

