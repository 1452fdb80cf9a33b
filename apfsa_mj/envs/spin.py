"""Waits that spin: a pipe end whose reads poll, yielding the core, before they block.

On a virtual machine like this project's 2-core one, a core whose only process sleeps
goes idle, and waking it costs more than a message: :class:`SpinWaitConnection` polls
the pipe for up to ``spin_s`` before it blocks, so the core never idles between two
lock-step messages (:mod:`apfsa_mj.envs.vector` measures and uses it).
"""

from __future__ import annotations

import functools
import math
import os
import select
import time
from collections.abc import Callable
from multiprocessing.connection import Connection
from typing import Any

from apfsa_mj.exceptions import ConfigError

__all__ = ["DEFAULT_SPIN_S", "SpinWaitConnection", "check_spin_s"]

DEFAULT_SPIN_S = 0.002
"""How long a wait of :func:`make_vector_env` polls before it blocks [s] (0.002 s:
several environment steps at 25 Hz, so a lock-step rollout never sleeps)."""


def check_spin_s(spin_s: float) -> float:
    """``spin_s`` as a float, or ConfigError for a negative or non-finite number."""
    if isinstance(spin_s, bool) or not isinstance(spin_s, int | float):
        raise ConfigError(f"spin_s: {spin_s!r} must be a number of seconds >= 0")
    if not (math.isfinite(spin_s) and spin_s >= 0.0):
        raise ConfigError(f"spin_s: {spin_s!r} must be a finite number of seconds >= 0")
    return float(spin_s)


class SpinWaitConnection:
    """A pipe end whose reads poll (yielding the core) for up to ``spin_s`` before blocking.

    Everything but :meth:`recv` and :meth:`poll` is the wrapped
    :class:`~multiprocessing.connection.Connection`'s own.

    Args:
        connection: The pipe end.
        spin_s: Longest time a wait polls before it blocks [s] (0: block at once).
    """

    def __init__(self, connection: Connection, spin_s: float) -> None:
        self.connection = connection
        self.spin_s = check_spin_s(spin_s)
        # A poll of the pipe's descriptor: a few us, where Connection.poll(0) builds a
        # selector at every call (about 10 us). Elsewhere, Connection.poll(0) itself.
        self._ready: Callable[[], bool] = functools.partial(connection.poll, 0)
        if hasattr(select, "poll"):
            poller = select.poll()
            poller.register(connection.fileno(), select.POLLIN)
            self._ready = functools.partial(_any_event, poller)

    def __getattr__(self, name: str) -> Any:
        return getattr(self.connection, name)

    def _spin(self, limit_s: float) -> bool:
        """Poll for up to ``limit_s`` [s], yielding the core between polls; True: data."""
        ready = self._ready
        if ready():
            return True
        if limit_s <= 0.0:
            return False
        end = time.perf_counter() + limit_s
        while time.perf_counter() < end:
            os.sched_yield()
            if ready():
                return True
        return False

    def poll(self, timeout: float | None = 0.0) -> bool:
        """Whether there is data to read, waiting up to ``timeout`` [s] (None: forever)."""
        limit = self.spin_s if timeout is None else min(self.spin_s, max(timeout, 0.0))
        began = time.perf_counter()
        if self._spin(limit):
            return True
        if timeout is None:
            return self.connection.poll(None)
        return self.connection.poll(max(timeout - (time.perf_counter() - began), 0.0))

    def recv(self) -> Any:
        """The next message: polled for up to ``spin_s``, then a blocking read."""
        self._spin(self.spin_s)
        return self.connection.recv()

    def recv_bytes(self) -> bytes:
        """The next message's bytes (``send_bytes``'s): polled, then a blocking read."""
        self._spin(self.spin_s)
        return self.connection.recv_bytes()


def _any_event(poller: Any) -> bool:
    """Whether ``poller`` (a ``select.poll``) reports an event now (data, or a hang-up)."""
    return bool(poller.poll(0))
