"""``AsyncVectorEnv`` of the forest environment: workers on their own cores, waits that spin.

Gymnasium's :class:`~gymnasium.vector.AsyncVectorEnv` runs each environment in a worker
process and exchanges one message per step over a pipe in each direction; between two
messages each side sleeps in a blocking read. On a virtual machine like this project's
2-core one, a core whose only process sleeps goes idle, and waking it costs more than
the message: a pipe round trip between two processes took 127 us blocking against 25 us
with the reader polling, and 555 us when the echoing side had been idle for 0.3 ms
(``benchmarks/env_perf.py`` part 3 measures it). Worse, the woken worker runs slow: the
same environment step (forest:0, 25 Hz) took a median 534 us of CPU in a worker of an
``AsyncVectorEnv`` of one against 203 us in one process, and 264 us when the worker
polled instead of sleeping.

:func:`make_vector_env` therefore builds a :class:`SpinningAsyncVectorEnv`:

* worker ``k`` keeps to the ``k``-th core the calling process may use (round robin);
* every wait for a message, in the workers and in the calling process, first *spins* for
  up to ``spin_s`` seconds: it polls the pipe and yields the core
  (``os.sched_yield``) between polls, so a process that has work on the same core runs
  at once and the core never idles; only then does it block. A wait that spins too
  long (the caller training between steps) costs ``spin_s`` of polling and then sleeps
  as before, so an idle vector environment does not burn its cores.

The environments, their episodes and the protocol are Gymnasium's own (the worker is
Gymnasium's, reading through a :class:`SpinWaitConnection`); only the waiting differs.
On a system without ``os.sched_setaffinity`` the workers are not pinned.

Lock step still leaves the calling process without a core of its own: it shares one
with a worker while the workers step. ``make_vector_env(n, in_caller=k)`` builds a
:class:`CallerVectorEnv` instead: the first ``k`` environments are stepped in the
calling process (a ``SyncVectorEnv``) while the other ``n - k`` step in workers (a
:class:`SpinningAsyncVectorEnv`, pinned to the cores after the first), so that on a
2-core machine ``make_vector_env(2, in_caller=1)`` has one process per core and one
message pair per step. Its batches, seeds, autoreset and infos are those of a vector
environment of all ``n`` (tested against ``SyncVectorEnv``).

On x86, by default (``exchange="auto"``, or ``"shared_memory"``), with or without
``in_caller``, the workers are a :class:`~apfsa_mj.envs.shared_step.SharedStepVectorEnv`:
a step's action and result pass through shared memory, without a system call, and
everything else through the pipes as before. ``exchange="pipes"`` keeps every message
in the pipes (:class:`SpinningAsyncVectorEnv`).
"""

from __future__ import annotations

import functools
import multiprocessing
import os
from collections.abc import Callable, Sequence
from multiprocessing.connection import Connection
from typing import Any, cast

import gymnasium
import numpy as np
from gymnasium.vector.async_vector_env import _async_worker
from gymnasium.vector.utils import batch_space, iterate

from apfsa_mj.envs.batching import batched, merged_infos
from apfsa_mj.envs.forest_nav import ENV_ID
from apfsa_mj.envs.shared_step import (
    SharedStepVectorEnv,
    require_shared_steps,
    shared_steps_supported,
)
from apfsa_mj.envs.spin import DEFAULT_SPIN_S, SpinWaitConnection, check_spin_s
from apfsa_mj.exceptions import ConfigError

__all__ = [
    "DEFAULT_SPIN_S",
    "EXCHANGES",
    "CallerVectorEnv",
    "SpinWaitConnection",
    "SpinningAsyncVectorEnv",
    "make_vector_env",
    "merged_infos",
    "worker_cores",
]


EXCHANGES = ("auto", "pipes", "shared_memory")


def _spinning_worker(index: int, env_fn: Callable[[], Any], pipe: Connection, *rest: Any,
                     spin_s: float) -> None:
    """Gymnasium's worker, reading its commands through a :class:`SpinWaitConnection`."""
    _async_worker(index, env_fn, SpinWaitConnection(pipe, spin_s), *rest)  # type: ignore[arg-type]


class SpinningAsyncVectorEnv(gymnasium.vector.AsyncVectorEnv):
    """Gymnasium's ``AsyncVectorEnv`` whose waits, on both sides of each pipe, spin first.

    Args:
        env_fns: Makers of the environments, one per worker process.
        spin_s: Longest time a wait polls before it blocks [s] (see the module
            docstring); 0 is Gymnasium's blocking ``AsyncVectorEnv``.
        **kwargs: ``AsyncVectorEnv``'s other arguments (not ``worker``).

    Raises:
        ConfigError: For a negative or non-finite ``spin_s``, or a ``worker`` argument.
    """

    def __init__(
        self, env_fns: Sequence[Callable[[], gymnasium.Env[Any, Any]]],
        spin_s: float = DEFAULT_SPIN_S, **kwargs: Any,
    ) -> None:
        spin_s = check_spin_s(spin_s)
        if "worker" in kwargs:
            raise ConfigError("SpinningAsyncVectorEnv brings its own worker")
        self.spin_s = spin_s
        super().__init__(
            env_fns, worker=functools.partial(_spinning_worker, spin_s=spin_s), **kwargs
        )
        # Gymnasium reads and writes its pipes through these (a Connection's interface).
        self.parent_pipes = [
            cast(Connection, SpinWaitConnection(pipe, spin_s)) for pipe in self.parent_pipes
        ]


class CallerVectorEnv(gymnasium.vector.VectorEnv):
    """A vector environment whose first environments step in the calling process.

    The other environments step meanwhile in a :class:`SpinningAsyncVectorEnv`'s
    workers: :meth:`step` sends them their actions, steps the caller's own, then
    collects the workers' results. Batches, seeds (``reset(seed=s)`` gives environment
    ``i`` the seed ``s + i``), autoreset (Gymnasium's default, the next step) and infos
    are those of one vector environment of all of them.

    Args:
        in_caller: The environments stepped in this process (a ``SyncVectorEnv``), >= 1.
        in_workers: The workers' vector environment, >= 1 environment.

    Raises:
        ConfigError: When the two have different spaces.
    """

    def __init__(
        self,
        in_caller: gymnasium.vector.SyncVectorEnv,
        in_workers: gymnasium.vector.AsyncVectorEnv,
    ) -> None:
        super().__init__()
        if (
            in_caller.single_observation_space != in_workers.single_observation_space
            or in_caller.single_action_space != in_workers.single_action_space
        ):
            in_caller.close()
            in_workers.close()
            raise ConfigError("in_caller and in_workers must have the same spaces")
        self.in_caller = in_caller
        self.in_workers = in_workers
        self.num_envs = in_caller.num_envs + in_workers.num_envs
        self.metadata = dict(in_caller.metadata)
        self.render_mode = in_caller.render_mode
        self.single_observation_space = in_caller.single_observation_space
        self.single_action_space = in_caller.single_action_space
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)

    def _merged(self, mine: Any, theirs: Any) -> Any:
        """The two observation batches as one (a new array, or tree of arrays)."""
        if isinstance(mine, np.ndarray):  # a Box's batches: one concatenation
            return np.concatenate([mine, theirs])
        items = [*iterate(self.in_caller.observation_space, mine),
                 *iterate(self.in_workers.observation_space, theirs)]
        return batched(self.single_observation_space, items)

    def _parts(self, actions: Any) -> tuple[Any, Any]:
        """The caller's and the workers' actions out of the batch ``actions``."""
        split = self.in_caller.num_envs
        if isinstance(self.single_action_space, gymnasium.spaces.Box):
            batch = np.asarray(actions, dtype=self.single_action_space.dtype)
            if batch.shape != self.action_space.shape:  # refused before any env steps
                raise ConfigError(
                    f"actions: expected shape {self.action_space.shape}, got {batch.shape}"
                )
            return batch[:split], batch[split:]
        items = list(iterate(self.action_space, actions))
        return (batched(self.single_action_space, items[:split]),
                batched(self.single_action_space, items[split:]))

    def _infos(self, mine: dict[str, Any], theirs: dict[str, Any]) -> dict[str, Any]:
        return merged_infos(mine, self.in_caller.num_envs, theirs, self.in_workers.num_envs)

    def reset(
        self, *, seed: int | list[int | None] | None = None,
        options: dict[str, Any] | None = None,
    ) -> tuple[Any, dict[str, Any]]:
        """Reset every environment (``seed``: one for all, ``s + i`` for environment ``i``)."""
        if seed is None:
            seeds: list[int | None] = [None] * self.num_envs
        elif isinstance(seed, int | np.integer):
            seeds = [int(seed) + i for i in range(self.num_envs)]
        else:
            seeds = list(seed)
            if len(seeds) != self.num_envs:
                raise ConfigError(f"seed: {len(seeds)} seeds for {self.num_envs} environments")
        split = self.in_caller.num_envs
        self.in_workers.reset_async(seed=seeds[split:], options=options)
        mine, my_infos = self.in_caller.reset(seed=seeds[:split], options=options)
        theirs, their_infos = self.in_workers.reset_wait()
        return self._merged(mine, theirs), self._infos(my_infos, their_infos)

    def step(self, actions: Any) -> tuple[Any, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        """Step every environment: the workers' while the caller's own steps."""
        my_actions, their_actions = self._parts(actions)
        self.in_workers.step_async(their_actions)
        try:
            mine = self.in_caller.step(my_actions)
        finally:  # collect the workers' step even when the caller's raised
            theirs = self.in_workers.step_wait()
        return (
            self._merged(mine[0], theirs[0]),
            np.concatenate([mine[1], theirs[1]]),
            np.concatenate([mine[2], theirs[2]]),
            np.concatenate([mine[3], theirs[3]]),
            self._infos(mine[4], theirs[4]),
        )

    def render(self) -> tuple[Any, ...] | None:
        """Every environment's render, the caller's first."""
        mine = self.in_caller.render()
        theirs = self.in_workers.render()
        if mine is None or theirs is None:
            return None
        return (*mine, *theirs)

    def close_extras(self, **kwargs: Any) -> None:
        """Close both parts (the workers' processes too)."""
        self.in_caller.close()
        self.in_workers.close(**kwargs)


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
    num_envs: int,
    *,
    pin_workers: bool = True,
    spin_s: float = DEFAULT_SPIN_S,
    in_caller: int = 0,
    exchange: str = "auto",
    **env_kwargs: Any,
) -> gymnasium.vector.AsyncVectorEnv | CallerVectorEnv:
    """An ``AsyncVectorEnv`` of ``num_envs`` forest environments, one worker per core.

    Args:
        num_envs: Number of environments (>= 1), each in its own worker process.
        pin_workers: Pin worker ``k`` to the ``k``-th usable core (see the module
            docstring); False leaves them to the scheduler.
        spin_s: Longest time each wait for a message polls before it blocks [s]
            (:class:`SpinningAsyncVectorEnv`); 0 waits as Gymnasium's own.
        in_caller: How many environments step in the calling process, while the
            others step in workers (:class:`CallerVectorEnv`; the workers then keep to
            the cores after the first); 0, the default, steps all in workers. On a
            2-core machine, ``make_vector_env(2, in_caller=1)`` is one process per core.
        exchange: How a lock step reaches the workers: ``"pipes"`` (Gymnasium's
            messages, through :class:`SpinningAsyncVectorEnv`), ``"shared_memory"``
            (the steps' actions and results through shared memory, everything else
            through the pipes: :class:`~apfsa_mj.envs.shared_step.SharedStepVectorEnv`;
            x86 only), or ``"auto"`` (the default: shared memory on x86, else pipes).
        **env_kwargs: The environment's arguments (``scene=...``, ``config=...``, as for
            ``gymnasium.make("apfsa_mj/ForestNav-v0", ...)``). For training,
            ``config={"step_info": "lean"}`` also shortens what each step sends back.

    Raises:
        ConfigError: For ``num_envs`` below 1, a bad ``spin_s``, an ``in_caller``
            that leaves no environment to the workers, or an unknown ``exchange`` (or
            ``"shared_memory"`` on a processor that is not x86).
    """
    if not isinstance(num_envs, int) or isinstance(num_envs, bool) or num_envs < 1:
        raise ConfigError(f"num_envs: {num_envs!r} must be an integer >= 1")
    spin_s = check_spin_s(spin_s)
    if (
        not isinstance(in_caller, int) or isinstance(in_caller, bool)
        or not 0 <= in_caller < num_envs
    ):
        raise ConfigError(
            f"in_caller: {in_caller!r} must be an integer in [0, num_envs - 1] = "
            f"[0, {num_envs - 1}]"
        )
    if exchange not in EXCHANGES:
        raise ConfigError(f"exchange: {exchange!r} must be one of {', '.join(EXCHANGES)}")
    if exchange == "auto":
        exchange = "shared_memory" if shared_steps_supported() else "pipes"
    if exchange == "shared_memory":
        require_shared_steps()  # before any environment is built
    workers = num_envs - in_caller
    if not pin_workers:
        cores: list[int | None] = [None] * workers
    else:  # with environments in the caller, the workers leave the first core to it
        cores = worker_cores(workers + (1 if in_caller else 0))[1 if in_caller else 0:]
    makers = [functools.partial(_pinned_env, core, dict(env_kwargs)) for core in cores]
    kind = SharedStepVectorEnv if exchange == "shared_memory" else SpinningAsyncVectorEnv
    if not in_caller:
        return kind(makers, spin_s=spin_s)
    # The caller's environments first: a bad argument fails here, before any worker starts.
    local = gymnasium.vector.SyncVectorEnv(
        [functools.partial(gymnasium.make, ENV_ID, **env_kwargs)] * in_caller
    )
    try:
        remote = kind(makers, spin_s=spin_s)
    except BaseException:
        local.close()
        raise
    return CallerVectorEnv(local, remote)
