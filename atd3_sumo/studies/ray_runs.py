"""Independent runs as Ray tasks, with a cache of finished runs, retries and a progress bar.

Each run is one Ray task, run by a worker process that holds one simulation at a time
(libsumo holds one per process); a worker runs its tasks one after another, each starting
and closing its own simulation, so the import cost (torch, SUMO) is paid once per worker.
A task whose process dies (a crash, a killed worker, a lost node) is retried in a new one
``retries`` times; a task that raises fails at once, as its error would come again.
A finished run is written to the cache at once (one JSON file per key, renamed into
place), so an interrupted or partly failed study keeps every run that finished and the
next invocation runs only what is missing. A failed run is reported with its error; the
others go on.

If the Ray node the driver runs on dies (its raylet, or the dashboard agent it is
fate-shared with), nothing more can run: :class:`RayNodeLost` says in one line how many
runs finished, that they are kept, and that the same command resumes.

A task returns a dict; one with ``"complete": False`` (a run cut short, e.g. stopped by a
signal inside its worker) is never cached and is reported as failed, so that the next
invocation runs it again.

Worker output (prints, warnings, tracebacks) is shown on the driver's stdout/stderr,
prefixed with the task's name and process id; Ray's own log messages below ERROR are not.

Ray is an optional dependency (``pip install 'atd3-sumo[study]'``), imported when needed.
"""

from __future__ import annotations

import json
import logging
import os
import time
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

from atd3_sumo.interrupt import StopRequest, write_text_atomically

RAY_HINT = "`pip install 'atd3-sumo[study]'` (or `pip install ray`)"


def require_ray():
    """Import ray, or say how to install it."""
    try:
        import ray
    except ImportError as exc:
        raise RuntimeError(f"studies run their SUMO runs on Ray, which is not installed: "
                           f"{RAY_HINT}") from exc
    return ray


class RayNodeLost(RuntimeError):
    """The Ray node this process drives died mid-study; the finished runs are cached."""


@dataclass(frozen=True)
class ParallelConfig:
    """Where and how the runs of a study execute."""

    workers: int | None = None
    """Runs at once (None: a local Ray's cores, or as many as a cluster takes)."""
    address: str | None = None
    """Join this running Ray cluster ('auto', or 'HOST:PORT') instead of starting one."""
    retries: int = 1
    """A run whose worker process dies (a crash, a kill, a lost node) is tried again this
    many times before it is reported; a run that raises is reported at once."""
    progress: bool = True
    """A progress bar over runs (with an ETA) on stderr."""
    runtime_env: dict | None = None
    """Passed to ray.init, e.g. ``{"working_dir": ...}`` or ``{"env_vars": ...}``."""

    def __post_init__(self):
        if self.workers is not None and self.workers < 1:
            raise ValueError(f"workers must be at least 1, got {self.workers}")
        if self.retries < 0:
            raise ValueError(f"retries must not be negative, got {self.retries}")


@dataclass(frozen=True)
class Outcome:
    """What became of one run."""

    key: str
    """The run's cache key."""
    result: dict | None
    """What the run returned (None when it failed)."""
    error: str | None = None
    """The last error of a failed run."""
    cached: bool = False
    """Taken from the cache of an earlier invocation."""


class ResultCache:
    """Finished runs as ``<directory>/<key>.json``."""

    def __init__(self, directory: str | Path):
        self.directory = Path(directory)

    def path(self, key: str) -> Path:
        """Where a run's result is kept."""
        return self.directory / f"{key}.json"

    def get(self, key: str) -> dict | None:
        """A finished run's result, or None (an unreadable file counts as not finished)."""
        try:
            return json.loads(self.path(key).read_text())["result"]
        except (FileNotFoundError, ValueError, KeyError):
            return None

    def put(self, key: str, result: dict) -> None:
        """Keep a result; written to a temporary file first, so it is whole or absent."""
        write_text_atomically(self.path(key), json.dumps({"key": key, "result": result},
                                                         indent=1))


def run_all(fn, jobs: dict[str, dict], cache: ResultCache, cfg: ParallelConfig,
            shared: dict | None = None, desc: str = "runs",
            fresh_process: bool = False) -> list[Outcome]:
    """``fn(**jobs[key], **shared)`` for every key not in the cache, each a Ray task;
    returns one outcome per job, in the order of ``jobs``. ``shared`` values (e.g. a
    policy) are put into Ray's object store once. A result with ``"complete": False`` is
    a failed outcome, never cached. Ctrl-C or SIGTERM cancels the runs still going and
    raises KeyboardInterrupt; finished runs stay cached. ``desc`` labels the progress
    bar. ``fresh_process``: every task in a worker process of its own (for work whose
    result depends on what the process ran before). Ray is started for the call (and shut
    down after) unless it already runs, e.g. inside :func:`ray_session`."""
    outcomes: dict[str, Outcome] = {}
    todo = {}
    for key, kwargs in jobs.items():
        result = cache.get(key)
        if result is None:
            todo[key] = kwargs
        else:
            outcomes[key] = Outcome(key, result, cached=True)
    if todo:
        with ray_session(cfg) as ray:
            outcomes |= _run_on_ray(ray, fn, todo, cache, cfg, shared or {}, desc,
                                    fresh_process)
    return [outcomes[k] for k in jobs]


@contextmanager
def ray_session(cfg: ParallelConfig):
    """Ray for the block: a running one as it is; else a local one (``cfg.workers`` CPUs)
    or the cluster at ``cfg.address``, shut down at the end (so that several stages of a
    study share one start-up)."""
    ray = require_ray()
    if ray.is_initialized():
        yield ray
        return
    # log_to_driver: the workers' stdout/stderr reach the driver; logging_level: Ray's own
    # messages do not, below ERROR
    quiet = dict(logging_level=logging.ERROR, log_to_driver=True, runtime_env=cfg.runtime_env)
    if cfg.address:
        ray.init(address=cfg.address, **quiet)
    else:
        ray.init(num_cpus=cfg.workers or os.cpu_count(), include_dashboard=False,
                 object_store_memory=200 * 1024**2, **quiet)
    try:
        yield ray
    finally:
        # worker output travels on its own (log file, node's log monitor, the driver's log
        # thread) and is dropped at shutdown: time for the last runs' lines
        time.sleep(LOG_GRACE_S)
        ray.shutdown()


LOG_GRACE_S = 1.0
"""How long a Ray started by run_all is kept up after the last run, for its output to
reach the driver (it takes about 0.1 s)."""

TRUNCATED = ("truncated: the run returned complete=False (cut short, e.g. stopped by a "
             "signal inside its worker); not cached")
"""The error of a run whose result says it is not complete."""


def _run_on_ray(ray, fn, todo: dict, cache: ResultCache, cfg: ParallelConfig, shared: dict,
                desc: str, fresh_process: bool):
    from tqdm import tqdm

    outcomes, pending = {}, {}
    queue = list(todo.items())
    # at most `workers` runs in flight (on a cluster too); without it, a local Ray's cores
    at_once = cfg.workers or (len(queue) if cfg.address else os.cpu_count() or 1)
    bar = tqdm(total=len(todo), unit="run", desc=desc, disable=not cfg.progress,
               mininterval=1.0)

    def collect(ref) -> None:
        key = pending.pop(ref)
        outcomes[key] = _outcome(ray, ref, key, cache)
        bar.update()

    try:
        # max_retries covers system failures only (a dead worker or node); an exception
        # raised by the run is deterministic, so retrying it would only repeat it
        # max_calls=1: the worker exits after its task, so the next one starts afresh
        task = ray.remote(num_cpus=1, max_retries=cfg.retries, retry_exceptions=False,
                          max_calls=1 if fresh_process else 0)(fn)
        refs = {k: ray.put(v) for k, v in shared.items()}
        # after ray.init, which sets its own SIGTERM handler; a signal is acted on between
        # waits, never inside Ray's calls or while a finished run is being cached
        with StopRequest("cancelling the runs in flight; finished runs stay cached") as stop:
            while (queue or pending) and not stop:
                while queue and len(pending) < at_once:
                    key, kwargs = queue.pop(0)
                    pending[task.remote(**kwargs, **refs)] = key
                # a timeout, so that a stop request is seen while long runs go on
                done, _ = ray.wait(list(pending), num_returns=1, timeout=0.5)
                if done:
                    collect(done[0])
            if stop:
                # runs that finished meanwhile are kept too (if complete) before the cancel
                if pending:
                    done, _ = ray.wait(list(pending), num_returns=len(pending), timeout=0)
                    for ref in done:
                        collect(ref)
                raise KeyboardInterrupt(f"signal {stop.signum}")
    except KeyboardInterrupt:  # a stop request, or a second Ctrl-C while one is handled
        for ref in pending:
            ray.cancel(ref, force=True)
        raise
    except _node_lost(ray) as exc:
        finished = sum(o.result is not None for o in outcomes.values())
        raise RayNodeLost(
            f"the Ray node of this study died ({_error_text(exc)}); the {finished} run(s) "
            f"that finished now ({len(list(cache.directory.glob('*.json')))} in all) are "
            f"kept in {cache.directory}: run the same command again to resume") from None
    finally:
        bar.close()
    return outcomes


def _node_lost(ray) -> tuple[type[Exception], ...]:
    """Ray's errors that say the driver's own node is gone (not one run's failure)."""
    return ray.exceptions.LocalRayletDiedError, ray.exceptions.RaySystemError


def _outcome(ray, ref, key: str, cache: ResultCache) -> Outcome:
    """A finished task's outcome; a complete result is cached at once."""
    try:
        result = ray.get(ref)
    except _node_lost(ray):
        raise  # the node is gone, not this run: nothing more runs
    except ray.exceptions.RayError as exc:  # the task raised, or its process died past retries
        return Outcome(key, None, error=_error_text(exc))
    if result.get("complete") is False:
        return Outcome(key, None, error=TRUNCATED)
    cache.put(key, result)
    return Outcome(key, result)


def _error_text(exc) -> str:
    """The original error of a failed task in one line."""
    cause = getattr(exc, "cause", None) or exc
    text = str(cause).strip().splitlines()
    return f"{type(cause).__name__}: {text[0] if text else ''}"[:500]
