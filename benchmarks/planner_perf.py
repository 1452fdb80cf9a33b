"""Planning time and path length of APF-SA (and classic APF) on the forests and paper scenes.

Usage::

    python benchmarks/planner_perf.py [--forests 20] [--repeats 5] [--seeds 100] [--no-astar]

Pins itself to one CPU core (Linux) and prints, per scene family:

* planning time: median (and 90th percentile) wall-clock time of ``plan()``, each plan
  repeated ``--repeats`` times and its fastest run kept (less scheduler noise);
* path length as a ratio to the straight line, and to the grid A* reference path
  (``astar``, shortcut and tightened: the shortest path known here) when available;
* success rate.

It prints figures and asserts nothing.
"""

from __future__ import annotations

import argparse
import os
import statistics
import time

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np

from apfsa_mj.planners import PLANNERS, PlanResult, make_planner
from apfsa_mj.scenarios import get_scene
from apfsa_mj.scene import Scene


def timed_plan(name: str, scene: Scene, seed: int, repeats: int) -> tuple[float, PlanResult]:
    """Fastest of ``repeats`` plans (the same path every time) and the result."""
    planner = make_planner(name, scene)
    best = float("inf")
    result = planner.plan(seed=seed)
    for _ in range(repeats):
        started = time.perf_counter()
        result = planner.plan(seed=seed)
        best = min(best, time.perf_counter() - started)
    return best, result


def reference_length(scene: Scene, use_astar: bool) -> float | None:
    """Length of the grid A* path (shortest known), or None."""
    if not use_astar or "astar" not in PLANNERS:
        return None
    try:
        result = make_planner("astar", scene).plan(seed=0)
    except ImportError:
        return None
    return result.length_m if result.success else None


def describe(values: list[float]) -> str:
    """``mean / median / max`` of ``values``."""
    if not values:
        return "n/a"
    return f"mean {np.mean(values):.4f}  median {np.median(values):.4f}  max {np.max(values):.4f}"


def main() -> None:
    """Run the benchmark and print the figures."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--forests", type=int, default=20, help="forest:SEED scenes 0..N-1")
    parser.add_argument("--repeats", type=int, default=5, help="timed repeats per plan")
    parser.add_argument("--seeds", type=int, default=100, help="APF-SA seeds per paper scene")
    parser.add_argument("--no-astar", action="store_true", help="skip the A* reference")
    args = parser.parse_args()
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {min(os.sched_getaffinity(0))})
    use_astar = not args.no_astar

    print(f"apfsa_mj planner benchmark, one core, best of {args.repeats} runs per plan")
    make_planner("apfsa", get_scene("forest:0")).plan(seed=0)  # warm-up (imports, caches)

    print(f"\n== forest:0..{args.forests - 1} (120 trees, 4 no-fly zones, 254.6 m start-goal)")
    for name in ("apfsa", "apf"):
        times: list[float] = []
        ratios: list[float] = []
        vs_ref: list[float] = []
        ok = 0
        for seed in range(args.forests):
            scene = get_scene(f"forest:{seed}")
            elapsed, result = timed_plan(name, scene, 0, args.repeats)
            times.append(elapsed)
            if result.success:
                ok += 1
                length = result.length_m
                ratios.append(length / scene.straight_line_length)
                if name == "apfsa":
                    ref = reference_length(scene, use_astar)
                    if ref:
                        vs_ref.append(length / ref)
        p90 = float(np.quantile(times, 0.9))
        print(f"{name:6s} success {ok}/{args.forests}  planning time median "
              f"{statistics.median(times) * 1e3:.2f} ms  p90 {p90 * 1e3:.2f} ms")
        print(f"       length / straight line: {describe(ratios)}")
        if vs_ref:
            print(f"       length / A* reference:  {describe(vs_ref)}")

    for scenario in ("paper-local-minimum", "paper-unreachable-target", "paper-complex"):
        scene = get_scene(scenario)
        ref = reference_length(scene, use_astar)
        ref_text = f", A* reference {ref / scene.straight_line_length:.4f} x" if ref else ""
        print(f"\n== {scenario} (start-goal {scene.straight_line_length:.1f} m{ref_text})")
        elapsed, classic = timed_plan("apf", scene, 0, args.repeats)
        print(f"apf    {classic.reason}  "
              f"({classic.length_m:.1f} m flown, {elapsed * 1e3:.2f} ms)")
        planner = make_planner("apfsa", scene)
        times = []
        ratios = []
        vs_ref = []
        escapes = []
        ok = 0
        for seed in range(args.seeds):
            started = time.perf_counter()
            result = planner.plan(seed=seed)
            times.append(time.perf_counter() - started)
            escapes.append(result.sa_escapes)
            if result.success:
                ok += 1
                ratios.append(result.length_m / scene.straight_line_length)
                if ref:
                    vs_ref.append(result.length_m / ref)
        print(f"apfsa  success {ok}/{args.seeds}  planning time median "
              f"{statistics.median(times) * 1e3:.2f} ms  SA escapes mean {np.mean(escapes):.2f}")
        print(f"       length / straight line: {describe(ratios)}")
        if vs_ref:
            print(f"       length / A* reference:  {describe(vs_ref)}")


if __name__ == "__main__":
    main()
