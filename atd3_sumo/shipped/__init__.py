"""Where the scenarios and the policy shipped with atd3-sumo lie.

An installed wheel holds them as package data of this package
(``atd3_sumo/shipped/networks/``, ``atd3_sumo/shipped/policies/``, mapped there from the
repository's top-level ``networks/`` and ``policies/`` by ``[tool.setuptools.package-dir]``
in pyproject.toml). A source checkout (an editable install included) reads the top-level
folders themselves, so that an edit there takes effect without reinstalling.

SUMO reads networks from disk: both are real folders, never paths inside an archive.
"""

from __future__ import annotations

from importlib.resources import files
from pathlib import Path


def _real_folder(resource) -> Path:
    """``resource`` as a filesystem path (pip installs wheels unzipped: always one)."""
    if not isinstance(resource, Path):
        raise RuntimeError(f"atd3-sumo's package data is not on disk ({resource}); SUMO reads "
                           "networks from files: install atd3-sumo unzipped (pip install)")
    return resource


PACKAGE_DIR = _real_folder(files("atd3_sumo"))
"""The ``atd3_sumo`` package folder."""
_PACKAGE_DATA = _real_folder(files(__name__))
CHECKOUT_DIR: Path | None = (
    PACKAGE_DIR.parent if not (_PACKAGE_DATA / "networks").is_dir()
    and (PACKAGE_DIR.parent / "pyproject.toml").is_file() else None)
"""The source checkout this package runs from, or None when it runs from an installed wheel
(whose package data wins wherever it is installed)."""
_SHIPPED = CHECKOUT_DIR or _PACKAGE_DATA

NETWORKS_DIR = _SHIPPED / "networks"
"""The shipped scenarios: one folder per scenario (``highway``, ``motorway``, ``ring``,
``ngsim_replay``)."""
POLICY_PATH = _SHIPPED / "policies" / "atd3_distilled_v3.pt"
"""The default ATD3 policy, for every road (its model card beside it,
``atd3_distilled_v3.md``): an ensemble trained on all the human data (NGSIM + OpenACC), with
the unknown driver in 80 % of its rollouts and the gap term at 0.3, distilled into four
students of hidden 32 that decide as its members do at the cost of about one network. Its
teacher, ``atd3_ensemble_v3.pt``, the earlier defaults ``atd3_distilled_v2.pt`` (gap term
0.1) and ``atd3_distilled.pt`` with their teachers ``atd3_ensemble_v2.pt`` and
``atd3_ensemble.pt``, and the older single networks, ``atd3_ngsim.pt`` and
``atd3_ngsim_openacc.pt``, are named alternatives beside it."""
