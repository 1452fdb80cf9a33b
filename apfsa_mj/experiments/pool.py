"""Running a bench's tasks: in worker processes or in the caller's, and journalling each row.

Processes
    With more than one worker, tasks go to a pool of ``spawn``-ed processes, each
    running one task at a time (OMPL's seed generator is process-wide, so runs must not
    overlap in one process); each process receives the validated scenes once and keeps
    its planners (:class:`~apfsa_mj.experiments.task.TaskRunner`). With one worker the
    tasks run in the calling process (:func:`run_tasks`).

Stopping
    The ``stop`` callable is polled a few times per second; when it returns True
    nothing more is submitted and the workers are terminated (:func:`terminate`; their
    runs in progress are lost). Ctrl-C in a terminal (or a SIGTERM to the process group)
    reaches the workers too: they ignore it, so that the parent stops in order and
    keeps every finished row. Workers die with their parent, however it ends (a SIGKILL
    included): :func:`die_with_parent`.

Journal
    Every finished row is appended to ``runs.csv`` at once, flushed and ``fsync``-ed
    (:class:`Journal`), so an interrupted or killed bench keeps every finished run.
"""

from __future__ import annotations

import multiprocessing
import os
import signal
import threading
import time
from collections.abc import Callable, Mapping, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from apfsa_mj.experiments.spec import Task
from apfsa_mj.experiments.table import RUN_COLUMNS, csv_text
from apfsa_mj.experiments.task import RunOutput, TaskRunner
from apfsa_mj.scene import Scene

__all__ = ["Journal", "RecordRun", "TasksOutcome", "run_tasks", "terminate"]

RecordRun = Callable[[Task, dict[str, str], dict[str, Any] | None], None]
"""Called with each finished task, its row and its path document (or None)."""

# SIGINT and SIGTERM stop the bench; the workers leave them to the parent.
_STOP_SIGNALS = {signal.SIGINT, signal.SIGTERM}


@dataclass(frozen=True)
class TasksOutcome:
    """What an executor's ``run`` (:class:`~apfsa_mj.experiments.executor.Executor`) did.

    Attributes:
        interrupted: Whether ``should_stop`` ended it before every task finished.
        failure: Why the executor could not go on (a local worker process died), None
            otherwise; the finished rows are recorded.

    """

    interrupted: bool
    failure: str | None = None


class Journal:
    """Append-only writer of finished rows to runs.csv (flushed and fsync-ed per row)."""

    def __init__(self, path: Path) -> None:
        """Open ``path`` for appending (it already holds the header)."""
        self.handle = path.open("a", encoding="utf-8", newline="")

    def append(self, row: Mapping[str, str]) -> None:
        """Append one row and make it durable."""
        self.handle.write(csv_text(RUN_COLUMNS, [row], header=False))
        self.handle.flush()
        os.fsync(self.handle.fileno())

    def close(self) -> None:
        """Close the file."""
        self.handle.close()


def run_tasks(
    scenes: Mapping[str, Scene],
    todo: Sequence[Task],
    workers: int,
    record: RecordRun,
    should_stop: Callable[[], bool],
) -> tuple[bool, str | None]:
    """Run ``todo`` in order (in ``workers`` processes, or here for one), recording each.

    Args:
        scenes: The scenes, by scenario label.
        todo: The tasks.
        workers: Worker processes (at most one per task is started); 1 runs here.
        record: Called with every finished task, in the parent process.
        should_stop: Polled between tasks (and while waiting for the workers).

    Returns:
        ``(interrupted, failure)``: whether ``should_stop`` ended it, and the message
        when a worker process died (None otherwise).

    """
    if workers <= 1 or len(todo) <= 1:
        runner = TaskRunner(scenes)
        for task in todo:
            if should_stop():
                return True, None
            record(task, *runner.run(task))
        return False, None
    return _run_in_processes(scenes, list(todo), workers, record, should_stop)


def _run_in_processes(
    scenes: Mapping[str, Scene],
    todo: list[Task],
    workers: int,
    record: RecordRun,
    should_stop: Callable[[], bool],
) -> tuple[bool, str | None]:
    """Run ``todo`` in worker processes; return ``(interrupted, failure message)``."""
    workers = min(workers, len(todo))
    executor = ProcessPoolExecutor(
        max_workers=workers,
        mp_context=multiprocessing.get_context("spawn"),
        initializer=_init_worker,
        initargs=(dict(scenes), os.getpid(), threading.current_thread() is threading.main_thread()),
    )
    pending = list(reversed(todo))
    order = {t.key: i for i, t in enumerate(todo)}
    inflight: dict[Future[RunOutput], Task] = {}
    window = 2 * workers  # runs queued ahead, so stopping leaves little to cancel
    try:
        while pending or inflight:
            if should_stop():
                terminate(executor)
                return True, None
            while pending and len(inflight) < window:
                task = pending.pop()
                inflight[_submit(executor, task)] = task
            done, _ = wait(inflight, timeout=0.2, return_when=FIRST_COMPLETED)
            for future in sorted(done, key=lambda f: order[inflight[f].key]):
                task = inflight.pop(future)
                try:
                    row, path = future.result()
                except BrokenProcessPool:
                    terminate(executor)
                    if should_stop():
                        return True, None
                    return False, (
                        f"a worker process died while planning {task.scenario} "
                        f"{task.planner} seed {task.seed}; finished runs are kept"
                    )
                record(task, row, path)
    except BaseException:
        terminate(executor)
        raise
    executor.shutdown(wait=True)
    return False, None


def terminate(executor: ProcessPoolExecutor) -> None:
    """Cancel queued runs and end the worker processes now (runs in progress are lost)."""
    kill = getattr(executor, "kill_workers", None)  # Python >= 3.14
    if callable(kill):
        kill()
    else:
        # Before 3.14 the pool exposes its processes only as this attribute.
        processes = dict(getattr(executor, "_processes", None) or {})
        for process in processes.values():
            if process.is_alive():
                process.kill()  # SIGKILL: the workers ignore SIGTERM
        for process in processes.values():
            process.join(timeout=5.0)
    executor.shutdown(wait=False, cancel_futures=True)


_WORKER: list[TaskRunner] = []  # the worker process's runner (set by its initializer)


def _init_worker(
    scenes: Mapping[str, Scene], parent: int | None = None, from_main_thread: bool = False
) -> None:
    """Worker initializer: die with the parent; keep the scenes; leave SIGINT and SIGTERM.

    Ctrl-C in a terminal (or a SIGTERM to the process group) reaches the workers too;
    they ignore it so that the parent can stop in order and keep every finished row. The
    parent ends them with SIGKILL (:func:`terminate`); should the parent die first (a
    SIGKILL leaves it no time to), they end with it (:func:`die_with_parent`).
    """
    if parent is not None:
        die_with_parent(parent, kernel=from_main_thread)
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    # The parent spawned this process with the signals blocked (:func:`_submit`), so
    # none could arrive before they were ignored; a pending one is dropped here.
    signal.pthread_sigmask(signal.SIG_UNBLOCK, _STOP_SIGNALS)
    _WORKER[:] = [TaskRunner(scenes)]


def die_with_parent(parent: int, *, kernel: bool = True, poll_s: float = 0.5) -> None:
    """End this process when the process ``parent`` ends, however it ends.

    On Linux the kernel sends this process SIGKILL when its parent dies
    (``prctl(PR_SET_PDEATHSIG)``; only with ``kernel``, since it acts when the parent's
    *thread* that started this process ends, which must be the parent's main thread).
    Everywhere, a daemon thread also checks every ``poll_s`` seconds that the parent is
    still this process's parent and ends the process when it is not. A parent that is
    already gone ends it at once.
    """
    if kernel and hasattr(os, "getppid"):
        try:
            import ctypes

            libc = ctypes.CDLL(None, use_errno=True)
            pr_set_pdeathsig = 1  # <linux/prctl.h>
            libc.prctl(pr_set_pdeathsig, int(signal.SIGKILL), 0, 0, 0)
        except (OSError, AttributeError):
            pass  # not Linux: the watcher below does it
    if os.getppid() != parent:
        os._exit(1)  # the parent died before the request above was in place

    def watch() -> None:
        while True:
            time.sleep(poll_s)
            if os.getppid() != parent:
                os._exit(1)

    threading.Thread(target=watch, name="apfsa-parent-watch", daemon=True).start()


def _submit(executor: ProcessPoolExecutor, task: Task) -> Future[RunOutput]:
    """Submit ``task`` with SIGINT and SIGTERM blocked in this thread.

    ``submit`` may spawn a worker; a spawned process inherits the signal mask, so a
    Ctrl-C that reaches the process group while the worker is still starting waits
    until its initializer ignores it instead of killing it with a traceback. The
    parent's own signal is delivered as soon as the mask is restored.
    """
    previous = signal.pthread_sigmask(signal.SIG_BLOCK, _STOP_SIGNALS)
    try:
        return executor.submit(_worker_run, task)
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, previous)


def _worker_run(task: Task) -> RunOutput:
    return _WORKER[0].run(task)
