"""SIGTERM to a real `atd3-sumo train` process: it stops at the end of the epoch, keeps the
checkpoint, and `--resume` finishes the same run as one that was never interrupted."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from atd3_sumo.data.synthetic import synthetic_episodes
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
