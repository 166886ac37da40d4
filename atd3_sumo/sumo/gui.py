"""Watching a run in sumo-gui: libsumo has no GUI, so a watched run goes through TraCI
with the sumo-gui binary, and learned vehicles are coloured by their attention entropy at
every step: red when the driver concentrates on few of its last T observations (entropy
0), blue when its attention is spread evenly (entropy ln T); grey while SUMO drives it.
"""

from __future__ import annotations

import math
import os

import numpy as np

from atd3_sumo.sumo.binaries import sumo_binary

FOCUSED_RGBA = (220, 30, 30, 255)
"""Colour of entropy 0 (all attention on one observation)."""
SPREAD_RGBA = (30, 90, 230, 255)
"""Colour of entropy ln T (attention uniform over the window)."""
SUMO_DRIVEN_RGBA = (150, 150, 150, 255)
"""Colour of a learned vehicle that SUMO drives this step (no attention)."""


def attention_colours(entropy_nats, history_steps: int) -> list[tuple[int, int, int, int]]:
    """RGBA per vehicle: linear from FOCUSED_RGBA (0 nats) to SPREAD_RGBA (ln T nats);
    NaN entropy (SUMO drove the vehicle) gives SUMO_DRIVEN_RGBA."""
    h = np.asarray(entropy_nats, dtype=np.float64)
    w = np.clip(h / math.log(history_steps), 0.0, 1.0)[:, None]
    rgba = np.rint((1 - w) * np.asarray(FOCUSED_RGBA) + w * np.asarray(SPREAD_RGBA))
    rgba[np.isnan(h)] = SUMO_DRIVEN_RGBA
    return [tuple(int(c) for c in row) for row in rgba.astype(np.int64)]


def sumo_gui_binary() -> str:
    """Path of the sumo-gui binary; a clear error without a display or without the binary."""
    if not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
        raise RuntimeError("--gui needs a display (neither DISPLAY nor WAYLAND_DISPLAY is "
                           "set): run on a desktop, or over `ssh -X`, or drop --gui")
    return sumo_binary("sumo-gui")


def gui_command(command: list) -> list:
    """A headless SUMO command line (``sumo ...``) turned into sumo-gui's: the same options,
    the simulation started at once and the window closed at its end."""
    return [sumo_gui_binary(), *command[1:], "--start", "true", "--quit-on-end", "true"]
