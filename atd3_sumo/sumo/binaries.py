"""Where SUMO's binaries (sumo, sumo-gui, netconvert, ...) are: the eclipse-sumo wheel's,
then $SUMO_HOME's, then the PATH's."""

from __future__ import annotations

import os
import shutil
from pathlib import Path


def sumo_binary(name: str) -> str:
    """Path of a SUMO binary; a clear error naming where it was looked for."""
    candidates = []
    try:
        import sumo

        candidates.append(Path(sumo.SUMO_HOME) / "bin" / name)
    except ImportError:
        pass
    if os.environ.get("SUMO_HOME"):
        candidates.append(Path(os.environ["SUMO_HOME"]) / "bin" / name)
    on_path = shutil.which(name)
    if on_path:
        candidates.append(Path(on_path))
    for c in candidates:
        if c.is_file() and os.access(c, os.X_OK):
            return str(c)
    raise RuntimeError(f"SUMO's {name} binary was not found (looked in: "
                       f"{', '.join(map(str, candidates)) or 'nothing: no SUMO_HOME'}): "
                       "`pip install eclipse-sumo` ships it")
