"""Training checkpoints: written atomically, so a run stopped mid-write keeps the last one."""

from __future__ import annotations

from pathlib import Path

import torch

from atd3_sumo.interrupt import write_atomically


def save_checkpoint(path: Path, payload: dict) -> None:
    """``torch.save`` to a temporary sibling, then rename it over ``path``."""
    write_atomically(path, lambda tmp: torch.save(payload, tmp))
