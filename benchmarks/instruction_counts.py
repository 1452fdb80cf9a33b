"""Instructions per step of the environment with the expert, against the fly loop, by cachegrind.

This machine's speed drifts by tens of percent within minutes, so the wall-clock ratios
of ``env_perf.py`` need many interleaved rounds. Valgrind's cachegrind counts the
instructions a program executes, the same on every run: this script runs each loop
under it twice, for ``--skip`` steps and for ``--skip + --steps`` steps, and divides
the difference by ``--steps``, so that the start (imports, the world, the plan) cancels
out. The loops are those of ``env_perf.py`` part 1:

* ``fly``: ``Flight.advance`` by one guidance period at a time (physics, PD, the
  online guidance: ``apfsa-mj fly``'s loop), APF-SA, seed 0;
* ``env``: ``ForestNavEnv`` with ``GuidancePolicy`` choosing every velocity action
  (the same guidance, the lidar, the observation, the step's bookkeeping), seed 0.

It prints the instructions per step of each, their ratio (fly / env, the measure of
``env_perf.py``'s ratio without the machine's caches and drift) and the functions whose
count differs most between the two (C functions by name; Python code shows as the
interpreter's ``_PyEval_EvalFrameDefault``). Instructions are not time: a cache miss
costs many instructions' time, so the wall-clock ratio is lower where one loop touches
more memory. The four runs take about a minute and a quarter here, two at a time
(valgrind runs Python some 50 times slower; numba's kernels come from its on-disk
cache, so run a flight once first). Needs ``valgrind`` (``apt-get install valgrind``).

Usage::

    python benchmarks/instruction_counts.py [--scene forest:0] [--steps 600] [--skip 200]
        [--top 25]
"""

from __future__ import annotations

import argparse
import collections
import os
import re
import shutil
import subprocess
import sys
import tempfile
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

LOOPS = ("fly", "env")


def run_loop(loop: str, scene: str, steps: int) -> None:
    """The workload: ``steps`` guidance periods of ``loop`` (run under valgrind)."""
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    if loop == "fly":
        from env_perf import fly_flights

        new_flight, per_tick = fly_flights(scene)
        flight = new_flight()
        for _ in range(steps):
            if flight.advance(per_tick) is not None:
                raise SystemExit(f"the flight ended within {steps} steps: ask for fewer")
        return
    from apfsa_mj.envs import ForestNavEnv, GuidancePolicy

    env = ForestNavEnv(scene)
    policy = GuidancePolicy(env)
    obs, info = env.reset(seed=0)
    for _ in range(steps):
        obs, _, terminated, truncated, info = env.step(policy(obs, info))
        if terminated or truncated:
            raise SystemExit(f"the episode ended within {steps} steps: ask for fewer")


def cachegrind(loop: str, scene: str, steps: int, out: Path) -> Path:
    """Run ``loop`` for ``steps`` under cachegrind; the counts' file."""
    counts = out / f"{loop}-{steps}.cg"
    env = {**os.environ, "PYTHONHASHSEED": "0", "OMP_NUM_THREADS": "1"}
    done = subprocess.run(
        ["valgrind", "--tool=cachegrind", "--cache-sim=no", f"--cachegrind-out-file={counts}",
         sys.executable, __file__, "--worker", loop, "--scene", scene, "--steps", str(steps)],
        env=env, capture_output=True, text=True, check=False,
    )
    if done.returncode != 0:
        tail = [line for line in done.stderr.splitlines() if not line.startswith("==")][-3:]
        raise SystemExit(f"instruction_counts: the {loop} run failed: {' / '.join(tail)}")
    return counts


def per_function(first: Path, second: Path, steps: int) -> collections.Counter[str]:
    """Instructions per step of each function: (``second`` - ``first``) / ``steps``."""
    diff = first.with_suffix(".diff")
    with diff.open("w") as handle:
        subprocess.run(["cg_diff", str(first), str(second)], stdout=handle, check=True,
                       stderr=subprocess.DEVNULL)
    text = subprocess.run(["cg_annotate", "--threshold=0", str(diff)], capture_output=True,
                          text=True, check=True).stdout
    counts: collections.Counter[str] = collections.Counter()
    for line in text.splitlines():
        match = re.match(r"^\s*(-?[\d,]+)\s+\(\s*-?[\d.]+%\)\s+(\S.*)$", line)
        if match and "PROGRAM TOTALS" not in line:
            name = match.group(2).split("/")[-1]  # file:function, without the build path
            counts[name] += int(match.group(1).replace(",", ""))
    return collections.Counter({k: v / steps for k, v in counts.items()})


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scene", default="forest:0")
    parser.add_argument("--steps", type=int, default=600, help="steps counted")
    parser.add_argument("--skip", type=int, default=200, help="steps before them")
    parser.add_argument("--top", type=int, default=25)
    parser.add_argument("--worker", choices=LOOPS, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.worker:
        run_loop(args.worker, args.scene, args.steps)
        return
    if args.steps < 1 or args.skip < 1:
        parser.exit(2, "instruction_counts: --steps and --skip must be >= 1\n")
    for tool in ("valgrind", "cg_diff", "cg_annotate"):
        if shutil.which(tool) is None:
            parser.exit(2, f"instruction_counts: {tool} not found (apt-get install valgrind)\n")
    with tempfile.TemporaryDirectory() as folder:
        out = Path(folder)
        jobs = [(loop, n) for loop in LOOPS for n in (args.skip, args.skip + args.steps)]
        print(f"{len(jobs)} runs under cachegrind, two at a time ({args.scene}) ...",
              flush=True)
        with ThreadPoolExecutor(max_workers=2) as pool:
            files = dict(zip(jobs, pool.map(
                lambda job: cachegrind(job[0], args.scene, job[1], out), jobs), strict=True))
        counts = {
            loop: per_function(files[(loop, args.skip)], files[(loop, args.skip + args.steps)],
                               args.steps)
            for loop in LOOPS
        }
    fly, env = (sum(counts[loop].values()) for loop in LOOPS)
    print(f"\ninstructions per step, steps {args.skip}-{args.skip + args.steps} of "
          f"{args.scene}: fly loop {fly:,.0f}, env + expert {env:,.0f}; "
          f"fly / env {fly / env:.3f}")
    names = set(counts["fly"]) | set(counts["env"])
    rows = sorted(names, key=lambda k: counts["env"][k] - counts["fly"][k], reverse=True)
    print(f"\n{'env - fly':>10} {'env':>10} {'fly':>10}  function (the {args.top} that "
          "add most to the environment's step)")
    for name in rows[:args.top]:
        e, f = counts["env"][name], counts["fly"][name]
        print(f"{e - f:10,.0f} {e:10,.0f} {f:10,.0f}  {name}")


if __name__ == "__main__":
    main()
