"""Paths of the shipped MJCF models and the names used inside them.

Every model path and every MJCF element name that code outside the model files relies
on is defined here once, so that a renamed body or sensor breaks in one place.
"""

from __future__ import annotations

import importlib.util
from pathlib import Path


def models_dir() -> Path:
    """Directory holding the shipped MJCF files.

    In a wheel install the top-level ``models/`` folder ships as the package
    ``apfsa_mj.models``; in an editable install of a checkout it is ``models/`` beside
    the package.
    """
    spec = importlib.util.find_spec("apfsa_mj.models")
    if spec is not None and spec.submodule_search_locations:
        for location in spec.submodule_search_locations:
            candidate = Path(location)
            if (candidate / "quadrotor.xml").is_file():
                return candidate
    return Path(__file__).resolve().parent.parent / "models"


MODELS_DIR = models_dir()
QUADROTOR_XML = MODELS_DIR / "quadrotor.xml"
ARENA_XML = MODELS_DIR / "arena.xml"

# --- Names inside models/quadrotor.xml (after attachment they carry UAV_PREFIX). ---
UAV_PREFIX = "uav/"
UAV_BODY = "uav"
UAV_FREEJOINT = "uav_root"
UAV_IMU_SITE = "imu"
UAV_ROTOR_SITES = ("rotor_fl", "rotor_fr", "rotor_rl", "rotor_rr")
UAV_MOTORS = ("motor_fl", "motor_fr", "motor_rl", "motor_rr")
UAV_HOVER_KEY = "hover"
UAV_GYRO = "gyro"
UAV_ACCELEROMETER = "accelerometer"
UAV_ORIENTATION = "orientation"
UAV_PROP_GEOM = "prop_fl_visual"  # its radius is the rotor radius of the power estimate

# --- Names of scene elements created by apfsa_mj.sim.world. ---
GROUND_GEOM = "ground"
TERRAIN_GEOM = "terrain"  # the heightfield geom of a scene with terrain (and its hfield)
TREE_PREFIX = "tree_"
NO_FLY_PREFIX = "nofly_"
MOVER_PREFIX = "mover_"
OVERVIEW_CAMERA = "overview"
CHASE_CAMERA = "chase"

# --- Sensors created by apfsa_mj.sim.world (one per obstacle; the index follows the scene). ---
TREE_CONTACT_PREFIX = "contact_tree_"
GROUND_CONTACT_SENSOR = "contact_ground"
TERRAIN_CONTACT_SENSOR = "contact_terrain"
MOVER_CONTACT_PREFIX = "contact_mover_"
NO_FLY_DISTANCE_PREFIX = "distance_nofly_"

# --- The obstacle pool of a culled world (apfsa_mj.sim.pool): slot k holds whichever tree
# or no-fly sphere is near the UAV now. ---
TREE_SLOT_PREFIX = "tree_slot_"
NO_FLY_SLOT_PREFIX = "nofly_slot_"
TREE_SIGHT_PREFIX = "tree_sight_"
NO_FLY_SIGHT_PREFIX = "nofly_sight_"
# Geom groups: obstacles of the full world are in group 0 (trees) and 1 (no-fly zones);
# the culled world's slots are hidden from MuJoCo's renderer (groups 3-5 are off by
# default; the video draws what the slots stand for) in groups of their own, so that a
# ray cast can still tell trees from no-fly zones. The UAV's collision geoms are group 3.
TREE_GROUP = 0
NO_FLY_GROUP = 1
TREE_SLOT_GROUP = 4
NO_FLY_SLOT_GROUP = 5
TREE_SLOT_CONTACT_PREFIX = "contact_tree_slot_"
NO_FLY_SLOT_DISTANCE_PREFIX = "distance_nofly_slot_"

# --- Names of arena assets used by apfsa_mj.sim.world (defined in models/arena.xml). ---
TREE_MATERIAL = "tree_material"
TERRAIN_MATERIAL = "terrain_material"  # created in code: a texture coloured by height
NO_FLY_MATERIAL = "nofly_material"
MOVER_MATERIAL = "mover_material"
UAV_ATTACH_FRAME = "uav_frame"

# --- Collision bits (contype / conaffinity) set by apfsa_mj.sim.world. A pair of geoms
# collides when (contype1 & conaffinity2) or (contype2 & conaffinity1) is non-zero:
# trees, ground and UAV share the static bit; movers carry only the mover bit, which
# the UAV's geoms accept, so movers hit the UAV but pass through trees and the ground.
COLLISION_STATIC_BIT = 1
COLLISION_MOVER_BIT = 2
