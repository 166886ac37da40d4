"""A user's own SUMO configuration (``.sumocfg``), read as SUMO reads it, and what its route
and additional files define: vTypes, vTypeDistributions, which vTypes vehicles use, and
which vehicles, flows and vTypes carry the ``has.atd3.device`` parameter.

Nothing is rewritten: the run loads the configuration itself (``sumo -c``) and adds only
the options atd3-sumo needs (its outputs, and a seed when one is asked for).
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path

from atd3_sumo.sumo.selection import DEVICE_PARAM

POLICY_STEP_HINT = ('set <step-length value="0.1"/> in the <time> section of {path} (SUMO\'s '
                    'default is 1 s)')
"""How to fix a configuration whose step length is not the policy's."""


class SumoConfigError(ValueError):
    """A SUMO configuration or one of its files cannot be used as it is."""


@dataclass(frozen=True)
class SumoConfig:
    """The options of a .sumocfg file, as written in it."""

    path: Path
    """The configuration file (absolute)."""
    options: dict = field(default_factory=dict)
    """Option name -> value, as written (relative paths are relative to the file)."""

    @property
    def directory(self) -> Path:
        """Folder of the configuration: its relative paths start here."""
        return self.path.parent

    def files(self, option: str) -> list[Path]:
        """The files an option names (comma- or space-separated), absolute."""
        text = self.options.get(option, "")
        return [(self.directory / p).resolve() for p in text.replace(",", " ").split()]

    def number(self, option: str, default: float) -> float:
        """A numeric option (SUMO also accepts times as 'HH:MM:SS'; not here)."""
        text = self.options.get(option)
        if text is None:
            return default
        try:
            return float(text)
        except ValueError as exc:
            raise SumoConfigError(f"{self.path}: option {option} = {text!r} is not a number "
                                  "of seconds") from exc

    @property
    def step_length_s(self) -> float:
        """The simulation step, s (SUMO's default is 1 s)."""
        return self.number("step-length", 1.0)

    @property
    def begin_s(self) -> float:
        """Begin of the simulation, s."""
        return self.number("begin", 0.0)

    @property
    def end_s(self) -> float | None:
        """End of the simulation, s; None: until every vehicle has left."""
        end = self.number("end", -1.0)
        return None if end < 0 else end

    def check_step_length(self, dt_s: float) -> None:
        """A step length other than the policy's is an error that says how to set it."""
        if not math.isclose(self.step_length_s, dt_s, rel_tol=0, abs_tol=1e-9):
            raise SumoConfigError(
                f"{self.path}: step length {self.step_length_s:g} s, but the policy decides "
                f"every {dt_s:g} s: " + POLICY_STEP_HINT.format(path=self.path.name))


def read_sumocfg(path: str | Path) -> SumoConfig:
    """Read a .sumocfg's options; raises SumoConfigError (or FileNotFoundError) saying what
    is wrong. Options are elements with a ``value`` attribute, in any section."""
    p = Path(path).resolve()
    if not p.is_file():
        raise FileNotFoundError(f"SUMO configuration {p} does not exist")
    try:
        root = ET.parse(p).getroot()
    except ET.ParseError as exc:
        raise SumoConfigError(f"{p} is not valid XML: {exc}") from exc
    if root.tag != "configuration":
        raise SumoConfigError(f"{p}: the root element is <{root.tag}>, not <configuration> "
                              "(a .sumocfg file)")
    options = {el.tag: el.get("value") for el in root.iter() if el.get("value") is not None}
    if "net-file" not in options:
        raise SumoConfigError(f"{p}: no <net-file> in its <input> section")
    return SumoConfig(p, options)


@dataclass(frozen=True)
class RouteScan:
    """What a configuration's route and additional files define about vehicle types."""

    vtypes: frozenset
    """vType ids defined (inside distributions too)."""
    distributions: dict
    """vTypeDistribution id -> its member vType ids."""
    used_types: frozenset
    """Type ids named by vehicles, flows and trips (DEFAULT_VEHTYPE where none is given)."""
    device_ids: frozenset
    """Vehicle and flow ids that carry has.atd3.device = true."""
    device_vtypes: frozenset
    """vType ids that carry has.atd3.device = true."""

    def used_vtypes(self) -> frozenset:
        """vType ids that some vehicle can get: named directly, or through a distribution."""
        out = set()
        for t in self.used_types:
            out |= set(self.distributions.get(t, (t,)))
        return frozenset(out)

    def check_selected(self, vtypes, where: str) -> None:
        """Every selected vType exists and some vehicle uses it."""
        for t in vtypes:
            if t in self.distributions:
                raise SumoConfigError(f"{where}: {t!r} is a vTypeDistribution: name its member "
                                      f"vTypes ({', '.join(self.distributions[t])})")
            if t not in self.vtypes and t != "DEFAULT_VEHTYPE":
                raise SumoConfigError(f"{where}: vType {t!r} is not defined in its route or "
                                      f"additional files (defined: {sorted(self.vtypes)})")
            if t not in self.used_vtypes():
                raise SumoConfigError(f"{where}: no vehicle, flow or trip uses vType {t!r}, "
                                      "directly or through a vTypeDistribution")


VEHICLE_TAGS = ("vehicle", "flow", "trip")


def scan_routes(files) -> RouteScan:
    """Scan route / additional files (streamed: large route files stay cheap)."""
    vtypes, dists, used, marked, marked_types = set(), {}, set(), set(), set()
    for f in files:
        if not Path(f).is_file():
            raise FileNotFoundError(f"route or additional file {f} does not exist")
        stack: list[ET.Element] = []
        try:
            for event, el in ET.iterparse(str(f), events=("start", "end")):
                if event == "start":
                    stack.append(el)
                    continue
                stack.pop()
                parent = stack[-1] if stack else None
                if el.tag == "vType":
                    vtypes.add(el.get("id"))
                    if _marked(el):
                        marked_types.add(el.get("id"))
                    if parent is not None and parent.tag == "vTypeDistribution":
                        dists.setdefault(parent.get("id"), []).append(el.get("id"))
                elif el.tag == "vTypeDistribution":
                    members = (el.get("vTypes") or "").split()
                    dists.setdefault(el.get("id"), []).extend(members)
                elif el.tag in VEHICLE_TAGS:
                    used.add(el.get("type", "DEFAULT_VEHTYPE"))
                    if _marked(el):
                        marked.add(el.get("id"))
                    if parent is not None:
                        parent.remove(el)  # keeps memory flat over long route files
        except ET.ParseError as exc:
            raise SumoConfigError(f"{f} is not valid XML: {exc}") from exc
    return RouteScan(frozenset(vtypes), {k: tuple(v) for k, v in dists.items()},
                     frozenset(used), frozenset(marked), frozenset(marked_types))


def _marked(el) -> bool:
    """Whether an element carries <param key="has.atd3.device" value="true"/>."""
    return any(p.get("key") == DEVICE_PARAM and p.get("value", "").lower() == "true"
               for p in el.findall("param"))
