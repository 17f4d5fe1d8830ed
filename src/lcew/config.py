"""Config mappings (from Hydra/YAML) to the typed, validated dataclasses of the library."""

from __future__ import annotations

from dataclasses import MISSING, fields, is_dataclass
from typing import Any, Mapping

from lcew.errors import ConfigError


def from_mapping(cls: type, data: Mapping[str, Any] | None, prefix: str):
    """Build dataclass ``cls`` from a plain mapping, recursing into nested dataclasses.

    Unknown keys are errors (a typo in a YAML file must not be silently ignored); lists
    become tuples (the dataclasses are frozen and hashable).
    """
    data = dict(data or {})
    known = {f.name: f for f in fields(cls)}
    unknown = sorted(set(data) - set(known))
    if unknown:
        raise ConfigError(f"{prefix}.{unknown[0]}",
                          f"unknown key; known keys: {', '.join(sorted(known))}")
    kwargs = {}
    for name, value in data.items():
        factory = known[name].default_factory
        if factory is not MISSING and is_dataclass(factory) and isinstance(value, Mapping):
            kwargs[name] = from_mapping(factory, value, f"{prefix}.{name}")
        elif isinstance(value, list):
            kwargs[name] = tuple(value)
        else:
            kwargs[name] = value
    try:
        return cls(**kwargs)
    except TypeError as exc:  # wrong type that the dataclass could not take
        raise ConfigError(prefix, str(exc)) from exc
