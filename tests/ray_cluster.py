"""A real two-node Ray cluster on this machine, for tests that run work on a cluster.

``two_node_cluster(tmp_dir)`` starts a head node and a second node (separate ``ray start``
processes, one CPU each) and yields the head's address for ``ParallelConfig(address=...)``;
on leaving, it stops both nodes and every process they started. E.g. to check that a whole
zone study gives on a cluster what it gives locally::

    from tests.ray_cluster import two_node_cluster

    def test_a_study_on_a_cluster(tmp_path):
        local = placement_study(..., tmp_path / "local", cfg, ParallelConfig(workers=2))
        with two_node_cluster(tmp_path) as address:
            remote = placement_study(..., tmp_path / "cluster", cfg,
                                     ParallelConfig(address=address))
        # compare the measures of local.runs and remote.runs

``run_all`` shuts down a Ray it started itself, so a local run and a cluster run can follow
each other in one process (call ``ray.shutdown()`` first where a fixture holds a local Ray).
A task function defined under tests/ needs ``runtime_env=WORKER_ENV`` to be found by the
workers; the package's own (e.g. the study's) need nothing. Each node has its own Ray temp
dir and ports, so the cluster leaves alone any other Ray on this machine.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path

RAY = Path(sys.executable).with_name("ray")
"""The ray command of the interpreter running the tests."""

TESTS = Path(__file__).resolve().parent

WORKER_ENV = {"env_vars": {"PYTHONPATH": os.pathsep.join(
    p for p in (str(TESTS.parent), *sorted(str(d) for d in TESTS.iterdir() if d.is_dir()
                                           and d.name != "__pycache__"),
                os.environ.get("PYTHONPATH")) if p)}}
"""A runtime_env that lets Ray workers import the modules of tests/ and its folders: a task
function is pickled by reference to its module, and Ray puts only the driver's cwd (and
script's folder) on the workers' path, not the folders that pytest puts on the driver's
(the repository root too, for ``tests.ray_cluster``)."""

START_S = 120.0
"""How long the nodes may take to come up (a loaded two-core machine is slow)."""


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _node_args(temp_dir: Path) -> list[str]:
    """What both nodes are started with; every port Ray would otherwise take by default
    (shared with any other Ray on this machine) is a free one."""
    ports = ("node-manager-port", "object-manager-port", "dashboard-agent-listen-port",
             "dashboard-agent-grpc-port", "runtime-env-agent-port", "metrics-export-port")
    return ["--block", "--num-cpus=1", "--object-store-memory=200000000",
            "--node-ip-address=127.0.0.1", "--disable-usage-stats", f"--temp-dir={temp_dir}",
            *(f"--{p}={_free_port()}" for p in ports)]


def _wait_for_port(port: int, deadline: float) -> bool:
    """Whether something listens on the port before the deadline."""
    while time.monotonic() < deadline:
        with socket.socket() as s:
            if s.connect_ex(("127.0.0.1", port)) == 0:
                return True
        time.sleep(0.2)
    return False


def _wait_for_nodes(address: str, count: int, deadline: float) -> bool:
    """Whether the cluster has ``count`` nodes alive before the deadline, asked by a
    driver in a process of its own (this one may start or join a Ray of its own later)."""
    code = f"""
import time, ray
ray.init(address={address!r}, logging_level="ERROR", log_to_driver=False)
while sum(n["Alive"] for n in ray.nodes()) < {count} and time.monotonic() < {deadline}:
    time.sleep(0.5)
print(sum(n["Alive"] for n in ray.nodes()))
"""
    # time.monotonic() is system-wide on Linux, so the deadline means the same there
    try:
        run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                             timeout=max(deadline - time.monotonic(), 1.0))
    except subprocess.TimeoutExpired:
        return False
    return run.returncode == 0 and run.stdout.split()[-1:] == [str(count)]


def _stop(procs: list[subprocess.Popen]) -> None:
    """Stop the nodes, the other node first (so that it does not wait for a gone head): on
    SIGTERM a blocking ``ray start`` drains its node through the head and stops what it
    started (the raylet ends its workers). Whatever is left of their sessions is killed."""
    for proc in reversed(procs):
        proc.terminate()  # ``ray start`` alone: its node's processes must outlive the drain
        with contextlib.suppress(subprocess.TimeoutExpired):
            proc.wait(timeout=30)
    for pid in _session_members({proc.pid for proc in procs}):
        with contextlib.suppress(ProcessLookupError):
            os.kill(pid, signal.SIGKILL)
    for proc in procs:
        with contextlib.suppress(subprocess.TimeoutExpired):
            proc.wait(timeout=5)


def _session_members(sessions: set[int]) -> list[int]:
    """The live processes (pids) whose session id is one of ``sessions`` (each node is
    started as a session leader, so its pid is the session id of all it starts)."""
    pids = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:  # the process is gone
            continue
        if fields[0] != "Z" and int(fields[3]) in sessions:
            pids.append(int(stat.parent.name))
    return pids


@contextlib.contextmanager
def two_node_cluster(tmp_dir: str | Path) -> Iterator[str]:
    """A head node and one more node on 127.0.0.1, one CPU each; yields the address
    ('127.0.0.1:PORT') once both nodes are up, and stops them on exit. Their logs are
    kept in ``tmp_dir`` (head.log, node.log); the Ray temp dirs are short ones under the
    system's temp dir (a socket path has at most 107 characters) and are removed."""
    tmp_dir = Path(tmp_dir)
    ray_tmp = Path(tempfile.mkdtemp(prefix="raycl"))
    port = _free_port()
    address = f"127.0.0.1:{port}"
    starts = {
        "head": ["--head", f"--port={port}", "--include-dashboard=false",
                 f"--dashboard-port={_free_port()}"],
        "node": [f"--address={address}"],
    }
    procs: list[subprocess.Popen] = []
    deadline = time.monotonic() + START_S
    try:
        for name, args in starts.items():
            with open(tmp_dir / f"{name}.log", "w") as log:
                # a session of its own, so that _stop finds everything the node started
                procs.append(subprocess.Popen(
                    [str(RAY), "start", *args, *_node_args(ray_tmp / name)],
                    stdout=log, stderr=subprocess.STDOUT, start_new_session=True))
            # the second node joins a head that is listening
            up = (_wait_for_port(port, deadline) if name == "head"
                  else _wait_for_nodes(address, 2, deadline))
            if not up or any(p.poll() is not None for p in procs):
                logs = {n: (tmp_dir / f"{n}.log").read_text()[-2000:] for n in starts
                        if (tmp_dir / f"{n}.log").exists()}
                raise RuntimeError(f"the Ray cluster did not start: {logs}")
        yield address
    finally:
        _stop(procs)
        shutil.rmtree(ray_tmp, ignore_errors=True)
