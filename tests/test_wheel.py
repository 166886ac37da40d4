"""A plain, non-editable install from a wheel runs the demo: the shipped scenarios and policy
travel as package data. The wheel is built offline from a copy of the repository and
installed into a fresh virtual environment that sees this interpreter's dependencies (torch,
libsumo, ...) through a .pth line, so that nothing is downloaded."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import sysconfig
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
BUILD_INPUTS = ("pyproject.toml", "README.md", "atd3_sumo", "networks", "policies")
"""What the wheel is built from (pyproject.toml names the rest)."""

pytestmark = [pytest.mark.slow, pytest.mark.sumo]


def _run(cmd, **kw) -> subprocess.CompletedProcess:
    done = subprocess.run([str(c) for c in cmd], capture_output=True, text=True, **kw)
    assert done.returncode == 0, f"{cmd} failed:\n{done.stdout}\n{done.stderr}"
    return done


@pytest.fixture(scope="module")
def installed(tmp_path_factory):
    """A fresh venv holding the wheel of this checkout: (its python, its site-packages)."""
    tmp = tmp_path_factory.mktemp("wheel")
    src = tmp / "src"
    src.mkdir()
    for name in BUILD_INPUTS:
        if (REPO / name).is_dir():
            shutil.copytree(REPO / name, src / name, ignore=shutil.ignore_patterns("__pycache__"))
        else:
            shutil.copy2(REPO / name, src / name)
    # this venv's setuptools builds it (the dev extra): no isolated build env, no index
    _run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation",
          "--no-index", "-q", "-w", tmp / "dist", src])
    (wheel,) = (tmp / "dist").glob("atd3_sumo-*.whl")
    venv = tmp / "venv"
    _run([sys.executable, "-m", "venv", venv])
    python = venv / ("Scripts" if os.name == "nt" else "bin") / "python"
    site = Path(_run([python, "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"])
                .stdout.strip())
    # plain path lines: Python adds these folders without running their own .pth files, so
    # this interpreter's editable install of the checkout stays out of the fresh venv
    deps = dict.fromkeys(sysconfig.get_paths()[k] for k in ("purelib", "platlib"))
    (site / "_atd3_test_deps.pth").write_text("".join(f"{d}\n" for d in deps))
    _run([python, "-m", "pip", "install", "--no-deps", "--no-index", "-q", wheel])
    return python, site


def _env(tmp_path: Path) -> dict[str, str]:
    """No path into the checkout, no cache or data settings: what a fresh user has."""
    env = {k: v for k, v in os.environ.items()
           if k not in ("PYTHONPATH", "ATD3_DATA_DIR", "ATD3_NGSIM_DIR")}
    env["XDG_CACHE_HOME"] = str(tmp_path / "xdg")
    return env


def test_the_wheel_holds_the_package_and_the_shipped_data(installed, tmp_path):
    python, site = installed
    probe = ("import json, atd3_sumo, atd3_sumo.shipped as s, atd3_sumo.data.paths as p\n"
             "print(json.dumps([atd3_sumo.__file__, str(s.NETWORKS_DIR), str(s.POLICY_PATH), "
             "str(s.CHECKOUT_DIR), str(p.default_cache_dir()), str(p.default_source_dir())]))")
    out = _run([python, "-c", probe], cwd=tmp_path, env=_env(tmp_path)).stdout
    module, networks, policy, checkout, cache, source = json.loads(out)
    assert Path(module).is_relative_to(site) and not Path(module).is_relative_to(REPO)
    assert Path(networks) == site / "atd3_sumo" / "shipped" / "networks"
    assert Path(policy) == site / "atd3_sumo" / "shipped" / "policies" / "atd3_distilled_v3.pt"
    assert checkout == "None"
    # installed: the cache in the user's cache folder, the sources in ./ngsim
    assert Path(cache) == tmp_path / "xdg" / "atd3-sumo"
    assert Path(source) == tmp_path / "ngsim"
    # every module and every shipped file made it (pyproject.toml lists the packages)
    for folder, into in (("atd3_sumo", "atd3_sumo"), ("networks", "atd3_sumo/shipped/networks"),
                         ("policies", "atd3_sumo/shipped/policies")):
        for f in (REPO / folder).rglob("*"):
            if f.is_file() and "__pycache__" not in f.parts:
                rel = f.relative_to(REPO / folder)
                assert (site / into / rel).is_file(), f"{folder}/{rel} is not in the wheel"


def test_the_installed_demo_runs_outside_the_checkout(installed, tmp_path):
    python, _ = installed
    cli = python.with_name("atd3-sumo" + (".exe" if os.name == "nt" else ""))
    done = _run([cli, "demo"], cwd=tmp_path, env=_env(tmp_path), timeout=600)
    out = tmp_path / "runs" / "demo"  # demo's default --out
    assert f"outputs in {Path('runs') / 'demo'}" in done.stdout
    summary = json.loads((out / "summary.json").read_text())
    assert summary["scenario"] == "highway" and summary["collisions"] == 0
    assert (out / "traces.parquet").stat().st_size > 0 and (out / "fcd.parquet").is_file()
