"""SUMO's collision rule as the learned drivers read it: the option, each vType's own
collisionMinGapFactor, its car-following model's default (SUMO's sources), from the route
files SUMO reads."""

from __future__ import annotations

import numpy as np
import pytest

from atd3_sumo.sumo.control.collision_rule import CollisionRule
from atd3_sumo.sumo.scenario.sumocfg import SumoConfigError, scan_routes

ROUTES = """<routes>
    <vType id="krauss" minGap="2.5"/>
    <vType id="idm" carFollowModel="IDM"/>
    <vType id="own" carFollowModel="IDM" collisionMinGapFactor="0.7"/>
    <vType id="nested"><carFollowing-CACC collisionMinGapFactor="0.3"/></vType>
    <vType id="nested_default"><carFollowing-EIDM/></vType>
    <vTypeDistribution id="mix"><vType id="w99" carFollowModel="W99"/></vTypeDistribution>
</routes>"""


@pytest.fixture
def scanned(tmp_path):
    (tmp_path / "r.rou.xml").write_text(ROUTES)
    return scan_routes([tmp_path / "r.rou.xml"]).car_following


def test_each_vtype_gets_the_factor_sumo_applies(scanned):
    rule = CollisionRule(-1.0, "Krauss", scanned)
    assert {t: rule.factor(t) for t in sorted(scanned)} == {
        "idm": (0.5, "model"), "krauss": (1.0, "model"), "nested": (0.3, "vtype"),
        "nested_default": (0.5, "model"), "own": (0.7, "vtype"), "w99": (0.1, "model")}
    # a vehicle's own copy of its type, SUMO's default type, a type made at run time
    assert rule.factor("own@veh.3") == (0.7, "vtype")
    assert rule.factor("DEFAULT_VEHTYPE") == (1.0, "model")
    assert rule.factor("made_by_traci") == (1.0, "undefined vtype")
    # --carfollow.model names the model of the types that name none
    assert CollisionRule(-1.0, "IDM", scanned).factor("krauss") == (0.5, "model")
    assert CollisionRule(-1.0, "IDM", scanned).factor("DEFAULT_VEHTYPE") == (0.5, "model")


def test_the_option_overrides_every_vtype(scanned):
    rule = CollisionRule(0.0, "Krauss", scanned)
    assert rule.factor("own") == (0.0, "option") and rule.factor("unknown") == (0.0, "option")
    assert rule.describe()["rule"].startswith("physical contact")
    assert "0.8 x" in CollisionRule(0.8, "Krauss", scanned).describe()["rule"]


def test_a_factor_that_is_no_number_is_refused(tmp_path):
    (tmp_path / "bad.rou.xml").write_text(
        '<routes><vType id="x" collisionMinGapFactor="half"/></routes>')
    with pytest.raises(SumoConfigError, match="vType 'x' has collisionMinGapFactor 'half'"):
        scan_routes([tmp_path / "bad.rou.xml"])


def test_physical_contact_is_counted_once_per_touch_whatever_the_rule():
    """A learned follower at a gap of 0 m or less to the vehicle ahead is in contact: one
    event per stretch of touching, a merging foe's distance (junction_foe) and a stop line
    never count."""
    from atd3_sumo.sumo.control.run_tally import RunTally

    tally = RunTally()
    steps = [  # (vehicle, gap, leader, reason) per step
        [("a", 1.0, "x", ""), ("b", -0.1, ":foe", "junction_foe"), ("c", 0.0, "tls:t", "")],
        [("a", 0.0, "x", ""), ("b", -0.2, ":foe", "junction_foe")],
        [("a", -0.1, "x", "")],
        [("a", 0.5, "x", "")],
        [("a", -0.05, "y", "")],
    ]
    for rows in steps:
        ids, gap, leader, reason = (np.array(c) for c in zip(*rows, strict=True))
        tally.add({"vehicle": ids, "gap_m": gap, "leader": leader, "reason": reason,
                   "control": np.full(len(ids), "learned")})
    assert tally.contact_events == 2
