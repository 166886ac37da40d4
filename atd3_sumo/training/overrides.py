"""A recipe with a user's overrides: how ``--config`` JSON meets a configuration's fields."""

from __future__ import annotations


def merged(base: dict, overrides) -> dict:
    """``base`` (a configuration's ``to_dict()``) with ``overrides``, a nested section (such
    as ``loss``) merged key by key, so that overriding one loss weight keeps the recipe's
    others. Anything but a JSON object where one belongs is a ValueError that names it."""
    if not isinstance(overrides, dict):
        raise ValueError(f"a configuration must be a JSON object, got {overrides!r}")
    out = dict(base)
    for key, value in overrides.items():
        if isinstance(base.get(key), dict):
            if not isinstance(value, dict):
                raise ValueError(f"{key!r} must be a JSON object, got {value!r}")
            value = {**base[key], **value}
        out[key] = value
    return out
