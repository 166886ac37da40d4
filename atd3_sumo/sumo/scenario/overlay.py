"""An overlay: deceleration zones, advertisement segments and a hotspot laid over a user's
own SUMO network, positioned as SUMO users position things: an edge (or a lane) and a
position on it, m from its start. An ad segment placed by lane is seen from that lane
only (its lane index, along the whole stretch); one placed by edge from every lane.

    {"corridor": ["in", "merge", "out"],
     "hotspot": {"edge": "merge", "pos_m": 0, "length_m": 250, "kind": "merge"},
     "zones": [{"edge": "in", "pos_m": 400, "length_m": 300, "speed_mps": 13.9}],
     "ad_segments": [{"lane": "in_0", "pos_m": 100, "length_m": 200}]}

``corridor`` lists the edges in driving order along which the overlay's items lie (it may
be left out when they all lie on one edge); an item's stretch may run on from its edge
into the next ones. The other keys of each item are those of the shipped scenarios'
``scenario.json`` (:mod:`atd3_sumo.sumo.scenario.description`). Internally the items are placed by
chainage along the corridor (:mod:`atd3_sumo.sumo.scenario.geometry`), as in the shipped scenarios;
vehicles off the corridor are outside every zone and ad segment. ``policy`` (optional) names
the policy file that drives its learned vehicles unless ``--policy`` says otherwise, relative
to the overlay's folder (the shipped motorway's names the NGSIM + OpenACC file).

SUMO's own zone elements need no overlay: a variableSpeedSign or a lane speed in the user's
additional files binds learned drivers as it binds SUMO's (the controller reads every lane's
legal speed at every step).
"""

from __future__ import annotations

from dataclasses import asdict, replace
from pathlib import Path

from atd3_sumo.sumo.scenario.description import (
    AdSegment,
    DecelerationZone,
    Hotspot,
    Scenario,
    ScenarioError,
    build_entry,
    check_layout_items,
    check_policy,
    read_json_object,
)
from atd3_sumo.sumo.scenario.geometry import Corridor, check_chainages, read_net

OVERLAY_KEYS = ("corridor", "hotspot", "zones", "ad_segments", "policy")
_PLACED = {"zones": (DecelerationZone, "start_m"), "ad_segments": (AdSegment, "start_m"),
           "hotspot": (Hotspot, "position_m")}


def bare_scenario(name: str, net_path: Path, duration_s: float, description: str) -> Scenario:
    """The scenario of a user's configuration before any overlay: its network, no corridor,
    no zones, ads or hotspot (demand and vTypes stay in the user's own files)."""
    net_path = Path(net_path).resolve()
    return Scenario(name=name, directory=net_path.parent, description=description,
                    network=net_path.name, mainline=(), routes={}, vtypes={},
                    duration_s=duration_s)


def read_overlay(path: str | Path) -> dict:
    """An overlay file's JSON object, its keys checked; raises FileNotFoundError or
    ScenarioError saying what is wrong."""
    p = Path(path)
    if not p.is_file():
        raise FileNotFoundError(f"overlay {p} does not exist")
    raw = read_json_object(p, f"overlay {p}")
    unknown = set(raw) - set(OVERLAY_KEYS)
    if unknown:
        raise ScenarioError(f"overlay {p}: unknown keys {sorted(unknown)} (known: "
                            f"{list(OVERLAY_KEYS)})")
    check_policy(raw.get("policy"), f"overlay {p}")
    return raw


def named_policy(path: str | Path, raw: dict) -> Path | None:
    """The policy file the overlay at ``path`` (``raw``: its JSON object) names, resolved
    against the overlay's folder (the file may be missing); None where it names none."""
    named = raw.get("policy")
    return None if named is None else (Path(path).parent / named).resolve()


def apply_overlay(scenario: Scenario, raw: dict, where: str) -> Scenario:
    """``scenario`` with an overlay's corridor, zones, ad segments and hotspot (``raw``: the
    overlay's JSON object, :func:`read_overlay`; ``where`` names it in errors); raises
    ScenarioError naming the item whose edge, lane or position is off the network."""
    net = read_net(scenario.net_path)
    # (key, where, item, edge): every item named once, its edge found once
    items = [(key, f"{where}: {key}[{k}]", item)
             for key in ("zones", "ad_segments")
             for k, item in enumerate(_list(raw.get(key, []), f"{where}: {key}"))]
    if raw.get("hotspot") is not None:
        items.append(("hotspot", f"{where}: hotspot", raw["hotspot"]))
    items = [(key, w, item, _edge_of(item, net, w)) for key, w, item in items]
    corridor_edges = raw.get("corridor")
    if corridor_edges is None:
        found = sorted({edge for *_, edge in items})
        if len(found) > 1:
            raise ScenarioError(f"{where}: its items lie on edges {found}: list them in "
                                "driving order as 'corridor'")
        corridor_edges = found
    corridor_edges = tuple(_list(corridor_edges, f"{where}: corridor"))
    laid = replace(scenario, mainline=corridor_edges)
    corridor = Corridor.of(laid)
    placed = {"zones": [], "ad_segments": [], "hotspot": None}
    for key, w, item, edge in items:
        if edge not in corridor.edge_start_m:
            raise ScenarioError(f"{w}: edge {edge!r} is not on the corridor {list(corridor_edges)}")
        pos = item.get("pos_m")
        length = corridor.edge_length_m[edge]
        if isinstance(pos, bool) or not isinstance(pos, (int, float)) or not 0 <= pos <= length:
            raise ScenarioError(f"{w}: pos_m {pos!r} is off edge {edge!r} (length {length:.1f} m)")
        cls, at = _PLACED[key]
        fields = {k: v for k, v in item.items() if k not in ("edge", "lane", "pos_m")}
        if key == "ad_segments" and "lane" in item:  # beside that lane only
            fields["lane_index"] = net.getLane(str(item["lane"])).getIndex()
        entry = build_entry(cls, {**fields, at: corridor.edge_start_m[edge] + pos}, w)
        if key == "hotspot":
            placed["hotspot"] = entry
        else:
            placed[key].append(entry)
    laid = replace(laid, zones=tuple(placed["zones"]), ad_segments=tuple(placed["ad_segments"]),
                   hotspot=placed["hotspot"])
    check_layout_items(laid, where)
    check_chainages(laid, corridor.total_m)
    return laid


def _list(value, where: str) -> list:
    if not isinstance(value, list):
        raise ScenarioError(f"{where} must be a list, got {value!r}")
    return value


def _edge_of(item, net, where: str) -> str:
    """The edge an item names directly, or through one of its lanes."""
    if not isinstance(item, dict):
        raise ScenarioError(f"{where}: expected an object, got {item!r}")
    if ("edge" in item) == ("lane" in item):
        raise ScenarioError(f"{where}: give its place as 'edge' or 'lane' (one of them), "
                            "with 'pos_m'")
    if "lane" in item:
        try:
            return net.getLane(str(item["lane"])).getEdge().getID()
        except (KeyError, ValueError, IndexError) as exc:
            raise ScenarioError(f"{where}: lane {item['lane']!r} is not in the network") from exc
    if not net.hasEdge(str(item["edge"])):
        raise ScenarioError(f"{where}: edge {item['edge']!r} is not in the network")
    return str(item["edge"])


def overlay_of(scenario: Scenario, corridor: Corridor) -> dict:
    """A shipped scenario's corridor, zones, ad segments and hotspot as an overlay (the
    inverse of :func:`apply_overlay`): each chainage becomes the corridor edge it lies on
    and the position on it."""
    order = sorted(corridor.edge_start_m.items(), key=lambda kv: kv[1])

    def place(x_m: float) -> dict:
        edge, start = next((e, s) for e, s in reversed(order) if s <= x_m)
        return {"edge": edge, "pos_m": round(x_m - start, 6)}  # mm and finer: exact enough

    def items(entries, at: str) -> list:
        out = []
        for entry in entries:
            d = {k: v for k, v in asdict(entry).items() if k != at}
            where = place(getattr(entry, at))
            if d.pop("lane_index", None) is not None:
                where = {"lane": f"{where.pop('edge')}_{entry.lane_index}", **where}
            out.append({**where, **d})
        return out

    h = scenario.hotspot
    return {"corridor": list(scenario.mainline),
            "hotspot": None if h is None else items([h], "position_m")[0],
            "zones": items(scenario.zones, "start_m"),
            "ad_segments": items(scenario.ad_segments, "start_m")}
