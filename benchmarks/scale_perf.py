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
* **.rrd**: size and write time of ``run.rrd`` for that flight;
* **video**: frames per second of that flight's video, rendered (the default
  side-by-side layout, 640x480 per camera; encoding not included).

Every timing is the best of ``--repeats``; the bare step, the closed loop and the
video, which the targets compare across sizes, are taken in rounds over the four sizes
(a slow spell of the machine slows one round of each, not all repeats of one). Then,
at 120 trees, where a guidance period (8 physics steps) of that loop goes: the same
flight again with its guidance's outputs replayed (bit for bit the same flight, with no
guidance computed: the ceiling any faster guidance could reach), and within it the
jerk-limited reference (Ruckig) and the compiled control steps (physics + PD), against
8 bare steps of the minimal world. Then the load (parse and validate) time of a
40,000-tree scene file, wall and CPU.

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
import itertools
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
from apfsa_mj.flight.guidance import GuidanceOutput
from apfsa_mj.flight.loop import Flight
from apfsa_mj.flight.view import planning_view
from apfsa_mj.geometry import static_clearance
from apfsa_mj.outputs.recording import write_recording
from apfsa_mj.planners import make_planner
from apfsa_mj.scenarios import get_scene
from apfsa_mj.scenarios.forest import ForestConfig, make_forest
from apfsa_mj.scene import Scene, load_scene
from apfsa_mj.sim._mujoco import mujoco
from apfsa_mj.sim.rendering import VideoConfig, flight_frames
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


class ReplayedGuidance:
    """The outputs of an earlier flight's guidance, handed back in order: no computation.

    Flown from the same start with the same settings, the flight is the same one, bit
    for bit (checked by :func:`loop_breakdown`).
    """

    def __init__(self, outputs: list[GuidanceOutput], escapes: int) -> None:
        self._outputs = iter(outputs)
        self.escapes = escapes

    def update(self, position: np.ndarray, velocity: np.ndarray, t: float) -> GuidanceOutput:
        return next(self._outputs)


def timed(owner: object, name: str, totals: dict[str, float], key: str) -> None:
    """Replace the method ``name`` of ``owner`` by one adding its wall time to ``totals[key]``."""
    method = getattr(owner, name)

    def wrapper(*args: object) -> object:
        began = time.perf_counter()
        result = method(*args)
        totals[key] = totals.get(key, 0.0) + time.perf_counter() - began
        return result

    setattr(owner, name, wrapper)


def loop_breakdown(scene: Scene, repeats: int) -> dict[str, float]:
    """Microseconds per guidance period of the closed loop on ``scene`` and of its parts.

    ``full``: the closed loop; ``replayed``: the same flight with the guidance's outputs
    replayed (no guidance computed; best of ``repeats`` each); ``reference`` and
    ``segment``: the jerk-limited reference's calls and the compiled control steps'
    within a replayed flight (timed in a separate run: the timers cost a little).
    """
    cfg = FlightConfig()
    view = planning_view(scene, cfg)
    plan = make_planner("apfsa", view).plan(0)
    first = Flight(scene, "apfsa", plan, cfg, planning_scene=view)
    outputs: list[GuidanceOutput] = []
    update = first.guidance.update

    def recording(position: np.ndarray, velocity: np.ndarray, t: float) -> GuidanceOutput:
        output = update(position, velocity, t)
        outputs.append(output)
        return output

    first.guidance.update = recording  # type: ignore[method-assign]
    first.run()
    periods = first.control_steps / cfg.control_per_guidance

    def replayed() -> Flight:
        flight = Flight(scene, "apfsa", plan, cfg, planning_scene=view,
                        guidance=ReplayedGuidance(outputs, first.guidance.escapes))
        return flight

    full = replay = math.inf
    for _ in range(repeats):
        flight = Flight(scene, "apfsa", plan, cfg, planning_scene=view)
        flight.run()
        full = min(full, flight.loop_wall_s)
        again = replayed()
        again.run()
        if (again.end_reason, again.sim.time, again.state) != (
            first.end_reason, first.sim.time, first.state
        ):
            raise SystemExit("the replayed flight is not the flight it replays")
        replay = min(replay, again.loop_wall_s)
    totals: dict[str, float] = {}
    probe = replayed()
    for name in ("retarget", "retarget_yaw", "sample", "sample_yaw"):
        timed(probe.reference_generator, name, totals, "reference")
    if probe.segment is not None:
        timed(probe.segment, "run", totals, "segment")
    probe.run()
    per = 1e6 / periods
    return {
        "full": full * per, "replayed": replay * per,
        "reference": totals.get("reference", 0.0) * per,
        "segment": totals.get("segment", 0.0) * per,
    }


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


def video_fps(scene: Scene, flight: Flight, frames: int = 50) -> float:
    """Frames per second of ``flight``'s video rendered as ``fly`` renders it (no encoding)."""
    log = flight.recorder.finish()
    sim = flight.sim
    replay = flight_frames(sim.model, log, VideoConfig(), sim.mover_mocap_ids,
                           flight.plan.waypoints, scene=scene, spec=sim.world.spec)
    try:
        next(replay)  # the renderer is made on the first frame
        began = time.perf_counter()
        rendered = sum(1 for _ in itertools.islice(replay, frames))
        return rendered / (time.perf_counter() - began)
    finally:
        replay.close()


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
              f"{'APF-SA+/100m':>13} {'APF-SA/100m':>12} {'.rrd MB':>8} {'.rrd s':>7} "
              f"{'video':>9}")
    print(header)
    rows: dict[str, dict[str, float]] = {}
    sized = [(label, scene, route(scene, ROUTE_M, label != "120")) for label, scene in scales()]
    # What the targets compare across sizes (bare step, closed loop, video) is timed in
    # rounds over the sizes: a slow spell of the machine then slows one round of every
    # size, not every repeat of one size.
    best: dict[str, dict[str, float]] = {
        label: {"bare": math.inf, "rtf": 0.0, "fps": 0.0} for label, _, _ in sized
    }
    flights: dict[str, Flight] = {}
    for _ in range(args.repeats):
        for label, scene, flown in sized:
            kept = best[label]
            kept["bare"] = min(kept["bare"], minimal_world_step_us(scene, args.steps, 1))
            rtf, flight = closed_loop(flown, 1)
            if label not in flights or rtf > kept["rtf"]:
                kept["rtf"], flights[label] = rtf, flight
            kept["fps"] = max(kept["fps"], video_fps(flown, flight))
    for label, _, flown in sized:
        bare, rtf, fps = best[label]["bare"], best[label]["rtf"], best[label]["fps"]
        flight = flights[label]
        step, touching = project_step_us(flown, flight.plan.waypoints, args.steps, args.repeats)
        plus, plus_ok = planning_per_100m(flown, "apfsa-plus", args.repeats)
        paper, paper_ok = planning_per_100m(flown, "apfsa", args.repeats)
        size, wall = rrd(flown, flight)
        rows[label] = {"bare": bare, "step": step, "rtf": rtf, "plus": plus, "paper": paper,
                       "fps": fps}
        print(f"{label:>7} {bare:10.1f} us {step:10.1f} us {rtf:8.0f}x {plus:10.2f} ms "
              f"{paper:9.2f} ms {size:8.2f} {wall:7.2f} {fps:5.1f} fps"
              f"   ({flight.end_reason}{'' if plus_ok and paper_ok else ', a plan failed'}"
              f"{f', {touching} steps in contact while timing' if touching else ''})")
    bare_rtf = 0.005 / (rows["120"]["bare"] * 1e-6)
    print(f"\nbare mj_step at 120 trees: {bare_rtf:.0f}x real time (minimal world, dt 5 ms)")

    period = FlightConfig().control_per_guidance * FlightConfig().physics_per_control
    bare_period = period * rows["120"]["bare"]
    parts = loop_breakdown(route(scales()[0][1], ROUTE_M, far=False), args.repeats)
    print(f"a guidance period at 120 trees ({period} physics steps), us, and bare / it:")
    for key, what in (
        ("full", "closed loop (guidance, reference, physics + PD, log)"),
        ("replayed", "the same flight, guidance replayed (no guidance computed)"),
        ("reference", "  of which the jerk-limited reference (Ruckig calls)"),
        ("segment", "  of which the compiled control steps (physics + PD)"),
    ):
        print(f"  {what:<58} {parts[key]:7.1f} us  {bare_period / parts[key]:5.2f}")
    print(f"  {'bare mj_step of the minimal world':<58} {bare_period:7.1f} us")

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
    for label in ("10,000", "40,000"):
        ratio = rows[label]["fps"] / rows["120"]["fps"]
        print(f"  video frame rate at {label} trees / at 120: {ratio:.2f} (the same: >= 0.9) "
              f"{verdict(ratio >= 0.9)}")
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
