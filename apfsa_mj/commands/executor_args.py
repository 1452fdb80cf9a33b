"""Command-line flags for where a sweep runs (shared by ``bench`` and ``robustness``).

=========================  ===============================================================
``--executor local|ray``   this machine's worker processes (default), or Ray tasks
``--ray-address ADDRESS``  with ``ray``: ``auto`` joins the running cluster, ``HOST:PORT``
                           a cluster's head; without it a local Ray instance is started
``--ray-retries N``        with ``ray``: runs again a run whose worker died, N times
=========================  ===============================================================

Asking for Ray without it installed, or a Ray flag without ``--executor ray``, is a bad
argument: one line, exit status 2, before anything is built or written.
"""

from __future__ import annotations

import argparse
from collections.abc import Iterator
from contextlib import contextmanager

from apfsa_mj.commands.common import non_negative_int
from apfsa_mj.exceptions import ConfigError
from apfsa_mj.experiments.executor import (
    EXECUTORS,
    Executor,
    ExecutorConfig,
    open_executor,
    require_ray,
)

__all__ = [
    "add_executor_arguments",
    "executor_from_args",
    "executor_note",
    "started_executor",
]

_DEFAULTS = ExecutorConfig()


def add_executor_arguments(parser: argparse.ArgumentParser) -> None:
    """Add ``--executor``, ``--ray-address`` and ``--ray-retries`` to ``parser``."""
    parser.add_argument(
        "--executor",
        choices=EXECUTORS,
        default=_DEFAULTS.kind,
        help="where the runs execute: 'local' worker processes (default) or 'ray' tasks "
        "on a Ray cluster (needs the extra: pip install \"apfsa-mj[ray]\"); the rows are "
        "the same either way",
    )
    parser.add_argument(
        "--ray-address",
        default=None,
        metavar="ADDRESS",
        help="with --executor ray: 'auto' joins the Ray cluster this machine belongs to, "
        "HOST:PORT the cluster whose head listens there (default: start a local Ray "
        "instance with --jobs CPUs, or the cluster RAY_ADDRESS names)",
    )
    parser.add_argument(
        "--ray-retries",
        type=non_negative_int,
        default=None,
        metavar="N",
        help="with --executor ray: submit a run whose worker process died again up to N "
        f"times, then record it as an error row (default {_DEFAULTS.task_retries})",
    )


def executor_from_args(args: argparse.Namespace) -> ExecutorConfig:
    """The :class:`ExecutorConfig` of the flags; Ray is checked to be installed.

    Raises:
        ConfigError: For a Ray flag without ``--executor ray``, or ``--executor ray``
            without Ray installed (the message says how to install it).

    """
    for flag, value in (("--ray-address", args.ray_address), ("--ray-retries", args.ray_retries)):
        if value is not None and args.executor != "ray":
            raise ConfigError(f"{flag} {value}: needs --executor ray")
    if args.ray_retries is not None and args.ray_retries > 100:
        raise ConfigError(f"--ray-retries {args.ray_retries}: must be <= 100")
    if args.executor == "ray":
        require_ray()
    return ExecutorConfig(
        kind=args.executor,
        ray_address=args.ray_address,
        task_retries=_DEFAULTS.task_retries if args.ray_retries is None else args.ray_retries,
    )


def executor_note(kind: str, workers: int, retried: int) -> str:
    """``"ray: 2 workers, 1 retried"`` for a progress or final line ("" for local)."""
    if kind == "local":
        return ""
    plural = "" if workers == 1 else "s"
    again = f", {retried} retried" if retried else ""
    return f"{kind}: {workers} worker{plural}{again}"


@contextmanager
def started_executor(config: ExecutorConfig, jobs: int) -> Iterator[Executor]:
    """The executor of ``config``, started (or joined) for the block and closed after it.

    A sweep starts it before it creates or locks its output folder, so that a cluster
    that cannot be joined costs one line and leaves nothing on disk.

    Raises:
        ConfigError: When the executor cannot start (see
            :func:`~apfsa_mj.experiments.executor.open_executor`).
    """
    executor = open_executor(config, jobs)
    try:
        yield executor
    finally:
        executor.close()
