"""Unit conversions, applied exactly once, at ingestion."""

FT_TO_M = 0.3048
"""metres per international foot."""
MPH_TO_MPS = 0.44704
"""metres per second per mile per hour."""
DT_S = 0.1
"""NGSIM sampling interval and the simulation step, seconds."""
