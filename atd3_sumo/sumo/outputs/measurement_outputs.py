"""SUMO's own measurements of a run, as tables: the detectors a study places along its
corridor, and readers of SUMO's outputs.

- :func:`detector_file`: an additional file with an induction loop (E1) on every lane at a
  line (throughput) and one multi-entry-exit detector (E3) over a section (travel time,
  time loss), both aggregated every ``period_s``, and edge data over the measurement
  window (the distance driven on every edge: vehicle-km);
- :func:`read_e1`, :func:`read_e3`, :func:`read_edgedata`: their outputs;
- :func:`edge_selection`: the edges of a stretch of the corridor, for SUMO's
  ``--fcd-output.filter-edges.input-file`` (FCD of the hotspot only: the full FCD of a long
  run costs SUMO more time to write than the simulation itself);
- :func:`read_tripinfo`: SUMO's tripinfo output, one row per vehicle (``timeLoss`` and
  ``departDelay`` make a trip's delay, the insertion backlog included);
- :func:`read_summary`: SUMO's summary output, one row per period: vehicles running and
  waiting to be inserted.

Every reader streams its XML (:func:`xml.etree.ElementTree.iterparse`), so a long run's
outputs are never held as a tree.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from pathlib import Path
from xml.sax.saxutils import quoteattr

import pandas as pd

E1_FILE = "e1.xml"
"""Induction-loop output, beside the detector file."""
E3_FILE = "e3.xml"
"""Entry-exit detector output, beside the detector file."""
EDGE_FILE = "edgedata.xml"
"""Edge data output, beside the detector file."""


def lanes_at(corridor, net, x_m: float) -> list[tuple[str, float]]:
    """(lane, position) of every lane of the corridor edge at chainage ``x_m``; a point on a
    junction's internal edge moves to the start of the next edge (detectors sit on normal
    lanes)."""
    edges = sorted(corridor.edge_start_m.items(), key=lambda kv: kv[1])
    normal = [(e, s) for e, s in edges if not e.startswith(":")]
    if not normal:
        raise ValueError("the corridor has no edge")
    for edge, start in normal:
        length = corridor.edge_length_m[edge]
        if start - 1e-6 <= x_m <= start + length + 1e-6:
            return [(lane.getID(), min(max(x_m - start, 0.0), lane.getLength() - 0.1))
                    for lane in net.getEdge(edge).getLanes()]
        if x_m < start:  # inside the junction before this edge
            return [(lane.getID(), 0.1) for lane in net.getEdge(edge).getLanes()]
    raise ValueError(f"chainage {x_m:g} m lies beyond the corridor's end")


def edge_selection(path: Path, corridor, start_m: float, end_m: float) -> Path:
    """Write the corridor's edges (junction-internal ones too) that overlap
    [``start_m``, ``end_m``] as a SUMO selection file (``edge:ID`` lines)."""
    edges = [e for e, s in corridor.edge_start_m.items()
             if s < end_m and s + corridor.edge_length_m.get(e, 0.0) > start_m]
    if not edges:
        raise ValueError(f"no corridor edge overlaps {start_m:g}-{end_m:g} m")
    path.write_text("".join(f"edge:{e}\n" for e in edges))
    return path


def detector_file(path: Path, corridor, net, section_start_m: float, line_m: float,
                  period_s: float, window_s: tuple[float, float]) -> Path:
    """Write the detectors (E1 at ``line_m`` on every lane, E3 from ``section_start_m`` to
    ``line_m``, every ``period_s``; edge data over ``window_s`` = (begin, end), s) into
    ``path``; their outputs go beside it."""
    if not period_s > 0:
        raise ValueError(f"detector period {period_s} s must be positive")
    begin, end = window_s
    line = lanes_at(corridor, net, line_m)
    entry = lanes_at(corridor, net, section_start_m)
    out = path.parent
    rows = ["<additional>"]
    rows += [f'    <inductionLoop id={quoteattr(f"atd3_line_{lane}")} lane={quoteattr(lane)} '
             f'pos="{pos:.3f}" period="{period_s:g}" '
             f'file={quoteattr(str(out / E1_FILE))}/>' for lane, pos in line]
    # openEntry: vehicles that join inside the section (an on-ramp) leave without having
    # entered, which is expected, not an error
    rows.append(f'    <entryExitDetector id="atd3_section" period="{period_s:g}" '
                f'file={quoteattr(str(out / E3_FILE))} openEntry="true">')
    rows += [f'        <detEntry lane={quoteattr(lane)} pos="{pos:.3f}"/>' for lane, pos in entry]
    rows += [f'        <detExit lane={quoteattr(lane)} pos="{pos:.3f}"/>' for lane, pos in line]
    rows.append("    </entryExitDetector>")
    rows.append(f'    <edgeData id="atd3_edges" file={quoteattr(str(out / EDGE_FILE))} '
                f'begin="{begin:g}" end="{end:g}" withInternal="true" excludeEmpty="true"/>')
    rows.append("</additional>")
    path.write_text("\n".join(rows) + "\n")
    return path


def _rows(path: Path, tag: str, fields: dict) -> pd.DataFrame:
    """One row per ``tag`` element: column -> (attribute, type), missing values NaN."""
    out = {c: [] for c in fields}
    for _, el in ET.iterparse(str(path)):
        if el.tag == tag:
            for col, (attr, kind) in fields.items():
                v = el.get(attr)
                out[col].append(kind(v) if v not in (None, "") else
                                (math.nan if kind is float else ""))
        el.clear()
    return pd.DataFrame(out)


def read_e1(path: Path) -> pd.DataFrame:
    """Induction loops: begin_s, end_s, detector, vehicles (that passed the loop)."""
    return _rows(path, "interval", {"begin_s": ("begin", float), "end_s": ("end", float),
                                    "detector": ("id", str),
                                    "vehicles": ("nVehContrib", float)})


def read_e3(path: Path) -> pd.DataFrame:
    """The section detector: begin_s, end_s, vehicles (that left the section),
    mean_travel_time_s, mean_time_loss_s (NaN where none left)."""
    e3 = _rows(path, "interval", {"begin_s": ("begin", float), "end_s": ("end", float),
                                  "vehicles": ("vehicleSum", float),
                                  "mean_travel_time_s": ("meanTravelTime", float),
                                  "mean_time_loss_s": ("meanTimeLoss", float)})
    none = e3["vehicles"] <= 0  # SUMO writes -1 for a mean over no vehicle
    e3.loc[none, ["mean_travel_time_s", "mean_time_loss_s"]] = math.nan
    return e3


def read_edgedata(path: Path) -> pd.DataFrame:
    """Edge data: edge, sampled_s (vehicle-seconds on it), speed_mps (their mean speed:
    distance / sampled seconds), so distance = speed × sampled seconds."""
    return _rows(path, "edge", {"edge": ("id", str), "sampled_s": ("sampledSeconds", float),
                                "speed_mps": ("speed", float)})


def read_tripinfo(path: Path) -> pd.DataFrame:
    """One row per vehicle: vehicle, vtype, depart_s, depart_delay_s, arrival_s (NaN while
    still driving: written with ``--tripinfo-output.write-unfinished``), time_loss_s,
    route_length_m."""
    trips = _rows(path, "tripinfo", {
        "vehicle": ("id", str), "vtype": ("vType", str), "depart_s": ("depart", float),
        "depart_delay_s": ("departDelay", float), "arrival_s": ("arrival", float),
        "time_loss_s": ("timeLoss", float), "route_length_m": ("routeLength", float)})
    trips.loc[trips["arrival_s"] < 0, "arrival_s"] = math.nan
    return trips


def read_summary(path: Path) -> pd.DataFrame:
    """SUMO's summary output: time_s, running (vehicles on the road), waiting (vehicles due
    but not yet inserted), mean_speed_mps."""
    return _rows(path, "step", {"time_s": ("time", float), "running": ("running", float),
                                "waiting": ("waiting", float),
                                "mean_speed_mps": ("meanSpeed", float)})
