"""``AsyncVectorEnv`` of the forest environment with each worker kept on its own core.

Gymnasium's :class:`~gymnasium.vector.AsyncVectorEnv` runs each environment in a worker
process that sleeps on a pipe between steps. Woken for every step, a worker left to the
scheduler may resume on another core than its last step's, with cold caches: on this
project's 2-core machine one environment step of forest:0 cost 0.44-0.48 ms of CPU in
such a worker against 0.28 ms in one process. :func:`make_vector_env` pins worker ``k``
to the ``k``-th core the calling process may use (round robin), which keeps its caches
warm; the environments and their episodes are the same as without pinning (tested).
On a system without ``os.sched_setaffinity`` the workers are not pinned.
"""

from __future__ import annotations

import functools
import multiprocessing
import os
from typing import Any

import gymnasium

from apfsa_mj.envs.forest_nav import ENV_ID
from apfsa_mj.exceptions import ConfigError

__all__ = ["make_vector_env", "worker_cores"]


def worker_cores(num_envs: int) -> list[int | None]:
    """The core each of ``num_envs`` workers is pinned to (None: no pinning here)."""
    if not hasattr(os, "sched_setaffinity"):
        return [None] * num_envs
    cores = sorted(os.sched_getaffinity(0))
    return [cores[k % len(cores)] for k in range(num_envs)]


def _pinned_env(core: int | None, kwargs: dict[str, Any]) -> gymnasium.Env[Any, Any]:
    """In a worker: pin it to ``core``; then build the environment.

    ``AsyncVectorEnv`` also calls the first maker in the calling process (to read the
    spaces): that process is not pinned.
    """
    if core is not None and multiprocessing.parent_process() is not None:
        os.sched_setaffinity(0, {core})
    return gymnasium.make(ENV_ID, **kwargs)


def make_vector_env(
    num_envs: int, *, pin_workers: bool = True, **env_kwargs: Any
) -> gymnasium.vector.AsyncVectorEnv:
    """An ``AsyncVectorEnv`` of ``num_envs`` forest environments, one worker per core.

    Args:
        num_envs: Number of environments (>= 1), each in its own worker process.
        pin_workers: Pin worker ``k`` to the ``k``-th usable core (see the module
            docstring); False leaves them to the scheduler.
        **env_kwargs: The environment's arguments (``scene=...``, ``config=...``, as for
            ``gymnasium.make("apfsa_mj/ForestNav-v0", ...)``). For training,
            ``config={"step_info": "lean"}`` also shortens what each step sends back.

    Raises:
        ConfigError: For ``num_envs`` below 1.
    """
    if not isinstance(num_envs, int) or isinstance(num_envs, bool) or num_envs < 1:
        raise ConfigError(f"num_envs: {num_envs!r} must be an integer >= 1")
    cores = worker_cores(num_envs) if pin_workers else [None] * num_envs
    makers = [functools.partial(_pinned_env, core, dict(env_kwargs)) for core in cores]
    return gymnasium.vector.AsyncVectorEnv(makers)
