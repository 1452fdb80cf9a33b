"""The compiled plain steps give the Python stepper's tracks bit for bit, and do run.

The Python stepper (:meth:`PotentialFieldStepper._advance`) is the reference: each case
plans the same scene with the compiled plain steps and with them switched off (the
stepper's ``_plain_setup`` returning None) and compares waypoints, times, diagnostics
and counters exactly. The cases cover the classic field, the paper's modified field
with SA escapes, APF-SA+ with its routes, no-fly spheres, a floor, a terrain and a step
budget.
"""

from __future__ import annotations

import dataclasses
import math
import os
import subprocess
import sys
from typing import Any

import numpy as np
import pytest

from apfsa_mj.planners import make_planner
from apfsa_mj.planners.base import PlanResult
from apfsa_mj.planners.plain_steps import plain_step_kernel
from apfsa_mj.planners.potential import PotentialFieldStepper
from apfsa_mj.scenarios import get_scene
from apfsa_mj.scene import Scene
from tests.terrain import ridge_scene

pytestmark = pytest.mark.skipif(plain_step_kernel() is None, reason="needs numba")


def _plan(name_or_scene: str | Scene, planner: str, overrides: dict[str, Any] | None,
          track: bool) -> PlanResult:
    scene = get_scene(name_or_scene) if isinstance(name_or_scene, str) else name_or_scene
    p = make_planner(planner, scene, overrides)
    return p.track(0) if track else p.plan(0)  # type: ignore[attr-defined, no-any-return]


def _same(a: PlanResult, b: PlanResult) -> None:
    assert a.reason == b.reason and a.success == b.success
    assert a.waypoints.tobytes() == b.waypoints.tobytes()
    assert a.times.tobytes() == b.times.tobytes()
    assert a.energy_j == b.energy_j and a.sa_escapes == b.sa_escapes
    assert a.extra == b.extra
    if a.diagnostics is None or b.diagnostics is None:
        assert a.diagnostics is None and b.diagnostics is None
        return
    for field in ("attractive", "repulsive", "resultant", "temperature", "sa_accepted",
                  "sa_rejected", "escape"):
        x, y = getattr(a.diagnostics, field), getattr(b.diagnostics, field)
        assert x.shape == y.shape and x.dtype == y.dtype, field
        assert x.tobytes() == y.tobytes(), field


CASES = [
    ("forest:3", "apf", None, True),  # the classic field
    ("forest:3", "apfsa", None, True),
    ("paper-local-minimum", "apfsa", None, True),  # SA escapes between plain runs
    ("cup:0", "apfsa-plus", None, False),  # a route, then the shortened path
    ("wall:0", "apfsa-plus", None, True),
    ("paper-complex", "apfsa", None, True),  # no-fly and moving spheres
    ("forest:2", "apfsa", {"max_steps": 300}, True),  # the step budget
    ("ridge", "apfsa", None, True),  # a terrain
    ("ridge-floor", "apfsa-plus", None, False),  # and a floor
]


def _scene(name: str) -> str | Scene:
    if name == "ridge":
        return ridge_scene()
    if name == "ridge-floor":
        return dataclasses.replace(ridge_scene(), floor_m=1.0)
    return name


@pytest.mark.parametrize(("name", "planner", "overrides", "track"), CASES,
                         ids=[f"{c[0]}-{c[1]}" for c in CASES])
def test_compiled_plain_steps_give_the_python_track_bit_for_bit(
    name: str, planner: str, overrides: dict[str, Any] | None, track: bool,
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    compiled = _plan(_scene(name), planner, overrides, track)
    monkeypatch.setattr(PotentialFieldStepper, "_plain_setup", lambda self: None)
    reference = _plan(_scene(name), planner, overrides, track)
    _same(compiled, reference)
    assert compiled.extra["steps"] > 50  # long enough to have had plain runs


def test_most_steps_of_a_forest_track_are_taken_compiled(monkeypatch: pytest.MonkeyPatch) -> None:
    counted = {"compiled": 0, "python": 0}
    plain_run, advance = PotentialFieldStepper.plain_run, PotentialFieldStepper._advance

    def counting_run(self: PotentialFieldStepper, *args: Any) -> int:
        n = plain_run(self, *args)
        counted["compiled"] += n
        return n

    def counting_advance(self: PotentialFieldStepper, *args: Any) -> Any:
        counted["python"] += 1
        return advance(self, *args)

    monkeypatch.setattr(PotentialFieldStepper, "plain_run", counting_run)
    monkeypatch.setattr(PotentialFieldStepper, "_advance", counting_advance)
    result = make_planner("apfsa", get_scene("forest:0")).track(0)
    assert result.success
    steps = result.extra["steps"]
    assert counted["compiled"] + counted["python"] == steps
    # A Python step where the neighbour list is rebuilt, about every skin / ds steps.
    assert counted["compiled"] > 0.9 * steps


def test_a_stepper_left_in_the_middle_goes_on_in_python_as_the_reference_would() -> None:
    scene = get_scene("forest:1")
    planner = make_planner("apfsa", scene)
    whole = planner.track(0)
    stepper = planner.stepper(0)  # type: ignore[attr-defined]
    s = scene.start
    here = (float(s[0]), float(s[1]), float(s[2]))
    raw = stepper._advance(here, 0.0)  # the first step builds the neighbour list
    here, t = raw.waypoint, raw.dt
    block = np.empty((8, 17))
    n = stepper.plain_run(here, t, block)
    assert n == 8  # a full block: the run was cut by its size, not by a step
    assert block[:n, 0:3].tobytes() == whole.waypoints[2 : 2 + n].tobytes()
    assert block[:n, 16].tobytes() == whole.times[2 : 2 + n].tobytes()
    here = (float(block[n - 1, 0]), float(block[n - 1, 1]), float(block[n - 1, 2]))
    t = float(block[n - 1, 16])
    for k in range(2 + n, 2 + n + 30):  # Python steps from the state the kernel left
        raw = stepper._advance(here, t)
        t += raw.dt
        here = raw.waypoint
        assert here == tuple(whole.waypoints[k].tolist()) and t == whole.times[k]


def test_the_kernels_hypot_is_cpythons_hypot_bit_for_bit() -> None:
    """numba's own math.hypot is the C library's; the kernel's must be CPython's."""
    rng = np.random.default_rng(3)
    n = 200_000
    x = rng.normal(size=n) * 10.0 ** rng.uniform(-10, 10, n)
    y = rng.normal(size=n) * 10.0 ** rng.uniform(-10, 10, n)
    y[::5] = x[::5] * rng.uniform(0.99, 1.01, len(x[::5]))  # near-equal sides
    compiled = plain_step_kernel()[1]
    pairs = list(zip(x.tolist(), y.tolist(), strict=True))
    pairs += [(0.0, 0.0), (-0.0, 2.0), (3.0, 4.0), (1e308, 1e308), (5e-324, 5e-324),
              (1e-310, 3e-310), (math.inf, math.nan), (math.nan, 1.0)]
    for a, b in pairs:
        assert _bits(compiled(a, b)) == _bits(math.hypot(a, b)), (a, b)


def test_no_kernel_when_the_compiled_hypot_is_not_the_interpreters(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """A hypot that differs from math.hypot (another interpreter) means Python steps."""
    from apfsa_mj.planners import plain_steps

    monkeypatch.setattr(plain_steps, "_CACHE", {})
    monkeypatch.setattr(plain_steps.math, "hypot", lambda a, b: (a * a + b * b) ** 0.5 + 1e-12)
    assert plain_steps.plain_step_kernel() is None


def _bits(v: float) -> bytes:
    return np.float64(v).tobytes() if not math.isnan(v) else b"nan"


@pytest.mark.parametrize(("name", "planner"), [("forest:0", "apfsa"), ("forest:0", "apfsa-plus"),
                                              ("ridge", "apfsa")])
def test_online_steps_from_measured_positions_are_the_python_steps(
    name: str, planner: str
) -> None:
    """``step()`` takes a plain step compiled: the same outputs from the same positions."""
    scene = ridge_scene() if name == "ridge" else get_scene(name)
    compiled = make_planner(planner, scene).stepper(0)  # type: ignore[attr-defined]
    reference = make_planner(planner, scene).stepper(0)  # type: ignore[attr-defined]
    reference._plain = None
    taken: list[int] = []
    run = compiled.plain_run

    def counting_run(*args: Any) -> int:
        taken.append(run(*args))
        return taken[-1]

    compiled.plain_run = counting_run
    rng = np.random.default_rng(5)
    position, t = scene.start_array.copy(), 0.0
    for _ in range(400):  # a UAV that follows each waypoint with a tracking error
        a, b = compiled.step(position, t), reference.step(position, t)
        for field in ("waypoint", "direction", "attractive", "repulsive", "resultant"):
            assert getattr(a, field).tobytes() == getattr(b, field).tobytes(), field
        assert (a.speed, a.temperature, a.escape, a.status, a.potential, a.clearance) == (
            b.speed, b.temperature, b.escape, b.status, b.potential, b.clearance)
        if a.status is not None:
            break
        position = position + 0.8 * (a.waypoint - position) + rng.normal(0.0, 0.02, 3)
        t += 0.04
    assert compiled.steps == reference.steps > 150
    assert compiled.travelled == reference.travelled
    assert sum(taken) > 0.8 * compiled.steps  # most were compiled


def test_load_plain_steps_loads_the_kernel_before_any_plan() -> None:
    """A bench loads the kernel ahead of the planners' clocks (a fresh process)."""
    script = (
        "from apfsa_mj.planners.plain_steps import load_plain_steps, plain_step_kernel\n"
        "kernel = plain_step_kernel()[0]\n"
        "before = len(kernel.signatures)\n"
        "load_plain_steps()\n"
        "print(before, len(kernel.signatures))\n"
    )
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                          check=True, timeout=300, env={**os.environ, "APFSA_MJ_JIT": "1"})
    assert done.stdout.split() == ["0", "1"]


def test_the_kernels_slot_numbers_are_the_named_slots() -> None:
    """numba reads the slots as module integers: each must be its name's position."""
    from apfsa_mj.planners import plain_steps

    for k, name in enumerate(plain_steps.PARAMETERS):
        assert getattr(plain_steps, f"_{name.upper()}") == k, name
    for k, name in enumerate(plain_steps.STATE):
        assert getattr(plain_steps, f"_S_{name.upper()}") == k, name
