"""Config mappings (from Hydra/YAML) to the typed, validated dataclasses of the library."""

from __future__ import annotations

import types
import typing
from dataclasses import MISSING, fields, is_dataclass
from typing import Any, Mapping

from lcew.errors import ConfigError, show


def from_mapping(cls: type, data: Mapping[str, Any] | None, prefix: str):
    """Build dataclass ``cls`` from a plain mapping, recursing into nested dataclasses (a field
    typed as one, or as ``dict[str, <dataclass>]``).

    conf/ is where the values are (:mod:`lcew.pipeline.defaults`): a field without a default
    that the mapping lacks is refused naming it, as are unknown keys (a typo in a YAML file
    must not be silently ignored); values of fields typed ``int``, ``float``, ``bool`` or
    ``str`` must have that type (``horizon=abc`` is refused here, naming the field, not deep
    inside the library); lists become tuples (the dataclasses are frozen and hashable).
    """
    data = dict(data or {})
    known = {f.name: f for f in fields(cls)}
    hints = typing.get_type_hints(cls)
    unknown = sorted(set(data) - set(known))
    if unknown:
        raise ConfigError(f"{prefix}.{unknown[0]}", f"unknown key; known keys: {', '.join(sorted(known))}")
    missing = [
        n for n, f in known.items() if n not in data and f.default is MISSING and f.default_factory is MISSING
    ]
    if missing:
        raise ConfigError(f"{prefix}.{missing[0]}", "is required but not set (conf/ holds every default)")
    kwargs = {}
    for name, value in data.items():
        hint, item = hints.get(name), _dict_of_dataclass(hints.get(name))
        if is_dataclass(hint) and isinstance(value, Mapping):
            kwargs[name] = from_mapping(hint, value, f"{prefix}.{name}")
        elif item is not None and isinstance(value, Mapping):
            kwargs[name] = {k: from_mapping(item, v, f"{prefix}.{name}.{k}") for k, v in value.items()}
        elif isinstance(value, list):
            kwargs[name] = tuple(value)
        else:
            kwargs[name] = checked_value(f"{prefix}.{name}", value, hint)
    try:
        return cls(**kwargs)
    except TypeError as exc:  # wrong type that the dataclass could not take
        raise ConfigError(prefix, str(exc)) from exc


def _dict_of_dataclass(hint: Any) -> type | None:
    """``X`` for a hint ``dict[str, X]`` with ``X`` a dataclass, else None."""
    if typing.get_origin(hint) in (dict, Mapping) or typing.get_origin(hint) is typing.get_origin(
        Mapping[str, int]
    ):
        args = typing.get_args(hint)
        if len(args) == 2 and is_dataclass(args[1]):
            return args[1]
    return None


def checked_value(name: str, value: Any, hint: Any) -> Any:
    """``value`` if it has the scalar type ``hint`` (an int is a float); else a ConfigError
    naming the field. Other hints (tuples, unions of several types) are left to the
    dataclass's own checks."""
    if typing.get_origin(hint) in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(hint) if a is not type(None)]
        if value is None and len(args) < len(typing.get_args(hint)):
            return value
        if len(args) != 1:
            return value
        hint = args[0]
    if hint is bool and not isinstance(value, bool):
        raise ConfigError(name, f"must be true or false, got {show(value)}")
    if hint is int and (isinstance(value, bool) or not isinstance(value, int)):
        raise ConfigError(name, f"must be an integer, got {show(value)}")
    if hint is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(name, f"must be a number, got {show(value)}")
        return float(value)
    if hint is str and not isinstance(value, str):
        raise ConfigError(name, f"must be a string, got {show(value)}")
    return value


def check_int(name: str, value: Any, *, minimum: int | None = None) -> int:
    """An integer config value (not a bool, not '5'), at least ``minimum``."""
    checked_value(name, value, int)
    if minimum is not None and value < minimum:
        raise ConfigError(name, f"must be >= {minimum}, got {value}")
    return int(value)


def check_number(
    name: str, value: Any, *, low: float | None = None, high: float | None = None, low_open: bool = False
) -> float:
    """A finite number config value within [low, high] (``low_open``: > low)."""
    value = checked_value(name, value, float)
    if value != value or value in (float("inf"), float("-inf")):
        raise ConfigError(name, f"must be a finite number, got {show(value)}")
    if low is not None and (value <= low if low_open else value < low):
        raise ConfigError(name, f"must be {'>' if low_open else '>='} {low:g}, got {value:g}")
    if high is not None and value > high:
        raise ConfigError(name, f"must be <= {high:g}, got {value:g}")
    return value
