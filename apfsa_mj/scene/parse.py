"""Reading, validating and writing scene files (the JSON interchange format).

:func:`scene_from_dict` checks every field and builds a :class:`~apfsa_mj.scene.Scene`
(:mod:`apfsa_mj.scene.model`); each broken rule is one :class:`~apfsa_mj.exceptions.SceneError`
naming the field path (:mod:`apfsa_mj.scene.validation`). Units are metres, seconds and
radians; ``z`` points up and the ground is ``z = 0``.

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

An optional ``"terrain"`` section makes the ground a heightfield (its format and checks:
:mod:`apfsa_mj.scene.terrain`); a tree's ``height`` is then measured from the ground at
its centre, while ``start``, ``goal``, sphere centres and ``bounds`` stay absolute.

Unknown top-level keys are ignored. apfsa-mj adds optional sections of its own:
``"energy": {"w_per_m", "w_max"}`` (J/m, J; eq. 5 of the paper), ``"speed": {"min", "max"}``
(m/s), ``"planner": {NAME: {PARAM: value}}`` (overrides of planner parameters, checked
by the planner),
``"flight": {SETTING: value}`` (flight settings by name or dotted path, nested objects
for groups: ``{"safety_margin_m": 0.5, "guidance": {"min_speed": 0.4}}``; the names and
values are checked by the flight, :func:`apfsa_mj.run.spec.check_scene_sections`) and
the disturbances of a flight
(:mod:`apfsa_mj.scene.disturbances`; every field optional)::

    "disturbances": {
        "wind": {"mean": [wx, wy, wz], "gust": m/s, "correlation_time": s,
                 "vertical_ratio": r, "drag_area": m^2, "air_density": kg/m^3,
                 "dryden": {"intensity": "light|moderate|severe" or "w20": m/s,
                            "altitude": m, "airspeed": m/s}},
        "noise": {"position": m, "velocity": m/s, "attitude": rad, "rate": rad/s,
                  "correlation_time": s},
        "motor_faults": [{"motor": 0, "thrust_scale": 0.7}],
        "payload": 0.2,
        "motor_lag": s,
        "linear_drag": N s/m}

The size and number limits of every field are :class:`~apfsa_mj.scene.limits.SceneLimits`.
"""

from __future__ import annotations

import json
import math
import os
import stat
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any, TypeGuard

import numpy as np

from apfsa_mj.constants import UAV_MOTORS
from apfsa_mj.exceptions import ConfigError, SceneError
from apfsa_mj.io import atomic_write_text
from apfsa_mj.scene.capacity import check_file_fits, check_obstacles_fit
from apfsa_mj.scene.disturbances import (
    DRYDEN_INTENSITIES,
    Disturbances,
    DrydenConfig,
    MotorFault,
    SensorNoiseConfig,
    WindConfig,
)
from apfsa_mj.scene.limits import SceneLimits
from apfsa_mj.scene.model import Cylinder, EnergyModel, MovingSphere, Scene, SpeedLimits, Sphere
from apfsa_mj.scene.motion import motion_from_dict
from apfsa_mj.scene.terrain import Terrain, check_covers, surface_distance_within, terrain_from_dict
from apfsa_mj.scene.validation import (
    at_most,
    fields,
    fmt,
    json_object,
    non_negative,
    number,
    positive,
    required,
    setting,
    vec3,
    vector,
)

__all__ = [
    "disturbances_from_dict",
    "load_scene",
    "save_scene",
    "scene_from_dict",
    "validated",
]

# Field names of apfsa-mj's own sections (the file format, not tunables).
DISTURBANCE_FIELDS = ("wind", "noise", "motor_faults", "payload", "motor_lag", "linear_drag")
WIND_FIELDS = (
    "mean", "gust", "correlation_time", "vertical_ratio", "drag_area", "air_density", "dryden",
)
DRYDEN_FIELDS = ("intensity", "w20", "altitude", "airspeed")
NOISE_FIELDS = ("position", "velocity", "attitude", "rate", "correlation_time")
MOTOR_FAULT_FIELDS = ("motor", "thrust_scale")


def _list(obj: Mapping[str, Any], key: str) -> list[Any]:
    value = obj.get(key, [])
    if not isinstance(value, list):
        raise SceneError(key, f"{fmt(value)} must be a list")
    return value


def _point(value: Any, path: str, limits: SceneLimits) -> tuple[float, float, float]:
    """A point of three finite coordinates, each within ``limits.max_coordinate_m``."""
    point = vec3(value, path)
    for i, (v, raw) in enumerate(zip(point, value, strict=True)):
        at_most(v, raw, f"{path}[{i}]", limits.max_coordinate_m, "largest coordinate, m")
    return point


def _length(value: Any, path: str, limits: SceneLimits) -> float:
    """A length > 0 and at most ``limits.max_length_m``."""
    return at_most(positive(value, path), value, path, limits.max_length_m, "largest length, m")


def _own_section(
    data: Mapping[str, Any], key: str, allowed: Sequence[str]
) -> Mapping[str, Any] | None:
    if key not in data:
        return None
    section = json_object(data[key], key)
    for name in section:
        if name not in allowed:
            raise SceneError(f"{key}.{name}", f"unknown field (allowed: {', '.join(allowed)})")
    return section


def _parse_wind(raw: Any, path: str, limits: SceneLimits) -> WindConfig:
    obj = fields(raw, path, WIND_FIELDS)
    d = WindConfig()
    air, air_what = limits.max_air_speed_mps, "largest wind speed, m/s"
    mean = d.mean
    if "mean" in obj:
        mean = vec3(obj["mean"], f"{path}.mean")
        for i, (v, r) in enumerate(zip(mean, obj["mean"], strict=True)):
            at_most(v, r, f"{path}.mean[{i}]", air, air_what)
    gust = non_negative(obj.get("gust", d.gust), f"{path}.gust")
    at_most(gust, obj.get("gust"), f"{path}.gust", air, air_what)
    tau = positive(obj.get("correlation_time", d.correlation_time), f"{path}.correlation_time")
    at_most(tau, obj.get("correlation_time"), f"{path}.correlation_time", limits.max_time_s,
            "longest correlation time, s")
    dryden = _parse_dryden(obj["dryden"], f"{path}.dryden", limits) if "dryden" in obj else None
    if dryden is not None and gust > 0.0:
        raise SceneError(f"{path}.dryden", "the gusts are either Gauss-Markov (gust > 0) or "
                         "Dryden, not both: drop one")
    return WindConfig(
        dryden=dryden,
        mean=mean,
        gust=gust,
        correlation_time=tau,
        vertical_ratio=non_negative(
            obj.get("vertical_ratio", d.vertical_ratio), f"{path}.vertical_ratio"
        ),
        drag_area=positive(obj.get("drag_area", d.drag_area), f"{path}.drag_area"),
        air_density=positive(obj.get("air_density", d.air_density), f"{path}.air_density"),
    )


def _parse_dryden(raw: Any, path: str, limits: SceneLimits) -> DrydenConfig:
    obj = fields(raw, path, DRYDEN_FIELDS)
    d = DrydenConfig()
    if "intensity" in obj and "w20" in obj:
        raise SceneError(f"{path}.w20", "give intensity or w20, not both")
    w20 = d.w20
    if "intensity" in obj:
        name = obj["intensity"]
        if not isinstance(name, str) or name not in DRYDEN_INTENSITIES:
            raise SceneError(f"{path}.intensity",
                             f"{fmt(name)} must be one of {', '.join(DRYDEN_INTENSITIES)}")
        w20 = DRYDEN_INTENSITIES[name]
    elif "w20" in obj:
        w20 = positive(obj["w20"], f"{path}.w20")
        at_most(w20, obj["w20"], f"{path}.w20", limits.max_air_speed_mps,
                "largest wind speed, m/s")
    altitude = _length(obj.get("altitude", d.altitude), f"{path}.altitude", limits)
    airspeed = positive(obj.get("airspeed", d.airspeed), f"{path}.airspeed")
    at_most(airspeed, obj.get("airspeed"), f"{path}.airspeed", limits.max_air_speed_mps,
            "largest wind speed, m/s")
    return DrydenConfig(w20=w20, altitude=altitude, airspeed=airspeed)


def _parse_noise(raw: Any, path: str, limits: SceneLimits) -> SensorNoiseConfig:
    obj = fields(raw, path, NOISE_FIELDS)
    values: dict[str, float] = {}
    for name in NOISE_FIELDS:
        value = non_negative(obj.get(name, 0.0), f"{path}.{name}")
        if name == "correlation_time":
            at_most(value, obj.get(name), f"{path}.{name}", limits.max_time_s,
                    "longest correlation time, s")
        else:
            at_most(value, obj.get(name), f"{path}.{name}", limits.max_noise, "largest noise")
        values[name] = value
    return SensorNoiseConfig(**values)


def _parse_motor_faults(raw: Any, path: str) -> tuple[MotorFault, ...]:
    if not isinstance(raw, list):
        raise SceneError(path, f"{fmt(raw)} must be a list")
    faults: list[MotorFault] = []
    for i, item in enumerate(raw):
        ipath = f"{path}[{i}]"
        obj = fields(item, ipath, MOTOR_FAULT_FIELDS)
        raw_motor = required(obj, "motor", ipath)
        motor = number(raw_motor, f"{ipath}.motor")
        if not motor.is_integer() or not 0 <= motor < len(UAV_MOTORS):
            raise SceneError(
                f"{ipath}.motor",
                f"{fmt(raw_motor)} must be a motor index 0..{len(UAV_MOTORS) - 1}",
            )
        if any(f.motor == int(motor) for f in faults):
            raise SceneError(f"{ipath}.motor", f"motor {int(motor)} has a fault already")
        scale = number(required(obj, "thrust_scale", ipath), f"{ipath}.thrust_scale")
        if not 0.0 <= scale <= 1.0:
            raise SceneError(
                f"{ipath}.thrust_scale", f"{fmt(obj['thrust_scale'])} must be in [0, 1]"
            )
        faults.append(MotorFault(motor=int(motor), thrust_scale=scale))
    return tuple(faults)


def _parse_disturbances(
    raw: Any, path: str = "disturbances", limits: SceneLimits | None = None
) -> Disturbances:
    """Validate the ``"disturbances"`` section (every part optional)."""
    lim = limits or SceneLimits()
    obj = fields(raw, path, DISTURBANCE_FIELDS)
    wind = _parse_wind(obj["wind"], f"{path}.wind", lim) if "wind" in obj else WindConfig()
    noise = (
        _parse_noise(obj["noise"], f"{path}.noise", lim) if "noise" in obj
        else SensorNoiseConfig()
    )
    faults = (
        _parse_motor_faults(obj["motor_faults"], f"{path}.motor_faults")
        if "motor_faults" in obj
        else ()
    )
    motor_lag = non_negative(obj.get("motor_lag", 0.0), f"{path}.motor_lag")
    at_most(motor_lag, obj.get("motor_lag"), f"{path}.motor_lag", 10.0,
            "slowest motor, s")
    linear_drag = non_negative(obj.get("linear_drag", 0.0), f"{path}.linear_drag")
    at_most(linear_drag, obj.get("linear_drag"), f"{path}.linear_drag", 1000.0,
            "largest drag coefficient, N s/m")
    payload = number(obj.get("payload", 0.0), f"{path}.payload")
    if payload <= -1.0:
        raise SceneError(
            f"{path}.payload",
            f"{fmt(obj['payload'])} must be > -1 (a fraction of the mass; the mass stays positive)",
        )
    try:
        return Disturbances(
            wind=wind, noise=noise, motor_faults=faults, payload_mass_error=payload,
            motor_lag=motor_lag, linear_drag=linear_drag,
        )
    except ConfigError as err:  # pragma: no cover - the checks above come first
        raise SceneError(path, str(err)) from None


def disturbances_from_dict(data: Any, limits: SceneLimits | None = None) -> Disturbances:
    """Validate a ``"disturbances"`` section on its own (e.g. from a separate file).

    Raises:
        SceneError: Naming the field path, e.g. ``disturbances.wind.gust: -1.0 must be >= 0``.
    """
    return _parse_disturbances(data, limits=limits)


def _parse_cylinder(raw: Any, path: str, limits: SceneLimits) -> Cylinder:
    obj = json_object(raw, path)
    raw_center = required(obj, "center", path)
    cx, cy = vector(raw_center, f"{path}.center", 2)
    for i, v in enumerate((cx, cy)):
        at_most(v, raw_center[i], f"{path}.center[{i}]", limits.max_coordinate_m,
                "largest coordinate, m")
    return Cylinder(
        center=(cx, cy),
        radius=_length(required(obj, "radius", path), f"{path}.radius", limits),
        height=_length(required(obj, "height", path), f"{path}.height", limits),
    )


def _plain_length(value: Any) -> TypeGuard[float | int]:
    """Whether ``value`` is a finite float, or a not too large int, > 0 (fast path only)."""
    return _plain_number(value) and value > 0.0


def _parse_cylinders(items: list[Any], limits: SceneLimits) -> tuple[Cylinder, ...]:
    """Every tree of ``"cylinders"``; a fast path for well-formed entries.

    An entry that is a plain object with a two-number centre and a positive radius and
    height, all within ``limits``, is built directly (40,000 trees load in a fraction of a
    second); anything else goes through :func:`_parse_cylinder`, which names the field
    that is wrong.
    """
    reach = limits.max_coordinate_m
    longest = limits.max_length_m
    out: list[Cylinder] = []
    append = out.append
    for i, raw in enumerate(items):
        if type(raw) is dict:
            center = raw.get("center")
            radius = raw.get("radius")
            height = raw.get("height")
            if (
                type(center) is list
                and len(center) == 2
                and _plain_number(center[0])
                and _plain_number(center[1])
                and _plain_length(radius)
                and _plain_length(height)
                and -reach <= center[0] <= reach
                and -reach <= center[1] <= reach
                and radius <= longest
                and height <= longest
            ):
                append(
                    Cylinder(
                        center=(float(center[0]), float(center[1])),
                        radius=float(radius),
                        height=float(height),
                    )
                )
                continue
        append(_parse_cylinder(raw, f"cylinders[{i}]", limits))
    return tuple(out)


def _plain_number(value: Any) -> TypeGuard[float | int]:
    """Whether ``value`` is a finite float or an int of at most 2^53 (not a boolean)."""
    kind = type(value)
    if kind is float:
        return -math.inf < value < math.inf
    return kind is int and -(2**53) <= value <= 2**53


def _parse_sphere(raw: Any, path: str, limits: SceneLimits) -> Sphere:
    obj = json_object(raw, path)
    return Sphere(
        center=_point(required(obj, "center", path), f"{path}.center", limits),
        radius=_length(required(obj, "radius", path), f"{path}.radius", limits),
    )


def _parse_moving_sphere(raw: Any, path: str, limits: SceneLimits) -> MovingSphere:
    obj = json_object(raw, path)
    motion = motion_from_dict(required(obj, "motion", path), f"{path}.motion")
    motion.check_limits(f"{path}.motion", limits)
    return MovingSphere(
        center=_point(required(obj, "center", path), f"{path}.center", limits),
        radius=_length(required(obj, "radius", path), f"{path}.radius", limits),
        motion=motion,
    )


def _check_free(scene: Scene, point: np.ndarray, label: str) -> None:
    """Raise if ``point`` is outside bounds or inside an inflated obstacle."""
    if np.any(point < scene.lower) or np.any(point > scene.upper):
        raise SceneError(label, f"{fmt(point.tolist())} must lie inside bounds")
    r = scene.uav_radius
    if scene.cylinders:
        # Vectorised pre-selection (with slack for numpy's hypot), then the exact test.
        centers = scene.cylinder_centers
        radial = np.hypot(point[0] - centers[:, 0], point[1] - centers[:, 1])
        maybe = (radial < scene.cylinder_radii + r + 1e-6) & (
            point[2] < scene.cylinder_heights + r + 1e-6
        )
        for i in np.flatnonzero(maybe).tolist():
            c = scene.cylinders[i]
            radial_i = math.hypot(point[0] - c.center[0], point[1] - c.center[1])
            if radial_i < c.radius + r and point[2] < c.top + r:
                raise SceneError(
                    label,
                    f"{fmt(point.tolist())} must lie outside cylinders[{i}] inflated by "
                    "uav_radius",
                )
    terrain = scene.terrain
    if terrain is not None:
        ground = terrain.height_at(float(point[0]), float(point[1]))
        if point[2] < ground:
            raise SceneError(label, f"{fmt(point.tolist())} lies below the ground ({ground:.3f} m)")
        if surface_distance_within(terrain, point, r) < r:
            raise SceneError(
                label, f"{fmt(point.tolist())} must be at least uav_radius = {r} from the ground"
            )
    for i, s in enumerate(scene.spheres):
        if np.linalg.norm(point - np.asarray(s.center)) < s.radius + r:
            raise SceneError(
                label,
                f"{fmt(point.tolist())} must lie outside spheres[{i}] inflated by uav_radius",
            )
    for i, m in enumerate(scene.moving_spheres):
        if np.linalg.norm(point - m.center_at(0.0)) < m.radius + r:
            raise SceneError(
                label,
                f"{fmt(point.tolist())} must lie outside moving_spheres[{i}] at t = 0 "
                "inflated by uav_radius",
            )


def _on_terrain(
    terrain: Terrain, cylinders: tuple[Cylinder, ...], spheres: tuple[Sphere, ...]
) -> tuple[Cylinder, ...]:
    """Trees standing on ``terrain`` (ground and base filled in); spheres checked above it."""
    for i, sphere in enumerate(spheres):
        ground = terrain.height_at(sphere.center[0], sphere.center[1])
        if sphere.center[2] < ground:
            raise SceneError(
                f"spheres[{i}].center",
                f"{fmt(list(sphere.center))} lies below the ground ({ground:.3f} m)",
            )
    if not cylinders:
        return cylinders
    centers = np.array([c.center for c in cylinders], dtype=float)
    grounds = terrain.height(centers[:, 0], centers[:, 1]).tolist()
    return tuple(
        Cylinder(
            center=c.center, radius=c.radius, height=c.height, ground=g,
            base=min(g, terrain.lowest_under_disc(c.center[0], c.center[1], c.radius)),
        )
        for c, g in zip(cylinders, grounds, strict=True)
    )


def scene_from_dict(
    data: Any,
    *,
    default_name: str = "scene",
    limits: SceneLimits | None = None,
    base_dir: str | os.PathLike[str] | None = None,
) -> Scene:
    """Validate a scene in the interchange format and build a :class:`Scene`.

    Args:
        data: The decoded JSON value. Its ``"terrain"`` may also be a
            :class:`~apfsa_mj.scene.terrain.Terrain` (a scene built in code, re-checked
            against the bounds).
        default_name: Name used when the file has no ``name``.
        limits: The size and number limits (:mod:`apfsa_mj.scene.limits`; default
            :class:`~apfsa_mj.scene.limits.SceneLimits`).
        base_dir: Where a terrain's ``elevation_file`` is looked for (the scene file's
            folder; None: the working directory).

    Returns:
        The validated scene.

    Raises:
        SceneError: Naming the field path, the value and the broken rule, e.g.
            ``cylinders[3].radius: -1.0 must be > 0``.
    """
    lim = limits or SceneLimits()
    if not isinstance(data, dict):
        raise SceneError("", f"top level must be a JSON object, got {type(data).__name__}")
    name = data.get("name", default_name)
    if not isinstance(name, str) or not name.strip():
        raise SceneError("name", f"{fmt(name)} must be a non-empty string")

    raw_bounds = required(data, "bounds", "")
    if not isinstance(raw_bounds, list) or len(raw_bounds) != 2:
        raise SceneError("bounds", f"{fmt(raw_bounds)} must be [[x0, y0, z0], [x1, y1, z1]]")
    lo = _point(raw_bounds[0], "bounds[0]", lim)
    hi = _point(raw_bounds[1], "bounds[1]", lim)
    for axis, (a, b) in enumerate(zip(lo, hi, strict=True)):
        if not a < b:
            raise SceneError(f"bounds[0][{axis}]", f"{a} must be < bounds[1][{axis}] = {b}")
        if b - a > lim.max_extent_m:
            raise SceneError(
                f"bounds[1][{axis}]",
                f"{fmt(raw_bounds[1][axis])} is {b - a:g} m from bounds[0][{axis}]; a side "
                f"of bounds must be <= {lim.max_extent_m:g} m (largest scene)",
            )

    uav_radius = number(required(data, "uav_radius", ""), "uav_radius")
    if uav_radius < 0.0:
        raise SceneError("uav_radius", f"{fmt(data['uav_radius'])} must be >= 0")
    at_most(uav_radius, data["uav_radius"], "uav_radius", lim.max_length_m, "largest length, m")
    start = _point(required(data, "start", ""), "start", lim)
    goal = _point(required(data, "goal", ""), "goal", lim)

    terrain: Terrain | None = None
    if "terrain" in data:
        raw_terrain = data["terrain"]
        if isinstance(raw_terrain, Terrain):
            terrain = check_covers(raw_terrain, (lo, hi), "terrain")
        else:
            terrain = terrain_from_dict(raw_terrain, (lo, hi), base_dir)

    raw_lists = {key: _list(data, key) for key in ("cylinders", "spheres", "moving_spheres")}
    count = sum(len(items) for items in raw_lists.values())
    if count > lim.max_obstacles:
        raise SceneError(
            "", f"{count} obstacles (cylinders, spheres and moving_spheres) must be at most "
            f"{lim.max_obstacles} (largest scene)"
        )
    check_obstacles_fit(count, "cylinders")
    cylinders = _parse_cylinders(raw_lists["cylinders"], lim)
    spheres = tuple(
        _parse_sphere(s, f"spheres[{i}]", lim) for i, s in enumerate(raw_lists["spheres"])
    )
    movers = tuple(
        _parse_moving_sphere(m, f"moving_spheres[{i}]", lim)
        for i, m in enumerate(raw_lists["moving_spheres"])
    )
    if terrain is not None:
        cylinders = _on_terrain(terrain, cylinders, spheres)

    energy = EnergyModel()
    section = _own_section(data, "energy", ("w_per_m", "w_max"))
    if section is not None:
        energy = EnergyModel(
            w_per_m=positive(section.get("w_per_m", energy.w_per_m), "energy.w_per_m"),
            w_max=positive(section.get("w_max", energy.w_max), "energy.w_max"),
        )
    speed = SpeedLimits()
    section = _own_section(data, "speed", ("min", "max"))
    if section is not None:
        speed = SpeedLimits(
            min=positive(section.get("min", speed.min), "speed.min"),
            max=positive(section.get("max", speed.max), "speed.max"),
        )
        if speed.min < lim.min_speed_mps:
            raise SceneError(
                "speed.min", f"{fmt(section.get('min'))} must be >= {lim.min_speed_mps:g} "
                "(slowest cruise, m/s)"
            )
        at_most(speed.max, section.get("max"), "speed.max", lim.max_speed_mps,
                "fastest cruise, m/s")
        if speed.min > speed.max:
            raise SceneError("speed.min", f"{speed.min} must be <= speed.max = {speed.max}")

    overrides: dict[str, dict[str, Any]] = {}
    if "planner" in data:
        for planner, params in json_object(data["planner"], "planner").items():
            ppath = f"planner.{planner}"
            overrides[planner] = {
                key: setting(value, f"{ppath}.{key}")
                for key, value in json_object(params, ppath).items()
            }

    flight: dict[str, Any] = {}
    if "flight" in data:
        flight = {
            key: setting(value, f"flight.{key}")
            for key, value in json_object(data["flight"], "flight").items()
        }
    disturbances = (
        _parse_disturbances(data["disturbances"], limits=lim)
        if "disturbances" in data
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
        terrain=terrain,
    )
    _check_free(scene, scene.start_array, "start")
    _check_free(scene, scene.goal_array, "goal")
    return scene


def validated(scene: Scene) -> Scene:
    """Run ``scene`` (built in code) through the file format's validation.

    Raises:
        SceneError: As :func:`scene_from_dict` would for the same content.
    """
    data = scene.to_dict()
    if scene.terrain is not None:
        data["terrain"] = scene.terrain  # already checked; not turned into lists again
    return scene_from_dict(data, default_name=scene.name)


def _reject_constant(token: str) -> float:
    raise ValueError(f"{token} is not allowed, numbers must be finite")


_FILE_KINDS = (
    (stat.S_ISFIFO, "a FIFO"),
    (stat.S_ISCHR, "a character device"),
    (stat.S_ISBLK, "a block device"),
    (stat.S_ISSOCK, "a socket"),
)


def _read_scene_file(file: Path, limits: SceneLimits) -> str:
    """The text of the regular file ``file``, read whole, at most ``max_file_bytes`` long.

    The file is checked before it is read (a FIFO would block, a device never end), and
    opened without blocking and checked again, so that nothing swapped in between the
    two can make the read hang or run without end.

    Raises:
        SceneError: For a missing file, a directory, anything that is not a regular
            file, a file over the size limit, or one that cannot be read or decoded.
    """
    try:
        info = os.stat(file)
    except FileNotFoundError:
        raise SceneError("", "no such file", file=file) from None
    except OSError as err:
        raise SceneError("", f"cannot read ({err.strerror or type(err).__name__})",
                         file=file) from None
    if stat.S_ISDIR(info.st_mode):
        raise SceneError("", "is a directory, not a scene file", file=file)
    cap = limits.max_file_bytes

    def refuse(mode: int, size: int) -> None:
        for test, kind in _FILE_KINDS:
            if test(mode):
                raise SceneError("", f"is {kind}, not a regular file (a scene file is read "
                                 "whole)", file=file)
        if not stat.S_ISREG(mode):
            raise SceneError("", "is not a regular file", file=file)
        if size > cap:
            raise SceneError("", f"is {size} bytes; a scene file must be at most {cap} bytes "
                             "(largest scene file)", file=file)

    refuse(info.st_mode, info.st_size)
    check_file_fits(file)  # and the memory to parse it
    try:
        fd = os.open(file, os.O_RDONLY | os.O_NONBLOCK | getattr(os, "O_CLOEXEC", 0))
    except OSError as err:
        raise SceneError("", f"cannot read ({err.strerror or type(err).__name__})",
                         file=file) from None
    try:
        opened = os.fstat(fd)
        refuse(opened.st_mode, opened.st_size)
        with os.fdopen(fd, "rb") as handle:
            fd = -1
            raw = handle.read(cap + 1)
    except OSError as err:
        raise SceneError("", f"cannot read ({err.strerror or type(err).__name__})",
                         file=file) from None
    finally:
        if fd >= 0:
            os.close(fd)
    if len(raw) > cap:
        raise SceneError("", f"is over {cap} bytes; a scene file must be at most {cap} bytes "
                         "(largest scene file)", file=file)
    try:
        return raw.decode("utf-8")
    except UnicodeDecodeError:
        raise SceneError("", "cannot read (UnicodeDecodeError)", file=file) from None


def load_scene(path: str | os.PathLike[str], limits: SceneLimits | None = None) -> Scene:
    """Read and validate a scene file.

    Args:
        path: The scene file: a regular file of at most ``limits.max_file_bytes``.
        limits: The limits (:class:`~apfsa_mj.scene.limits.SceneLimits` by default).

    Raises:
        SceneError: For a missing file, a directory, a FIFO, a device or anything else
            that is not a regular file, a file over the size limit, unreadable or
            non-JSON content, a non-object top level, or any broken field rule (see
            :func:`scene_from_dict`).
    """
    lim = limits or SceneLimits()
    file = Path(path)
    text = _read_scene_file(file, lim)
    try:
        data = json.loads(text, parse_constant=_reject_constant)
    except json.JSONDecodeError as err:
        raise SceneError(
            "", f"not valid JSON ({err.msg} at line {err.lineno})", file=file
        ) from None
    except ValueError as err:  # NaN / Infinity literals, integers of more than 4300 digits
        raise SceneError("", f"not valid JSON ({err})", file=file) from None
    except RecursionError:
        raise SceneError("", "not valid JSON (nested too deeply)", file=file) from None
    try:
        return scene_from_dict(data, default_name=file.stem, limits=lim, base_dir=file.parent)
    except SceneError as err:
        raise SceneError(err.path, err.message, file=file) from None


def save_scene(scene: Scene, path: str | os.PathLike[str]) -> None:
    """Write ``scene`` as JSON (atomically).

    A terrain that came from an ``elevation_file`` is written by that name: the file
    must be beside the saved scene too.
    """
    atomic_write_text(path, json.dumps(scene.to_dict(), indent=2) + "\n")
