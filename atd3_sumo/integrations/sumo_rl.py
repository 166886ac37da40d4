"""sumo-rl's traffic-signal environments with a share of learned drivers.

`sumo-rl <https://github.com/LucasAlegre/sumo-rl>`_ (``pip install 'atd3-sumo[sumo-rl]'``)
trains traffic-signal agents in SUMO: its ``SumoEnvironment`` (a gymnasium env, or a dict
multi-agent env) and its PettingZoo envs (AEC and parallel) step SUMO themselves. The
environments here are sumo-rl's own, with three changes:

- SUMO runs at the policy's 0.1-s steps (``--step-length 0.1`` is added to sumo-rl's
  ``additional_sumo_cmd``; any other step length is refused), and the learned drivers
  (:class:`~atd3_sumo.sumo.control.learned_drivers.LearnedDrivers`) are stepped after every
  one of them;
- sumo-rl's clock keeps its meaning: one of its ``_sumo_step`` calls is one simulated
  second (ten 0.1-s SUMO steps), so ``delta_time``, ``yellow_time``, ``min_green``,
  ``num_seconds``, ``begin_time``, ``sim_step`` and the signals' phase timers stay in
  simulated seconds, as sumo-rl documents them (``delta_time=5``: 5 simulated seconds,
  50 SUMO steps, between two actions);
- every episode keeps the learned drivers' traces and summary
  (:attr:`LearnedDriversSumoEnv.learned_episodes`, a list of :class:`LearnedEpisode`, and
  a folder per episode under ``episodes_dir`` when given): ``reset()`` and ``close()``
  finish the running set of learned drivers (giving their vehicles back to SUMO before the
  simulation closes) and ``reset()`` starts a fresh one.

sumo-rl is imported only when one of these environments is made: ``import
atd3_sumo.integrations.sumo_rl`` works without it, and using it then raises an ImportError
naming the install command (:data:`MISSING_MESSAGE`). sumo-rl needs ``SUMO_HOME``: when it
is unset, the eclipse-sumo wheel's SUMO is used. ``LIBSUMO_AS_TRACI=1`` in the environment
before anything imports traci or sumo_rl makes sumo-rl drive SUMO in process (libsumo),
which the learned drivers' per-vehicle calls at every 0.1-s step need to run fast (see
docs/sumo_rl.md).
"""

from __future__ import annotations

import json
import math
import os
import time
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    import pandas as pd

    from atd3_sumo.policy_file import Policy
    from atd3_sumo.sumo.control.controller import ControllerConfig

INSTALL_COMMAND = "pip install -e '.[sumo-rl]' (in a checkout) or pip install 'atd3-sumo[sumo-rl]'"
"""How to install the optional sumo-rl dependency."""
MISSING_MESSAGE = f"sumo-rl is not installed: {INSTALL_COMMAND}"
"""The one-line message of the ImportError raised when sumo-rl (or its pettingzoo) is
missing."""
TIME_ARGS = ("delta_time", "yellow_time", "min_green", "num_seconds", "begin_time")
"""sumo-rl's arguments in whole simulated seconds."""


def _import_sumo_rl():
    """sumo-rl's environment module (``sumo_rl.environment.env``), imported on first use,
    with ``SUMO_HOME`` taken from the eclipse-sumo wheel when it is unset."""
    if not os.environ.get("SUMO_HOME"):
        try:
            import sumo

            os.environ["SUMO_HOME"] = str(sumo.SUMO_HOME)
        except ImportError:
            pass  # sumo-rl says itself that it needs SUMO_HOME
    try:
        import sumo_rl  # noqa: F401  (registers the package as sumo-rl's own users import it)
        from sumo_rl.environment import env as sumo_rl_env
    except ModuleNotFoundError as e:
        if (e.name or "").split(".")[0] in ("sumo_rl", "pettingzoo"):
            raise ImportError(MISSING_MESSAGE) from e
        raise
    return sumo_rl_env


@dataclass
class LearnedEpisode:
    """What the learned drivers did in one episode of a sumo-rl environment."""

    episode: int
    """sumo-rl's episode number (1 for the first ``reset()``)."""
    summary: dict
    """:meth:`LearnedDrivers.summary` at the episode's end, with ``episode``, ``sumo_seed``,
    ``drivers_seed``, ``learned_share_requested``, ``begin_s``, ``end_s`` (simulated s),
    ``step_length_s`` and ``wall_time_s`` added."""
    learned_vehicles: pd.DataFrame
    """Each learned vehicle, why it was chosen, its departure and its driver
    (:meth:`LearnedDrivers.learned_vehicles`)."""
    traces: pd.DataFrame | None
    """One row per learned vehicle per 0.1-s step (the columns of ``atd3-sumo run``'s
    traces.parquet); None when ``keep_traces`` is False."""
    folder: Path | None = None
    """``episodes_dir/episode_NNNN`` holding traces.parquet, summary.json and
    learned_vehicles.csv, when ``episodes_dir`` was given."""


@dataclass
class _LearnedOptions:
    policy: Any
    share: float | None
    vtypes: tuple[str, ...]
    drivers: str
    drivers_seed: int | None
    episodes_dir: Path | None
    keep_traces: bool
    ballistic: bool
    controller_config: Any
    steps_per_second: int = field(init=False)


def _load_policy(policy) -> Policy:
    from atd3_sumo.policy_file import Policy, load_policy
    from atd3_sumo.shipped import POLICY_PATH

    if isinstance(policy, Policy):
        return policy
    return load_policy(POLICY_PATH if policy is None else policy)


def _sumo_cmd(extra: str | None, dt_s: float, ballistic: bool) -> str:
    """sumo-rl's ``additional_sumo_cmd`` with SUMO at ``dt_s`` steps, the ballistic
    position update (unless the command sets one or ``ballistic`` is False) and no step log
    (unless the command sets it); a step length set to anything else is refused."""
    tokens = (extra or "").split()
    step, names = None, set()
    for i, tok in enumerate(tokens):
        name, _, value = tok.partition("=")
        if name == "--step-length":
            step = value or (tokens[i + 1] if i + 1 < len(tokens) else "")
        names.add(name)
    if step is not None:
        try:
            ok = math.isclose(float(step), dt_s, rel_tol=0, abs_tol=1e-9)
        except ValueError:
            ok = False
        if not ok:
            raise ValueError(
                f"additional_sumo_cmd sets --step-length {step}, but the learned drivers' "
                f"policy decides every {dt_s:g} s, so SUMO must step {dt_s:g} s: leave "
                "--step-length out (it is set for you; delta_time, yellow_time, min_green and "
                "num_seconds stay in simulated seconds)")
    else:
        tokens += ["--step-length", f"{dt_s:g}"]
    if ballistic and "--step-method.ballistic" not in names:
        tokens += ["--step-method.ballistic", "true"]
    if "--no-step-log" not in names:  # SUMO's progress line, ten times as often at 0.1 s
        tokens += ["--no-step-log", "true"]
    return " ".join(tokens)


def _check_time_args(kwargs: dict) -> None:
    for name in TIME_ARGS:
        v = kwargs.get(name)
        if v is not None and (isinstance(v, bool) or not float(v).is_integer()):
            raise ValueError(f"{name}={v!r}: sumo-rl counts it in whole simulated seconds")
        if v is not None:
            kwargs[name] = int(v)


class _LearnedDriversMixin:
    """The learned-driver half of :class:`LearnedDriversSumoEnv` (before sumo-rl's
    ``SumoEnvironment`` in its bases)."""

    def __init__(self, *, policy: Policy | str | Path | None = None, share: float | None = 0.3,
                 vtypes=(), drivers: str = "population", drivers_seed: int | None = None,
                 episodes_dir: str | Path | None = None, keep_traces: bool = True,
                 ballistic: bool = True, controller_config: ControllerConfig | None = None,
                 **sumo_rl_kwargs):
        from atd3_sumo.driver_population import DRIVER_MODES
        from atd3_sumo.sumo.scenario.selection import LearnedSelection

        if drivers not in DRIVER_MODES:
            raise ValueError(f"drivers must be one of {DRIVER_MODES}, got {drivers!r}")
        LearnedSelection(tuple(vtypes), share)  # a share outside [0, 1] fails here, not later
        pol = _load_policy(policy)
        per_second = 1.0 / pol.dt_s
        if not math.isclose(per_second, round(per_second), abs_tol=1e-9):
            raise ValueError(f"the policy's step {pol.dt_s:g} s does not divide one second")
        _check_time_args(sumo_rl_kwargs)
        sumo_rl_kwargs["additional_sumo_cmd"] = _sumo_cmd(
            sumo_rl_kwargs.get("additional_sumo_cmd"), pol.dt_s, ballistic)
        self.learned = _LearnedOptions(
            pol, share, tuple(vtypes), drivers, drivers_seed,
            None if episodes_dir is None else Path(episodes_dir), keep_traces, ballistic,
            controller_config)
        self.learned.steps_per_second = round(per_second)
        self.learned_drivers = None
        """The running episode's LearnedDrivers (None before the first ``reset()``): its
        ``traces()`` and ``summary()`` give the episode so far."""
        self.learned_episodes: list[LearnedEpisode] = []
        """Every finished episode's learned drivers, oldest first (appended at ``reset()``
        and ``close()``)."""
        self._episode_began = (math.nan, 0.0)
        super().__init__(**sumo_rl_kwargs)

    @property
    def step_length_s(self) -> float:
        """SUMO's step, s: the policy's decision interval."""
        return self.learned.policy.dt_s

    def _start_simulation(self):
        from atd3_sumo.sumo.control.learned_drivers import LearnedDrivers

        super()._start_simulation()
        opts = self.learned
        dt = float(self.sumo.simulation.getDeltaT())
        if not math.isclose(dt, self.step_length_s, rel_tol=0, abs_tol=1e-9):
            super().close()
            raise ValueError(f"SUMO steps {dt:g} s, but the learned drivers' policy decides "
                             f"every {self.step_length_s:g} s: leave --step-length out of "
                             "additional_sumo_cmd")
        seed = opts.drivers_seed
        if seed is None:
            seed = int(self.sumo_seed) if str(self.sumo_seed).lstrip("-").isdigit() else 0
        folder = (None if opts.episodes_dir is None
                  else opts.episodes_dir / f"episode_{self.episode:04d}")
        self._episode_began = (float(self.sumo.simulation.getTime()), time.perf_counter())
        self._drivers_seed = seed
        self.learned_drivers = LearnedDrivers(
            opts.policy, vtypes=opts.vtypes, share=opts.share, seed=seed, traces_dir=folder,
            config=opts.controller_config, sumo=self.sumo, drivers=opts.drivers)

    def _sumo_step(self):
        """One simulated second: the policy's 0.1-s SUMO steps, the learned drivers
        stepped after each (sumo-rl counts its clock in calls of this)."""
        for _ in range(self.learned.steps_per_second):
            self.sumo.simulationStep()
            self.learned_drivers.step()

    def _finish_learned_episode(self) -> None:
        drivers = self.learned_drivers
        if drivers is None:
            return
        self.learned_drivers = None
        opts = self.learned
        end_s = float(self.sumo.simulation.getTime())
        path = drivers.close()  # gives every learned vehicle back while SUMO still runs
        summary = drivers.summary()
        begin_s, wall0 = self._episode_began
        summary.update(episode=self.episode, sumo_seed=self.sumo_seed,
                       drivers_seed=self._drivers_seed, learned_share_requested=opts.share,
                       begin_s=begin_s, end_s=end_s, step_length_s=self.step_length_s,
                       wall_time_s=time.perf_counter() - wall0)
        vehicles = drivers.learned_vehicles()
        traces = drivers.traces() if opts.keep_traces else None
        folder = None
        if opts.episodes_dir is not None:
            folder = path.parent
            (folder / "summary.json").write_text(json.dumps(summary, indent=2, default=str)
                                                 + "\n")
            vehicles.to_csv(folder / "learned_vehicles.csv", index=False)
        self.learned_episodes.append(
            LearnedEpisode(self.episode, summary, vehicles, traces, folder))

    def close(self):
        """Finish the episode's learned drivers (their vehicles go back to SUMO, their
        traces and summary to :attr:`learned_episodes`), then sumo-rl's close (SUMO stops)."""
        if getattr(self, "sumo", None) is not None:
            self._finish_learned_episode()
        super().close()

    def __del__(self):
        try:
            self.close()
        except Exception:  # noqa: BLE001  (interpreter shutdown: SUMO may be gone already)
            pass


_CLASSES: dict[str, type] = {}


def _classes() -> dict[str, type]:
    """The environment classes, made on first use (they subclass sumo-rl's)."""
    if _CLASSES:
        return _CLASSES
    sumo_rl_env = _import_sumo_rl()
    from gymnasium.utils import EzPickle

    try:
        from pettingzoo.utils import AgentSelector
    except ImportError:  # pettingzoo < 1.25
        from pettingzoo.utils.agent_selector import agent_selector as AgentSelector

    class LearnedDriversSumoEnv(_LearnedDriversMixin, sumo_rl_env.SumoEnvironment):
        """sumo-rl's ``SumoEnvironment`` with learned drivers (see the module's docstring and
        :func:`learned_sumo_rl_env`)."""

    class LearnedDriversSumoEnvPZ(sumo_rl_env.SumoEnvironmentPZ):
        """sumo-rl's PettingZoo AEC environment over a :class:`LearnedDriversSumoEnv`
        (one agent per traffic signal)."""

        def __init__(self, **kwargs):
            # sumo-rl's own __init__, with our environment in place of SumoEnvironment (and
            # pettingzoo's AgentSelector, which sumo-rl 1.4.5 misses from pettingzoo 1.25 on)
            EzPickle.__init__(self, **kwargs)
            self._kwargs = kwargs
            self.seed()
            self.env = LearnedDriversSumoEnv(**kwargs)
            self.agents = self.env.ts_ids
            self.possible_agents = self.env.ts_ids
            self._agent_selector = AgentSelector(self.agents)
            self.agent_selection = self._agent_selector.reset()
            self.action_spaces = {a: self.env.action_spaces(a) for a in self.agents}
            self.observation_spaces = {a: self.env.observation_spaces(a) for a in self.agents}
            self.rewards = {a: 0 for a in self.agents}
            self.terminations = {a: False for a in self.agents}
            self.truncations = {a: False for a in self.agents}
            self.infos = {a: {} for a in self.agents}

        @property
        def learned_episodes(self) -> list[LearnedEpisode]:
            """The episodes' learned drivers (:attr:`LearnedDriversSumoEnv.learned_episodes`)."""
            return self.env.learned_episodes

        @property
        def learned_drivers(self):
            """The running episode's LearnedDrivers."""
            return self.env.learned_drivers

    _CLASSES.update(LearnedDriversSumoEnv=LearnedDriversSumoEnv,
                    LearnedDriversSumoEnvPZ=LearnedDriversSumoEnvPZ)
    return _CLASSES


def __getattr__(name: str):
    """``LearnedDriversSumoEnv`` and ``LearnedDriversSumoEnvPZ``, made (and sumo-rl
    imported) on first access."""
    if name in ("LearnedDriversSumoEnv", "LearnedDriversSumoEnvPZ"):
        return _classes()[name]
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def learned_sumo_rl_env(net_file: str | Path, route_file: str | Path, *,
                        single_agent: bool = True, **options):
    """sumo-rl's ``SumoEnvironment`` (a gymnasium env when ``single_agent``, else sumo-rl's
    dict multi-agent env) with learned drivers: a :class:`LearnedDriversSumoEnv`.

    ``net_file``, ``route_file``: the SUMO network and routes (e.g. from
    :func:`resco_network`). The learned drivers' options (keywords; their defaults are
    those of ``LearnedDriversSumoEnv``): ``policy``: a Policy or a policy file (default:
    the shipped default ``policies/atd3_distilled_v3.pt``); ``share`` (default 0.3): the fraction of
    vehicles (0-1, drawn per vehicle from ``drivers_seed`` and its id) that learned drivers
    drive, 1.0 = every vehicle, 0 or None = none (SUMO's drivers at 0.1-s steps);
    ``vtypes``: vTypes whose every vehicle is learned too; ``drivers``: 'population' (each
    learned vehicle one of the policy's training drivers) or 'mean'; ``drivers_seed``: seeds
    the share draw and the drivers (None: the episode's SUMO seed, 0 when it is 'random');
    ``episodes_dir``: a folder that gets ``episode_NNNN/`` (traces.parquet, summary.json,
    learned_vehicles.csv) per episode; ``keep_traces`` (default True): keep each episode's
    traces in memory too (False for long training runs); ``ballistic`` (default True):
    SUMO's ballistic position update, which the policy learned (False leaves SUMO's Euler
    update and warns); ``controller_config``: the controller's settings (envelope,
    fail-safes).

    Every other keyword is sumo-rl's (``delta_time``, ``yellow_time``, ``min_green``,
    ``num_seconds``, ``begin_time`` in whole simulated seconds; ``sumo_seed``,
    ``fixed_ts``, ``reward_fn``, ``additional_sumo_cmd``, ...). A ``--step-length`` in
    ``additional_sumo_cmd`` other than the policy's 0.1 s raises ValueError.
    """
    return _classes()["LearnedDriversSumoEnv"](
        net_file=str(net_file), route_file=str(route_file), single_agent=single_agent,
        **options)


def learned_sumo_rl_aec_env(net_file: str | Path, route_file: str | Path, **options):
    """sumo-rl's PettingZoo AEC environment (``sumo_rl.env``: one agent per traffic signal)
    with learned drivers; the options are :func:`learned_sumo_rl_env`'s.
    ``env.unwrapped.learned_episodes`` holds the episodes."""
    from pettingzoo.utils import wrappers

    env = _classes()["LearnedDriversSumoEnvPZ"](net_file=str(net_file),
                                                route_file=str(route_file), **options)
    return wrappers.OrderEnforcingWrapper(wrappers.AssertOutOfBoundsWrapper(env))


def learned_sumo_rl_parallel_env(net_file: str | Path, route_file: str | Path, **options):
    """sumo-rl's PettingZoo parallel environment (``sumo_rl.parallel_env``: a dict of
    actions in, dicts of observations, rewards, terminations, truncations and infos out)
    with learned drivers; the options are :func:`learned_sumo_rl_env`'s.
    ``env.unwrapped.learned_episodes`` holds the episodes."""
    from pettingzoo.utils.conversions import aec_to_parallel

    return aec_to_parallel(learned_sumo_rl_aec_env(net_file, route_file, **options))


def resco_network(name: str) -> dict:
    """A RESCO benchmark network as the installed sumo-rl ships it
    (``sumo_rl/nets/RESCO/NAME/``: cologne1, cologne3, cologne8, ingolstadt1, ingolstadt7,
    ingolstadt21, grid4x4, arterial4x4), as keywords of the functions here: ``net_file``,
    ``route_file``, and its ``begin_time`` and ``num_seconds`` (s) from its .sumocfg."""
    _import_sumo_rl()
    import sumo_rl

    root = Path(sumo_rl.__file__).parent / "nets" / "RESCO"
    cfg = root / name / f"{name}.sumocfg"
    if not cfg.is_file():
        known = sorted(p.name for p in root.iterdir() if p.is_dir())
        raise ValueError(f"no RESCO network {name!r} in sumo-rl (it ships: {known})")
    xml = ET.parse(cfg).getroot()

    def value(tag: str) -> str:
        node = xml.find(f".//{tag}")
        if node is None:
            raise ValueError(f"{cfg} has no <{tag}>")
        return node.get("value")

    begin, end = float(value("begin")), float(value("end"))
    return {"net_file": str(cfg.parent / value("net-file")),
            "route_file": str(cfg.parent / value("route-files")),
            "begin_time": int(begin), "num_seconds": int(end - begin)}
