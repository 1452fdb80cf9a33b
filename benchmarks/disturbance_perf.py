"""Real-time factor of the closed loop with and without disturbances, on one core.

``fly(RunSpec.build(scene, "apfsa", flight=FlightConfig(mode="guide")))`` (physics
200 Hz, PD 100 Hz, APF-SA guidance 25 Hz, no rendering, no files) on each scene, first
nominal, then with each disturbance alone and with all of them together. The figure is
simulated flight time over the wall time of the control loop
(``metrics["real_time_factor"]``), the median over the scenes.

Usage::

    python benchmarks/disturbance_perf.py [--scenes forest:0,forest:1,paper-complex]
"""

from __future__ import annotations

import argparse
import dataclasses
import os

import numpy as np

from apfsa_mj.flight.config import FlightConfig
from apfsa_mj.run.fly import fly
from apfsa_mj.run.spec import RunSpec
from apfsa_mj.scenarios import get_scene
from apfsa_mj.scene.disturbances import Disturbances, MotorFault, SensorNoiseConfig, WindConfig

CONDITIONS: dict[str, Disturbances] = {
    "none": Disturbances.none(),
    "wind 3 + gusts 3 m/s": Disturbances(wind=WindConfig(mean=(0.0, 3.0, 0.0), gust=3.0)),
    "noise 5 cm, 0.1 m/s, 0.01 rad": Disturbances(
        noise=SensorNoiseConfig(position=0.05, velocity=0.1, attitude=0.01)
    ),
    "motor 0 at 70 %, payload +20 %": Disturbances(
        motor_faults=(MotorFault(0, 0.7),), payload_mass_error=0.2
    ),
    "all of them": Disturbances(
        wind=WindConfig(mean=(0.0, 3.0, 0.0), gust=3.0),
        noise=SensorNoiseConfig(position=0.05, velocity=0.1, attitude=0.01),
        motor_faults=(MotorFault(0, 0.7),),
        payload_mass_error=0.2,
    ),
}


def pin_to_one_core() -> str:
    """Run on a single CPU; return which one."""
    if hasattr(os, "sched_setaffinity"):
        cpu = min(os.sched_getaffinity(0))
        os.sched_setaffinity(0, {cpu})
        return f"cpu {cpu}"
    return "unpinned"


def main() -> None:
    """Print the figures."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenes", default="forest:0,forest:1,forest:2,paper-complex,demo")
    args = parser.parse_args()
    names = args.scenes.split(",")
    print(f"pinned to {pin_to_one_core()}")
    print(f"{'disturbances':<32} {'reached':>8} {'median RTF':>10}   per scene")
    for label, disturbances in CONDITIONS.items():
        rtfs, reached = [], 0
        for name in names:
            scene = dataclasses.replace(get_scene(name), disturbances=disturbances)
            m = fly(RunSpec.build(scene, "apfsa", flight=FlightConfig(mode="guide"))).metrics
            rtfs.append(m["real_time_factor"])
            reached += bool(m["reached"])
        per_scene = " ".join(f"{r:5.0f}" for r in rtfs)
        print(f"{label:<32} {reached:>4}/{len(names):<3} {float(np.median(rtfs)):9.0f}x   "
              f"{per_scene}")


if __name__ == "__main__":
    main()
