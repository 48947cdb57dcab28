"""Planner settings from text: ``KEY=VALUE`` options applied to a planner's config.

The command line's ``applenbv experiment --planner-option nbv:min_bin_fill=0.5`` and
``--planner-option nbv:safety.preferred_canopy_margin_m=0.3`` end here: :func:`parse_option`
splits ``PLANNER:KEY=VALUE``, :func:`with_options` sets each ``KEY`` (dotted for the fields of a
nested config, e.g. ``safety.`` or ``reach.``) on a copy of the config with the value read from
the text by the field's type, and the config's own checks judge the result.

Values by field type
    ``bool``: ``true``/``false`` (also ``1``/``0``, ``yes``/``no``); ``int``; ``float``;
    ``str``; a ``Literal``: one of its values; ``X | None``: ``none`` (or ``null``) or a value
    of ``X``; a tuple: comma-separated items (``rays=32,24``).
"""

from __future__ import annotations

import dataclasses
import types
import typing
from collections.abc import Sequence
from typing import Any, Literal, TypeVar

__all__ = ["parse_option", "with_options"]

C = TypeVar("C")

_TRUE = ("true", "1", "yes")
_FALSE = ("false", "0", "no")
_NONE = ("none", "null")


def parse_option(text: str) -> tuple[str, str, str]:
    """Split ``PLANNER:KEY=VALUE`` into ``(planner, key, value)`` (whitespace around each part
    dropped; the value may itself hold ``:`` or ``=``).

    Raises
    ------
    ValueError
        If a part is missing.
    """
    planner, sep, rest = str(text).partition(":")
    key, eq, value = rest.partition("=")
    planner, key, value = planner.strip(), key.strip(), value.strip()
    if not (sep and eq and planner and key and value):
        raise ValueError(
            f"planner option {text!r}: expected PLANNER:KEY=VALUE, e.g. nbv:min_bin_fill=0.5"
        )
    return planner, key, value


def with_options(config: C, options: Sequence[tuple[str, str]]) -> C:
    """A copy of the dataclass ``config`` with each ``(key, value text)`` of ``options`` set, in
    order (module docs). ``config`` itself is not changed.

    Raises
    ------
    ValueError
        If a key names no setting (the message lists the settings), a value cannot be read as
        its field's type, or the config rejects the value.
    """
    out = config
    for key, text in options:
        out = _set(out, key.split("."), str(text), key)
    return out


def _set(config: C, path: list[str], text: str, key: str) -> C:
    if not dataclasses.is_dataclass(config) or isinstance(config, type):
        raise ValueError(f"planner option {key!r}: {type(config).__name__} has no settings")
    names = [f.name for f in dataclasses.fields(config)]
    name = path[0]
    if name not in names:
        raise ValueError(
            f"planner option {key!r}: {type(config).__name__} has no setting {name!r}; "
            f"its settings: {', '.join(names)}"
        )
    current = getattr(config, name)
    if len(path) > 1:
        if not dataclasses.is_dataclass(current):
            raise ValueError(
                f"planner option {key!r}: {name!r} is a single setting, not a group of settings"
            )
        value: object = _set(current, path[1:], text, key)
    else:
        if dataclasses.is_dataclass(current):
            raise ValueError(
                f"planner option {key!r} is a group of settings; set one of its fields, e.g. "
                f"{key}.{dataclasses.fields(current)[0].name}=..."
            )
        hint = typing.get_type_hints(type(config))[name]
        value = _convert(text, hint, key)
    return dataclasses.replace(config, **{name: value})


def _convert(text: str, hint: Any, key: str) -> object:
    origin = typing.get_origin(hint)
    args = typing.get_args(hint)
    lowered = text.lower()
    if origin in (typing.Union, types.UnionType):
        if type(None) in args and lowered in _NONE:
            return None
        errors = []
        for arg in (a for a in args if a is not type(None)):
            try:
                return _convert(text, arg, key)
            except ValueError as exc:
                errors.append(str(exc))
        raise ValueError("; ".join(errors))
    if origin is Literal:
        for choice in args:
            if str(choice) == text:
                return choice
        raise ValueError(
            f"planner option {key!r}: expected one of {', '.join(map(str, args))}, got {text!r}"
        )
    if origin is tuple:
        items = [t.strip() for t in text.split(",")]
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_convert(t, args[0], key) for t in items)
        if len(items) != len(args):
            raise ValueError(
                f"planner option {key!r}: expected {len(args)} comma-separated values, got {text!r}"
            )
        return tuple(_convert(t, a, key) for t, a in zip(items, args, strict=True))
    if hint is bool:
        if lowered in _TRUE:
            return True
        if lowered in _FALSE:
            return False
        raise ValueError(f"planner option {key!r}: expected true or false, got {text!r}")
    if hint is int:
        try:
            return int(text)
        except ValueError:
            raise ValueError(f"planner option {key!r}: expected an integer, got {text!r}") from None
    if hint is float:
        try:
            return float(text)
        except ValueError:
            raise ValueError(f"planner option {key!r}: expected a number, got {text!r}") from None
    if hint is str:
        return text
    raise ValueError(f"planner option {key!r}: a setting of type {hint} cannot be set from text")
