"""What a flight reports: progress while it flies, and its result at the end."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from apfsa_mj.flight.log import FlightLog
from apfsa_mj.planners.base import PlanResult


@dataclass(frozen=True)
class Progress:
    """What a progress callback is told, every few hundred control steps.

    Attributes:
        sim_time: Simulated time [s].
        time_limit: The run's time limit [s].
        distance_to_goal: Straight distance from the UAV to the goal [m].
        speed: UAV speed [m/s].
    """

    sim_time: float
    time_limit: float
    distance_to_goal: float
    speed: float


@dataclass
class FlightResult:
    """The outcome of a flight (:func:`apfsa_mj.run.fly.fly`).

    Attributes:
        metrics: The content of ``metrics.json``.
        log: Everything recorded per control step and guidance tick.
        plan: The planner's offline result (the planned path).
        out_dir: Where the run folder was written (None without one).
        files: Written files by kind (``metrics``, ``trajectory``, ``recording``,
            ``video``, ``plan``, ``scene``); empty without a run folder.
        rotor_power_w: Rotor power per control step [W] (momentum theory), (N,), or
            None when not computed.
        motor_limits: ``(ctrl_min, ctrl_max)`` of the motor commands, (4,) each, or
            None when not known.
    """

    metrics: dict[str, Any]
    log: FlightLog
    plan: PlanResult
    out_dir: Path | None = None
    files: dict[str, Path] = field(default_factory=dict)
    rotor_power_w: np.ndarray | None = None
    motor_limits: tuple[np.ndarray, np.ndarray] | None = None

    @property
    def reached(self) -> bool:
        """Whether the UAV reached the goal."""
        return bool(self.metrics["reached"])
