"""Scenario descriptions: a folder under ``networks/`` holding a built network and a
``scenario.json`` that names its routes, demand, vehicle types, hotspot, deceleration zones
and advertisement segments.

Positions of zones, ad segments and the hotspot are *chainage* along the scenario's main
line (m from the start of its first edge, see :mod:`atd3_sumo.sumo.scenario.geometry`), so a user
moves them by editing numbers, never XML. The demand (flows and vehicles placed at t = 0)
is written per run by :func:`write_demand`, because the learned share is a run parameter.
"""

from __future__ import annotations

import json
import math
from dataclasses import MISSING, dataclass, field, fields, replace
from pathlib import Path
from xml.sax.saxutils import quoteattr

# NETWORKS_DIR, the shipped scenarios, is found there and imported from here by much code
from atd3_sumo.shipped import NETWORKS_DIR

LEARNED_TYPE = "learned"
"""vType id of learned ATD3 drivers."""
SUMO_TYPE = "sumo"
"""vType id of drivers moved by SUMO's own car-following model."""
MIXED_TYPE = "mixed"
"""vTypeDistribution every flow and placed vehicle draws from (share = learned fraction)."""


class ScenarioError(ValueError):
    """A scenario file is missing, malformed or inconsistent."""


@dataclass(frozen=True)
class Hotspot:
    """A place where accidents concentrate (e.g. a merge)."""

    position_m: float
    """Chainage where the hotspot begins, m."""
    length_m: float
    """Extent downstream of ``position_m``, m."""
    kind: str = "merge"
    """What makes it dangerous (free text: 'merge', 'hard-braking point', ...)."""


@dataclass(frozen=True)
class DecelerationZone:
    """A stretch with a lower speed limit, obeyed by every vehicle (learned and SUMO)."""

    start_m: float
    """Chainage where the lower limit begins, m."""
    length_m: float
    """Length of the stretch, m."""
    speed_mps: float
    """The zone's speed limit, m/s."""
    approach_decel_mps2: float = 1.5
    """Deceleration vehicles plan upstream so that they enter at ``speed_mps``, m/s²
    (IDM's comfortable deceleration b)."""

    @property
    def end_m(self) -> float:
        """Chainage where the zone ends, m."""
        return self.start_m + self.length_m


@dataclass(frozen=True)
class AdSegment:
    """A roadside advertisement: drivers passing it glance away from the road.

    Defaults: Beijer, Smiley & Eizenman (2004), "Observed driver glance behavior at
    roadside advertising signs", Transportation Research Record 1899, 96-103 (25 drivers,
    Toronto expressway): glances lasted 0.57 s on average (SD 0.41 s); active signs drew
    more than 1.31 glances per driver per sign.
    """

    start_m: float
    """Chainage where the advertisement becomes visible, m."""
    length_m: float
    """Length of road over which it draws glances, m."""
    glances_per_passage: float = 1.31
    """Expected glances per driver passing the whole segment (active sign, Beijer 2004)."""
    glance_mean_s: float = 0.57
    """Mean glance duration, s (Beijer 2004)."""
    glance_sd_s: float = 0.41
    """Standard deviation of glance duration, s (Beijer 2004); lognormal distribution."""
    lane_index: int | None = None
    """Only drivers on this lane index see it (beside that lane); None: every lane."""

    @property
    def end_m(self) -> float:
        """Chainage where the segment ends, m."""
        return self.start_m + self.length_m


@dataclass(frozen=True)
class Flow:
    """A stream of vehicles inserted at the start of a route."""

    id: str
    """Flow id (vehicle ids are '<id>.<n>')."""
    route: str
    """Route id (a key of ``Scenario.routes``)."""
    vehs_per_hour: float
    """Insertion rate, vehicles per hour."""
    depart_lane: str = "best"
    """SUMO departLane ('random', 'best', a lane index...)."""
    depart_speed: str = "desired"
    """SUMO departSpeed ('desired', 'max', a number in m/s...)."""


@dataclass(frozen=True)
class PlacedVehicles:
    """Vehicles placed evenly along the start of a route at t = 0 (a ring, a benchmark)."""

    route: str
    """Route id (a key of ``Scenario.routes``)."""
    count: int
    """How many vehicles."""
    span_m: float
    """They are spread evenly over the first ``span_m`` metres of the route."""
    lanes: int = 1
    """Lanes used, from the rightmost; vehicles cycle through them."""
    depart_speed: str = "0"
    """SUMO departSpeed."""


@dataclass(frozen=True)
class Scenario:
    """A scenario as read from its ``scenario.json``; or the layout of a user's own .sumocfg
    (:mod:`atd3_sumo.sumo.scenario.overlay`: its network, corridor, zones, ads and hotspot, with the
    demand and vTypes left in the user's own files, so routes, vtypes and flows are empty)."""

    name: str
    """Short name, the folder's name."""
    directory: Path
    """Folder holding the scenario files."""
    description: str
    """What the scenario is for."""
    network: str
    """Built network file, relative to ``directory``."""
    mainline: tuple[str, ...]
    """Edges in driving order along which chainage is measured."""
    routes: dict
    """Route id -> {'edges': [...], 'repeat': n (optional)}."""
    vtypes: dict
    """'learned' and 'sumo' -> SUMO vType attributes (the learned type's car-following
    model drives a learned vehicle whenever the controller hands it to SUMO)."""
    flows: tuple[Flow, ...] = ()
    """Inserted streams."""
    initial_vehicles: tuple[PlacedVehicles, ...] = ()
    """Vehicles present at t = 0."""
    learned_share: float = 0.2
    """Default share of learned drivers among all vehicles."""
    duration_s: float = 300.0
    """Default simulated time, s."""
    hotspot: Hotspot | None = None
    """The accident hotspot, if any."""
    zones: tuple[DecelerationZone, ...] = ()
    """Deceleration zones."""
    ad_segments: tuple[AdSegment, ...] = ()
    """Advertisement segments."""
    replay: dict = field(default_factory=dict)
    """NGSIM replay scenarios only: {'episode_csv': path relative to ``directory``,
    'episode_index': k}."""
    demand_scale: float = 1.0
    """Factor on every flow's rate (1.2 = 20 % more vehicles per hour); placed vehicles
    are not scaled."""
    policy: str | None = None
    """The policy file its learned drivers default to (``--policy`` wins): relative to
    ``directory`` as a scenario.json gives it, absolute as read from an overlay (the shipped
    motorway names the NGSIM + OpenACC file); None: the shipped default."""

    def __post_init__(self):
        if not (isinstance(self.demand_scale, (int, float)) and self.demand_scale > 0
                and math.isfinite(self.demand_scale)):
            raise ScenarioError(f"scenario {self.name!r}: demand_scale {self.demand_scale!r} "
                                "must be a positive number")

    @property
    def net_path(self) -> Path:
        """Absolute path of the built network."""
        return self.directory / self.network

    @property
    def policy_path(self) -> Path | None:
        """Absolute path of :attr:`policy` (the file may be missing), or None."""
        return None if self.policy is None else (self.directory / self.policy).resolve()

    def with_zones(self, zones) -> Scenario:
        """The same scenario with other deceleration zones."""
        return replace(self, zones=tuple(zones))


def build_entry(cls, d: dict, where: str):
    """A dataclass from a JSON object, with errors naming ``where`` and the bad key."""
    if not isinstance(d, dict):
        raise ScenarioError(f"{where}: expected an object, got {d!r}")
    names = {f.name for f in fields(cls)}
    unknown = set(d) - names
    if unknown:
        raise ScenarioError(f"{where}: unknown keys {sorted(unknown)} (known: {sorted(names)})")
    missing = [f.name for f in fields(cls) if f.name not in d and f.default is MISSING
               and f.default_factory is MISSING]
    if missing:
        raise ScenarioError(f"{where}: missing key(s) {missing}")
    for f in fields(cls):  # annotations are strings (postponed evaluation)
        value = d.get(f.name)
        if f.type in ("float", "int") and f.name in d and (
                isinstance(value, bool) or not isinstance(value, (int, float))
                or not math.isfinite(value) or (f.type == "int" and not isinstance(value, int))):
            raise ScenarioError(f"{where}: {f.name} must be a finite "
                                f"{'integer' if f.type == 'int' else 'number'}, got {value!r}")
    try:
        return cls(**d)
    except TypeError as exc:
        raise ScenarioError(f"{where}: {exc}") from exc


def resolve_scenario_path(name_or_path: str | Path) -> Path:
    """A shipped scenario's name ('highway'), a scenario folder, or a scenario.json."""
    p = Path(name_or_path)
    candidates = [p / "scenario.json", p] if p.suffix != ".json" else [p]
    candidates.append(NETWORKS_DIR / str(name_or_path) / "scenario.json")
    for c in candidates:
        if c.is_file():
            return c.resolve()
    shipped = sorted(d.name for d in NETWORKS_DIR.iterdir() if (d / "scenario.json").is_file())
    raise ScenarioError(f"no scenario {str(name_or_path)!r}: not a scenario folder or "
                        f"scenario.json; shipped scenarios: {shipped}")


def read_json_object(path: Path, what: str) -> dict:
    """A JSON file whose top level is an object; ScenarioError naming ``what`` otherwise."""
    try:
        raw = json.loads(Path(path).read_text())
    except json.JSONDecodeError as exc:
        raise ScenarioError(f"{what} is not valid JSON: {exc}") from exc
    if not isinstance(raw, dict):
        raise ScenarioError(f"{what}: the top level must be an object")
    return raw


def load_scenario(name_or_path: str | Path) -> Scenario:
    """Read and check a scenario description; raises ScenarioError saying what is wrong."""
    path = resolve_scenario_path(name_or_path)
    raw = read_json_object(path, str(path))
    where = str(path)
    d = dict(raw)
    try:
        d["flows"] = tuple(build_entry(Flow, f, f"{where}: flows") for f in d.get("flows", []))
        d["initial_vehicles"] = tuple(build_entry(PlacedVehicles, v, f"{where}: initial_vehicles")
                                      for v in d.get("initial_vehicles", []))
        d["zones"] = tuple(build_entry(DecelerationZone, z, f"{where}: zones")
                           for z in d.get("zones", []))
        d["ad_segments"] = tuple(build_entry(AdSegment, a, f"{where}: ad_segments")
                                 for a in d.get("ad_segments", []))
        if d.get("hotspot") is not None:
            d["hotspot"] = build_entry(Hotspot, d["hotspot"], f"{where}: hotspot")
        d["mainline"] = tuple(d.get("mainline", ()))
    except AttributeError as exc:  # a list of non-objects
        raise ScenarioError(f"{where}: malformed entry ({exc})") from exc
    scenario = build_entry(Scenario, {**d, "directory": path.parent}, where)
    check_scenario(scenario)
    return scenario


def check_scenario(s: Scenario) -> None:
    """Consistency checks that do not need SUMO."""
    where = f"scenario {s.name!r} ({s.directory})"
    if not s.net_path.is_file():
        raise ScenarioError(f"{where}: network {s.net_path} is missing; build it with "
                            "`python networks/build.py`")
    if not s.mainline:
        raise ScenarioError(f"{where}: 'mainline' must list at least one edge")
    for key in ("routes", "vtypes"):
        if not isinstance(getattr(s, key), dict):
            raise ScenarioError(f"{where}: {key!r} must be an object")
    missing = {LEARNED_TYPE, SUMO_TYPE} - set(s.vtypes)
    if missing:
        raise ScenarioError(f"{where}: vtypes must define {sorted(missing)}")
    if not 0.0 <= s.learned_share <= 1.0:
        raise ScenarioError(f"{where}: learned_share {s.learned_share} is outside [0, 1]")
    check_policy(s.policy, where)
    for r, spec in s.routes.items():
        if not isinstance(spec, dict) or not spec.get("edges"):
            raise ScenarioError(f"{where}: route {r!r} needs a non-empty 'edges' list")
    for item in (*s.flows, *s.initial_vehicles):
        if item.route not in s.routes:
            raise ScenarioError(f"{where}: unknown route {item.route!r}; "
                                f"routes: {sorted(s.routes)}")
    if s.duration_s <= 0:
        raise ScenarioError(f"{where}: duration_s {s.duration_s} must be positive")
    for f in s.flows:
        if f.vehs_per_hour <= 0:
            raise ScenarioError(f"{where}: flow {f.id!r} needs a positive vehs_per_hour")
    for v in s.initial_vehicles:
        if v.count < 1 or v.lanes < 1 or v.span_m <= 0:
            raise ScenarioError(f"{where}: initial vehicles {v} need count and lanes >= 1 "
                                "and a positive span_m")
    check_layout_items(s, where)
    if not s.flows and not s.initial_vehicles and not s.replay:
        raise ScenarioError(f"{where}: no demand (flows, initial_vehicles or replay)")


def check_policy(policy, where: str) -> None:
    """A scenario's or an overlay's ``policy`` is a path, if given (whether the file exists
    is asked where it is used: ``--policy`` may stand in for a missing one)."""
    if policy is not None and (not isinstance(policy, str) or not policy):
        raise ScenarioError(f"{where}: policy must be a path (a string), got {policy!r}")


def check_layout_items(s: Scenario, where: str) -> None:
    """Zones, ad segments and the hotspot have sensible numbers (a scenario.json's or an
    overlay's)."""
    for z in s.zones:
        if z.start_m < 0 or z.length_m <= 0 or z.speed_mps <= 0 or z.approach_decel_mps2 <= 0:
            raise ScenarioError(f"{where}: zone {z} needs start_m >= 0 and positive length, "
                                "speed and decel")
    for a in s.ad_segments:
        if a.start_m < 0 or a.length_m <= 0 or a.glances_per_passage < 0 \
                or a.glance_mean_s <= 0 or a.glance_sd_s < 0:
            raise ScenarioError(f"{where}: ad segment {a} needs start_m >= 0, a positive "
                                "length and glance mean, and non-negative glance counts and sd")
    if s.hotspot is not None and (s.hotspot.position_m < 0 or s.hotspot.length_m < 0):
        raise ScenarioError(f"{where}: hotspot {s.hotspot} needs position_m and length_m >= 0")


def _attrs(d: dict) -> str:
    return " ".join(f"{k}={quoteattr(str(v))}" for k, v in d.items())


def write_demand(scenario: Scenario, share: float, path: Path, duration_s: float,
                 route_edge_lengths_m=None) -> Path:
    """Write vTypes, the learned/SUMO mix, routes and demand (flows scaled by the
    scenario's ``demand_scale``) to a SUMO route file.

    ``route_edge_lengths_m``: edge id -> length, needed to place ``initial_vehicles``.
    """
    if not 0.0 <= share <= 1.0:
        raise ValueError(f"learned share {share} is outside [0, 1]")
    scale = scenario.demand_scale
    lines = ['<?xml version="1.0" encoding="UTF-8"?>',
             f"<!-- written by atd3_sumo for scenario {scenario.name}, learned share {share}, "
             f"demand scale {scale!r} -->",
             "<routes>"]
    lines.append(f'    <vType id="{LEARNED_TYPE}" {_attrs(scenario.vtypes[LEARNED_TYPE])}/>')
    # SUMO drivers get a driverstate device where ads can distract them (awareness 1, so no
    # perception error, until a glance lowers it: atd3_sumo.sumo.control.distraction).
    device = '<param key="has.driverstate.device" value="true"/>' if scenario.ad_segments else ""
    sumo_attrs = _attrs(scenario.vtypes[SUMO_TYPE])
    lines.append(f'    <vType id="{SUMO_TYPE}" {sumo_attrs}>{device}</vType>')
    members = [(t, p) for t, p in ((LEARNED_TYPE, share), (SUMO_TYPE, 1.0 - share)) if p > 0]
    lines.append(f'    <vTypeDistribution id="{MIXED_TYPE}" '
                 f'vTypes="{" ".join(t for t, _ in members)}" '
                 f'probabilities="{" ".join(repr(p) for _, p in members)}"/>')
    for rid, spec in scenario.routes.items():
        extra = f' repeat="{int(spec["repeat"])}"' if spec.get("repeat") else ""
        lines.append(f'    <route id="{rid}" edges="{" ".join(spec["edges"])}"{extra}/>')
    for k, group in enumerate(scenario.initial_vehicles):
        lines += [f"    {v}" for v in _placed(group, k, scenario, route_edge_lengths_m)]
    for f in scenario.flows:
        rate = f.vehs_per_hour * scenario.demand_scale
        lines.append(f'    <flow id="{f.id}" type="{MIXED_TYPE}" route="{f.route}" begin="0" '
                     f'end="{duration_s}" vehsPerHour="{round(rate, 6)!r}" '
                     f'departLane="{f.depart_lane}" departSpeed="{f.depart_speed}"/>')
    lines.append("</routes>")
    path.write_text("\n".join(lines) + "\n")
    return path


def _placed(group: PlacedVehicles, k: int, scenario: Scenario, lengths) -> list[str]:
    """<vehicle> lines for vehicles spread over the start of a route, front bumpers."""
    if lengths is None:
        raise ValueError("placing initial vehicles needs the network's edge lengths")
    edges = scenario.routes[group.route]["edges"]
    rows = -(-group.count // group.lanes)  # vehicles per lane, rounded up
    spacing = group.span_m / rows
    out = []
    for i in range(group.count):
        lane, row = i % group.lanes, i // group.lanes
        pos, edge_index = spacing * (rows - row) - 0.5 * spacing, 0  # first vehicle furthest
        while pos > lengths[edges[edge_index]]:
            pos -= lengths[edges[edge_index]]
            edge_index += 1
            if edge_index >= len(edges):
                raise ScenarioError(f"initial vehicles of route {group.route!r}: span "
                                    f"{group.span_m} m is longer than the route")
        out.append(f'<vehicle id="init{k}.{i}" type="{MIXED_TYPE}" route="{group.route}" '
                   f'depart="0" departEdge="{edge_index}" departLane="{lane}" '
                   f'departPos="{pos:.3f}" departSpeed="{group.depart_speed}"/>')
    return out
