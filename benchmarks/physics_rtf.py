"""Real-time factor of MuJoCo physics + cascaded PD control, no planner, on one core.

The UAV hovers at the scene's start for a while, then flies the longest straight line
from the start that is clear of obstacles (rest to rest, trapezoidal speed profile with
feed-forward acceleration, cruise speed 5 m/s) and hovers at its end, on the 120-tree
``forest:0``.
Every physics step runs the world's sensors and the simulation's per-step collision
checks; the controller runs at its own rate.

Usage::

    python benchmarks/physics_rtf.py [--scene forest:0] [--duration 60] [--timestep 0.005]
                                     [--control-hz 100] [--speed 5] [--repeats 3]
"""

from __future__ import annotations

import argparse
import math
import os
import time

import numpy as np

from apfsa_mj.geometry import segment_static_clearance
from apfsa_mj.scenarios import resolve_scene
from apfsa_mj.scene import Scene
from apfsa_mj.sim._mujoco import mujoco
from apfsa_mj.sim.simulation import Simulation
from apfsa_mj.sim.world import WorldConfig
from controllers.cascaded_pd import CascadedPD, Reference


def pin_to_one_core() -> str:
    """Run on a single CPU; return which one."""
    if hasattr(os, "sched_setaffinity"):
        cpu = min(os.sched_getaffinity(0))
        os.sched_setaffinity(0, {cpu})
        return f"cpu {cpu}"
    return "unpinned"


def longest_clear_line(scene: Scene, margin: float = 1.0) -> tuple[tuple[float, float], float]:
    """Horizontal heading from the start with the longest straight line clear by ``margin``.

    Returns:
        ``((u_x, u_y), length)`` [m].
    """
    start = scene.start_array
    best: tuple[tuple[float, float], float] = ((1.0, 0.0), 0.0)
    for deg in range(0, 360, 3):
        u = (math.cos(math.radians(deg)), math.sin(math.radians(deg)))
        length = 0.0
        while True:
            a = start + length * np.array([u[0], u[1], 0.0])
            b = start + (length + 5.0) * np.array([u[0], u[1], 0.0])
            inside = np.all(b >= scene.lower + margin) and np.all(b <= scene.upper - margin)
            if not inside or segment_static_clearance(scene, a, b) < margin:
                break
            length += 5.0
        if length > best[1]:
            best = (u, length)
    return best


def trapezoid(t: float, length: float, speed: float, accel: float) -> tuple[float, float, float]:
    """Arc length, speed and acceleration at ``t`` of a rest-to-rest trapezoidal profile."""
    speed = min(speed, math.sqrt(accel * length))
    t_ramp = speed / accel
    t_cruise = (length - speed * t_ramp) / speed
    if t <= 0.0:
        return 0.0, 0.0, 0.0
    if t < t_ramp:
        return 0.5 * accel * t * t, accel * t, accel
    if t < t_ramp + t_cruise:
        return 0.5 * speed * t_ramp + speed * (t - t_ramp), speed, 0.0
    tau = t - t_ramp - t_cruise
    if tau < t_ramp:
        s = 0.5 * speed * t_ramp + speed * t_cruise + speed * tau - 0.5 * accel * tau * tau
        return s, speed - accel * tau, -accel
    return length, 0.0, 0.0


def fly_fast(
    sim: Simulation,
    ctl: CascadedPD,
    heading: tuple[float, float],
    length: float,
    duration: float,
    hover: float,
    speed: float,
    accel: float,
    steps_per_control: int,
) -> tuple[float, float]:
    """The fast path (flat floats); returns (wall seconds, metres flown)."""
    sim.reset()
    px, py, pz = sim.scene.start
    ux, uy = heading
    dt = steps_per_control * sim.timestep
    updates = round(duration / dt)
    zero = [0.0, 0.0, 0.0]
    began = time.perf_counter()
    for k in range(updates):
        s, v, a = trapezoid(k * dt - hover, length, speed, accel)
        ctrl = ctl.update_flat(
            sim.state_flat(),
            [px + s * ux, py + s * uy, pz],
            [v * ux, v * uy, 0.0],
            0.0,
            [a * ux, a * uy, 0.0] if a else zero,
        )
        sim.set_motors(ctrl)
        status = sim.step(steps_per_control)
        if status.diverged:
            raise SystemExit(f"diverged: {sim.divergence}")
    wall = time.perf_counter() - began
    flown = float(np.linalg.norm(sim.position - sim.scene.start_array))
    return wall, flown


def fly_arrays(sim: Simulation, ctl: CascadedPD, duration: float, steps_per_control: int) -> float:
    """The array API (VehicleState / Reference objects), hovering; returns wall seconds."""
    sim.reset()
    target = Reference.hold(sim.scene.start)
    updates = round(duration / (steps_per_control * sim.timestep))
    began = time.perf_counter()
    for _ in range(updates):
        sim.set_motors(ctl.update(sim.state(), target))
        sim.step(steps_per_control)
    return time.perf_counter() - began


def bare_physics(sim: Simulation, duration: float) -> float:
    """``mj_step`` alone (``nstep`` in C, no Python per step); returns wall seconds."""
    sim.reset()
    steps = round(duration / sim.timestep)
    began = time.perf_counter()
    mujoco.mj_step(sim.model, sim.data, nstep=steps)
    return time.perf_counter() - began


def main() -> None:
    """Parse the options, run the benchmark and print the figures."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--scene", default="forest:0")
    parser.add_argument("--duration", type=float, default=60.0, help="simulated seconds")
    parser.add_argument("--timestep", type=float, default=0.005, help="physics dt [s]")
    parser.add_argument("--control-hz", type=float, default=100.0)
    parser.add_argument("--speed", type=float, default=5.0, help="cruise speed [m/s]")
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()

    where = pin_to_one_core()
    scene = resolve_scene(args.scene)
    sim = Simulation.from_scene(scene, WorldConfig(timestep=args.timestep))
    ctl = CascadedPD(sim.vehicle)
    steps_per_control = max(1, round(1.0 / (args.control_hz * sim.timestep)))
    control_hz = 1.0 / (steps_per_control * sim.timestep)
    hover, accel = 5.0, 2.5
    heading, length = longest_clear_line(scene)
    length = min(length, args.speed * (args.duration - hover))
    fast = [
        fly_fast(
            sim,
            ctl,
            heading,
            length,
            args.duration,
            hover,
            args.speed,
            accel,
            steps_per_control,
        )
        for _ in range(args.repeats)
    ]
    counts = sim.counts()
    arrays = [fly_arrays(sim, ctl, args.duration, steps_per_control) for _ in range(args.repeats)]
    bare = [bare_physics(sim, args.duration) for _ in range(args.repeats)]
    wall = min(w for w, _ in fast)

    print(
        f"scene            {scene.name}: {len(scene.cylinders)} trees, "
        f"{len(scene.spheres)} no-fly zones, {len(scene.moving_spheres)} movers, "
        f"{sim.model.nsensor} sensors"
    )
    print(
        f"settings         physics dt {sim.timestep * 1e3:g} ms ({1 / sim.timestep:g} Hz), "
        f"PD control {control_hz:g} Hz ({steps_per_control} physics steps per update), "
        f"{args.duration:g} s simulated (hover {hover:g} s, then a {length:g} m line at "
        f"{args.speed:g} m/s, then hover),"
        f" best of {args.repeats}, {where}, MuJoCo {mujoco.__version__}"
    )
    print(
        f"flight           flew {fast[0][1]:.1f} m, "
        f"{counts.collision_events} contacts, {int(counts.no_fly_steps.sum())} no-fly steps"
    )
    print(
        f"physics + PD     real-time factor {args.duration / wall:7.1f}x  "
        f"({wall / (args.duration / sim.timestep) * 1e6:.2f} us per physics step, fast path)"
    )
    print(
        f"physics + PD     real-time factor {args.duration / min(arrays):7.1f}x  "
        "(VehicleState / Reference array API, hovering)"
    )
    print(
        f"bare mj_step     real-time factor {args.duration / min(bare):7.1f}x  "
        "(nstep in C, no controller, no per-step checks)"
    )


if __name__ == "__main__":
    main()
