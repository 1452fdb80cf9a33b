"""Lock steps without system calls: a step's action and result through shared memory.

Each lock step of a :class:`~apfsa_mj.envs.vector.SpinningAsyncVectorEnv` still costs two
pipe messages per worker (the action, then the result, pickled), about 130 us on this
project's 2-core machine for two environments whose step does nothing, against a step
of 0.12-0.14 ms (``benchmarks/env_perf.py`` part 3). :class:`SharedStepVectorEnv` keeps
Gymnasium's ``AsyncVectorEnv`` and its worker (reset, autoreset, errors, ``call``,
``close``: all unchanged) and exchanges the *steps* through a small block of shared
memory per worker instead:

* the caller writes the action (a ``Box`` of float32) into the block and then bumps
  the block's step counter; the worker, which spins on that counter, reads the action;
* the worker writes the observation (a flat float32 ``Box``), the reward and the end
  flags, then sets its reply counter to the step's; the caller spins on it.

A step's ``info`` travels in the block too when it is the lean ``{"end_reason": None}``
of an episode under way, or when its numbers can be laid out as those of the last step
info that came through the pipe (:func:`info_layout`: the same keys, with floats, ints,
float64 vectors and nested dicts of them in the same places, and the same strings and
Nones, such as the scene's name): then only its numbers are written, and the caller
rebuilds the info, and the batch's infos as Gymnasium merges them, from the layout it
kept of that pipe reply. A step whose result does not fit (an observation of another
space, an info of a new layout, e.g. the final step's metrics) and every other command
go through the pipe as before. Both sides spin for up
to ``spin_s`` and then sleep in growing naps (up to ``MAX_NAP_S``) between looks, so an
idle vector environment does not burn its cores, and the waits look at the other
process's liveness (a worker killed mid-step raises, it does not hang).

The exchange relies on the processor keeping the order of stores and of loads
(x86's total store order): the payload is written before the counter that announces
it. :func:`shared_steps_supported` says whether this machine is one; elsewhere
:func:`~apfsa_mj.envs.vector.make_vector_env` refuses ``exchange="shared_memory"``.
"""

from __future__ import annotations

import ctypes
import functools
import multiprocessing
import os
import platform
import time
from collections.abc import Callable, Sequence
from multiprocessing.connection import Connection
from typing import Any, cast

import gymnasium
import numpy as np
from gymnasium.vector.async_vector_env import AsyncState, _async_worker

from apfsa_mj.envs.spin import DEFAULT_SPIN_S, SpinWaitConnection, check_spin_s
from apfsa_mj.exceptions import ConfigError

__all__ = ["INFO_NUMBERS", "MAX_NAP_S", "SharedStepBlock", "SharedStepVectorEnv", "info_layout",
           "info_of", "merged_infos", "require_shared_steps", "shared_steps_supported"]

MAX_NAP_S = 0.002
"""The longest nap between two looks of a wait that has spun for ``spin_s`` [s]."""

_FIRST_NAP_S = 5e-5
_LOOKS_PER_PIPE_POLL = 8  # a worker's spin looks at its pipe every this many looks
_LOOKS_PER_LIVENESS = 512  # the caller's spin asks whether the worker lives

# The control words of a block: the caller's step count, the worker's reply count, and
# how the reply went (through the block, or the pipe).
_STEP, _DONE, _REPLY = 0, 1, 2
_IN_BLOCK, _IN_PIPE, _IN_BLOCK_NUMBERS = 1, 2, 3  # the last: an info's numbers in the block
_LEAN_INFO = {"end_reason": None}
INFO_NUMBERS = 64
"""The most numbers of a step's info that a block carries (more: the pipe)."""
_EXACT_INT = 2**53  # ints up to this size are exact in float64


def _no_yield() -> None:
    """Where there is no ``os.sched_yield``."""


_yield: Callable[[], None] = getattr(os, "sched_yield", _no_yield)


def shared_steps_supported() -> bool:
    """Whether this processor keeps stores and loads in order (x86), as the blocks need."""
    return platform.machine().lower() in ("x86_64", "amd64", "i386", "i686")


def require_shared_steps() -> None:
    """A ConfigError (one line) where :func:`shared_steps_supported` is false."""
    if not shared_steps_supported():
        raise ConfigError(
            f"exchange='shared_memory' needs an x86 processor (this one is "
            f"{platform.machine()!r}); use exchange='pipes'"
        )


def info_layout(info: Any, numbers: list[float]) -> tuple[Any, ...] | None:
    """The layout of ``info`` (None if it has none), its numbers appended to ``numbers``.

    A layout is a tuple of ``(key, kind)`` in the dict's order: ``"f"`` for a Python
    float, ``"i"`` for a Python int (not a bool; at most 2**53 in size, exact in
    float64), ``("a", n)`` for a float64 vector of ``n``, ``("d", layout)`` for a dict
    of those, and ``("c", value)`` for None or a string (the value itself: two infos of
    one layout differ only in their numbers). Anything else has no layout.
    """
    if type(info) is not dict:
        return None
    items: list[tuple[Any, Any]] = []
    for key, value in info.items():
        kind = type(value)
        if kind is float:
            numbers.append(value)
            items.append((key, "f"))
        elif kind is int and -_EXACT_INT <= value <= _EXACT_INT:
            numbers.append(value)
            items.append((key, "i"))
        elif kind is np.ndarray and value.dtype == np.float64 and value.ndim == 1:
            numbers.extend(value.tolist())
            items.append((key, ("a", value.shape[0])))
        elif value is None or kind is str:
            items.append((key, ("c", value)))
        elif kind is dict:
            inner = info_layout(value, numbers)
            if inner is None:
                return None
            items.append((key, ("d", inner)))
        else:
            return None
    return tuple(items)


def merged_infos(layout: tuple[Any, ...], numbers: np.ndarray) -> dict[str, Any]:
    """The batch's infos, merged as Gymnasium's ``VectorEnv._add_info`` merges them.

    Of infos of ``layout`` whose numbers are the rows of ``numbers`` (one per
    environment): each key gets an array over the environments (float64, int64, ``(n,
    k)`` float64, or objects) and a mask ``_key`` of all True, a dict key a merged dict.
    The float arrays are views of one fresh array (the numbers by column), the masks of
    another: new at every call, as Gymnasium's.
    """
    n = numbers.shape[0]
    columns = np.ascontiguousarray(numbers.T)
    masks = np.ones((_count_keys(layout), n), dtype=np.bool_)
    merged, _, _ = _merged_part(layout, numbers, columns, 0, masks, 0)
    return merged


def _count_keys(layout: tuple[Any, ...]) -> int:
    """Keys of ``layout`` at every depth (one mask each)."""
    return sum(1 + (_count_keys(kind[1]) if kind[0] == "d" else 0) for _, kind in layout)


def _merged_part(layout: tuple[Any, ...], numbers: np.ndarray, columns: np.ndarray, at: int,
                 masks: np.ndarray, mask: int) -> tuple[dict[str, Any], int, int]:
    """The merged dict of ``layout`` from number ``at`` and mask ``mask`` on; the next ones."""
    out: dict[str, Any] = {}
    for key, kind in layout:
        own = mask  # this key's mask
        mask += 1
        value: Any
        if kind == "f":
            value = columns[at]
            at += 1
        elif kind == "i":
            value = columns[at].astype(np.int64)
            at += 1
        elif kind[0] == "a":
            value = np.ascontiguousarray(numbers[:, at:at + kind[1]])
            at += kind[1]
        elif kind[0] == "c":
            value = np.empty(numbers.shape[0], dtype=object)
            value.fill(kind[1])
        else:
            value, at, mask = _merged_part(kind[1], numbers, columns, at, masks, mask)
        out[key], out[f"_{key}"] = value, masks[own]
    return out, at, mask


def info_of(layout: tuple[Any, ...], numbers: Sequence[float]) -> dict[str, Any]:
    """The info of ``layout`` with ``numbers`` (:func:`info_layout`'s, in order)."""
    info, _ = _info_part(layout, numbers, 0)
    return info


def _info_part(layout: tuple[Any, ...], numbers: Sequence[float],
               at: int) -> tuple[dict[str, Any], int]:
    out: dict[str, Any] = {}
    for key, kind in layout:
        if kind == "f":
            out[key] = float(numbers[at])
            at += 1
        elif kind == "i":
            out[key] = int(numbers[at])
            at += 1
        elif kind[0] == "a":
            out[key] = np.array(numbers[at:at + kind[1]], dtype=np.float64)
            at += kind[1]
        elif kind[0] == "c":
            out[key] = kind[1]
        else:
            out[key], at = _info_part(kind[1], numbers, at)
    return out, at


class SharedStepBlock:
    """The shared memory of one worker: control words, the action, the step's result.

    Args:
        action_size: Numbers of a flat action (0: actions go through the pipe).
        observation_size: Floats of a flat observation (float32; 0: observations go
            through the pipe).
    """

    def __init__(self, action_size: int, observation_size: int) -> None:
        self.control = multiprocessing.RawArray(ctypes.c_int64, 3)
        # float64: a float32 or float64 action arrives as the value it was
        self._action = multiprocessing.RawArray(ctypes.c_double, max(action_size, 1))
        self._observation = multiprocessing.RawArray(ctypes.c_float, max(observation_size, 1))
        self._result = multiprocessing.RawArray(ctypes.c_double, 3)  # reward, ends
        self._info = multiprocessing.RawArray(ctypes.c_double, INFO_NUMBERS + 1)  # count first
        self.action_size = action_size
        self.observation_size = observation_size
        self._views()

    def _views(self) -> None:
        self.action = np.frombuffer(cast(Any, self._action), dtype=np.float64)[: self.action_size]
        self.observation = np.frombuffer(cast(Any, self._observation), dtype=np.float32)[
            : self.observation_size
        ]
        self.result = np.frombuffer(cast(Any, self._result), dtype=np.float64)
        self.info = np.frombuffer(cast(Any, self._info), dtype=np.float64)

    def __getstate__(self) -> dict[str, Any]:
        state = dict(self.__dict__)
        for view in ("action", "observation", "result", "info"):
            del state[view]
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)
        self._views()


def _wait(ready: Callable[[], bool], spin_s: float, interrupt: Callable[[], bool],
          every: int) -> bool:
    """Until ``ready()`` (True) or ``interrupt()`` (False); the waits of both sides.

    ``ready()`` is looked at each time round, yielding the core in between; after
    ``spin_s`` [s] the looks are naps that grow to ``MAX_NAP_S``. ``interrupt()`` (which
    may also raise) runs every ``every`` spinning looks and before every nap.
    """
    looks = 0
    end = time.perf_counter() + spin_s
    nap = 0.0
    while not ready():
        looks += 1
        if nap or looks % every == 0:
            if interrupt():
                return False
            if nap:
                time.sleep(nap)
                nap = min(2.0 * nap, MAX_NAP_S)
                continue
            if time.perf_counter() > end:
                nap = _FIRST_NAP_S
        _yield()  # a process with work on this core runs now
    return True


def _pipe_layout(message: Any) -> tuple[Any, ...] | None:
    """The layout both sides keep of a step's reply that went through the pipe.

    Worked out alike by the worker (sending it) and the caller (receiving it), so the
    numbers of the next infos of that layout can come through the block.
    """
    payload, success = message
    if not success or not isinstance(payload, tuple) or len(payload) != 5:
        return None
    numbers: list[float] = []
    layout = info_layout(payload[4], numbers)
    return layout if len(numbers) <= INFO_NUMBERS else None


class _WorkerConnection:
    """The worker's pipe end: a step arrives through the block, everything else the pipe."""

    def __init__(self, pipe: Connection, block: SharedStepBlock, spin_s: float) -> None:
        self._pipe = pipe
        self._block = block
        self._spin_s = spin_s
        self._seen = int(block.control[_STEP])
        self._replying = False
        self._layout: tuple[Any, ...] | None = None  # of the last step reply in the pipe

    def __getattr__(self, name: str) -> Any:
        return getattr(self._pipe, name)

    def _arrived(self) -> bool:
        return bool(self._block.control[_STEP] != self._seen)

    def recv(self) -> Any:
        """A step from the block, or the pipe's next message (whichever comes first).

        The pipe (a command, or the caller's end closed) is looked at every
        ``_LOOKS_PER_PIPE_POLL`` looks.
        """
        if not _wait(self._arrived, self._spin_s, functools.partial(self._pipe.poll, 0),
                     _LOOKS_PER_PIPE_POLL):
            return self._pipe.recv()
        self._seen = self._block.control[_STEP]
        self._replying = True
        return "step", self._block.action.copy()

    def send(self, message: Any) -> None:
        """A step's result into the block when it fits; anything else through the pipe."""
        if not self._replying:
            self._pipe.send(message)
            return
        self._replying = False
        block = self._block
        payload, success = message
        reply = _IN_PIPE
        if (
            success
            and isinstance(payload[0], np.ndarray)
            and payload[0].shape == (block.observation_size,)
            and payload[0].dtype == np.float32
        ):
            info = payload[4]
            if type(info) is dict and len(info) == 1 and info.get("end_reason", 0) is None:
                reply = _IN_BLOCK
            elif self._layout is not None:
                numbers: list[float] = []
                if info_layout(info, numbers) == self._layout:
                    block.info[0] = len(numbers)
                    block.info[1:1 + len(numbers)] = numbers
                    reply = _IN_BLOCK_NUMBERS
        if reply == _IN_PIPE:
            self._pipe.send(message)
            self._layout = _pipe_layout(message)
        else:
            block.observation[:] = payload[0]
            block.result[0] = payload[1]
            block.result[1] = bool(payload[2])
            block.result[2] = bool(payload[3])
        block.control[_REPLY] = reply
        block.control[_DONE] = self._seen  # last: the reply is complete


class _CallerConnection:
    """The caller's pipe end of one worker: steps through the block, the rest the pipe."""

    def __init__(self, pipe: SpinWaitConnection, block: SharedStepBlock,
                 process: multiprocessing.process.BaseProcess, index: int,
                 spin_s: float) -> None:
        self._pipe = pipe
        self._block = block
        self._process = process
        self._index = index
        self._spin_s = spin_s
        self._pending = False
        #: Steps whose result came back through the block (the others: the pipe).
        self.block_replies = 0
        #: Whether the worker was found dead while a step waited for it.
        self.dead = False
        #: The layout of the last step reply that came through the pipe (the worker's too).
        self.layout: tuple[Any, ...] | None = None

    def __getattr__(self, name: str) -> Any:
        return getattr(self._pipe, name)

    def send(self, message: Any) -> None:
        """``("step", action)`` into the block when the action fits; else the pipe."""
        block = self._block
        if (
            isinstance(message, tuple) and len(message) == 2 and message[0] == "step"
            and isinstance(message[1], np.ndarray)
            and message[1].shape == (block.action_size,)
            and message[1].dtype in (np.float32, np.float64)
        ):
            block.action[:] = message[1]
            block.control[_STEP] += 1  # last: the action is in place
            self._pending = True
            return
        self._pipe.send(message)

    def _replied(self) -> bool:
        control = self._block.control
        return bool(control[_DONE] == control[_STEP])

    def _alive(self) -> bool:
        """False while the worker lives (a wait's ``interrupt``); else it raises."""
        if self.dead or not self._process.is_alive():
            self.dead = True
            raise RuntimeError(
                f"worker {self._index} of the vector environment ended during a step "
                f"(exit code {self._process.exitcode})"
            )
        return False

    def _reply(self) -> None:
        """Wait for the pending step's reply (raising if the worker died)."""
        _wait(self._replied, self._spin_s, self._alive, _LOOKS_PER_LIVENESS)

    def poll(self, timeout: float | None = 0.0) -> bool:
        """Whether the reply is there, waiting up to ``timeout`` [s] (None: until it is)."""
        if not self._pending:
            return bool(self._pipe.poll(timeout))
        if timeout is None:
            self._reply()
            return True
        end = time.perf_counter() + max(timeout, 0.0)
        return _wait(self._replied, min(self._spin_s, max(timeout, 0.0)),
                     lambda: self._alive() or time.perf_counter() > end, 1)

    @property
    def pending(self) -> bool:
        """Whether a step sent through the block waits for its reply."""
        return self._pending

    def wait_in_block(self) -> bool:
        """Wait for the pending step's reply; whether it is in the block (not the pipe).

        A reply in the block is then read with :meth:`block_reply`; one in the pipe
        with :meth:`recv`.
        """
        self._reply()
        return bool(self._block.control[_REPLY] != _IN_PIPE)

    def block_reply(self) -> tuple[np.ndarray, float, bool, bool, np.ndarray | None]:
        """The pending step's reply from the block.

        Observation (a view), reward, ends, and the info's numbers (a view; the info is
        of :attr:`layout`), or None for the lean info.
        """
        self._pending = False
        self.block_replies += 1
        block = self._block
        reward, terminated, truncated = block.result.tolist()
        numbers = None
        if block.control[_REPLY] == _IN_BLOCK_NUMBERS:
            numbers = block.info[1:1 + int(block.info[0])]
        return block.observation, reward, bool(terminated), bool(truncated), numbers

    def recv(self) -> Any:
        """The step's result from the block (or the pipe), or the pipe's next message."""
        if not self._pending:
            return self._pipe.recv()
        if not self.wait_in_block():
            self._pending = False
            message = self._pipe.recv()
            self.layout = _pipe_layout(message)
            return message
        observation, reward, terminated, truncated, numbers = self.block_reply()
        return (observation.copy(), reward, terminated, truncated,
                self.info_of(numbers)), True

    def info_of(self, numbers: np.ndarray | None) -> dict[str, Any]:
        """The info of a block reply whose numbers are ``numbers`` (None: the lean one)."""
        if numbers is None:
            return dict(_LEAN_INFO)
        assert self.layout is not None  # the worker wrote numbers of its layout
        return info_of(self.layout, numbers.tolist())


def _shared_step_worker(index: int, env_fn: Callable[[], Any], pipe: Connection, *rest: Any,
                        blocks: Sequence[SharedStepBlock], spin_s: float) -> None:
    """Gymnasium's worker, its steps through shared memory (:class:`_WorkerConnection`)."""
    _async_worker(index, env_fn, _WorkerConnection(pipe, blocks[index], spin_s),  # type: ignore[arg-type]
                  *rest)


def _flat_size(space: gymnasium.Space[Any]) -> int:
    """Floats of a flat float32 ``Box`` (0 for any other space)."""
    if isinstance(space, gymnasium.spaces.Box) and space.dtype == np.float32 \
            and len(space.shape) == 1:
        return int(space.shape[0])
    return 0


class SharedStepVectorEnv(gymnasium.vector.AsyncVectorEnv):
    """Gymnasium's ``AsyncVectorEnv`` whose steps go through shared memory.

    Args:
        env_fns: Makers of the environments, one per worker process.
        spin_s: Longest time a wait spins before it naps [s].
        **kwargs: ``AsyncVectorEnv``'s other arguments (not ``worker`` nor
            ``shared_memory``).

    Raises:
        ConfigError: On a processor that may reorder stores and loads, for a bad
            ``spin_s``, or a ``worker`` or ``shared_memory`` argument.
    """

    def __init__(
        self, env_fns: Sequence[Callable[[], gymnasium.Env[Any, Any]]],
        spin_s: float = DEFAULT_SPIN_S, **kwargs: Any,
    ) -> None:
        require_shared_steps()
        spin_s = check_spin_s(spin_s)
        for name in ("worker", "shared_memory"):
            if name in kwargs:
                raise ConfigError(f"SharedStepVectorEnv sets {name} itself")
        probe = env_fns[0]()
        try:
            sizes = (_flat_size(probe.action_space), _flat_size(probe.observation_space))
        finally:
            probe.close()
        self.spin_s = spin_s
        self.blocks = [SharedStepBlock(*sizes) for _ in env_fns]
        super().__init__(
            env_fns,
            worker=functools.partial(_shared_step_worker, blocks=self.blocks, spin_s=spin_s),
            shared_memory=False,  # observations come back through the blocks instead
            **kwargs,
        )
        self._lean_infos: dict[str, Any] | None = None
        self.parent_pipes = [
            cast(Connection, _CallerConnection(SpinWaitConnection(pipe, spin_s), block,
                                               process, k, spin_s))
            for k, (pipe, block, process) in enumerate(
                zip(self.parent_pipes, self.blocks, self.processes, strict=True))
        ]

    def step_wait(
        self, timeout: float | None = None
    ) -> tuple[Any, Any, Any, Any, dict[str, Any]]:
        """Gymnasium's ``step_wait``, or the same batch faster when every reply is in the blocks.

        Then the observations are copied from the blocks and the lean infos are the
        ones Gymnasium's per-environment merge gave the first time (tested against
        ``SyncVectorEnv``).
        """
        pipes = cast(list[Any], self.parent_pipes)
        if (
            timeout is not None
            or self._state != AsyncState.WAITING_STEP
            or not all(isinstance(pipe, _CallerConnection) and pipe.pending for pipe in pipes)
            or not all([pipe.wait_in_block() for pipe in pipes])  # every worker waited for
        ):
            return super().step_wait(timeout)
        n = self.num_envs
        rewards = np.zeros(n, dtype=np.float64)
        terminations = np.zeros(n, dtype=np.bool_)
        truncations = np.zeros(n, dtype=np.bool_)
        observations = self.observations
        numbers: list[np.ndarray | None] = []
        for k, pipe in enumerate(pipes):
            observations[k], rewards[k], terminations[k], truncations[k], row = (
                pipe.block_reply())
            numbers.append(None if row is None else row.copy())
        self._state = AsyncState.DEFAULT
        return (
            observations.copy() if self.copy else observations,
            rewards,
            terminations,
            truncations,
            self._block_infos(pipes, numbers),
        )

    def _block_infos(self, pipes: list[Any], numbers: list[np.ndarray | None]) -> dict[str, Any]:
        """The batch's infos of replies that all came through the blocks.

        All lean: the merge Gymnasium gave the first time, copied. All numbers of one
        layout: merged column by column (:func:`merged_infos`). Otherwise each info
        rebuilt and merged by Gymnasium.
        """
        if all(row is None for row in numbers):
            if self._lean_infos is None:  # Gymnasium's merge of the lean info, once
                lean: dict[str, Any] = {}
                for k in range(self.num_envs):
                    lean = self._add_info(lean, dict(_LEAN_INFO), k)
                self._lean_infos = lean
            return {key: value.copy() for key, value in self._lean_infos.items()}
        layout = pipes[0].layout
        if all(row is not None for row in numbers) and all(
                pipe.layout == layout for pipe in pipes):
            return merged_infos(layout, np.stack(cast(list[np.ndarray], numbers)))
        infos: dict[str, Any] = {}
        for k, (pipe, row) in enumerate(zip(pipes, numbers, strict=True)):
            infos = self._add_info(infos, pipe.info_of(row), k)
        return infos

    def close_extras(self, timeout: float | None = None, terminate: bool = False) -> None:
        """Close the workers (terminated, without waiting for a step, if one was found dead)."""
        pipes = cast(list[Any], self.parent_pipes)
        if any(isinstance(pipe, _CallerConnection) and pipe.dead for pipe in pipes):
            self._state = AsyncState.DEFAULT
            terminate = True
        super().close_extras(timeout=timeout, terminate=terminate)
