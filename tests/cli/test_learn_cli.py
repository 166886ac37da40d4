"""`train`, `evaluate` and `attention` end to end on a small real cache."""

import json

import numpy as np
import pandas as pd
import pytest

from atd3_sumo.cli import main
from atd3_sumo.data.paths import default_source_dir
from atd3_sumo.data.prepare import load_split, prepare
from atd3_sumo.envs.rollout import rollout
from atd3_sumo.observation import fit_normalizer, warmup_steps
from atd3_sumo.policy_file import load_policy
from atd3_sumo.shipped import POLICY_PATH

NGSIM = default_source_dir()
pytestmark = pytest.mark.skipif(not NGSIM.is_dir(), reason=f"no NGSIM data at {NGSIM}")
TINY_TD3 = {"epochs": 2, "cycles_per_epoch": 5, "updates_per_cycle": 2, "env_batch": 8,
            "batch_size": 32, "critic_hidden_size": 16, "critic_warmup_epochs": 1,
            "actor": {"hidden_size": 16}}
TINY_CL = {"phases": [[20, 3], [60, 1]], "batch_size": 8, "eval_every_updates": 2,
           "actor": {"hidden_size": 16}, "loss": {"fluctuation_weight": 0.1},
           "weighting": "drivers", "weighted_normalizer": True}


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    root = tmp_path_factory.mktemp("learn")
    files = sorted((NGSIM / "i80_reconstructed").glob("i80_*.csv"))[:14]
    files += sorted((NGSIM / "us101_atd3_reference").glob("train*.csv"))[:8]
    prepare(files, root / "cache")
    (root / "tiny.json").write_text(json.dumps(TINY_CL))
    # the default trainer: closed loop, on windows from every recorded row of the drivers
    assert main(["train", "--cache", str(root / "cache"), "--config", str(root / "tiny.json"),
                 "--seed", "3", "--out", str(root / "run")]) == 0
    return root


def test_train_writes_policy_history_metrics_and_card(trained):
    run = trained / "run"
    policy = load_policy(run / "policy.pt")
    assert policy.metadata["config"]["seed"] == 3
    # one loss weight overridden, the recipe's others kept
    loss = policy.metadata["config"]["loss"]
    assert loss["fluctuation_weight"] == 0.1 and loss["barrier_gap_m"] == 0.5
    assert set(policy.metadata["test_metrics"]["per_site"]) == {"I-80", "US-101"}
    history = [json.loads(line) for line in (run / "history.jsonl").read_text().splitlines()]
    assert [h["update"] for h in history] == [2, 4]
    assert all(h["loss_fluctuation"] >= 0 for h in history)
    # windows from every recorded row outnumber those cut every 10 rows from inside the
    # training episodes alone
    rows = warmup_steps(policy.history_steps) + history[0]["rollout_steps"]
    train = load_split("train", trained / "cache")
    assert history[0]["windows"] > len(train) * ((train.n_steps - rows) // 10 + 1)
    # the normaliser weighs every training driver alike, as the rollouts do
    _, owner, counts = np.unique(train.driver_id, return_inverse=True, return_counts=True)
    assert policy.normalizer == fit_normalizer(train, 1.0 / counts[owner])
    assert policy.normalizer != fit_normalizer(train)
    card = (run / "model_card.md").read_text()
    assert "Closed-loop test metrics" in card and "Training envelope" in card
    assert "weighting 'drivers' (the normaliser's rows weighed the same way)" in card
    assert policy.envelope is not None


@pytest.mark.slow
def test_td3_from_the_closed_loop_actor(trained, tmp_path):
    (tmp_path / "cfg.json").write_text(json.dumps({"closed_loop": TINY_CL, "td3": TINY_TD3}))
    assert main(["train", "--trainer", "closed-loop+td3", "--cache", str(trained / "cache"),
                 "--config", str(tmp_path / "cfg.json"), "--out", str(tmp_path / "run")]) == 0
    policy = load_policy(tmp_path / "run" / "policy.pt")
    assert policy.metadata["trainer"] == "td3"
    assert policy.metadata["started_from"] == "closed-loop rollouts (differentiable replay)"
    assert [s["trainer"] for s in policy.metadata["stages"]] == ["closed-loop", "td3"]
    assert (tmp_path / "run" / "closed_loop" / "history.jsonl").is_file()
    td3 = [json.loads(x) for x in (tmp_path / "run" / "td3" / "history.jsonl").read_text()
           .splitlines()]
    assert td3[0]["actor_loss"] is None  # epoch 0: critics warm up, the actor is frozen
    assert td3[1]["actor_loss"] is not None


def test_evaluate_json_schema(trained, capsys):
    out = trained / "eval.json"
    assert main(["evaluate", str(trained / "run" / "policy.pt"), "--cache",
                 str(trained / "cache"), "--json", str(out)]) == 0
    metrics = json.loads(out.read_text())
    assert {"rmspe", "spacing_rmse_m", "collisions", "drivers", "per_driver"} <= set(metrics)
    assert len(metrics["per_driver"]) == metrics["drivers"]
    # each driver's RMSPE is sqrt(Σ(V_sim - V_obs)² / Σ V_obs²) of the policy's own
    # closed-loop speeds over that driver's test rows, recomputed here from a rollout
    policy = load_policy(trained / "run" / "policy.pt")
    test = load_split("test", trained / "cache")
    history = warmup_steps(policy.history_steps)
    sim = rollout(policy, test, history, policy.accel_bounds_mps2).speed_mps
    obs = test.speed_mps[:, history:]
    for driver, value in metrics["per_driver"].items():
        rows = test.driver_id == driver
        by_hand = np.sqrt(np.sum((sim[rows] - obs[rows]) ** 2) / np.sum(obs[rows] ** 2))
        assert value == pytest.approx(by_hand, rel=1e-9)
    assert "RMSPE" in capsys.readouterr().out


def test_evaluate_on_a_users_directory(trained, tmp_path):
    out = tmp_path / "own.json"
    own = sorted((NGSIM / "us101_atd3_reference").glob("train*.csv"))[-2:]
    # --data repeats, and a policy after it is not taken for data
    assert main(["evaluate", "--data", str(own[0]), "--data", str(own[1]),
                 str(trained / "run" / "policy.pt"), "--json", str(out)]) == 0
    assert json.loads(out.read_text())["episodes"] >= 2


def test_evaluate_data_dir_then_policy_as_the_usage_line_shows(tmp_path, capsys):
    own = tmp_path / "own"
    own.mkdir()
    for f in sorted((NGSIM / "us101_atd3_reference").glob("train*.csv"))[:2]:
        (own / f.name).write_bytes(f.read_bytes())
    out = tmp_path / "own.json"
    assert main(["evaluate", "--data", str(own), str(POLICY_PATH), "--json", str(out)]) == 0
    assert f"closed-loop metrics on {own}" in capsys.readouterr().out
    assert json.loads(out.read_text())["drivers"] == 2


def test_attention_outputs(trained, tmp_path):
    assert main(["attention", str(trained / "run" / "policy.pt"), "--cache",
                 str(trained / "cache"), "--out", str(tmp_path)]) == 0
    table = pd.read_parquet(tmp_path / "attention.parquet")
    betas = table[[f"beta_{j}" for j in range(1, 11)]].to_numpy()
    assert abs(betas.sum(axis=1) - 1).max() < 1e-5
    findings = json.loads((tmp_path / "findings.json").read_text())
    # the share of attention on the last 8 observations is the mean of β_3 + ... + β_10
    assert findings["share_last8"] == pytest.approx(betas[:, 2:].sum(axis=1).mean(), rel=1e-6)
    np.testing.assert_allclose(findings["mean_beta_oldest_first"], betas.mean(axis=0),
                               rtol=1e-5)
    # the entropy of 10 weights is at most ln 10, that of uniform attention
    entropy = -(betas * np.log(betas)).sum(axis=1)
    assert findings["entropy_mean"] == pytest.approx(entropy.mean(), rel=1e-5)
    assert findings["entropy_mean"] <= np.log(10)
    # the figure shows the bars: matplotlib's first colour, tab:blue (31, 119, 180)
    import matplotlib.image

    image = matplotlib.image.imread(tmp_path / "attention_by_position.png")[..., :3]
    assert (np.abs(image - np.array([31, 119, 180]) / 255).max(axis=-1) < 0.02).mean() > 0.01
    # β against the action's sensitivity, over every decision of the rollout
    faithful = findings["faithfulness"]
    assert faithful["decisions"] == len(table)
    assert faithful["beta_mass_oldest"] == pytest.approx(betas[:, :2].sum(1).mean(), rel=1e-5)
    for name in ("occlusion", "grad_x_input"):
        m = faithful[name]
        assert sum(m["mean_share_oldest_first"]) == pytest.approx(1.0)
        assert m["rho_driver_ci"][0] <= m["rho_driver_mean"] <= m["rho_driver_ci"][1]
    assert (tmp_path / "attention_faithfulness.png").stat().st_size > 10_000


def test_evaluate_prepares_the_cache_on_first_use_and_scores_short_events(tmp_path, capsys,
                                                                          monkeypatch):
    src = tmp_path / "src"
    src.mkdir()
    for f in sorted((NGSIM / "us101_atd3_reference").glob("train*.csv"))[:6]:
        (src / f.name).write_bytes(f.read_bytes())
    monkeypatch.setenv("ATD3_NGSIM_DIR", str(src))
    out = tmp_path / "short.json"
    args = ["evaluate", str(POLICY_PATH), "--cache",
            str(tmp_path / "cache"), "--split", "train", "--json", str(out)]
    assert main([*args, "--episode-steps", "140"]) == 0
    assert "preparing them first" in capsys.readouterr().out
    short = json.loads(out.read_text())
    assert (short["warmup_steps"], short["simulated_steps"]) == (10, 140)
    assert main(args) == 0  # the cache now exists: no second preparation
    assert "preparing" not in capsys.readouterr().out
    full = json.loads(out.read_text())
    # every 410-row episode holds two 150-row events
    assert short["episodes"] == 2 * full["episodes"]
    lo, hi = full["rmspe_ci95"]
    assert lo <= full["rmspe"] <= hi


def test_missing_policy_is_a_clear_error(tmp_path, capsys):
    assert main(["evaluate", str(tmp_path / "nope.pt")]) == 2
    assert "does not exist" in capsys.readouterr().err


def test_config_sections_merge_key_by_key_and_refuse_non_objects():
    from atd3_sumo.training.overrides import merged

    base = {"seed": 0, "loss": {"barrier_gap_m": 0.5, "fluctuation_weight": 0.0}}
    assert merged(base, {"loss": {"fluctuation_weight": 0.1}, "seed": 2}) == {
        "seed": 2, "loss": {"barrier_gap_m": 0.5, "fluctuation_weight": 0.1}}
    with pytest.raises(ValueError, match="'loss' must be a JSON object"):
        merged(base, {"loss": None})
    with pytest.raises(ValueError, match="must be a JSON object"):
        merged(base, None)
