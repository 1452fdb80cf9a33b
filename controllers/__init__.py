"""Flight controllers for the apfsa-mj quadrotor (pure numpy, no simulator imports).

* :mod:`controllers.vehicle`: :class:`VehicleParams` (mass, inertia, rotors, limits) and
  :class:`VehicleState` (position, velocity, quaternion, body rates).
* :mod:`controllers.mixer`: :class:`Mixer`, allocation-matrix inverse with thrust-first
  saturation.
* :mod:`controllers.cascaded_pd`: :class:`CascadedPD`, position PD -> thrust vector ->
  geometric attitude PD -> torques -> motors, with :class:`PDGains` and
  :class:`Reference`.
* :mod:`controllers.compiled`: the numba twin of the cascaded PD's command path (the
  same commands, bit for bit), used when numba is installed.
* :mod:`controllers.base`: :class:`Controller`, the interface the flight loop uses.
* :mod:`controllers.registry`: :data:`CONTROLLERS` and :func:`make_controller`.
"""

from controllers.base import Controller
from controllers.cascaded_pd import CascadedPD, ControlOutput, PDGains, Reference
from controllers.mixer import Mixer, MixResult
from controllers.registry import CONTROLLERS, controller_names, make_controller
from controllers.vehicle import VehicleParams, VehicleState

__all__ = [
    "CONTROLLERS",
    "CascadedPD",
    "ControlOutput",
    "Controller",
    "MixResult",
    "Mixer",
    "PDGains",
    "Reference",
    "VehicleParams",
    "VehicleState",
    "controller_names",
    "make_controller",
]
