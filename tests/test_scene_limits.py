"""Tests of apfsa_mj.scene.limits: every limit refuses with the field, the value and the rule.

The cases are those of issue 17: numbers that validated before and then crashed, hung or
exhausted memory in a planner (a mover's ``omega`` of 1e300, 1e10 and 1e5; bounds of
1e308 m and 1e6 m; a 401-digit integer), and files that are not scene files.
"""

from __future__ import annotations

import copy
import json
import os
from pathlib import Path
from typing import Any

import pytest

from apfsa_mj.exceptions import SceneError
from apfsa_mj.scenarios import FAMILIES, SCENARIOS, get_scene
from apfsa_mj.scene import load_scene, scene_from_dict
from apfsa_mj.scene.limits import SceneLimits

TINY: dict[str, Any] = {
    "name": "tiny",
    "bounds": [[0, 0, 0], [50, 40, 20]],
    "uav_radius": 0.3,
    "start": [2, 2, 3],
    "goal": [45, 35, 5],
    "cylinders": [{"center": [20, 20], "radius": 1.5, "height": 12}],
    "moving_spheres": [
        {"center": [10, 30, 6], "radius": 1.0,
         "motion": {"type": "sinusoid", "direction": [0, 1, 0], "amplitude": 4, "omega": 0.5}},
    ],
}  # fmt: skip


def changed(path: str, value: Any) -> dict[str, Any]:
    """TINY with the field at the dotted ``path`` (list indices as numbers) set."""
    data = copy.deepcopy(TINY)
    keys = [int(k) if k.isdigit() else k for k in path.split(".")]
    node: Any = data
    for key in keys[:-1]:
        node = node[key]
    node[keys[-1]] = value
    return data


@pytest.mark.parametrize(
    ("path", "value", "message"),
    [
        ("moving_spheres.0.motion.omega", 1e300,
         "moving_spheres[0].motion.omega: 1e+300 must be <= 100 (largest angular frequency"),
        ("moving_spheres.0.motion.omega", 1e10, "must be <= 100 (largest angular frequency"),
        ("moving_spheres.0.motion.omega", 1e5, "must be <= 100 (largest angular frequency"),
        ("moving_spheres.0.motion.omega", -1e5, "must be >= -100 (largest angular frequency"),
        ("moving_spheres.0.motion.omega", 20.0,
         "omega: 20.0 with amplitude 4.0 gives a top speed of 80 m/s; it must be <= 50 m/s"),
        ("moving_spheres.0.motion.amplitude", 1e7, "amplitude: 10000000.0 must be <= 10000"),
        ("bounds.1.0", 1e308, "bounds[1][0]: 1e+308 must be <= 100000 (largest coordinate"),
        ("bounds.1.0", 1e6, "bounds[1][0]: 1000000.0 must be <= 100000 (largest coordinate"),
        ("bounds.1.1", 20000, "bounds[1][1]: 20000 is 20000 m from bounds[0][1]; a side of "
         "bounds must be <= 10000 m (largest scene)"),
        ("cylinders.0.radius", 1e12, "cylinders[0].radius: 1000000000000.0 must be <= 10000"),
        ("cylinders.0.center.0", -1e9, "cylinders[0].center[0]: -1000000000.0 must be >= "
         "-100000"),
        ("uav_radius", 1e5, "uav_radius: 100000.0 must be <= 10000"),
        ("start.2", 1e200, "start[2]: 1e+200 must be <= 100000"),
    ],
)  # fmt: skip
def test_numbers_beyond_the_limits_are_refused_with_the_rule(
    path: str, value: float, message: str
) -> None:
    with pytest.raises(SceneError) as caught:
        scene_from_dict(changed(path, value))
    assert message in str(caught.value)


def test_speeds_and_disturbances_have_limits_too() -> None:
    with pytest.raises(SceneError, match=r"speed\.min: 1e-300 must be >= 0.1"):
        scene_from_dict({**TINY, "speed": {"min": 1e-300, "max": 5}})
    with pytest.raises(SceneError, match=r"speed\.max: 1e\+20 must be <= 100"):
        scene_from_dict({**TINY, "speed": {"min": 1, "max": 1e20}})
    with pytest.raises(SceneError, match=r"disturbances\.wind\.mean\[1\]: 10000.0 must be <= 100"):
        scene_from_dict({**TINY, "disturbances": {"wind": {"mean": [0, 1e4, 0]}}})
    with pytest.raises(SceneError, match=r"disturbances\.noise\.position: 1e\+300 must be <= 1000"):
        scene_from_dict({**TINY, "disturbances": {"noise": {"position": 1e300}}})
    with pytest.raises(SceneError, match=r"correlation_time: 1e\+30 must be <= 1e\+06"):
        scene_from_dict({**TINY, "disturbances": {"wind": {"gust": 1, "correlation_time": 1e30}}})


def test_a_401_digit_integer_is_a_scene_error_wherever_a_number_goes(tmp_path: Path) -> None:
    big = int("9" * 401)
    for path in ("uav_radius", "bounds.1.0", "cylinders.0.height", "moving_spheres.0.motion.omega"):
        with pytest.raises(SceneError, match="larger than a float holds"):
            scene_from_dict(changed(path, big))
    file = tmp_path / "big.json"
    file.write_text(json.dumps(TINY).replace('"uav_radius": 0.3', f'"uav_radius": {big}'))
    with pytest.raises(SceneError, match=r"big\.json: uav_radius: 9999.*larger than a float"):
        load_scene(file)


def test_too_many_obstacles_are_refused_before_they_are_parsed() -> None:
    limits = SceneLimits(max_obstacles=3)
    many = {**TINY, "cylinders": [{"center": [20, 20 + i], "radius": 0.1, "height": 1}
                                  for i in range(3)]}  # fmt: skip
    with pytest.raises(SceneError, match=r"4 obstacles .* must be at most 3"):
        scene_from_dict(many, limits=limits)
    assert len(scene_from_dict(many, limits=SceneLimits()).cylinders) == 3


def test_every_built_in_scene_is_within_the_limits() -> None:
    for name in SCENARIOS:
        get_scene(name)  # built-ins are validated: this raises if one breaks a limit
    for prefix in FAMILIES:
        get_scene(f"{prefix}:0")


def test_a_scene_file_is_checked_before_it_is_read(tmp_path: Path) -> None:
    with pytest.raises(SceneError, match="/dev/zero: is a character device, not a regular file"):
        load_scene("/dev/zero")
    fifo = tmp_path / "scene.json"
    os.mkfifo(fifo)  # no writer: reading it would block for ever
    with pytest.raises(SceneError, match=r"scene\.json: is a FIFO, not a regular file"):
        load_scene(fifo)
    big = tmp_path / "big.json"
    big.write_text(json.dumps(TINY) + " " * 2000)
    with pytest.raises(SceneError, match=r"is \d+ bytes; a scene file must be at most 1000 bytes"):
        load_scene(big, limits=SceneLimits(max_file_bytes=1000))
    assert load_scene(big).name == "tiny"  # within the default 64 MiB
    with pytest.raises(SceneError, match="is a directory"):
        load_scene(tmp_path)
    with pytest.raises(SceneError, match=r"cannot read \(File name too long\)"):
        load_scene(tmp_path / ("x" * 300 + ".json"))
