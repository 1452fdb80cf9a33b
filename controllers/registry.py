"""Registry of controllers: every controller behind :class:`~controllers.base.Controller`.

A controller is built by name with :func:`make_controller` from the vehicle, the control
period and its own frozen gains dataclass (defaults when None). The contract tests run
over every entry of :data:`CONTROLLERS`.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from controllers.base import Controller
from controllers.cascaded_pd import CascadedPD, PDGains
from controllers.vehicle import VehicleParams

__all__ = ["CONTROLLERS", "ControllerSpec", "controller_names", "make_controller"]


@dataclass(frozen=True)
class ControllerSpec:
    """A registered controller.

    Attributes:
        name: Registry name.
        summary: One line for listings.
        factory: ``factory(vehicle, gains, period_s)`` builds it.
        gains_class: Its frozen gains dataclass (``gains_class()`` are the defaults).
    """

    name: str
    summary: str
    factory: Callable[[VehicleParams, Any, float], Controller]
    gains_class: type[Any]


def _cascaded_pd(vehicle: VehicleParams, gains: Any, period_s: float) -> Controller:
    return CascadedPD(vehicle, gains, period_s=period_s)


CONTROLLERS: dict[str, ControllerSpec] = {
    spec.name: spec
    for spec in (
        ControllerSpec(
            "cascaded_pd",
            "cascaded position PD with a bounded vertical integral, geometric attitude PD, "
            "thrust-first mixer",
            _cascaded_pd,
            PDGains,
        ),
    )
}


def controller_names() -> list[str]:
    """Registered controller names."""
    return list(CONTROLLERS)


def make_controller(
    name: str, vehicle: VehicleParams, *, period_s: float, gains: Any = None
) -> Controller:
    """Build the controller ``name`` for ``vehicle``.

    Args:
        name: A key of :data:`CONTROLLERS`.
        vehicle: The vehicle's parameters.
        period_s: Control period [s], > 0.
        gains: An instance of the controller's gains class; None for its defaults.

    Raises:
        KeyError: For an unknown name (the message lists the known ones).
        TypeError: When ``gains`` is not of the controller's gains class.
    """
    try:
        spec = CONTROLLERS[name]
    except KeyError:
        raise KeyError(f"unknown controller {name!r} (known: {', '.join(CONTROLLERS)})") from None
    if gains is None:
        gains = spec.gains_class()
    if not isinstance(gains, spec.gains_class):
        raise TypeError(
            f"{name}: gains must be {spec.gains_class.__name__}, not {type(gains).__name__}"
        )
    return spec.factory(vehicle, gains, period_s)
