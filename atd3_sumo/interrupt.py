"""Nothing lost when work stops: long work stops cleanly on SIGINT or SIGTERM (the signal
sets a flag, the loop checks it at a point where everything done so far is kept, the end of
a training epoch, and stops), and every file that must not be read half-written (policy
files, checkpoints, results, figures) is written whole or not at all
(:func:`write_atomically`)."""

from __future__ import annotations

import os
import secrets
import shutil
import signal
import sys
from collections.abc import Callable
from pathlib import Path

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


def write_atomically(path: str | Path, write: Callable[[Path], object]) -> Path:
    """Write ``path`` whole or not at all: ``write(tmp)`` fills a new hidden sibling
    (``.NAME.XXXXXXXX.tmp``: no glob for NAME's suffix finds one a killed run left; a writer
    that reads the format from the name must be told it), which is then renamed over
    ``path``; on failure it is removed and ``path`` is as it was. The file gets the mode a
    plain ``open`` gives (0666 less the umask), so colleagues can read a policy file on a
    shared disk as they can read its folder. Returns ``path``."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = _new_sibling(path, "", ".tmp",
                       lambda p: os.close(os.open(p, os.O_CREAT | os.O_EXCL | os.O_WRONLY,
                                                  0o666)))
    try:
        write(tmp)
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)
    return path


def write_text_atomically(path: str | Path, text: str) -> Path:
    """:func:`write_atomically` of a text file (UTF-8)."""
    return write_atomically(path, lambda tmp: tmp.write_text(text, encoding="utf-8"))


def staging_dir(path: str | Path) -> Path:
    """A new empty hidden folder beside ``path`` (``.NAME.partial-XXXXXXXX``), to build a
    folder of outputs in and rename over ``path`` once whole; of the mode a plain ``mkdir``
    gives (0777 less the umask), not ``tempfile.mkdtemp``'s 0700."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    return _new_sibling(path, "partial-", "", lambda p: os.mkdir(p, 0o777))


def replace_dir(new: Path, target: Path) -> None:
    """Put the folder ``new`` (a :func:`staging_dir`) in the place of ``target``: the old
    folder, if any, is renamed aside first and removed only once ``new`` stands in its
    place, so a reader finds the old folder or the new one, whole."""
    old = None
    if target.exists():
        old = _new_sibling(target, "old-", "", _unused)
        target.rename(old)
    new.rename(target)
    if old is not None:
        shutil.rmtree(old)


def _new_sibling(path: Path, prefix: str, suffix: str, create: Callable[[Path], object]) -> Path:
    """``create`` the hidden sibling ``.NAME.<prefix><random><suffix>`` of ``path`` under a
    name nothing has yet (the OS applies the umask to the mode ``create`` asks for)."""
    while True:
        sibling = path.with_name(f".{path.name}.{prefix}{secrets.token_hex(4)}{suffix}")
        try:
            create(sibling)
            return sibling
        except FileExistsError:
            continue


def _unused(path: Path) -> None:
    """A name to rename to: FileExistsError where something has it."""
    if path.exists() or path.is_symlink():
        raise FileExistsError(path)
