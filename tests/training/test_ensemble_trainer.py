"""The ensemble trainer: stratified folds, members that never see their fold, calibration on
the validation split, a finished member kept, the same seed the same file."""

import json

import numpy as np
import pytest

from atd3_sumo.cli import main
from atd3_sumo.data.paths import default_source_dir
from atd3_sumo.data.prepare import load_split, prepare
from atd3_sumo.envs.rollout import rollout_with_spread
from atd3_sumo.evaluation.unseen_drivers import held_out_by, site_summary, unseen_scores
from atd3_sumo.physics import IDMParams
from atd3_sumo.policy_file import load_policy
from atd3_sumo.training.closed_loop import Windows
from atd3_sumo.training.ensemble import (
    DRAWN_CALIBRATION_SEED,
    EnsembleConfig,
    driver_folds,
    without_drivers,
)
from atd3_sumo.training.idm_calibration import IDMDriver

NGSIM = default_source_dir()
TINY = {"members": 2, "member": {"phases": [[20, 4]], "batch_size": 8, "eval_every_updates": 2,
                                  "actor": {"hidden_size": 8}}}


def test_folds_are_stratified_by_site_balanced_and_seeded():
    ids = [f"I-80:{i}" for i in range(10)] + [f"OpenACC:{i}" for i in range(3)]
    sites = ["I-80"] * 10 + ["OpenACC"] * 3
    folds = driver_folds(ids, sites, 4, seed=1)
    assert folds == driver_folds(ids, sites, 4, seed=1) != driver_folds(ids, sites, 4, seed=2)
    for site, n in (("I-80", 10), ("OpenACC", 3)):
        counts = np.bincount([f for d, f in folds.items() if d.startswith(site)], minlength=4)
        assert counts.max() - counts.min() <= 1 and counts.sum() == n
    assert sorted(np.bincount(list(folds.values()))) == [3, 3, 3, 4]


def test_without_drivers_drops_exactly_their_windows():
    w = Windows(*(np.arange(6.0)[:, None] * np.ones((1, 3)) for _ in range(3)),
                np.array(list("aabbcc")), np.array(["s"] * 6))
    cut = without_drivers(lambda rows: w, frozenset({"b"}))(3)
    assert list(cut.driver_id) == list("aacc") and list(cut.speed_mps[:, 0]) == [0, 1, 4, 5]


def test_bad_ensemble_configs_are_refused():
    with pytest.raises(ValueError, match="at least 2 members"):
        EnsembleConfig.from_dict({"members": 1})
    with pytest.raises(ValueError, match="unknown ensemble config keys"):
        EnsembleConfig.from_dict({"member_count": 3})
    with pytest.raises(ValueError, match="spread_percentile"):
        EnsembleConfig.from_dict({"spread_percentile": 100})
    with pytest.raises(ValueError, match="'loss' must be a JSON object"):
        EnsembleConfig.from_dict({"member": {"loss": 0.5}})
    with pytest.raises(ValueError, match="a configuration must be a JSON object"):
        EnsembleConfig.from_dict({"member": [1]})


def test_a_member_override_keeps_the_recipes_other_fields():
    config = EnsembleConfig.from_dict({"member": {"loss": {"fluctuation_weight": 0.25}}})
    recipe = EnsembleConfig().member
    assert config.member.loss.fluctuation_weight == 0.25
    assert config.member.loss.barrier_gap_m == recipe.loss.barrier_gap_m
    assert config.member.actor == recipe.actor


@pytest.mark.skipif(not NGSIM.is_dir(), reason=f"no NGSIM data at {NGSIM}")
def test_members_never_train_on_their_fold_and_the_ensemble_is_calibrated(tmp_path, capsys):
    files = sorted((NGSIM / "i80_reconstructed").glob("i80_*.csv"))[:12]
    files += sorted((NGSIM / "us101_atd3_reference").glob("train*.csv"))[:6]
    prepare(files, tmp_path / "cache")
    (tmp_path / "tiny.json").write_text(json.dumps(TINY))
    args = ["train", "--trainer", "ensemble", "--cache", str(tmp_path / "cache"), "--config",
            str(tmp_path / "tiny.json"), "--seed", "4"]
    assert main(args + ["--out", str(tmp_path / "a")]) == 0
    policy = load_policy(tmp_path / "a" / "policy.pt")
    train = load_split("train", tmp_path / "cache")
    validation = load_split("validation", tmp_path / "cache")
    md = policy.metadata
    assert policy.members == 2 and [m["seed"] for m in md["members"]] == [4, 5]
    held = held_out_by(policy)
    assert set(held) == set(train.driver_id.astype(str))  # every training driver held out once
    for k in range(2):  # a member's own driver table lacks exactly its held-out fold
        member = load_policy(tmp_path / "a" / f"member_{k}" / "policy.pt")
        assert not set(member.drivers.driver_ids) & {d for d, f in held.items() if f == k}
    # calibrated on the validation split: its combination and the threshold's percentile
    c = md["calibration"]
    assert policy.combine == c["combine"] and set(c["validation"]) == {"mean", "median"}
    _, spread = rollout_with_spread(policy, validation, 10, policy.accel_bounds_mps2)
    assert policy.spread_threshold.rows == spread.size
    assert np.mean(spread > policy.spread_threshold.threshold_mps2) == pytest.approx(0.005,
                                                                                     abs=2e-3)
    # and the drawn drivers' threshold on the same episodes, each driven by a drawn driver
    z = policy.drivers.sample(np.random.default_rng(DRAWN_CALIBRATION_SEED), len(validation))
    _, drawn = rollout_with_spread(policy.as_drivers(z), validation, 10,
                                   policy.accel_bounds_mps2)
    assert np.mean(drawn > policy.spread_threshold.drawn_threshold_mps2) == \
        pytest.approx(0.005, abs=2e-3)
    # run again: the finished members are kept, and the same seed gives the same file
    mtime = (tmp_path / "a" / "member_0" / "policy.pt").stat().st_mtime_ns
    assert main(args + ["--out", str(tmp_path / "a")]) == 0
    assert (tmp_path / "a" / "member_0" / "policy.pt").stat().st_mtime_ns == mtime
    assert main(args + ["--out", str(tmp_path / "b")]) == 0
    again = load_policy(tmp_path / "b" / "policy.pt")
    np.testing.assert_array_equal(again.drivers.z, policy.drivers.z)
    states = np.stack([validation.speed_mps[:, :10], validation.dv_mps[:, :10],
                       validation.gap_m[:, :10]], axis=-1)
    np.testing.assert_array_equal(again.act(states).accel_mps2, policy.act(states).accel_mps2)
    # another recipe over the same members is refused, not mixed in
    (tmp_path / "other.json").write_text(json.dumps({**TINY, "member": {
        **TINY["member"], "batch_size": 4}}))
    capsys.readouterr()
    assert main(["train", "--trainer", "ensemble", "--cache", str(tmp_path / "cache"),
                 "--config", str(tmp_path / "other.json"), "--seed", "4", "--out",
                 str(tmp_path / "a")]) == 2
    assert "member_0/policy.pt was trained by another recipe or fold" in capsys.readouterr().err
    # every training driver scored by the member that never saw it, beside IDM
    rows = unseen_scores(policy, train, IDMDriver(IDMParams()))
    assert {r["scored_by"] for r in rows} == {"member 0", "member 1"}
    assert all(r["scored_by"] == f"member {held[r['driver']]}" for r in rows)
    summary = site_summary(rows)
    assert sum(s["drivers"] for s in summary.values()) == len(held)
    assert {r["scored_by"] for r in unseen_scores(policy, validation, IDMDriver(IDMParams()))} \
        == {"ensemble"}
