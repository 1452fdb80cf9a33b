"""Overrides of frozen configuration dataclasses, checked by name and type.

Every tunable of the project lives in a frozen dataclass with a ``default`` value and a
unit in its docstring. Users change them with explicit overrides, from a scene file's
``"planner"`` and ``"flight"`` sections or from ``--set NAME=VALUE`` and
``--flight-set NAME=VALUE`` on the command line; all go through :func:`apply_overrides`,
which rejects unknown names and values of the wrong type with a
:class:`~apfsa_mj.exceptions.ConfigError`.

A setting inside a nested configuration is named by its dotted path, e.g.
``guidance.position_filter_gain`` in a flight configuration whose ``guidance`` field is
itself a dataclass; a mapping given for such a field (``{"guidance": {"min_speed": 1}}``,
as a JSON section reads) sets its fields the same way. :func:`setting_names` lists every
path a configuration accepts.
"""

from __future__ import annotations

import dataclasses
import json
import math
from collections.abc import Iterable, Mapping
from typing import Any, TypeVar

from apfsa_mj.exceptions import ConfigError

T = TypeVar("T")


def _coerce(value: Any, current: Any, where: str) -> Any:
    """Convert ``value`` to the type of the field's current value."""
    if isinstance(current, bool):
        if isinstance(value, bool):
            return value
        if isinstance(value, str) and value.lower() in ("true", "false", "1", "0"):
            return value.lower() in ("true", "1")
        raise ConfigError(f"{where}: {value!r} must be true or false")
    if isinstance(current, int):
        if isinstance(value, bool):
            raise ConfigError(f"{where}: {value!r} must be an integer")
        try:
            number = float(value)
        except (TypeError, ValueError, OverflowError):
            raise ConfigError(f"{where}: {value!r} must be an integer") from None
        if not number.is_integer():
            raise ConfigError(f"{where}: {value!r} must be an integer")
        return int(number)
    if isinstance(current, float):
        if isinstance(value, bool):
            raise ConfigError(f"{where}: {value!r} must be a number")
        try:
            number = float(value)
        except (TypeError, ValueError, OverflowError):
            raise ConfigError(f"{where}: {value!r} must be a number") from None
        if not math.isfinite(number):
            raise ConfigError(f"{where}: {value!r} must be finite")
        return number
    if isinstance(current, str):
        return str(value)
    raise ConfigError(f"{where}: cannot be overridden")


def _coerce_json(value: Any, current: Any, where: str) -> Any:
    """A value read from a JSON section, which must already have the field's JSON type.

    Unlike command-line text (:func:`_coerce`), ``"2"`` is not a number here and ``1``
    is not ``true``; the message shows the value as JSON, as the file has it.
    """
    shown = json.dumps(value, default=str)
    shown = shown if len(shown) <= 60 else shown[:57] + "..."
    if isinstance(current, bool):
        if not isinstance(value, bool):
            raise ConfigError(f"{where}: {shown} must be true or false")
        return value
    if isinstance(current, int | float):
        if isinstance(value, bool) or not isinstance(value, int | float):
            kind = "an integer" if isinstance(current, int) else "a number"
            raise ConfigError(f"{where}: {shown} must be {kind}")
        return _coerce(value, current, where)
    if isinstance(current, str) and not isinstance(value, str):
        raise ConfigError(f"{where}: {shown} must be a string")
    return _coerce(value, current, where)


def _is_config(value: Any) -> bool:
    """Whether ``value`` is a dataclass instance (a nested group of settings)."""
    return dataclasses.is_dataclass(value) and not isinstance(value, type)


def setting_names(config: Any, prefix: str = "") -> list[str]:
    """Every settable dotted path of the dataclass ``config``, sorted.

    Nested dataclass fields contribute their own fields (``guidance.min_speed``), not
    their own name.
    """
    names: list[str] = []
    for f in dataclasses.fields(config):
        if not f.init:
            continue
        value = getattr(config, f.name)
        label = f"{prefix}{f.name}"
        if _is_config(value):
            names += setting_names(value, f"{label}.")
        else:
            names.append(label)
    return sorted(names)


def apply_overrides(
    config: T, overrides: Mapping[str, Any], where: str = "", *, strict: bool = False
) -> T:
    """Return a copy of the frozen dataclass ``config`` with ``overrides`` applied.

    Args:
        config: A dataclass instance.
        overrides: ``{field name or dotted path: value}``; values are converted to the
            field's type. The value of a nested dataclass field may be a mapping of its
            own overrides.
        where: Prefix for error messages, e.g. ``"planner.apfsa"``.
        strict: The values come from a JSON file and must have the field's JSON type
            (a number for a number, ``true``/``false`` for a flag, a string for text);
            otherwise they may be command-line text (``"2.5"``, ``"true"``).

    Raises:
        ConfigError: For an unknown field or a value of the wrong type, and whatever the
            dataclass's own ``__post_init__`` checks raise.
    """
    if not dataclasses.is_dataclass(config) or isinstance(config, type):
        raise TypeError("config must be a dataclass instance")
    fields = {f.name: f for f in dataclasses.fields(config) if f.init}
    changes: dict[str, Any] = {}
    nested: dict[str, dict[str, Any]] = {}
    for name, value in overrides.items():
        head, dot, rest = str(name).partition(".")
        label = f"{where}.{head}" if where else head
        if head not in fields:
            known = ", ".join(sorted(fields))
            raise ConfigError(f"{label}: unknown parameter (known: {known})")
        current = getattr(config, head)
        if _is_config(current):
            if dot:
                nested.setdefault(head, {})[rest] = value
            elif isinstance(value, Mapping):
                nested.setdefault(head, {}).update(value)
            else:
                raise ConfigError(
                    f"{label}: is a group of settings; set one of them as {head}.NAME "
                    f"(known: {', '.join(setting_names(current))})"
                )
        elif dot:
            raise ConfigError(f"{label}: has no setting {rest!r} (it is not a group)")
        else:
            changes[head] = (_coerce_json if strict else _coerce)(value, current, label)
    for head, group in nested.items():
        label = f"{where}.{head}" if where else head
        changes[head] = apply_overrides(getattr(config, head), group, label, strict=strict)
    try:
        return dataclasses.replace(config, **changes)
    except ConfigError as err:
        raise ConfigError(_located(str(err), where, changes)) from None
    except (TypeError, ValueError) as err:
        raise ConfigError(f"{where or type(config).__name__}: {err}") from None


def _located(message: str, where: str, changed: Mapping[str, Any]) -> str:
    """A dataclass's own check ``message`` with the path of the setting it is about.

    ``"safety_margin_m: -1 must be >= 0"`` under ``where="flight"`` becomes
    ``"flight.safety_margin_m: -1 must be >= 0"``; a message that names no changed
    setting first gets ``where`` in front of it.
    """
    if not where or message.startswith(f"{where}."):
        return message
    for name in changed:
        if message.startswith((f"{name}:", f"{name} ")):
            return f"{where}.{message}"
    return f"{where}: {message}"


def parse_assignments(items: Iterable[str], option: str = "--set") -> dict[str, str]:
    """Parse ``NAME=VALUE`` strings from the command line into a dict.

    Raises:
        ConfigError: When an item has no ``=`` or an empty name.
    """
    out: dict[str, str] = {}
    for item in items:
        name, sep, value = item.partition("=")
        if not sep or not name.strip():
            raise ConfigError(f"{option} {item!r}: expected NAME=VALUE")
        out[name.strip()] = value.strip()
    return out


def require(condition: bool, message: str) -> None:
    """Raise :class:`ConfigError` with ``message`` unless ``condition`` holds.

    Meant for ``__post_init__`` checks of configuration dataclasses.
    """
    if not condition:
        raise ConfigError(message)

