"""Car-following conflicts measured from leader pairs as the run goes, in memory that does
not grow with the run (``atd3-sumo run --ssm-engine following``).

SUMO's SSM device keeps the whole history of every encounter (every pair of vehicles
within its range, every step) until the encounter ends; in a long congested run pairs stay
close for minutes and that history is most of the run's memory (README, "Memory"). This
meter keeps, per follower, only what a conflict record needs.

Every step, every vehicle on the road is read: its leader within ``range_m`` (libsumo's
``getLeader``, which looks along the route across edges and junctions; gap bumper to bumper
= its distance + the follower's minGap), its speed and the leader's. An *encounter* is a
run of consecutive steps in which one vehicle follows the same leader within range. Along
it TTC and DRAC are taken at every step (:func:`atd3_sumo.physics.following_ttc_drac`); an
encounter whose minimum TTC fell below the TTC threshold or whose maximum DRAC rose above
the DRAC threshold is a conflict, one row of
:data:`~atd3_sumo.sumo.ssm.SSM_CONFLICT_COLUMNS` (``begin_s``/``end_s``: the encounter,
as SUMO's device reports it; ``pet_s`` NaN).

What it does not see, unlike SUMO's device: vehicles on crossing or merging paths before
one is the other's leader (so no PET), and a leader hidden by a vehicle in between. An
encounter ends the step its follower has another leader (or none), so a one-step change of
leader (a lane change under way) splits a pair's encounter into two records.
"""

from __future__ import annotations

import math

import numpy as np

from atd3_sumo.physics import following_ttc_drac


class FollowingConflicts:
    """The encounters and conflicts of one run, updated by :meth:`step`."""

    def __init__(self, range_m: float, ttc_threshold_s: float, drac_threshold_mps2: float,
                 sumo=None):
        if sumo is None:
            import libsumo as sumo
        self.sumo = sumo
        self.range_m = float(range_m)
        self.ttc_threshold_s = float(ttc_threshold_s)
        self.drac_threshold_mps2 = float(drac_threshold_mps2)
        self._min_gap: dict[str, float] = {}
        # follower -> [leader, begin_s, end_s, min TTC s, max DRAC m/s²]
        self._open: dict[str, list] = {}
        self._conflicts: list[tuple] = []

    def step(self, time_s: float) -> None:
        """Read every vehicle for the state at ``time_s`` and extend the encounters."""
        sumo = self.sumo
        get_speed, get_leader = sumo.vehicle.getSpeed, sumo.vehicle.getLeader
        ids = sumo.vehicle.getIDList()
        min_gap = self._min_gap
        speed: dict[str, float] = {}
        pairs: list[tuple[str, str, float]] = []
        for vid in ids:
            try:
                speed[vid] = get_speed(vid)
                lead = get_leader(vid, self.range_m)
                if lead and lead[0]:
                    g = min_gap.get(vid)
                    if g is None:
                        g = min_gap[vid] = sumo.vehicle.getMinGap(vid)
                    if lead[1] + g <= self.range_m:
                        pairs.append((vid, lead[0], lead[1] + g))
            except sumo.TraCIException:  # removed since getIDList: no leader this step
                continue
        pairs = [p for p in pairs if p[1] in speed]  # a leader that could not be read: none
        followers = [f for f, _, _ in pairs]
        leaders = [lid for _, lid, _ in pairs]
        ttc, drac = following_ttc_drac(np.asarray([g for _, _, g in pairs]),
                                       [speed[f] for f in followers],
                                       [speed[lid] for lid in leaders])
        still = {}
        opened = self._open
        for f, lid, t, d in zip(followers, leaders, ttc.tolist(), drac.tolist(), strict=True):
            e = opened.pop(f, None)
            if e is not None and e[0] != lid:
                self._finish(f, e)
                e = None
            if e is None:
                e = [lid, time_s, time_s, t, d]
            else:
                e[2], e[3], e[4] = time_s, min(e[3], t), max(e[4], d)
            still[f] = e
        for f, e in opened.items():  # no longer following that leader within range
            self._finish(f, e)
        self._open = still
        if len(min_gap) > 2 * len(ids) + 1000:  # forget vehicles that have left
            present = set(ids)
            self._min_gap = {v: g for v, g in min_gap.items() if v in present}

    def _finish(self, follower: str, e: list) -> None:
        leader, begin, end, ttc, drac = e
        # either threshold crossed means the pair was closing: TTC finite and DRAC > 0
        if ttc < self.ttc_threshold_s or drac > self.drac_threshold_mps2:
            a, b = sorted((follower, leader))
            self._conflicts.append((begin, end, a, b, ttc, drac, math.nan))

    def close(self):
        """End every open encounter and return the conflicts (a DataFrame of
        :data:`~atd3_sumo.sumo.ssm.SSM_CONFLICT_COLUMNS`, in order of their end)."""
        import pandas as pd

        from atd3_sumo.sumo.ssm import SSM_CONFLICT_COLUMNS

        for f, e in self._open.items():
            self._finish(f, e)
        self._open = {}
        return pd.DataFrame(self._conflicts, columns=SSM_CONFLICT_COLUMNS)
