"""Learned drivers inside other projects' SUMO environments (sumo-rl's signal control)."""
