"""Nothing lost when work stops (:mod:`atd3_sumo.interrupt`): SIGTERM to a real `atd3-sumo
train` process stops it at the end of the epoch, keeps the checkpoint, and `--resume`
finishes the same run as one that was never interrupted; and files are written whole or not
at all, with the mode a plain open or mkdir gives (a policy file, a figure, a run's folder),
under two umasks."""

from __future__ import annotations

import json
import os
import signal
import stat
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from atd3_sumo.data.synthetic import synthetic_episodes
from atd3_sumo.interrupt import (
    replace_dir,
    staging_dir,
    write_atomically,
    write_text_atomically,
)
from atd3_sumo.policy_file import load_policy

ROOT = Path(__file__).resolve().parents[2]
MAIN = "import sys; from atd3_sumo.cli import main; sys.exit(main())"
TINY = {"epochs": 6, "cycles_per_epoch": 20, "updates_per_cycle": 2, "env_batch": 4,
        "batch_size": 32, "critic_hidden_size": 16, "actor": {"hidden_size": 16}}


def _train(root: Path, out: str, *extra: str) -> subprocess.Popen:
    path = os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")])
    env = {**os.environ, "PYTHONPATH": path}
    argv = ["train", "--cache", str(root / "cache"), "--config", str(root / "tiny.json"),
            "--seed", "4", "--trainer", "td3", "--out", str(root / out), *extra]
    return subprocess.Popen([sys.executable, "-c", MAIN, *argv], cwd=ROOT, env=env, text=True,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE)


def _history(run: Path) -> list[float]:
    lines = (run / "history.jsonl").read_text().splitlines()
    return [json.loads(line)["val_rmspe"] for line in lines]


@pytest.mark.slow
def test_sigterm_keeps_the_checkpoint_and_resume_matches_uninterrupted(tmp_path):
    (tmp_path / "cache").mkdir()
    for seed, split in enumerate(("train", "validation", "test")):
        synthetic_episodes(8, n_steps=120, seed=seed).save(tmp_path / "cache" / f"{split}.npz")
    (tmp_path / "tiny.json").write_text(json.dumps(TINY))
    full = _train(tmp_path, "full")
    cut = _train(tmp_path, "cut")
    checkpoint = tmp_path / "cut" / "checkpoint.pt"
    deadline = time.monotonic() + 240
    while not checkpoint.exists() and cut.poll() is None and time.monotonic() < deadline:
        time.sleep(0.02)
    assert checkpoint.exists(), cut.communicate()
    cut.send_signal(signal.SIGTERM)  # during epoch 2 (or later): the first one is written
    out, err = cut.communicate(timeout=240)
    assert cut.returncode == 128 + signal.SIGTERM, err
    assert "Traceback" not in err
    assert "SIGTERM: training stops at its next checkpoint" in err
    stopped = err.strip().splitlines()[-1]
    assert "stopped after epoch" in stopped and f"of {TINY['epochs']}; checkpoint" in stopped
    assert "--resume" in stopped
    assert checkpoint.exists() and not (tmp_path / "cut" / "policy.pt").exists()

    resumed = _train(tmp_path, "cut", "--resume")
    assert resumed.wait(timeout=300) == 0, resumed.communicate()
    assert full.wait(timeout=300) == 0, full.communicate()
    assert _history(tmp_path / "cut") == pytest.approx(_history(tmp_path / "full"))
    assert len(_history(tmp_path / "full")) == TINY["epochs"]
    states = np.random.default_rng(0).normal(12, 3, (5, 10, 3))
    a, b = (load_policy(tmp_path / run / "policy.pt").act(states).accel_mps2
            for run in ("cut", "full"))
    np.testing.assert_allclose(a, b, rtol=1e-6)


# -- files written whole ------------------------------------------------------------------

@pytest.fixture(params=[0o022, 0o077])
def umask(request):
    before = os.umask(request.param)
    yield request.param
    os.umask(before)


def _mode(path) -> int:
    return stat.S_IMODE(os.stat(path).st_mode)


def test_a_file_gets_the_umasks_mode_and_replaces_the_old_one(tmp_path, umask):
    path = tmp_path / "deep" / "er" / "a.json"
    write_text_atomically(path, "old")
    assert write_text_atomically(path, "new") == path
    assert path.read_text() == "new" and _mode(path) == 0o666 & ~umask
    assert os.listdir(path.parent) == ["a.json"]  # no temporary file left


def test_a_failed_write_leaves_the_old_file_and_no_temporary(tmp_path, umask):
    path = tmp_path / "policy.pt"
    path.write_bytes(b"kept")
    seen = []

    def half_then_fail(tmp):
        tmp.write_bytes(b"half")
        seen.append((tmp, list(tmp_path.glob("*.pt"))))
        raise OSError("disk full")

    with pytest.raises(OSError, match="disk full"):
        write_atomically(path, half_then_fail)
    assert path.read_bytes() == b"kept" and os.listdir(tmp_path) == ["policy.pt"]
    # the writer saw a hidden sibling that no glob for the file's suffix finds
    tmp, globbed = seen[0]
    assert tmp.parent == tmp_path and tmp.name.startswith(".policy.pt.")
    assert tmp.suffix == ".tmp" and globbed == [path]


def test_policy_files_and_figures_are_readable_as_their_folder(tmp_path, umask):
    import torch

    from atd3_sumo.figures import new_figure, save_png
    from atd3_sumo.models.actors import ActorSpec, build_actor
    from atd3_sumo.observation import ObsNormalizer
    from atd3_sumo.policy_file import load_policy, save_policy

    spec = ActorSpec(hidden_size=8)
    torch.manual_seed(0)
    path = tmp_path / "p.pt"
    save_policy(path, build_actor(spec), spec, ObsNormalizer.identity())
    assert _mode(path) == 0o666 & ~umask
    assert load_policy(path).spec == spec
    fig, ax = new_figure()
    ax.plot([0, 1])
    png = save_png(fig, tmp_path / "f.png")
    assert _mode(png) == 0o666 & ~umask and png.read_bytes()[:4] == b"\x89PNG"
    # a PNG whatever the name says
    assert save_png(fig, tmp_path / "diagram").read_bytes()[:4] == b"\x89PNG"
    assert sorted(os.listdir(tmp_path)) == ["diagram", "f.png", "p.pt"]


def test_a_staging_folder_is_new_hidden_and_of_the_umasks_mode(tmp_path, umask):
    out = tmp_path / "runs" / "demo"
    a, b = staging_dir(out), staging_dir(out)
    assert a != b and a.parent == b.parent == out.parent
    assert a.name.startswith(".demo.partial-") and not list(a.iterdir())
    assert _mode(a) == 0o777 & ~umask


def test_a_staged_folder_replaces_the_old_one_whole(tmp_path):
    out = tmp_path / "cache"
    for version in ("first", "second"):  # no folder yet, then one to replace
        new = staging_dir(out)
        (new / "manifest.json").write_text(version)
        replace_dir(new, out)
        assert (out / "manifest.json").read_text() == version
        assert os.listdir(tmp_path) == ["cache"] and os.listdir(out) == ["manifest.json"]
