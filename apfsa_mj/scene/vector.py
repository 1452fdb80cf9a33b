"""The coordinate type of the whole package: a point or vector as three plain floats.

Scenes store positions as ``Vec3`` (``(x, y, z)`` [m] in the world frame, ``z`` up); the
planners' pure-Python inner loops pass them around the same way, without array overhead.
"""

from __future__ import annotations

__all__ = ["Vec3"]

Vec3 = tuple[float, float, float]
"""A point or vector ``(x, y, z)`` in plain floats (metres, or metres per second, ...)."""
