"""Distillation: students that keep their members' folds and drivers, learn to decide as
their members do, are calibrated as an ensemble, and the same seed gives the same file."""

import json

import numpy as np
import pytest

from atd3_sumo.cli import main
from atd3_sumo.data.paths import default_source_dir
from atd3_sumo.data.prepare import load_split, prepare
from atd3_sumo.evaluation.unseen_drivers import held_out_by
from atd3_sumo.policy_file import load_policy
from atd3_sumo.training.distillation import DistillConfig

NGSIM = default_source_dir()
TEACHER = {"members": 2, "member": {"phases": [[20, 4]], "batch_size": 8,
                                     "eval_every_updates": 2, "actor": {"hidden_size": 8}}}
STUDENT = {"hidden_size": 4, "updates": 30, "rollout_steps": 20, "batch_size": 8,
           "eval_every_updates": 10}


def test_bad_distillation_configs_are_refused():
    with pytest.raises(ValueError, match="unknown distillation config keys"):
        DistillConfig.from_dict({"hidden": 16})
    with pytest.raises(ValueError, match="hidden_size must be at least 1"):
        DistillConfig.from_dict({"hidden_size": 0})
    with pytest.raises(ValueError, match="batch_size must be at least 2"):
        DistillConfig(batch_size=1)
    with pytest.raises(ValueError, match="unknown_driver_share and drawn_driver_share"):
        DistillConfig(unknown_driver_share=0.5, drawn_driver_share=0.5)
    with pytest.raises(ValueError, match="barrier_weight"):
        DistillConfig(barrier_weight=-1.0)
    with pytest.raises(ValueError, match="spread_percentile"):
        DistillConfig(spread_percentile=100.0)


@pytest.mark.skipif(not NGSIM.is_dir(), reason=f"no NGSIM data at {NGSIM}")
def test_students_keep_their_members_folds_and_learn_to_decide_as_they_do(tmp_path, capsys):
    files = sorted((NGSIM / "i80_reconstructed").glob("i80_*.csv"))[:12]
    files += sorted((NGSIM / "us101_atd3_reference").glob("train*.csv"))[:6]
    cache = tmp_path / "cache"
    prepare(files, cache)
    (tmp_path / "teacher.json").write_text(json.dumps(TEACHER))
    (tmp_path / "student.json").write_text(json.dumps(STUDENT))
    assert main(["train", "--trainer", "ensemble", "--cache", str(cache), "--config",
                 str(tmp_path / "teacher.json"), "--out", str(tmp_path / "t")]) == 0
    teacher_path = tmp_path / "t" / "policy.pt"
    args = ["train", "--trainer", "distil", "--teacher", str(teacher_path), "--cache",
            str(cache), "--config", str(tmp_path / "student.json")]
    assert main(args + ["--out", str(tmp_path / "a")]) == 0
    teacher, policy = load_policy(teacher_path), load_policy(tmp_path / "a" / "policy.pt")
    assert policy.members == 2 and policy.spec.hidden_size == 4
    # every student keeps its member's fold and driver vectors: unseen stays unseen
    assert held_out_by(policy) == held_out_by(teacher)
    np.testing.assert_array_equal(policy.drivers.z, teacher.drivers.z)
    assert policy.drivers.driver_ids == teacher.drivers.driver_ids
    assert policy.normalizer.to_dict() == teacher.normalizer.to_dict()
    # it learns its member's decisions: the imitation error falls as it trains; the kept
    # update has the fewest fold collisions and, among those, the nearest decisions
    for k in range(2):
        history = [json.loads(line) for line in
                   (tmp_path / "a" / f"student_{k}" / "history.jsonl").read_text().splitlines()]
        assert history[-1]["accel_mse"] < history[0]["accel_mse"]
        kept = min(history, key=lambda r: (r["val_collisions"] + r["val_drawn_collisions"],
                                           r["val_imitation_mse"]))
        assert policy.metadata["members"][k]["best_update"] == kept["update"]
    # calibrated on the validation split as an ensemble is
    validation = load_split("validation", cache)
    assert policy.spread_threshold is not None
    assert policy.combine == policy.metadata["calibration"]["combine"]
    assert policy.metadata["validation_digest"] == validation.digest()
    # the same seed gives the same file; a finished student is kept, another config refused
    mtime = (tmp_path / "a" / "student_0" / "policy.pt").stat().st_mtime_ns
    assert main(args + ["--out", str(tmp_path / "a")]) == 0
    assert (tmp_path / "a" / "student_0" / "policy.pt").stat().st_mtime_ns == mtime
    assert main(args + ["--out", str(tmp_path / "b")]) == 0
    again = load_policy(tmp_path / "b" / "policy.pt")
    states = np.stack([validation.speed_mps[:, :10], validation.dv_mps[:, :10],
                       validation.gap_m[:, :10]], axis=-1)
    np.testing.assert_array_equal(again.act(states).accel_mps2, policy.act(states).accel_mps2)
    (tmp_path / "other.json").write_text(json.dumps({**STUDENT, "updates": 20}))
    capsys.readouterr()
    assert main(["train", "--trainer", "distil", "--teacher", str(teacher_path), "--cache",
                 str(cache), "--config", str(tmp_path / "other.json"), "--out",
                 str(tmp_path / "a")]) == 2
    assert "student_0/policy.pt was distilled by another configuration" in \
        capsys.readouterr().err
    # the students are the teacher's members' by their weights: a renamed teacher keeps
    # them, another teacher (here another seed) is refused rather than given them
    (tmp_path / "renamed.pt").write_bytes(teacher_path.read_bytes())
    assert main(["train", "--trainer", "distil", "--teacher", str(tmp_path / "renamed.pt"),
                 "--cache", str(cache), "--config", str(tmp_path / "student.json"),
                 "--out", str(tmp_path / "a")]) == 0
    assert (tmp_path / "a" / "student_0" / "policy.pt").stat().st_mtime_ns == mtime
    (tmp_path / "teacher1.json").write_text(json.dumps({**TEACHER, "seed": 1}))
    assert main(["train", "--trainer", "ensemble", "--cache", str(cache), "--config",
                 str(tmp_path / "teacher1.json"), "--out", str(tmp_path / "t1")]) == 0
    capsys.readouterr()
    assert main(args[:4] + [str(tmp_path / "t1" / "policy.pt")] + args[5:]
                + ["--out", str(tmp_path / "a")]) == 2
    assert "student_0/policy.pt was distilled from another teacher" in capsys.readouterr().err
    # a teacher is named with distil only, and must come from the same training split
    assert main(["train", "--trainer", "distil", "--cache", str(cache), "--out",
                 str(tmp_path / "c")]) == 2
    assert "--teacher names the ensemble to distil" in capsys.readouterr().err
    prepare(files[:8] + files[12:], tmp_path / "other_cache")
    assert main(["train", "--trainer", "distil", "--teacher", str(teacher_path), "--cache",
                 str(tmp_path / "other_cache"), "--out", str(tmp_path / "d")]) == 2
    assert "trained on another training split" in capsys.readouterr().err
    assert not (tmp_path / "c").exists() and not (tmp_path / "d").exists()


def test_rollouts_are_driven_by_unknown_own_and_drawn_drivers_in_their_shares():
    import torch

    from atd3_sumo.training.distillation import _rollout_drivers

    z_of = torch.tensor([[1.0, 0.0], [0.0, 1.0], [2.0, 2.0]]).repeat(400, 1)  # 3 drivers
    pick = torch.arange(len(z_of))
    z = _rollout_drivers(z_of, torch.unique(z_of, dim=0), pick, DistillConfig(),
                         torch.Generator().manual_seed(0))
    unknown = (z == 0).all(1)
    own = (z == z_of).all(1) & ~unknown
    drawn = ~unknown & ~own
    assert (z[drawn][:, None] == torch.unique(z_of, dim=0)[None]).all(-1).any(-1).all()
    # a draw of the window's own driver counts as own: a third of the drawn share
    assert unknown.float().mean() == pytest.approx(0.5, abs=0.04)
    assert drawn.float().mean() == pytest.approx(0.25 * 2 / 3, abs=0.04)
