"""A scenario: the SUMO configuration, what it defines, the overlay (zones, ad segments,
hotspot) and the corridor they are placed along.

Until 0.2.0 ``atd3_sumo.sumo.scenario`` was one module, now
:mod:`atd3_sumo.sumo.scenario.description`: its names are still read from here, with a
DeprecationWarning, until 0.3.0.
"""


def __getattr__(name: str):
    import importlib
    import types

    description = importlib.import_module("atd3_sumo.sumo.scenario.description")
    value = getattr(description, name, None)
    if name.startswith("_") or value is None or isinstance(value, types.ModuleType):
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    from atd3_sumo import moved

    moved(f"{__name__}.{name}", f"{description.__name__}.{name}")
    return value
