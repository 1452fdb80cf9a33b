"""What the agent observes, and the Gymnasium spaces of the observations and actions.

An observation has these parts (the names of the ``Dict`` observation, and of the
slices of the flat one, in this order; :func:`observation_layout`):

=====================  =======  ================================================
part                   size     content
=====================  =======  ================================================
``position_error``     3        measured position minus the goal [m], world frame
``velocity``           3        measured velocity [m/s], world frame
``attitude``           4        measured attitude quaternion ``(w, x, y, z)``
``body_rates``         3        measured body rates [rad/s], body frame
``lidar``              N        range along each lidar beam [m], in
                                ``[0, max_range_m]`` (:mod:`apfsa_mj.sim.lidar`)
``obstacles``          5 K      the K nearest obstacles by clearance, each
                                ``(dx, dy, dz, radius, present)``: the relative
                                position [m] of the tree axis point at the UAV's
                                height (its top when the UAV is above it) or of
                                the sphere's centre, the radius [m], and 1 for a
                                filled slot (0 and zeros beyond the obstacles in
                                range); only with ``nearest_obstacles = K > 0``
=====================  =======  ================================================

"Measured" is what the guidance and the PD see: the true state, or with sensor noise
(:mod:`apfsa_mj.scene.disturbances`) the noisy measurement of the next guidance tick.
The lidar and the obstacle list use the true state, as MuJoCo's sensors do.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np
from gymnasium import spaces

from apfsa_mj.envs.config import EnvConfig
from apfsa_mj.geometry import cylinder_distance, sphere_distance
from apfsa_mj.scene import Scene
from controllers.vehicle import STATE_BODY_RATES, STATE_POSITION, STATE_QUATERNION, STATE_VELOCITY

__all__ = [
    "OBSTACLE_FIELDS",
    "STATE_PARTS",
    "action_space",
    "flat_observation",
    "nearest_obstacles",
    "observation_dict",
    "observation_layout",
    "observation_space",
    "write_state_part",
]

# The state part of an observation: (name, size).
STATE_PARTS: tuple[tuple[str, int], ...] = (
    ("position_error", 3),
    ("velocity", 3),
    ("attitude", 4),
    ("body_rates", 3),
)
OBSTACLE_FIELDS = ("dx", "dy", "dz", "radius", "present")

_DTYPE = np.float32
_STATE_SIZE = sum(size for _, size in STATE_PARTS)


def observation_layout(config: EnvConfig) -> dict[str, slice]:
    """The slice of each part (see the module docstring) in the flat observation."""
    sizes = [*STATE_PARTS, ("lidar", config.observe.lidar.beams)]
    k = config.observe.nearest_obstacles
    if k:
        sizes.append(("obstacles", len(OBSTACLE_FIELDS) * k))
    layout: dict[str, slice] = {}
    start = 0
    for name, size in sizes:
        layout[name] = slice(start, start + size)
        start += size
    return layout


def _box(low: float, high: float, shape: tuple[int, ...]) -> spaces.Box:
    return spaces.Box(low=low, high=high, shape=shape, dtype=_DTYPE)


def observation_space(config: EnvConfig) -> spaces.Space:
    """The flat ``Box`` or the ``Dict`` of the observations of ``config``."""
    lidar = config.observe.lidar
    k = config.observe.nearest_obstacles
    parts: dict[str, spaces.Space[Any]] = {
        "position_error": _box(-math.inf, math.inf, (3,)),
        "velocity": _box(-math.inf, math.inf, (3,)),
        "attitude": _box(-1.0, 1.0, (4,)),
        "body_rates": _box(-math.inf, math.inf, (3,)),
        "lidar": _box(0.0, lidar.max_range_m, (lidar.beams,)),
    }
    if k:
        low = np.tile(np.array([-math.inf, -math.inf, -math.inf, 0.0, 0.0], _DTYPE), (k, 1))
        high = np.tile(np.array([math.inf, math.inf, math.inf, math.inf, 1.0], _DTYPE), (k, 1))
        parts["obstacles"] = spaces.Box(low=low, high=high, dtype=_DTYPE)
    if config.observation == "dict":
        return spaces.Dict(parts)
    boxes = [p for p in parts.values() if isinstance(p, spaces.Box)]
    low = np.concatenate([p.low.reshape(-1) for p in boxes])
    high = np.concatenate([p.high.reshape(-1) for p in boxes])
    return spaces.Box(low=low, high=high, dtype=_DTYPE)


def action_space(config: EnvConfig, max_speed: float, max_yaw_rate: float) -> spaces.Box:
    """The action ``Box``.

    ``"velocity"``: ``(vx, vy, vz, yaw_rate)`` in ``[-max_speed, max_speed]`` [m/s] and
    ``[-max_yaw_rate, max_yaw_rate]`` [rad/s]; ``"velocity_stop"``: those and the stop
    point's offset ``(sx, sy, sz)`` in ``[-stop_offset_max_m, stop_offset_max_m]`` [m];
    ``"motors"``: four rotor commands in ``[-1, 1]``.
    """
    if config.action == "motors":
        return spaces.Box(low=-1.0, high=1.0, shape=(4,), dtype=_DTYPE)
    limits = [max_speed, max_speed, max_speed, max_yaw_rate]
    if config.action == "velocity_stop":
        limits += [config.stop_offset_max_m] * 3
    bound = np.array(limits, dtype=_DTYPE)
    return spaces.Box(low=-bound, high=bound, dtype=_DTYPE)


def nearest_obstacles(
    scene: Scene,
    position: np.ndarray,
    mover_positions: np.ndarray,
    k: int,
    max_range_m: float,
) -> np.ndarray:
    """The ``k`` nearest obstacles of the UAV at ``position``, shape (k, 5).

    Rows ``(dx, dy, dz, radius, present)`` sorted by clearance (signed distance to the
    surface [m]); trees are represented by the point of their axis nearest the UAV,
    spheres (no-fly and moving, these at ``mover_positions``) by their centre.
    Obstacles farther than ``max_range_m`` from the surface are left out; empty rows are
    zeros.
    """
    p = np.asarray(position, dtype=float).reshape(1, 3)
    rows: list[np.ndarray] = []
    dists: list[np.ndarray] = []
    if scene.cylinders:
        centers = scene.cylinder_centers
        heights = scene.cylinder_heights
        axis_z = np.clip(p[0, 2], 0.0, heights)
        rel = np.column_stack(
            [centers[:, 0] - p[0, 0], centers[:, 1] - p[0, 1], axis_z - p[0, 2]]
        )
        rows.append(np.column_stack([rel, scene.cylinder_radii]))
        dists.append(cylinder_distance(p, centers, scene.cylinder_radii, heights)[0])
    if scene.spheres:
        rel = scene.sphere_centers - p
        rows.append(np.column_stack([rel, scene.sphere_radii]))
        dists.append(sphere_distance(p, scene.sphere_centers, scene.sphere_radii)[0])
    if scene.moving_spheres:
        movers = np.asarray(mover_positions, dtype=float).reshape(-1, 3)
        rows.append(np.column_stack([movers - p, scene.mover_radii]))
        dists.append(sphere_distance(p, movers, scene.mover_radii)[0])
    out = np.zeros((k, 5))
    if not rows:
        return out
    table = np.concatenate(rows)
    dist = np.concatenate(dists)
    near = np.flatnonzero(dist <= max_range_m)
    if len(near) > k:
        near = near[np.argpartition(dist[near], k - 1)[:k]]
    near = near[np.argsort(dist[near], kind="stable")]
    out[: len(near), :4] = table[near]
    out[: len(near), 4] = 1.0
    return out


def flat_observation(
    seen: list[float],
    goal: list[float],
    lidar: np.ndarray,
    obstacles: np.ndarray | None,
    layout: Mapping[str, slice],
) -> np.ndarray:
    """The flat observation (float32, the parts in ``layout``) from the measured flat state.

    The plain assembly of the parts (the environment writes the lidar's readings
    straight into its observation instead; the tests compare the two).
    """
    out = np.empty(max(part.stop for part in layout.values()), dtype=_DTYPE)
    write_state_part(out, seen, goal)
    out[layout["lidar"]] = lidar
    if obstacles is not None:
        out[layout["obstacles"]] = obstacles.reshape(-1)
    return out


def write_state_part(out: np.ndarray, seen: list[float], goal: list[float]) -> None:
    """The state parts of a flat observation into its first 13 entries.

    They lead the layout in ``STATE_PARTS``' order (:func:`observation_layout`): one
    assignment from one list (this runs at every environment step).
    """
    x, y, z = seen[STATE_POSITION]
    out[:_STATE_SIZE] = [
        x - goal[0], y - goal[1], z - goal[2], *seen[STATE_VELOCITY],
        *seen[STATE_QUATERNION], *seen[STATE_BODY_RATES],
    ]


def observation_dict(
    flat: np.ndarray, layout: Mapping[str, slice], obstacles: int
) -> dict[str, np.ndarray]:
    """The ``Dict`` observation: the parts of the flat one (obstacles as (K, 5))."""
    parts = {name: flat[part].copy() for name, part in layout.items()}
    if "obstacles" in parts:
        parts["obstacles"] = parts["obstacles"].reshape(obstacles, len(OBSTACLE_FIELDS))
    return parts
