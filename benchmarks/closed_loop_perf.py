"""Speed of the whole closed loop and of the offscreen video, on one core.

1. Real-time factor of physics + PD + online APF-SA guidance (no rendering, no files):
   ``fly(RunSpec.build(scene, "apfsa", flight=FlightConfig(mode="guide")))`` on the
   120-tree forests and the paper's complex scenario; the figure is simulated flight
   time over the wall time of the control loop (``metrics["real_time_factor"]``).
   Then the same loop with the compiled control steps
   (:mod:`apfsa_mj.sim.control_segment`, the default) against every control step in
   Python (``Flight(compiled_control=False)``), the two flown in turns in this process
   (CPU time, best of ``--rounds``), and their ratio; also for the ``--windy`` scenes in
   a 4 m/s crosswind with 1.5 m/s gusts and the ``--noisy`` scenes with sensor noise.
2. Rendering speed of the video (``apfsa_mj.sim.rendering.flight_frames`` encoded by
   ``apfsa_mj.outputs.video.write_video``) at 640x480 per camera, for the chase camera
   alone and for the default side-by-side layout (two renders a frame).
3. The default ``apfsa-mj fly`` (demo scene, video included), end to end, in a
   subprocess.

Usage::

    python benchmarks/closed_loop_perf.py [--scenes forest:0,forest:1,paper-complex]
        [--rounds 3] [--skip-default] [--skip-video]
"""

from __future__ import annotations

import argparse
import dataclasses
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
from apfsa_mj.outputs.video import write_video
from apfsa_mj.planners import make_planner
from apfsa_mj.run.fly import fly
from apfsa_mj.run.spec import RunSpec
from apfsa_mj.scenarios import get_scene
from apfsa_mj.scene.disturbances import Disturbances, SensorNoiseConfig, WindConfig
from apfsa_mj.sim.rendering import VideoConfig, flight_frames, frame_indices
from apfsa_mj.sim.simulation import Simulation


def pin_to_one_core() -> str:
    """Run on a single CPU; return which one."""
    if hasattr(os, "sched_setaffinity"):
        cpu = min(os.sched_getaffinity(0))
        os.sched_setaffinity(0, {cpu})
        return f"cpu {cpu}"
    return "unpinned"


def loop_speed(names: list[str]) -> None:
    print("closed loop (physics 200 Hz + PD 100 Hz + APF-SA guidance 25 Hz, no rendering)")
    print(f"{'scene':<16} {'reached':>7} {'sim s':>7} {'loop wall s':>11} {'RTF':>7}")
    rtfs = []
    for name in names:
        m = fly(RunSpec.build(get_scene(name), "apfsa", flight=FlightConfig(mode="guide"))).metrics
        rtfs.append(m["real_time_factor"])
        print(f"{name:<16} {m['reached']!s:>7} {m['sim_time_s']:7.1f} "
              f"{m['loop_wall_time_s']:11.3f} {m['real_time_factor']:7.0f}")
    print(f"median real-time factor: {float(np.median(rtfs)):.0f}x\n")


WIND = Disturbances(wind=WindConfig(mean=(4.0, 0.0, 0.0), gust=1.5))
NOISE = Disturbances(noise=SensorNoiseConfig(position=0.1, velocity=0.1, attitude=0.01,
                                             rate=0.02))


def compiled_vs_python(names: list[str], rounds: int, windy: list[str],
                       noisy: list[str]) -> None:
    """RTF of the loop with the compiled control steps and with every step in Python.

    The scenes of ``windy`` are flown again in a 4 m/s crosswind with 1.5 m/s gusts, those
    of ``noisy`` with sensor noise (0.1 m, 0.1 m/s, 0.01 rad, 0.02 rad/s).
    """
    print("closed loop: compiled control steps against every control step in Python")
    print(f"{'scene':<22} {'compiled RTF':>12} {'Python RTF':>10} {'ratio':>6}  same flight")
    ratios = []
    for name in [*names, *(f"{n}+wind" for n in windy if n),
                 *(f"{n}+noise" for n in noisy if n)]:
        scene = get_scene(name.removesuffix("+wind").removesuffix("+noise"))
        if name.endswith("+wind"):
            scene = dataclasses.replace(scene, disturbances=WIND)
        if name.endswith("+noise"):
            scene = dataclasses.replace(scene, disturbances=NOISE)
        cfg = FlightConfig(mode="guide")
        view = planning_view(scene, cfg)
        plan = make_planner("apfsa", view).plan(0)
        best = {True: 0.0, False: 0.0}
        ends: dict[bool, tuple[object, ...]] = {}
        for _ in range(rounds):
            for compiled in (True, False):
                flight = Flight(scene, "apfsa", plan, cfg, planning_scene=view,
                                compiled_control=compiled)
                began = time.process_time()
                flight.run()
                cpu = time.process_time() - began
                best[compiled] = max(best[compiled], flight.sim.time / cpu)
                ends[compiled] = (flight.end_reason, flight.control_steps, flight.flown_m)
        ratio = best[True] / best[False]
        ratios.append(ratio)
        print(f"{name:<22} {best[True]:12.0f} {best[False]:10.0f} {ratio:6.2f}  "
              f"{ends[True] == ends[False]}")
    print(f"median ratio: {float(np.median(ratios)):.2f}x\n")


def render_speed() -> None:
    scene = get_scene("forest:0")
    result = fly(RunSpec.build(scene, "apfsa", flight=FlightConfig(mode="guide")))
    sim = Simulation.from_scene(scene)
    print("video rendering (120-tree forest:0, 640x480 per camera, offsamples=0, shadowsize=0)")
    with tempfile.TemporaryDirectory() as tmp:
        for layout in ("chase", "overview", "side-by-side"):
            cfg = VideoConfig(layout=layout)
            frames = [len(frame_indices(result.log.t, cfg.fps))]
            t0 = time.perf_counter()
            # As fly renders it: the culled world's trees drawn from the scene, in tiles.
            replay = flight_frames(sim.model, result.log, cfg, sim.mover_mocap_ids,
                                   result.plan.waypoints, scene=scene, spec=sim.world.spec)
            write_video(replay, Path(tmp) / f"{layout}.mp4", shape=cfg.frame_size, fps=cfg.fps,
                        total=frames[0])
            wall = time.perf_counter() - t0
            size = f"{cfg.frame_size[1]}x{cfg.frame_size[0]}"
            print(f"{layout:<13} {size:>9}: {frames[0]} frames in {wall:5.1f} s = "
                  f"{frames[0] / wall:5.1f} frames/s (encoding included)")
    print()


def default_fly() -> None:
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        proc = subprocess.run(
            [sys.executable, "-m", "apfsa_mj", "fly", "--out", str(Path(tmp) / "run")],
            capture_output=True, text=True, check=False,
        )
        wall = time.perf_counter() - t0
    print("default `apfsa-mj fly` (demo scene, side-by-side video):")
    print(proc.stdout.strip())
    print(f"exit {proc.returncode}, {wall:.1f} s wall in all")


def main() -> None:
    """Print the figures."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenes", default="forest:0,forest:1,forest:2,paper-complex,demo")
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--windy", default="forest:0,demo",
                        help="scenes flown again in a gusty crosswind in the comparison")
    parser.add_argument("--noisy", default="forest:0,demo",
                        help="scenes flown again with sensor noise in the comparison")
    parser.add_argument("--skip-default", action="store_true")
    parser.add_argument("--skip-video", action="store_true")
    args = parser.parse_args()
    print(f"pinned to {pin_to_one_core()}\n")
    loop_speed(args.scenes.split(","))
    compiled_vs_python(args.scenes.split(","), args.rounds, args.windy.split(","),
                       args.noisy.split(","))
    if not args.skip_video:
        render_speed()
    if not args.skip_default:
        default_fly()


if __name__ == "__main__":
    main()
