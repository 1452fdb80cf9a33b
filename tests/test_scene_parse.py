"""Scene files: reading exactly as written, and one clear error per broken rule."""

from __future__ import annotations

import copy
import json
import math
import re
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from apfsa_mj.exceptions import SceneError
from apfsa_mj.scene import load_scene, save_scene, scene_from_dict

VALID: dict[str, Any] = {
    "name": "tiny",
    "bounds": [[0, 0, 0], [50, 40, 20]],
    "uav_radius": 0.3,
    "start": [2, 2, 3],
    "goal": [45, 35, 5],
    "cylinders": [{"center": [20, 20], "radius": 1.5, "height": 12}],
    "spheres": [{"center": [30, 10, 8], "radius": 3}],
    "moving_spheres": [
        {
            "center": [10, 30, 6],
            "radius": 1.0,
            "motion": {
                "type": "sinusoid",
                "direction": [0, 2, 0],
                "amplitude": 4,
                "omega": 0.5,
                "phase": 0.25,
            },
        }
    ],
    "level": 3,
    "seed": 17,
    "kind": "made-by-another-tool",
}


def broken(path: str, value: Any) -> dict[str, Any]:
    """VALID with the value at a dotted/indexed path replaced (``del`` removes it)."""
    data = copy.deepcopy(VALID)
    keys: list[Any] = []
    for part in path.replace("]", "").replace("[", ".").split("."):
        keys.append(int(part) if part.isdigit() else part)
    target = data
    for key in keys[:-1]:
        target = target[key]
    if value is DELETE:
        del target[keys[-1]]
    else:
        target[keys[-1]] = value
    return data


DELETE = object()


def test_fields_are_read_exactly_as_written() -> None:
    scene = scene_from_dict(copy.deepcopy(VALID))
    assert scene.name == "tiny"
    assert scene.bounds == ((0.0, 0.0, 0.0), (50.0, 40.0, 20.0))
    assert scene.uav_radius == 0.3
    assert scene.start == (2.0, 2.0, 3.0)
    assert scene.goal == (45.0, 35.0, 5.0)
    assert scene.cylinders[0].center == (20.0, 20.0)
    assert scene.cylinders[0].radius == 1.5
    assert scene.cylinders[0].height == 12.0
    assert scene.spheres[0].center == (30.0, 10.0, 8.0)
    mover = scene.moving_spheres[0]
    assert mover.motion.direction == (0.0, 2.0, 0.0)
    assert (mover.motion.amplitude, mover.motion.omega, mover.motion.phase) == (4.0, 0.5, 0.25)


def test_name_is_optional_and_obstacle_lists_may_be_empty() -> None:
    data = broken("name", DELETE)
    for key in ("cylinders", "spheres", "moving_spheres"):
        data[key] = []
    scene = scene_from_dict(data, default_name="from-file")
    assert scene.name == "from-file"
    assert scene.obstacle_count == 0


def test_round_trip_through_a_file(tmp_path: Path) -> None:
    scene = scene_from_dict(copy.deepcopy(VALID))
    path = tmp_path / "scene.json"
    save_scene(scene, path)
    again = load_scene(path)
    assert again == scene
    assert json.loads(path.read_text())["cylinders"] == VALID["cylinders"]


# Every rule of the format, with the field path the message must name.
MALFORMED = [
    ("bounds", DELETE, "bounds: missing"),
    ("bounds", [[0, 0, 0]], "bounds: "),
    ("bounds.0.2", 30, "bounds[0][2]: 30.0 must be < bounds[1][2] = 20.0"),
    ("bounds.1.0", "wide", 'bounds[1][0]: "wide" must be a number'),
    ("uav_radius", -0.1, "uav_radius: -0.1 must be >= 0"),
    ("uav_radius", True, "uav_radius: true must be a number"),
    ("start", [1, 2], "start: [1, 2] must be a list of 3 numbers"),
    ("start", [60, 2, 3], "start: [60.0, 2.0, 3.0] must lie inside bounds"),
    ("goal", [20, 20, 5], "goal: [20.0, 20.0, 5.0] must lie outside cylinders[0]"),
    ("goal", [30, 10, 10.5], "goal: [30.0, 10.0, 10.5] must lie outside spheres[0]"),
    ("start", [10, 30 + 4 * math.sin(0.25), 6.5], "must lie outside moving_spheres[0] at t = 0"),
    ("goal", [21.7, 20, 5], "goal: [21.7, 20.0, 5.0] must lie outside cylinders[0] inflated"),
    ("cylinders.0.radius", -1.0, "cylinders[0].radius: -1.0 must be > 0"),
    ("cylinders.0.radius", 0, "cylinders[0].radius: 0 must be > 0"),
    ("cylinders.0.height", 0.0, "cylinders[0].height: 0.0 must be > 0"),
    ("cylinders.0.center", [1, 2, 3], "cylinders[0].center: [1, 2, 3] must be a list of 2"),
    ("cylinders.0.radius", DELETE, "cylinders[0].radius: missing"),
    ("cylinders.0", "tree", 'cylinders[0]: "tree" must be an object'),
    ("cylinders", {"a": 1}, "cylinders: "),
    ("spheres.0.radius", -3, "spheres[0].radius: -3 must be > 0"),
    ("spheres.0.center.1", None, "spheres[0].center[1]: null must be a number"),
    ("moving_spheres.0.radius", 0, "moving_spheres[0].radius: 0 must be > 0"),
    ("moving_spheres.0.motion.type", "spiral", 'moving_spheres[0].motion.type: "spiral" is not'),
    ("moving_spheres.0.motion.direction", [0, 0, 0], "motion.direction: [0.0, 0.0, 0.0] must be"),
    ("moving_spheres.0.motion.amplitude", -2, "moving_spheres[0].motion.amplitude: -2 must be >"),
    ("moving_spheres.0.motion.omega", "fast", 'moving_spheres[0].motion.omega: "fast" must be'),
    ("moving_spheres.0.motion", DELETE, "moving_spheres[0].motion: missing"),
    ("name", 7, "name: 7 must be a non-empty string"),
    ("energy", {"w_per_m": -1}, "energy.w_per_m: -1 must be > 0"),
    ("energy", {"battery": 1}, "energy.battery: unknown field"),
    ("speed", {"min": 6, "max": 5}, "speed.min: 6.0 must be <= speed.max = 5.0"),
    ("planner", {"apfsa": {"eta": [1]}}, "planner.apfsa.eta: [1] must be a number, true/false"),
    ("flight", {"guidance": {"min_speed": None}}, "flight.guidance.min_speed: null must be"),
    ("flight", 3, "flight: 3 must be an object"),
]


@pytest.mark.parametrize(("path", "value", "message"), MALFORMED, ids=[m[2] for m in MALFORMED])
def test_each_rule_names_the_field_value_and_rule(path: str, value: Any, message: str) -> None:
    with pytest.raises(SceneError) as info:
        scene_from_dict(broken(path, value))
    text = str(info.value)
    assert message in text
    assert "\n" not in text


@pytest.mark.parametrize("literal", ["NaN", "Infinity", "-Infinity"])
def test_non_finite_json_literals_are_rejected(tmp_path: Path, literal: str) -> None:
    path = tmp_path / "nan.json"
    path.write_text(json.dumps(VALID).replace('"uav_radius": 0.3', f'"uav_radius": {literal}'))
    with pytest.raises(SceneError, match=f"{literal} is not allowed"):
        load_scene(path)


def test_huge_numbers_that_overflow_are_not_finite() -> None:
    with pytest.raises(SceneError, match=r"cylinders\[0\]\.radius: .* must be finite"):
        scene_from_dict(broken("cylinders.0.radius", 1e400))


@pytest.mark.parametrize(
    ("content", "message"),
    [
        (None, "no such file"),
        ("{not json", "not valid JSON"),
        ("[1, 2, 3]", "top level must be a JSON object, got list"),
        ('"text"', "top level must be a JSON object, got str"),
        ("", "not valid JSON"),
        (b"\xff\xfe\x00garbage", "cannot read"),
    ],
)
def test_bad_files(tmp_path: Path, content: str | bytes | None, message: str) -> None:
    path = tmp_path / "scene.json"
    if isinstance(content, bytes):
        path.write_bytes(content)
    elif content is not None:
        path.write_text(content)
    with pytest.raises(SceneError) as info:
        load_scene(path)
    assert message in str(info.value)
    assert str(path) in str(info.value)


def test_a_directory_is_not_a_scene(tmp_path: Path) -> None:
    with pytest.raises(SceneError, match="is a directory"):
        load_scene(tmp_path)


def test_thousands_of_obstacles_load() -> None:
    data = copy.deepcopy(VALID)
    rng = np.random.default_rng(0)
    data["cylinders"] = [
        {"center": [float(x), float(y)], "radius": 0.1, "height": 2.0}
        for x, y in rng.uniform([10, 10], [40, 30], size=(5000, 2))
    ]
    scene = scene_from_dict(data)
    assert len(scene.cylinders) == 5000
    assert scene.cylinder_centers.shape == (5000, 2)


def test_well_formed_trees_take_the_fast_path_to_the_same_scene_and_bad_ones_are_named() -> None:
    from apfsa_mj.scene.limits import SceneLimits
    from apfsa_mj.scene.parse import _parse_cylinder, _parse_cylinders

    limits = SceneLimits()

    rng = np.random.default_rng(0)
    items: list[Any] = [
        {"center": [float(x), int(y)], "radius": float(r), "height": int(h), "note": "x"}
        for x, y, r, h in zip(rng.uniform(0, 99, 300), rng.integers(0, 99, 300),
                              rng.uniform(0.2, 2.0, 300), rng.integers(1, 20, 300), strict=True)
    ]
    fast = _parse_cylinders(items, limits)
    slow = tuple(_parse_cylinder(c, f"cylinders[{i}]", limits) for i, c in enumerate(items))
    assert fast == slow
    assert all(isinstance(v, float) for c in fast for v in (*c.center, c.radius, c.height))
    for bad, message in (
        ({"center": [1.0, 2.0], "radius": -1.0, "height": 3.0}, "cylinders[300].radius: -1.0"),
        ({"center": [1.0, True], "radius": 1.0, "height": 3.0}, "cylinders[300].center[1]"),
        ({"center": [1.0], "radius": 1.0, "height": 3.0}, "cylinders[300].center"),
        ({"center": [1.0, 10**400], "radius": 1.0, "height": 3.0}, "must be finite"),
        ([1, 2], "cylinders[300]"),
        # Within the fast path's number checks, beyond the scene limits:
        ({"center": [1.0, 2e5], "radius": 1.0, "height": 3.0}, "cylinders[300].center[1]"),
        ({"center": [1.0, 2.0], "radius": 2e4, "height": 3.0}, "cylinders[300].radius"),
        ({"center": [1.0, 2.0], "radius": 1.0, "height": 20001}, "cylinders[300].height"),
    ):
        with pytest.raises(SceneError, match=re.escape(message)):
            _parse_cylinders([*items, bad], limits)
