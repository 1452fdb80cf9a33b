"""Where a sweep's runs are executed: the one seam between the sweeps and their workers.

The bench and the robustness sweep hand their tasks to an :class:`Executor`, which runs
each :class:`~apfsa_mj.experiments.spec.Task` with a
:class:`~apfsa_mj.experiments.task.TaskRunner` somewhere and calls ``record`` on the
driver (this process) with every finished row, at once, so the journal of ``runs.csv``
keeps every finished run whichever executor ran it. Two are built in
(:data:`EXECUTORS`):

``local``
    :class:`LocalExecutor`: the worker processes of this machine
    (:mod:`apfsa_mj.experiments.pool`); the default, and exactly what the sweeps did
    before there was a choice.
``ray``
    :class:`~apfsa_mj.experiments.ray_pool.RayExecutor`: one Ray task per run, on a
    local Ray instance or a Ray cluster (the optional extra ``apfsa-mj[ray]``).

Same task, same row
    A task is the complete description of a run (scene label, planner, seed,
    overrides, flight mode) and the scenes travel with it by value, so its row does not
    depend on the executor nor on which worker ran it; only the wall-clock columns
    (:data:`~apfsa_mj.experiments.table.WALL_CLOCK_COLUMNS`) and the paths of runs
    that ended on a wall-clock budget (``reproducible`` 0) can differ, as between two
    local runs. Seeding is per task: every planner is seeded from the task's seed
    (OMPL's process-wide generator included, re-seeded by every plan), never per worker.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Protocol

from apfsa_mj.config import require
from apfsa_mj.exceptions import ConfigError
from apfsa_mj.experiments.pool import RecordRun, TasksOutcome, run_tasks
from apfsa_mj.experiments.spec import Task
from apfsa_mj.scene import Scene

__all__ = [
    "EXECUTORS",
    "RAY_INSTALL",
    "Executor",
    "ExecutorConfig",
    "LocalExecutor",
    "TasksOutcome",
    "open_executor",
    "require_ray",
]

EXECUTORS = ("local", "ray")
RAY_INSTALL = 'pip install "apfsa-mj[ray]"'
"""How to install the Ray executor's dependency (the optional extra)."""


@dataclass(frozen=True)
class ExecutorConfig:
    """Where a sweep's runs are executed.

    Attributes:
        kind: One of :data:`EXECUTORS`: ``"local"`` (worker processes of this machine)
            or ``"ray"`` (Ray tasks).
        ray_address: With ``"ray"``: None starts a local Ray instance for the sweep
            (with ``jobs`` CPUs, one per CPU of this machine for 0) and stops it at the
            end; ``"auto"`` joins the Ray cluster this machine belongs to (``ray start``);
            ``HOST:PORT`` joins the cluster whose head listens there. Ray's own
            ``RAY_ADDRESS`` environment variable applies when this is None or
            ``"auto"``.
        task_retries: With ``"ray"``: how many times a run whose worker process died
            (killed, out of memory, its node lost) is submitted again before its row
            becomes an error row naming the reason, >= 0.

    """

    kind: str = "local"
    ray_address: str | None = None
    task_retries: int = 2

    def __post_init__(self) -> None:
        """Check the kind, the address and the retries."""
        require(
            self.kind in EXECUTORS,
            f"executor {self.kind!r} must be one of {', '.join(EXECUTORS)}",
        )
        require(
            self.ray_address is None or self.kind == "ray",
            f"a Ray address ({self.ray_address}) needs the ray executor",
        )
        require(
            self.ray_address is None or bool(self.ray_address.strip()),
            "the Ray address is empty (give HOST:PORT or auto)",
        )
        require(self.task_retries >= 0, f"task retries {self.task_retries} must be >= 0")
        require(self.task_retries <= 100, f"task retries {self.task_retries} must be <= 100")


class Executor(Protocol):
    """Runs tasks and records each finished one on the driver (this process)."""

    @property
    def kind(self) -> str:
        """One of :data:`EXECUTORS`."""
        ...

    @property
    def workers(self) -> int:
        """Worker processes the tasks run on now (Ray: the cluster's CPUs, capped by jobs)."""
        ...

    @property
    def address(self) -> str | None:
        """Where the workers are (the Ray cluster's address), None for this machine."""
        ...

    @property
    def retried(self) -> int:
        """Runs of the current (or last) :meth:`run` submitted again after their worker died."""
        ...

    def run(
        self,
        scenes: Mapping[str, Scene],
        todo: Sequence[Task],
        record: RecordRun,
        should_stop: Callable[[], bool],
    ) -> TasksOutcome:
        """Run ``todo``, calling ``record`` here with each finished task as it finishes.

        Args:
            scenes: The scenes, by scenario label (sent to the workers by value).
            todo: The tasks, in order (started in this order; they may finish in
                another).
            record: Called in this process with every finished task, its row and its
                path document.
            should_stop: Polled a few times per second; True cancels the tasks not
                finished (their runs are lost) and returns ``interrupted``.

        """
        ...

    def close(self) -> None:
        """Release the workers (a Ray instance the executor started is stopped)."""
        ...


class LocalExecutor:
    """The worker processes of this machine (:func:`apfsa_mj.experiments.pool.run_tasks`)."""

    def __init__(self, workers: int) -> None:
        """Run on ``workers`` processes (1: in this process)."""
        self._workers = max(1, workers)

    @property
    def kind(self) -> str:
        """``"local"``."""
        return "local"

    @property
    def workers(self) -> int:
        """Worker processes."""
        return self._workers

    @property
    def address(self) -> str | None:
        """None: this machine."""
        return None

    @property
    def retried(self) -> int:
        """0: a dead local worker process ends the run (``TasksOutcome.failure``)."""
        return 0

    def run(
        self,
        scenes: Mapping[str, Scene],
        todo: Sequence[Task],
        record: RecordRun,
        should_stop: Callable[[], bool],
    ) -> TasksOutcome:
        """Run ``todo`` in the worker processes (:func:`~apfsa_mj.experiments.pool.run_tasks`)."""
        interrupted, failure = run_tasks(scenes, todo, self._workers, record, should_stop)
        return TasksOutcome(interrupted=interrupted, failure=failure)

    def close(self) -> None:
        """Nothing to release: the pool of a run ends with the run."""


def require_ray() -> None:
    """Check that Ray can be imported.

    Raises:
        ConfigError: When it cannot, with the command that installs it.

    """
    try:
        import ray  # noqa: F401
    except ImportError:
        raise ConfigError(
            f"--executor ray needs Ray, which is not installed: {RAY_INSTALL}"
        ) from None


def open_executor(config: ExecutorConfig, jobs: int) -> Executor:
    """Start (or join) the workers of ``config``.

    Args:
        config: Which executor, and for Ray where.
        jobs: The sweep's ``jobs``: worker processes (0: one per CPU of this machine);
            for Ray the most tasks run at once (0: one per CPU of the cluster) and the
            CPUs of a local instance it starts (0: one per CPU of this machine).

    Raises:
        ConfigError: For ``"ray"`` without Ray installed, or a cluster that cannot be
            joined.

    """
    if config.kind == "local":
        return LocalExecutor(jobs if jobs > 0 else max(1, os.cpu_count() or 1))
    require_ray()
    from apfsa_mj.experiments.ray_pool import RayExecutor

    return RayExecutor(config.ray_address, jobs, config.task_retries)
