"""Collisions and emergency braking as SUMO reports them: a collision as a plain record,
and the emergency-braking warnings of SUMO's message log."""

from __future__ import annotations

from pathlib import Path

COLLISION_COLUMNS = ("time_s", "collider", "victim", "collider_type", "victim_type",
                     "collider_speed_mps", "victim_speed_mps", "type", "lane", "position_m")


def collision_record(c, time_s: float) -> dict:
    """One libsumo Collision as a plain dict with :data:`COLLISION_COLUMNS`."""
    values = (round(time_s, 6), c.collider, c.victim, c.colliderType, c.victimType,
              c.colliderSpeed, c.victimSpeed, c.type, c.lane, c.pos)
    return dict(zip(COLLISION_COLUMNS, values, strict=True))


def emergency_braking_warnings(log_path: Path) -> int:
    """SUMO's 'performs emergency braking' warnings in its message log (SUMO-driven
    vehicles braking beyond their vType's decel)."""
    if not Path(log_path).is_file():
        return 0
    with Path(log_path).open(errors="replace") as f:
        return sum("emergency braking" in line for line in f)
