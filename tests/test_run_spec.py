"""One run specified once (``apfsa_mj.run.spec``): where each setting comes from, checked."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path
from typing import Any

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from apfsa_mj.cli import main
from apfsa_mj.exceptions import ConfigError, SceneError, UnknownNameError
from apfsa_mj.flight.config import FlightConfig
from apfsa_mj.planners import resolve_params
from apfsa_mj.run.fly import fly
from apfsa_mj.run.spec import RunSpec, check_scene_sections, resolve_checked_scene
from apfsa_mj.scene import load_scene, scene_from_dict
from apfsa_mj.scene.disturbances import Disturbances, WindConfig
from tests.flight import corridor

SCENE_FILE = {
    "name": "sections",
    "bounds": [[0, 0, 0], [60, 20, 10]],
    "uav_radius": 0.3,
    "start": [5, 10, 3],
    "goal": [55, 10, 3],
}


def with_sections(**sections: Any) -> Any:
    return scene_from_dict({**SCENE_FILE, **sections})


def test_the_mode_follows_the_planner_unless_a_source_names_it() -> None:
    scene = corridor()
    assert RunSpec.build(scene, "apfsa").flight.mode == "guide"
    assert RunSpec.build(scene, "astar").flight.mode == "track"
    assert RunSpec.build(scene, "apfsa", flight_overrides={"mode": "track"}).flight.mode == "track"
    named = with_sections(flight={"mode": "track"})
    assert RunSpec.build(named, "apfsa").flight.mode == "track"


def test_the_scene_section_comes_before_the_overrides_and_after_the_defaults() -> None:
    scene = with_sections(
        flight={"safety_margin_m": 0.6, "guidance": {"position_filter_gain": 0.3}}
    )
    spec = RunSpec.build(scene, "apfsa", flight_overrides={"guidance.min_speed": "0.9"})
    assert spec.flight.safety_margin_m == 0.6
    assert spec.flight.guidance.position_filter_gain == 0.3
    assert spec.flight.guidance.min_speed == 0.9
    assert spec.flight.gains == FlightConfig().gains  # the rest stays at its defaults
    later = RunSpec.build(scene, "apfsa", flight_overrides={"safety_margin_m": 0.1})
    assert later.flight.safety_margin_m == 0.1


def test_a_complete_flight_configuration_is_used_as_it_is_then_the_overrides() -> None:
    scene = with_sections(flight={"safety_margin_m": 0.6})
    own = FlightConfig(mode="track", safety_margin_m=0.2)
    assert RunSpec.build(scene, "astar", flight=own).flight == own
    spec = RunSpec.build(scene, "astar", flight=own, flight_overrides={"time_limit_s": 5})
    assert spec.flight == dataclasses.replace(own, time_limit_s=5.0)


def test_planner_parameters_come_from_defaults_scene_then_overrides() -> None:
    scene = with_sections(planner={"apfsa": {"eta": 2.0, "rho0": 4.0}})
    spec = RunSpec.build(scene, "apfsa", planner_overrides={"eta": "3"})
    assert spec.planner_params == resolve_params("apfsa", scene, {"eta": "3"})
    assert spec.planner_params.eta == 3.0 and spec.planner_params.rho0 == 4.0
    with pytest.raises(TypeError):
        spec.planner_overrides["eta"] = 1  # type: ignore[index]  # read-only


def test_disturbances_replace_the_scene_s_own() -> None:
    wind = Disturbances(wind=WindConfig(mean=(3.0, 0.0, 0.0)))
    spec = RunSpec.build(corridor(), "apfsa", disturbances=wind)
    assert spec.scene.disturbances == wind
    assert spec.scene.cylinders == corridor().cylinders


@pytest.mark.parametrize(
    ("kwargs", "error", "message"),
    [
        ({"planner": "dijkstra"}, UnknownNameError, "unknown planner 'dijkstra'"),
        (
            {"planner": "astar", "flight_overrides": {"mode": "guide"}},
            ConfigError,
            "cannot guide online",
        ),
        ({"planner_overrides": {"eta": -1}}, ConfigError, "eta"),
        ({"planner_overrides": {"nope": 1}}, ConfigError, "planner.apfsa.nope: unknown"),
        (
            {"flight_overrides": {"guidance.nope": 1}},
            ConfigError,
            "flight.guidance.nope: unknown parameter",
        ),
        (
            {"flight_overrides": {"safety_margin_m": -1}},
            ConfigError,
            "flight.safety_margin_m: -1.0 must be >= 0",
        ),
        ({"seed": -1}, ConfigError, "seed: -1 must be an integer >= 0"),
        ({"seed": True}, ConfigError, "seed: True must be an integer >= 0"),
    ],
)
def test_a_bad_setting_is_one_error_before_any_work(
    kwargs: dict[str, Any], error: type[Exception], message: str
) -> None:
    args = {"planner": "apfsa", **kwargs}
    planner = args.pop("planner")
    with pytest.raises(error, match=message.replace("(", r"\(").replace(".", r"\.")):
        RunSpec.build(corridor(), planner, **args)


def test_fly_flies_the_spec_and_records_its_settings() -> None:
    spec = RunSpec.build(
        corridor(), "astar", seed=3, flight_overrides={"time_limit_s": 2.0, "gains.kp_xy": 5.0}
    )
    metrics = fly(spec).metrics
    assert metrics["end_reason"] == "time limit"
    assert metrics["flight_time_s"] == pytest.approx(2.0, abs=0.02)
    assert metrics["seed"] == 3 and metrics["planner"] == "astar"
    assert metrics["configuration"]["flight"] == dataclasses.asdict(spec.flight)
    assert metrics["configuration"]["flight"]["gains"]["kp_xy"] == 5.0


@pytest.mark.parametrize(
    ("sections", "message"),
    [
        ({"planner": {"apfsa": {"eta": "2"}}}, 'planner.apfsa.eta: "2" must be a number'),
        ({"planner": {"rrt": {"simplify": 1}}}, "planner.rrt.simplify: 1.0 must be true or false"),
        ({"planner": {"dijkstra": {}}}, "planner.dijkstra: unknown planner 'dijkstra'"),
        ({"flight": {"mode": 3}}, "flight.mode: 3.0 must be a string"),
        ({"flight": {"mode": "fly"}}, "flight.mode: 'fly' must be one of guide, track"),
        ({"flight": {"gains": {"kp_xy": True}}}, "flight.gains.kp_xy: true must be a number"),
        ({"flight": {"tracker": {"window": 2.5}}}, "flight.tracker.window: 2.5 must be an integer"),
        ({"flight": {"gains": 4}}, "flight.gains: is a group of settings"),
    ],
)
def test_a_scene_file_s_sections_are_checked_strictly_with_their_path(
    sections: dict[str, Any], message: str
) -> None:
    scene = with_sections(**sections)  # the scene format itself accepts them
    with pytest.raises(SceneError) as info:
        check_scene_sections(scene, file="my.json")
    assert str(info.value).startswith("my.json: ")
    assert message in str(info.value)


def test_json_values_of_the_right_type_are_accepted_in_a_scene_file() -> None:
    scene = with_sections(
        planner={"rrt": {"simplify": True, "max_iterations": 50}},
        flight={"mode": "track", "tracker": {"window": 4}, "ignore_movers": True},
    )
    check_scene_sections(scene)
    spec = RunSpec.build(scene, "rrt")
    assert spec.planner_params.simplify is True and spec.planner_params.max_iterations == 50
    assert spec.flight.tracker.window == 4 and spec.flight.ignore_movers is True


def test_every_command_that_reads_a_scene_file_checks_its_sections(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({**SCENE_FILE, "planner": {"rrt": {"range_m": -4}}}))
    out = tmp_path / "out"
    commands = (
        ["scene", "validate", str(bad)],
        ["plan", str(bad), "--out", str(tmp_path / "plan.json")],
        ["fly", str(bad), "--out", str(out)],
        ["bench", "--scenarios", str(bad), "--planners", "apfsa", "--runs", "1", "--out", str(out)],
    )
    for argv in commands:
        assert main(argv) == 2, argv
        err = capsys.readouterr().err.strip()
        assert err.count("\n") == 0 and "range_m" in err and str(bad) in err, (argv, err)
    assert not out.exists() and not (tmp_path / "plan.json").exists()
    assert resolve_checked_scene("demo").name == "demo"  # built-ins pass
    assert load_scene(bad).planner_overrides == {"rrt": {"range_m": -4.0}}  # the format is open


SETTING = st.one_of(
    st.floats(allow_nan=False, allow_infinity=False),
    st.booleans(),
    st.text(max_size=6),
    st.dictionaries(st.text(max_size=4), st.integers(-3, 3), max_size=2),
)


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    section=st.sampled_from(["planner", "flight"]),
    name=st.sampled_from(
        [
            "eta",
            "mode",
            "safety_margin_m",
            "gains",
            "guidance.min_speed",
            "tracker.window",
            "simplify",
            "zzz",
        ]
    ),
    value=SETTING,
)
def test_any_section_value_is_accepted_or_one_scene_error_naming_it(
    section: str, name: str, value: Any
) -> None:
    content = {name: value} if section == "flight" else {"apfsa": {name: value}}
    scene = with_sections(**{section: content})
    try:
        check_scene_sections(scene, file="f.json")
    except SceneError as err:
        text = str(err)
        assert "\n" not in text and len(text) < 400
        assert text.startswith("f.json: ")
        head = name.split(".")[0]
        assert head in text or "must be" in text
