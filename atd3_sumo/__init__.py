"""atd3-sumo: learn car-following drivers from NGSIM (ATD3) and drive SUMO with them.

Data flows one way: ``data`` (NGSIM -> canonical SI episodes) -> ``envs`` (closed-loop
replay) -> ``models`` / ``training`` -> ``policy_file`` -> ``evaluation`` -> ``sumo``.
Everything inside is SI: metres, m/s, m/s², seconds.

The public API is the names of :data:`__all__`, imported from here
(``from atd3_sumo import LearnedDrivers, load_policy``): they keep working whatever moves
inside the package. Each is imported on first use, so ``import atd3_sumo`` alone imports
neither torch, gymnasium nor libsumo. A module that moved keeps its old path for one release,
with a DeprecationWarning that names the new one (:data:`MOVED_MODULES`; CHANGELOG.md).
"""

from __future__ import annotations

import importlib
import importlib.abc
import importlib.util
import os
import sys
import warnings

__version__ = "0.2.0"

_PUBLIC = {
    # trained policies
    "Policy": "atd3_sumo.policy_file",
    "load_policy": "atd3_sumo.policy_file",
    "ensemble_policy": "atd3_sumo.policy_file",
    "SHIPPED_POLICY": "atd3_sumo.shipped",
    # the default's recipe: K members cross-validated over drivers, in one file, then
    # distilled into smaller students that decide as they do
    "EnsembleConfig": "atd3_sumo.training.ensemble",
    "train_ensemble": "atd3_sumo.training.ensemble",
    "DistillConfig": "atd3_sumo.training.distillation",
    "distil_ensemble": "atd3_sumo.training.distillation",
    # learned drivers in a simulation the caller steps (libsumo, traci, a Connection)
    "LearnedDrivers": "atd3_sumo.sumo.control.learned_drivers",
    "ControllerConfig": "atd3_sumo.sumo.control.controller",
    # a run of a scenario or of a user's .sumocfg, and its picture
    "load_scenario": "atd3_sumo.sumo.scenario.description",
    "ScenarioFiles": "atd3_sumo.sumo.scenario.scenario_files",
    "RunConfig": "atd3_sumo.sumo.run.runner",
    "SSMConfig": "atd3_sumo.sumo.run.runner",
    "run_scenario": "atd3_sumo.sumo.run.runner",
    "run_sumocfg": "atd3_sumo.sumo.run.runner",
    "draw_time_space": "atd3_sumo.sumo.outputs.time_space",
    # the deceleration-zone placement study
    "StudyConfig": "atd3_sumo.studies.zone_placement",
    "placement_study": "atd3_sumo.studies.zone_placement",
    # data and closed-loop evaluation
    "prepare": "atd3_sumo.data.prepare",
    "load_split": "atd3_sumo.data.prepare",
    "evaluate_by_site": "atd3_sumo.evaluation.report",
    "format_metrics": "atd3_sumo.evaluation.report",
    # the gymnasium environments and Stable-Baselines3
    "ENV_ID": "atd3_sumo.envs.registration",
    "CarFollowingReplayEnv": "atd3_sumo.envs.replay_env",
    "CarFollowingReplayVectorEnv": "atd3_sumo.envs.vector_env",
    "policy_from_sb3": "atd3_sumo.models.sb3_policy",
    # sumo-rl's signal-control environments with learned drivers (the sumo-rl extra)
    "learned_sumo_rl_env": "atd3_sumo.integrations.sumo_rl",
    "learned_sumo_rl_parallel_env": "atd3_sumo.integrations.sumo_rl",
    "learned_sumo_rl_aec_env": "atd3_sumo.integrations.sumo_rl",
    "resco_network": "atd3_sumo.integrations.sumo_rl",
}
"""Public name -> the module that defines it."""
_RENAMED = {"SHIPPED_POLICY": "POLICY_PATH"}  # public name -> its name in its module

__all__ = sorted(_PUBLIC)


def __getattr__(name: str):
    module = _PUBLIC.get(name)
    if module is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(module), _RENAMED.get(name, name))
    globals()[name] = value  # imported once
    return value


def __dir__() -> list[str]:
    return sorted({*globals(), *__all__})


MOVED_MODULES = {
    # 0.2.0: sumo/ in rooms, data/formats, figures at the top
    **{f"atd3_sumo.sumo.{m}": f"atd3_sumo.sumo.control.{m}" for m in (
        "collision_rule", "controller", "distraction", "failsafe", "learned_drivers",
        "right_of_way", "run_tally", "sumo_drivers")},
    **{f"atd3_sumo.sumo.{m}": f"atd3_sumo.sumo.outputs.{m}" for m in (
        "fcd", "following_conflicts", "headways", "measurement_outputs", "safety_events",
        "ssm", "tables", "traces")},
    **{f"atd3_sumo.sumo.{m}": f"atd3_sumo.sumo.run.{m}" for m in ("gui", "replay", "runner")},
    **{f"atd3_sumo.sumo.{m}": f"atd3_sumo.sumo.scenario.{m}" for m in (
        "geometry", "overlay", "scenario_files", "selection", "sumocfg", "zones")},
    **{f"atd3_sumo.data.{m}": f"atd3_sumo.data.formats.{m}" for m in (
        "discover", "openacc", "plain", "raw_ngsim", "reconstructed", "sample_files",
        "us101_reference")},
    "atd3_sumo.evaluation.figures": "atd3_sumo.figures",
    "atd3_sumo.sb3_policy": "atd3_sumo.models.sb3_policy",
    "atd3_sumo.evaluation.reference_drivers": "atd3_sumo.evaluation.bracket_drivers",
    "atd3_sumo.studies.paired_stats": "atd3_sumo.paired_stats",
    "atd3_sumo.evaluation.closed_loop": "atd3_sumo.scoring",
}
"""Old module path -> where it lives now; the old path goes in 0.3.0. (``atd3_sumo.sumo.
scenario``, once a module, is now a package whose names of old are forwarded with the same
warning: :mod:`atd3_sumo.sumo.scenario`.)"""


def moved(old: str, new: str) -> None:
    """Warn, at the user's import line (the first frame outside this package), that
    ``old`` is now ``new``."""
    frame, level = sys._getframe(1), 2
    while frame is not None and _inside(frame.f_code.co_filename):
        # warnings skips importlib's frames itself when it counts the level
        level += not frame.f_code.co_filename.startswith("<frozen importlib")
        frame = frame.f_back
    warnings.warn(f"{old} moved to {new}: import it from there, or from the package top "
                  f"(from atd3_sumo import ...); the old path goes in 0.3.0",
                  DeprecationWarning, stacklevel=level)


def _inside(filename: str) -> bool:
    return filename.startswith(("<frozen importlib", _PACKAGE_DIR))


_PACKAGE_DIR = os.path.dirname(os.path.abspath(__file__)) + os.sep


class _MovedModules(importlib.abc.MetaPathFinder, importlib.abc.Loader):
    """Imports an old module path as a module holding the new module's names."""

    def find_spec(self, fullname, path=None, target=None):
        if fullname not in MOVED_MODULES:
            return None
        return importlib.util.spec_from_loader(fullname, self)

    def create_module(self, spec):
        return None  # a plain module, filled below

    def exec_module(self, module):
        new = MOVED_MODULES[module.__name__]
        moved(module.__name__, new)
        target = importlib.import_module(new)
        module.__dict__.update({k: v for k, v in vars(target).items()
                                if not k.startswith("__") or k == "__all__"})
        module.__doc__ = f"Moved to :mod:`{new}`."


if not any(isinstance(f, _MovedModules) for f in sys.meta_path):
    sys.meta_path.append(_MovedModules())
