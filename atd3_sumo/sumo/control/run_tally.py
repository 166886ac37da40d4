"""What a run summary counts, accumulated step by step from the controller's columns (the
trace itself is streamed to disk, not kept)."""

from __future__ import annotations

from collections import Counter

import numpy as np
import pandas as pd

from atd3_sumo.sumo.control.right_of_way import STOP_LINE_PREFIX
from atd3_sumo.sumo.outputs.traces import HANDOVER_REASONS, INTERVENTION_REASONS


def event_starts(prev_ids, prev_flags, ids, flags) -> np.ndarray:
    """Which rows of a step start an *event*: a contiguous run of steps of one vehicle with
    the same non-empty flag (a reason string). ``ids`` (and ``prev_ids``, the previous
    step's) are in ascending order; a vehicle absent from the previous step, or there with
    another flag, starts a new event. Returns a bool mask over ``ids``."""
    ids, flags = np.asarray(ids), np.asarray(flags)
    started = flags != ""
    prev_ids = np.asarray(prev_ids)
    if not len(prev_ids) or not len(ids):
        return started
    at = np.minimum(np.searchsorted(prev_ids, ids), len(prev_ids) - 1)
    continued = (prev_ids[at] == ids) & (np.asarray(prev_flags)[at] == flags)
    return started & ~continued


class RunTally:
    """What a run summary counts, accumulated step by step (the trace itself is streamed
    to disk, not kept): vehicle-steps and events per reason, learned-control steps, the
    envelope test of every decision, hard braking of learned drivers, and their physical
    contacts: a bumper gap of 0 or less to the vehicle ahead (``getLeader`` on the lanes; a
    merging foe's distance is no gap and is left out), whatever SUMO's collision rule counts."""

    def __init__(self):
        self.vehicle_steps = 0
        self.learned_control_steps = 0
        self.max_at_once = 0
        self.reason_steps: Counter = Counter()
        self.reason_events: Counter = Counter()
        self.decisions_tested = 0
        self.decisions_inside = 0
        self.hard_braking_steps = 0
        self.hard_braking_events = 0
        self.contact_events = 0
        self._prev = (np.array([], str),) * 4

    def add(self, cols: dict) -> None:
        """Count one step's columns (controller order: ascending vehicle id)."""
        ids = np.asarray(cols["vehicle"], dtype=str)
        reason = np.asarray(cols["reason"], dtype=str)
        self.vehicle_steps += len(ids)
        self.max_at_once = max(self.max_at_once, len(ids))
        self.learned_control_steps += int(np.count_nonzero(cols["control"] == "learned"))
        prev_ids, prev_reason, prev_brake, prev_contact = self._prev
        self.reason_steps.update(reason[reason != ""].tolist())
        new = event_starts(prev_ids, prev_reason, ids, reason)
        self.reason_events.update(reason[new].tolist())
        env = np.asarray(cols.get("in_envelope", np.full(len(ids), -1)))
        self.decisions_tested += int(np.count_nonzero(env >= 0))
        self.decisions_inside += int(np.count_nonzero(env == 1))
        brake = np.where(np.asarray(cols.get("hard_braking", np.zeros(len(ids), bool))),
                         "hard_braking", "")
        self.hard_braking_steps += int(np.count_nonzero(brake != ""))
        self.hard_braking_events += int(np.count_nonzero(
            event_starts(prev_ids, prev_brake, ids, brake)))
        contact = np.full(len(ids), "", dtype=object)
        if "gap_m" in cols:
            leader = np.asarray(cols["leader"], dtype=str)
            with np.errstate(invalid="ignore"):
                touching = (np.asarray(cols["gap_m"]) <= 0) & (reason != "junction_foe") & \
                    ~np.char.startswith(leader, STOP_LINE_PREFIX)
            contact[touching] = leader[touching]
        contact = contact.astype(str)
        self.contact_events += int(np.count_nonzero(
            event_starts(prev_ids, prev_contact, ids, contact)))
        self._prev = (ids, reason, brake, contact)

    def reasons(self) -> dict:
        """Handovers to SUMO and fail-safe interventions, as vehicle-steps and as events."""
        def pick(counter, names):
            return {r: int(counter.get(r, 0)) for r in names}

        return {
            "handovers_to_sumo_vehicle_steps": pick(self.reason_steps, HANDOVER_REASONS),
            "handovers_to_sumo_events": pick(self.reason_events, HANDOVER_REASONS),
            "interventions_vehicle_steps": pick(self.reason_steps, INTERVENTION_REASONS),
            "interventions_events": pick(self.reason_events, INTERVENTION_REASONS),
        }


def tally_trace(trace: pd.DataFrame) -> RunTally:
    """A :class:`RunTally` of a whole trace read back from disk (step by step, as a run
    counts it), e.g. to count events in a trace written by an earlier run."""
    tally = RunTally()
    for _, step in trace.sort_values(["time_s", "vehicle"]).groupby("time_s", sort=True):
        tally.add({c: step[c].to_numpy() for c in ("vehicle", "reason", "control")})
    return tally
