"""Motion laws of the moving spheres: where a mover is at time ``t``, how fast, how far.

One law exists, the sinusoid ``c(t) = c0 + A sin(w t + p) u / |u|`` (rest centre ``c0``,
amplitude ``A`` [m], angular frequency ``w`` [rad/s], phase ``p`` [rad], direction
``u``). Every caller (the scene, the exact checker, the potential fields, the flight's
planning view, the figures and the scenarios) asks the law through the methods below
and never writes the formula itself:

* :meth:`SinusoidMotion.offset` and :meth:`SinusoidMotion.velocity`, vectorised over
  times (numpy), and :meth:`SinusoidMotion.offset_scalar`, in plain floats for the
  planners' inner loops;
* :class:`MoverMotions`, the laws of many movers side by side (vectorised over movers
  and times), which :attr:`apfsa_mj.scene.Scene.mover_motions` holds;
* :attr:`SinusoidMotion.max_speed` and :attr:`SinusoidMotion.max_excursion`, bounds
  for culling and inflation, and :meth:`SinusoidMotion.swept_segment`, the segment the
  centre sweeps;
* :meth:`SinusoidMotion.check_limits`, the scene format's limits on the law
  (:class:`~apfsa_mj.scene.limits.SceneLimits`: amplitude, angular frequency, speed).

The scalar methods use :func:`math.sin`, the vectorised ones :func:`numpy.sin` (the two
may differ in the last bit, so each caller keeps the one it has always used).

A second law is one edit here: a frozen dataclass with the same methods, its entry in
:data:`MOTION_LAWS` and in :data:`MotionLaw`, and its case in :class:`MoverMotions`.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from functools import cached_property
from typing import Any, ClassVar

import numpy as np

from apfsa_mj.exceptions import SceneError
from apfsa_mj.scene.limits import SceneLimits
from apfsa_mj.scene.validation import (
    at_most,
    fmt,
    json_object,
    number,
    positive,
    required,
    vec3,
)
from apfsa_mj.scene.vector import Vec3

__all__ = ["MOTION_LAWS", "MotionLaw", "MoverMotions", "SinusoidMotion", "motion_from_dict"]


@dataclass(frozen=True)
class SinusoidMotion:
    """Motion law ``c(t) = c0 + A sin(w t + p) u / |u|``.

    Attributes:
        direction: Direction ``u`` of the oscillation (any non-zero length).
        amplitude: Amplitude ``A`` [m], > 0.
        omega: Angular frequency ``w`` [rad/s].
        phase: Phase ``p`` [rad].
    """

    type_name: ClassVar[str] = "sinusoid"

    direction: Vec3
    amplitude: float
    omega: float
    phase: float = 0.0

    @cached_property
    def unit_direction(self) -> np.ndarray:
        """``u / |u|`` as a float array of shape (3,)."""
        u = np.asarray(self.direction, dtype=float)
        return u / np.linalg.norm(u)

    @cached_property
    def _unit(self) -> Vec3:
        ux, uy, uz = (float(v) for v in self.unit_direction)
        return ux, uy, uz

    def offset(self, t: float | np.ndarray) -> np.ndarray:
        """Displacement from the rest centre at time(s) ``t`` [s] [m]; shape ``(..., 3)``."""
        s = self.amplitude * np.sin(self.omega * np.asarray(t, dtype=float) + self.phase)
        return np.multiply.outer(s, self.unit_direction)

    def offset_scalar(self, t: float) -> Vec3:
        """:meth:`offset` at one time ``t`` [s], in plain floats (with :func:`math.sin`)."""
        s = self.amplitude * math.sin(self.omega * t + self.phase)
        ux, uy, uz = self._unit
        return s * ux, s * uy, s * uz

    def velocity(self, t: float | np.ndarray) -> np.ndarray:
        """Velocity ``A w cos(w t + p) u / |u|`` [m/s] at time(s) ``t``; shape ``(..., 3)``."""
        angle = self.omega * np.asarray(t, dtype=float) + self.phase
        s = self.amplitude * self.omega * np.cos(angle)
        return np.multiply.outer(s, self.unit_direction)

    @property
    def max_speed(self) -> float:
        """Largest speed the centre reaches, ``|A w|`` [m/s]."""
        return abs(self.amplitude * self.omega)

    @property
    def max_excursion(self) -> float:
        """Largest distance of the centre from its rest position, ``A`` [m]."""
        return self.amplitude

    def swept_segment(self, center: Sequence[float]) -> tuple[np.ndarray, np.ndarray]:
        """Ends ``c0 -/+ A u / |u|`` [m] of the segment swept from rest centre ``center``."""
        c0 = np.asarray(center, dtype=float)
        return c0 - self.amplitude * self.unit_direction, c0 + self.amplitude * self.unit_direction

    def check_limits(self, path: str, limits: SceneLimits) -> None:
        """Check the law against the scene format's ``limits`` (the law is at ``path``).

        The amplitude is a length (``max_length_m``), ``|w|`` at most ``max_omega``
        and the top speed ``A |w|`` at most ``max_mover_speed``.

        Raises:
            SceneError: Naming the field and the limit.
        """
        at_most(self.amplitude, self.amplitude, f"{path}.amplitude", limits.max_length_m,
                "largest length, m")
        at_most(self.omega, self.omega, f"{path}.omega", limits.max_omega,
                "largest angular frequency, rad/s")
        if self.max_speed > limits.max_mover_speed:
            raise SceneError(
                f"{path}.omega",
                f"{fmt(self.omega)} with amplitude {fmt(self.amplitude)} gives a top speed of "
                f"{self.max_speed:g} m/s; it must be <= {limits.max_mover_speed:g} m/s "
                "(fastest mover)",
            )

    def to_dict(self) -> dict[str, Any]:
        """The law in the scene file format (``"motion"`` of a moving sphere)."""
        return {
            "type": self.type_name,
            "direction": list(self.direction),
            "amplitude": self.amplitude,
            "omega": self.omega,
            "phase": self.phase,
        }

    @classmethod
    def from_dict(cls, obj: Mapping[str, Any], path: str) -> SinusoidMotion:
        """Validate the fields of a ``"sinusoid"`` motion object found at ``path``.

        Raises:
            SceneError: Naming the field, e.g. ``...motion.amplitude: -2 must be > 0``.
        """
        direction = vec3(required(obj, "direction", path), f"{path}.direction")
        if math.hypot(*direction) == 0.0:
            raise SceneError(f"{path}.direction", f"{fmt(list(direction))} must be non-zero")
        return cls(
            direction=direction,
            amplitude=positive(required(obj, "amplitude", path), f"{path}.amplitude"),
            omega=number(required(obj, "omega", path), f"{path}.omega"),
            phase=number(obj.get("phase", 0.0), f"{path}.phase"),
        )


MotionLaw = SinusoidMotion
"""Any motion law of a moving sphere (a union once there is more than one)."""

MOTION_LAWS: dict[str, type[SinusoidMotion]] = {SinusoidMotion.type_name: SinusoidMotion}
"""Motion laws by their ``"type"`` in the scene file."""


def motion_from_dict(raw: Any, path: str) -> MotionLaw:
    """Validate a ``"motion"`` object (found at ``path``) and build its law.

    Raises:
        SceneError: For a non-object, a missing or unknown ``type`` or a broken field.
    """
    obj = json_object(raw, path)
    kind = required(obj, "type", path)
    law = MOTION_LAWS.get(kind) if isinstance(kind, str) else None
    if law is None:
        raise SceneError(
            f"{path}.type", f"{fmt(kind)} is not a known motion type ({', '.join(MOTION_LAWS)})"
        )
    return law.from_dict(obj, path)


@dataclass(frozen=True)
class MoverMotions:
    """The motion laws of ``K`` movers side by side, vectorised over movers and times.

    Build it with :meth:`of`; a scene keeps its own as
    :attr:`apfsa_mj.scene.Scene.mover_motions`.

    Attributes:
        units: Unit directions ``u / |u|``, shape (K, 3).
        amplitudes: ``A`` [m], shape (K,).
        omegas: ``w`` [rad/s], shape (K,).
        phases: ``p`` [rad], shape (K,).
    """

    units: np.ndarray
    amplitudes: np.ndarray
    omegas: np.ndarray
    phases: np.ndarray

    @classmethod
    def of(cls, laws: Sequence[MotionLaw]) -> MoverMotions:
        """Stack the laws of the movers, in order."""
        return cls(
            units=np.array([m.unit_direction for m in laws], dtype=float).reshape(-1, 3),
            amplitudes=np.array([m.amplitude for m in laws], dtype=float),
            omegas=np.array([m.omega for m in laws], dtype=float),
            phases=np.array([m.phase for m in laws], dtype=float),
        )

    def offsets(self, t: float | np.ndarray) -> np.ndarray:
        """Displacements [m] from the rest centres at time ``t`` [s].

        Args:
            t: One time, or times of shape (N,).

        Returns:
            Shape (K, 3) for one time, (N, K, 3) for N times.
        """
        s = self.amplitudes * np.sin(np.multiply.outer(t, self.omegas) + self.phases)
        return s[..., None] * self.units

    def velocities(self, t: float | np.ndarray) -> np.ndarray:
        """Velocities [m/s] at time ``t`` [s]; shapes as :meth:`offsets`."""
        s = self.amplitudes * self.omegas * np.cos(np.multiply.outer(t, self.omegas) + self.phases)
        return s[..., None] * self.units

    @property
    def max_speeds(self) -> np.ndarray:
        """Largest speed of each mover [m/s], shape (K,)."""
        return np.abs(self.amplitudes * self.omegas)

    @property
    def max_speed(self) -> float:
        """Largest speed of any mover [m/s] (0 without movers)."""
        return float(self.max_speeds.max()) if len(self.amplitudes) else 0.0

    @property
    def max_excursions(self) -> np.ndarray:
        """Largest distance of each centre from its rest position [m], shape (K,)."""
        return self.amplitudes.copy()
