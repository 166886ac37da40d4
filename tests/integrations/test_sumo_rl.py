"""sumo-rl's signal-control environments with learned drivers
(:mod:`atd3_sumo.integrations.sumo_rl`): short episodes on RESCO networks as the installed
sumo-rl ships them (cologne1 single-agent, cologne3 multi-agent), time in simulated
seconds at 0.1-s SUMO steps, a fresh set of learned drivers per episode, the refusals, the
message without sumo-rl, and docs/sumo_rl.md's script run as it is."""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import atd3_sumo.integrations.sumo_rl as srl

ROOT = Path(__file__).resolve().parents[2]


def _needs_sumo_rl():
    try:
        srl._import_sumo_rl()
    except ImportError as e:
        pytest.skip(str(e))


def _finite(x) -> bool:
    return bool(np.all(np.isfinite(np.asarray(x, dtype=float))))


@pytest.mark.sumo
def test_cologne1_single_agent_two_episodes(policy):
    _needs_sumo_rl()
    net = {**srl.resco_network("cologne1"), "num_seconds": 90}
    env = srl.learned_sumo_rl_env(**net, policy=policy, share=0.5, sumo_seed=3, delta_time=5,
                                  yellow_time=2, min_green=5, sumo_warnings=False)
    try:
        for episode in (1, 2):
            obs, info = env.reset()
            assert env.sumo.simulation.getDeltaT() == pytest.approx(0.1)
            assert env.sim_step == net["begin_time"]
            assert env.learned_drivers is not None and len(env.learned_episodes) == episode - 1
            ts = env.traffic_signals[env.ts_ids[0]]
            steps, done = 0, False
            while not done:
                before = (env.sim_step, ts.time_since_last_phase_change)
                obs, reward, terminated, truncated, info = env.step(steps % 2)
                # delta_time and the signal's phase timer count simulated seconds
                assert env.sim_step - before[0] == pytest.approx(5.0)
                # 5 s more in the phase, or 5 s since a phase change began (yellow included)
                assert ts.time_since_last_phase_change in (before[1] + 5, 5)
                assert _finite(obs) and _finite(reward), (obs, reward)
                assert _finite([info["system_mean_waiting_time"], info["system_total_stopped"]])
                steps += 1
                done = terminated or truncated
            assert steps == 90 // 5 and env.sim_step == net["begin_time"] + 90
        env.close()
        assert len(env.learned_episodes) == 2
        first, second = env.learned_episodes
        for ep in (first, second):
            s = ep.summary
            assert s["learned_control_steps"] > 0 and s["learned_vehicles"] > 0
            assert s["collisions_involving_learned"] == 0
            assert s["step_length_s"] == 0.1 and s["end_s"] - s["begin_s"] == 90
            assert len(ep.traces) == s["trace_rows"] > 0
            assert ep.traces["time_s"].min() >= net["begin_time"]
            assert set(ep.learned_vehicles["vehicle"]) == set(ep.traces["vehicle"])
        assert (first.episode, second.episode) == (1, 2)
        # a fresh set: the second episode's counts start over (same seed, same episode)
        for k in ("vehicles", "learned_vehicles", "learned_control_steps", "trace_rows"):
            assert second.summary[k] == first.summary[k], k
        assert env.learned_drivers is None
    finally:
        env.close()


@pytest.mark.sumo
@pytest.mark.slow
def test_every_vehicle_learned_on_cologne1_keeps_the_collision_rule():
    """cologne1 at 7:00, every vehicle learned, fixed time, through sumo-rl: no collision, no
    teleport. The sumo-rl study's one collision before ``too_close`` was here: SUMO braked a
    follower to 3 mm beyond its minGap after a cut-in, and no learned command could stop it
    in time. The drivers are policies/atd3_distilled.pt's, whose episode of seed 1 met that
    situation when this test was written (1 vehicle-step ``too_close``, not asserted: whether
    a chaotic episode meets it changes with the code and the driver); the rule itself is
    tested on a cut-in built for it
    (``tests/sumo/test_sumo_junctions.py::test_a_cut_in_at_the_collision_gap_is_sumos_where_no_command_keeps_it``)."""
    from atd3_sumo.policy_file import load_policy
    from atd3_sumo.shipped import POLICY_PATH

    _needs_sumo_rl()
    policy = load_policy(POLICY_PATH.with_name("atd3_distilled.pt"))
    net = {**srl.resco_network("cologne1"), "num_seconds": 900}
    env = srl.learned_sumo_rl_env(**net, policy=policy, share=1.0, sumo_seed=1,
                                  fixed_ts=True, sumo_warnings=False, keep_traces=False)
    try:
        env.reset()
        done = False
        while not done:
            *_, terminated, truncated, _ = env.step(0)
            done = terminated or truncated
    finally:
        env.close()
    summary = env.learned_episodes[-1].summary
    assert summary["collisions"] == 0 and summary["faults"]["teleports"] == 0


@pytest.mark.sumo
def test_cologne3_parallel_multi_agent(policy, tmp_path):
    _needs_sumo_rl()
    net = {**srl.resco_network("cologne3"), "num_seconds": 60}
    env = srl.learned_sumo_rl_parallel_env(**net, policy=policy, share=0.3, sumo_seed=1,
                                           sumo_warnings=False, episodes_dir=tmp_path,
                                           keep_traces=False)
    try:
        obs, infos = env.reset()
        agents = list(env.possible_agents)
        assert len(agents) == 3 and set(obs) == set(agents)
        steps = 0
        while env.agents:
            actions = {a: env.action_space(a).sample() for a in env.agents}
            obs, rewards, terms, truncs, infos = env.step(actions)
            assert all(_finite(o) for o in obs.values())
            assert all(_finite(r) for r in rewards.values())
            steps += 1
        assert steps == 60 // 5
        core = env.unwrapped
        assert core.env.sim_step == net["begin_time"] + 60
        env.close()
        (ep,) = core.learned_episodes
        s = ep.summary
        assert s["learned_control_steps"] > 0 and s["collisions_involving_learned"] == 0
        assert ep.traces is None and ep.folder == tmp_path / "episode_0001"
        for name in ("traces.parquet", "summary.json", "learned_vehicles.csv"):
            assert (ep.folder / name).is_file(), name
    finally:
        env.close()


def test_step_length_refused():
    _needs_sumo_rl()
    net = srl.resco_network("cologne1")
    for cmd in ("--step-length 1", "--step-length=0.5", "--no-warnings --step-length 0.2"):
        with pytest.raises(ValueError, match=r"--step-length .*policy decides every 0\.1 s"):
            srl.learned_sumo_rl_env(**net, additional_sumo_cmd=cmd)
    with pytest.raises(ValueError, match="whole simulated seconds"):
        srl.learned_sumo_rl_env(**net, delta_time=2.5)
    with pytest.raises(ValueError, match=r"outside \[0, 1\]"):
        srl.learned_sumo_rl_env(**net, share=1.5)
    assert srl._sumo_cmd("--step-length 0.1", 0.1, True).split().count("--step-length") == 1
    assert srl._sumo_cmd(None, 0.1, False).split() == ["--step-length", "0.1",
                                                       "--no-step-log", "true"]
    with pytest.raises(ValueError, match="no RESCO network 'nowhere'.*cologne1"):
        srl.resco_network("nowhere")


def test_missing_sumo_rl_one_line_message(monkeypatch):
    monkeypatch.setitem(sys.modules, "sumo_rl", None)
    monkeypatch.setattr(srl, "_CLASSES", {})
    for make in (srl.learned_sumo_rl_env, srl.learned_sumo_rl_parallel_env):
        with pytest.raises(ImportError) as e:
            make("a.net.xml", "a.rou.xml")
        assert str(e.value) == srl.MISSING_MESSAGE and "\n" not in str(e.value)
        assert "pip install -e '.[sumo-rl]'" in str(e.value)
        assert "pip install 'atd3-sumo[sumo-rl]'" in str(e.value)
    with pytest.raises(ImportError, match="sumo-rl is not installed"):
        srl.LearnedDriversSumoEnv  # noqa: B018


def test_import_without_sumo_rl():
    code = ("import sys; sys.modules['sumo_rl'] = None\n"
            "import atd3_sumo, atd3_sumo.integrations.sumo_rl as m\n"
            "try:\n    m.resco_network('cologne1')\n"
            "except ImportError as e:\n    print(e)\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True, cwd=ROOT)
    assert out.stdout.strip() == srl.MISSING_MESSAGE


def _first_python_block(path: Path) -> str:
    m = re.search(r"```python\n(.*?)```", path.read_text(), re.S)
    assert m, f"{path} has no python block"
    return m.group(1)


@pytest.mark.sumo
def test_docs_script_runs_as_is(tmp_path):
    _needs_sumo_rl()
    script = tmp_path / "script.py"
    script.write_text(_first_python_block(ROOT / "docs" / "sumo_rl.md"))
    env = {k: v for k, v in os.environ.items() if k != "LIBSUMO_AS_TRACI"}
    out = subprocess.run([sys.executable, str(script)], capture_output=True, text=True,
                         cwd=ROOT, env=env, timeout=120)
    assert out.returncode == 0, out.stderr[-3000:]
    m = re.search(r"(\d+) of (\d+) vehicles learned, (\d+) decisions by learned drivers, "
                  r"(\d+) collisions involving them", out.stdout)
    assert m, out.stdout
    learned, _, decisions, collisions = map(int, m.groups())
    assert learned > 0 and decisions > 0 and collisions == 0
