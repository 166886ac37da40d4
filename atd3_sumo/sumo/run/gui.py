"""Watching a run in sumo-gui: libsumo has no GUI, so a watched run goes through TraCI
with the sumo-gui binary, and learned vehicles are coloured by their attention entropy at
every step: red when the driver concentrates on few of its last T observations (entropy
0), blue when its attention is spread evenly (entropy ln T); grey while SUMO drives it.
"""

from __future__ import annotations

import math
import os
import socket
from pathlib import Path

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


X11_SOCKETS = "/tmp/.X11-unix/X{}"
"""Where a local X server's display N listens."""


class GuiError(ValueError):
    """sumo-gui cannot be shown here (a usage error: exit code 2)."""


def display_answers(timeout_s: float = 2.0) -> str | None:
    """Why the display in the environment cannot be used (None: it answers): no display
    set, or an X display / Wayland socket that does not accept a connection within
    ``timeout_s``."""
    wayland = os.environ.get("WAYLAND_DISPLAY")
    if wayland:
        sock = Path(wayland) if os.path.isabs(wayland) else \
            Path(os.environ.get("XDG_RUNTIME_DIR", "/run/user")) / wayland
        return None if sock.exists() else f"the Wayland socket {sock} does not exist"
    display = os.environ.get("DISPLAY")
    if not display:
        return "neither DISPLAY nor WAYLAND_DISPLAY is set"
    host, _, rest = display.rpartition(":")
    number = rest.split(".")[0]
    if not number.isdigit():
        return f"DISPLAY={display!r} is not of the form [host]:N"
    if host in ("", "unix") or host.startswith("/"):
        family, address = socket.AF_UNIX, X11_SOCKETS.format(number)
    else:
        family, address = socket.AF_INET, (host, 6000 + int(number))
    try:
        with socket.socket(family, socket.SOCK_STREAM) as s:
            s.settimeout(timeout_s)
            s.connect(address)
    except OSError as exc:
        return f"the display {display} does not answer ({exc.strerror or exc})"
    return None


def sumo_gui_binary() -> str:
    """Path of the sumo-gui binary; a GuiError, at once, without a display that answers."""
    why = display_answers()
    if why is not None:
        raise GuiError(f"--gui needs a display, and {why}: run on a desktop, or over "
                       "`ssh -X`, or drop --gui")
    return sumo_binary("sumo-gui")


def gui_command(command: list) -> list:
    """A headless SUMO command line (``sumo ...``) turned into sumo-gui's: the same options,
    the simulation started at once and the window closed at its end."""
    return [sumo_gui_binary(), *command[1:], "--start", "true", "--quit-on-end", "true"]
