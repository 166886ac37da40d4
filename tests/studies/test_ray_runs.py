"""Runs as Ray tasks (atd3_sumo.studies.ray_runs) on a real Ray: truncated results are not
cached, only dead workers are retried, worker output reaches the driver, a task can have a
process of its own, a node that dies is said in one line that keeps the finished runs, and
a two-node cluster gives the results of a local Ray."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from atd3_sumo.studies.ray_runs import (
    TRUNCATED,
    ParallelConfig,
    RayNodeLost,
    ResultCache,
    run_all,
)
from tests.ray_cluster import WORKER_ENV, two_node_cluster

pytest.importorskip("ray")

# The task functions: module-level, so that workers import them (tests/ via WORKER_ENV).

def cut_short(x: int, complete: bool) -> dict:
    """A run that says whether it ran to its end."""
    return {"x": x, "complete": complete}


def stop_or_finish(complete: bool, stop_pid: int | None = None) -> dict:
    """Returns at once; with ``stop_pid``, sends that process SIGTERM after 3 s and hangs."""
    if stop_pid is not None:
        time.sleep(3.0)
        os.kill(stop_pid, signal.SIGTERM)
        time.sleep(120.0)
    return {"complete": complete}


def attempt(kind: str, attempts_dir: str) -> dict:
    """Counts its attempts as files; 'raise' raises, 'die' kills its worker every time,
    'die_once' on its first attempt only."""
    n = len(list(Path(attempts_dir).glob(f"{kind}.*")))
    (Path(attempts_dir) / f"{kind}.{n}").touch()
    if kind == "raise":
        raise ValueError("the same every time")
    if kind == "die" or (kind == "die_once" and n == 0):
        os._exit(1)
    return {"attempts": n + 1}


def shout(line: str) -> dict:
    """Prints a line on stdout and one on stderr."""
    print(f"{line} out", flush=True)
    print(f"{line} err", file=sys.stderr, flush=True)
    return {}


def square(x: int, pause_s: float) -> dict:
    """A pure result, with where it was computed (after a pause, so that a run waits for a
    free CPU rather than all runs going to the first one)."""
    import ray

    time.sleep(pause_s)
    ctx = ray.get_runtime_context()
    return {"x": x, "square": x * x, "node": ctx.get_node_id(), "pid": os.getpid()}


def kill_node_agent(pause_s: float) -> dict:
    """Kills the dashboard agent of this worker's node (its raylet's other child), which the
    raylet is fate-shared with: the node dies."""
    time.sleep(pause_s)
    raylet = os.getppid()
    for proc in Path("/proc").iterdir():
        try:
            stat = (proc / "stat").read_text()
            cmd = (proc / "cmdline").read_bytes()
        except OSError:
            continue
        if int(stat.rpartition(")")[2].split()[1]) == raylet and b"DashboardAgent" in cmd:
            os.kill(int(proc.name), signal.SIGKILL)
    time.sleep(120.0)
    return {}


def square_or_kill(kind: str, **kw) -> dict:
    return kill_node_agent(**kw) if kind == "kill" else square(**kw)


def _cfg(**kw) -> ParallelConfig:
    return ParallelConfig(progress=False, runtime_env=WORKER_ENV, **kw)


def test_a_truncated_run_fails_and_is_not_cached(tmp_path):
    cache = ResultCache(tmp_path / "runs")
    jobs = {"cut": {"x": 1, "complete": False}, "whole": {"x": 2, "complete": True}}
    cut, whole = run_all(cut_short, jobs, cache, _cfg(workers=2))
    assert cut.result is None and cut.error == TRUNCATED and "truncated" in cut.error
    assert not cache.path("cut").exists()
    assert whole.error is None and cache.get("whole") == {"x": 2, "complete": True}


STOPPED_DRIVER = """
import os, sys
from atd3_sumo.studies.ray_runs import ParallelConfig, ResultCache, run_all
from tests.ray_cluster import WORKER_ENV
from test_ray_runs import stop_or_finish
jobs = {"whole": {"complete": True}, "cut": {"complete": False},
        "hung": {"complete": True, "stop_pid": os.getpid()}}
run_all(stop_or_finish, jobs, ResultCache(sys.argv[1]),
        ParallelConfig(workers=3, progress=False, runtime_env=WORKER_ENV))
"""


@pytest.mark.slow
def test_a_stopped_driver_keeps_only_the_complete_runs(tmp_path):
    """SIGTERM to the driver: the run going on is cancelled, KeyboardInterrupt is raised,
    the complete run stays cached and the truncated one is not."""
    env = {**os.environ, **WORKER_ENV["env_vars"]}  # the driver imports from tests/ too
    t0 = time.monotonic()
    driver = subprocess.run([sys.executable, "-c", STOPPED_DRIVER, str(tmp_path)], env=env,
                            capture_output=True, text=True, timeout=110)
    assert time.monotonic() - t0 < 60  # the hung run (120 s) was not waited for
    assert driver.returncode != 0 and "KeyboardInterrupt: signal 15" in driver.stderr
    assert "SIGTERM: cancelling the runs in flight" in driver.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["whole.json"]


@pytest.mark.slow
def test_only_a_dead_worker_is_retried(tmp_path):
    """An exception is deterministic: one attempt. A worker process that dies is replaced
    and its run tried again, up to `retries` times."""
    tries = tmp_path / "tries"
    tries.mkdir()
    jobs = {k: {"kind": k, "attempts_dir": str(tries)} for k in ("raise", "die_once", "die")}
    raised, died_once, died = run_all(attempt, jobs, ResultCache(tmp_path / "runs"),
                                      _cfg(workers=2, retries=1))
    count = {k: len(list(tries.glob(f"{k}.*"))) for k in jobs}
    assert count == {"raise": 1, "die_once": 2, "die": 2}
    assert raised.result is None and raised.error == "ValueError: the same every time"
    assert died_once.error is None and died_once.result == {"attempts": 2}
    assert died.result is None and "WorkerCrashedError" in died.error


def test_worker_output_reaches_the_driver(tmp_path, capfd):
    run_all(shout, {"a": {"line": "hello from the worker"}}, ResultCache(tmp_path),
            _cfg(workers=1))
    out, err = capfd.readouterr()
    assert "hello from the worker out" in out + err
    assert "hello from the worker err" in out + err


def _pure(outcomes) -> dict:
    """The results without where they were computed."""
    assert all(o.error is None for o in outcomes), [o.error for o in outcomes]
    return {o.key: {k: v for k, v in o.result.items() if k not in ("node", "pid")}
            for o in outcomes}


@pytest.mark.slow
def test_fresh_process_runs_every_task_in_a_worker_of_its_own(tmp_path):
    jobs = {f"j{x}": {"x": x, "pause_s": 0.0} for x in range(4)}
    fresh = run_all(square, jobs, ResultCache(tmp_path / "fresh"), _cfg(workers=1),
                    fresh_process=True)
    assert len({o.result["pid"] for o in fresh}) == 4
    reused = run_all(square, jobs, ResultCache(tmp_path / "reused"), _cfg(workers=1))
    assert len({o.result["pid"] for o in reused}) == 1  # one worker, one process
    assert _pure(fresh) == _pure(reused)


def test_a_dead_node_says_in_one_line_that_the_finished_runs_are_kept(tmp_path):
    jobs = {f"j{x}": {"kind": "square", "x": x, "pause_s": 0.2} for x in range(3)}
    jobs["kill"] = {"kind": "kill", "pause_s": 2.0}
    cache = ResultCache(tmp_path / "runs")
    with pytest.raises(RayNodeLost) as lost:
        run_all(square_or_kill, jobs, cache, _cfg(workers=2))
    said = str(lost.value)
    assert "\n" not in said and said.startswith("the Ray node of this study died")
    assert f"kept in {cache.directory}: run the same command again to resume" in said
    assert sorted(p.stem for p in cache.directory.glob("*.json")) == ["j0", "j1", "j2"]


def test_a_two_node_cluster_gives_the_local_results(tmp_path):
    jobs = {f"j{x}": {"x": x, "pause_s": 1.0} for x in range(6)}
    local = run_all(square, jobs, ResultCache(tmp_path / "local"), _cfg(workers=2))
    with two_node_cluster(tmp_path) as address:
        remote = run_all(square, jobs, ResultCache(tmp_path / "cluster"),
                         _cfg(address=address))
        assert len(_raylets(address)) == 2
    assert _pure(remote) == _pure(local)
    assert len({o.result["node"] for o in remote}) == 2  # both nodes ran runs
    # nothing is left of the cluster: its raylets, its workers
    assert _raylets(address) == []
    workers = {o.result["pid"] for o in remote}
    assert not [pid for pid in workers if Path(f"/proc/{pid}").exists()]


def _raylets(address: str) -> list[str]:
    """The pids of the raylets of the cluster at ``address`` (HOST:PORT)."""
    pattern = f"raylet .*--gcs-address=[^ ]*:{address.rsplit(':', 1)[1]} "
    return subprocess.run(["pgrep", "-f", pattern], capture_output=True,
                          text=True).stdout.split()
