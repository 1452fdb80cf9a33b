"""Steps per second of the Gymnasium environment, against the flight loop of ``fly``.

1. **Environment vs fly.** On each scene: the flight loop of ``apfsa-mj fly`` (physics,
   PD and online APF-SA guidance; ``Flight.run``), as guidance ticks per second, beside
   the environment flown by the expert (``GuidancePolicy``: the same guidance, one
   velocity action per guidance tick, lidar and observations included), as environment
   steps per second, with ``action="velocity"`` and ``"velocity_stop"`` (the expert's
   stop points too); and the environment alone with a constant action. The target is an
   environment with the expert at 0.8x or more of the fly loop.
2. **Vectorised.** ``SyncVectorEnv`` and ``AsyncVectorEnv`` of 2 environments against one,
   as environment steps per second summed over the environments (constant actions,
   episodes reset automatically), and :func:`apfsa_mj.envs.make_vector_env` (an
   ``AsyncVectorEnv`` whose workers each keep to one core) with lean step infos. The
   target is 1.6x or more for ``AsyncVectorEnv`` of 2 on a 2-core machine. Measured
   at the default guidance rate (25 Hz: the issue's setting) and at 5 Hz, whose steps
   are 5x as long: what the per-step cost of Gymnasium's pipes and info merging weighs
   against the step.

Part 1 counts CPU time of the process (``time.process_time``), which other programs on
a shared machine disturb far less than the wall clock; part 2 needs the wall clock
(its point is running in parallel). Each measurement is repeated ``--rounds`` times,
the variants interleaved, and the median is reported, so a load that changes during
the run touches every variant alike. Speeds are ratios measured in one run; the
absolute figures depend on the machine and its load (printed first).

Usage::

    python benchmarks/env_perf.py [--scenes forest:0,demo] [--rounds 3] [--steps 1500]
"""

from __future__ import annotations

import argparse
import os
import statistics
import time
from collections.abc import Callable

import gymnasium
import numpy as np

import apfsa_mj.envs
from apfsa_mj.envs import ForestNavEnv, GuidancePolicy
from apfsa_mj.flight.loop import Flight
from apfsa_mj.flight.view import planning_view
from apfsa_mj.planners import make_planner
from apfsa_mj.run.spec import RunSpec
from apfsa_mj.scenarios import get_scene

CRUISE = np.array([2.0, 0.0, 0.0, 0.0])  # 2 m/s along +x, no turn


def fly_ticks_per_s(name: str) -> float:
    """Guidance ticks per CPU second of fly's flight loop (``Flight.run``, no files)."""
    spec = RunSpec.build(get_scene(name), "apfsa", seed=0)
    view = planning_view(spec.scene, spec.flight)
    plan = make_planner("apfsa", view).plan(0)
    flight = Flight(spec.scene, "apfsa", plan, spec.flight, seed=0, planning_scene=view)
    start = time.process_time()
    flight.run()
    cpu = time.process_time() - start
    return flight.control_steps / spec.flight.control_per_guidance / cpu


def expert_steps_per_s(name: str, action: str = "velocity") -> float:
    """Environment steps per CPU second with the expert choosing every action."""
    env = ForestNavEnv(name, action=action)
    obs, info = env.reset(seed=0)
    policy = GuidancePolicy(env)
    start = time.process_time()
    steps = 0
    while True:
        obs, _, terminated, truncated, info = env.step(policy(obs, info))
        steps += 1
        if terminated or truncated:
            break
    return steps / (time.process_time() - start)


def constant_steps_per_s(name: str, steps: int) -> float:
    """Environment steps per CPU second with a constant action (resets not timed)."""
    env = ForestNavEnv(name)
    env.reset(seed=0)
    elapsed = 0.0
    for _ in range(steps):
        t = time.process_time()
        _, _, terminated, truncated, _ = env.step(CRUISE)
        elapsed += time.process_time() - t
        if terminated or truncated:
            env.reset(seed=0)
    return steps / elapsed


def vector_steps_per_s(make: Callable[[], gymnasium.vector.VectorEnv], steps: int) -> float:
    """Environment steps per second summed over a vector env (autoreset, constant action)."""
    envs = make()
    try:
        envs.reset(seed=0)
        actions = np.tile(CRUISE, (envs.num_envs, 1)).astype(np.float32)
        envs.step(actions)  # the first step starts the workers' loops
        start = time.perf_counter()
        for _ in range(steps):
            envs.step(actions)
        return steps * envs.num_envs / (time.perf_counter() - start)
    finally:
        envs.close()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenes", default="forest:0,demo")
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--steps", type=int, default=1500,
                        help="environment steps of the constant-action and vector runs")
    args = parser.parse_args()
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    print(f"machine: {os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.1f}")
    print("1. environment vs the fly loop (steps or guidance ticks per CPU second, "
          f"median of {args.rounds})")
    print(f"{'scene':<10} {'fly loop':>9} {'env+expert':>11} {'ratio':>6} "
          f"{'+stop expert':>13} {'ratio':>6} {'env const':>10}")
    for name in args.scenes.split(","):
        fly_s, expert_s, stop_s, const_s = [], [], [], []
        for _ in range(args.rounds):
            fly_s.append(fly_ticks_per_s(name))
            expert_s.append(expert_steps_per_s(name))
            stop_s.append(expert_steps_per_s(name, "velocity_stop"))
            const_s.append(constant_steps_per_s(name, args.steps))
        f, e, st, c = (statistics.median(v) for v in (fly_s, expert_s, stop_s, const_s))
        print(f"{name:<10} {f:9.0f} {e:11.0f} {e / f:6.2f} {st:13.0f} {st / f:6.2f} {c:10.0f}")

    scene = args.scenes.split(",")[0]
    for hz in (25.0, 5.0):  # the default guidance rate, and steps 5x as long
        vectorised(scene, hz, args.steps if hz == 25.0 else args.steps // 5, args.rounds)


def vectorised(scene: str, guidance_hz: float, steps: int, rounds: int) -> None:
    """Part 2 at one guidance rate (an environment step is one guidance period)."""
    flight = {"guidance_rate_hz": guidance_hz}

    def make_env() -> gymnasium.Env:
        return gymnasium.make(apfsa_mj.envs.ENV_ID, scene=scene, flight=flight)

    def make_lean() -> gymnasium.Env:
        return gymnasium.make(apfsa_mj.envs.ENV_ID, scene=scene, flight=flight,
                              config={"step_info": "lean"})

    variants: dict[str, Callable[[], gymnasium.vector.VectorEnv]] = {
        "one env (SyncVectorEnv of 1)": lambda: gymnasium.vector.SyncVectorEnv([make_env]),
        "SyncVectorEnv of 2": lambda: gymnasium.vector.SyncVectorEnv([make_env] * 2),
        "AsyncVectorEnv of 2": lambda: gymnasium.vector.AsyncVectorEnv([make_env] * 2),
        "AsyncVectorEnv of 2, lean info": lambda: gymnasium.vector.AsyncVectorEnv(
            [make_lean] * 2
        ),
        "make_vector_env(2), lean, pinned": lambda: apfsa_mj.envs.make_vector_env(
            2, scene=scene, flight=flight, config={"step_info": "lean"}
        ),
    }
    rates: dict[str, list[float]] = {k: [] for k in variants}
    for _ in range(rounds):
        for label, make in variants.items():
            rates[label].append(vector_steps_per_s(make, steps))
    one = statistics.median(rates["one env (SyncVectorEnv of 1)"])
    print(f"\n2. vectorised, {scene}, guidance {guidance_hz:g} Hz (a step is "
          f"{1000.0 / one:.2f} ms in one process), constant action, {steps} steps "
          f"(environment steps per second, median of {rounds})")
    for label, values in rates.items():
        rate = statistics.median(values)
        print(f"{label:<34} {rate:8.0f}  {rate / one:5.2f}x")


if __name__ == "__main__":
    main()
