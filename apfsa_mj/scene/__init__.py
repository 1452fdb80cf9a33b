"""Scenes: the obstacle world a UAV plans and flies through, and its JSON interchange format.

A scene is a box ``bounds`` that the UAV centre must stay inside, a start and a goal,
trees (vertical cylinders standing on the ground, ``z`` in ``[0, h]``), static no-fly
spheres, and moving spheres whose centre follows a motion law. Units are metres, seconds
and radians; ``z`` points up and the ground is ``z = 0``.

The JSON format is shared with other tools, so its fields are read exactly as written::

    {"name": str,                                   # optional
     "bounds": [[x0, y0, z0], [x1, y1, z1]],
     "uav_radius": 0.3,
     "start": [x, y, z], "goal": [x, y, z],
     "cylinders": [{"center": [x, y], "radius": r, "height": h}],
     "spheres": [{"center": [x, y, z], "radius": r}],
     "moving_spheres": [{"center": [x, y, z], "radius": r,
         "motion": {"type": "sinusoid", "direction": [ux, uy, uz],
                    "amplitude": A, "omega": w, "phase": p}}]}

Unknown top-level keys are ignored. apfsa-mj adds optional sections of its own:
``"energy": {"w_per_m", "w_max"}`` (J/m, J; eq. 5 of the paper), ``"speed": {"min", "max"}``
(m/s), ``"planner": {NAME: {PARAM: value}}`` (overrides of planner parameters),
``"flight": {"safety_margin_m": m}`` (flight settings; the clearance [m] that planning
and guidance keep beyond ``uav_radius``) and the disturbances of a flight
(:mod:`apfsa_mj.scene.disturbances`; every field optional)::

    "disturbances": {
        "wind": {"mean": [wx, wy, wz], "gust": m/s, "correlation_time": s,
                 "vertical_ratio": r, "drag_area": m^2, "air_density": kg/m^3},
        "noise": {"position": m, "velocity": m/s, "attitude": rad, "rate": rad/s,
                  "correlation_time": s},
        "motor_faults": [{"motor": 0, "thrust_scale": 0.7}],
        "payload": 0.2}
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path
from typing import Any

import numpy as np

from apfsa_mj.constants import UAV_MOTORS
from apfsa_mj.exceptions import ConfigError, SceneError
from apfsa_mj.io import atomic_write_text
from apfsa_mj.scene.disturbances import Disturbances, MotorFault, SensorNoiseConfig, WindConfig

Vec3 = tuple[float, float, float]

MOTION_TYPES = ("sinusoid",)
# Field names of apfsa-mj's own sections (the file format, not tunables).
FLIGHT_FIELDS = ("safety_margin_m",)
DISTURBANCE_FIELDS = ("wind", "noise", "motor_faults", "payload")
WIND_FIELDS = ("mean", "gust", "correlation_time", "vertical_ratio", "drag_area", "air_density")
NOISE_FIELDS = ("position", "velocity", "attitude", "rate", "correlation_time")
MOTOR_FAULT_FIELDS = ("motor", "thrust_scale")


@dataclass(frozen=True)
class Cylinder:
    """A tree: a solid vertical cylinder on the ground.

    Attributes:
        center: Axis position ``(x, y)`` [m].
        radius: Radius [m], > 0.
        height: Height [m], > 0; the tree occupies ``z`` in ``[0, height]``.
    """

    center: tuple[float, float]
    radius: float
    height: float


@dataclass(frozen=True)
class Sphere:
    """A static no-fly zone: a sphere the UAV must not enter.

    Attributes:
        center: Centre ``(x, y, z)`` [m].
        radius: Radius [m], > 0.
    """

    center: Vec3
    radius: float


@dataclass(frozen=True)
class SinusoidMotion:
    """Motion law ``c(t) = c0 + A sin(w t + p) u / |u|``.

    Attributes:
        direction: Direction ``u`` of the oscillation (any non-zero length).
        amplitude: Amplitude ``A`` [m], > 0.
        omega: Angular frequency ``w`` [rad/s].
        phase: Phase ``p`` [rad].
    """

    direction: Vec3
    amplitude: float
    omega: float
    phase: float = 0.0

    @cached_property
    def unit_direction(self) -> np.ndarray:
        """``u / |u|`` as a float array of shape (3,)."""
        u = np.asarray(self.direction, dtype=float)
        return u / np.linalg.norm(u)

    def offset(self, t: float | np.ndarray) -> np.ndarray:
        """Displacement from the rest centre at time(s) ``t`` [s]; shape ``(..., 3)``."""
        s = self.amplitude * np.sin(self.omega * np.asarray(t, dtype=float) + self.phase)
        return np.multiply.outer(s, self.unit_direction)

    def velocity(self, t: float | np.ndarray) -> np.ndarray:
        """Velocity ``A w cos(w t + p) u / |u|`` [m/s] at time(s) ``t``."""
        angle = self.omega * np.asarray(t, dtype=float) + self.phase
        s = self.amplitude * self.omega * np.cos(angle)
        return np.multiply.outer(s, self.unit_direction)


@dataclass(frozen=True)
class MovingSphere:
    """Another flying object: a sphere whose centre follows ``motion``.

    Attributes:
        center: Rest centre ``c0`` [m].
        radius: Radius [m], > 0.
        motion: Its motion law.
    """

    center: Vec3
    radius: float
    motion: SinusoidMotion

    def center_at(self, t: float | np.ndarray) -> np.ndarray:
        """Centre at time(s) ``t`` [s]; shape ``(3,)`` or ``(len(t), 3)``."""
        return np.asarray(self.center, dtype=float) + self.motion.offset(t)


@dataclass(frozen=True)
class EnergyModel:
    """The paper's energy model, eq. (5): ``sum(ds * dw) <= W_max``.

    Attributes:
        w_per_m: Energy used per metre of path ``dw`` [J/m]. The default, 40 J/m, is a
            1.3 kg quadrotor drawing about 200 W at 5 m/s.
        w_max: Energy capacity ``W_max`` [J]. The default, 200 kJ, is about a 4S
            3.7 Ah battery used down to 20 %.
    """

    w_per_m: float = 40.0
    w_max: float = 200_000.0


@dataclass(frozen=True)
class SpeedLimits:
    """Speed range ``[v_min, v_max]`` of the UAV [m/s] (paper, Section II-A)."""

    min: float = 1.0
    max: float = 5.0


@dataclass(frozen=True)
class Scene:
    """A validated scene. Build one with :func:`scene_from_dict` or :func:`load_scene`.

    Attributes:
        bounds: ``((x0, y0, z0), (x1, y1, z1))`` [m], the box the UAV centre stays in.
        uav_radius: Radius [m] by which obstacles are inflated for clearance.
        start: Start position [m].
        goal: Goal position [m].
        cylinders: Trees.
        spheres: Static no-fly zones.
        moving_spheres: Moving objects.
        name: Human-readable name.
        energy: Energy model (eq. 5).
        speed: Speed limits.
        planner_overrides: ``{planner: {parameter: value}}`` from the scene file.
        flight_overrides: ``{setting: value}`` of the flight (``"flight"`` section), e.g.
            ``{"safety_margin_m": 0.5}``.
        disturbances: Wind, sensor noise and vehicle faults of a flight.
    """

    bounds: tuple[Vec3, Vec3]
    uav_radius: float
    start: Vec3
    goal: Vec3
    cylinders: tuple[Cylinder, ...] = ()
    spheres: tuple[Sphere, ...] = ()
    moving_spheres: tuple[MovingSphere, ...] = ()
    name: str = "scene"
    energy: EnergyModel = field(default_factory=EnergyModel)
    speed: SpeedLimits = field(default_factory=SpeedLimits)
    planner_overrides: Mapping[str, Mapping[str, float]] = field(default_factory=dict)
    flight_overrides: Mapping[str, float] = field(default_factory=dict)
    disturbances: Disturbances = field(default_factory=Disturbances.none)

    # --- numpy views for vectorised geometry (computed once) ---
    @cached_property
    def lower(self) -> np.ndarray:
        """Lower corner of ``bounds`` [m], shape (3,)."""
        return np.asarray(self.bounds[0], dtype=float)

    @cached_property
    def upper(self) -> np.ndarray:
        """Upper corner of ``bounds`` [m], shape (3,)."""
        return np.asarray(self.bounds[1], dtype=float)

    @cached_property
    def start_array(self) -> np.ndarray:
        """Start position [m], shape (3,)."""
        return np.asarray(self.start, dtype=float)

    @cached_property
    def goal_array(self) -> np.ndarray:
        """Goal position [m], shape (3,)."""
        return np.asarray(self.goal, dtype=float)

    @cached_property
    def cylinder_centers(self) -> np.ndarray:
        """Tree axes ``(x, y)`` [m], shape (N, 2)."""
        return np.array([c.center for c in self.cylinders], dtype=float).reshape(-1, 2)

    @cached_property
    def cylinder_radii(self) -> np.ndarray:
        """Tree radii [m], shape (N,)."""
        return np.array([c.radius for c in self.cylinders], dtype=float)

    @cached_property
    def cylinder_heights(self) -> np.ndarray:
        """Tree heights [m], shape (N,)."""
        return np.array([c.height for c in self.cylinders], dtype=float)

    @cached_property
    def sphere_centers(self) -> np.ndarray:
        """No-fly sphere centres [m], shape (M, 3)."""
        return np.array([s.center for s in self.spheres], dtype=float).reshape(-1, 3)

    @cached_property
    def sphere_radii(self) -> np.ndarray:
        """No-fly sphere radii [m], shape (M,)."""
        return np.array([s.radius for s in self.spheres], dtype=float)

    @cached_property
    def mover_rest_centers(self) -> np.ndarray:
        """Moving-sphere rest centres [m], shape (K, 3)."""
        return np.array([m.center for m in self.moving_spheres], dtype=float).reshape(-1, 3)

    @cached_property
    def mover_radii(self) -> np.ndarray:
        """Moving-sphere radii [m], shape (K,)."""
        return np.array([m.radius for m in self.moving_spheres], dtype=float)

    @cached_property
    def _mover_laws(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        units = np.array(
            [m.motion.unit_direction for m in self.moving_spheres], dtype=float
        ).reshape(-1, 3)
        amp = np.array([m.motion.amplitude for m in self.moving_spheres], dtype=float)
        omega = np.array([m.motion.omega for m in self.moving_spheres], dtype=float)
        phase = np.array([m.motion.phase for m in self.moving_spheres], dtype=float)
        return units, amp, omega, phase

    def mover_centers(self, t: float) -> np.ndarray:
        """Centres of all moving spheres at time ``t`` [s], shape (K, 3)."""
        units, amp, omega, phase = self._mover_laws
        return self.mover_rest_centers + (amp * np.sin(omega * t + phase))[:, None] * units

    def mover_velocities(self, t: float) -> np.ndarray:
        """Velocities of all moving spheres at time ``t`` [s], shape (K, 3) [m/s]."""
        units, amp, omega, phase = self._mover_laws
        return (amp * omega * np.cos(omega * t + phase))[:, None] * units

    @property
    def size(self) -> np.ndarray:
        """Extent ``(l_x, l_y, l_z)`` of ``bounds`` [m]."""
        return self.upper - self.lower

    @property
    def straight_line_length(self) -> float:
        """Distance from start to goal [m]."""
        return float(np.linalg.norm(self.goal_array - self.start_array))

    @property
    def obstacle_count(self) -> int:
        """Number of obstacles of every kind."""
        return len(self.cylinders) + len(self.spheres) + len(self.moving_spheres)

    def to_dict(self) -> dict[str, Any]:
        """The scene in the JSON interchange format (plus apfsa-mj's own sections)."""
        out: dict[str, Any] = {
            "name": self.name,
            "bounds": [list(self.bounds[0]), list(self.bounds[1])],
            "uav_radius": self.uav_radius,
            "start": list(self.start),
            "goal": list(self.goal),
            "cylinders": [
                {"center": list(c.center), "radius": c.radius, "height": c.height}
                for c in self.cylinders
            ],
            "spheres": [{"center": list(s.center), "radius": s.radius} for s in self.spheres],
            "moving_spheres": [
                {
                    "center": list(m.center),
                    "radius": m.radius,
                    "motion": {
                        "type": "sinusoid",
                        "direction": list(m.motion.direction),
                        "amplitude": m.motion.amplitude,
                        "omega": m.motion.omega,
                        "phase": m.motion.phase,
                    },
                }
                for m in self.moving_spheres
            ],
            "energy": {"w_per_m": self.energy.w_per_m, "w_max": self.energy.w_max},
            "speed": {"min": self.speed.min, "max": self.speed.max},
        }
        if self.planner_overrides:
            out["planner"] = {k: dict(v) for k, v in self.planner_overrides.items()}
        if self.flight_overrides:
            out["flight"] = dict(self.flight_overrides)
        if self.disturbances != Disturbances.none():
            out["disturbances"] = self.disturbances.to_dict()
        return out


# ----------------------------------------------------------------------------------------
# Validation
# ----------------------------------------------------------------------------------------


def _fmt(value: Any) -> str:
    """Short rendering of a JSON value for an error message."""
    text = json.dumps(value) if _jsonable(value) else repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


def _jsonable(value: Any) -> bool:
    try:
        json.dumps(value, allow_nan=True)
    except (TypeError, ValueError):
        return False
    return True


def _number(value: Any, path: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise SceneError(path, f"{_fmt(value)} must be a number")
    number = float(value)
    if not math.isfinite(number):
        raise SceneError(path, f"{_fmt(value)} must be finite")
    return number


def _positive(value: Any, path: str) -> float:
    number = _number(value, path)
    if number <= 0.0:
        raise SceneError(path, f"{_fmt(value)} must be > 0")
    return number


def _vector(value: Any, path: str, length: int) -> tuple[float, ...]:
    if not isinstance(value, list) or len(value) != length:
        raise SceneError(path, f"{_fmt(value)} must be a list of {length} numbers")
    return tuple(_number(v, f"{path}[{i}]") for i, v in enumerate(value))


def _vec3(value: Any, path: str) -> Vec3:
    x, y, z = _vector(value, path, 3)
    return (x, y, z)


def _object(value: Any, path: str) -> Mapping[str, Any]:
    if not isinstance(value, dict):
        raise SceneError(path, f"{_fmt(value)} must be an object")
    return value


def _require(obj: Mapping[str, Any], key: str, path: str) -> Any:
    if key not in obj:
        where = f"{path}.{key}" if path else key
        raise SceneError(where, "missing (required)")
    return obj[key]


def _list(obj: Mapping[str, Any], key: str) -> list[Any]:
    value = obj.get(key, [])
    if not isinstance(value, list):
        raise SceneError(key, f"{_fmt(value)} must be a list")
    return value


def _own_section(
    data: Mapping[str, Any], key: str, allowed: Sequence[str]
) -> Mapping[str, Any] | None:
    if key not in data:
        return None
    section = _object(data[key], key)
    for name in section:
        if name not in allowed:
            raise SceneError(f"{key}.{name}", f"unknown field (allowed: {', '.join(allowed)})")
    return section


def _non_negative(value: Any, path: str) -> float:
    number = _number(value, path)
    if number < 0.0:
        raise SceneError(path, f"{_fmt(value)} must be >= 0")
    return number


def _fields(value: Any, path: str, allowed: Sequence[str]) -> Mapping[str, Any]:
    """``value`` as an object whose keys are all in ``allowed``."""
    obj = _object(value, path)
    for name in obj:
        if name not in allowed:
            raise SceneError(f"{path}.{name}", f"unknown field (allowed: {', '.join(allowed)})")
    return obj


def _parse_wind(raw: Any, path: str) -> WindConfig:
    obj = _fields(raw, path, WIND_FIELDS)
    d = WindConfig()
    return WindConfig(
        mean=_vec3(obj["mean"], f"{path}.mean") if "mean" in obj else d.mean,
        gust=_non_negative(obj.get("gust", d.gust), f"{path}.gust"),
        correlation_time=_positive(
            obj.get("correlation_time", d.correlation_time), f"{path}.correlation_time"
        ),
        vertical_ratio=_non_negative(
            obj.get("vertical_ratio", d.vertical_ratio), f"{path}.vertical_ratio"
        ),
        drag_area=_positive(obj.get("drag_area", d.drag_area), f"{path}.drag_area"),
        air_density=_positive(obj.get("air_density", d.air_density), f"{path}.air_density"),
    )


def _parse_noise(raw: Any, path: str) -> SensorNoiseConfig:
    obj = _fields(raw, path, NOISE_FIELDS)
    return SensorNoiseConfig(
        **{name: _non_negative(obj.get(name, 0.0), f"{path}.{name}") for name in NOISE_FIELDS}
    )


def _parse_motor_faults(raw: Any, path: str) -> tuple[MotorFault, ...]:
    if not isinstance(raw, list):
        raise SceneError(path, f"{_fmt(raw)} must be a list")
    faults: list[MotorFault] = []
    for i, item in enumerate(raw):
        ipath = f"{path}[{i}]"
        obj = _fields(item, ipath, MOTOR_FAULT_FIELDS)
        raw_motor = _require(obj, "motor", ipath)
        motor = _number(raw_motor, f"{ipath}.motor")
        if not motor.is_integer() or not 0 <= motor < len(UAV_MOTORS):
            raise SceneError(
                f"{ipath}.motor",
                f"{_fmt(raw_motor)} must be a motor index 0..{len(UAV_MOTORS) - 1}",
            )
        if any(f.motor == int(motor) for f in faults):
            raise SceneError(f"{ipath}.motor", f"motor {int(motor)} has a fault already")
        scale = _number(_require(obj, "thrust_scale", ipath), f"{ipath}.thrust_scale")
        if not 0.0 <= scale <= 1.0:
            raise SceneError(f"{ipath}.thrust_scale", f"{_fmt(obj['thrust_scale'])} must be "
                             "in [0, 1]")
        faults.append(MotorFault(motor=int(motor), thrust_scale=scale))
    return tuple(faults)


def _parse_disturbances(raw: Any, path: str = "disturbances") -> Disturbances:
    """Validate the ``"disturbances"`` section (every part optional)."""
    obj = _fields(raw, path, DISTURBANCE_FIELDS)
    wind = _parse_wind(obj["wind"], f"{path}.wind") if "wind" in obj else WindConfig()
    noise = _parse_noise(obj["noise"], f"{path}.noise") if "noise" in obj else SensorNoiseConfig()
    faults = (
        _parse_motor_faults(obj["motor_faults"], f"{path}.motor_faults")
        if "motor_faults" in obj
        else ()
    )
    payload = _number(obj.get("payload", 0.0), f"{path}.payload")
    if payload <= -1.0:
        raise SceneError(f"{path}.payload", f"{_fmt(obj['payload'])} must be > -1 "
                         "(a fraction of the mass; the mass stays positive)")
    try:
        return Disturbances(wind=wind, noise=noise, motor_faults=faults,
                            payload_mass_error=payload)
    except ConfigError as err:  # pragma: no cover - the checks above come first
        raise SceneError(path, str(err)) from None


def disturbances_from_dict(data: Any) -> Disturbances:
    """Validate a ``"disturbances"`` section on its own (e.g. from a separate file).

    Raises:
        SceneError: Naming the field path, e.g. ``disturbances.wind.gust: -1.0 must be >= 0``.
    """
    return _parse_disturbances(data)


def _parse_cylinder(raw: Any, path: str) -> Cylinder:
    obj = _object(raw, path)
    cx, cy = _vector(_require(obj, "center", path), f"{path}.center", 2)
    return Cylinder(
        center=(cx, cy),
        radius=_positive(_require(obj, "radius", path), f"{path}.radius"),
        height=_positive(_require(obj, "height", path), f"{path}.height"),
    )


def _parse_sphere(raw: Any, path: str) -> Sphere:
    obj = _object(raw, path)
    return Sphere(
        center=_vec3(_require(obj, "center", path), f"{path}.center"),
        radius=_positive(_require(obj, "radius", path), f"{path}.radius"),
    )


def _parse_moving_sphere(raw: Any, path: str) -> MovingSphere:
    obj = _object(raw, path)
    center = _vec3(_require(obj, "center", path), f"{path}.center")
    radius = _positive(_require(obj, "radius", path), f"{path}.radius")
    mpath = f"{path}.motion"
    motion = _object(_require(obj, "motion", path), mpath)
    kind = _require(motion, "type", mpath)
    if kind not in MOTION_TYPES:
        raise SceneError(
            f"{mpath}.type", f"{_fmt(kind)} is not a known motion type ({', '.join(MOTION_TYPES)})"
        )
    direction = _vec3(_require(motion, "direction", mpath), f"{mpath}.direction")
    if math.hypot(*direction) == 0.0:
        raise SceneError(f"{mpath}.direction", f"{_fmt(list(direction))} must be non-zero")
    law = SinusoidMotion(
        direction=direction,
        amplitude=_positive(_require(motion, "amplitude", mpath), f"{mpath}.amplitude"),
        omega=_number(_require(motion, "omega", mpath), f"{mpath}.omega"),
        phase=_number(motion.get("phase", 0.0), f"{mpath}.phase"),
    )
    return MovingSphere(center=center, radius=radius, motion=law)


def _check_free(scene: Scene, point: np.ndarray, label: str) -> None:
    """Raise if ``point`` is outside bounds or inside an inflated obstacle."""
    if np.any(point < scene.lower) or np.any(point > scene.upper):
        raise SceneError(label, f"{_fmt(point.tolist())} must lie inside bounds")
    r = scene.uav_radius
    for i, c in enumerate(scene.cylinders):
        radial = math.hypot(point[0] - c.center[0], point[1] - c.center[1])
        if radial < c.radius + r and point[2] < c.height + r:
            raise SceneError(
                label,
                f"{_fmt(point.tolist())} must lie outside cylinders[{i}] inflated by uav_radius",
            )
    for i, s in enumerate(scene.spheres):
        if np.linalg.norm(point - np.asarray(s.center)) < s.radius + r:
            raise SceneError(
                label,
                f"{_fmt(point.tolist())} must lie outside spheres[{i}] inflated by uav_radius",
            )
    for i, m in enumerate(scene.moving_spheres):
        if np.linalg.norm(point - m.center_at(0.0)) < m.radius + r:
            raise SceneError(
                label,
                f"{_fmt(point.tolist())} must lie outside moving_spheres[{i}] at t = 0 "
                "inflated by uav_radius",
            )


def scene_from_dict(data: Any, *, default_name: str = "scene") -> Scene:
    """Validate a scene in the interchange format and build a :class:`Scene`.

    Args:
        data: The decoded JSON value.
        default_name: Name used when the file has no ``name``.

    Returns:
        The validated scene.

    Raises:
        SceneError: Naming the field path, the value and the broken rule, e.g.
            ``cylinders[3].radius: -1.0 must be > 0``.
    """
    if not isinstance(data, dict):
        raise SceneError("", f"top level must be a JSON object, got {type(data).__name__}")
    name = data.get("name", default_name)
    if not isinstance(name, str) or not name.strip():
        raise SceneError("name", f"{_fmt(name)} must be a non-empty string")

    raw_bounds = _require(data, "bounds", "")
    if not isinstance(raw_bounds, list) or len(raw_bounds) != 2:
        raise SceneError("bounds", f"{_fmt(raw_bounds)} must be [[x0, y0, z0], [x1, y1, z1]]")
    lo = _vec3(raw_bounds[0], "bounds[0]")
    hi = _vec3(raw_bounds[1], "bounds[1]")
    for axis, (a, b) in enumerate(zip(lo, hi, strict=True)):
        if not a < b:
            raise SceneError(f"bounds[0][{axis}]", f"{a} must be < bounds[1][{axis}] = {b}")

    uav_radius = _number(_require(data, "uav_radius", ""), "uav_radius")
    if uav_radius < 0.0:
        raise SceneError("uav_radius", f"{_fmt(data['uav_radius'])} must be >= 0")
    start = _vec3(_require(data, "start", ""), "start")
    goal = _vec3(_require(data, "goal", ""), "goal")

    cylinders = tuple(
        _parse_cylinder(c, f"cylinders[{i}]") for i, c in enumerate(_list(data, "cylinders"))
    )
    spheres = tuple(
        _parse_sphere(s, f"spheres[{i}]") for i, s in enumerate(_list(data, "spheres"))
    )
    movers = tuple(
        _parse_moving_sphere(m, f"moving_spheres[{i}]")
        for i, m in enumerate(_list(data, "moving_spheres"))
    )

    energy = EnergyModel()
    section = _own_section(data, "energy", ("w_per_m", "w_max"))
    if section is not None:
        energy = EnergyModel(
            w_per_m=_positive(section.get("w_per_m", energy.w_per_m), "energy.w_per_m"),
            w_max=_positive(section.get("w_max", energy.w_max), "energy.w_max"),
        )
    speed = SpeedLimits()
    section = _own_section(data, "speed", ("min", "max"))
    if section is not None:
        speed = SpeedLimits(
            min=_positive(section.get("min", speed.min), "speed.min"),
            max=_positive(section.get("max", speed.max), "speed.max"),
        )
        if speed.min > speed.max:
            raise SceneError("speed.min", f"{speed.min} must be <= speed.max = {speed.max}")

    overrides: dict[str, dict[str, float]] = {}
    if "planner" in data:
        for planner, params in _object(data["planner"], "planner").items():
            ppath = f"planner.{planner}"
            overrides[planner] = {
                key: _number(value, f"{ppath}.{key}")
                for key, value in _object(params, ppath).items()
            }

    flight: dict[str, float] = {}
    section = _own_section(data, "flight", FLIGHT_FIELDS)
    if section is not None:
        flight = {key: _non_negative(value, f"flight.{key}") for key, value in section.items()}
    disturbances = (
        _parse_disturbances(data["disturbances"]) if "disturbances" in data
        else Disturbances.none()
    )

    scene = Scene(
        bounds=(lo, hi),
        uav_radius=uav_radius,
        start=start,
        goal=goal,
        cylinders=cylinders,
        spheres=spheres,
        moving_spheres=movers,
        name=name,
        energy=energy,
        speed=speed,
        planner_overrides=overrides,
        flight_overrides=flight,
        disturbances=disturbances,
    )
    _check_free(scene, scene.start_array, "start")
    _check_free(scene, scene.goal_array, "goal")
    return scene


def with_margin(scene: Scene, margin: float) -> Scene:
    """``scene`` with obstacles inflated by a further safety ``margin`` [m].

    Planners and guidance that plan against the returned scene keep at least ``margin``
    more clearance than the UAV's bounding radius. The result is not re-validated: a
    start or goal within ``margin`` of an obstacle is the planner's problem to report.
    """
    if margin == 0.0:
        return scene
    return dataclasses.replace(scene, uav_radius=scene.uav_radius + margin)


def validated(scene: Scene) -> Scene:
    """Run ``scene`` (built in code) through the file format's validation.

    Raises:
        SceneError: As :func:`scene_from_dict` would for the same content.
    """
    return scene_from_dict(scene.to_dict(), default_name=scene.name)


def _reject_constant(token: str) -> float:
    raise ValueError(f"{token} is not allowed, numbers must be finite")


def load_scene(path: str | os.PathLike[str]) -> Scene:
    """Read and validate a scene file.

    Raises:
        SceneError: For a missing file, a directory, unreadable or non-JSON content, a
            non-object top level, or any broken field rule (see :func:`scene_from_dict`).
    """
    file = Path(path)
    if not file.exists():
        raise SceneError("", "no such file", file=file)
    if file.is_dir():
        raise SceneError("", "is a directory, not a scene file", file=file)
    try:
        text = file.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as err:
        raise SceneError("", f"cannot read ({err.__class__.__name__})", file=file) from None
    try:
        data = json.loads(text, parse_constant=_reject_constant)
    except json.JSONDecodeError as err:
        raise SceneError(
            "", f"not valid JSON ({err.msg} at line {err.lineno})", file=file
        ) from None
    except ValueError as err:  # NaN / Infinity literals
        raise SceneError("", f"not valid JSON ({err})", file=file) from None
    except RecursionError:
        raise SceneError("", "not valid JSON (nested too deeply)", file=file) from None
    try:
        return scene_from_dict(data, default_name=file.stem)
    except SceneError as err:
        raise SceneError(err.path, err.message, file=file) from None


def save_scene(scene: Scene, path: str | os.PathLike[str]) -> None:
    """Write ``scene`` as JSON (atomically)."""
    atomic_write_text(path, json.dumps(scene.to_dict(), indent=2) + "\n")
