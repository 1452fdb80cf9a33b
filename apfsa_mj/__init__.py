"""apfsa-mj: APF-SA UAV path planning (Mao et al.) flown by a quadrotor in MuJoCo.

Quick use::

    import apfsa_mj
    scene = apfsa_mj.get_scene("demo")            # or apfsa_mj.load_scene("my.json")
    result = apfsa_mj.make_planner("apfsa", scene).plan(seed=0)
"""

from apfsa_mj.exceptions import ApfsaError, ConfigError, SceneError, SimulationError
from apfsa_mj.planners import PlanResult, make_planner, planner_names
from apfsa_mj.scenarios import get_scene, resolve_scene, scenario_names
from apfsa_mj.scene import Scene, load_scene, save_scene, scene_from_dict
from apfsa_mj.version import __version__ as __version__

__all__ = [
    "ApfsaError",
    "ConfigError",
    "PlanResult",
    "Scene",
    "SceneError",
    "SimulationError",
    "get_scene",
    "load_scene",
    "make_planner",
    "planner_names",
    "resolve_scene",
    "save_scene",
    "scenario_names",
    "scene_from_dict",
]
