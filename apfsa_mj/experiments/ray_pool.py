"""Running a sweep's tasks on Ray (``--executor ray``): the rows of the local pool, on a cluster.

Starting and joining
    With no address :class:`RayExecutor` starts a local Ray instance with ``jobs`` CPUs
    (one per CPU of this machine for 0) and stops it when it is closed; ``"auto"`` joins
    the cluster this machine belongs to (``ray start --head`` here, or ``ray start
    --address ...``), ``HOST:PORT`` the cluster whose head listens there; a Ray already
    initialised in this process (a notebook, the tests) is used as it is and left
    running. ``ray.init`` installs a SIGTERM handler of its own that exits at once;
    the caller's SIGINT and SIGTERM handlers are put back right after it, so the driver
    still stops in order (a SIGTERM that arrived during the start is handed to them).

Tasks and seeding
    One Ray task per run, each asking for one CPU. Ray runs the tasks of a worker
    process one after another, never two at once, so OMPL's process-wide seed generator
    is never shared by overlapping runs; and every OMPL plan re-seeds that generator from
    the run's seed before it builds anything
    (:mod:`apfsa_mj.planners.ompl_planners`), so what a worker ran before does not
    matter. Every other random stream comes from the task's seed too: seeding is per
    task, never per worker, as in the local pool. At most ``2 x workers`` tasks are in
    flight, so a sweep of tens of thousands of runs is not submitted at once and
    stopping leaves little to cancel; the worker count follows the cluster as it grows
    or shrinks (read again every few seconds) and is capped by ``jobs`` when given.

Scenes by value
    The sweep's scenes are put into Ray's object store once (``ray.put``). Every task
    carries a reference to them inside a list, which Ray passes on unresolved, so a
    worker fetches and deserialises the scenes once (from whichever node holds them: no
    shared file system) and keeps them, with its planners, in a
    :class:`~apfsa_mj.experiments.task.TaskRunner` for the sweep's later tasks; a scene
    of 40,000 trees is neither serialised per task nor rebuilt per task.

Rows on the driver
    Results come back to the driver, which records each at once (the caller's journal
    appends it to ``runs.csv``, flushed and ``fsync``-ed), so killing the driver keeps
    every finished row and the next sweep into the folder resumes. A driver that dies
    takes its Ray tasks with it (Ray ends a job's workers with its driver).

Dead workers
    A task whose worker process died (killed, out of memory, its node lost) is
    submitted again, up to ``retries`` times; after that its row is an error row naming
    the reason, which the next sweep into the folder retries like every error row.
    Other tasks are not affected. An exception outside the run's own guard (the worker
    cannot import apfsa-mj, say) becomes an error row at once.

Stopping
    ``should_stop`` is polled every 0.2 s; when it returns True nothing more is
    submitted, the tasks in flight are cancelled (``ray.cancel(force=True)`` ends their
    worker processes; their runs are lost) and the call returns.
"""

from __future__ import annotations

import contextlib
import logging
import os
import signal
import socket
import threading
import time
from collections import deque
from collections.abc import Callable, Mapping, Sequence
from typing import Any

from apfsa_mj.exceptions import ConfigError
from apfsa_mj.experiments.pool import RecordRun, TasksOutcome
from apfsa_mj.experiments.spec import RunKey, Task
from apfsa_mj.experiments.task import RunOutput, TaskRunner, error_row
from apfsa_mj.scene import Scene

__all__ = ["RayExecutor", "run_bench_task"]

_POLL_S = 0.2  # how often the driver looks at stop requests and finished tasks [s]
_WORKERS_REFRESH_S = 5.0  # how often the cluster's CPU count is read again [s]
_STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)
_REASON_CHARS = 300  # the longest piece of a Ray error message kept in a row's reason
_CONNECT_S = 5.0  # how long a cluster's address may take to accept a connection [s]
# Ray's errors for a task whose worker process or node went away.
_WORKER_DEATHS = frozenset(
    {"WorkerCrashedError", "OutOfMemoryError", "NodeDiedError", "LocalRayletDiedError"}
)


class RayExecutor:
    """Runs tasks as Ray tasks and records each finished one on the driver."""

    def __init__(self, address: str | None, jobs: int, retries: int) -> None:
        """Start a local Ray instance (``address`` None) or join the cluster at ``address``.

        Args:
            address: None, ``"auto"`` or ``HOST:PORT`` (see the module docstring).
            jobs: At most this many tasks at once, 0 for one per CPU of the cluster; the
                CPUs of a local instance started here (0: one per CPU of this machine).
            retries: Times a task whose worker died is submitted again, >= 0.

        Raises:
            ConfigError: When Ray cannot start or the cluster cannot be joined.

        """
        import ray

        self._ray = ray
        self._jobs = jobs
        self._retries = retries
        self._owned = False
        self._stopped_during_start = False
        if not ray.is_initialized():
            self._start(address)
            self._owned = True
        self._address: str | None = _gcs_address(ray)
        self._cpus = 0
        self._cpus_read = -float("inf")
        self._retried = 0
        self._remote = ray.remote(run_bench_task).options(
            num_cpus=1, max_retries=0, retry_exceptions=False
        )

    def _start(self, address: str | None) -> None:
        """``ray.init``, keeping this process's SIGINT and SIGTERM handlers."""
        ray = self._ray
        main = threading.current_thread() is threading.main_thread()
        previous = {s: signal.getsignal(s) for s in _STOP_SIGNALS} if main else {}
        options: dict[str, Any] = {
            "log_to_driver": False,  # workers print nothing; their logs stay in Ray's folder
            "logging_level": logging.WARNING,
        }
        if address is None:
            cpus = self._jobs if self._jobs > 0 else max(1, os.cpu_count() or 1)
            options.update(num_cpus=cpus, include_dashboard=False)
        else:
            _check_reachable(address)
            options["address"] = address
        try:
            ray.init(**options)
        except SystemExit:
            # Ray's own SIGTERM handler, installed at the start of ``ray.init``.
            self._stopped_during_start = True
            if ray.is_initialized():
                ray.shutdown()
        except Exception as err:  # Ray raises ConnectionError, RuntimeError, ValueError
            where = "start a local Ray instance" if address is None else (
                f"join the Ray cluster at {address}"
            )
            message = " ".join(str(err).split())[:_REASON_CHARS]
            raise ConfigError(f"--executor ray: cannot {where}: {message}") from None
        finally:
            for sig, handler in previous.items():
                signal.signal(sig, handler if handler is not None else signal.SIG_DFL)
        if self._stopped_during_start:
            signal.raise_signal(signal.SIGTERM)  # now to the caller's handler

    @property
    def kind(self) -> str:
        """``"ray"``."""
        return "ray"

    @property
    def address(self) -> str | None:
        """The Ray cluster's (GCS) address."""
        return self._address

    @property
    def retried(self) -> int:
        """Runs of the current (or last) :meth:`run` submitted again after their worker died."""
        return self._retried

    @property
    def workers(self) -> int:
        """The cluster's CPUs (one task each), capped by ``jobs``; read every few seconds."""
        if self._stopped_during_start:
            return 0
        now = time.monotonic()
        if now - self._cpus_read >= _WORKERS_REFRESH_S:
            self._cpus = int(self._ray.cluster_resources().get("CPU", 0))
            self._cpus_read = now
        return min(self._cpus, self._jobs) if self._jobs > 0 else self._cpus

    def run(
        self,
        scenes: Mapping[str, Scene],
        todo: Sequence[Task],
        record: RecordRun,
        should_stop: Callable[[], bool],
    ) -> TasksOutcome:
        """Run ``todo`` as Ray tasks (see the module docstring); record each on arrival."""
        if self._stopped_during_start:
            return TasksOutcome(interrupted=True)
        if not todo:
            return TasksOutcome(interrupted=False)
        ray = self._ray
        from ray.exceptions import RayError, RayTaskError, RuntimeEnvSetupError

        order = {t.key: i for i, t in enumerate(todo)}
        pending = deque(todo)
        tries: dict[RunKey, int] = {}
        inflight: dict[Any, Task] = {}
        self._retried = 0
        try:
            try:
                carried = [ray.put(dict(scenes))]  # once per sweep; a list keeps it unresolved
            except Exception as err:
                return self._lost(err, inflight, should_stop)
            while pending or inflight:
                if should_stop():
                    self._cancel(inflight)
                    return TasksOutcome(interrupted=True)
                try:
                    window = 2 * max(1, self.workers)
                    while pending and len(inflight) < window:
                        task = pending.popleft()
                        inflight[self._remote.remote(carried, task)] = task
                    finished = self._finished(inflight, order)
                except Exception as err:
                    return self._lost(err, inflight, should_stop)
                for ref in finished:
                    task = inflight.pop(ref)
                    path: dict[str, Any] | None = None
                    try:
                        row, path = ray.get(ref)
                    except (RayTaskError, RuntimeEnvSetupError) as err:
                        if should_stop():
                            continue  # a run cut by the stop: lost, as in the local pool
                        row = error_row(task, scenes[task.scenario], _task_error(err))
                    except RayError as err:
                        if should_stop():
                            continue
                        tries[task.key] = tries.get(task.key, 0) + 1
                        if tries[task.key] <= self._retries:
                            pending.appendleft(task)
                            self._retried += 1
                            continue
                        row = error_row(
                            task, scenes[task.scenario], _worker_died(err, tries[task.key])
                        )
                    record(task, row, path)
        except BaseException:
            self._cancel(inflight)
            raise
        return TasksOutcome(interrupted=False)

    def _finished(self, inflight: Mapping[Any, Task], order: Mapping[RunKey, int]) -> list[Any]:
        """The tasks in flight that finished within the poll interval, in task order."""
        refs = list(inflight)
        if not refs:
            return []
        ready, rest = self._ray.wait(refs, num_returns=1, timeout=_POLL_S)
        if ready and rest:
            more, _ = self._ray.wait(rest, num_returns=len(rest), timeout=0)
            ready += more
        return sorted(ready, key=lambda ref: order[inflight[ref].key])

    def _lost(
        self, err: Exception, inflight: Mapping[Any, Task], should_stop: Callable[[], bool]
    ) -> TasksOutcome:
        """The outcome when Ray itself failed (its processes ended, the cluster lost).

        A SIGTERM to the whole process group (a shell job, a batch system) also ends
        the processes of a local Ray instance; after a stop request that is just the
        stop.
        """
        self._cancel(inflight)
        if should_stop():
            return TasksOutcome(interrupted=True)
        return TasksOutcome(
            interrupted=False,
            failure=f"the Ray cluster failed ({type(err).__name__}: {_first_line(err)}); "
            "finished runs are kept",
        )

    def _cancel(self, inflight: Mapping[Any, Task]) -> None:
        """Cancel the tasks in flight (their worker processes are ended)."""
        for ref in inflight:
            # A task may have finished meanwhile, or its worker be gone already.
            with contextlib.suppress(Exception):
                self._ray.cancel(ref, force=True)

    def close(self) -> None:
        """Stop the local Ray instance started here, or leave the cluster joined here."""
        if self._owned and self._ray.is_initialized():
            self._ray.shutdown()
        self._owned = False


def _check_reachable(address: str) -> None:
    """Check that something listens at a ``HOST:PORT`` (or ``ray://HOST:PORT``) address.

    ``ray.init`` retries an address where nothing listens for minutes, deaf to signals;
    a plain TCP connection says at once. ``"auto"`` is left to Ray (it fails fast).

    Raises:
        ConfigError: For an address that is not ``HOST:PORT``, or one where nothing
            listens.

    """
    if address == "auto":
        return
    target = address.removeprefix("ray://")
    host, colon, port = target.rpartition(":")
    if not colon or not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise ConfigError(f"--ray-address {address}: expected HOST:PORT or auto")
    try:
        with socket.create_connection((host.strip("[]"), int(port)), timeout=_CONNECT_S):
            pass
    except OSError as err:
        why = err.strerror or type(err).__name__
        raise ConfigError(
            f"--ray-address {address}: no Ray cluster answers there ({why})"
        ) from None


def _gcs_address(ray: Any) -> str | None:
    """The address of the Ray cluster this process is connected to (None if unknown)."""
    if not ray.is_initialized():
        return None
    try:
        return str(ray.get_runtime_context().gcs_address)
    except Exception:  # an older or a client connection without it
        return None


def _first_line(err: BaseException) -> str:
    """The first non-empty line of ``err``'s message, at most :data:`_REASON_CHARS` long."""
    for line in str(err).splitlines():
        if line.strip():
            return line.strip()[:_REASON_CHARS]
    return ""


def _task_error(err: BaseException) -> str:
    """The error-row message of a task that raised outside the run's own guard."""
    cause = getattr(err, "cause", None)
    shown = cause if isinstance(cause, BaseException) else err
    return f"{type(shown).__name__} on the Ray worker: {_first_line(shown)}"


def _worker_died(err: BaseException, tries: int) -> str:
    """The error-row message of a task that Ray could not run on any of its tries."""
    times = "once" if tries == 1 else f"on all {tries} tries"
    name = type(err).__name__
    if name in _WORKER_DEATHS:
        return (
            f"{name}: the Ray worker process died {times} (killed, out of memory or its "
            f"node lost): {_first_line(err)}"
        )
    return f"{name}: Ray could not run it ({times}): {_first_line(err)}"


# A worker process's runner: the current sweep's scenes, by object reference.
_RUNNER: dict[str, TaskRunner] = {}


def run_bench_task(carried: list[Any], task: Task) -> RunOutput:
    """The Ray task of one run: plan (and fly) ``task`` on the sweep's scenes.

    ``carried`` holds the object reference of the sweep's scenes, fetched on the
    worker's first task of the sweep and kept with its planners for the next ones
    (Ray names the worker process ``ray::run_bench_task`` while it runs one).
    """
    import ray

    ref = carried[0]
    key = ref.hex()
    runner = _RUNNER.get(key)
    if runner is None:
        _RUNNER.clear()  # a new sweep: drop the previous one's scenes and planners
        runner = TaskRunner(ray.get(ref))
        _RUNNER[key] = runner
    return runner.run(task)
