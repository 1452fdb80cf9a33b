"""Steps per second of the Gymnasium environment, against the flight loop of ``fly``.

1. **Environment vs fly.** On each scene: the flight loop of ``apfsa-mj fly`` (physics,
   PD and online APF-SA guidance; ``Flight.run``), as guidance ticks per second, beside
   the environment flown by the expert (``GuidancePolicy``: the same guidance, one
   velocity action per guidance tick, lidar and observations included), as environment
   steps per second, with ``action="velocity"`` and ``"velocity_stop"`` (the expert's
   stop points too); and the environment alone with a constant action. The target is an
   environment with the expert at 0.8x or more of the fly loop. Since this machine's
   speed drifts by tens of percent over seconds, the ratio is also measured with the
   two loops side by side in one process, in turns of 50 guidance periods
   (:func:`interleaved_ratio`). Both loops end an episode alike: the environment's last
   step computes the flight's metrics (its final info carries them), and fly's flight
   computes them too (``Flight.finish``, what ``apfsa-mj fly`` writes to
   ``metrics.json``), inside its timing; the side-by-side line also gives the ratio with
   fly's metrics left out (the measure before 2026-12-17). Then the time of a
   ``reset``: of a fixed scene (its world reset, not rebuilt) and of a family's next
   member (a world built and compiled); and of an episode's end, its final step and the
   reset after it, which the other environment of a lock step waits for.
2. **Vectorised.** ``SyncVectorEnv`` and ``AsyncVectorEnv`` of 2 environments against one,
   as environment steps per second summed over the environments (constant actions,
   episodes reset automatically), and :func:`apfsa_mj.envs.make_vector_env` (an
   ``AsyncVectorEnv`` whose workers each keep to one core and whose waits spin before
   they block; also with ``spin_s=0``, blocking waits) with lean step infos,
   ``make_vector_env(2, in_caller=1)`` (one environment in this process, one in a
   worker), each with ``exchange="pipes"`` (every message through Gymnasium's pipes) and
   ``exchange="shared_memory"`` (the steps through shared memory,
   :mod:`apfsa_mj.envs.shared_step`; the default on x86); and, as the
   machine's ceiling, two independent processes stepping one environment each with no
   message between them. The target is 1.6x or more for ``AsyncVectorEnv`` of 2 on a
   2-core machine. Measured at the default guidance rate (25 Hz: the issue's setting)
   and at 5 Hz, whose steps are 5x as long: what the per-step cost of Gymnasium's pipes
   and info merging weighs against the step.
3. **Pipe round trip.** One small message to a process on the other core and back, with
   the waits blocking (Gymnasium's) and spinning (:class:`apfsa_mj.envs.vector.
   SpinWaitConnection`), right after each other and after the echoing side has been
   idle for 0.3 ms (as a worker is while the other steps); one environment's speed
   with the other core idle, spinning (as a waiting worker does) or computing; and the
   protocol's own cost.
4. **Compiled control steps.** One environment, ``make_vector_env(2)`` and
   ``make_vector_env(2, in_caller=1)`` (the default exchange; lean, constant action)
   with the flights' compiled control steps (:mod:`apfsa_mj.sim.control_segment`, the
   default) and with every control step in Python (``Flight(compiled_control=False)``, set for the
   workers too, which are forked from this process), in turns, at 25 Hz and 5 Hz.

Part 1 counts CPU time of the process (``time.process_time``), which other programs on
a shared machine disturb far less than the wall clock; part 2 needs the wall clock
(its point is running in parallel). Each measurement is repeated ``--rounds`` times,
the variants interleaved, and the median is reported, so a load that changes during
the run touches every variant alike. Speeds are ratios measured in one run; the
absolute figures depend on the machine and its load (printed first).

Usage::

    python benchmarks/env_perf.py [--scenes forest:0,demo] [--rounds 3] [--steps 1500]
        [--parts 1,2,3,4]
"""

from __future__ import annotations

import argparse
import multiprocessing
import os
import select
import statistics
import time
from collections.abc import Callable

import gymnasium
import numpy as np

import apfsa_mj.envs
from apfsa_mj.envs import ForestNavEnv, GuidancePolicy
from apfsa_mj.envs.shared_step import SharedStepVectorEnv
from apfsa_mj.envs.vector import SpinningAsyncVectorEnv, SpinWaitConnection, worker_cores
from apfsa_mj.flight.loop import Flight
from apfsa_mj.flight.view import planning_view
from apfsa_mj.planners import make_planner
from apfsa_mj.run.spec import RunSpec
from apfsa_mj.scenarios import get_scene

CRUISE = np.array([2.0, 0.0, 0.0, 0.0])  # 2 m/s along +x, no turn


def fly_flights(name: str) -> tuple[Callable[[], Flight], int]:
    """A maker of ``fly``'s flight of ``name`` (APF-SA, seed 0), and its control steps per tick."""
    spec = RunSpec.build(get_scene(name), "apfsa", seed=0)
    view = planning_view(spec.scene, spec.flight)
    plan = make_planner("apfsa", view).plan(0)

    def new_flight() -> Flight:
        return Flight(spec.scene, "apfsa", plan, spec.flight, seed=0, planning_scene=view)

    return new_flight, spec.flight.control_per_guidance


def fly_ticks_per_s(name: str) -> float:
    """Guidance ticks per CPU second of fly's flight loop (``Flight.run``, then its metrics).

    The flight's end, ``Flight.finish`` (the metrics ``apfsa-mj fly`` writes to
    ``metrics.json``; no files), is timed with it: the environment's last step does the
    same for its final info.
    """
    new_flight, per_tick = fly_flights(name)
    flight = new_flight()
    start = time.process_time()
    flight.run()
    flight.finish([])
    cpu = time.process_time() - start
    return flight.control_steps / per_tick / cpu


def interleaved_ratio(
    name: str, chunk: int = 50, episodes: int = 2
) -> tuple[float, float, float, float]:
    """Env + expert steps and fly guidance ticks per CPU second, measured side by side.

    The two loops run in this process in turns of ``chunk`` guidance periods (a fly
    flight advanced ``chunk`` ticks, then ``chunk`` environment steps with the expert),
    each loop's episodes started again as they end, until each has flown ``episodes``
    whole ones: a machine whose speed drifts over seconds slows both alike. Each loop
    ends its episodes alike: the environment's last step computes the flight's metrics
    for its final info, and fly's flight computes them too (``Flight.finish``, what
    ``apfsa-mj fly`` writes to ``metrics.json``), timed with its loop. Returns (fly
    ticks per s, env steps per s, their ratio, the ratio with fly's metrics left out).
    """
    new_flight, per_tick = fly_flights(name)
    env = ForestNavEnv(name)
    policy = GuidancePolicy(env)
    flight = new_flight()
    obs, info = env.reset(seed=0)
    fly_cpu = env_cpu = finish_cpu = 0.0
    ticks = steps = fly_done = env_done = 0
    while fly_done < episodes or env_done < episodes:
        began = time.process_time()
        before = flight.control_steps
        ended = flight.advance(chunk * per_tick) is not None
        if ended:
            finishing = time.process_time()
            flight.finish([])
            finish_cpu += time.process_time() - finishing
        fly_cpu += time.process_time() - began
        ticks += (flight.control_steps - before) // per_tick
        if ended:
            fly_done += 1
            flight = new_flight()
        began = time.process_time()
        for _ in range(chunk):
            obs, _, terminated, truncated, info = env.step(policy(obs, info))
            steps += 1
            if terminated or truncated:
                env_done += 1
                env_cpu += time.process_time() - began
                obs, info = env.reset(seed=0)
                began = time.process_time()
        env_cpu += time.process_time() - began
    fly_rate, env_rate = ticks / fly_cpu, steps / env_cpu
    return fly_rate, env_rate, env_rate / fly_rate, env_rate * (fly_cpu - finish_cpu) / ticks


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


def vector_steps_per_s(make: Callable[[], gymnasium.vector.VectorEnv], steps: int,
                       action: np.ndarray = CRUISE) -> float:
    """Environment steps per second summed over a vector env (autoreset, constant action)."""
    envs = make()
    try:
        envs.reset(seed=0)
        actions = np.tile(action, (envs.num_envs, 1)).astype(np.float32)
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
    parser.add_argument("--parts", default="1,2,3", help="which parts to run, e.g. 2,3")
    args = parser.parse_args()
    parts = set(args.parts.split(","))
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    print(f"machine: {os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.1f}")
    if "1" in parts:
        environment_vs_fly(args.scenes.split(","), args.rounds, args.steps)
    scene = args.scenes.split(",")[0]
    if "2" in parts:
        for hz in (25.0, 5.0):  # the default guidance rate, and steps 5x as long
            vectorised(scene, hz, args.steps if hz == 25.0 else args.steps // 5, args.rounds)
    if "3" in parts:
        round_trips()
    if "4" in parts:
        for hz in (25.0, 5.0):
            compiled_against_python(scene, hz, args.steps if hz == 25.0 else args.steps // 5,
                                    args.rounds)


def python_control_steps(python: bool) -> None:
    """Make every new flight of this process (and of workers forked after) fly its control
    steps in Python (``python=True``) or compiled where they apply (the default)."""
    init = getattr(Flight, "_benchmark_original_init", Flight.__init__)
    Flight._benchmark_original_init = init  # type: ignore[attr-defined]
    if not python:
        Flight.__init__ = init  # type: ignore[method-assign]
        return

    def in_python(self: Flight, *args: object, **kwargs: object) -> None:
        kwargs["compiled_control"] = False
        init(self, *args, **kwargs)  # type: ignore[arg-type]

    Flight.__init__ = in_python  # type: ignore[method-assign]


def compiled_against_python(scene: str, guidance_hz: float, steps: int, rounds: int) -> None:
    """Part 4: the environment's speed with and without the compiled control steps."""
    lean = {"scene": scene, "flight": {"guidance_rate_hz": guidance_hz},
            "config": {"step_info": "lean"}}

    def one() -> gymnasium.vector.VectorEnv:
        return gymnasium.vector.SyncVectorEnv(
            [lambda: gymnasium.make(apfsa_mj.envs.ENV_ID, **lean)])

    variants: dict[str, Callable[[], gymnasium.vector.VectorEnv]] = {
        "one env": one,
        "make_vector_env(2)": lambda: apfsa_mj.envs.make_vector_env(2, **lean),
        "make_vector_env(2, in_caller=1)":
            lambda: apfsa_mj.envs.make_vector_env(2, in_caller=1, **lean),
    }
    rates: dict[tuple[bool, str], list[float]] = {}
    try:
        for _ in range(rounds):
            for python in (False, True):
                python_control_steps(python)
                for label, make in variants.items():
                    rates.setdefault((python, label), []).append(
                        vector_steps_per_s(make, steps))
    finally:
        python_control_steps(False)
    print(f"\n4. compiled control steps against every control step in Python, {scene}, "
          f"guidance {guidance_hz:g} Hz, lean, constant action, {steps} steps (steps per "
          f"second, median of {rounds}; ratios against one env of the same loop)")
    for python in (False, True):
        base = statistics.median(rates[(python, "one env")])
        loop = "Python " if python else "compiled"
        for label in variants:
            rate = statistics.median(rates[(python, label)])
            print(f"{loop} {label:<34} {rate:7.0f}   {rate / base:5.2f}x")


def environment_vs_fly(names: list[str], rounds: int, steps: int) -> None:
    """Part 1: the environment flown by the expert, and alone, against the fly loop."""
    print("1. environment vs the fly loop (steps or guidance ticks per CPU second, "
          f"median of {rounds})")
    print(f"{'scene':<10} {'fly loop':>9} {'env+expert':>11} {'ratio':>6} "
          f"{'+stop expert':>13} {'ratio':>6} {'env const':>10}")
    for name in names:
        fly_s, expert_s, stop_s, const_s = [], [], [], []
        for _ in range(rounds):
            fly_s.append(fly_ticks_per_s(name))
            expert_s.append(expert_steps_per_s(name))
            stop_s.append(expert_steps_per_s(name, "velocity_stop"))
            const_s.append(constant_steps_per_s(name, steps))
        f, e, st, c = (statistics.median(v) for v in (fly_s, expert_s, stop_s, const_s))
        print(f"{name:<10} {f:9.0f} {e:11.0f} {e / f:6.2f} {st:13.0f} {st / f:6.2f} {c:10.0f}")
    print(f"side by side in turns of 50 guidance periods (interleaved_ratio), median of {rounds}:")
    for name in names:
        runs = [interleaved_ratio(name) for _ in range(rounds)]
        ratios = sorted(r[2] for r in runs)
        print(f"{name:<10} fly {statistics.median(r[0] for r in runs):6.0f}  env+expert "
              f"{statistics.median(r[1] for r in runs):6.0f}  ratio "
              f"{statistics.median(ratios):.3f} (rounds {ratios[0]:.2f}-{ratios[-1]:.2f}); "
              f"with fly's metrics left out {statistics.median(r[3] for r in runs):.3f}")
    print("reset, median of 20 (ms): the same scene again (its world reset) / a new "
          "family member each time (a world built and compiled)")
    for name in names:
        family = name.split(":")[0] if ":" in name else None
        fresh = f"{reset_ms(family, fresh=True):6.2f}" if family is not None else "     -"
        print(f"{name:<10} {reset_ms(name):6.2f} / {fresh}")
    print("an episode's end with the constant action, median of 10 (ms): its final step "
          "(the flight's metrics computed for its info) / the reset after it")
    for name in names:
        final, reset, length = episode_end_ms(name)
        print(f"{name:<10} {final:6.2f} / {reset:6.2f}   ({length} steps an episode)")


def episode_end_ms(name: str, episodes: int = 10) -> tuple[float, float, int]:
    """Median wall times [ms] of an episode's final step and of the reset after it.

    The constant action flies each episode to its end (the final step computes the
    flight's metrics for its info); returns ``(final step, reset, steps an episode)``.
    """
    env = ForestNavEnv(name)
    env.reset(seed=0)
    finals, resets, steps = [], [], 0
    while len(finals) < episodes:
        start = time.perf_counter()
        _, _, terminated, truncated, _ = env.step(CRUISE)
        elapsed = time.perf_counter() - start
        steps += 1
        if terminated or truncated:
            finals.append(elapsed)
            start = time.perf_counter()
            env.reset(seed=0)
            resets.append(time.perf_counter() - start)
    return (1e3 * statistics.median(finals), 1e3 * statistics.median(resets),
            steps // episodes)


def reset_ms(name: str, fresh: bool = False, count: int = 20) -> float:
    """Median wall time [ms] of ``reset``: the same episode seed's scene, or a new one each."""
    env = ForestNavEnv(name)
    env.reset(seed=0)
    times = []
    for k in range(count):
        start = time.perf_counter()
        env.reset(seed=k + 1 if fresh else 0)
        times.append(time.perf_counter() - start)
    return 1e3 * statistics.median(times)


def vectorised(scene: str, guidance_hz: float, steps: int, rounds: int) -> None:
    """Part 2 at one guidance rate (an environment step is one guidance period)."""
    flight = {"guidance_rate_hz": guidance_hz}

    def make_env() -> gymnasium.Env:
        return gymnasium.make(apfsa_mj.envs.ENV_ID, scene=scene, flight=flight)

    def make_lean() -> gymnasium.Env:
        return gymnasium.make(apfsa_mj.envs.ENV_ID, scene=scene, flight=flight,
                              config={"step_info": "lean"})

    lean = {"scene": scene, "flight": flight, "config": {"step_info": "lean"}}
    full = {"scene": scene, "flight": flight}

    def made(**kwargs: object) -> Callable[[], float]:
        """The measurement of ``make_vector_env(2, **kwargs)``."""
        return lambda: vector_steps_per_s(
            lambda: apfsa_mj.envs.make_vector_env(2, **kwargs), steps)

    variants: dict[str, Callable[[], float]] = {
        "one env (SyncVectorEnv of 1)": lambda: vector_steps_per_s(
            lambda: gymnasium.vector.SyncVectorEnv([make_env]), steps),
        "one env, lean info": lambda: vector_steps_per_s(
            lambda: gymnasium.vector.SyncVectorEnv([make_lean]), steps),
        "SyncVectorEnv of 2": lambda: vector_steps_per_s(
            lambda: gymnasium.vector.SyncVectorEnv([make_env] * 2), steps),
        "AsyncVectorEnv of 2": lambda: vector_steps_per_s(
            lambda: gymnasium.vector.AsyncVectorEnv([make_env] * 2), steps),
        "AsyncVectorEnv of 2, lean info": lambda: vector_steps_per_s(
            lambda: gymnasium.vector.AsyncVectorEnv([make_lean] * 2), steps),
        "make_vector_env(2, spin_s=0), pipes, lean": made(spin_s=0.0, exchange="pipes", **lean),
        "make_vector_env(2), pipes, lean": made(exchange="pipes", **lean),
        "make_vector_env(2), pipes, full info": made(exchange="pipes", **full),
        "make_vector_env(2, in_caller=1), pipes, lean": made(in_caller=1, exchange="pipes",
                                                             **lean),
        "make_vector_env(2, in_caller=1), pipes, full": made(in_caller=1, exchange="pipes",
                                                             **full),
        "make_vector_env(2), shared memory, lean": made(exchange="shared_memory", **lean),
        "make_vector_env(2), shared memory, full info": made(exchange="shared_memory", **full),
        "make_vector_env(2, in_caller=1), shared memory, lean": made(
            in_caller=1, exchange="shared_memory", **lean),
        "make_vector_env(2, in_caller=1), shared memory, full": made(
            in_caller=1, exchange="shared_memory", **full),
        "2 independent processes, lean": lambda: independent_steps_per_s(lean, steps),
    }
    rates: dict[str, list[float]] = {k: [] for k in variants}
    for _ in range(rounds):
        for label, measure in variants.items():
            rates[label].append(measure())
    one = statistics.median(rates["one env (SyncVectorEnv of 1)"])
    one_lean = statistics.median(rates["one env, lean info"])
    print(f"\n2. vectorised, {scene}, guidance {guidance_hz:g} Hz (a step is "
          f"{1000.0 / one:.2f} ms in one process), constant action, {steps} steps "
          f"(environment steps per second, median of {rounds}; against one env with "
          "the same info: the medians' ratio, then the median of each round's ratio "
          "to that round's one env, which the machine's drift between rounds moves less)")
    for label, values in rates.items():
        rate = statistics.median(values)
        base_label = "one env, lean info" if "lean" in label else "one env (SyncVectorEnv of 1)"
        base = one_lean if "lean" in label else one
        per_round = statistics.median(
            v / b for v, b in zip(values, rates[base_label], strict=True))
        print(f"{label:<52} {rate:8.0f}  {rate / base:5.2f}x  {per_round:5.2f}x")


def _independent(kwargs: dict[str, object], core: int | None, steps: int,
                 barrier: object, results: object) -> None:
    """One of :func:`independent_steps_per_s`'s processes."""
    if core is not None:
        os.sched_setaffinity(0, {core})
    env = gymnasium.make(apfsa_mj.envs.ENV_ID, **kwargs)
    env.reset(seed=0)
    env.step(CRUISE)
    barrier.wait()  # type: ignore[attr-defined]
    start = time.perf_counter()
    for _ in range(steps):
        _, _, terminated, truncated, _ = env.step(CRUISE)
        if terminated or truncated:
            env.reset()
    results.put(time.perf_counter() - start)  # type: ignore[attr-defined]


def independent_steps_per_s(kwargs: dict[str, object], steps: int) -> float:
    """Steps per second of two processes, one per core, each stepping its own environment.

    No message passes between them while they step: what the machine gives two
    environments, the ceiling of any vector environment of 2.
    """
    context = multiprocessing.get_context()
    barrier, results = context.Barrier(2), context.Queue()
    processes = [
        context.Process(target=_independent, args=(kwargs, core, steps, barrier, results))
        for core in worker_cores(2)
    ]
    for process in processes:
        process.start()
    walls = [results.get() for _ in processes]
    for process in processes:
        process.join()
    return 2 * steps / max(walls)


def _echo(connection: object, spin: bool, core: int | None) -> None:
    """Send every message back until None (:func:`round_trips`'s other side)."""
    if core is not None:
        os.sched_setaffinity(0, {core})
    pipe = SpinWaitConnection(connection, 0.01) if spin else connection  # type: ignore[arg-type]
    while (message := pipe.recv()) is not None:  # type: ignore[attr-defined]
        pipe.send(message)  # type: ignore[attr-defined]


def round_trips(count: int = 2000) -> None:
    """Part 3: a pipe round trip to a process on the other core, blocking and spinning."""
    print("\n3. pipe round trip to a process on another core (median of "
          f"{count}, microseconds)")
    cores = worker_cores(2)
    calling = os.sched_getaffinity(0) if hasattr(os, "sched_getaffinity") else None
    if calling is not None and cores[0] is not None:
        os.sched_setaffinity(0, {cores[0]})  # this side on the first core, the echo on the other
    for spin in (False, True):
        context = multiprocessing.get_context()
        mine, theirs = context.Pipe()
        echo = context.Process(target=_echo, args=(theirs, spin, cores[1]))
        echo.start()
        pipe = SpinWaitConnection(mine, 0.01) if spin else mine
        back_to_back, after_idle = [], []
        for k in range(2 * count):
            if k % 2:  # the other side idle for 0.3 ms before the message
                end = time.perf_counter() + 3e-4
                while time.perf_counter() < end:
                    pass
            began = time.perf_counter()
            pipe.send(k)
            pipe.recv()
            (after_idle if k % 2 else back_to_back).append(time.perf_counter() - began)
        pipe.send(None)
        echo.join()
        label = "spinning waits (SpinWaitConnection)" if spin else "blocking waits (Gymnasium's)"
        print(f"{label:<36} back to back {statistics.median(back_to_back) * 1e6:6.0f}, "
              f"after 0.3 ms idle {statistics.median(after_idle) * 1e6:6.0f}")
    if calling is not None:
        os.sched_setaffinity(0, calling)
    neighbours(cores)
    print("a vector step of two environments whose step does nothing (microseconds, "
          f"mean of {count}): the protocol's own cost")
    for label, make in (
        ("AsyncVectorEnv of 2", lambda: gymnasium.vector.AsyncVectorEnv([_Idle] * 2)),
        ("SpinningAsyncVectorEnv of 2 (exchange='pipes')",
         lambda: SpinningAsyncVectorEnv([_Idle] * 2)),
        ("SharedStepVectorEnv of 2 (exchange='shared_memory')",
         lambda: SharedStepVectorEnv([_Idle] * 2)),
    ):
        print(f"{label:<52} {1e6 * 2 / vector_steps_per_s(make, count, _Idle.ACTION):6.0f}")


def _neighbour(kind: str, core: int | None, stop: object) -> None:
    """Keep ``core`` busy until ``stop`` is set: polling and yielding, or computing."""
    if core is not None:
        os.sched_setaffinity(0, {core})
    reader, _ = os.pipe()
    poller = select.poll()
    poller.register(reader, select.POLLIN)
    while not stop.is_set():  # type: ignore[attr-defined]
        if kind == "spinning":
            os.sched_yield()
            poller.poll(0)
        else:
            total = 0
            for i in range(1000):
                total += i


def neighbours(cores: list[int | None], rounds: int = 3, steps: int = 2000) -> None:
    """One environment's speed with the other core idle, spinning, or computing.

    What a worker's spinning wait and a second environment cost the one beside it: the
    ceiling of two environments side by side on this machine.
    """
    calling = os.sched_getaffinity(0) if hasattr(os, "sched_getaffinity") else None
    if calling is not None and cores[0] is not None:
        os.sched_setaffinity(0, {cores[0]})
    env = gymnasium.make(apfsa_mj.envs.ENV_ID, scene="forest:0", config={"step_info": "lean"})
    env.reset(seed=0)
    rates: dict[str, list[float]] = {"idle": [], "spinning": [], "computing": []}
    context = multiprocessing.get_context()
    for _ in range(rounds):
        for kind, values in rates.items():
            stop = context.Event()
            other = None
            if kind != "idle":
                other = context.Process(target=_neighbour, args=(kind, cores[1], stop))
                other.start()
                time.sleep(0.05)
            start = time.process_time()
            for _ in range(steps):
                _, _, terminated, truncated, _ = env.step(CRUISE)
                if terminated or truncated:
                    env.reset(seed=0)
            values.append(steps / (time.process_time() - start))
            stop.set()
            if other is not None:
                other.join()
    env.close()
    if calling is not None:
        os.sched_setaffinity(0, calling)
    idle = statistics.median(rates["idle"])
    print(f"one environment (forest:0, lean, steps per CPU second, median of {rounds}) with "
          "the other core " + ", ".join(
              f"{kind} {statistics.median(v):.0f} ({statistics.median(v) / idle:.2f}x)"
              for kind, v in rates.items()))


class _Idle(gymnasium.Env[np.ndarray, np.ndarray]):
    """An environment with the forest environment's spaces' sizes whose step does nothing."""

    observation_space = gymnasium.spaces.Box(-np.inf, np.inf, (61,), np.float32)
    action_space = gymnasium.spaces.Box(-10.0, 10.0, (4,), np.float32)
    ACTION = np.zeros(4)

    def reset(self, *, seed: int | None = None, options: dict[str, object] | None = None
              ) -> tuple[np.ndarray, dict[str, object]]:
        super().reset(seed=seed)
        return np.zeros(61, dtype=np.float32), {}

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, object]]:
        return np.zeros(61, dtype=np.float32), 0.0, False, False, {"end_reason": None}


if __name__ == "__main__":
    main()
