"""The environment under Gymnasium's vector environments (``SyncVectorEnv``, ``AsyncVectorEnv``)."""

from __future__ import annotations

from typing import Any

import gymnasium
import numpy as np
import pytest

import apfsa_mj.envs
from tests.flight import corridor


def make() -> gymnasium.Env[Any, Any]:
    return gymnasium.make(apfsa_mj.envs.ENV_ID, scene=corridor(), flight={"time_limit_s": 2.0})


def rollout(envs: gymnasium.vector.VectorEnv, steps: int) -> tuple[list[np.ndarray], list[Any]]:
    """Observations and final infos of ``steps`` steps from ``reset(seed=[0, 1])``."""
    obs, _ = envs.reset(seed=[0, 1])
    seen = [obs.copy()]
    ends: list[Any] = []
    actions = np.array([[2.0, 0.0, 0.0, 0.0], [1.0, 0.5, 0.0, 0.2]], dtype=np.float32)
    for _ in range(steps):
        obs, _, terminated, truncated, info = envs.step(actions)
        seen.append(obs.copy())
        if np.any(terminated | truncated):
            ends.append((terminated.tolist(), truncated.tolist(), info["end_reason"].tolist(),
                         info["flown_length_m"].tolist()))
    return seen, ends


def assert_same_episodes(a: tuple[list[np.ndarray], list[Any]],
                         b: tuple[list[np.ndarray], list[Any]]) -> None:
    """Two :func:`rollout` results: the same observations, and the same one end."""
    for x, y in zip(a[0], b[0], strict=True):
        np.testing.assert_array_equal(x, y)
    assert a[1] == b[1] and len(a[1]) == 1


def test_sync_and_async_vector_envs_give_the_same_episodes() -> None:
    sync = gymnasium.vector.SyncVectorEnv([make, make])
    asynchronous = gymnasium.vector.AsyncVectorEnv([make, make])
    try:
        assert sync.single_observation_space == asynchronous.single_observation_space
        a_obs, a_ends = rollout(sync, 60)
        b_obs, b_ends = rollout(asynchronous, 60)
    finally:
        sync.close()
        asynchronous.close()
    assert a_obs[0].shape == (2, 61)
    for a, b in zip(a_obs, b_obs, strict=True):
        np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a_obs[10][0], a_obs[10][1])  # two different episodes
    # Both episodes end at the 2 s time limit (50 steps), with their metrics in the info.
    assert a_ends == b_ends and len(a_ends) == 1
    terminated, truncated, reasons, flown = a_ends[0]
    assert truncated == [True, True] and terminated == [False, False]
    assert reasons == ["time limit", "time limit"]
    assert flown[0] > flown[1] > 0.0


def test_lean_step_info_gives_async_vector_envs_the_same_episodes() -> None:
    """``step_info="lean"`` under ``AsyncVectorEnv``: the same observations and ends as
    the full-info environments, with only ``end_reason`` merged until the final step."""

    def make_lean() -> gymnasium.Env[Any, Any]:
        return gymnasium.make(apfsa_mj.envs.ENV_ID, scene=corridor(),
                              flight={"time_limit_s": 2.0}, config={"step_info": "lean"})

    full = gymnasium.vector.SyncVectorEnv([make, make])
    lean = gymnasium.vector.AsyncVectorEnv([make_lean, make_lean])
    try:
        a_obs, a_ends = rollout(full, 60)
        b_obs, b_ends = rollout(lean, 60)
        lean.reset(seed=[0, 1])
        _, _, _, _, info = lean.step(np.zeros((2, 4), dtype=np.float32))
    finally:
        full.close()
        lean.close()
    assert_same_episodes((a_obs, a_ends), (b_obs, b_ends))
    assert set(info) == {"end_reason", "_end_reason"}


def test_make_vector_env_pins_each_worker_and_gives_the_same_episodes() -> None:
    """Worker k keeps to the k-th usable core; the episodes are the unpinned ones."""
    import os

    import pytest

    from apfsa_mj.envs.vector import make_vector_env, worker_cores
    from apfsa_mj.exceptions import ConfigError

    kwargs: dict[str, Any] = {"scene": corridor(), "flight": {"time_limit_s": 2.0}}
    calling = os.sched_getaffinity(0) if hasattr(os, "sched_getaffinity") else None
    pinned = make_vector_env(2, **kwargs)
    free = make_vector_env(2, pin_workers=False, **kwargs)
    try:
        seen = [sorted(c) for c in _affinities(pinned)]
        unpinned = [sorted(c) for c in _affinities(free)]
        a_obs, a_ends = rollout(pinned, 60)
        b_obs, b_ends = rollout(free, 60)
    finally:
        pinned.close()
        free.close()
    expected = worker_cores(2)
    if hasattr(os, "sched_setaffinity"):
        assert seen == [[core] for core in expected]
        assert unpinned == [sorted(os.sched_getaffinity(0))] * 2
        assert os.sched_getaffinity(0) == calling  # the calling process is not pinned
    assert_same_episodes((a_obs, a_ends), (b_obs, b_ends))
    with pytest.raises(ConfigError, match="num_envs"):
        make_vector_env(0, **kwargs)


def _affinities(envs: gymnasium.vector.AsyncVectorEnv) -> list[set[int]]:
    """The cores each worker process may run on (empty sets without the call)."""
    import os

    if not hasattr(os, "sched_getaffinity"):
        return [set() for _ in envs.processes]
    return [os.sched_getaffinity(process.pid) for process in envs.processes]


def test_spin_wait_connection_reads_what_comes_before_during_and_after_its_spin() -> None:
    """A message already there, one sent while the read spins, one sent after the spin
    window (the read then blocks): each is read, in order; poll keeps its timeout."""
    import multiprocessing
    import threading
    import time

    import pytest

    from apfsa_mj.envs.vector import SpinWaitConnection
    from apfsa_mj.exceptions import ConfigError

    mine, theirs = multiprocessing.Pipe()
    pipe = SpinWaitConnection(mine, 0.05)
    theirs.send("ready")
    assert pipe.recv() == "ready"
    for delay in (0.01, 0.2):  # within the 0.05 s spin, and after it (a blocking read)
        sender = threading.Timer(delay, theirs.send, args=(delay,))
        began = time.perf_counter()  # before the timer starts: the send comes >= delay later
        sender.start()
        assert pipe.recv() == delay
        assert time.perf_counter() - began >= 0.9 * delay
        sender.join()
    began = time.perf_counter()
    assert not pipe.poll(0.1)  # nothing comes: False after the timeout, not before
    assert time.perf_counter() - began >= 0.09
    theirs.send(1)
    assert pipe.poll(None) and pipe.recv() == 1
    theirs.close()
    with pytest.raises(EOFError):  # the other end gone: an error, not a hang
        pipe.recv()
    pipe.close()
    assert pipe.closed
    with pytest.raises(ConfigError, match="spin_s"):
        SpinWaitConnection(theirs, -1.0)


class _YieldClock:
    """Counts ``os.sched_yield`` calls (monkeypatched in) and when the last one was."""

    def __init__(self) -> None:
        import time

        self.calls = 0
        self.last = 0.0
        self._clock = time.perf_counter

    def __call__(self) -> None:
        self.calls += 1
        self.last = self._clock()


def test_a_wait_spins_for_spin_s_then_blocks(monkeypatch: pytest.MonkeyPatch) -> None:
    """A read with nothing to read polls and yields the core for ``spin_s``, then blocks
    until the message comes (no yield after the spin window); ``spin_s=0`` blocks at once."""
    import multiprocessing
    import os
    import threading
    import time

    from apfsa_mj.envs.vector import SpinWaitConnection

    for spin_s in (0.05, 0.0):
        clock = _YieldClock()
        monkeypatch.setattr(os, "sched_yield", clock)
        mine, theirs = multiprocessing.Pipe()
        sender = threading.Timer(0.3, theirs.send, args=("late",))
        began = time.perf_counter()
        sender.start()
        assert SpinWaitConnection(mine, spin_s).recv() == "late"
        sender.join()
        if spin_s:
            assert clock.calls > 10  # it polled, yielding between polls
            # and stopped spinning long before the message came at 0.3 s (margin for a
            # loaded machine descheduling the reader)
            assert clock.last - began <= spin_s + 0.15
        else:
            assert clock.calls == 0
        mine.close()
        theirs.close()


def test_the_workers_wait_through_a_spinning_connection(monkeypatch: pytest.MonkeyPatch) -> None:
    """make_vector_env's worker is Gymnasium's, reading its commands through a
    SpinWaitConnection: run in a thread, it yields the core while it waits for the next
    command, and with ``spin_s=0`` it does not. Its replies are Gymnasium's."""
    import functools
    import multiprocessing
    import os
    import queue
    import threading

    from gymnasium.vector import AutoresetMode

    from apfsa_mj.envs.vector import SpinningAsyncVectorEnv, _spinning_worker, make_vector_env
    from apfsa_mj.exceptions import ConfigError

    for spin_s in (0.5, 0.0):
        clock = _YieldClock()
        monkeypatch.setattr(os, "sched_yield", clock)
        mine, theirs = multiprocessing.Pipe()
        spare, _ = multiprocessing.Pipe()
        worker = threading.Thread(target=functools.partial(
            _spinning_worker, 0, make, theirs, spare, None, queue.Queue(),
            AutoresetMode.NEXT_STEP, None, spin_s=spin_s))
        worker.start()
        mine.send(("reset", {"seed": 0}))
        (obs, _), ok = mine.recv()
        assert ok and obs.shape == (61,)
        threading.Event().wait(0.2)  # the worker waits for the next command
        mine.send(("step", np.zeros(4, dtype=np.float32)))
        (_, reward, terminated, truncated, info), ok = mine.recv()
        assert isinstance(reward, float)
        assert ok and not terminated and not truncated and info["end_reason"] is None
        mine.send(("close", None))
        assert mine.recv() == (None, True)
        worker.join(5.0)
        assert not worker.is_alive()
        assert (clock.calls > 10) if spin_s else (clock.calls == 0), clock.calls
    kwargs: dict[str, Any] = {"scene": corridor(), "flight": {"time_limit_s": 2.0}}
    spinning = make_vector_env(2, **kwargs)
    try:
        a_obs, a_ends = rollout(spinning, 60)
    finally:
        spinning.close()
    blocking = gymnasium.vector.AsyncVectorEnv([make, make])
    try:
        b_obs, b_ends = rollout(blocking, 60)
    finally:
        blocking.close()
    assert_same_episodes((a_obs, a_ends), (b_obs, b_ends))
    with pytest.raises(ConfigError, match="spin_s"):
        make_vector_env(2, spin_s=float("nan"), **kwargs)
    with pytest.raises(ConfigError, match="worker"):
        SpinningAsyncVectorEnv([make], worker=print)


def test_caller_vector_env_gives_the_episodes_of_one_vector_env_of_all() -> None:
    """``make_vector_env(2, in_caller=1)``: environment 0 steps in this process, 1 in a
    worker pinned to another core; observations, rewards, ends and final infos (the
    metrics, merged with their masks) are SyncVectorEnv's over both, full and lean."""
    import os

    import pytest

    from apfsa_mj.envs.vector import CallerVectorEnv, make_vector_env, worker_cores
    from apfsa_mj.exceptions import ConfigError

    kwargs: dict[str, Any] = {"scene": corridor(), "flight": {"time_limit_s": 2.0}}
    hybrid = make_vector_env(2, in_caller=1, **kwargs)
    sync = gymnasium.vector.SyncVectorEnv([make, make])
    try:
        assert isinstance(hybrid, CallerVectorEnv)
        assert hybrid.num_envs == 2 and hybrid.observation_space == sync.observation_space
        if hasattr(os, "sched_setaffinity"):
            worker = hybrid.in_workers.processes[0].pid
            assert os.sched_getaffinity(worker) == {worker_cores(2)[1]}  # not the first core
        a_obs, a_ends = rollout(hybrid, 60)
        b_obs, b_ends = rollout(sync, 60)
        hybrid.reset(seed=0)  # one seed: s + i for environment i, as Gymnasium's
        sync.reset(seed=0)
        step = np.array([[1.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0]], dtype=np.float32)
        h, s = hybrid.step(step), sync.step(step)
    finally:
        hybrid.close()
        sync.close()
    assert_same_episodes((a_obs, a_ends), (b_obs, b_ends))
    np.testing.assert_array_equal(h[0], s[0])
    np.testing.assert_array_equal(h[1], s[1])
    assert set(h[4]) == set(s[4])
    for key in ("position", "_position", "distance_to_goal_m", "seed", "end_reason"):
        np.testing.assert_array_equal(h[4][key], s[4][key])
    assert h[4]["reward_terms"].keys() == s[4]["reward_terms"].keys()
    with pytest.raises(ConfigError, match="in_caller"):
        make_vector_env(2, in_caller=2, **kwargs)  # nothing left for a worker
    hybrid = make_vector_env(2, in_caller=1, **kwargs)
    try:
        _, info = hybrid.reset(seed=np.int64(3))
        assert info["seed"].tolist() == [3, 4]
        with pytest.raises(ConfigError, match="actions: expected shape"):
            hybrid.step(np.zeros((2, 5), dtype=np.float32))
        _, reward, _, _, _ = hybrid.step(step)  # refused before dispatch: still usable
        assert reward.shape == (2,)
    finally:
        hybrid.close()


def test_merged_infos_are_those_of_add_info_over_all_environments() -> None:
    """Keys on one side only, nested dicts and objects: the merge of two batches is what
    ``VectorEnv._add_info`` builds when it adds every environment's info in turn."""
    from apfsa_mj.envs.batching import merged_infos

    envs = [{"a": 1.5, "n": {"x": 2}}, {"a": 2.5, "o": "end"}, {"b": np.ones(2)},
            {"a": 0.5, "n": {"x": 7, "y": True}, "o": None}]
    whole = gymnasium.vector.SyncVectorEnv.__new__(gymnasium.vector.SyncVectorEnv)
    whole.num_envs = 4
    expected: dict[str, Any] = {}
    for k, info in enumerate(envs):
        expected = whole._add_info(expected, info, k)
    first, second = dict[str, Any](), dict[str, Any]()
    whole.num_envs = 1
    first = whole._add_info(first, envs[0], 0)
    whole.num_envs = 3
    for k, info in enumerate(envs[1:]):
        second = whole._add_info(second, info, k)
    merged = merged_infos(first, 1, second, 3)

    def same(a: dict[str, Any], b: dict[str, Any]) -> None:
        assert list(a) == list(b) or set(a) == set(b)
        for key in a:
            if isinstance(a[key], dict):
                same(a[key], b[key])
            else:
                assert a[key].dtype == b[key].dtype, key
                np.testing.assert_array_equal(a[key], b[key])

    same(merged, expected)
