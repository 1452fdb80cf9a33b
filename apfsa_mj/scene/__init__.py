"""Scenes: the obstacle world a UAV plans and flies through, and its file format.

* :mod:`~apfsa_mj.scene.model`: the dataclasses (:class:`Scene`, :class:`Cylinder`,
  :class:`Sphere`, :class:`MovingSphere`, :class:`EnergyModel`, :class:`SpeedLimits`);
* :mod:`~apfsa_mj.scene.motion`: the moving spheres' motion laws;
* :mod:`~apfsa_mj.scene.terrain`: the heightfield ground (:class:`Terrain`), its
  triangulation (MuJoCo's hfield diagonal) and its elevation files;
* :mod:`~apfsa_mj.scene.parse`: reading, validating and writing scene files;
* :mod:`~apfsa_mj.scene.validation`: the field checks behind the one-line errors;
* :mod:`~apfsa_mj.scene.limits`: the size and number limits of a valid scene;
* :mod:`~apfsa_mj.scene.disturbances`: wind (Gauss-Markov gusts or Dryden turbulence),
  sensor noise, vehicle faults, motor lag and linear drag;
* :mod:`~apfsa_mj.scene.vector`: :data:`Vec3`, the package's plain-float point type;
* :mod:`~apfsa_mj.scene.capacity`: whether a scene fits in this machine's memory.
"""

from apfsa_mj.scene.model import (
    Cylinder,
    EnergyModel,
    MovingSphere,
    Scene,
    SpeedLimits,
    Sphere,
    with_margin,
)
from apfsa_mj.scene.motion import MotionLaw, MoverMotions, SinusoidMotion
from apfsa_mj.scene.parse import (
    disturbances_from_dict,
    load_scene,
    save_scene,
    scene_from_dict,
    validated,
)
from apfsa_mj.scene.terrain import Terrain
from apfsa_mj.scene.vector import Vec3

__all__ = [
    "Cylinder",
    "EnergyModel",
    "MotionLaw",
    "MoverMotions",
    "MovingSphere",
    "Scene",
    "SinusoidMotion",
    "SpeedLimits",
    "Sphere",
    "Terrain",
    "Vec3",
    "disturbances_from_dict",
    "load_scene",
    "save_scene",
    "scene_from_dict",
    "validated",
    "with_margin",
]
