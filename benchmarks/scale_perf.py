"""Scale: forests of 120, 1,000, 10,000 and 40,000 trees, measured in one run.

For each size it prints:

* **bare mj_step**: microseconds per step of a *minimal* MuJoCo world holding every
  tree of the scene (static cylinders) and one free body, no sensors, stepped in C
  (``nstep``): what physics alone costs when the whole forest is in the model;
* **physics step**: microseconds per step of the project's simulation
  (:class:`~apfsa_mj.sim.simulation.Simulation`, the culled world with its obstacle
  pool, contact and no-fly sensors and per-step checks) while the PD flies the UAV
  along the planned route at 2 m/s (steps spent in contact are printed: a flight into
  a tree would time MuJoCo's contact solver instead);
* **closed-loop RTF**: simulated over wall time of physics + PD + APF-SA guidance
  (:class:`~apfsa_mj.flight.loop.Flight`, no video, no files) on a 250 m route;
* **plan / 100 m**: APF-SA+ and APF-SA planning time per 100 m of that route;
* **.rrd**: size and write time of ``run.rrd`` for that flight.

The closed loop is the best of ``--repeats`` flights, like every other timing. Then the
load (parse and validate) time of a 40,000-tree scene file, wall and CPU.

Then the peak memory (``ru_maxrss`` of a child process running ``apfsa-mj fly ...
--no-video`` to the end, files included) of a 400 m flight through the 40,000-tree
region and of the whole 2.8 km route of the 10,000-tree area; and planning in clutter:
APF-SA+ and APF-SA on a 250 m route through a canopy of full-height trunks with 1.5 m
gaps, against RRT* at its 1 s budget, in the same run. Each target of issue 12 is
printed with its measured value and whether it is met.

Usage::

    python benchmarks/scale_perf.py [--repeats 3] [--skip-memory]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from apfsa_mj.flight.config import FlightConfig
from apfsa_mj.flight.loop import Flight
from apfsa_mj.flight.view import planning_view
from apfsa_mj.geometry import static_clearance
from apfsa_mj.outputs.recording import write_recording
from apfsa_mj.planners import make_planner
from apfsa_mj.scenarios import get_scene
from apfsa_mj.scenarios.forest import ForestConfig, make_forest
from apfsa_mj.scene import Scene, load_scene
from apfsa_mj.sim._mujoco import mujoco
from apfsa_mj.sim.simulation import Simulation
from controllers.cascaded_pd import CascadedPD

ROUTE_M = 250.0


def pin_to_one_core() -> str:
    """Run on a single CPU; return which one."""
    if hasattr(os, "sched_setaffinity"):
        cpu = min(os.sched_getaffinity(0))
        os.sched_setaffinity(0, {cpu})
        return f"cpu {cpu}"
    return "unpinned"


def scales() -> list[tuple[str, Scene]]:
    """The four forests: forest:0, a 632 m forest, area:0 and region:0."""
    thousand = make_forest(
        0,
        ForestConfig(size=(632.0, 632.0, 20.0), goal=(622.0, 622.0, 6.0), trees=1000, no_fly=10),
        name="forest 632 m",
    )
    return [
        ("120", get_scene("forest:0")),
        ("1,000", thousand),
        ("10,000", get_scene("area:0")),
        ("40,000", get_scene("region:0")),
    ]


def free_point(scene: Scene, near: np.ndarray, clearance: float = 2.0) -> np.ndarray:
    """The first point on a spiral around ``near`` with ``clearance`` [m] to every obstacle."""
    for k in range(2000):
        angle, radius = 0.7 * k, 0.25 * k
        p = near + np.array([radius * math.cos(angle), radius * math.sin(angle), 0.0])
        if float(static_clearance(scene, p)[0]) >= clearance:
            return p
    raise SystemExit(f"no free point near {near}")


def route(scene: Scene, length: float, far: bool) -> Scene:
    """``scene`` with a diagonal route of ``length`` [m], far from the origin if asked."""
    if not far:
        return scene
    centre = 0.75 * scene.upper
    half = 0.5 * length / math.sqrt(2.0)
    start = free_point(scene, np.array([centre[0] - half, centre[1] - half, 4.0]))
    goal = free_point(scene, np.array([centre[0] + half, centre[1] + half, 6.0]))
    return dataclasses.replace(scene, start=tuple(start.tolist()), goal=tuple(goal.tolist()))


def minimal_world_step_us(scene: Scene, steps: int, repeats: int) -> float:
    """Microseconds per ``mj_step`` of every tree of ``scene`` plus one free body."""
    spec = mujoco.MjSpec()
    spec.option.timestep = 0.005
    world = spec.worldbody
    for c in scene.cylinders:
        world.add_geom(
            type=mujoco.mjtGeom.mjGEOM_CYLINDER,
            size=[c.radius, 0.5 * c.height, 0.0],
            pos=[c.center[0], c.center[1], 0.5 * c.height],
        )
    body = world.add_body(pos=list(scene.start))
    body.add_freejoint()
    body.add_geom(type=mujoco.mjtGeom.mjGEOM_BOX, size=[0.2, 0.2, 0.05], mass=1.3)
    model = spec.compile()
    model.opt.gravity[:] = 0.0  # it stays where it is: the same world every step
    data = mujoco.MjData(model)
    best = math.inf
    for _ in range(repeats):
        mujoco.mj_resetData(model, data)
        began = time.perf_counter()
        mujoco.mj_step(model, data, nstep=steps)
        best = min(best, time.perf_counter() - began)
    return best / steps * 1e6


def along(waypoints: np.ndarray, distance: float) -> np.ndarray:
    """The point ``distance`` [m] along a polyline (its end beyond it)."""
    seg = np.diff(waypoints, axis=0)
    lengths = np.linalg.norm(seg, axis=1)
    ends = np.cumsum(lengths)
    k = int(np.searchsorted(ends, distance))
    if k >= len(seg):
        return waypoints[-1]
    before = ends[k] - lengths[k]
    return waypoints[k] + seg[k] * ((distance - before) / max(lengths[k], 1e-12))


def project_step_us(scene: Scene, path: np.ndarray, steps: int, repeats: int) -> tuple[float, int]:
    """Microseconds per physics step of the project's simulation, flying ``path`` at 2 m/s.

    The PD follows a point that moves along the planned path, so the UAV flies between
    the trees (a flight into one would time the contact solver instead). Returns the
    best time and the number of physics steps with a contact in the last repeat.
    """
    sim = Simulation.from_scene(scene)
    ctl = CascadedPD(sim.vehicle)
    best, touching = math.inf, 0
    for _ in range(repeats):
        sim.reset()
        wall, touching = 0.0, 0
        for k in range(steps // 2):
            t = 2 * k * sim.timestep
            ref = along(path, 2.0 * t)
            ahead = along(path, 2.0 * t + 0.2)
            velocity = (ahead - ref) / 0.1
            ctrl = ctl.update_flat(sim.state_flat(), ref.tolist(), velocity.tolist(), 0.0)
            sim.set_motors(ctrl)
            began = time.perf_counter()
            sim.step(2)
            wall += time.perf_counter() - began
            touching += sim.data.ncon > 0
        best = min(best, wall)
    return best / steps * 1e6, touching


def closed_loop(scene: Scene, repeats: int) -> tuple[float, Flight]:
    """Best real-time factor of physics + PD + APF-SA guidance on ``scene``'s route."""
    cfg = FlightConfig()
    view = planning_view(scene, cfg)
    plan = make_planner("apfsa", view).plan(0)
    best, kept = 0.0, None
    for _ in range(repeats):
        flight = Flight(scene, "apfsa", plan, cfg, planning_scene=view)
        flight.run()
        rtf = flight.sim.time / flight.loop_wall_s
        if kept is None or rtf > best:
            best, kept = rtf, flight
    assert kept is not None
    return best, kept


def load_and_validate_s(scene: Scene, repeats: int) -> tuple[float, float]:
    """Best wall and CPU time [s] of ``load_scene`` (parse and validate) of ``scene``'s file."""
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "scene.json"
        path.write_text(json.dumps(scene.to_dict()))
        wall = cpu = math.inf
        for _ in range(repeats):
            began, began_cpu = time.perf_counter(), time.process_time()
            loaded = load_scene(path)
            wall = min(wall, time.perf_counter() - began)
            cpu = min(cpu, time.process_time() - began_cpu)
        assert len(loaded.cylinders) == len(scene.cylinders)
        return wall, cpu


def planning_per_100m(scene: Scene, planner: str, repeats: int) -> tuple[float, bool]:
    """Best planning time [ms] per 100 m of straight-line route, and success."""
    view = planning_view(scene, FlightConfig())
    best, ok = math.inf, True
    for _ in range(repeats):
        result = make_planner(planner, view).plan(0)
        best = min(best, result.planning_time_s)
        ok = ok and result.success
    return best * 1e3 / (scene.straight_line_length / 100.0), ok


def rrd(scene: Scene, flight: Flight) -> tuple[float, float]:
    """Size [MB] and write time [s] of ``run.rrd`` for ``flight``."""
    log = flight.recorder.finish()
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "run.rrd"
        began = time.perf_counter()
        write_recording(path, scene, log, planned_path=flight.plan.waypoints,
                        series={"speed": (log.t, log.speed)})
        wall = time.perf_counter() - began
        return path.stat().st_size / 1e6, wall


def peak_memory_mb(scene: Scene) -> tuple[float, str, float]:
    """Peak RSS [MB] of ``apfsa-mj fly`` on ``scene`` (no video), its end and wall [s]."""
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "scene.json"
        path.write_text(json.dumps(scene.to_dict()))
        out = Path(tmp) / "run"
        began = time.perf_counter()
        proc = subprocess.Popen(
            [sys.executable, "-m", "apfsa_mj", "fly", str(path), "--planner", "apfsa",
             "--no-video", "--out", str(out)],
            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
            env=dict(os.environ, MUJOCO_GL="egl"),
        )
        _, status, usage = os.wait4(proc.pid, 0)
        wall = time.perf_counter() - began
        if status != 0:
            raise SystemExit(f"fly failed: {proc.stderr.read().decode() if proc.stderr else ''}")
        metrics = json.loads((out / "metrics.json").read_text())
        return usage.ru_maxrss / 1024.0, metrics["end_reason"], wall


def canopy() -> Scene:
    """A seeded canopy: 200 full-height trunks, 1.5 m apart at least, on a 255 m route."""
    return make_forest(
        3,
        ForestConfig(trees=200, tree_height=(20.0, 20.0), tree_gap=1.5, no_fly=0),
        name="canopy",
    )


def verdict(ok: bool) -> str:
    return "met" if ok else "NOT met"


def main() -> None:
    """Run every measurement and print the figures."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--steps", type=int, default=4000, help="physics steps per timing")
    parser.add_argument("--skip-memory", action="store_true")
    args = parser.parse_args()
    where = pin_to_one_core()
    print(f"scale_perf: {where}, MuJoCo {mujoco.__version__}, best of {args.repeats}")
    header = (f"{'trees':>7} {'bare mj_step':>13} {'physics step':>13} {'loop RTF':>9} "
              f"{'APF-SA+/100m':>13} {'APF-SA/100m':>12} {'.rrd MB':>8} {'.rrd s':>7}")
    print(header)
    rows: dict[str, dict[str, float]] = {}
    for label, scene in scales():
        far = label != "120"
        flown = route(scene, ROUTE_M, far)
        bare = minimal_world_step_us(scene, args.steps, args.repeats)
        rtf, flight = closed_loop(flown, args.repeats)
        step, touching = project_step_us(flown, flight.plan.waypoints, args.steps, args.repeats)
        plus, plus_ok = planning_per_100m(flown, "apfsa-plus", args.repeats)
        paper, paper_ok = planning_per_100m(flown, "apfsa", args.repeats)
        size, wall = rrd(flown, flight)
        rows[label] = {"bare": bare, "step": step, "rtf": rtf, "plus": plus, "paper": paper}
        print(f"{label:>7} {bare:10.1f} us {step:10.1f} us {rtf:8.0f}x {plus:10.2f} ms "
              f"{paper:9.2f} ms {size:8.2f} {wall:7.2f}"
              f"   ({flight.end_reason}{'' if plus_ok and paper_ok else ', a plan failed'}"
              f"{f', {touching} steps in contact while timing' if touching else ''})")
    bare_rtf = 0.005 / (rows["120"]["bare"] * 1e-6)
    print(f"\nbare mj_step at 120 trees: {bare_rtf:.0f}x real time (minimal world, dt 5 ms)")

    wall, cpu = load_and_validate_s(get_scene("region:0"), args.repeats)
    print(f"load and validate a 40,000-tree scene file: {wall:.2f} s wall, {cpu:.2f} s CPU")

    memory = None
    if not args.skip_memory:
        region = get_scene("region:0")
        short = route(region, 400.0, far=True)
        area = get_scene("area:0")
        memory = (peak_memory_mb(short), peak_memory_mb(area))
        for (mb, end, wall), what in zip(
            memory, ("400 m through 40,000 trees", "2.8 km through 10,000 trees"), strict=True
        ):
            print(f"peak memory, {what}: {mb:.0f} MB ({end}, {wall:.0f} s wall with files)")

    scene = canopy()
    view = planning_view(scene, FlightConfig())
    clutter = {}
    for planner in ("apfsa-plus", "apfsa", "rrtstar"):
        times, ok = [], True
        for _ in range(args.repeats if planner != "rrtstar" else 1):
            result = make_planner(planner, view).plan(0)
            times.append(result.planning_time_s)
            ok = ok and result.success
        clutter[planner] = (min(times), ok)
        print(f"canopy ({len(scene.cylinders)} full-height trunks, 1.5 m gaps, "
              f"{scene.straight_line_length:.0f} m): {planner:<10} {min(times) * 1e3:8.1f} ms "
              f"({'reached' if ok else 'failed'})")

    print("\ntargets (issue 12)")
    base = rows["120"]["rtf"]
    for label in ("10,000", "40,000"):
        ratio = rows[label]["rtf"] / base
        print(f"  closed-loop RTF at {label} trees / at 120: {ratio:.2f} (>= 0.5) "
              f"{verdict(ratio >= 0.5)}")
    ratio = base / bare_rtf
    print(f"  closed loop at 120 trees / bare mj_step of the minimal world: {ratio:.2f} (>= 0.4) "
          f"{verdict(ratio >= 0.4)}")
    if memory is not None:
        print(f"  peak memory, 400 m through 40,000 trees: {memory[0][0]:.0f} MB (< 1500) "
              f"{verdict(memory[0][0] < 1500)}")
        print(f"  peak memory, 2.8 km through 10,000 trees: {memory[1][0]:.0f} MB (< 1000) "
              f"{verdict(memory[1][0] < 1000)}")
    ratio = rows["40,000"]["plus"] / rows["120"]["plus"]
    print(f"  APF-SA+ planning per 100 m, 40,000 trees / 120 trees: {ratio:.2f} (<= 1.5) "
          f"{verdict(ratio <= 1.5)}")
    rrt = clutter["rrtstar"][0]
    for planner in ("apfsa-plus", "apfsa"):
        share = clutter[planner][0] / rrt
        print(f"  canopy: {planner} / RRT* at its budget: 1/{1 / share:.0f} (< 1/20) "
              f"{verdict(share < 0.05 and clutter[planner][1])}")


if __name__ == "__main__":
    main()
