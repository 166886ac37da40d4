"""The public API: the names at the package top (a short list, pinned here), imported on
first use; old module paths that still work for one release, with one DeprecationWarning
that names the new path; the version and the CHANGELOG that says what changed."""

from __future__ import annotations

import importlib
import re
import subprocess
import sys
import warnings
from pathlib import Path

import pytest

import atd3_sumo

ROOT = Path(__file__).resolve().parents[1]
PUBLIC = [
    "CarFollowingReplayEnv", "CarFollowingReplayVectorEnv", "ControllerConfig", "ENV_ID",
    "LearnedDrivers", "Policy", "RunConfig", "SHIPPED_POLICY", "SSMConfig", "ScenarioFiles",
    "StudyConfig", "evaluate_by_site", "format_metrics", "load_policy", "load_scenario",
    "load_split", "placement_study", "policy_from_sb3", "prepare", "run_scenario",
    "run_sumocfg", "draw_time_space", "learned_sumo_rl_env", "learned_sumo_rl_parallel_env",
    "learned_sumo_rl_aec_env", "resco_network", "ensemble_policy", "EnsembleConfig",
    "train_ensemble", "DistillConfig", "distil_ensemble",
]


def test_the_public_names_are_pinned_and_each_resolves():
    assert atd3_sumo.__all__ == sorted(PUBLIC)
    for name in PUBLIC:
        value = getattr(atd3_sumo, name)
        assert value is not None
        assert name in dir(atd3_sumo)
    assert atd3_sumo.LearnedDrivers.__module__ == "atd3_sumo.sumo.control.learned_drivers"
    assert atd3_sumo.SHIPPED_POLICY.is_file()


def test_an_unknown_name_is_pythons_own_error():
    with pytest.raises(AttributeError, match="module 'atd3_sumo' has no attribute 'Nope'"):
        atd3_sumo.Nope  # noqa: B018
    with pytest.raises(ImportError, match="cannot import name 'Nope' from 'atd3_sumo'"):
        from atd3_sumo import Nope  # noqa: F401


def _python(code: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          cwd=ROOT)


def test_the_top_imports_nothing_heavy_until_a_name_is_used():
    done = _python("import sys, atd3_sumo\n"
                   "heavy = ('torch', 'gymnasium', 'libsumo', 'pandas')\n"
                   "print(sorted(m for m in heavy if m in sys.modules))\n"
                   "from atd3_sumo import load_policy\n"
                   "print('torch' in sys.modules)")
    assert done.returncode == 0, done.stderr
    assert done.stdout.split("\n")[:2] == ["[]", "True"]


def test_a_script_on_the_old_path_runs_and_is_warned_once_at_its_own_line():
    # Python's default filters, as a user's script runs: the warning is shown since it is
    # attributed to the script (__main__), not to importlib or this package
    done = _python("from atd3_sumo.sumo.learned_drivers import LearnedDrivers\n"
                   "import atd3_sumo.sumo.learned_drivers as old\n"
                   "from atd3_sumo import LearnedDrivers as new\n"
                   "assert LearnedDrivers is new and old.LearnedDrivers is new\n"
                   "print('ok')")
    assert done.returncode == 0, done.stderr
    assert done.stdout == "ok\n"
    said = [line for line in done.stderr.splitlines() if "DeprecationWarning" in line]
    assert len(said) == 1, done.stderr
    assert said[0].startswith("<string>:1: DeprecationWarning: "
                              "atd3_sumo.sumo.learned_drivers moved to "
                              "atd3_sumo.sumo.control.learned_drivers")


@pytest.mark.parametrize("old", sorted(atd3_sumo.MOVED_MODULES))
def test_every_moved_module_keeps_its_names(old):
    sys.modules.pop(old, None)
    with pytest.warns(DeprecationWarning, match=f"{old} moved to "):
        module = importlib.import_module(old)
    new = importlib.import_module(atd3_sumo.MOVED_MODULES[old])
    public = [k for k in vars(new) if not k.startswith("_")]
    assert public and all(getattr(module, k) is getattr(new, k) for k in public)
    sys.modules.pop(old, None)


def test_the_old_scenario_module_forwards_its_names():
    from atd3_sumo.sumo.scenario import description

    with pytest.warns(DeprecationWarning, match="sumo.scenario.Scenario moved to"):
        from atd3_sumo.sumo.scenario import Scenario
    assert Scenario is description.Scenario
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # a submodule is no old name: no warning
        from atd3_sumo.sumo.scenario import zones  # noqa: F401
    with pytest.raises(ImportError):
        from atd3_sumo.sumo.scenario import Nope  # noqa: F401


@pytest.mark.sumo
def test_the_documented_control_loop_runs_as_it_is():
    """docs/sumo_runs.md's own-loop script, on the top-level names, from the repository."""
    text = (ROOT / "docs" / "sumo_runs.md").read_text()
    loop = text[text.index("## In your own control loop"):]
    script = re.search(r"```python\n(.*?)```", loop, re.S)[1]
    done = _python(script)
    assert done.returncode == 0, done.stderr[-2000:]
    assert "collisions involving them" in done.stdout
    assert "DeprecationWarning" not in done.stderr


def test_the_version_is_one_and_the_changelog_says_what_changed():
    version = re.search(r'^version = "(.+)"$', (ROOT / "pyproject.toml").read_text(), re.M)
    assert version[1] == atd3_sumo.__version__
    changelog = (ROOT / "CHANGELOG.md").read_text()
    assert f"## {atd3_sumo.__version__}" in changelog
    assert "atd3_sumo.sumo.learned_drivers" in changelog
