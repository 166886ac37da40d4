"""Policy files: one file holds an actor's weights and everything needed to feed it.

A policy file is a ``torch.save`` dict (loaded with ``weights_only=True``, so loading never
runs code) with: format tag and version, the :class:`ActorSpec`, the observation
normaliser, units, the weights, the training drivers' vectors for a driver-conditioned actor
(:class:`~atd3_sumo.driver_population.DriverPopulation`), and free metadata (training data
digest, metrics, code version, config). :func:`load_policy` needs none of the training code.
"""

from __future__ import annotations

import os
import tempfile
import warnings
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import torch

from atd3_sumo import __version__
from atd3_sumo.driver_population import DriverPopulation
from atd3_sumo.envelope import TrainingEnvelope
from atd3_sumo.models.actors import ActorSpec, build_actor
from atd3_sumo.observation import FEATURES, ObsNormalizer

FORMAT = "atd3-sumo-policy"
FORMAT_VERSION = 1
UNITS = {"speed_mps": "m/s", "dv_mps": "m/s", "gap_m": "m (bumper to bumper)",
         "accel_mps2": "m/s²", "dt_s": "s"}


@dataclass(frozen=True)
class PolicyOutput:
    """What a policy decides for a batch of drivers."""

    accel_mps2: np.ndarray
    """Commanded acceleration per driver, m/s², (B,)."""
    attention: np.ndarray | None
    """Attention β over the T observations, oldest first, (B, T); None without attention."""


@dataclass
class Policy:
    """A ready-to-use actor: SI states (B, T, 3) in, accelerations out."""

    actor: torch.nn.Module
    spec: ActorSpec
    normalizer: ObsNormalizer
    metadata: dict = field(default_factory=dict)
    dt_s: float = 0.1
    envelope: TrainingEnvelope | None = None
    """Observations the actor was trained on (None in files written before it existed)."""
    drivers: DriverPopulation | None = None
    """The training drivers' vectors z of a driver-conditioned actor; None otherwise."""

    def __post_init__(self):
        self.actor.eval()
        if self.drivers is not None and self.drivers.dim != self.spec.driver_dim:
            raise ValueError(f"driver vectors of length {self.drivers.dim} do not fit an "
                             f"actor that reads {self.spec.driver_dim}")

    @property
    def driver_dim(self) -> int:
        """D, the length of the driver vector the actor reads (0: not driver-conditioned)."""
        return self.spec.driver_dim

    @property
    def history_steps(self) -> int:
        """T, observations per state."""
        return self.spec.history_steps

    @property
    def accel_bounds_mps2(self) -> tuple[float, float]:
        """(min, max) acceleration the actor can command, m/s²."""
        return (self.spec.accel_min_mps2, self.spec.accel_max_mps2)

    @torch.inference_mode()
    def act(self, states_si: np.ndarray, z: np.ndarray | None = None) -> PolicyOutput:
        """One batched forward pass. ``states_si``: (B, T', 3) with T' >= T, oldest first;
        ``z``: the driver vector of every row, (B, D), for a driver-conditioned actor (None:
        the unknown driver, z = 0)."""
        states = np.asarray(states_si, dtype=np.float32)
        if states.ndim != 3 or states.shape[-1] != len(FEATURES):
            raise ValueError(f"states must be (B, T, {len(FEATURES)}), got {states.shape}")
        if states.shape[1] < self.history_steps:
            raise ValueError(f"policy reads {self.history_steps} observations, "
                             f"got {states.shape[1]}")
        x = torch.from_numpy(self.normalizer(states[:, -self.history_steps :]))
        if z is None:
            accel, beta = self.actor(x)
        else:
            z = np.asarray(z, dtype=np.float32)
            if not self.driver_dim:
                raise ValueError("this policy is not driver-conditioned: it takes no z")
            if z.shape != (len(states), self.driver_dim):
                raise ValueError(f"z must be (B, D) = ({len(states)}, {self.driver_dim}), "
                                 f"got {z.shape}")
            accel, beta = self.actor(x, torch.from_numpy(z))
        return PolicyOutput(accel.numpy().astype(np.float64),
                            None if beta is None else beta.numpy().astype(np.float64))

    __call__ = act

    def as_drivers(self, z: np.ndarray):
        """A driver model (states -> :class:`PolicyOutput`) whose row i is always driver
        ``z[i]``: what a rollout of a batch of known drivers takes."""
        return lambda states: self.act(states, z)

    def save(self, path: str | Path) -> None:
        """Write the policy file atomically (a temp file renamed into place)."""
        save_policy(path, self.actor, self.spec, self.normalizer, self.metadata, self.dt_s,
                    self.envelope, self.drivers)


def save_policy(path, actor, spec: ActorSpec, normalizer: ObsNormalizer,
                metadata: dict | None = None, dt_s: float = 0.1,
                envelope: TrainingEnvelope | None = None,
                drivers: DriverPopulation | None = None) -> None:
    """Write a policy file; nothing is left half-written if it fails."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    payload = {
        "format": FORMAT,
        "format_version": FORMAT_VERSION,
        "code_version": __version__,
        "spec": asdict(spec),
        "normalizer": normalizer.to_dict(),
        "units": UNITS,
        "dt_s": float(dt_s),
        "state_dict": {k: v.detach().cpu() for k, v in actor.state_dict().items()},
        "metadata": metadata or {},
        "envelope": None if envelope is None else envelope.to_dict(),
        "drivers": None if drivers is None else drivers.to_dict(),
    }
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    os.close(fd)
    try:
        torch.save(payload, tmp)
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


def load_policy(path: str | Path) -> Policy:
    """Read a policy file; a damaged or incompatible file raises ValueError saying why."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"policy file {path} does not exist")
    try:
        with warnings.catch_warnings():  # torch warns about foreign pickles before failing
            warnings.simplefilter("ignore")
            payload = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # torch raises many types for a damaged file
        reason = (str(exc).strip().splitlines() or [""])[0][:160]
        raise ValueError(f"{path} is not a readable policy file: torch.load failed "
                         f"({type(exc).__name__}: {reason})") from exc
    if not isinstance(payload, dict) or payload.get("format") != FORMAT:
        raise ValueError(f"{path} is not an atd3-sumo policy file")
    if payload.get("format_version") != FORMAT_VERSION:
        raise ValueError(f"{path} has policy format version {payload.get('format_version')}; "
                         f"this atd3-sumo ({__version__}) reads version {FORMAT_VERSION}")
    try:
        spec = ActorSpec(**payload["spec"])
        actor = build_actor(spec)
        normalizer = ObsNormalizer.from_dict(payload["normalizer"])
        envelope = (None if payload.get("envelope") is None
                    else TrainingEnvelope.from_dict(payload["envelope"]))
        drivers = (None if payload.get("drivers") is None
                   else DriverPopulation.from_dict(payload["drivers"]))
        state_dict = payload["state_dict"]
    except KeyError as exc:
        raise ValueError(f"{path}: incompatible policy contents (no entry {exc})") from exc
    except (TypeError, RuntimeError, ValueError) as exc:
        raise ValueError(f"{path}: incompatible policy contents ({exc})") from exc
    _load_weights(actor, spec, state_dict, path)
    try:
        return Policy(actor, spec, normalizer, dict(payload.get("metadata", {})),
                      float(payload.get("dt_s", 0.1)), envelope, drivers)
    except ValueError as exc:
        raise ValueError(f"{path}: incompatible policy contents ({exc})") from exc


def _load_weights(actor: torch.nn.Module, spec: ActorSpec, state_dict, path: Path) -> None:
    """Load the weights; ValueError says how they disagree with the file's architecture."""
    what = f"a {spec.architecture!r} actor of hidden size {spec.hidden_size}"
    try:
        result = actor.load_state_dict(state_dict, strict=False)
    except RuntimeError as exc:  # a tensor of another shape
        shape = next((ln.strip() for ln in str(exc).splitlines() if "size mismatch" in ln), exc)
        raise ValueError(f"{path}: the weights do not fit {what}: {shape}") from exc
    if result.missing_keys or result.unexpected_keys:
        raise ValueError(
            f"{path}: the weights do not fit {what} (the file's architecture and weights "
            f"disagree): {len(result.missing_keys)} tensor(s) missing, e.g. "
            f"{result.missing_keys[:1]}, {len(result.unexpected_keys)} unexpected, e.g. "
            f"{result.unexpected_keys[:1]}")
