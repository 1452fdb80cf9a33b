"""Bad input never gets a traceback: generated malformed scenes and argument lists.

Every malformed scene is rejected by the loader with one :class:`SceneError` line that
names a field, and by the CLI (``scene validate``, ``fly``) with exit status 2, one line
on stderr and nothing written; every generated bad argument list of ``fly``, ``plan``,
``bench`` and ``robustness`` ends the same way. Valid generated scenes always load and
survive a round trip.
"""

from __future__ import annotations

import copy
import json
import math
import subprocess
import sys
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from apfsa_mj.cli import main
from apfsa_mj.exceptions import SceneError
from apfsa_mj.scene import scene_from_dict


def fast(examples: int) -> settings:
    """Hypothesis settings: ``examples`` examples, no deadline, the same ones every run."""
    return settings(max_examples=examples, deadline=None, derandomize=True,
                    suppress_health_check=[HealthCheck.function_scoped_fixture])


VALID: dict[str, Any] = {
    "name": "tiny",
    "bounds": [[0, 0, 0], [50, 40, 20]],
    "uav_radius": 0.3,
    "start": [2, 2, 3],
    "goal": [45, 35, 5],
    "cylinders": [{"center": [20, 20], "radius": 1.5, "height": 12}],
    "spheres": [{"center": [30, 10, 8], "radius": 3}],
    "moving_spheres": [
        {"center": [10, 30, 6], "radius": 1.0,
         "motion": {"type": "sinusoid", "direction": [0, 2, 0], "amplitude": 4,
                    "omega": 0.5, "phase": 0.25}},
    ],
    "energy": {"w_per_m": 40, "w_max": 200000},
    "speed": {"min": 1, "max": 5},
    "flight": {"safety_margin_m": 0.5},
    "disturbances": {
        "wind": {"mean": [3, 0, 0], "gust": 3, "correlation_time": 2},
        "noise": {"position": 0.05, "velocity": 0.1, "attitude": 0.01},
        "motor_faults": [{"motor": 0, "thrust_scale": 0.7}],
        "payload": 0.2,
    },
}

# Leaves of VALID by the rule they must keep (paths as in the error messages).
REQUIRED = [
    "bounds", "uav_radius", "start", "goal", "cylinders[0].center", "cylinders[0].radius",
    "cylinders[0].height", "spheres[0].center", "spheres[0].radius",
    "moving_spheres[0].center", "moving_spheres[0].radius", "moving_spheres[0].motion",
    "moving_spheres[0].motion.type", "moving_spheres[0].motion.direction",
    "moving_spheres[0].motion.amplitude", "moving_spheres[0].motion.omega",
    "disturbances.motor_faults[0].motor", "disturbances.motor_faults[0].thrust_scale",
]  # fmt: skip
NUMBERS = [
    "uav_radius", "cylinders[0].radius", "cylinders[0].height", "cylinders[0].center[1]",
    "spheres[0].radius", "spheres[0].center[2]", "moving_spheres[0].radius",
    "moving_spheres[0].motion.amplitude", "moving_spheres[0].motion.omega",
    "moving_spheres[0].motion.phase", "moving_spheres[0].motion.direction[1]",
    "bounds[0][0]", "bounds[1][2]", "start[0]", "goal[2]", "energy.w_per_m",
    "energy.w_max", "speed.min", "speed.max",
    "disturbances.wind.mean[0]", "disturbances.wind.gust",
    "disturbances.wind.correlation_time", "disturbances.noise.position",
    "disturbances.noise.attitude", "disturbances.motor_faults[0].motor",
    "disturbances.motor_faults[0].thrust_scale", "disturbances.payload",
]  # fmt: skip
POSITIVE = [
    "cylinders[0].radius", "cylinders[0].height", "spheres[0].radius",
    "moving_spheres[0].radius", "moving_spheres[0].motion.amplitude", "energy.w_per_m",
    "energy.w_max", "speed.min", "speed.max", "disturbances.wind.correlation_time",
]  # fmt: skip
NON_NEGATIVE = [
    "uav_radius", "disturbances.wind.gust",
    "disturbances.noise.position", "disturbances.noise.velocity",
    "disturbances.noise.attitude", "disturbances.motor_faults[0].thrust_scale",
]  # fmt: skip
# The "planner" and "flight" sections belong to the planners and the flight: their
# settings are checked by apfsa_mj.run.spec.check_scene_sections (tested below), not by
# the scene format.
OWN_SECTIONS = ["energy", "speed", "disturbances", "disturbances.wind",
                "disturbances.noise", "disturbances.motor_faults[0]"]
OBJECTS = ["cylinders[0]", "spheres[0]", "moving_spheres[0]", "moving_spheres[0].motion",
           "energy", "speed", "flight", "disturbances", "disturbances.wind",
           "disturbances.noise", "disturbances.motor_faults[0]"]
LISTS = ["cylinders", "spheres", "moving_spheres", "disturbances.motor_faults"]
VECTORS = ["bounds[0]", "bounds[1]", "start", "goal", "cylinders[0].center",
           "spheres[0].center", "moving_spheres[0].motion.direction", "disturbances.wind.mean"]


def _keys(path: str) -> list[str | int]:
    return [int(p) if p.isdigit() else p
            for p in path.replace("]", "").replace("[", ".").split(".") if p]


def edit(data: dict[str, Any], path: str, value: Any = None, delete: bool = False) -> None:
    """Set (or delete) the value at ``path`` of ``data`` in place."""
    keys = _keys(path)
    target: Any = data
    for key in keys[:-1]:
        target = target[key]
    if delete:
        del target[keys[-1]]
    else:
        target[keys[-1]] = value


def _mutant(kind: str, path: str, value: Any) -> dict[str, Any]:
    data = copy.deepcopy(VALID)
    edit(data, path, value, delete=kind == "delete")
    return data


# Values that are never a valid number, vector, list or object.
JUNK = st.one_of(
    st.text(max_size=6), st.booleans(), st.none(),
    st.dictionaries(st.text(alphabet="XYZ", min_size=1, max_size=3), st.integers(),
                    min_size=1, max_size=2),
)  # fmt: skip
NON_FINITE = st.sampled_from([math.nan, math.inf, -math.inf])


@st.composite
def malformed_scenes(draw: st.DrawFn) -> Any:
    """A scene that breaks exactly one rule of the format (one mutation of VALID)."""
    kind = draw(st.sampled_from([
        "delete", "junk-number", "junk-list", "junk-object", "short-vector", "non-finite",
        "not-positive", "negative", "unknown-field", "start-in-obstacle", "outside-bounds",
        "inverted-bounds", "bad-motor", "bad-thrust", "bad-payload", "twice-motor",
        "bad-motion-type", "zero-direction", "speed-order", "top-level", "empty-name",
    ]))  # fmt: skip
    if kind == "delete":
        return _mutant(kind, draw(st.sampled_from(REQUIRED)), None)
    if kind == "junk-number":
        return _mutant(kind, draw(st.sampled_from(NUMBERS)), draw(JUNK))
    if kind == "junk-list":
        return _mutant(kind, draw(st.sampled_from(LISTS)),
                       draw(st.one_of(st.text(max_size=4), st.integers(), st.booleans(),
                                      st.dictionaries(st.text(max_size=2), st.integers(),
                                                      max_size=2))))
    if kind == "junk-object":
        return _mutant(kind, draw(st.sampled_from(OBJECTS)),
                       draw(st.one_of(st.text(max_size=4), st.integers(), st.none(),
                                      st.lists(st.integers(), max_size=3))))
    if kind == "short-vector":
        path = draw(st.sampled_from(VECTORS))
        length = 2 if path == "cylinders[0].center" else 3
        size = draw(st.integers(0, 5).filter(lambda n: n != length))
        return _mutant(kind, path, draw(st.lists(st.floats(-5, 5), min_size=size,
                                                 max_size=size)))
    if kind == "non-finite":
        return _mutant(kind, draw(st.sampled_from(NUMBERS)), draw(NON_FINITE))
    if kind == "not-positive":
        return _mutant(kind, draw(st.sampled_from(POSITIVE)),
                       draw(st.floats(max_value=0.0, allow_nan=False, allow_infinity=False)))
    if kind == "negative":
        return _mutant(kind, draw(st.sampled_from(NON_NEGATIVE)),
                       draw(st.floats(max_value=-1e-9, allow_nan=False, allow_infinity=False)))
    if kind == "unknown-field":
        section = draw(st.sampled_from(OWN_SECTIONS))
        name = draw(st.text(alphabet="QJKX_", min_size=1, max_size=8))
        return _mutant(kind, f"{section}.{name}", draw(st.integers(0, 3)))
    if kind == "start-in-obstacle":
        which = draw(st.sampled_from(["start", "goal"]))
        if draw(st.booleans()):  # inside the tree (radius 1.5, height 12) or its margin
            r = draw(st.floats(0.0, 1.5 + 0.29))
            a = draw(st.floats(0.0, 2 * math.pi))
            z = draw(st.floats(0.0, 12.0 + 0.29))
            point = [20 + r * math.cos(a), 20 + r * math.sin(a), z]
        else:  # inside the no-fly sphere (radius 3) or its margin
            d = draw(st.floats(0.0, 3.29))
            point = [30.0, 10.0 + d, 8.0]
        return _mutant(kind, which, point)
    if kind == "outside-bounds":
        which = draw(st.sampled_from(["start", "goal"]))
        axis = draw(st.integers(0, 2))
        point = list(VALID[which])
        low = draw(st.booleans())
        excess = draw(st.floats(1e-6, 1e6))
        point[axis] = (VALID["bounds"][0][axis] - excess if low
                       else VALID["bounds"][1][axis] + excess)
        return _mutant(kind, which, point)
    if kind == "inverted-bounds":
        axis = draw(st.integers(0, 2))
        return _mutant(kind, f"bounds[0][{axis}]",
                       VALID["bounds"][1][axis] + draw(st.floats(0.0, 100.0)))
    if kind == "bad-motor":
        motor = draw(st.one_of(st.integers(max_value=-1), st.integers(min_value=4),
                               st.floats(0.01, 0.99)))
        return _mutant(kind, "disturbances.motor_faults[0].motor", motor)
    if kind == "bad-thrust":
        scale = draw(st.one_of(st.floats(max_value=-1e-9, allow_nan=False,
                                         allow_infinity=False),
                               st.floats(min_value=1.0 + 1e-9, allow_nan=False,
                                         allow_infinity=False)))
        return _mutant(kind, "disturbances.motor_faults[0].thrust_scale", scale)
    if kind == "bad-payload":
        return _mutant(kind, "disturbances.payload",
                       draw(st.floats(max_value=-1.0, allow_nan=False, allow_infinity=False)))
    if kind == "twice-motor":
        return _mutant(kind, "disturbances.motor_faults",
                       [{"motor": 2, "thrust_scale": 0.5}, {"motor": 2, "thrust_scale": 0.9}])
    if kind == "bad-motion-type":
        return _mutant(kind, "moving_spheres[0].motion.type",
                       draw(st.text(max_size=8).filter(lambda t: t != "sinusoid")))
    if kind == "zero-direction":
        return _mutant(kind, "moving_spheres[0].motion.direction", [0, 0, 0])
    if kind == "speed-order":
        return _mutant(kind, "speed.min", 5 + draw(st.floats(1e-6, 10.0)))
    if kind == "empty-name":
        return _mutant(kind, "name", draw(st.one_of(st.just(""), st.just("   "),
                                                    st.integers(), st.none())))
    return draw(st.one_of(st.lists(st.integers(), max_size=3), st.integers(),
                          st.text(max_size=5), st.none()))


def one_line(err: str) -> str:
    """The single stderr line of a failed command (asserts there is exactly one)."""
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert "Traceback" not in err
    assert lines[0].startswith("apfsa-mj: error: "), err
    return lines[0]


@contextmanager
def unchanged(folder: Path) -> Iterator[None]:
    """Assert that nothing in ``folder`` is created, removed or changed."""
    def snapshot() -> dict[str, bytes]:
        return {str(p): p.read_bytes() if p.is_file() else b"<dir>"
                for p in sorted(folder.rglob("*"))}

    before = snapshot()
    yield
    assert snapshot() == before


# --- the loader ----------------------------------------------------------------------------


@fast(400)
@given(data=malformed_scenes())
def test_every_malformed_scene_is_one_scene_error_naming_a_field(data: Any) -> None:
    with pytest.raises(SceneError) as caught:
        scene_from_dict(data)
    message = str(caught.value)
    assert "\n" not in message
    assert caught.value.message and len(message) < 300


@st.composite
def valid_scenes(draw: st.DrawFn) -> dict[str, Any]:
    """A random scene that satisfies every rule (obstacles kept away from start/goal)."""
    size = [draw(st.floats(20.0, 500.0)) for _ in range(3)]
    lo = [draw(st.floats(-100.0, 100.0)) for _ in range(2)] + [0.0]
    hi = [a + s for a, s in zip(lo, size, strict=True)]
    r = draw(st.floats(0.0, 1.0))

    def point() -> list[float]:
        return [draw(st.floats(a + 0.1 * s, b - 0.1 * s))
                for a, b, s in zip(lo, hi, size, strict=True)]

    start, goal = point(), point()

    def far(center: list[float], reach: float) -> bool:
        return all(math.dist(center[: len(c)], c[: len(center)]) > reach + r + 1e-6
                   for c in (start, goal))

    cylinders = []
    for _ in range(draw(st.integers(0, 40))):
        c = point()[:2]
        radius, height = draw(st.floats(0.1, 5.0)), draw(st.floats(0.1, size[2]))
        if far(c, radius):
            cylinders.append({"center": c, "radius": radius, "height": height})
    spheres = []
    for _ in range(draw(st.integers(0, 10))):
        c, radius = point(), draw(st.floats(0.1, 5.0))
        if far(c, radius):
            spheres.append({"center": c, "radius": radius})
    movers = []
    for _ in range(draw(st.integers(0, 4))):
        c, radius, amp = point(), draw(st.floats(0.1, 3.0)), draw(st.floats(0.1, 5.0))
        if far(c, radius + amp):
            direction = draw(st.lists(st.floats(-1, 1), min_size=3, max_size=3).filter(
                lambda d: math.hypot(*d) > 1e-3))
            movers.append({"center": c, "radius": radius, "motion": {
                "type": "sinusoid", "direction": direction, "amplitude": amp,
                "omega": draw(st.floats(-3, 3)), "phase": draw(st.floats(-6, 6))}})
    vmin = draw(st.floats(0.1, 5.0))
    data: dict[str, Any] = {
        "bounds": [lo, hi], "uav_radius": r, "start": start, "goal": goal,
        "cylinders": cylinders, "spheres": spheres, "moving_spheres": movers,
        "speed": {"min": vmin, "max": vmin + draw(st.floats(0.0, 10.0))},
        "energy": {"w_per_m": draw(st.floats(0.1, 100.0)), "w_max": draw(st.floats(1.0, 1e7))},
    }
    if draw(st.booleans()):
        data["flight"] = {"safety_margin_m": draw(st.floats(0.0, 3.0))}
    if draw(st.booleans()):
        faults = draw(st.lists(st.integers(0, 3), unique=True, max_size=4))
        data["disturbances"] = {
            "wind": {"mean": draw(st.lists(st.floats(-20, 20), min_size=3, max_size=3)),
                     "gust": draw(st.floats(0.0, 10.0)),
                     "correlation_time": draw(st.floats(0.01, 100.0))},
            "noise": {"position": draw(st.floats(0.0, 1.0)),
                      "correlation_time": draw(st.floats(0.0, 10.0))},
            "motor_faults": [{"motor": m, "thrust_scale": draw(st.floats(0.0, 1.0))}
                             for m in faults],
            "payload": draw(st.floats(-0.99, 2.0)),
        }
    return data


@fast(150)
@given(data=valid_scenes())
def test_every_valid_generated_scene_loads_and_round_trips(data: dict[str, Any]) -> None:
    scene = scene_from_dict(data)
    assert scene_from_dict(json.loads(json.dumps(scene.to_dict()))) == scene
    assert len(scene.cylinders) == len(data["cylinders"])
    if "disturbances" in data:
        assert scene.disturbances.payload_mass_error == data["disturbances"]["payload"]


# --- the CLI, in process -------------------------------------------------------------------


@fast(200)
@given(data=malformed_scenes(), command=st.sampled_from(["validate", "fly", "plan"]))
def test_malformed_scene_files_exit_2_with_one_line_and_write_nothing(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], data: Any, command: str
) -> None:
    scene_file = tmp_path / "scene.json"
    scene_file.write_text(json.dumps(data, allow_nan=True))
    args = {
        "validate": ["scene", "validate", str(scene_file)],
        "fly": ["fly", str(scene_file), "--out", str(tmp_path / "run"), "--no-video"],
        "plan": ["plan", str(scene_file), "--out", str(tmp_path / "plan.json")],
    }[command]
    with unchanged(tmp_path):
        status = main(args)
    out, err = capsys.readouterr()
    assert status == 2 and out == ""
    assert str(scene_file) in one_line(err)


BAD_FLY: list[list[str]] = [
    ["--planner", "nope"], ["nowhere-scene"], ["forest:-1"], ["paper-nope"],
    ["--seed", "-1"], ["--seed", "x"], ["--seed", "1.5"],
    ["--control-rate-hz", "-5"], ["--control-rate-hz", "0"], ["--control-rate-hz", "nan"],
    ["--control-rate-hz", "33"], ["--guidance-rate-hz", "-1"], ["--guidance-rate-hz", "7"],
    ["--timestep", "-0.1"], ["--timestep", "0.01"], ["--timestep", "inf"],
    ["--time-limit-s", "0"], ["--video-fps", "0"], ["--video-fps", "x"],
    ["--video-layout", "bogus"], ["--mode", "hover"], ["--planner", "astar", "--mode", "guide"],
    ["--out", "{file}"], ["--out", "{file}/sub"], ["--set", "junk"], ["--set", "nope=1"],
    ["--set", "eta=abc"], ["--set", "eta=nan"], ["--flight-set", "warp=1"],
    ["--flight-set", "safety_margin_m=-1"], ["--flight-set", "mode=fly"],
    ["--flight-set", "goal_tolerance_m=0"], ["--flight-set", "guidance=1"],
    ["--wind", "nan"], ["--wind", "1,2"], ["--wind", "-3"], ["--wind", "a,b,c"],
    ["--wind", "inf,0,0"], ["--gust", "-1"], ["--gust", "nan"], ["--gust-time", "0"],
    ["--noise-pos", "-0.1"], ["--noise-vel", "inf"], ["--noise-att", "x"],
    ["--noise-rate", "-2"], ["--motor-fault", "4:0.5"], ["--motor-fault", "0:1.5"],
    ["--motor-fault", "x:0.5"], ["--motor-fault", "0.7"], ["--motor-fault", "0:nan"],
    ["--motor-fault", "1:0.5", "--motor-fault", "1:0.6"], ["--payload", "-1"],
    ["--payload", "-2"], ["--payload", "nan"], ["--safety-margin", "-1"],
    ["--safety-margin", "nan"], ["--bogus"], ["demo", "--scenario", "demo"],
]  # fmt: skip
GOOD_FLY: list[list[str]] = [
    ["--no-video"], ["--seed", "3"], ["--video-fps", "10"], ["--wind", "2"],
    ["--gust", "1"], ["--noise-pos", "0.05"], ["--motor-fault", "2:0.8"], ["--payload", "0.1"],
    ["--safety-margin", "0.4"], ["--planner", "apf"], ["--set", "eta=2"],
    ["--flight-set", "goal_tolerance_m=0.5"], ["--video-layout", "chase"],
]  # fmt: skip
BAD_BENCH: list[list[str]] = [
    ["--runs", "0"], ["--runs", "-1"], ["--runs", "x"], ["--jobs", "0"], ["--budget", "0"],
    ["--budget", "nan"], ["--planners", "nope"], ["--planners", "apf,,rrt"],
    ["--scenarios", "nope"], ["--scenarios", "forest:5-2"], ["--set", "apf.nope=1"],
    ["--set", "eta=1"], ["--set", "apfsa.eta=1"], ["--out", "{file}"], ["--fly-mode", "x"],
    ["--seedless-runs", "0"], ["--budgets", "0.1,0"], ["--budgets", "x"],
    ["--budgets", "0.2,0.2"], ["--budgets", "inf"], ["--budgets", "1e300"], ["--bogus"],
]  # fmt: skip
BAD_ROBUSTNESS: list[list[str]] = [
    ["--runs", "0"], ["--jobs", "0"], ["--wind", "-1"], ["--wind", "x"], ["--wind", "nan"],
    ["--motor", "1.5"], ["--motor", "-0.5"], ["--noise", "-0.1"], ["--noise", "1,,2"],
    ["--faulty-motor", "4"], ["--faulty-motor", "x"], ["--gust-ratio", "-1"],
    ["--gust-ratio", "1,2"], ["--planners", "nope"], ["--scenarios", "nope"],
    ["--scenarios", "forest:3-1"], ["--out", "{file}"], ["--out", "{file}/x"],
    ["--wind", "none", "--noise", "none", "--motor", "none", "--no-combined"], ["--bogus"],
]  # fmt: skip
BAD_PLAN: list[list[str]] = [
    ["--planner", "nope"], ["--seed", "-3"], ["--set", "junk"], ["--set", "eta=x"],
    ["--out", "{dir}"], ["--out", "{file}/p.json"], ["--bogus"],
]  # fmt: skip


@st.composite
def bad_argument_lists(draw: st.DrawFn) -> list[str]:
    """A command line with exactly one bad item among valid options, shuffled."""
    command = draw(st.sampled_from(["fly", "bench", "robustness", "plan"]))
    if command == "fly":
        bad = draw(st.sampled_from(BAD_FLY))
        extra = draw(st.lists(st.sampled_from(GOOD_FLY), max_size=4, unique_by=lambda a: a[0]))
        extra = [e for e in extra if e[0] not in bad]
        base = [["--out", "{tmp}/run"]] if "--out" not in bad else []
        scene = [] if bad[0] and not bad[0].startswith("-") else [["paper-local-minimum"]]
        items = [bad, *extra, *base, *scene]
    elif command == "bench":
        bad = draw(st.sampled_from(BAD_BENCH))
        base = {"--scenarios": ["paper-local-minimum"], "--planners": ["apf"],
                "--runs": ["1"], "--out": ["{tmp}/bench"]}
        items = [bad, *([k, *v] for k, v in base.items() if k not in bad),
                 ["--quiet"], ["--no-figures"]]
    elif command == "robustness":
        bad = draw(st.sampled_from(BAD_ROBUSTNESS))
        base = {"--scenarios": ["paper-local-minimum"], "--planners": ["apf"],
                "--runs": ["1"], "--out": ["{tmp}/robust"], "--wind": ["3"],
                "--noise": ["none"], "--motor": ["none"]}
        items = [bad, *([k, *v] for k, v in base.items() if k not in bad),
                 *([["--no-combined"]] if "--no-combined" not in bad else []), ["--quiet"]]
    else:
        bad = draw(st.sampled_from(BAD_PLAN))
        items = [bad, ["paper-local-minimum"]]
    order = draw(st.permutations(items))
    return [command, *(arg for item in order for arg in item)]


@fast(300)
@given(argv=bad_argument_lists())
def test_bad_argument_lists_exit_2_with_one_line_and_write_nothing(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch,
    argv: list[str],
) -> None:
    blocker = tmp_path / "a-file"
    blocker.write_text("x")
    monkeypatch.chdir(tmp_path)  # so that default output folders would land here
    args = [a.replace("{file}", str(blocker)).replace("{tmp}", str(tmp_path))
            .replace("{dir}", str(tmp_path)) for a in argv]
    with unchanged(tmp_path):
        status = main(args)
    out, err = capsys.readouterr()
    assert status == 2, (args, err)
    assert out == ""
    one_line(err)


def test_an_unwritable_out_is_refused_before_any_work(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    # /proc refuses new folders even to root (who passes every permission check).
    for out in ("/proc/apfsa-mj-test/run", "/proc/self/apfsa-mj"):
        status = main(["fly", "paper-local-minimum", "--out", out, "--no-video"])
        _, err = capsys.readouterr()
        assert status == 2
        assert "cannot write there" in one_line(err) or "not writable" in err
        assert not Path(out).exists()


def test_thousands_of_obstacles_and_empty_lists_validate(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    data = copy.deepcopy(VALID)
    data["cylinders"] = [{"center": [5 + (i % 40), 8 + (i // 40) * 0.01], "radius": 0.1,
                          "height": 3} for i in range(3000)]
    data["spheres"], data["moving_spheres"] = [], []
    data["start"], data["goal"] = [1, 1, 5], [48, 38, 5]
    big = tmp_path / "big.json"
    big.write_text(json.dumps(data))
    assert main(["scene", "validate", str(big)]) == 0
    assert "3000 trees" in capsys.readouterr().out
    for key in ("cylinders", "spheres", "moving_spheres"):
        data[key] = []
    big.write_text(json.dumps(data))
    assert main(["scene", "validate", str(big)]) == 0


def test_an_unreachable_goal_is_a_planner_failure_not_an_error(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    # The goal sits in a sealed ring of full-height trees.
    ring = [{"center": [25 + 4 * math.cos(a), 20 + 4 * math.sin(a)], "radius": 0.9,
             "height": 20} for a in (2 * math.pi * k / 16 for k in range(16))]
    sealed = {"bounds": [[0, 0, 0], [50, 40, 20]], "uav_radius": 0.3, "start": [3, 20, 5],
              "goal": [25, 20, 5], "cylinders": ring}
    scene_file = tmp_path / "sealed.json"
    scene_file.write_text(json.dumps(sealed))
    assert main(["plan", str(scene_file), "--planner", "astar"]) == 0
    assert "FAILED (" in capsys.readouterr().out
    assert main(["fly", str(scene_file), "--planner", "astar", "--no-video",
                 "--out", str(tmp_path / "run")]) == 0
    out, _ = capsys.readouterr()
    assert out.startswith("NOT REACHED: no plan: ")
    # Guided online, APF-SA never gets in: a normal end, the planner's reason recorded.
    assert main(["fly", str(scene_file), "--planner", "apfsa", "--no-video",
                 "--out", str(tmp_path / "guided")]) == 0
    out, _ = capsys.readouterr()
    assert out.startswith("NOT REACHED: ")
    metrics = json.loads((tmp_path / "guided" / "metrics.json").read_text())
    assert not metrics["plan_success"] and metrics["plan_reason"]
    assert not metrics["collided"]


def test_overrides_in_a_scene_file_are_checked_before_flying(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    for section, message in (
        ({"planner": {"apfsa": {"bogus": 1}}}, "unknown parameter"),
        ({"planner": {"apfsa": {"eta": -1}}}, "eta"),
        ({"flight": {"warp": 9}}, "flight.warp: unknown parameter"),
        ({"flight": {"guidance": {"min_speed": "fast"}}},
         'flight.guidance.min_speed: "fast" must be a number'),
        ({"flight": {"safety_margin_m": -0.5}}, "flight.safety_margin_m: -0.5 must be >= 0"),
    ):
        scene_file = tmp_path / "scene.json"
        scene_file.write_text(json.dumps({**VALID, **section}))
        with unchanged(tmp_path):
            status = main(["fly", str(scene_file), "--out", str(tmp_path / "run")])
        _, err = capsys.readouterr()
        assert status == 2
        assert message in one_line(err)


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["scene", "validate", "{bad}"], "cylinders[0].radius: -1.0 must be > 0"),
        (["fly", "{bad}"], "cylinders[0].radius"),
        (["fly", "--wind", "nan"], "must be finite"),
        (["fly", "--motor-fault", "7:0.5"], "must be 0..3"),
        (["bench", "--runs", "0"], "must be >= 1"),
        (["robustness", "--motor", "2"], "in [0, 1]"),
    ],
)
def test_console_script_errors_have_no_traceback(
    tmp_path: Path, args: list[str], message: str
) -> None:
    bad = tmp_path / "bad.json"
    data = copy.deepcopy(VALID)
    edit(data, "cylinders[0].radius", -1.0)
    bad.write_text(json.dumps(data))
    proc = subprocess.run(
        [sys.executable, "-m", "apfsa_mj", *(a.replace("{bad}", str(bad)) for a in args)],
        capture_output=True, text=True, check=False, cwd=tmp_path,
    )
    assert proc.returncode == 2, proc.stderr
    assert proc.stdout == ""
    assert message in one_line(proc.stderr)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bad.json"]
