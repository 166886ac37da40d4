"""Learned drivers in a SUMO simulation that the caller steps: the public API for users who
already drive SUMO from Python (libsumo or TraCI), and the piece ``atd3-sumo run`` itself
uses at every step.

    import libsumo
    from atd3_sumo.policy_file import load_policy
    from atd3_sumo.sumo.control.learned_drivers import LearnedDrivers

    libsumo.start(["sumo", "-c", "motorway.sumocfg", "--seed", "7"])   # step length 0.1 s
    drivers = LearnedDrivers(load_policy("policies/atd3_distilled_v3.pt"), vtypes=["car"], seed=7)
    while libsumo.simulation.getMinExpectedNumber() > 0:
        libsumo.simulationStep()
        drivers.step()
    traces, summary = drivers.traces(), drivers.summary()     # a DataFrame, a dict
    drivers.close()                                           # speed modes given back
    libsumo.close()

Learned drivers are chosen at departure
(:class:`~atd3_sumo.sumo.scenario.selection.LearnedSelection`: by vType, by the
``has.atd3.device`` parameter, or by a seeded share); each one's own vType parameters feed
the fail-safes and the hand-over to SUMO. :meth:`LearnedDrivers.step` runs the controller
(:mod:`atd3_sumo.sumo.control.controller`) and streams one trace row per learned vehicle
(:mod:`atd3_sumo.sumo.outputs.traces`): to ``traces_dir`` if given (made if missing), else
to a temporary folder, removed with the object (at the latest when Python exits);
:meth:`LearnedDrivers.traces` reads every row so far, mid-run too.

Created mid-run, it takes over the selected vehicles already on the road (at its first
:meth:`~LearnedDrivers.step`). SUMO may make any number of steps between two calls: the
vehicles that came and went meanwhile are found from SUMO's vehicle list, and time is
SUMO's (collisions and teleports are those SUMO reports for the step before each call).
The learned drivers then decide at the calls: each command lasts, and the fail-safes bound
it, for as long as the interval since the previous call (the policy learned 0.1 s
decisions; a loop that lengthens its interval leaves the last commands running out early).
Each call runs the actor on one torch thread, as ``atd3-sumo run`` does, so that SUMO
started with ``--seed S`` and ``LearnedDrivers(..., seed=S)`` give ``atd3-sumo run CFG
--seed S``'s traces exactly. :meth:`LearnedDrivers.listener` wraps it as a
``traci.StepListener`` (sumo-gui through traci).
"""

from __future__ import annotations

import math
import shutil
import tempfile
import warnings
import weakref
from collections import Counter
from pathlib import Path

from atd3_sumo.driver_population import DRIVER_MODES, MEAN_DRIVER
from atd3_sumo.observation import FEATURES
from atd3_sumo.policy_file import Policy
from atd3_sumo.sumo.control.collision_rule import collision_rule
from atd3_sumo.sumo.control.controller import ControllerConfig, LearnedDriverController
from atd3_sumo.sumo.control.run_tally import RunTally
from atd3_sumo.sumo.control.sumo_drivers import SumoDriverEffects
from atd3_sumo.sumo.outputs.safety_events import collision_record
from atd3_sumo.sumo.outputs.traces import TraceWriter
from atd3_sumo.sumo.scenario.description import Scenario
from atd3_sumo.sumo.scenario.geometry import Corridor
from atd3_sumo.sumo.scenario.overlay import apply_overlay, bare_scenario, read_overlay
from atd3_sumo.sumo.scenario.selection import LearnedSelection
from atd3_sumo.sumo.scenario.sumocfg import (
    POLICY_STEP_HINT,
    RouteScan,
    SumoConfigError,
    scan_routes,
)
from atd3_sumo.sumo.scenario.zones import ZoneSpeedCaps
from atd3_sumo.torch_threads import one_torch_thread

LEARNED_VEHICLE_COLUMNS = ("vehicle", "vtype", "selected_by", "depart_s", "driver",
                           "driver_by")
"""Columns of :meth:`LearnedDrivers.learned_vehicles`."""
DRIVER_PARAM = "atd3.driver"
"""Vehicle or vType parameter that pins who drives a learned vehicle of a
driver-conditioned policy: a training driver's id, or 'mean' (the unknown driver)."""


class LearnedDrivers:
    """Learned drivers for the simulation that ``sumo`` (libsumo, default, or traci) runs;
    call :meth:`step` after every ``simulationStep()``."""

    def __init__(self, policy: Policy, vtypes=(), share: float | None = None, *,
                 seed: int = 0, overlay: str | Path | None = None,
                 scenario: Scenario | None = None, traces_dir: str | Path | None = None,
                 csv: bool = False, config: ControllerConfig | None = None, sumo=None,
                 device_param: bool = True, routes: RouteScan | None = None, colour=None,
                 block_steps: int = 200, drivers: str = "population"):
        """``vtypes`` / ``share`` / ``device_param``: which vehicles are learned (see
        LearnedSelection; ``seed`` seeds the share draw and the glance processes);
        ``overlay``: zones, ad segments and hotspot on the user's network
        (:mod:`atd3_sumo.sumo.scenario.overlay`), or ``scenario``: a shipped scenario's layout;
        ``traces_dir``: folder for ``traces.parquet`` (or ``.csv``); ``routes``: what the
        route and additional files define (vehicles marked with the device parameter, the
        vTypes' car-following settings that SUMO's collision rule reads; None: scanned from
        the simulation's files); ``colour``: a function
        (entropies) -> RGBA rows, to colour learned vehicles each step (sumo-gui);
        ``drivers``: who drives each learned vehicle of a driver-conditioned policy
        (:data:`DRIVER_MODES`): a training driver drawn from (``seed``, vehicle id) alone,
        so the same vehicle is the same driver in every placement of a study, or 'mean'
        for all; the :data:`DRIVER_PARAM` parameter of a vehicle or its vType pins one."""
        if drivers not in DRIVER_MODES:
            raise ValueError(f"drivers must be one of {DRIVER_MODES}, got {drivers!r}")
        if sumo is None:
            import libsumo as sumo
        self.sumo = sumo
        self.dt_s = float(sumo.simulation.getDeltaT())
        if not math.isclose(self.dt_s, policy.dt_s, rel_tol=0, abs_tol=1e-9):
            cfg = sumo.simulation.getOption("configuration-file") or "the configuration"
            raise SumoConfigError(
                f"the simulation steps {self.dt_s:g} s, but the policy decides every "
                f"{policy.dt_s:g} s: " + POLICY_STEP_HINT.format(path=cfg))
        self.policy = policy
        self.drivers = drivers
        self.seed = seed
        self.selection = LearnedSelection(tuple(vtypes), share, seed, device_param)
        defined = set(sumo.vehicletype.getIDList())
        for t in self.selection.vtypes:
            if t not in defined:
                raise SumoConfigError(f"vType {t!r} is not defined in the simulation "
                                      f"(defined: {sorted(defined)})")
        if scenario is None:
            net = sumo.simulation.getOption("net-file")
            scenario = bare_scenario(Path(net).stem, Path(net), math.inf,
                                     "the user's own SUMO configuration")
            if overlay is not None:
                scenario = apply_overlay(scenario, read_overlay(overlay), f"overlay {overlay}")
        elif overlay is not None:
            raise ValueError("give an overlay or a scenario, not both")
        self.scenario = scenario
        if routes is None:
            routes = scan_routes(_option_files(sumo, "route-files")
                                 + _option_files(sumo, "additional-files"))
        self.marked_ids = routes.device_ids if device_param else frozenset()
        self.collision_rule = collision_rule(sumo, routes.car_following)
        """SUMO's collision rule in force, which learned drivers keep."""
        self.step_method = "ballistic" if sumo.simulation.getOption(
            "step-method.ballistic") == "true" else "euler"
        """SUMO's position update; the policy learned the ballistic one (the trapezoid)."""
        self.corridor = Corridor.of(scenario)
        self.caps = ZoneSpeedCaps(scenario.zones, sumo)
        self.controller = LearnedDriverController(
            policy, scenario, self.corridor, self.caps, seed=seed * 2 + 1, dt_s=self.dt_s,
            config=config, sumo=sumo, collision_rule=self.collision_rule,
            ballistic=self.step_method == "ballistic")
        self.effects = SumoDriverEffects(scenario, self.corridor, self.caps, self.dt_s,
                                         seed=seed * 2 + 2, sumo=sumo)
        if self.step_method == "euler":
            warnings.warn(
                "the simulation integrates positions with SUMO's default Euler update "
                "(x += v(t+dt)·dt), the policy was trained with the ballistic one (x += (v(t) "
                "+ v(t+dt))/2·dt): gaps drift by up to a·dt²/2 per step from what the policy "
                'learned; add <step-method.ballistic value="true"/> to the <processing> '
                "section of the configuration to match it", stacklevel=2)
        if traces_dir is None:
            traces_dir = Path(tempfile.mkdtemp(prefix="atd3-traces-"))
            # removed with this object, or at the interpreter's exit before modules are
            # torn down (a __del__ then may find shutil gone and leave the folder)
            weakref.finalize(self, shutil.rmtree, traces_dir, ignore_errors=True)
        Path(traces_dir).mkdir(parents=True, exist_ok=True)
        self.writer = TraceWriter(Path(traces_dir) / "traces", policy.history_steps, csv,
                                  block_steps)
        self.tally = RunTally()
        self.colour = colour
        self.vehicles = 0
        """Vehicles that have departed so far."""
        self.teleports = 0
        """Teleports SUMO started so far."""
        self.collisions: list[dict] = []
        """Every collision SUMO reported
        (:data:`atd3_sumo.sumo.outputs.safety_events.COLLISION_COLUMNS`)."""
        self._learned: list[tuple] = []
        self._learned_ids: set[str] = set()
        self.time_s = math.nan
        """Simulated time of the state the last :meth:`step` read, s (FCD's label)."""
        self._present: set[str] = set()  # vehicles in the simulation at the last call
        self._closed = False

    def step(self) -> dict:
        """Observe, decide and command every learned driver for the state SUMO has just
        reached; returns this step's trace columns (see LearnedDriverController.step)."""
        sumo = self.sumo
        # getTime() has moved on to the next step; FCD labels this state a step earlier
        t = round(sumo.simulation.getTime() - self.dt_s, 6)
        first = not math.isfinite(self.time_s)
        steps = 1 if first else round((t - self.time_s) / self.dt_s)
        one_step = steps == 1 and not first
        self.time_s = t
        if one_step:
            departed = sumo.simulation.getDepartedIDList()
            arrived = sumo.simulation.getArrivedIDList()
            self._present.difference_update(arrived)
            self._present.update(departed)
        else:  # the first call, or SUMO made several steps since the last one
            now = set(sumo.vehicle.getIDList())
            departed, arrived = sorted(now - self._present), sorted(self._present - now)
            self._present = now
        self.vehicles += len(departed)
        learned, others, driver_z = [], [], {}
        for vid in departed:
            why = self.selection.reason(sumo, vid, self.marked_ids)
            if why:
                learned.append(vid)
                vtype = sumo.vehicle.getTypeID(vid)
                driver, by = self._driver_of(vid, vtype)
                if self.policy.drivers is not None:
                    driver_z[vid] = self.policy.drivers.vector(driver)
                self._learned.append((vid, vtype, why, t, driver, by))
                self._learned_ids.add(vid)
            else:
                others.append(vid)
        teleported = sumo.simulation.getStartingTeleportIDList()
        self.teleports += len(teleported)
        collisions = sumo.simulation.getCollisions()
        self.controller.sync(arrived, learned,
                             {x for c in collisions for x in (c.collider, c.victim)}, driver_z,
                             teleported)
        self.effects.sync(arrived, others)
        self.effects.step()
        with one_torch_thread():  # commands last as long as the last call's interval
            cols = self.controller.step(t, max(steps, 1) * self.dt_s)
        self.tally.add(cols)
        self.writer.append(cols)
        self.collisions += [collision_record(c, t) for c in collisions]
        if self.colour is not None and len(cols["vehicle"]):
            for vid, rgba in zip(cols["vehicle"].tolist(),
                                 self.colour(cols["attention_entropy"]), strict=True):
                sumo.vehicle.setColor(vid, rgba)
        return cols

    def _driver_of(self, vehicle: str, vtype: str) -> tuple[str, str]:
        """(driver, how it was chosen: 'vehicle' / 'vtype' (pinned by :data:`DRIVER_PARAM`),
        'drawn' or 'mean'); ('', '') for a policy that is not driver-conditioned."""
        population = self.policy.drivers
        pinned = (self.sumo.vehicle.getParameter(vehicle, DRIVER_PARAM), "vehicle")
        if not pinned[0]:
            pinned = (self.sumo.vehicletype.getParameter(vtype.partition("@")[0],
                                                         DRIVER_PARAM), "vtype")
        if pinned[0]:
            if population is None:
                raise SumoConfigError(
                    f"vehicle {vehicle!r} pins driver {pinned[0]!r} ({DRIVER_PARAM}), but the "
                    "policy is not driver-conditioned: it has one driver only")
            population.vector(pinned[0])  # an unknown id is an error that names the known
            return pinned
        if population is None:
            return "", ""
        if self.drivers == "mean":
            return MEAN_DRIVER, "mean"
        return population.draw(self.seed, vehicle), "drawn"

    def learned_vehicles(self):
        """Every learned driver so far: vehicle, vtype, selected_by ('vtype', 'device' or
        'share'), depart_s, driver (a training driver's id, 'mean', or '' for a policy that
        is not driver-conditioned) and driver_by ('drawn', 'mean', 'vehicle' or 'vtype'
        (pinned), or '') (a DataFrame)."""
        import pandas as pd

        return pd.DataFrame(self._learned, columns=list(LEARNED_VEHICLE_COLUMNS))

    def close(self) -> Path:
        """Give every learned vehicle still in the simulation back to SUMO (its own speed
        mode again) and finish the trace file (idempotent); returns the file's path. Call
        it before closing the simulation."""
        if not self._closed:
            self.controller.release()
            self.writer.close()
            self._closed = True
        return self.writer.path

    def traces(self):
        """Every trace row so far, as a DataFrame; the run may go on."""
        import pandas as pd

        if self._closed:
            path = self.writer.path
            return pd.read_csv(path) if path.suffix == ".csv" else pd.read_parquet(path)
        return self.writer.snapshot()

    def listener(self):
        """This object as a ``traci.StepListener`` (``traci.addStepListener(...)``), which
        calls :meth:`step` after every ``traci.simulationStep()``."""
        import traci

        drivers = self

        class Listener(traci.StepListener):
            def step(self, t=0):
                drivers.step()
                return True

        return Listener()

    def summary(self) -> dict:
        """What the run did so far: vehicles, learned drivers and how they were chosen,
        control and hand-overs, the envelope, glances, collisions, faults, window breaks.
        ``collisions`` are the pairs SUMO reported under the run's own collision rule
        (:attr:`collision_rule`: by SUMO's default a gap below the follower's minGap);
        ``learned_followers_in_contact`` counts physical contact (a bumper gap of 0 or less)
        of a learned follower with the vehicle ahead, whatever that rule."""
        tally, departed = self.tally, self.vehicles
        learned = len(self._learned)
        pairs = {tuple(sorted((c["collider"], c["victim"]))) for c in self.collisions}
        learned_pairs = {p for p in pairs if self._learned_ids.intersection(p)}
        controller = self.controller
        return {
            "vehicles": departed,
            "learned_vehicles": learned,
            "learned_selected_by": dict(Counter(r[2] for r in self._learned)),
            "learned_share_realised": learned / departed if departed else None,
            "learned_drivers": ({"mode": self.drivers,
                                 "chosen_by": dict(Counter(r[5] for r in self._learned)),
                                 "distinct": len({r[4] for r in self._learned}),
                                 "population": len(self.policy.drivers)}
                                if self.policy.drivers is not None else None),
            "learned_vehicle_steps": tally.vehicle_steps,
            "learned_control_steps": tally.learned_control_steps,
            "max_learned_at_once": tally.max_at_once,
            **tally.reasons(),
            "envelope": envelope_summary(self.policy, controller.config.envelope,
                                         controller.rule, tally),
            "window_breaks": {k: int(controller.window_breaks.get(k, 0))
                              for k in ("leader_changes", "lane_changes")},
            "glances": {"learned": controller.glances.glances_started,
                        "sumo": self.effects.glances.glances_started},
            "collisions": len(pairs),
            "collisions_involving_learned": len(learned_pairs),
            "learned_followers_in_contact": tally.contact_events,
            "signals": {"stop_lines_passed": controller.signals.passed,
                        "red_entries": len(controller.red_entries),
                        "red_entries_under_learned_control": sum(
                            r[-1] == "learned" for r in controller.red_entries)},
            "emergency_braking": {
                "learned_braking_beyond_decel_vehicle_steps": tally.hard_braking_steps,
                "learned_braking_beyond_decel_events": tally.hard_braking_events},
            "faults": {"teleports": self.teleports,
                       **{k: int(controller.faults.get(k, 0)) for k in
                          ("removed_vehicles", "vanished_vehicles", "off_road_vehicle_steps",
                           "leader_vanished")},
                       "invalid_action_vehicle_steps":
                           tally.reason_steps.get("invalid_action", 0)},
            "trace_rows": self.writer.table.rows,
            "step_method": self.step_method,
        }


def _option_files(sumo, option: str) -> list[Path]:
    """The files a SUMO option of the running simulation names."""
    return [Path(p) for p in sumo.simulation.getOption(option).replace(",", " ").split()]


def envelope_summary(policy: Policy, mode: str, rule: str, tally: RunTally) -> dict:
    """What was in force about the training envelope, and how many learned decisions fell
    inside it. ``decisions_tested`` are the decisions of warmed-up drivers with a leader;
    under 'handover' the ones outside were driven by SUMO (reason out_of_envelope for the
    box, uncertain for the spread), under 'allow' the learned driver kept them. ``rule``:
    the test in force, 'box', 'spread' or 'both'."""
    env = policy.envelope
    if env is None and rule == "box":
        return {"in_force": "no envelope", "decisions_tested": 0}
    tested, inside = tally.decisions_tested, tally.decisions_inside
    box = {} if env is None or rule == "spread" else {
        "features": list(FEATURES),
        "low": [float(x) for x in env.low],
        "high": [float(x) for x in env.high],
        "bound_percentiles": list(env.bound_percentiles)}
    spread = {} if rule == "box" else {
        "spread_threshold_mps2": policy.spread_threshold.threshold_mps2,
        "drawn_spread_threshold_mps2": policy.spread_threshold.drawn_threshold_mps2}
    return {
        "in_force": mode,
        "rule": rule,
        **box,
        **spread,
        "decisions_tested": tested,
        "decisions_inside": inside,
        "decisions_outside": tested - inside,
        "share_inside": inside / tested if tested else None,
    }
