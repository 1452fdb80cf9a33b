"""Fingerprint of everything apfsa-mj computes, to show a refactoring changed nothing.

Usage::

    python benchmarks/behaviour_fingerprint.py --out /tmp/fp-before
    # ... change the code ...
    python benchmarks/behaviour_fingerprint.py --out /tmp/fp-after --compare /tmp/fp-before

It drives the command line only (``python -m apfsa_mj``), whose interface a refactoring
keeps, on the paper scenarios, ``demo`` and ``forest:0-4``, with every planner:

* ``plan`` for seeds 0 and 1: the whole ``plan.json``;
* ``fly`` for seed 0 (the default mode of each planner, no video): ``trajectory.csv``
  and ``metrics.json``;
* ``bench`` with 2 runs (paths, ``runs.csv``, ``summary.csv``, ``summary.md``, figures)
  and ``bench --fly --fly-mode auto`` with 1 run;
* a small ``robustness`` sweep (``runs.csv``, ``robustness.csv``, ``robustness.md``).

Wall-clock fields (planning, solve, verify and loop times, the real-time factor, file
modification times) are removed before hashing; everything else, to the last bit of
every float, must match; the ``performance__*`` and ``length_time*`` figures, which plot
planning times, are left out, and so are the planning times in the summaries' cells.
RRT* and Informed RRT* run on an iteration budget (``max_iterations=1500`` with a 100 s
clock) so that they are reproducible.

It writes ``fingerprint.json`` (item -> SHA-256) and the normalised outputs under
``--out``; with ``--compare`` it prints every item whose hash differs and exits 1 if any.
It asserts nothing else.
"""

from __future__ import annotations

import argparse
import concurrent.futures
import csv
import hashlib
import io
import json
import os
import re
import subprocess
import sys
from pathlib import Path
from typing import Any

SCENES = (
    "demo",
    "paper-local-minimum",
    "paper-unreachable-target",
    "paper-complex",
    "forest:0",
    "forest:1",
    "forest:2",
    "forest:3",
    "forest:4",
)
PLANNERS = ("apf", "apfsa", "apfsa-plus", "rrt", "rrtstar", "informed_rrtstar", "astar")
ITERATION_BUDGET = ("--set", "max_iterations=1500", "--set", "time_budget_s=100")
ITERATION_PLANNERS = ("rrtstar", "informed_rrtstar")
# Keys (anywhere in a JSON document) and CSV columns that hold wall-clock measurements.
TIMING_KEYS = frozenset({
    "planning_time_s", "solve_time_s", "simplify_time_s", "verify_time_s", "wall_time_s",
    "loop_wall_time_s", "real_time_factor", "time_median_s", "time_p95_s", "elapsed_s",
    "created", "finished",
})


SIMULATED_TIMES = frozenset({"flight_time_s", "sim_time_s"})
# Figures that plot wall-clock planning times (they differ from run to run).
WALL_CLOCK_FIGURES = ("performance__", "length_time")
REUSE = {"raw": False}
EXITS: dict[str, int] = {}  # exit status of each command (by its arguments), kept in raw/


def is_timing(key: str) -> bool:
    """Whether ``key`` names a wall-clock measurement."""
    return (key in TIMING_KEYS or key.endswith("_wall_s")
            or (key.endswith("_time_s") and key not in SIMULATED_TIMES))


def strip_timing(value: Any) -> Any:
    """``value`` with every wall-clock key removed, recursively."""
    if isinstance(value, dict):
        return {k: strip_timing(v) for k, v in value.items() if not is_timing(str(k))}
    if isinstance(value, list):
        return [strip_timing(v) for v in value]
    return value


def normalise_json(path: Path) -> str:
    """A canonical text of a JSON file without timing keys (and without versions)."""
    data = strip_timing(json.loads(path.read_text()))
    if isinstance(data, dict):
        data.pop("versions", None)
    return json.dumps(data, sort_keys=True, indent=1)


def normalise_csv(path: Path) -> str:
    """A CSV file without timing columns, rows sorted (worker order is free)."""
    rows = list(csv.reader(path.read_text().splitlines()))
    if not rows:
        return ""
    header = rows[0]
    keep = [i for i, name in enumerate(header) if not is_timing(name)]
    body = sorted([r[i] for i in keep if i < len(r)] for r in rows[1:])
    out = io.StringIO()
    writer = csv.writer(out, lineterminator="\n")
    writer.writerow([header[i] for i in keep])
    writer.writerows(body)
    return out.getvalue()


def normalise_markdown(path: Path) -> str:
    """A Markdown summary with the columns whose header names a time removed."""
    lines = path.read_text().splitlines()
    out: list[str] = []
    drop: list[int] = []
    for line in lines:
        if line.startswith("|"):
            cells = line.strip("|").split("|")
            if not drop and any("time" in c for c in cells):
                drop = [i for i, c in enumerate(cells) if "time" in c and "flight" not in c]
            line = "|".join(c for i, c in enumerate(cells) if i not in drop)
            # the length-time table's cells: "1.0112 [1.0112, 1.0112] at 0.012 s"
            line = re.sub(r" at [0-9.]+ s\b", " at (time) s", line)
        else:
            drop = []
        out.append(line)
    return "\n".join(out)


def run(args: list[str], cwd: Path) -> subprocess.CompletedProcess[str]:
    """Run the command line in ``cwd``; failures are part of the fingerprint."""
    key = " ".join(a.replace(str(cwd), "RAW") for a in args)
    if REUSE["raw"]:
        return subprocess.CompletedProcess(args, EXITS.get(key, 0), "", "")
    env = dict(os.environ, MUJOCO_GL="egl", OPENBLAS_NUM_THREADS="1", OMP_NUM_THREADS="1")
    proc = subprocess.run([sys.executable, "-m", "apfsa_mj", *args], cwd=cwd, env=env,
                          capture_output=True, text=True, check=False)
    EXITS[key] = proc.returncode
    return proc


def slug(text: str) -> str:
    """A file-name-safe form of a scene or planner name."""
    return re.sub(r"[^A-Za-z0-9_.-]", "_", text)


def budget(planner: str) -> list[str]:
    """The iteration budget for the planners that would otherwise stop on the clock."""
    return list(ITERATION_BUDGET) if planner in ITERATION_PLANNERS else []


def plan_item(scene: str, planner: str, seed: int, work: Path) -> dict[str, str]:
    """``plan`` once; the normalised plan.json (or the error) as one item."""
    out = work / f"plan-{slug(scene)}-{planner}-{seed}.json"
    proc = run(["plan", scene, "--planner", planner, "--seed", str(seed), "--out", str(out),
                *budget(planner)], work)
    text = normalise_json(out) if out.exists() else f"exit {proc.returncode}: {proc.stderr}"
    return {f"plan/{scene}/{planner}/{seed}": text}


def fly_item(scene: str, planner: str, work: Path) -> dict[str, str]:
    """``fly`` once without video; trajectory.csv and metrics.json as two items."""
    out = work / f"fly-{slug(scene)}-{planner}"
    proc = run(["fly", scene, "--planner", planner, "--seed", "0", "--no-video", "--out",
                str(out), *budget(planner)], work)
    key = f"fly/{scene}/{planner}"
    if not (out / "metrics.json").exists():
        return {key: f"exit {proc.returncode}: {proc.stderr}"}
    return {
        f"{key}/trajectory.csv": (out / "trajectory.csv").read_text(),
        f"{key}/metrics.json": normalise_json(out / "metrics.json"),
        f"{key}/plan.json": normalise_json(out / "plan.json"),
        f"{key}/exit": str(proc.returncode),
    }


def folder_items(prefix: str, folder: Path) -> dict[str, str]:
    """Every output file of a bench or robustness folder, normalised by kind."""
    items: dict[str, str] = {}
    for path in sorted(folder.rglob("*")):
        if not path.is_file() or path.name.startswith("."):
            continue
        rel = path.relative_to(folder).as_posix()
        if path.suffix == ".csv":
            items[f"{prefix}/{rel}"] = normalise_csv(path)
        elif path.suffix == ".json":
            items[f"{prefix}/{rel}"] = normalise_json(path)
        elif path.suffix == ".md":
            items[f"{prefix}/{rel}"] = normalise_markdown(path)
        elif path.suffix in (".png", ".svg"):
            if not path.name.startswith(WALL_CLOCK_FIGURES):
                items[f"{prefix}/{rel}"] = hashlib.sha256(path.read_bytes()).hexdigest()
        else:
            items[f"{prefix}/{rel}"] = hashlib.sha256(path.read_bytes()).hexdigest()
    return items


def bench_items(work: Path) -> dict[str, str]:
    """Two benches: every planner x 2 seeds, and every planner x 1 seed flown."""
    sets: list[str] = []
    for planner in ITERATION_PLANNERS:
        sets += ["--set", f"{planner}.max_iterations=1500", "--set",
                 f"{planner}.time_budget_s=100"]
    items: dict[str, str] = {}
    scenes = ",".join(SCENES)
    for name, extra in (("bench", ["--runs", "2"]),
                        ("bench-fly", ["--runs", "1", "--fly", "--fly-mode", "auto"])):
        out = work / name
        proc = run(["bench", "--scenarios", scenes, "--planners", ",".join(PLANNERS),
                    "--jobs", "2", "--quiet", "--out", str(out), *sets, *extra], work)
        items[f"{name}/exit"] = str(proc.returncode)
        items.update(folder_items(name, out))
    out = work / "robustness"
    proc = run(["robustness", "--scenarios", "paper-local-minimum,forest:0", "--planners",
                "apfsa,apf", "--runs", "1", "--wind", "0,6", "--noise", "0.1", "--motor",
                "0.7", "--jobs", "2", "--quiet", "--out", str(out)], work)
    items["robustness/exit"] = str(proc.returncode)
    items.update(folder_items("robustness", out))
    return items


def main() -> int:
    """Compute the fingerprint, write it, and compare it when asked."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--compare", type=Path, help="an earlier --out folder")
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--reuse-raw", action="store_true",
                        help="hash the outputs already under --out/raw (no runs)")
    parser.add_argument("--only", choices=("plan", "fly", "sweeps"), action="append",
                        help="compute only these parts (repeatable; default all); "
                        "--compare then checks only the items computed")
    args = parser.parse_args()
    work = args.out.resolve()
    work.mkdir(parents=True, exist_ok=True)
    (work / "raw").mkdir(exist_ok=True)
    items: dict[str, str] = {}
    parts = set(args.only) if args.only else None
    REUSE["raw"] = args.reuse_raw
    exits_file = work / "raw" / "exits.json"
    if args.reuse_raw:
        EXITS.update(json.loads(exits_file.read_text()) if exits_file.exists() else {})
    with concurrent.futures.ThreadPoolExecutor(args.jobs) as pool:
        futures = []
        if parts is None or "plan" in parts:
            futures += [pool.submit(plan_item, s, p, seed, work / "raw")
                        for s in SCENES for p in PLANNERS for seed in (0, 1)]
        if parts is None or "fly" in parts:
            futures += [pool.submit(fly_item, s, p, work / "raw")
                        for s in SCENES for p in PLANNERS]
        for done, future in enumerate(concurrent.futures.as_completed(futures), 1):
            items.update(future.result())
            if sys.stdout.isatty():
                print(f"\r{done}/{len(futures)} plans and flights", end="", flush=True)
    print(f"{len(futures)} plans and flights")
    if parts is None or "sweeps" in parts:
        items.update(bench_items(work / "raw"))
    if not args.reuse_raw:
        exits_file.write_text(json.dumps(EXITS, indent=1, sort_keys=True))
    hashes = {k: hashlib.sha256(v.encode()).hexdigest() for k, v in sorted(items.items())}
    normalised = work / "normalised"
    normalised.mkdir(exist_ok=True)
    for key, text in items.items():
        target = normalised / (slug(key) + ".txt")
        target.write_text(text)
    (work / "fingerprint.json").write_text(json.dumps(hashes, indent=1, sort_keys=True))
    print(f"{len(hashes)} items -> {work / 'fingerprint.json'}")
    if args.compare is None:
        return 0
    before = json.loads((args.compare / "fingerprint.json").read_text())
    keys = set(hashes) if parts is not None else set(before) | set(hashes)
    differ = sorted(k for k in keys if before.get(k) != hashes.get(k))
    for key in differ:
        print(f"DIFFERS: {key}")
    print(f"{len(keys) - len(differ)} of {len(keys)} items identical")
    return 1 if differ else 0


if __name__ == "__main__":
    sys.exit(main())
