"""Surrogate safety measures of SUMO's SSM device: its conflicts read and de-duplicated,
and the headline counts of a run."""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pandas as pd

SSAM_TTC_S = 1.5
"""FHWA SSAM (Gettman et al. 2008) conflict threshold: TTC <= 1.5 s."""
SSAM_PET_S = 5.0
"""FHWA SSAM conflict threshold: PET <= 5 s."""

def _value(el) -> float:
    if el is None or el.get("value") in (None, "NA"):
        return math.nan
    return float(el.get("value"))


SSM_CONFLICT_COLUMNS = ["begin_s", "end_s", "vehicle_a", "vehicle_b", "min_ttc_s",
                        "max_drac_mps2", "pet_s", "tet_s", "tit_s2", "encounter_type"]
"""One conflict: its encounter's first and last step (s), the pair (ids in order), minimum
TTC (s), maximum DRAC (m/s²), PET (s), time-exposed TTC (TET, s) and time-integrated TTC
(TIT, s²; Minderhoud & Bovy 2001), and the encounter type ('following', 'merging',
'lane_change', 'crossing'). NaN where the engine does not measure it: PET from leader pairs,
TET and TIT from SUMO's device (it keeps no per-step TTC without trajectories)."""

_SUMO_ENCOUNTER_TYPES = {1: "following", 2: "following", 3: "following", 18: "following",
                         5: "merging", 6: "merging", 7: "merging", 8: "merging",
                         19: "merging", **{c: "crossing" for c in range(9, 18)}}
"""SUMO's SSM encounter type codes (MSDevice_SSM::EncounterType) by kind; the others
(no conflict ahead, adjacent lanes, oncoming, collision) map to NaN."""


def _encounter_type(conflict) -> str | float:
    """The type of a SUMO conflict record: that of its minimum TTC, else of its maximum
    DRAC, else of its PET (the first measured); NaN if none or not a conflict type."""
    for tag in ("minTTC", "maxDRAC", "PET"):
        el = conflict.find(tag)
        if el is not None and el.get("value") not in (None, "NA"):
            code = el.get("type")
            return _SUMO_ENCOUNTER_TYPES.get(int(code), math.nan) \
                if code not in (None, "NA") else math.nan
    return math.nan


def read_ssm_conflicts(path: Path) -> pd.DataFrame:
    """Conflicts of an SSM output, one row per conflict.

    Both vehicles of a conflict carry an SSM device and each logs it: records of the same
    (unordered) pair whose time intervals overlap are merged into one conflict, keeping the
    smallest TTC and PET, the largest DRAC, and the type of the smallest TTC. TET and TIT
    are NaN.
    """
    cols = SSM_CONFLICT_COLUMNS
    if not Path(path).is_file():
        return pd.DataFrame(columns=cols)
    rows = []
    try:
        for _, el in ET.iterparse(path):
            if el.tag != "conflict":
                continue
            a, b = sorted((el.get("ego"), el.get("foe")))
            rows.append((float(el.get("begin")), float(el.get("end")), a, b,
                         _value(el.find("minTTC")), _value(el.find("maxDRAC")),
                         _value(el.find("PET")), math.nan, math.nan, _encounter_type(el)))
            el.clear()
    except ET.ParseError:  # an interrupted run: SUMO did not close the file
        pass
    merged = []
    for _, group in pd.DataFrame(rows, columns=cols).groupby(["vehicle_a", "vehicle_b"]):
        group = group.sort_values("begin_s")
        current = None
        for r in group.itertuples(index=False):
            if current is not None and r.begin_s <= current["end_s"]:
                current["end_s"] = max(current["end_s"], r.end_s)
                if r.min_ttc_s < current["min_ttc_s"]:
                    current["encounter_type"] = r.encounter_type
                current["min_ttc_s"] = np.fmin(current["min_ttc_s"], r.min_ttc_s)
                current["max_drac_mps2"] = np.fmax(current["max_drac_mps2"], r.max_drac_mps2)
                current["pet_s"] = np.fmin(current["pet_s"], r.pet_s)
            else:
                current = r._asdict()
                merged.append(current)
    return pd.DataFrame(merged, columns=cols)


def ssm_summary(conflicts: pd.DataFrame, ttc_threshold_s: float, drac_threshold_mps2: float,
                pet_threshold_s: float, pet_measured: bool = True) -> dict:
    """Headline safety measures of a run, each named for what it counts.

    SUMO logs a conflict (one record, de-duplicated across the two vehicles) while any
    measure crosses its threshold (the run's SSMConfig, passed here): TTC below
    ``ttc_threshold_s``, DRAC above ``drac_threshold_mps2``, or PET below
    ``pet_threshold_s``. ``conflicts_logged`` counts every record; ``conflicts_by_ttc``,
    ``..._by_drac`` and ``..._by_pet`` those in which that measure crossed its threshold (a
    conflict can count under several). ``ssam`` applies the FHWA SSAM thresholds
    (TTC <= 1.5 s, PET <= 5 s) to the logged records; a PET above ``pet_threshold_s`` is
    never logged, so the SSAM PET count is null unless ``pet_threshold_s`` >= 5 s.
    ``pet_measured`` False (conflicts of leader pairs): both PET counts are null.
    """
    ttc, drac, pet = (conflicts[c].astype(float) for c in ("min_ttc_s", "max_drac_mps2",
                                                           "pet_s"))
    return {
        "thresholds": {"ttc_s": ttc_threshold_s, "drac_mps2": drac_threshold_mps2,
                       "pet_s": pet_threshold_s},
        "conflicts_logged": int(len(conflicts)),
        "conflicts_by_ttc": int((ttc < ttc_threshold_s).sum()),
        "conflicts_by_drac": int((drac > drac_threshold_mps2).sum()),
        "conflicts_by_pet": int((pet < pet_threshold_s).sum()) if pet_measured else None,
        "min_ttc_s": float(ttc.min()) if ttc.notna().any() else None,
        "ssam": {
            "ttc_at_most_1.5s_conflicts": int((ttc <= SSAM_TTC_S).sum()),
            "pet_at_most_5s_conflicts": (int((pet <= SSAM_PET_S).sum())
                                         if pet_measured and pet_threshold_s >= SSAM_PET_S
                                         else None),
        },
    }
