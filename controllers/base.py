"""The one controller interface of the flight loop.

A controller turns the vehicle's state and a reference (position, velocity, heading and
optionally a feed-forward acceleration, the heading's rate and its acceleration) into
actuator commands, once per control period.
The flight loop calls :meth:`Controller.update_flat` with the flat 13-float state (see
:mod:`controllers.vehicle`); tests and notebooks may use :meth:`Controller.update` with
:class:`~controllers.vehicle.VehicleState` and :class:`~controllers.cascaded_pd.Reference`.
A controller may keep state between calls (an integral); :meth:`Controller.reset`
forgets it.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Protocol, runtime_checkable

import numpy as np

from controllers.cascaded_pd import Reference
from controllers.vehicle import VehicleParams, VehicleState

__all__ = ["Controller"]


@runtime_checkable
class Controller(Protocol):
    """What the flight loop needs of a controller.

    Attributes:
        vehicle: The parameters it was built for (actuator limits included).
        period_s: Time between two calls [s].
    """

    vehicle: VehicleParams
    period_s: float

    def reset(self) -> None:
        """Forget everything learned since construction (a new flight)."""

    def update(self, state: VehicleState, reference: Reference) -> np.ndarray:
        """Actuator commands [ctrl units], shape (rotors,), within the vehicle's range."""
        ...

    def update_flat(
        self,
        state: Sequence[float],
        ref_position: Sequence[float],
        ref_velocity: Sequence[float],
        ref_yaw: float,
        ref_acceleration: Sequence[float] | None = None,
        ref_yaw_rate: float = 0.0,
        ref_yaw_accel: float = 0.0,
    ) -> list[float]:
        """Actuator commands from the flat 13-float state (the flight loop's fast path)."""
        ...
