"""A user's own SUMO configuration (a ``.sumocfg``, or any file name SUMO reads with ``-c``),
read by SUMO itself, and what its route and additional files (plain or gzipped) define:
vTypes, vTypeDistributions, which vTypes vehicles use, and which vehicles, flows and vTypes
carry the ``has.atd3.device`` parameter.

Nothing is rewritten: the run loads the configuration itself (``sumo -c``) and adds only
the options atd3-sumo needs (its outputs, and a seed when one is asked for).
"""

from __future__ import annotations

import gzip
import math
import os
import subprocess
import tempfile
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path

from atd3_sumo.sumo.scenario.selection import DEVICE_PARAM

POLICY_STEP_HINT = ('set <step-length value="0.1"/> in the <time> section of {path} (SUMO\'s '
                    'default is 1 s)')
"""How to fix a configuration whose step length is not the policy's."""


FILE_OPTION_SUFFIXES = ("-file", "-files", "-output")
"""How SUMO's options that name files end."""
CONFIG_ROOTS = ("configuration", "sumoConfiguration")
"""Root elements of a SUMO configuration file."""


class SumoConfigError(ValueError):
    """A SUMO configuration or one of its files cannot be used as it is."""


def is_sumo_config(path: str | Path) -> bool:
    """Whether a command-line argument names a SUMO configuration (an existing file that is
    not a scenario.json), whatever its suffix."""
    p = Path(path)
    return p.is_file() and p.suffix != ".json"


@dataclass(frozen=True)
class SumoConfig:
    """The options a SUMO configuration file sets, as SUMO read them."""

    path: Path
    """The configuration file (absolute)."""
    options: dict = field(default_factory=dict)
    """Option name -> value (files named by absolute paths)."""

    @property
    def directory(self) -> Path:
        """Folder of the configuration: its relative paths start here."""
        return self.path.parent

    def files(self, option: str) -> list[Path]:
        """The files an option names (comma- or space-separated), absolute."""
        text = self.options.get(option, "")
        return [Path(p) for p in text.replace(",", " ").split()]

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
    """Read a SUMO configuration's options with SUMO's own reader (``sumo -c PATH
    --save-configuration``: any file name, SUMO's own parsing of every option); raises
    SumoConfigError (or FileNotFoundError) saying what is wrong."""
    from atd3_sumo.sumo.binaries import sumo_binary

    p = Path(path).resolve()
    if not p.is_file():
        raise FileNotFoundError(f"SUMO configuration {p} does not exist")
    try:
        root = ET.parse(p).getroot()
    except ET.ParseError as exc:
        raise SumoConfigError(f"{p} is not a SUMO configuration: not valid XML ({exc})") \
            from exc
    if root.tag not in CONFIG_ROOTS:
        raise SumoConfigError(f"{p} is not a SUMO configuration: its root element is "
                              f"<{root.tag}>, not <configuration>")
    with tempfile.TemporaryDirectory(prefix="atd3-cfg-") as tmp:
        saved = Path(tmp) / "saved.sumocfg"
        said = subprocess.run([sumo_binary("sumo"), "-c", str(p), "--save-configuration",
                               str(saved)], capture_output=True, text=True)
        if said.returncode != 0 or "Error" in said.stderr or not saved.is_file():
            raise SumoConfigError(f"SUMO cannot read the configuration {p}: "
                                  f"{said.stderr.strip() or said.stdout.strip()}")
        options = {}
        # SUMO writes file names relative to the saved copy: they are made absolute (SUMO
        # names its file options *-file, *-files, *-output)
        for el in ET.parse(saved).getroot().iter():
            value = el.get("value")
            if value is None:
                continue
            if el.tag.endswith(FILE_OPTION_SUFFIXES):
                value = ",".join(os.path.normpath(os.path.join(tmp, n))
                                 for n in value.replace(",", " ").split())
            options[el.tag] = value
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
    car_following: dict = field(default_factory=dict)
    """vType id -> (its carFollowModel or None: the simulation's default, its
    collisionMinGapFactor or None: the model's default), from the vType's attributes or
    its nested ``<carFollowing-MODEL>`` element."""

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
    car_following = {}
    for f in files:
        if not Path(f).is_file():
            raise FileNotFoundError(f"route or additional file {f} does not exist")
        stack: list[ET.Element] = []
        try:
            with _open_xml(f) as xml:
                for event, el in ET.iterparse(xml, events=("start", "end")):
                    if event == "start":
                        stack.append(el)
                        continue
                    stack.pop()
                    parent = stack[-1] if stack else None
                    if el.tag == "vType":
                        vtypes.add(el.get("id"))
                        car_following[el.get("id")] = _car_following(el, f)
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
                     frozenset(used), frozenset(marked), frozenset(marked_types),
                     car_following)


CAR_FOLLOWING_PREFIX = "carFollowing-"
"""Tag prefix of a vType's nested car-following element (``<carFollowing-IDM .../>``)."""


def _car_following(vtype: ET.Element, path) -> tuple[str | None, float | None]:
    """(carFollowModel, collisionMinGapFactor) a vType element sets, None where it sets
    none; a nested ``<carFollowing-MODEL>`` element names the model and may carry the
    factor too, as SUMO reads it."""
    model, factor = vtype.get("carFollowModel"), vtype.get("collisionMinGapFactor")
    for child in vtype:
        if child.tag.startswith(CAR_FOLLOWING_PREFIX):
            model = child.tag[len(CAR_FOLLOWING_PREFIX):]
            factor = child.get("collisionMinGapFactor", factor)
    if factor is None:
        return model, None
    try:
        return model, float(factor)
    except ValueError as exc:
        raise SumoConfigError(f"{path}: vType {vtype.get('id')!r} has collisionMinGapFactor "
                              f"{factor!r}, not a number") from exc


def _open_xml(path):
    """An XML file opened for reading, gzipped or not (SUMO reads both under any name)."""
    with open(path, "rb") as f:
        magic = f.read(2)
    return gzip.open(path) if magic == b"\x1f\x8b" else open(path, "rb")


def _marked(el) -> bool:
    """Whether an element carries <param key="has.atd3.device" value="true"/>."""
    return any(p.get("key") == DEVICE_PARAM and p.get("value", "").lower() == "true"
               for p in el.findall("param"))
