"""SUMO's collision rule in force, per vehicle type: the bumper gap below which SUMO counts
a collision.

SUMO (``MSLane::detectCollisionBetween``) registers a collision when the follower's bumper
gap falls below ``factor × minGap`` of the follower's vType, where ``factor`` is the option
``--collision.mingap-factor`` when it is not negative, else the follower's car-following
model's ``collisionMinGapFactor``: the vType's own attribute when it sets one, else the
model's default (1 for Krauss and most models, 0.5 for the IDM family, 0.1 for ACC, CACC,
W99, Wiedemann and PWagner2009: SUMO's sources, see eclipse-sumo/sumo issue 11199). The
option's default is -1, so by default a gap below the vType's minGap (Krauss) is a collision.

Where each number comes from: the options are read from the running simulation
(``simulation.getOption``); TraCI has no getter for a vType's car-following model or its
``collisionMinGapFactor``, so both are read from the vType definitions in the
configuration's route and additional files (:func:`atd3_sumo.sumo.scenario.sumocfg.scan_routes`), a
model named by neither from ``--carfollow.model``. A vType defined elsewhere (made through
TraCI at run time) gets SUMO's default factor, 1, the largest of the models' defaults.
"""

from __future__ import annotations

from dataclasses import dataclass, field

DEFAULT_MINGAP_FACTOR = 1.0
"""collisionMinGapFactor of SUMO's base car-following model (Krauss and most others)."""
MODEL_MINGAP_FACTORS = {"IDM": 0.5, "IDMM": 0.5, "EIDM": 0.5, "ACC": 0.1, "CACC": 0.1,
                        "W99": 0.1, "Wiedemann": 0.1, "PWagner2009": 0.1}
"""Car-following models whose default collisionMinGapFactor is not 1 (SUMO 1.28's
sources)."""


@dataclass(frozen=True)
class CollisionRule:
    """How SUMO decides that a follower collided: its bumper gap below factor × minGap."""

    option_factor: float = -1.0
    """``--collision.mingap-factor``: applies to every vehicle when not negative."""
    default_model: str = "Krauss"
    """``--carfollow.model``: the model of vTypes that name none."""
    car_following: dict = field(default_factory=dict)
    """vType id -> (carFollowModel or None, collisionMinGapFactor or None), from the route
    and additional files."""

    def factor(self, vtype: str) -> tuple[float, str]:
        """The factor SUMO applies to a vType's minGap, and where it comes from: 'option',
        'vtype' (its own collisionMinGapFactor), 'model' (its model's default) or
        'undefined vtype' (not in the files: SUMO's default, 1)."""
        if self.option_factor >= 0:
            return self.option_factor, "option"
        # a vehicle whose parameters were changed runs on its own copy, 'TYPE@VEHICLE'
        known = self.car_following.get(vtype, self.car_following.get(vtype.partition("@")[0]))
        if known is None:
            if vtype.partition("@")[0] == "DEFAULT_VEHTYPE":
                return MODEL_MINGAP_FACTORS.get(self.default_model,
                                                DEFAULT_MINGAP_FACTOR), "model"
            return DEFAULT_MINGAP_FACTOR, "undefined vtype"
        model, own = known
        if own is not None:
            return own, "vtype"
        return MODEL_MINGAP_FACTORS.get(model or self.default_model,
                                        DEFAULT_MINGAP_FACTOR), "model"

    def describe(self) -> dict:
        """The rule in force, for a run's summary."""
        if self.option_factor >= 0:
            rule = f"gap below {self.option_factor:g} x the follower's minGap " \
                   "(collision.mingap-factor)"
            if self.option_factor == 0:
                rule = "physical contact (collision.mingap-factor 0)"
        else:
            rule = ("gap below the follower's vType collisionMinGapFactor x minGap "
                    "(collision.mingap-factor -1: each model's default where the vType sets "
                    "none)")
        return {"rule": rule, "vtype_factors": {t: self.factor(t)[0]
                                                for t in sorted(self.car_following)}}


def collision_rule(sumo, car_following: dict) -> CollisionRule:
    """The rule of the running simulation (``sumo``: libsumo or traci), with the vTypes'
    car-following settings scanned from its files."""
    get = sumo.simulation.getOption
    return CollisionRule(float(get("collision.mingap-factor")),
                         get("carfollow.model") or "Krauss", dict(car_following))
