"""Following, merging and lane-change conflicts measured as the run goes, in memory that
does not grow with the run (``atd3-sumo run --ssm-engine following``).

SUMO's SSM device keeps the whole history of every encounter (every pair of vehicles
within its range, every step) until the encounter ends; in a long congested run pairs stay
close for minutes and that history is most of the run's memory (docs/sumo_speed.md,
"Memory"). This meter keeps, per pair of vehicles related this step, only what a conflict
record needs.

Every step each vehicle on the road is read (speed, lane, leader) and paired with the
vehicles it could run into, each pair a follower behind a leader with a bumper-to-bumper
gap within ``range_m``:

- *following*: the vehicle and its leader (libsumo's ``getLeader``, along its route across
  edges and junctions; gap = its distance + the follower's minGap).
- *lane_change*: a pair of them formed by a lane change: the vehicle that changed lane
  this step (same edge, another lane) and its new leader, or it and its new follower.
- *merging*: the same when the lane it left ends while another lane of its edge goes on (an
  acceleration lane: it had to change); and vehicles approaching the same lane from
  different lanes of a junction, within range of it: in order of their distance to that
  lane, each behind the one just ahead if that one comes from another lane. Their paths
  meet only at that lane, so their TTC and DRAC are those of both holding its start at
  once, or else of following on it (:func:`atd3_sumo.physics.merge_ttc_drac`).

SUMO's lane changes are instantaneous, so a lane change's conflicts are those with the
vehicles it lands between; neighbours on the target lane before it (libsumo's
``getNeighbors``) are not paired: a vehicle waiting at the end of an acceleration lane, or
blocked from changing, would have a projected TTC near 0 with every vehicle passing it.

TTC and DRAC of every other pair are those of a follower closing on its leader at constant
speeds (:func:`atd3_sumo.physics.following_ttc_drac`); a pair seen in several relations in one step
counts once, with its smallest TTC. An *encounter* is a run of consecutive steps in which a
pair is related; its type is the relation that opened it (a merge that ends with one
vehicle following the other stays a merging encounter). Along it: the minimum TTC, the
maximum DRAC, and Minderhoud & Bovy's (2001) time-exposed TTC (TET = the time with
TTC < TTC*, s) and time-integrated TTC (TIT = Σ (TTC* − TTC)·dt over those steps, s²),
with TTC* the TTC threshold. An encounter whose minimum TTC fell below the TTC threshold or
whose maximum DRAC rose above the DRAC threshold is a conflict, one row of
:data:`~atd3_sumo.sumo.outputs.ssm.SSM_CONFLICT_COLUMNS` (``begin_s``/``end_s``: the encounter,
as SUMO's device reports it; ``pet_s`` NaN).

What it does not see, unlike SUMO's device: crossing paths (no PET; a crossing vehicle that
SUMO gives as a leader counts as following), and a vehicle beyond the immediate leader.
An encounter ends the first step its pair is not related, so a pair whose relation lapses
for a step gives two records.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from atd3_sumo.physics import following_ttc_drac, merge_ttc_drac
from atd3_sumo.sumo.handle import traci_exception

FOLLOWING, MERGING, LANE_CHANGE = "following", "merging", "lane_change"
"""Encounter types (the ``encounter_type`` column)."""


@dataclass(frozen=True)
class _Lane:
    """What the meter needs of a lane (static)."""

    edge: str
    length_m: float
    ends: bool
    """The lane leads nowhere while another lane of its edge goes on (an acceleration lane:
    a vehicle on it must change lanes)."""


def _lane_info(lane_api, edge_api, lane_id: str) -> _Lane:
    """A lane's edge, length and whether it ends (libsumo's lane and edge domains)."""
    edge = lane_api.getEdgeID(lane_id)
    ends = not edge.startswith(":") and not lane_api.getLinks(lane_id) and any(
        lane_api.getLinks(f"{edge}_{i}") for i in range(edge_api.getLaneNumber(edge)))
    return _Lane(edge, lane_api.getLength(lane_id), ends)


def _merge_links(lane_api) -> tuple[dict[str, tuple[list[tuple[str, str, float]], int]],
                                   dict[str, str]]:
    """The links of the network into lanes that several lanes lead to (merges): incoming
    lane -> ([(target lane, internal lane, internal length m)], its number of links), and
    internal lane -> target lane."""
    links = {lid: lane_api.getLinks(lid) for lid in lane_api.getIDList()
             if not lid.startswith(":")}
    sources: dict[str, set[str]] = {}
    for lid, out in links.items():
        for link in out:
            sources.setdefault(link[0], set()).add(lid)
    merges = {t for t, s in sources.items() if len(s) > 1}
    incoming = {lid: ([(link[0], link[4], float(link[7])) for link in out if link[0] in merges],
                      len(out)) for lid, out in links.items()}
    incoming = {lid: m for lid, m in incoming.items() if m[0]}
    internal = {via: target for m, _ in incoming.values() for target, via, _ in m if via}
    return incoming, internal


def _merge_pairs(approaching: dict[str, list[tuple[float, str, str, float]]]
                 ) -> list[tuple[str, str, float, float, float, float]]:
    """(follower, leader, follower's distance m, leader's distance m, follower's length m,
    leader's length m) of vehicles approaching a merge. ``approaching``: target lane ->
    [(distance to it m, the way it comes, id, length m)]; per target lane, vehicles in
    order of distance, each behind the one just ahead if that one comes another way."""
    pairs = []
    for queue in approaching.values():
        queue.sort()
        for (d_l, way_l, lead, len_l), (d_f, way_f, fol, len_f) in zip(queue, queue[1:],
                                                                      strict=False):
            if way_l != way_f:
                pairs.append((fol, lead, d_f, d_l, len_f, len_l))
    return pairs


class FollowingConflicts:
    """The encounters and conflicts of one run, updated by :meth:`step`."""

    def __init__(self, range_m: float, ttc_threshold_s: float, drac_threshold_mps2: float,
                 sumo=None):
        if sumo is None:
            import libsumo as sumo
        self.sumo = sumo
        self._error = traci_exception(sumo)
        self.range_m = float(range_m)
        self.ttc_threshold_s = float(ttc_threshold_s)
        self.drac_threshold_mps2 = float(drac_threshold_mps2)
        self.dt_s = float(sumo.simulation.getDeltaT())
        self._lanes: dict[str, _Lane] = {}
        self._merge_in, self._merge_via = _merge_links(sumo.lane)
        # each vehicle on the road at the last step -> (its lane, minGap m, length m)
        self._vehicles: dict[str, tuple[str, float, float]] = {}
        # (a, b) sorted -> [type, begin_s, end_s, min TTC s, max DRAC m/s², TET s, TIT s²]
        self._open: dict[tuple[str, str], list] = {}
        self._conflicts: list[tuple] = []

    @property
    def open_encounters(self) -> int:
        """Encounters under way (pairs related at the last step)."""
        return len(self._open)

    @property
    def vehicles_kept(self) -> int:
        """Vehicles the meter keeps anything of (those on the road at the last step)."""
        return len(self._vehicles)

    def _lane(self, lane_id: str) -> _Lane:
        info = self._lanes.get(lane_id)
        if info is None:
            info = self._lanes[lane_id] = _lane_info(self.sumo.lane, self.sumo.edge, lane_id)
        return info

    def _relations(self) -> tuple[list[tuple[str, str, float, str]], list[tuple],
                                  dict[str, float]]:
        """This step's pairs (follower, leader, bumper gap m, type) within range, the pairs
        approaching a merge (see :func:`_merge_pairs`), and every vehicle's speed, m/s."""
        vehicle, error = self.sumo.vehicle, self._error
        before, now = self._vehicles, {}
        speed: dict[str, float] = {}
        changed: dict[str, str] = {}  # vehicle that changed lane this step -> its type
        seen: list[tuple[str, str, float]] = []  # (follower, leader, SUMO's distance m)
        approaching: dict[str, list[tuple[float, str, str, float]]] = {}
        # bound once: this loop runs for every vehicle at every step
        get_speed, get_lane, get_leader = vehicle.getSpeed, vehicle.getLaneID, vehicle.getLeader
        range_m = self.range_m
        for vid in vehicle.getIDList():
            try:
                speed[vid] = get_speed(vid)
                lane = get_lane(vid)
                info = self._lane(lane)
                prev = before.get(vid)
                if prev is None:
                    now[vid] = (lane, vehicle.getMinGap(vid), vehicle.getLength(vid))
                else:
                    now[vid] = (lane, *prev[1:])
                    if prev[0] != lane and self._lane(prev[0]).edge == info.edge:
                        changed[vid] = MERGING if self._lane(prev[0]).ends else LANE_CHANGE
                lead = get_leader(vid, range_m)
                if lead and lead[0]:
                    seen.append((vid, lead[0], lead[1]))
                self._approach(vid, lane, info, now[vid][2], approaching)
            except error:  # removed since getIDList: nothing of it this step
                speed.pop(vid, None)
                now.pop(vid, None)
        self._vehicles = now  # nothing kept of vehicles gone
        # gap = SUMO's distance + the follower's minGap; a pair formed by a lane change
        pairs = [(f, lead, d + now[f][1], changed.get(f) or changed.get(lead) or FOLLOWING)
                 for f, lead, d in seen if f in speed and lead in speed]
        merges = [m for m in _merge_pairs(approaching) if m[0] in speed and m[1] in speed]
        return [p for p in pairs if p[2] <= self.range_m], merges, speed

    def _approach(self, vid: str, lane: str, info: _Lane, length_m: float,
                  approaching: dict[str, list[tuple[float, str, str, float]]]) -> None:
        """A vehicle within range of a merge joins its queue (see :func:`_merge_pairs`); the
        way it comes: the junction's internal lane it takes (its incoming lane without
        internal lanes)."""
        target = self._merge_via.get(lane)
        if target is not None:  # inside the junction
            way, d = lane, info.length_m - self.sumo.vehicle.getLanePosition(vid)
        else:
            links, n_links = self._merge_in.get(lane, ((), 0))
            if not links:
                return
            d = info.length_m - self.sumo.vehicle.getLanePosition(vid)
            if d > self.range_m:
                return
            if n_links > 1:  # which link it takes
                taken = {(link[0], link[4]) for link in self.sumo.vehicle.getNextLinks(vid)[:1]}
                links = [m for m in links if (m[0], m[1]) in taken]
                if not links:
                    return
            target, via, via_m = links[0]
            way, d = via or lane, d + via_m
        approaching.setdefault(target, []).append((d, way, vid, length_m))

    def step(self, time_s: float) -> None:
        """Read every vehicle for the state at ``time_s`` and extend the encounters."""
        pairs, merges, speed = self._relations()
        ttc, drac = following_ttc_drac(np.asarray([p[2] for p in pairs], dtype=float),
                                       [speed[p[0]] for p in pairs],
                                       [speed[p[1]] for p in pairs])
        if merges:  # where both paths meet, from the merge point on
            m = np.asarray([x[2:] for x in merges], dtype=float)
            m_ttc, m_drac = merge_ttc_drac(m[:, 0], m[:, 1], m[:, 2], m[:, 3],
                                           [speed[x[0]] for x in merges],
                                           [speed[x[1]] for x in merges])
            pairs = pairs + [(f, lead, math.nan, MERGING) for f, lead, *_ in merges]
            ttc, drac = np.concatenate([ttc, m_ttc]), np.concatenate([drac, m_drac])
        # one sample per pair: its smallest TTC (with its type), its largest DRAC
        now: dict[tuple[str, str], list] = {}
        for (f, lead, _, kind), t, d in zip(pairs, ttc.tolist(), drac.tolist(), strict=True):
            if f == lead:
                continue
            key = (f, lead) if f < lead else (lead, f)
            sample = now.get(key)
            if sample is None:
                now[key] = [t, d, kind]
            else:
                if t < sample[0]:
                    sample[0], sample[2] = t, kind
                sample[1] = max(sample[1], d)
        opened, still = self._open, {}
        thr, dt = self.ttc_threshold_s, self.dt_s
        for key, (t, d, kind) in now.items():
            e = opened.pop(key, None)
            if e is None:
                e = [kind, time_s, time_s, t, d, 0.0, 0.0]
            else:
                e[2], e[3], e[4] = time_s, min(e[3], t), max(e[4], d)
            if t < thr:  # Minderhoud & Bovy: exposed this step, by TTC* − TTC
                e[5] += dt
                e[6] += (thr - t) * dt
            still[key] = e
        for key, e in opened.items():  # not related any more
            self._finish(key, e)
        self._open = still

    def _finish(self, key: tuple[str, str], e: list) -> None:
        kind, begin, end, ttc, drac, tet, tit = e
        # either threshold crossed means the pair was closing: TTC finite and DRAC > 0
        if ttc < self.ttc_threshold_s or drac > self.drac_threshold_mps2:
            self._conflicts.append((begin, end, *key, ttc, drac, math.nan, tet, tit, kind))

    def close(self):
        """End every open encounter and return the conflicts (a DataFrame of
        :data:`~atd3_sumo.sumo.outputs.ssm.SSM_CONFLICT_COLUMNS`, in order of their end)."""
        import pandas as pd

        from atd3_sumo.sumo.outputs.ssm import SSM_CONFLICT_COLUMNS

        for key, e in self._open.items():
            self._finish(key, e)
        self._open = {}
        return pd.DataFrame(self._conflicts, columns=SSM_CONFLICT_COLUMNS)
