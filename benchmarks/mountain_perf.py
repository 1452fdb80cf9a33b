"""Fire in the mountains: planners and flights over heightfield terrain (issue 13's figures).

1. **Planning and flying** ``mountain:A-B`` with APF-SA, APF-SA+, RRT* and Informed
   RRT* (one run each, RRT*'s at its 1 s budget) through ``apfsa-mj bench --fly
   --fly-mode auto`` (APF-SA and APF-SA+ guide online, the others' paths are tracked):
   verified success (the exact check, terrain included), length over the best path any
   planner found on the scene, planning time, flights without any contact (MuJoCo's
   sensors, the terrain's included).
2. **Flights**: APF-SA and APF-SA+ guidance (``mode="guide"``, the scene's
   ``min_agl_m``) over ``mountain:A-B`` (``--fly-scenes``): reached, contact-free
   (MuJoCo's contact sensors, the terrain's included), lowest height above the ground.
3. **Closed-loop speed**: the real-time factor of APF-SA guidance over ``mountain:0``
   against the same trees on flat ground (every tree, the start and the goal at the same
   height above the plane ``z = 0``): the ratio, measured in one run.
4. **Per-query cost of the terrain index**: near-ground segment tests on a 100 x 100 and
   a 1,000 x 1,000 terrain of the same relief per cell: the ratio of their times.
5. **Planning time in one process**: APF-SA and APF-SA+ on each of ``mountain:A-B`` (the
   bench's planning scene, its indexes built first), best of ``--repeats``, one scene
   after the other: median, maximum and how many are under 0.1 s (1/10 of RRT*'s 1 s
   budget). The bench's own times (part 1) run two workers beside flights.

Usage::

    python benchmarks/mountain_perf.py [--scenes 0-19] [--fly-scenes 0-4] [--out DIR]
        [--skip-plan] [--skip-fly] [--skip-speed] [--skip-one-process] [--repeats 3]
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import math
import subprocess
import sys
import tempfile
import time
from collections import defaultdict
from pathlib import Path

import numpy as np

from apfsa_mj.experiments.task import bench_planning_scene
from apfsa_mj.flight.config import FlightConfig
from apfsa_mj.geometry.prepared import prepare
from apfsa_mj.geometry.terrain import TerrainIndex
from apfsa_mj.planners import make_planner
from apfsa_mj.run.fly import fly
from apfsa_mj.run.spec import RunSpec
from apfsa_mj.scenarios import get_scene
from apfsa_mj.scene import Cylinder, Scene, validated
from apfsa_mj.scene.terrain import Terrain

PLANNERS = ("apfsa", "apfsa-plus", "rrtstar", "informed_rrtstar")


def _range(text: str) -> list[int]:
    lo, _, hi = text.partition("-")
    return list(range(int(lo), int(hi or lo) + 1))


def planning(seeds: list[int], out: Path) -> None:
    names = f"mountain:{seeds[0]}-{seeds[-1]}" if len(seeds) > 1 else f"mountain:{seeds[0]}"
    cmd = [sys.executable, "-m", "apfsa_mj", "bench", "--scenarios", names,
           "--planners", ",".join(PLANNERS), "--runs", "1", "--budget", "1.0",
           "--out", str(out), "--no-figures", "--quiet", "--jobs", "2",
           "--fly", "--fly-mode", "auto"]
    print("$", " ".join(cmd[2:]))
    t0 = time.perf_counter()
    subprocess.run(cmd, check=False)
    print(f"bench: {time.perf_counter() - t0:.0f} s wall")
    rows = list(csv.DictReader((out / "runs.csv").open()))
    best: dict[str, float] = {}
    for r in rows:
        if r["success"] == "1":
            best[r["scenario"]] = min(best.get(r["scenario"], math.inf), float(r["length_m"]))
    per: dict[str, list[dict[str, str]]] = defaultdict(list)
    for r in rows:
        per[r["planner"]].append(r)
    print(f"\nplanning {names} ({len(best)} scenes with a verified path)")
    print("| planner | verified success | length / best (mean, worst) | planning time "
          "median / max [s] | flights reached | flights without contact |")
    print("|---|---:|---:|---:|---:|---:|")
    for planner in PLANNERS:
        runs = per.get(planner, [])
        ok = [r for r in runs if r["success"] == "1"]
        ratios = [float(r["length_m"]) / best[r["scenario"]] for r in ok]
        times = [float(r["planning_time_s"]) for r in runs]
        ratio = f"{np.mean(ratios):.3f}, {np.max(ratios):.3f}" if ratios else "-"
        flown = [r for r in runs if r["flown"] == "1"]
        reached = sum(r["reached"] == "1" for r in flown)
        clean = sum(r["collided"] == "0" for r in flown)
        print(f"| {planner} | {len(ok)}/{len(runs)} | {ratio} | "
              f"{np.median(times):.2f} / {np.max(times):.2f} | {reached}/{len(flown)} | "
              f"{clean}/{len(flown)} |")


def flights(seeds: list[int]) -> None:
    print(f"\nguided flights over mountain:{seeds[0]}-{seeds[-1]} (min_agl_m of the scenes)")
    print("| planner | reached | contact-free | lowest AGL [m] | min terrain clearance [m] "
          "| RTF median |")
    print("|---|---:|---:|---:|---:|---:|")
    for planner in ("apfsa", "apfsa-plus"):
        reached = free = 0
        agl, clear, rtf = [], [], []
        for seed in seeds:
            m = fly(RunSpec.build(get_scene(f"mountain:{seed}"), planner)).metrics
            reached += bool(m["reached"])
            free += not m["collided"]
            agl.append(m["min_height_above_ground_m"])
            clear.append(m["min_clearance_m"]["terrain"])
            rtf.append(m["real_time_factor"])
            print(f"  mountain:{seed} {planner}: {m['end_reason']}, contacts "
                  f"{m['contacts']['total_events']}, AGL >= {agl[-1]:.2f} m", flush=True)
        n = len(seeds)
        print(f"| {planner} | {reached}/{n} | {free}/{n} | {min(agl):.2f} | {min(clear):.2f} "
              f"| {np.median(rtf):.0f} |")


def one_process(seeds: list[int], repeats: int) -> None:
    print(f"\nplanning time in one process, mountain:{seeds[0]}-{seeds[-1]}, best of {repeats}")
    scenes = []
    for seed in seeds:
        scene = bench_planning_scene(get_scene(f"mountain:{seed}"))
        prepare(scene)
        scenes.append(scene)
    for planner in ("apfsa", "apfsa-plus"):
        best = []
        for scene in scenes:
            times = []
            for _ in range(repeats):
                t0 = time.perf_counter()
                result = make_planner(planner, scene).plan(0)
                times.append(time.perf_counter() - t0)
                assert result.success, (scene.name, planner, result.reason)
            best.append(min(times))
        under = sum(t < 0.1 for t in best)
        print(f"  {planner:<11} median {np.median(best):.3f} s, max {np.max(best):.3f} s, "
              f"{under}/{len(best)} under 0.1 s")


def flat_twin(scene: Scene) -> Scene:
    """``scene`` without its terrain: trees, start, goal and spheres at the same AGL."""
    t = scene.terrain
    assert t is not None

    def down(p: tuple[float, float, float]) -> tuple[float, float, float]:
        return (p[0], p[1], p[2] - t.height_at(p[0], p[1]))

    trees = tuple(Cylinder(center=c.center, radius=c.radius, height=c.height)
                  for c in scene.cylinders)
    spheres = tuple(dataclasses.replace(s, center=down(s.center)) for s in scene.spheres)
    return validated(dataclasses.replace(
        scene, name=f"{scene.name} flat", terrain=None, cylinders=trees, spheres=spheres,
        start=down(scene.start), goal=down(scene.goal), flight_overrides={},
    ))


def speed(repeats: int) -> None:
    scene = get_scene("mountain:0")
    flat = flat_twin(scene)
    config = FlightConfig(mode="guide")
    print("\nclosed loop: APF-SA guidance, physics 200 Hz, PD 100 Hz, guidance 25 Hz")
    best: dict[str, dict] = {}
    for _ in range(repeats):  # interleaved, best of each: a load change touches both alike
        for s in (scene, flat):
            m = fly(RunSpec.build(s, "apfsa", flight=config)).metrics
            if s.name not in best or m["real_time_factor"] > best[s.name]["real_time_factor"]:
                best[s.name] = m
    for s in (scene, flat):
        m = best[s.name]
        print(f"  {s.name:<18} {m['end_reason']:<14} sim {m['sim_time_s']:6.1f} s, "
              f"loop {m['loop_wall_time_s']:6.1f} s, RTF {m['real_time_factor']:5.1f} "
              f"(best of {repeats})")
    ratio = best[scene.name]["real_time_factor"] / best[flat.name]["real_time_factor"]
    print(f"  terrain / flat real-time factor: {ratio:.2f} (target >= 0.8)")

    print("\nterrain index: near-ground segment tests (2 m segments 1 m above the ground)")
    rng = np.random.default_rng(0)
    times = {}
    for n in (100, 1000):
        x = np.arange(n) * 5.0
        gx, gy = np.meshgrid(x, x)
        relief = 40.0 * (np.sin(gx / 60.0) * np.cos(gy / 45.0) + 1.0) + 3.0 * rng.random((n, n))
        index = TerrainIndex(Terrain(origin=(0.0, 0.0), cell=5.0, elevation=relief))
        index.segment_is_free(np.array([60.0, 60, 0]), np.array([61.0, 61, 0]), 0.3)  # compile
        span = 5.0 * (n - 1)
        q = rng.uniform(50.0, 450.0, (2000, 2))  # the same region of both terrains
        a = np.column_stack([q, index.terrain.height(q[:, 0], q[:, 1]) + 1.0 + 0.3])
        b = a + np.column_stack([rng.normal(size=(2000, 2)), np.zeros(2000)])
        t0 = time.perf_counter()
        free = sum(index.segment_is_free(a[k], b[k], 0.3) for k in range(len(a)))
        times[n] = (time.perf_counter() - t0) / len(a)
        print(f"  {n} x {n} samples ({span / 1000:.1f} km a side): "
              f"{times[n] * 1e6:6.0f} us per test, {free} of {len(a)} free")
    print(f"  1000 x 1000 / 100 x 100 per-test time: {times[1000] / times[100]:.2f}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenes", default="0-19")
    parser.add_argument("--fly-scenes", default="0-4")
    parser.add_argument("--out", type=Path, default=None)
    parser.add_argument("--skip-plan", action="store_true")
    parser.add_argument("--skip-fly", action="store_true")
    parser.add_argument("--skip-speed", action="store_true")
    parser.add_argument("--skip-one-process", action="store_true")
    parser.add_argument("--repeats", type=int, default=3,
                        help="flights of each kind in the speed part (the best is kept)")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        if not args.skip_plan:
            planning(_range(args.scenes), args.out or Path(tmp) / "bench")
        if not args.skip_fly:
            flights(_range(args.fly_scenes))
        if not args.skip_speed:
            speed(args.repeats)
        if not args.skip_one_process:
            one_process(_range(args.scenes), args.repeats)


if __name__ == "__main__":
    main()
