"""APF-SA (the paper) and APF-SA+ on the trap families and the seeded forests.

Usage::

    python benchmarks/traps_perf.py [--seeds 20] [--first 0] [--families wall,cup,...]
                                    [--repeats 3] [--jobs 2]
                                    [--reference-cache /tmp/traps-astar.json]
    python benchmarks/traps_perf.py --from-bench /tmp/bench-traps/runs.csv

For every ``family:SEED`` scene (``SEED`` from ``--first`` on) it plans with ``apfsa``
and ``apfsa-plus`` (seed 0), verifies every path with
:func:`apfsa_mj.geometry.check_path` (times included), and plans once with grid A*
(``astar``: shortcut and tightened, the shortest path known here; deterministic, so its
lengths can be cached with ``--reference-cache``). Each worker process is pinned to one
CPU core (Linux); a planning time is the fastest of ``--repeats`` runs of ``plan()``
(the path is the same every run).

It prints, per family and planner:

* success: plans that reach the goal with a verified path;
* length ratio: median / mean / max of the path length over the reference length, the
  shortest verified path of the three planners on the same scene (A*'s path counts when
  its clearance is above -1e-9 m: A* tightens paths onto the obstacle surfaces);
* planning time: median and 90th percentile [ms].

With ``--from-bench RUNS.csv`` it instead reads the ``runs.csv`` of an ``apfsa-mj bench``
run and prints the same figures per family for every planner in it (the reference being
the shortest verified path of any planner on the scene; times as bench measured them).

It prints figures and asserts nothing.
"""

from __future__ import annotations

import argparse
import collections
import csv
import json
import multiprocessing
import multiprocessing.queues
import os
import statistics
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np

from apfsa_mj.geometry import check_path
from apfsa_mj.planners import make_planner
from apfsa_mj.scenarios import get_scene

VARIANTS = ("apfsa", "apfsa-plus")
FAMILIES = ("wall", "wall-gap", "cup", "gauntlet", "dense", "forest")
ASTAR_TOLERANCE_M = 1e-9


def _pin(cores: multiprocessing.queues.Queue) -> None:  # type: ignore[type-arg]
    """Pin this worker to the next core handed out (one core per worker)."""
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {cores.get()})


def run_variants(name: str, repeats: int) -> dict[str, dict[str, float | bool | str]]:
    """Plan ``name`` with both variants; verified success, length and best time."""
    scene = get_scene(name)
    out: dict[str, dict[str, float | bool | str]] = {}
    for planner_name in VARIANTS:
        planner = make_planner(planner_name, scene)
        best = float("inf")
        result = planner.plan(seed=0)
        for _ in range(repeats):
            started = time.perf_counter()
            result = planner.plan(seed=0)
            best = min(best, time.perf_counter() - started)
        check = check_path(scene, result.waypoints, result.times)
        out[planner_name] = {
            "success": bool(result.success and check.ok),
            "reason": result.reason,
            "length": result.length_m,
            "time": best,
        }
    return out


def run_astar(name: str) -> float | None:
    """Length of the A* path on ``name`` (None without a path)."""
    scene = get_scene(name)
    result = make_planner("astar", scene).plan(seed=0)
    if len(result.waypoints) < 2:
        return None
    check = check_path(scene, result.waypoints, margin=-ASTAR_TOLERANCE_M)
    return result.length_m if check.ok else None


def _variants_job(args: tuple[str, int]) -> tuple[str, dict[str, dict[str, float | bool | str]]]:
    return args[0], run_variants(*args)


def _astar_job(name: str) -> tuple[str, float | None]:
    return name, run_astar(name)


def summarize_bench(path: Path) -> None:
    """Print per-family figures of an ``apfsa-mj bench`` ``runs.csv``."""
    with path.open(newline="") as fh:
        rows = list(csv.DictReader(fh))
    scenes: dict[str, dict[str, list[dict[str, str]]]] = collections.defaultdict(
        lambda: collections.defaultdict(list)
    )
    for row in rows:
        scenes[row["scenario"]][row["planner"]].append(row)
    planners = list(dict.fromkeys(row["planner"] for row in rows))
    families = list(dict.fromkeys(name.split(":")[0] for name in scenes))

    def good(row: dict[str, str]) -> bool:
        return row["success"] == "1" and row["path_verified"] == "1"

    best = {
        name: min((float(r["length_m"]) for rs in by.values() for r in rs if good(r)),
                  default=float("nan"))
        for name, by in scenes.items()
    }
    print(f"{path}: length ratio to the shortest verified path of any planner on the scene")
    header = (f"{'family':<10} {'planner':<17} {'success':>9} {'len med':>8} {'len mean':>9} "
              f"{'len max':>8} {'t med ms':>9}  failures")
    print(header)
    print("-" * len(header))
    for family in [*families, "all"]:
        for planner in planners:
            runs = [r for name, by in scenes.items() for r in by.get(planner, [])
                    if family == "all" or name.split(":")[0] == family]
            if not runs:
                continue
            ratios = [float(r["length_m"]) / best[r["scenario"]] for r in runs if good(r)]
            times = [float(r["planning_time_s"]) * 1e3 for r in runs]
            fails = collections.Counter(r["reason"] for r in runs if not good(r))
            med = f"{statistics.median(ratios):.4f}" if ratios else "n/a"
            mean = f"{np.mean(ratios):.4f}" if ratios else "n/a"
            top = f"{np.max(ratios):.4f}" if ratios else "n/a"
            print(f"{family:<10} {planner:<17} {len(ratios):>4}/{len(runs):<4} {med:>8} "
                  f"{mean:>9} {top:>8} {statistics.median(times):>9.1f}  "
                  + ", ".join(f"{k} x{v}" for k, v in sorted(fails.items())))
        print()


def main() -> None:
    """Run the benchmark and print the figures."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=20, help="seeds per family")
    parser.add_argument("--first", type=int, default=0, help="first seed (default 0)")
    parser.add_argument("--families", default=",".join(FAMILIES), help="comma-separated")
    parser.add_argument("--repeats", type=int, default=3, help="timed repeats per plan")
    parser.add_argument("--jobs", type=int, default=1, help="worker processes")
    parser.add_argument("--reference-cache", type=Path, default=None,
                        help="JSON file of A* lengths, read and extended")
    parser.add_argument("--from-bench", type=Path, default=None, metavar="RUNS.csv",
                        help="summarise an apfsa-mj bench runs.csv per family instead")
    args = parser.parse_args()
    if args.from_bench is not None:
        summarize_bench(args.from_bench)
        return
    families = [f for f in args.families.split(",") if f]
    seeds = range(args.first, args.first + args.seeds)
    names = [f"{f}:{s}" for f in families for s in seeds]

    cache: dict[str, float | None] = {}
    if args.reference_cache and args.reference_cache.exists():
        cache = json.loads(args.reference_cache.read_text())
    missing = [n for n in names if n not in cache]
    cores: multiprocessing.queues.Queue = multiprocessing.Queue()  # type: ignore[type-arg]
    available = sorted(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else [0]
    for k in range(args.jobs):
        cores.put(available[k % len(available)])
    with ProcessPoolExecutor(max_workers=args.jobs, initializer=_pin,
                             initargs=(cores,)) as pool:
        results = dict(pool.map(_variants_job, [(n, args.repeats) for n in names]))
        cache.update(dict(pool.map(_astar_job, missing)))
    if args.reference_cache:
        args.reference_cache.write_text(json.dumps(cache, indent=1, sort_keys=True) + "\n")

    print(f"trap benchmark: seeds {seeds.start}..{seeds.stop - 1} per family, one core per "
          "process, "
          f"best of {args.repeats} plans; length ratio to the shortest verified path "
          "(A*, APF-SA, APF-SA+)")
    header = (f"{'family':<10} {'planner':<11} {'success':>8} {'len med':>8} {'len mean':>9} "
              f"{'len max':>8} {'t med ms':>9} {'t p90 ms':>9}  failures")
    print(header)
    print("-" * len(header))
    totals: dict[str, list[int]] = {v: [0, 0] for v in VARIANTS}
    all_ratios: dict[str, list[float]] = {v: [] for v in VARIANTS}
    all_times: dict[str, list[float]] = {v: [] for v in VARIANTS}
    for family in families:
        members = [n for n in names if n.split(":")[0] == family]
        for variant in VARIANTS:
            ok = ratios = 0
            ratio_list: list[float] = []
            times: list[float] = []
            reasons: dict[str, int] = {}
            for n in members:
                r = results[n][variant]
                times.append(float(r["time"]) * 1e3)
                if not r["success"]:
                    reasons[str(r["reason"])] = reasons.get(str(r["reason"]), 0) + 1
                    continue
                ok += 1
                lengths = [float(results[n][v]["length"]) for v in VARIANTS
                           if results[n][v]["success"]]
                if cache.get(n) is not None:
                    lengths.append(float(cache[n]))  # type: ignore[arg-type]
                ratio_list.append(float(r["length"]) / min(lengths))
            ratios = len(ratio_list)
            totals[variant][0] += ok
            totals[variant][1] += len(members)
            all_ratios[variant] += ratio_list
            all_times[variant] += times
            med = f"{statistics.median(ratio_list):.4f}" if ratios else "n/a"
            mean = f"{np.mean(ratio_list):.4f}" if ratios else "n/a"
            top = f"{np.max(ratio_list):.4f}" if ratios else "n/a"
            fails = ", ".join(f"{k} x{v}" for k, v in sorted(reasons.items()))
            print(f"{family:<10} {variant:<11} {ok:>3}/{len(members):<4} {med:>8} {mean:>9} "
                  f"{top:>8} {statistics.median(times):>9.1f} "
                  f"{np.percentile(times, 90):>9.1f}  {fails}")
    print("-" * len(header))
    for variant in VARIANTS:
        ok, n = totals[variant]
        r = all_ratios[variant]
        med = f"{statistics.median(r):.4f}" if r else "n/a"
        mean = f"{np.mean(r):.4f}" if r else "n/a"
        print(f"{'all':<10} {variant:<11} {ok:>3}/{n:<4} {med:>8} {mean:>9} "
              f"{(f'{np.max(r):.4f}' if r else 'n/a'):>8} "
              f"{statistics.median(all_times[variant]):>9.1f} "
              f"{np.percentile(all_times[variant], 90):>9.1f}  ({100.0 * ok / n:.1f} % success)")


if __name__ == "__main__":
    main()
