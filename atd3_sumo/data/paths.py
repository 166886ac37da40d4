"""Default locations of the NGSIM sources and of the prepared-episode cache.

Run from a source checkout they are the checkout's (``../shared/ngsim`` beside it and
``data/cache`` inside it); installed from a wheel there is no checkout: the cache goes to the
user's cache folder and the sources are looked for in ``./ngsim`` of the working directory.
The environment variables override both.
"""

from __future__ import annotations

import os
from pathlib import Path

from atd3_sumo.shipped import CHECKOUT_DIR

NGSIM_DIR_ENV = "ATD3_NGSIM_DIR"
"""Environment variable naming the NGSIM source directory."""
CACHE_DIR_ENV = "ATD3_DATA_DIR"
"""Environment variable naming the prepared-episode cache directory."""


def default_source_dir() -> Path:
    """``$ATD3_NGSIM_DIR``, else ``<checkout>/../shared/ngsim``, else ``./ngsim``."""
    env = os.environ.get(NGSIM_DIR_ENV)
    if env:
        return Path(env)
    if CHECKOUT_DIR is not None:
        return (CHECKOUT_DIR.parent / "shared" / "ngsim").resolve()
    return Path.cwd() / "ngsim"


def default_cache_dir() -> Path:
    """``$ATD3_DATA_DIR``, else ``<checkout>/data/cache``, else the user's cache folder
    ``$XDG_CACHE_HOME/atd3-sumo`` (``~/.cache/atd3-sumo``): a cache rebuilt from the sources
    on demand, shared by every working directory."""
    env = os.environ.get(CACHE_DIR_ENV)
    if env:
        return Path(env)
    if CHECKOUT_DIR is not None:
        return CHECKOUT_DIR / "data" / "cache"
    xdg = os.environ.get("XDG_CACHE_HOME")
    base = Path(xdg) if xdg and Path(xdg).is_absolute() else Path.home() / ".cache"
    return base / "atd3-sumo"
