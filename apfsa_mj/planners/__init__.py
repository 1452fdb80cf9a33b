"""Registry of planners: every planner behind one interface, built by name.

A planner is a class constructed as ``Planner(scene, params)`` whose ``plan(seed)``
returns a :class:`~apfsa_mj.planners.base.PlanResult`; ``params`` is a frozen dataclass
with documented defaults. Entries are imported lazily so that, for example, using APF-SA
does not import OMPL.
"""

from __future__ import annotations

import importlib
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from apfsa_mj.config import apply_overrides, require
from apfsa_mj.exceptions import ConfigError, UnknownNameError
from apfsa_mj.planners.base import Planner, PlanResult, ReactivePlanner
from apfsa_mj.scene import Scene

__all__ = [
    "PLANNERS",
    "PlanResult",
    "Planner",
    "PlannerSpec",
    "ReactivePlanner",
    "anytime_planners",
    "make_planner",
    "make_reactive_planner",
    "planner_names",
    "require_reactive",
]


@dataclass(frozen=True)
class PlannerSpec:
    """A registered planner.

    Attributes:
        name: Registry name (``--planner`` value).
        summary: One line for ``--help`` and listings.
        module: Module that defines it.
        planner_class: Name of the planner class in ``module``.
        params_class: Name of its parameter dataclass in ``module``.
        reactive: Whether it can run as online guidance (one step at a time).
        anytime: Whether it keeps improving its path for its whole time budget
            (``time_budget_s``), so that its result depends on the budget
            (``bench --budgets`` runs it at each).
    """

    name: str
    summary: str
    module: str
    planner_class: str
    params_class: str
    reactive: bool = False
    anytime: bool = False

    def load(self) -> tuple[type[Any], type[Any]]:
        """Import and return ``(planner class, params class)``."""
        mod = importlib.import_module(self.module)
        return getattr(mod, self.planner_class), getattr(mod, self.params_class)

    def default_params(self) -> Any:
        """The planner's default parameters."""
        return self.load()[1]()


PLANNERS: dict[str, PlannerSpec] = {
    spec.name: spec
    for spec in (
        PlannerSpec(
            "apf",
            "classic artificial potential field (Khatib), the paper's baseline",
            "apfsa_mj.planners.apf",
            "ApfPlanner",
            "ApfParams",
            reactive=True,
        ),
        PlannerSpec(
            "apfsa",
            "APF-SA of Mao et al.: modified fields plus simulated-annealing escape",
            "apfsa_mj.planners.apfsa",
            "ApfsaPlanner",
            "ApfsaParams",
            reactive=True,
        ),
        PlannerSpec(
            "apfsa-plus",
            "APF-SA+ (beyond the paper): APF-SA whose escape also leaves wide traps "
            "(annealing with a tabu list of minima, then grid-route sub-goals)",
            "apfsa_mj.planners.apfsa_plus",
            "ApfsaPlusPlanner",
            "ApfsaPlusParams",
            reactive=True,
        ),
        PlannerSpec(
            "rrt",
            "RRT from OMPL (first path found, exact segment checks)",
            "apfsa_mj.planners.ompl_planners",
            "RrtPlanner",
            "RrtParams",
        ),
        PlannerSpec(
            "rrtstar",
            "RRT* from OMPL minimising path length within the time budget",
            "apfsa_mj.planners.ompl_planners",
            "RrtStarPlanner",
            "RrtStarParams",
            anytime=True,
        ),
        PlannerSpec(
            "informed_rrtstar",
            "Informed RRT* from OMPL minimising path length within the time budget",
            "apfsa_mj.planners.ompl_planners",
            "InformedRrtStarPlanner",
            "RrtStarParams",
            anytime=True,
        ),
        PlannerSpec(
            "rrtconnect",
            "RRT-Connect from OMPL (two trees, first path found, exact segment checks)",
            "apfsa_mj.planners.ompl_planners",
            "RrtConnectPlanner",
            "RrtConnectParams",
        ),
        PlannerSpec(
            "bitstar",
            "BIT* from OMPL (batch informed trees) minimising path length within the "
            "time budget",
            "apfsa_mj.planners.ompl_planners",
            "BitstarPlanner",
            "BitstarParams",
            anytime=True,
        ),
        PlannerSpec(
            "aorrtc",
            "AORRTC from OMPL (asymptotically optimal RRT-Connect) minimising path "
            "length within the time budget",
            "apfsa_mj.planners.ompl_planners",
            "AorrtcPlanner",
            "AorrtcParams",
            anytime=True,
        ),
        PlannerSpec(
            "astar",
            "26-connected A* on the occupancy grid (eq. 2), shortcut and tightened: "
            "near-optimal reference",
            "apfsa_mj.planners.astar",
            "AstarPlanner",
            "AstarParams",
        ),
    )
}


def planner_names() -> list[str]:
    """Registered planner names, in registry order."""
    return list(PLANNERS)


def anytime_planners() -> list[str]:
    """Registered planners that refine their path for their whole time budget."""
    return [name for name, spec in PLANNERS.items() if spec.anytime]


def get_spec(name: str) -> PlannerSpec:
    """The :class:`PlannerSpec` called ``name``.

    Raises:
        UnknownNameError: Listing the known names.
    """
    try:
        return PLANNERS[name]
    except KeyError:
        raise UnknownNameError(
            f"unknown planner {name!r} (known: {', '.join(PLANNERS)})"
        ) from None


def resolve_params(
    name: str, scene: Scene | None = None, overrides: Mapping[str, Any] | None = None
) -> Any:
    """Default parameters of planner ``name`` with the scene's, then the caller's, overrides.

    With a scene, parameters that can only be judged against it are checked too: a
    parameter class may define ``check_scene(scene)`` (e.g. A*'s grid size), which
    raises :class:`~apfsa_mj.exceptions.ConfigError` before any work is done.

    Raises:
        UnknownNameError: For an unknown planner.
        ConfigError: For an unknown parameter, a bad value, or one the scene rules out.
    """
    spec = get_spec(name)
    params = spec.default_params()
    if scene is not None and name in scene.planner_overrides:
        params = apply_overrides(
            params, scene.planner_overrides[name], f"planner.{name}", strict=True
        )
    if overrides:
        params = apply_overrides(params, overrides, f"planner.{name}")
    check = getattr(params, "check_scene", None)
    if scene is not None and callable(check):
        try:
            check(scene)
        except ConfigError as err:
            raise ConfigError(f"planner.{name}.{err}") from None
    return params


def make_planner(
    name: str, scene: Scene, overrides: Mapping[str, Any] | None = None
) -> Planner:
    """Build planner ``name`` for ``scene``.

    Parameters come from the planner's defaults, then the scene file's
    ``"planner": {name: {...}}`` section, then ``overrides``.

    Raises:
        UnknownNameError: For an unknown planner.
        ConfigError: For an unknown parameter or a bad value.
    """
    planner_class, _ = get_spec(name).load()
    params = resolve_params(name, scene, overrides)
    planner: Planner = planner_class(scene, params)
    return planner


def require_reactive(name: str) -> PlannerSpec:
    """The :class:`PlannerSpec` of ``name``, a planner that can guide online.

    Raises:
        UnknownNameError: For an unknown planner.
        ConfigError: For a planner not registered as ``reactive``.
    """
    spec = get_spec(name)
    require(
        spec.reactive,
        f"planner {name!r} cannot guide online; use mode 'track' (--mode track) to fly its path",
    )
    return spec


def make_reactive_planner(
    name: str, scene: Scene, overrides: Mapping[str, Any] | None = None
) -> ReactivePlanner:
    """Build planner ``name`` for ``scene`` as online guidance (its ``stepper(seed)``).

    Parameters come as in :func:`make_planner`.

    Raises:
        UnknownNameError: For an unknown planner.
        ConfigError: For a planner that cannot guide online (:func:`require_reactive`),
            an unknown parameter or a bad value.
        TypeError: For a planner registered as ``reactive`` that has no ``stepper``.
    """
    require_reactive(name)
    planner = make_planner(name, scene, overrides)
    if not isinstance(planner, ReactivePlanner):
        raise TypeError(f"planner {name!r} is registered as reactive but has no stepper")
    return planner
