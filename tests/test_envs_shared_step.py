"""Lock steps through shared memory (``apfsa_mj.envs.shared_step``): the same episodes as
``SyncVectorEnv``, errors and dead workers raised, idle workers asleep."""

from __future__ import annotations

import os
import signal
import time
from typing import Any

import gymnasium
import numpy as np
import pytest

import apfsa_mj.envs
from apfsa_mj.envs import shared_step
from apfsa_mj.envs.vector import CallerVectorEnv, make_vector_env
from apfsa_mj.exceptions import ConfigError
from tests.flight import corridor

pytestmark = pytest.mark.skipif(not shared_step.shared_steps_supported(),
                                reason="shared-memory steps need an x86 processor")

KWARGS: dict[str, Any] = {"scene": corridor(), "flight": {"time_limit_s": 2.0}}
ACTIONS = np.array([[2.0, 0.0, 0.0, 0.0], [1.0, 0.5, 0.0, 0.2]], dtype=np.float32)


def steps(envs: gymnasium.vector.VectorEnv, count: int,
          actions: np.ndarray = ACTIONS) -> list[Any]:
    """Everything ``count`` steps from ``reset(seed=[0, 1])`` give back (through an end)."""
    obs, info = envs.reset(seed=[0, 1])
    out: list[Any] = [_copied(obs), _plain(info)]
    for _ in range(count):
        obs, reward, terminated, truncated, info = envs.step(actions)
        out.append((_copied(obs), reward.tolist(), terminated.tolist(), truncated.tolist(),
                    _plain(info)))
    return out


# The final info's clock readings differ from run to run.
CLOCKS = {"wall_time_s", "loop_wall_time_s", "real_time_factor"}


def _copied(obs: Any) -> Any:
    """A batch of observations, copied (a flat array or a dict of arrays)."""
    return {k: v.copy() for k, v in obs.items()} if isinstance(obs, dict) else obs.copy()


def _plain(value: Any) -> Any:
    """An info with its arrays as their dtype, shape and values, at every depth
    (comparable with ``==``), less the clock readings."""
    if isinstance(value, dict):
        return {k: _plain(v) for k, v in value.items() if k.lstrip("_") not in CLOCKS}
    if isinstance(value, np.ndarray):
        return value.dtype.str, value.shape, value.tolist()
    return value


def _workers(envs: Any) -> Any:
    return envs.in_workers if isinstance(envs, CallerVectorEnv) else envs


def _block_replies(envs: Any) -> int:
    return sum(pipe.block_replies for pipe in _workers(envs).parent_pipes)


def both_ways(kwargs: dict[str, Any], count: int, actions: np.ndarray = ACTIONS,
              in_caller: int = 0) -> tuple[list[Any], list[Any], int]:
    """:func:`steps` of ``SyncVectorEnv`` and of the shared-memory ``make_vector_env`` of
    two environments of ``kwargs``; and how many replies came through the blocks."""

    def make() -> gymnasium.Env[Any, Any]:
        return gymnasium.make(apfsa_mj.envs.ENV_ID, **kwargs)

    sync = gymnasium.vector.SyncVectorEnv([make, make])
    shared = make_vector_env(2, in_caller=in_caller, exchange="shared_memory", **kwargs)
    try:
        expected = steps(sync, count, actions)
        seen = steps(shared, count, actions)
        replies = _block_replies(shared)
    finally:
        sync.close()
        shared.close()
    return seen, expected, replies


def assert_same_steps(seen: list[Any], expected: list[Any]) -> None:
    """Two :func:`steps` results, step by step (the reset's infos too)."""
    assert len(seen) == len(expected)
    for k, (a, b) in enumerate(zip(seen, expected, strict=True)):
        if isinstance(a, tuple):
            _assert_same_observations(a[0], b[0], f"step {k}")
            assert a[1:] == b[1:], f"step {k}"
        elif k == 0:  # the reset's observations
            _assert_same_observations(a, b, "reset")
        else:
            assert a == b


def _assert_same_observations(a: Any, b: Any, where: str) -> None:
    if isinstance(a, dict):
        assert a.keys() == b.keys(), where
        for key in a:
            np.testing.assert_array_equal(a[key], b[key], where)
    else:
        np.testing.assert_array_equal(a, b, where)


@pytest.mark.parametrize("in_caller", [0, 1], ids=["all-in-workers", "one-in-caller"])
@pytest.mark.parametrize("step_info", ["lean", "full"])
def test_shared_memory_steps_give_the_episodes_of_a_sync_vector_env(
    in_caller: int, step_info: str
) -> None:
    """Observations, rewards, end flags and infos at every step, through an episode end
    and Gymnasium's autoreset, are those of ``SyncVectorEnv`` (the infos' arrays with
    their dtypes); with lean infos the steps under way came back through the shared
    block (the final step and the reset after it through the pipe), with full infos too,
    their numbers (through the pipe: the first step, whose layout the block's infos then
    follow, the final step, the reset after it and the step after that, of new
    layouts)."""
    seen, expected, replies = both_ways({**KWARGS, "config": {"step_info": step_info}}, 60,
                                        in_caller=in_caller)
    assert_same_steps(seen, expected)
    ends = [k for k, s in enumerate(seen) if isinstance(s, tuple) and any(s[3])]
    # The 2 s time limit: both episodes end once, and the next step resets them.
    assert len(ends) == 1 and ends[0] < len(seen) - 1
    worker_steps = 60 * (2 - in_caller)
    if step_info == "lean":
        assert replies == worker_steps - 2 * (2 - in_caller)  # the final step, the reset
    else:
        assert replies == worker_steps - 4 * (2 - in_caller)


@pytest.mark.parametrize("in_caller", [0, 1], ids=["all-in-workers", "one-in-caller"])
def test_episodes_that_end_at_different_steps_are_those_of_a_sync_vector_env(
    in_caller: int,
) -> None:
    """One environment climbs out of a low corridor while the other flies on to its
    time limit: the steps where one reply comes through the block and the other
    through the pipe (its final info, then its reset) batch as ``SyncVectorEnv``'s."""
    kwargs = {"scene": corridor(bounds=((0.0, 0.0, 0.0), (60.0, 20.0, 5.0))),
              "flight": {"time_limit_s": 2.0}, "config": {"step_info": "lean"}}
    actions = np.array([[0.0, 0.0, 3.0, 0.0], [1.0, 0.5, 0.0, 0.2]], dtype=np.float32)
    seen, expected, replies = both_ways(kwargs, 70, actions, in_caller)
    assert_same_steps(seen, expected)
    left = [k for k, s in enumerate(seen) if isinstance(s, tuple) and s[2][0]]
    timed_out = [k for k, s in enumerate(seen) if isinstance(s, tuple) and s[3][1]]
    assert len(left) >= 1 and len(timed_out) == 1 and left[0] < timed_out[0]
    assert replies > 50 * (2 - in_caller)


def test_dict_observations_go_through_the_pipe_and_batch_as_sync_vector_env_s() -> None:
    """A ``Dict`` observation does not fit a block: every reply comes through the pipe,
    and the batches are ``SyncVectorEnv``'s."""
    seen, expected, replies = both_ways(
        {**KWARGS, "observation": "dict", "config": {"step_info": "lean"}}, 20)
    assert replies == 0
    assert_same_steps(seen, expected)


def test_a_worker_s_error_in_a_step_is_raised_in_the_caller() -> None:
    """An exception inside a worker's step (here a broken setting) comes back as that
    exception from ``step``, as with Gymnasium's pipes, not as a hang."""
    envs = make_vector_env(2, exchange="shared_memory", config={"step_info": "lean"}, **KWARGS)
    try:
        envs.reset(seed=0)
        envs.step(ACTIONS)
        envs.set_attr("_ticks", "four")  # the next step compares "four" with an int
        with pytest.raises(TypeError):
            envs.step(ACTIONS)
    finally:
        envs.close(terminate=True)


def test_a_worker_killed_before_its_step_ends_it_with_an_error_not_a_hang() -> None:
    envs = make_vector_env(2, in_caller=1, exchange="shared_memory",
                           config={"step_info": "lean"}, **KWARGS)
    try:
        envs.reset(seed=0)
        envs.step(ACTIONS)
        process = envs.in_workers.processes[0]
        os.kill(process.pid, signal.SIGKILL)
        process.join(5.0)
        began = time.perf_counter()
        with pytest.raises(RuntimeError, match=r"worker 0 .* ended during a step"):
            envs.step(ACTIONS)
        assert time.perf_counter() - began < 5.0
    finally:
        envs.close(terminate=True)


def _cpu_s(pid: int) -> float:
    """User and system CPU time of process ``pid`` [s] (from /proc)."""
    with open(f"/proc/{pid}/stat", encoding="ascii") as stat:
        fields = stat.read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


@pytest.mark.skipif(not os.path.exists("/proc/self/stat"), reason="needs /proc")
def test_an_idle_worker_naps_instead_of_spinning() -> None:
    """While the caller does something else for a second, a worker waiting for its next
    step spins for ``spin_s`` and then naps: it uses a small part of its core."""
    envs = make_vector_env(2, exchange="shared_memory", spin_s=0.002,
                           config={"step_info": "lean"}, **KWARGS)
    try:
        envs.reset(seed=0)
        envs.step(ACTIONS)
        pids = [process.pid for process in envs.processes]
        before = [_cpu_s(pid) for pid in pids]
        time.sleep(1.0)
        used = [_cpu_s(pid) - b for pid, b in zip(pids, before, strict=True)]
        obs, *_ = envs.step(ACTIONS)  # and wakes up for the next step
    finally:
        envs.close()
    assert obs.shape == (2, 61)
    assert max(used) < 0.25, used  # a spinning worker would use about 1 s


def test_bad_exchange_settings_are_config_errors(monkeypatch: pytest.MonkeyPatch) -> None:
    with pytest.raises(ConfigError, match="exchange"):
        make_vector_env(2, exchange="carrier pigeon", **KWARGS)
    monkeypatch.setattr(shared_step.platform, "machine", lambda: "aarch64")
    with pytest.raises(ConfigError, match="x86"):
        make_vector_env(2, exchange="shared_memory", **KWARGS)
    with pytest.raises(ConfigError, match="x86"):
        shared_step.SharedStepVectorEnv([lambda: gymnasium.make(apfsa_mj.envs.ENV_ID, **KWARGS)])


def _info(step: int, t: float, scene: str = "forest:3") -> dict[str, Any]:
    """An info shaped as ForestNavEnv's full step info, with these numbers."""
    return {"t": t, "position": np.array([t, -t, 2.0]), "velocity": np.array([1.0, t, 0.0]),
            "reference_yaw": -t, "distance_to_goal_m": 10.0 - t, "scene": scene, "seed": 7,
            "step": step, "end_reason": None,
            "reward_terms": {"progress": 0.5 * t, "energy": -t, "goal": 0.0}}


def test_an_info_s_layout_carries_its_numbers_and_rebuilds_it_and_gymnasium_s_merge() -> None:
    """An info of floats, ints, float64 vectors, None, strings and dicts of them has a
    layout; its numbers and the layout rebuild it, and the infos of one layout merge
    as Gymnasium's ``_add_info`` merges them (arrays, dtypes, masks); anything else
    (bools, lists, numpy scalars, float32 or 2-D arrays, huge ints) has no layout, and
    a new string is a new layout."""
    infos = [_info(3, 0.25), _info(4, 1.5)]
    rows = []
    for info in infos:
        numbers: list[float] = []
        layout = shared_step.info_layout(info, numbers)
        assert layout is not None and len(numbers) == 14
        rebuilt = shared_step.info_of(layout, numbers)
        assert _plain(rebuilt) == _plain(info)
        assert type(rebuilt["step"]) is int and type(rebuilt["t"]) is float
        rows.append(numbers)
    vector = gymnasium.vector.SyncVectorEnv([lambda: gymnasium.make("CartPole-v1")] * 2)
    expected: dict[str, Any] = {}
    for k, info in enumerate(infos):
        expected = vector._add_info(expected, info, k)
    vector.close()
    merged = shared_step.merged_infos(layout, np.array(rows))
    assert list(merged) == list(expected)  # the keys and masks in Gymnasium's order
    assert _plain(merged) == _plain(expected)
    for bad in (True, [1.0], np.float64(1.0), np.zeros(3, np.float32), np.zeros((2, 2)),
                2**60):
        assert shared_step.info_layout({**infos[0], "extra": bad}, []) is None, bad
    assert shared_step.info_layout({"a": {"b": [1]}}, []) is None
    # More numbers than a block holds: no layout is kept, so such infos take the pipe.
    obs = np.zeros(3, dtype=np.float32)
    big = {"v": np.zeros(shared_step.INFO_NUMBERS + 1)}
    assert shared_step.info_layout(big, []) is not None
    assert shared_step._pipe_layout(((obs, 0.0, False, False, big), True)) is None
    fits = {"v": np.zeros(shared_step.INFO_NUMBERS)}
    assert shared_step._pipe_layout(((obs, 0.0, False, False, fits), True)) is not None
    assert shared_step.info_layout(_info(3, 0.25, "forest:4"), []) != layout


def test_full_infos_of_different_layouts_in_the_blocks_merge_as_gymnasium_s() -> None:
    """Two members of a family (their infos name different scenes: two layouts) step
    with full infos: the infos that both come through the blocks, of two layouts, are
    merged as ``SyncVectorEnv`` merges them."""
    kwargs = {"scene": "forest", "flight": {"time_limit_s": 1.0},
              "config": {"step_info": "full"}}
    seen, expected, replies = both_ways(kwargs, 30)
    assert_same_steps(seen, expected)
    assert replies >= 2 * 30 - 2 * 4
    scenes = seen[3][4]["scene"][2]  # (dtype, shape, values) of the step's infos
    assert scenes[0] != scenes[1] and scenes[0].startswith("forest:")
