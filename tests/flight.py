"""Helpers for closed-loop tests: small inline scenes and a PD flight loop in MuJoCo."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from apfsa_mj.scene import Cylinder, MovingSphere, Scene, Sphere, validated
from apfsa_mj.sim.monitor import StepStatus
from apfsa_mj.sim.simulation import Simulation
from controllers.cascaded_pd import CascadedPD, Reference

# Physics steps per controller update: 0.005 s physics, 100 Hz control.
STEPS_PER_CONTROL = 2


def open_scene(
    start: Sequence[float] = (0.0, 0.0, 5.0),
    cylinders: Sequence[Cylinder] = (),
    spheres: Sequence[Sphere] = (),
    movers: Sequence[MovingSphere] = (),
) -> Scene:
    """A validated 100 x 100 x 20 m box centred on the origin."""
    return validated(
        Scene(
            bounds=((-50.0, -50.0, 0.0), (50.0, 50.0, 20.0)),
            uav_radius=0.3,
            start=tuple(start),  # type: ignore[arg-type]
            goal=(40.0, 0.0, 5.0),
            cylinders=tuple(cylinders),
            spheres=tuple(spheres),
            moving_spheres=tuple(movers),
            name="test",
        )
    )


@dataclass
class FlightRecord:
    """What a flight did, one row per controller update."""

    t: np.ndarray
    position: np.ndarray
    reference: np.ndarray
    ctrl: np.ndarray
    applied_ctrl: np.ndarray
    status: list[StepStatus]


def fly(
    sim: Simulation,
    reference: Callable[[float], Reference],
    duration: float,
    controller: CascadedPD | None = None,
) -> FlightRecord:
    """Fly the PD controller for ``duration`` seconds from the current state."""
    ctl = controller or CascadedPD(sim.vehicle, period_s=STEPS_PER_CONTROL * sim.timestep)
    rows = round(duration / (STEPS_PER_CONTROL * sim.timestep))
    t, pos, ref, ctrl, applied, status = [], [], [], [], [], []
    for _ in range(rows):
        now = sim.time
        target = reference(now)
        u = ctl.update(sim.state(), target)
        sim.set_motors(u)
        t.append(now)
        pos.append(sim.position)
        ref.append(np.asarray(target.position, dtype=float))
        ctrl.append(u)
        applied.append(sim.motors)
        status.append(sim.step(STEPS_PER_CONTROL))
    return FlightRecord(
        np.array(t), np.array(pos), np.array(ref), np.array(ctrl), np.array(applied), status
    )
