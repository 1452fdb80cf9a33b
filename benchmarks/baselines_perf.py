"""Baseline planners on the paper's forests, and the speed of the exact segment test.

For ``forest:0..4`` and every registered ``paper*`` scenario, runs each baseline
(RRT, RRT*, Informed RRT* from OMPL, grid A*) and prints success, path length over the
straight line and planning time; OMPL planners run ``--seeds`` seeds each, raw output and
(``--simplify``) OMPL-simplified. Then times :func:`apfsa_mj.geometry.segment_is_free`
and :func:`~apfsa_mj.geometry.point_is_free` against the golden-section reference
``segment_static_clearance``.

Usage::

    python benchmarks/baselines_perf.py [--seeds 3] [--budget 1.0] [--simplify]
"""

from __future__ import annotations

import argparse
import math
import statistics
import time

import numpy as np

from apfsa_mj import geometry
from apfsa_mj.planners import make_planner
from apfsa_mj.scenarios import FAMILIES, SCENARIOS, get_scene
from apfsa_mj.scene import Scene

OMPL_PLANNERS = ("rrt", "rrtstar", "informed_rrtstar")


def scene_names() -> list[str]:
    names = [f"forest:{s}" for s in range(5)]
    names += [n for n in SCENARIOS if n.startswith("paper")]
    names += [f"{p}:0" for p in FAMILIES if p.startswith("paper")]
    return names


def run_planners(scenes: list[str], seeds: int, budget: float, simplify: bool) -> None:
    variants: list[tuple[str, str, dict[str, object], int]] = []
    for name in OMPL_PLANNERS:
        variants.append((name, name, {"time_budget_s": budget}, seeds))
        if simplify:
            variants.append(
                (f"{name}+simplify", name, {"time_budget_s": budget, "simplify": True}, seeds)
            )
    variants.append(("astar", "astar", {}, 1))
    header = f"{'scene':<25} {'planner':<26} {'success':>8} {'len/line':>16} {'time s':>14}"
    print(header)
    print("-" * len(header))
    for scene_name in scenes:
        scene = get_scene(scene_name)
        line = scene.straight_line_length
        for label, planner, overrides, n in variants:
            ratios, times, ok = [], [], 0
            for seed in range(n):
                result = make_planner(planner, scene, overrides).plan(seed=seed)
                times.append(result.planning_time_s)
                if result.success:
                    ok += 1
                    ratios.append(result.length_m / line)
            ratio = (
                f"{statistics.mean(ratios):.4f}" + (f"±{statistics.stdev(ratios):.4f}"
                                                    if len(ratios) > 1 else "")
                if ratios
                else "-"
            )
            t = f"{statistics.mean(times):.3f}" + (
                f"±{statistics.stdev(times):.3f}" if len(times) > 1 else ""
            )
            print(f"{scene_name:<25} {label:<26} {ok:>4}/{n:<3} {ratio:>16} {t:>14}")
        print(f"{'':<25} (straight line {line:.1f} m, {len(scene.cylinders)} trees, "
              f"{len(scene.spheres)} no-fly spheres)")


def random_segments(
    scene: Scene, n: int, max_len: float, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray]:
    lower, upper = geometry.flight_box(scene)
    a = rng.uniform(lower, upper, (n, 3))
    u = rng.normal(size=(n, 3))
    u /= np.linalg.norm(u, axis=1)[:, None]
    b = np.clip(a + u * rng.uniform(0.0, max_len, (n, 1)), lower, upper)
    return a, b


def time_checker(scene_name: str, n: int) -> None:
    scene = get_scene(scene_name)
    rng = np.random.default_rng(0)
    t = time.perf_counter()
    index = geometry.ClearanceIndex(scene)
    build_ms = 1e3 * (time.perf_counter() - t)
    print(f"\n{scene_name}: ClearanceIndex built in {build_ms:.2f} ms "
          f"(grid {index._nx} x {index._ny}, cell {index.cell_size:.1f} m)")
    print(f"{'segments':<34} {'segment_is_free':>16} {'..._xyz floats':>15} "
          f"{'reference':>12} {'free':>6} {'agree':>6}")
    for max_len, label in ((5.0, "length <= 5 m"), (60.0, "length <= 60 m (RRT range)"),
                           (300.0, "length <= 300 m")):
        a, b = random_segments(scene, n, max_len, rng)
        t = time.perf_counter()
        fast = [geometry.segment_is_free(scene, p, q) for p, q in zip(a, b, strict=True)]
        us_api = 1e6 * (time.perf_counter() - t) / n
        floats = [(*map(float, p), *map(float, q)) for p, q in zip(a, b, strict=True)]
        t = time.perf_counter()
        for f in floats:
            index.segment_is_free_xyz(*f)
        us_xyz = 1e6 * (time.perf_counter() - t) / n
        m = min(n, 500)
        t = time.perf_counter()
        ref = [geometry.segment_static_clearance(scene, a[i], b[i]) >= 0.0 for i in range(m)]
        us_ref = 1e6 * (time.perf_counter() - t) / m
        agree = sum(fast[i] == ref[i] for i in range(m)) / m
        print(f"{label:<34} {us_api:>13.1f} µs {us_xyz:>12.1f} µs {us_ref / 1e3:>9.3f} ms "
              f"{np.mean(fast):>6.2f} {agree:>6.3f}")
    lower, upper = geometry.flight_box(scene)
    pts = rng.uniform(lower, upper, (n, 3))
    t = time.perf_counter()
    for p in pts:
        geometry.point_is_free(scene, p)
    us_pt = 1e6 * (time.perf_counter() - t) / n
    t = time.perf_counter()
    geometry.static_clearance(scene, pts)
    us_vec = 1e6 * (time.perf_counter() - t) / n
    print(f"point_is_free: {us_pt:.2f} µs per call "
          f"(vectorised static_clearance: {us_vec:.2f} µs per point)")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=3, help="seeds per OMPL planner")
    parser.add_argument("--budget", type=float, default=1.0, help="OMPL time budget [s]")
    parser.add_argument("--simplify", action="store_true", help="also OMPL-simplified paths")
    parser.add_argument("--checks", type=int, default=20000, help="segments to time")
    args = parser.parse_args()
    if not math.isfinite(args.budget) or args.budget <= 0:
        parser.error("--budget must be > 0")
    run_planners(scene_names(), args.seeds, args.budget, args.simplify)
    time_checker("forest:0", args.checks)


if __name__ == "__main__":
    main()
