"""Faults inside SUMO are survived and counted; an interrupted run keeps what it did; the
same seed gives byte-identical outputs in separate processes. Every fault is made on
purpose in a real SUMO run (a vehicle removed with libsumo, a jam teleport, a policy whose
weights give NaN, a collision), every signal is sent to a real subprocess."""

from __future__ import annotations

import copy
import hashlib
import io
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pandas as pd
import pytest

from atd3_sumo.sumo.control.controller import ControllerConfig
from atd3_sumo.sumo.run.runner import RunConfig, StepHook, run_scenario
from atd3_sumo.sumo.scenario.description import load_scenario

pytestmark = pytest.mark.sumo

ALLOW = ControllerConfig(envelope="allow")
ROOT = Path(__file__).resolve().parents[2]


def _learned_fcd_rows(out: Path) -> int:
    fcd = pd.read_parquet(out / "fcd.parquet")
    return int((fcd["vehicle_type"].str.split("@").str[0] == "learned").sum())


class _Remove(StepHook):
    """Removes a vehicle right after SUMO's step k, before the controller reads it."""

    def __init__(self, vehicle: str, k: int):
        self.vehicle, self.k = vehicle, k

    def after_step(self, k, controller):
        import libsumo

        if k == self.k:
            libsumo.vehicle.remove(self.vehicle)


def test_vehicle_removed_mid_run_is_dropped(policy, tmp_path):
    """A vehicle the user's own code removes leaves through SUMO's arrived list, as an
    arrival: its trace ends, and its follower follows the vehicle ahead of it."""
    s = run_scenario(load_scenario("ring"), policy, tmp_path / "r",
                     RunConfig(seed=0, share=1.0, duration_s=6.0, progress=False,
                               controller=ALLOW), _Remove("init0.3", 30))
    assert s["faults"]["removed_vehicles"] == 0 and s["faults"]["vanished_vehicles"] == 0
    trace = pd.read_parquet(tmp_path / "r" / "traces.parquet")
    assert trace[trace["vehicle"] == "init0.3"]["time_s"].max() < 3.05
    # its follower now follows the vehicle ahead of it
    after = trace[(trace["vehicle"] == "init0.4") & (trace["time_s"] > 4)]
    assert len(after) and (after["leader"] == "init0.2").all()
    # SUMO's FCD still has it at step 30 (removed after that step, before the controller)
    assert len(trace) == 22 * 60 - 30 == _learned_fcd_rows(tmp_path / "r") - 1


def _first_sumo_vehicle():
    import libsumo

    return next(v for v in libsumo.vehicle.getIDList()
                if libsumo.vehicle.getTypeID(v) == "sumo")


class _Stop(StepHook):
    """From step k on, holds one SUMO-driven vehicle at standstill (an instant stop: SUMO
    warns of emergency braking), so the jam behind it lasts until SUMO teleports someone."""

    def __init__(self, k: int):
        self.k, self.vehicle = k, None

    def before_step(self, k):
        import libsumo

        if k == self.k:
            self.vehicle = _first_sumo_vehicle()
            libsumo.vehicle.setSpeedMode(self.vehicle, 0)
        if self.vehicle and self.vehicle in libsumo.vehicle.getIDList():
            libsumo.vehicle.setSpeed(self.vehicle, 0.0)


def test_teleport_and_emergency_braking_are_counted(policy, tmp_path):
    s = run_scenario(load_scenario("ring"), policy, tmp_path / "t",
                     RunConfig(seed=0, share=0.5, duration_s=25.0, progress=False,
                               controller=ALLOW, time_to_teleport_s=3.0), _Stop(60))
    assert s["faults"]["teleports"] >= 1  # the jam behind the stopped vehicle
    assert s["emergency_braking"]["sumo_warnings"] >= 1
    # a teleporting vehicle is off the road (for as long as its jump takes): no trace row
    # then, as SUMO's FCD has none
    assert s["trace_rows"] == _learned_fcd_rows(tmp_path / "t")


def test_nan_policy_hands_every_decision_to_sumo(policy, tmp_path):
    broken = copy.deepcopy(policy)
    for p in broken.actor.parameters():
        p.data.fill_(float("nan"))
    s = run_scenario(load_scenario("ring"), broken, tmp_path / "n",
                     RunConfig(seed=0, share=1.0, duration_s=4.0, progress=False,
                               controller=ALLOW))
    invalid = s["handovers_to_sumo_vehicle_steps"]["invalid_action"]
    # the window is full (T = 10 observations) from step 9 on: every decision after it
    assert s["handovers_to_sumo_vehicle_steps"]["warmup"] == 22 * 9
    assert s["learned_control_steps"] == 0 and invalid == 22 * (40 - 9)
    assert s["faults"]["invalid_action_vehicle_steps"] == invalid
    assert s["handovers_to_sumo_events"]["invalid_action"] == 22  # one run per vehicle
    trace = pd.read_parquet(tmp_path / "n" / "traces.parquet")
    assert (trace["control"] == "sumo").all() and trace["accel_applied_mps2"].isna().all()
    assert s["collisions"] == 0


class _Ram(StepHook):
    """From step k on, one SUMO-driven vehicle drives at 20 m/s whatever is ahead."""

    def __init__(self, k: int):
        self.k, self.vehicle = k, None

    def before_step(self, k):
        import libsumo

        if k == self.k:
            self.vehicle = _first_sumo_vehicle()
        if self.vehicle and k >= self.k and self.vehicle in libsumo.vehicle.getIDList():
            libsumo.vehicle.setSpeedMode(self.vehicle, 0)
            libsumo.vehicle.setSpeed(self.vehicle, 20.0)


@pytest.mark.parametrize("action", ["warn", "remove"])
def test_collision_is_reported_under_the_chosen_action(policy, tmp_path, action):
    s = run_scenario(load_scenario("ring"), policy, tmp_path / action,
                     RunConfig(seed=0, share=0.5, duration_s=12.0, progress=False,
                               controller=ALLOW, collision_action=action), _Ram(20))
    assert s["collision_action"] == action and s["collisions"] >= 1
    coll = pd.read_csv(tmp_path / action / "collisions.csv")
    assert len(coll) >= 1
    fcd = pd.read_parquet(tmp_path / action / "fcd.parquet")
    last = fcd[fcd["timestep_time"] == fcd["timestep_time"].max()]
    assert (len(last) < 22) == (action == "remove")  # removed vehicles are gone
    assert s["trace_rows"] == _learned_fcd_rows(tmp_path / action)
    # a learned vehicle SUMO removed after its collision is a fault of the run
    learned = set(pd.read_parquet(tmp_path / action / "traces.parquet")["vehicle"])
    crashed = learned & (set(coll["collider"]) | set(coll["victim"]))
    assert s["faults"]["removed_vehicles"] == (len(crashed) if action == "remove" else 0)


def _cli(args: list[str]) -> subprocess.Popen:
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    return subprocess.Popen([sys.executable, "-c", "import sys, atd3_sumo.cli as c; "
                             "sys.exit(c.main())", *args], env=env, cwd=ROOT,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _wait_for_steps(parent: Path, name: str, proc: subprocess.Popen) -> None:
    """Until the run's staging FCD has grown past its first block (the loop is running)."""
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline:
        assert proc.poll() is None, proc.communicate()
        for staging in parent.glob(f".{name}.partial-*"):
            parquet = staging / "fcd.parquet"
            if parquet.is_file() and parquet.stat().st_size > 0:
                return
        time.sleep(0.2)
    raise AssertionError("the run did not start")


@pytest.mark.parametrize("command, sig", [(["run", "ring", "--share", "1.0"], signal.SIGINT),
                                          (["demo"], signal.SIGTERM)])
def test_signal_stops_cleanly_and_keeps_every_completed_step(tmp_path, command, sig,
                                                             policy_path):
    out = tmp_path / "out"
    extra = ["--policy", str(policy_path), "--no-progress"] if command[0] == "run" else []
    proc = _cli([*command, *extra, "--out", str(out)])
    _wait_for_steps(tmp_path, "out", proc)
    proc.send_signal(sig)
    stdout, stderr = proc.communicate(timeout=120)
    assert proc.returncode == 130, stderr
    assert "Traceback" not in stderr and "interrupted after" in stdout
    s = json.loads((out / "summary.json").read_text())
    assert s["interrupted"] is True and 0 < s["completed_steps"] < s["steps"]
    trace = pd.read_parquet(out / "traces.parquet")
    assert len(trace) == s["trace_rows"] == _learned_fcd_rows(out)
    last = round((s["completed_steps"] - 1) * 0.1, 6)
    assert trace["time_s"].max() == pytest.approx(last)
    if command[0] == "run":  # all 22 vehicles are learned, every completed step is there
        assert len(trace) == 22 * s["completed_steps"]
    assert not list(tmp_path.glob(".out.partial-*"))  # staging moved into place
    # a complete run into the same folder replaces it and says so
    done = _cli(["run", "ring", "--policy", str(policy_path), "--duration", "2",
                 "--no-progress", "--out", str(out)])
    assert done.wait(timeout=120) == 0
    again = json.loads((out / "summary.json").read_text())
    assert again["interrupted"] is False and again["completed_steps"] == again["steps"] == 20


def _digest(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def test_same_seed_byte_identical_traces_in_two_processes(tmp_path, policy_path):
    digests = []
    for name in ("a", "b"):
        proc = _cli(["run", "highway", "--policy", str(policy_path), "--duration", "20",
                     "--share", "0.5", "--seed", "3", "--no-progress", "--out",
                     str(tmp_path / name)])
        assert proc.wait(timeout=300) == 0
        digests.append({f: _digest(tmp_path / name / f)
                        for f in ("traces.parquet", "fcd.parquet", "ssm_conflicts.csv")})
    assert digests[0] == digests[1]


class _SignalOnFirstRead(io.BytesIO):
    """CSV bytes that send the process SIGTERM when pyarrow first reads them."""

    sent = False

    def read(self, *args):
        if not self.sent:
            self.sent = True
            os.kill(os.getpid(), signal.SIGTERM)
        return super().read(*args)


def test_a_signal_during_a_csv_read_reaches_the_handler_and_the_rows_are_kept():
    import pyarrow as pa
    import pyarrow.csv as pc

    from atd3_sumo.sumo.outputs.tables import read_csv

    n = 20_000
    rows = b"a,b\n" + b"".join(b"%d,%d\n" % (i, 2 * i) for i in range(n))
    # read in this thread, block by block, so that pyarrow looks for the signal between
    # blocks; on a loaded machine a read can still end before it looks, so what pyarrow
    # alone does is tried a few times
    blocks = pc.ReadOptions(use_threads=False, block_size=4096)
    received = []
    previous = signal.signal(signal.SIGTERM, lambda signum, frame: received.append(signum))
    try:
        for _ in range(5):
            try:
                pc.read_csv(_SignalOnFirstRead(rows), read_options=blocks)
            except pa.ArrowCancelled:  # what pyarrow alone does
                break
        else:
            pytest.fail("pyarrow never cancelled a CSV read on SIGTERM")
        table = read_csv(_SignalOnFirstRead(rows), read_options=blocks)
        assert table.column("b").to_pylist() == [2 * i for i in range(n)]
        # threaded reads as a run makes them: pyarrow alone lost 6 to 38 of 300 signals
        # here (the read ended and the handler never ran); none may be lost
        small = rows[: rows.index(b"1000,")]
        for k in range(200):
            received.clear()
            assert read_csv(_SignalOnFirstRead(small)).num_rows == 1000
            assert received == [signal.SIGTERM], f"read {k}: the signal was lost"
    finally:
        signal.signal(signal.SIGTERM, previous)
