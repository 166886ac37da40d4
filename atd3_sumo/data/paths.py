"""Default locations of the NGSIM sources and of the prepared-episode cache."""

from __future__ import annotations

import os
from pathlib import Path

REPO_ROOT = Path(__file__).resolve().parents[2]
"""The checkout this package runs from (editable install)."""
NGSIM_DIR_ENV = "ATD3_NGSIM_DIR"
"""Environment variable naming the NGSIM source directory."""
CACHE_DIR_ENV = "ATD3_DATA_DIR"
"""Environment variable naming the prepared-episode cache directory."""


def default_source_dir() -> Path:
    """``$ATD3_NGSIM_DIR``, else ``<repo>/../shared/ngsim``."""
    env = os.environ.get(NGSIM_DIR_ENV)
    return Path(env) if env else (REPO_ROOT.parent / "shared" / "ngsim").resolve()


def default_cache_dir() -> Path:
    """``$ATD3_DATA_DIR``, else ``<repo>/data/cache``."""
    env = os.environ.get(CACHE_DIR_ENV)
    return Path(env) if env else REPO_ROOT / "data" / "cache"
