"""Registry of built-in scenes: fixed scenarios and seeded families (``forest:SEED``).

``mountain:SEED`` and ``paper-mountain`` have heightfield terrain
(:mod:`apfsa_mj.scenarios.mountain`). The large families ``area:SEED`` (2 km x 2 km,
10,000 trees) and ``region:SEED`` (4 km x 4 km, 40,000 trees) are rescue areas; the
simulation holds only the trees near
the UAV (:mod:`apfsa_mj.sim.pool`), so they fly as fast as the small forests.

``resolve_scene(text)`` turns what a user typed into a :class:`~apfsa_mj.scene.Scene`:
a registered name, a ``family:SEED`` name, or the path of a scene file.
"""

from __future__ import annotations

import importlib
import os
import re
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from apfsa_mj.exceptions import UnknownNameError
from apfsa_mj.scene import Scene, load_scene, validated

__all__ = [
    "FAMILIES",
    "SCENARIOS",
    "Family",
    "Scenario",
    "get_scene",
    "resolve_scene",
    "scenario_names",
]


@dataclass(frozen=True)
class Scenario:
    """A fixed built-in scene.

    Attributes:
        name: Registry name.
        summary: One line for ``scene list``.
        module: Module that builds it.
        builder: Name of a zero-argument function in ``module`` returning the Scene.
    """

    name: str
    summary: str
    module: str
    builder: str

    def build(self) -> Scene:
        """Build the scene."""
        fn: Callable[[], Scene] = getattr(importlib.import_module(self.module), self.builder)
        return validated(fn())


@dataclass(frozen=True)
class Family:
    """A seeded family of scenes, named ``prefix:SEED``.

    Attributes:
        prefix: Family name before the colon.
        summary: One line for ``scene list``.
        module: Module that builds it.
        builder: Name of a function ``(seed: int) -> Scene`` in ``module``.
    """

    prefix: str
    summary: str
    module: str
    builder: str

    def build(self, seed: int) -> Scene:
        """Build the member with ``seed``."""
        fn: Callable[[int], Scene] = getattr(importlib.import_module(self.module), self.builder)
        return validated(fn(seed))


SCENARIOS: dict[str, Scenario] = {
    s.name: s
    for s in (
        Scenario(
            "demo",
            "a 200 x 200 x 20 m forest with no-fly zones and two moving objects (default)",
            "apfsa_mj.scenarios.forest",
            "demo_scene",
        ),
        Scenario(
            "paper-local-minimum",
            "paper Sec. IV: obstacles on the start-goal line where the forces cancel",
            "apfsa_mj.scenarios.paper",
            "local_minimum_scene",
        ),
        Scenario(
            "paper-unreachable-target",
            "paper Sec. IV: the goal within the repulsion range of a no-fly zone and trees",
            "apfsa_mj.scenarios.paper",
            "unreachable_target_scene",
        ),
        Scenario(
            "paper-complex",
            "paper Sec. IV: 150 trees, 6 no-fly zones and 4 moving spheres across the route",
            "apfsa_mj.scenarios.paper",
            "complex_scene",
        ),
        Scenario(
            "paper-mountain",
            "paper-complex on a slope rising 16 m along the route (heightfield terrain)",
            "apfsa_mj.scenarios.mountain",
            "paper_mountain_scene",
        ),
    )
}

FAMILIES: dict[str, Family] = {
    f.prefix: f
    for f in (
        Family(
            "forest",
            "seeded 200 x 200 x 20 m forest: 120 trees, 4 no-fly zones, 255 m route",
            "apfsa_mj.scenarios.forest",
            "random_forest",
        ),
        Family(
            "area",
            "seeded 2 x 2 km rescue area: 10,000 trees, 100 no-fly zones, 2.8 km route",
            "apfsa_mj.scenarios.forest",
            "area_forest",
        ),
        Family(
            "region",
            "seeded 4 x 4 km rescue region: 40,000 trees, 400 no-fly zones, 5.6 km route",
            "apfsa_mj.scenarios.forest",
            "region_forest",
        ),
        Family(
            "mountain",
            "seeded 2 x 1 km range: a ridge with a saddle between two valleys, 2,000 trees "
            "on the slopes, 10 no-fly zones",
            "apfsa_mj.scenarios.mountain",
            "mountain_scene",
        ),
        Family(
            "wall",
            "trap: a 40-90 m wall of touching full-height trees across the route, open ends",
            "apfsa_mj.scenarios.traps",
            "wall_scene",
        ),
        Family(
            "wall-gap",
            "trap: a wall of touching full-height trees across the whole box, 1-3 gaps",
            "apfsa_mj.scenarios.traps",
            "wall_gap_scene",
        ),
        Family(
            "cup",
            "trap: a concave cup of no-fly spheres on the route, opening towards the start",
            "apfsa_mj.scenarios.traps",
            "cup_scene",
        ),
        Family(
            "gauntlet",
            "trap: 3-4 staggered full-width walls of full-height trees, one gap each",
            "apfsa_mj.scenarios.traps",
            "gauntlet_scene",
        ),
        Family(
            "dense",
            "trap: a dense forest of 700 full-height trunks, a third in touching clumps",
            "apfsa_mj.scenarios.traps",
            "dense_scene",
        ),
    )
}

_FAMILY_NAME = re.compile(r"^([a-z][a-z0-9-]*):(-?\d+)$")


def scenario_names() -> list[str]:
    """Registered fixed names plus one ``prefix:SEED`` example per family."""
    return [*SCENARIOS, *(f"{p}:SEED" for p in FAMILIES)]


def get_scene(name: str) -> Scene:
    """Build the built-in scene ``name`` (fixed or ``family:SEED``).

    Raises:
        UnknownNameError: Listing what is known.
    """
    if name in SCENARIOS:
        return SCENARIOS[name].build()
    match = _FAMILY_NAME.match(name)
    if match and match.group(1) in FAMILIES:
        seed = int(match.group(2))
        if seed < 0:
            raise UnknownNameError(f"scenario {name!r}: the seed must be >= 0")
        return FAMILIES[match.group(1)].build(seed)
    raise UnknownNameError(
        f"unknown scenario {name!r} (known: {', '.join(scenario_names())})"
    )


def is_builtin_name(text: str) -> bool:
    """Whether ``text`` names a built-in scene (it need not build)."""
    match = _FAMILY_NAME.match(text)
    return text in SCENARIOS or bool(match and match.group(1) in FAMILIES)


def resolve_scene(text: str) -> Scene:
    """A built-in scene name, a ``family:SEED`` name, or a scene file path -> Scene.

    Raises:
        UnknownNameError: When ``text`` is neither a known name nor an existing path.
        SceneError: When the file is not a valid scene.
    """
    if is_builtin_name(text):
        return get_scene(text)
    path = Path(text)
    try:
        exists = os.path.lexists(path)
    except (OSError, ValueError):  # a name too long or with a NUL: load_scene says so
        exists = True
    if exists or text.endswith(".json") or "/" in text:
        return load_scene(path)
    raise UnknownNameError(
        f"{text!r} is neither a scene file nor a built-in scenario "
        f"(known: {', '.join(scenario_names())})"
    )
