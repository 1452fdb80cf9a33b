"""The same bench on the local worker pool and on a local Ray instance: time and output.

A 200-task bench (by default 5 scenes x apf, apfsa, rrt, astar x 10 seeds, not flown)
runs through ``run_bench`` with ``--jobs 2`` on the local pool and with a local Ray
instance of 2 CPUs, alternately, ``--repeats`` times each, each into a fresh folder and
each on fresh workers, as from the command line: the local pool spawns its processes
inside the sweep, and every Ray repeat starts (and stops) its own instance:

* sweep wall time: from the first task submitted to the last row recorded (the
  progress callback's first and last report), the median over the repeats;
* per-task overhead of Ray: ``(Ray sweep - local sweep) x 2 workers / tasks``, the
  worker time each task costs more on Ray than in the local pool;
* Ray's start-up (``ray.init`` of a local instance) and the whole call (start-up,
  sweep, CSV files, figures), against the local pool's whole call, medians;
* identical output: ``runs.csv`` without the planning times (the paths of runs that
  ended on a clock budget aside, as the tests compare), ``summary.csv`` without its
  time columns, the stored paths without their planning time, and the path-map
  figures byte for byte.

Ray starts its workers with ``OMP_NUM_THREADS=1`` (one thread per CPU a task asks
for), so their OpenBLAS runs one thread, while the local pool's workers inherit this
process's environment (OpenBLAS: one thread per core by default). ``--one-thread`` sets
``OMP_NUM_THREADS=1`` here first, so both run alike and the difference is the
executor's own.

Usage::

    python benchmarks/ray_perf.py [--scenarios LIST] [--planners LIST] [--runs 10]
        [--repeats 3] [--one-thread]
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import statistics
import tempfile
import time
from pathlib import Path
from typing import Any

from apfsa_mj.experiments.bench import BenchProgress, run_bench
from apfsa_mj.experiments.executor import Executor, ExecutorConfig, open_executor
from apfsa_mj.experiments.resume import prepare_bench
from apfsa_mj.experiments.spec import BenchConfig
from apfsa_mj.experiments.table import WALL_CLOCK_COLUMNS

WORKERS = 2


def read_csv(path: Path) -> list[dict[str, str]]:
    with path.open(newline="", encoding="utf-8") as handle:
        return list(csv.DictReader(handle))


def comparable(folder: Path) -> dict[str, Any]:
    """The outputs of a bench folder with every wall-clock value left out."""
    runs = []
    for row in read_csv(folder / "runs.csv"):
        keep = {k: v for k, v in row.items() if k not in WALL_CLOCK_COLUMNS}
        if row["reproducible"] != "1":
            keep = {k: keep[k] for k in ("scenario", "planner", "seed", "config_hash")}
        runs.append(keep)
    summary = [{k: v for k, v in r.items() if "time" not in k}
               for r in read_csv(folder / "summary.csv")]  # fmt: skip
    paths = {}
    for file in sorted((folder / "paths").iterdir()):
        doc = json.loads(file.read_text())
        doc.pop("planning_time_s", None)
        paths[file.name] = doc
    maps = {p.name: p.read_bytes() for p in sorted((folder / "figures").glob("map__*.png"))}
    return {"runs": runs, "summary": summary, "paths": paths, "maps": maps}


def timed_bench(config: BenchConfig, out: Path, executor: Executor) -> tuple[float, float]:
    """Run the bench into ``out``; return (sweep wall time, whole call) [s]."""
    marks: list[float] = []

    def progress(p: BenchProgress) -> None:
        marks.append(time.perf_counter())

    start = time.perf_counter()
    outcome = run_bench(prepare_bench(config, out), progress=progress, executor=executor)
    whole = time.perf_counter() - start
    if outcome.errors or outcome.new != len(outcome.rows):
        raise SystemExit(f"{out}: {outcome.errors} errors, {outcome.new} new runs")
    return marks[-1] - marks[0], whole


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenarios",
                        default="paper-local-minimum,paper-unreachable-target,paper-complex,"
                        "forest:0,forest:1")  # fmt: skip
    parser.add_argument("--planners", default="apf,apfsa,rrt,astar")
    parser.add_argument("--runs", type=int, default=10)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--one-thread", action="store_true",
                        help="OMP_NUM_THREADS=1 for the local pool's workers too")
    args = parser.parse_args()
    if args.one_thread:
        os.environ["OMP_NUM_THREADS"] = "1"  # read by each spawned worker's OpenBLAS
    os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
    config = BenchConfig(scenarios=tuple(args.scenarios.split(",")),
                         planners=tuple(args.planners.split(",")), runs=args.runs,
                         jobs=WORKERS)  # fmt: skip
    tasks = len(prepare_bench(config, Path(tempfile.mkdtemp())).tasks)
    print(f"{tasks} tasks: {args.scenarios} x {args.planners} x {args.runs} seeds; "
          f"{WORKERS} workers; {os.cpu_count()} CPUs on this machine; OMP_NUM_THREADS of "
          f"the local pool: {os.environ.get('OMP_NUM_THREADS', 'unset')}")  # fmt: skip

    work = Path(tempfile.mkdtemp(prefix="ray-perf-"))
    sweeps: dict[str, list[float]] = {"local": [], "ray": []}
    wholes: dict[str, list[float]] = {"local": [], "ray": []}
    starts: list[float] = []
    for i in range(args.repeats):
        for name in ("local", "ray"):
            start = time.perf_counter()
            executor = open_executor(ExecutorConfig(kind=name), WORKERS)
            opened = time.perf_counter() - start
            try:
                sweep, whole = timed_bench(config, work / f"{name}-{i}", executor)
            finally:
                executor.close()
            sweeps[name].append(sweep)
            wholes[name].append(opened + whole)
            if name == "ray":
                starts.append(opened)
            print(f"  repeat {i + 1} {name:5s}: start {opened:5.2f} s, sweep {sweep:6.2f} s, "
                  f"whole call {opened + whole:6.2f} s")  # fmt: skip

    local_s, ray_s = statistics.median(sweeps["local"]), statistics.median(sweeps["ray"])
    overhead_ms = 1000.0 * (ray_s - local_s) * WORKERS / tasks
    print(f"sweep wall time, median of {args.repeats}: local pool {local_s:.2f} s, "
          f"Ray {ray_s:.2f} s = {ray_s / local_s:.3f}x")
    print(f"per-task overhead of Ray: {overhead_ms:.1f} ms of worker time per task")
    print(f"Ray start-up (local instance, {WORKERS} CPUs): {statistics.median(starts):.1f} s; "
          f"whole call: Ray {statistics.median(wholes['ray']):.1f} s against the local "
          f"pool's {statistics.median(wholes['local']):.1f} s")
    reference = comparable(work / "local-0")
    same = all(comparable(work / f"{name}-{i}") == reference
               for name in ("local", "ray") for i in range(args.repeats))  # fmt: skip
    print(f"identical output (runs.csv, summary.csv, paths, path maps; planning times "
          f"aside) in all {2 * args.repeats} benches: {'yes' if same else 'NO'}")


if __name__ == "__main__":
    main()
