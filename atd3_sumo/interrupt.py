"""Stop long work cleanly on SIGINT or SIGTERM: the signal sets a flag, the loop checks it
at a point where everything done so far is kept (the end of a training epoch), and stops."""

from __future__ import annotations

import signal
import sys

SIGNALS = (signal.SIGINT, signal.SIGTERM)


class Interrupted(Exception):
    """A loop stopped early on request; the message says what was kept."""


class StopRequest:
    """A context manager that turns the first SIGINT/SIGTERM into a request to stop.

    ``bool(request)`` (or ``request()``) is True once a signal arrived; ``signum`` is that
    signal. A second signal while the loop finishes its step stops at once (the previous
    handlers are back: Ctrl-C raises KeyboardInterrupt). Outside the main thread it does
    nothing, as Python delivers signals to the main thread only.
    """

    def __init__(self, what: str):
        self.what = what
        """What stops, for the message printed on the first signal."""
        self.signum: int | None = None
        self._previous: dict = {}

    def __bool__(self) -> bool:
        return self.signum is not None

    __call__ = __bool__

    def _handle(self, signum, frame) -> None:
        self.signum = signum
        self._restore()
        print(f"\n{signal.Signals(signum).name}: {self.what} (again to stop at once)",
              file=sys.stderr, flush=True)

    def _restore(self) -> None:
        for sig, handler in self._previous.items():
            signal.signal(sig, handler)
        self._previous = {}

    def __enter__(self) -> StopRequest:
        try:
            self._previous = {sig: signal.signal(sig, self._handle) for sig in SIGNALS}
        except ValueError:  # not the main thread
            self._previous = {}
        return self

    def __exit__(self, *exc) -> None:
        self._restore()
