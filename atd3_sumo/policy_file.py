"""Policy files: one file holds an actor's weights and everything needed to feed it.

A policy file is a ``torch.save`` dict (loaded with ``weights_only=True``, so loading never
runs code) with: format tag and version, the :class:`ActorSpec`, the observation
normaliser, units, the weights, the training drivers' vectors for a driver-conditioned actor
(:class:`~atd3_sumo.driver_population.DriverPopulation`), and free metadata (training data
digest, metrics, code version, config). :func:`load_policy` needs none of the training code.
"""

from __future__ import annotations

import warnings
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np
import torch

from atd3_sumo import __version__
from atd3_sumo.driver_population import DriverPopulation
from atd3_sumo.envelope import SpreadThreshold, TrainingEnvelope
from atd3_sumo.interrupt import write_atomically
from atd3_sumo.models.actors import COMBINES, ActorSpec, build_actor, ensemble_of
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
    spread_mps2: np.ndarray | None = None
    """An ensemble's spread: the standard deviation of its members' accelerations, m/s²,
    (B,); None for a single network."""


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
    spread_threshold: SpreadThreshold | None = None
    """An ensemble's calibrated spread threshold (None: a single network, or an ensemble
    written without one)."""

    def __post_init__(self):
        self.actor.eval()
        if self.drivers is not None and self.drivers.dim != self.driver_dim:
            raise ValueError(f"driver vectors of length {self.drivers.dim} do not fit an "
                             f"actor that reads {self.driver_dim}")
        if self.spread_threshold is not None and self.members < 2:
            raise ValueError("a spread threshold needs an ensemble: a single network has no "
                             "spread")

    @property
    def members(self) -> int:
        """K, the networks that decide together (1: a single network)."""
        return self.spec.ensemble_size

    @property
    def combine(self) -> str:
        """How an ensemble joins its members' accelerations ('mean' or 'median')."""
        return self.spec.ensemble_combine

    @combine.setter
    def combine(self, combine: str) -> None:
        if combine not in COMBINES:
            raise ValueError(f"combine must be one of {COMBINES}, got {combine!r}")
        self.spec = replace(self.spec, ensemble_combine=combine)
        self.actor.spec = self.spec

    @property
    def driver_dim(self) -> int:
        """The length of the driver vector the actor reads (0: not driver-conditioned): D,
        or K·D for an ensemble of K driver-conditioned members."""
        return self.spec.driver_dim * self.spec.ensemble_size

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
        if z is not None:
            z = np.asarray(z, dtype=np.float32)
            if not self.driver_dim:
                raise ValueError("this policy is not driver-conditioned: it takes no z")
            if z.shape != (len(states), self.driver_dim):
                raise ValueError(f"z must be (B, D) = ({len(states)}, {self.driver_dim}), "
                                 f"got {z.shape}")
            z = torch.from_numpy(z)
        if self.members == 1:
            accel, beta = self.actor(x) if z is None else self.actor(x, z)
            return PolicyOutput(accel.numpy().astype(np.float64),
                                None if beta is None else beta.numpy().astype(np.float64))
        each, beta = self.actor.member_outputs(x, z)
        accel = self.actor.join(each)
        return PolicyOutput(accel.numpy().astype(np.float64),
                            None if beta is None else beta.mean(dim=0).numpy().astype(np.float64),
                            each.std(dim=0, unbiased=False).numpy().astype(np.float64))

    __call__ = act

    def as_drivers(self, z: np.ndarray):
        """A driver model (states -> :class:`PolicyOutput`) whose row i is always driver
        ``z[i]``: what a rollout of a batch of known drivers takes."""
        return lambda states: self.act(states, z)

    def member(self, k: int) -> Policy:
        """Member ``k`` of an ensemble alone, with its own driver vectors (sharing the
        weights): how a driver held out of that member is scored while unseen."""
        if not 0 <= k < self.members or self.members == 1:
            raise ValueError(f"member {k} of a policy of {self.members} network(s)")
        spec = replace(self.spec, ensemble_size=1, ensemble_combine="mean")
        d = self.spec.driver_dim
        drivers = None if self.drivers is None else DriverPopulation(
            self.drivers.driver_ids, self.drivers.sites, self.drivers.z[:, k * d:(k + 1) * d])
        return Policy(self.actor.members[k], spec, self.normalizer, dict(self.metadata),
                      self.dt_s, self.envelope, drivers)

    def save(self, path: str | Path) -> None:
        """Write the policy file atomically (a temp file renamed into place)."""
        save_policy(path, self.actor, self.spec, self.normalizer, self.metadata, self.dt_s,
                    self.envelope, self.drivers, self.spread_threshold)


def ensemble_policy(members: list[Policy], combine: str = "mean") -> Policy:
    """One policy of K trained single networks, deciding together
    (:class:`~atd3_sumo.models.actors.EnsembleActor`).

    The members must share their architecture, normaliser, step and training envelope: one
    input and one envelope serve them all. Driver-conditioned members may know different
    drivers (each was trained without some): the ensemble knows their union, and a driver
    that a member never saw is, to that member, the unknown driver (z = 0). No metadata is
    kept (the caller says what the ensemble is).
    """
    if len(members) < 2:
        raise ValueError(f"an ensemble needs at least 2 members, got {len(members)}")
    first = members[0]
    for i, m in enumerate(members[1:], 1):
        for what, a, b in (("spec", asdict(m.spec), asdict(first.spec)),
                           ("normaliser", m.normalizer.to_dict(), first.normalizer.to_dict()),
                           ("step", m.dt_s, first.dt_s),
                           ("training envelope", None if m.envelope is None
                            else m.envelope.to_dict(),
                            None if first.envelope is None else first.envelope.to_dict())):
            if a != b:
                raise ValueError(f"member {i} differs from member 0 in its {what}: the "
                                 f"members of one ensemble share it ({a} vs {b})")
    if first.members != 1:
        raise ValueError("an ensemble's members are single networks, not ensembles")
    drivers = None
    if first.driver_dim:
        site_of: dict[str, str] = {}
        for m in members:
            site_of.update(zip(m.drivers.driver_ids, m.drivers.sites, strict=True))
        ids = tuple(sorted(site_of))
        d = first.driver_dim
        z = np.zeros((len(ids), len(members) * d), np.float32)
        row = {x: i for i, x in enumerate(ids)}
        for k, m in enumerate(members):
            z[[row[x] for x in m.drivers.driver_ids], k * d:(k + 1) * d] = m.drivers.z
        drivers = DriverPopulation(ids, tuple(site_of[x] for x in ids), z)
    actor = ensemble_of([m.actor for m in members], first.spec, combine)
    return Policy(actor, actor.spec, first.normalizer, {}, first.dt_s, first.envelope, drivers)


def save_policy(path, actor, spec: ActorSpec, normalizer: ObsNormalizer,
                metadata: dict | None = None, dt_s: float = 0.1,
                envelope: TrainingEnvelope | None = None,
                drivers: DriverPopulation | None = None,
                spread_threshold: SpreadThreshold | None = None) -> None:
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
        "spread_threshold": None if spread_threshold is None else spread_threshold.to_dict(),
    }
    write_atomically(path, lambda tmp: torch.save(payload, tmp))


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
        spread = (None if payload.get("spread_threshold") is None
                  else SpreadThreshold.from_dict(payload["spread_threshold"]))
        state_dict = payload["state_dict"]
    except KeyError as exc:
        raise ValueError(f"{path}: incompatible policy contents (no entry {exc})") from exc
    except (TypeError, RuntimeError, ValueError) as exc:
        raise ValueError(f"{path}: incompatible policy contents ({exc})") from exc
    _load_weights(actor, spec, state_dict, path)
    try:
        return Policy(actor, spec, normalizer, dict(payload.get("metadata", {})),
                      float(payload.get("dt_s", 0.1)), envelope, drivers, spread)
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
