"""The one scenario format: a SUMO configuration plus an overlay.

A scenario is what a SUMO user already has, a configuration (``.sumocfg``, or any file
``sumo -c`` reads) with its network, routes and additional files, plus an overlay
(:mod:`atd3_sumo.sumo.scenario.overlay`: the corridor, the hotspot, the zones and ad
segments, placed by edge or lane and position). A shipped scenario is the same pair,
``networks/NAME/NAME.sumocfg`` and ``NAME.overlay.json`` (written from its ``scenario.json``
by ``networks/build.py``), so a shipped name and a user's files take one code path.

The files are read once (:meth:`ScenarioFiles.read`) into a :class:`SumoScenario`, the one
value that a run (:func:`atd3_sumo.sumo.run.runner.run_sumocfg`) and a zone study take.
:meth:`SumoScenario.bundle` packs the configuration and every input file it names into
bytes (:class:`Bundle`), so that a worker on another machine (a Ray cluster) runs it
without the same checkout or paths: :meth:`Bundle.unpack` writes the files into a folder
with their layout relative to each other, and the configuration's relative file names
resolve there as they did at home.
"""

from __future__ import annotations

import hashlib
import json
import os
from dataclasses import dataclass, replace
from pathlib import Path

from atd3_sumo.shipped import NETWORKS_DIR
from atd3_sumo.sumo.scenario.description import Scenario, ScenarioError
from atd3_sumo.sumo.scenario.overlay import (
    apply_overlay,
    bare_scenario,
    named_policy,
    read_overlay,
)
from atd3_sumo.sumo.scenario.sumocfg import (
    RouteScan,
    SumoConfig,
    is_sumo_config,
    read_sumocfg,
    scan_routes,
)

INPUT_OPTIONS = ("net-file", "route-files", "additional-files")
"""The configuration's options naming the files a run reads."""


@dataclass(frozen=True)
class ScenarioFiles:
    """A SUMO configuration and the overlay laid over its network."""

    config: Path
    """The SUMO configuration, absolute path."""
    overlay: Path | None
    """The overlay (JSON), absolute path; None: no zones, ads or hotspot."""

    @classmethod
    def resolve(cls, name_or_config: str | Path,
                overlay: str | Path | None = None) -> ScenarioFiles:
        """A shipped scenario's name (its configuration and overlay), or a configuration
        with the overlay given; raises ScenarioError or FileNotFoundError saying what is
        missing."""
        p = Path(name_or_config)
        if p.is_file():
            if not is_sumo_config(p):
                raise ScenarioError(f"{p} is not a SUMO configuration (a <configuration> "
                                    "XML file that `sumo -c` reads)")
            config = p.resolve()
        else:
            shipped = NETWORKS_DIR / str(name_or_config)
            config = shipped / f"{shipped.name}.sumocfg"
            if str(name_or_config) != shipped.name or not config.is_file():
                names = sorted(d.name for d in NETWORKS_DIR.iterdir()
                               if (d / f"{d.name}.sumocfg").is_file())
                raise ScenarioError(f"no scenario {str(name_or_config)!r}: not a SUMO "
                                    f"configuration file or a shipped scenario {names}")
            if overlay is None:
                overlay = shipped / f"{shipped.name}.overlay.json"
        if overlay is not None:
            overlay = Path(overlay)
            if not overlay.is_file():
                raise FileNotFoundError(f"overlay {overlay} does not exist")
            overlay = overlay.resolve()
        return cls(config, overlay)

    @property
    def name(self) -> str:
        """The configuration's file name without its suffix."""
        return self.config.stem

    def read(self) -> SumoScenario:
        """Read the configuration (through SUMO), its route and additional files, and the
        overlay, once; the network's layout with the overlay laid over it (checked against
        the network)."""
        config = read_sumocfg(self.config)
        routes = scan_routes(config.files("route-files") + config.files("additional-files"))
        overlay = None if self.overlay is None else read_overlay(self.overlay)
        layout = bare_scenario(self.name, config.files("net-file")[0], float("inf"),
                               f"SUMO configuration {self.config}")
        if overlay is not None:
            layout = apply_overlay(layout, overlay, f"overlay {self.overlay}")
            policy = named_policy(self.overlay, overlay)
            if policy is not None:  # a path of this machine: kept out of what a bundle carries
                layout = replace(layout, policy=str(policy))
                overlay = {k: v for k, v in overlay.items() if k != "policy"}
        return SumoScenario(self, config, routes, overlay, layout)


@dataclass(frozen=True)
class SumoScenario:
    """A scenario read once (:meth:`ScenarioFiles.read`): the one value a run and a study
    take, so that nothing downstream reads the configuration, its route files, the overlay
    or the network again."""

    files: ScenarioFiles
    """Where it was read from."""
    config: SumoConfig
    """The configuration's options, as SUMO read them."""
    routes: RouteScan
    """What its route and additional files define (vTypes, marked vehicles, car-following
    settings)."""
    overlay: dict | None
    """The overlay's JSON object, less the policy it may name (that is ``layout.policy``, a
    path of this machine); None: no zones, ads or hotspot."""
    layout: Scenario
    """Its network with the overlay's corridor, zones, ads and hotspot (an unbounded
    ``duration_s``: a run sets its own)."""

    @property
    def name(self) -> str:
        """The configuration's file name without its suffix."""
        return self.files.name

    def bundle(self) -> Bundle:
        """The configuration and every file it reads, as bytes, with their paths relative
        to the folder that holds them all."""
        config = self.config
        paths = [config.path, *(f for o in INPUT_OPTIONS for f in config.files(o))]
        for f in paths:
            if not f.is_file():
                raise FileNotFoundError(f"{config.path}: it names {f}, which does not exist")
        root = Path(os.path.commonpath([str(f.parent) for f in paths]))
        files = tuple(sorted((f.relative_to(root).as_posix(), f.read_bytes())
                             for f in dict.fromkeys(paths)))
        # the folders the configuration's own outputs go to (SUMO does not make them)
        outputs = {Path(f).parent for o, v in config.options.items() if o.endswith("-output")
                   for f in v.split(",") if f}
        folders = tuple(sorted(os.path.relpath(d, root) for d in outputs
                               if d.is_relative_to(root) and d != root))
        return Bundle(self.name, config.path.relative_to(root).as_posix(), files, self.overlay,
                      folders)


@dataclass(frozen=True)
class Bundle:
    """A scenario's files as bytes (see the module docstring)."""

    name: str
    """The configuration's name."""
    config: str
    """The configuration's path among ``files``."""
    files: tuple[tuple[str, bytes], ...]
    """(relative path, content) of the configuration and of every file it reads."""
    overlay: dict | None
    """The overlay's JSON object (None: no overlay)."""
    output_folders: tuple[str, ...] = ()
    """Folders (relative) the configuration writes its own outputs into."""

    def digest(self) -> str:
        """SHA-256 of every file's path and content and of the overlay."""
        h = hashlib.sha256(self.config.encode())
        for rel, data in self.files:
            h.update(rel.encode())
            h.update(hashlib.sha256(data).digest())
        h.update(json.dumps(self.overlay, sort_keys=True).encode())
        return h.hexdigest()

    def unpack(self, directory: str | Path, overlay: dict | None = None) -> ScenarioFiles:
        """Write the files into ``directory``, with ``overlay`` (default: the bundle's) as
        ``overlay.json``; returns them as ScenarioFiles."""
        d = Path(directory).resolve()
        for rel in self.output_folders:
            (d / rel).mkdir(parents=True, exist_ok=True)
        for rel, data in self.files:
            target = d / rel
            target.parent.mkdir(parents=True, exist_ok=True)
            target.write_bytes(data)
        overlay = self.overlay if overlay is None else overlay
        path = None
        if overlay is not None:
            path = d / ".atd3-overlay.json"
            path.write_text(json.dumps(overlay, indent=1))
        return ScenarioFiles(d / self.config, path)
