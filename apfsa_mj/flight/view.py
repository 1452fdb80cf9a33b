"""The scene as planning and guidance see it: obstacles inflated by the safety margin."""

from __future__ import annotations

import dataclasses

import numpy as np

from apfsa_mj.flight.config import FlightConfig
from apfsa_mj.geometry.terrain import terrain_index
from apfsa_mj.scene import Scene, with_margin


def planning_view(scene: Scene, config: FlightConfig) -> Scene:
    """The scene as planning and guidance see it.

    Obstacles are inflated, and the bounds shrunk, by the safety margin
    ``config.safety_margin_m`` [m] (never so far that the start or the goal is cut off);
    moving spheres are inflated by their reach ``A |w| tau`` over
    ``tau = config.mover_horizon_s`` [s] (or dropped when ``config.ignore_movers``);
    the floor ``config.min_agl_m`` [m] becomes the view's ``floor_m`` (the planners'
    bound and the fields' repulsion from the ground), or, over a terrain, raises the
    terrain by it (:func:`terrain_lift`).
    """
    view = with_margin(scene, config.safety_margin_m)
    if config.safety_margin_m > 0:
        # Keep the margin from the faces of the bounds too, but never cut off the start
        # or the goal.
        m = config.safety_margin_m
        ends = np.stack([scene.start_array, scene.goal_array])
        lo = np.minimum(scene.lower + m, ends.min(axis=0))
        hi = np.maximum(scene.upper - m, ends.max(axis=0))
        view = dataclasses.replace(view, bounds=(tuple(lo.tolist()), tuple(hi.tolist())))
    if config.min_agl_m > 0 and view.terrain is not None:
        lift = terrain_lift(view, config.min_agl_m)
        if lift > 0.0:
            view = dataclasses.replace(view, terrain=view.terrain.raised(lift))
    elif config.min_agl_m > 0:
        view = dataclasses.replace(view, floor_m=config.floor(scene))
    if config.ignore_movers:
        return dataclasses.replace(view, moving_spheres=())
    if config.mover_horizon_s > 0 and view.moving_spheres:
        tau = config.mover_horizon_s
        movers = tuple(
            dataclasses.replace(m, radius=m.radius + m.motion.max_speed * tau)
            for m in view.moving_spheres
        )
        view = dataclasses.replace(view, moving_spheres=movers)
    return view


def terrain_lift(view: Scene, min_agl_m: float) -> float:
    """How far [m] planning raises the terrain of ``view``: ``min_agl_m``, or less.

    Raising the surface by ``d`` brings it at most ``d`` closer to any point, so a lift
    below the start's and the goal's clearance to the terrain (in ``view``, 1 mm kept)
    leaves both free; 0 without terrain.
    """
    index = terrain_index(view)
    if index is None or min_agl_m <= 0.0:
        return 0.0
    r = view.uav_radius
    room = min(index.point_distance(view.start_array), index.point_distance(view.goal_array)) - r
    return max(0.0, min(min_agl_m, room - 1e-3))
