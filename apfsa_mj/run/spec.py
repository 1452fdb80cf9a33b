"""One run, specified once: the scene, the planner and its settings, the flight, the outputs.

A :class:`RunSpec` is everything :func:`apfsa_mj.run.fly.fly` needs to fly, checked in one
place (:meth:`RunSpec.build`) before any work is done, so that a bad setting is one
:class:`~apfsa_mj.exceptions.ConfigError` and nothing is computed or written. The command
line (``apfsa-mj fly``), the benchmark's and the robustness sweep's tasks and the
notebook API only fill it in; the settings travel in it, not through the layers.

Where each setting comes from, later sources winning:

=====================  ==================================================================
part                   sources
=====================  ==================================================================
scene                  a built-in scene or a scene file; ``disturbances`` replaces its
                       ``"disturbances"`` section
planner parameters     the planner's defaults, the scene's ``"planner": {name: {...}}``
                       section, ``planner_overrides`` (``--set``)
flight settings        ``FlightConfig()``, the scene's ``"flight"`` section,
                       ``flight_overrides`` (``--flight-set`` and the CLI's flags), by
                       dotted path (``guidance.position_filter_gain``); or ``flight``, a
                       complete configuration used as it is, then ``flight_overrides``
flight mode            as above; when none of them names it: ``"guide"`` for planners
                       that can guide online (APF, APF-SA, APF-SA+), else ``"track"``
outputs                ``outputs`` (None: nothing is written)
=====================  ==================================================================
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any

from apfsa_mj.config import apply_overrides
from apfsa_mj.exceptions import ConfigError, SceneError
from apfsa_mj.flight.config import FlightConfig, check_mode, scene_flight_config
from apfsa_mj.planners import get_spec, resolve_params
from apfsa_mj.run.options import OutputOptions
from apfsa_mj.scenarios import is_builtin_name, resolve_scene
from apfsa_mj.scene import Scene
from apfsa_mj.scene.disturbances import Disturbances

__all__ = ["RunSpec", "check_scene_sections", "resolve_checked_scene"]


def _frozen(mapping: Mapping[str, Any] | None) -> Mapping[str, Any]:
    return MappingProxyType(dict(mapping or {}))


@dataclass(frozen=True)
class RunSpec:
    """Everything one run is, checked (build it with :meth:`build`).

    Attributes:
        scene: The scene flown, with the disturbances of the run.
        planner: Registered planner name.
        seed: Seed of the planner and of everything random in the flight (gusts, noise).
        planner_overrides: Parameter overrides applied after the scene's ``"planner"``
            section (read-only).
        flight: The complete flight settings.
        outputs: The run folder to write; None writes nothing.
    """

    scene: Scene
    planner: str
    seed: int = 0
    planner_overrides: Mapping[str, Any] = field(default_factory=lambda: _frozen(None))
    flight: FlightConfig = field(default_factory=FlightConfig)
    outputs: OutputOptions | None = None

    @classmethod
    def build(
        cls,
        scene: Scene,
        planner: str = "apfsa",
        *,
        seed: int = 0,
        planner_overrides: Mapping[str, Any] | None = None,
        flight: FlightConfig | None = None,
        flight_overrides: Mapping[str, Any] | None = None,
        disturbances: Disturbances | None = None,
        outputs: OutputOptions | None = None,
    ) -> RunSpec:
        """Gather a run's settings from their sources (see the module docstring) and check them.

        Args:
            scene: The scene.
            planner: Registered planner name.
            seed: Seed, >= 0.
            planner_overrides: ``{parameter: value}`` of the planner (``--set``).
            flight: A complete flight configuration, used as it is (the scene's
                ``"flight"`` section is then not applied); None builds one from
                ``FlightConfig()`` and the scene's section.
            flight_overrides: ``{setting or dotted path: value}`` applied last.
            disturbances: Replace the scene's disturbances.
            outputs: The run folder; None writes nothing.

        Raises:
            UnknownNameError: For an unknown planner.
            ConfigError: For an unknown or bad planner parameter or flight setting, a
                negative seed, or ``mode="guide"`` with a planner that cannot guide
                online.
        """
        if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
            raise ConfigError(f"seed: {seed!r} must be an integer >= 0")
        spec = get_spec(planner)
        if disturbances is not None:
            scene = dataclasses.replace(scene, disturbances=disturbances)
        overrides = dict(flight_overrides or {})
        if flight is None:
            named = "mode" in scene.flight_overrides or "mode" in overrides
            base = (
                FlightConfig()
                if named
                else FlightConfig(mode="guide" if spec.reactive else "track")
            )
            flight = scene_flight_config(scene, base)
        if overrides:
            flight = apply_overrides(flight, overrides, "flight")
        check_mode(planner, flight.mode)
        resolve_params(planner, scene, planner_overrides)  # rejects bad overrides now
        return cls(
            scene=scene,
            planner=planner,
            seed=seed,
            planner_overrides=_frozen(planner_overrides),
            flight=flight,
            outputs=outputs,
        )

    @property
    def planner_params(self) -> Any:
        """The parameter dataclass the planner runs with."""
        return resolve_params(self.planner, self.scene, self.planner_overrides)

    def with_outputs(self, outputs: OutputOptions | None) -> RunSpec:
        """The same run writing ``outputs`` instead."""
        return dataclasses.replace(self, outputs=outputs)


def check_scene_sections(scene: Scene, file: object = None) -> None:
    """Check a scene's ``"planner"`` and ``"flight"`` sections as a run would use them.

    The scene format leaves these sections to the planners and the flight (the scene
    layer does not know their settings); this applies each to its defaults, so that a
    scene file with a bad setting is rejected when it is loaded or validated, not when
    a run gets to it.

    Args:
        scene: The scene.
        file: The scene file it came from, for the message.

    Raises:
        SceneError: For a section of an unknown planner, an unknown setting or a bad
            value, named by its path in the file (``flight.guidance.min_speed``).
    """
    try:
        for name in scene.planner_overrides:
            try:
                get_spec(name)
            except ConfigError as err:
                raise ConfigError(f"planner.{name}: {err}") from None
            resolve_params(name, scene)
        scene_flight_config(scene)
    except ConfigError as err:
        raise SceneError("", str(err), file=file) from None


def resolve_checked_scene(text: str) -> Scene:
    """A built-in scene name or a scene file, with its planner and flight sections checked.

    Raises:
        UnknownNameError: For a name that is neither a built-in scene nor a file.
        SceneError: For an invalid scene file, a bad planner or flight setting in it
            included (the message names the file and the setting's path).
    """
    scene = resolve_scene(text)
    check_scene_sections(scene, file=None if is_builtin_name(text) else text)
    return scene
