"""Flight settings (``apfsa_mj.flight.config``): rates, the time limit, the scene's section."""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest

from apfsa_mj.exceptions import ConfigError, UnknownNameError
from apfsa_mj.flight.config import MODES, FlightConfig, check_mode, scene_flight_config
from apfsa_mj.scene import SpeedLimits, load_scene
from tests.flight import corridor


def test_the_rates_give_whole_steps_per_control_update_and_per_guidance_tick() -> None:
    config = FlightConfig(timestep=0.002, control_rate_hz=125.0, guidance_rate_hz=25.0)
    assert config.physics_per_control == 4  # 500 Hz physics
    assert config.control_per_guidance == 5
    default = FlightConfig()
    assert (default.physics_per_control, default.control_per_guidance) == (2, 4)


@pytest.mark.parametrize(
    ("changes", "message"),
    [
        ({"mode": "hover"}, "mode: 'hover' must be one of guide, track"),
        ({"control_rate_hz": 33.0}, "must divide the physics rate 200 Hz"),
        ({"control_rate_hz": 400.0}, "must divide the physics rate"),  # faster than physics
        ({"guidance_rate_hz": 30.0}, "must divide control_rate_hz 100"),
        ({"timestep": 0.01}, "timestep: 0.01 must be in [0.0001, 0.005] s"),
        ({"safety_margin_m": -0.1}, "safety_margin_m: -0.1 must be >= 0"),
        ({"figure_of_merit": 1.5}, "figure_of_merit must be in (0, 1]"),
    ],
)
def test_bad_settings_are_config_errors(changes: dict[str, object], message: str) -> None:
    with pytest.raises(ConfigError, match=re.escape(message)):
        FlightConfig(**changes)  # type: ignore[arg-type]


def test_the_default_time_limit_grows_with_the_straight_line() -> None:
    scene = corridor(speed=SpeedLimits(min=1.0, max=5.0))  # 50 m at a 3 m/s cruise
    assert FlightConfig().time_limit(scene) == pytest.approx(60.0 + 3.0 * 50.0 / 3.0)
    assert FlightConfig(time_limit_s=7.0).time_limit(scene) == 7.0


def test_the_scene_files_flight_section_fills_in_the_config(tmp_path: Path) -> None:
    data = corridor().to_dict()
    data["flight"] = {"safety_margin_m": 1.5}
    scene_file = tmp_path / "corridor.json"
    scene_file.write_text(json.dumps(data))
    # The library applies the scene's section when it is given no config, not otherwise.
    scene = load_scene(scene_file)
    assert scene_flight_config(scene).safety_margin_m == 1.5
    assert scene_flight_config(corridor()) == FlightConfig()
    base = FlightConfig(mode="track", goal_tolerance_m=0.5)
    merged = scene_flight_config(scene, base)
    assert (merged.mode, merged.goal_tolerance_m, merged.safety_margin_m) == ("track", 0.5, 1.5)


def test_check_mode_knows_which_planners_can_guide_online() -> None:
    for planner in ("apf", "apfsa", "apfsa-plus"):
        for mode in MODES:
            check_mode(planner, mode)
    check_mode("astar", "track")
    with pytest.raises(ConfigError, match="planner 'astar' cannot guide online"):
        check_mode("astar", "guide")
    with pytest.raises(UnknownNameError, match="unknown planner 'nope'"):
        check_mode("nope", "track")
