"""Field checks of the scene file format: each names the field path, the value and the rule.

Every check raises :class:`~apfsa_mj.exceptions.SceneError` with the path of the field
(``cylinders[3].radius``), the value as written and the broken rule, e.g.
``cylinders[3].radius: -1.0 must be > 0``, so that bad input gets one line.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from typing import Any

from apfsa_mj.exceptions import SceneError
from apfsa_mj.scene.vector import Vec3

__all__ = [
    "at_most",
    "fields",
    "fmt",
    "json_object",
    "non_negative",
    "number",
    "positive",
    "required",
    "vec3",
    "vector",
]


def fmt(value: Any) -> str:
    """Short rendering of a JSON value for an error message."""
    text = json.dumps(value) if _jsonable(value) else repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


def _jsonable(value: Any) -> bool:
    try:
        json.dumps(value, allow_nan=True)
    except (TypeError, ValueError):
        return False
    return True


def number(value: Any, path: str) -> float:
    """``value`` as a finite float (a JSON number, not a boolean)."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise SceneError(path, f"{fmt(value)} must be a number")
    try:
        result = float(value)
    except OverflowError:  # an integer too large for a float
        raise SceneError(
            path, f"{fmt(value)} must be finite (it is larger than a float holds, 1.8e308)"
        ) from None
    if not math.isfinite(result):
        raise SceneError(path, f"{fmt(value)} must be finite")
    return result


def at_most(value: float, raw: Any, path: str, limit: float, what: str) -> float:
    """``value`` (read from ``raw``), checked to be at most ``limit`` in magnitude.

    The message names the limit and what it is, e.g.
    ``bounds[1][0]: 1e+308 must be within +-100000 (largest coordinate, m)``.
    """
    if abs(value) > limit:
        bound = f"<= {limit:g}" if value >= 0.0 else f">= {-limit:g}"
        raise SceneError(path, f"{fmt(raw)} must be {bound} ({what})")
    return value


def positive(value: Any, path: str) -> float:
    """``value`` as a finite float > 0."""
    result = number(value, path)
    if result <= 0.0:
        raise SceneError(path, f"{fmt(value)} must be > 0")
    return result


def non_negative(value: Any, path: str) -> float:
    """``value`` as a finite float >= 0."""
    result = number(value, path)
    if result < 0.0:
        raise SceneError(path, f"{fmt(value)} must be >= 0")
    return result


def vector(value: Any, path: str, length: int) -> tuple[float, ...]:
    """``value`` as a list of ``length`` finite numbers."""
    if not isinstance(value, list) or len(value) != length:
        raise SceneError(path, f"{fmt(value)} must be a list of {length} numbers")
    return tuple(number(v, f"{path}[{i}]") for i, v in enumerate(value))


def vec3(value: Any, path: str) -> Vec3:
    """``value`` as a point or vector of three finite numbers."""
    x, y, z = vector(value, path, 3)
    return (x, y, z)


def setting(value: Any, path: str) -> Any:
    """A value of the ``"planner"`` or ``"flight"`` section, checked for its JSON form.

    A finite number (as a float), ``true``/``false``, a string, or an object of such
    values (a group of settings, e.g. ``"guidance": {"min_speed": 0.4}``). Whether the
    setting exists and takes that value is for the planner or the flight to say.
    """
    if isinstance(value, bool | str):
        return value
    if isinstance(value, dict):
        return {str(k): setting(v, f"{path}.{k}") for k, v in value.items()}
    if isinstance(value, int | float):
        return number(value, path)
    raise SceneError(path, f"{fmt(value)} must be a number, true/false, a string or an object")


def json_object(value: Any, path: str) -> Mapping[str, Any]:
    """``value`` as a JSON object."""
    if not isinstance(value, dict):
        raise SceneError(path, f"{fmt(value)} must be an object")
    return value


def required(obj: Mapping[str, Any], key: str, path: str) -> Any:
    """``obj[key]``, which must be present (``path`` is ``obj``'s own path)."""
    if key not in obj:
        where = f"{path}.{key}" if path else key
        raise SceneError(where, "missing (required)")
    return obj[key]


def fields(value: Any, path: str, allowed: Sequence[str]) -> Mapping[str, Any]:
    """``value`` as an object whose keys are all in ``allowed``."""
    obj = json_object(value, path)
    for name in obj:
        if name not in allowed:
            raise SceneError(f"{path}.{name}", f"unknown field (allowed: {', '.join(allowed)})")
    return obj
