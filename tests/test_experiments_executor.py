"""Tests of apfsa_mj.experiments.executor: the executor choice and the local executor."""

from __future__ import annotations

import os
from typing import Any

import pytest

from apfsa_mj.exceptions import ConfigError
from apfsa_mj.experiments.executor import ExecutorConfig, LocalExecutor, open_executor
from apfsa_mj.experiments.pool import run_tasks
from apfsa_mj.experiments.spec import Task
from apfsa_mj.scenarios import get_scene
from tests.tiny_bench import deterministic_view


@pytest.mark.parametrize(
    ("settings", "message"),
    [
        ({"kind": "spark"}, "must be one of local, ray"),
        ({"ray_address": "auto"}, "needs the ray executor"),
        ({"kind": "ray", "ray_address": " "}, "address is empty"),
        ({"kind": "ray", "task_retries": -1}, "must be >= 0"),
        ({"kind": "ray", "task_retries": 101}, "must be <= 100"),
    ],
)
def test_bad_executor_settings_name_the_problem(settings: dict[str, Any], message: str) -> None:
    with pytest.raises(ConfigError, match=message):
        ExecutorConfig(**settings)


def test_the_local_executor_is_the_worker_pool_with_jobs_processes() -> None:
    assert open_executor(ExecutorConfig(), 3).workers == 3
    assert open_executor(ExecutorConfig(), 0).workers == max(1, os.cpu_count() or 1)
    local = open_executor(ExecutorConfig(), 2)
    assert (local.kind, local.address, local.retried) == ("local", None, 0)


def test_the_local_executor_records_what_the_pool_records_and_stops_like_it() -> None:
    scenes = {"lm": get_scene("paper-local-minimum")}
    tasks = [Task("lm", "apfsa", seed, "h", {}, False, False) for seed in range(3)]
    by_pool: list[dict[str, str]] = []
    by_executor: list[dict[str, str]] = []
    run_tasks(scenes, tasks, 1, lambda t, row, path: by_pool.append(row), lambda: False)
    outcome = LocalExecutor(1).run(
        scenes, tasks, lambda t, row, path: by_executor.append(row), lambda: False
    )
    assert (outcome.interrupted, outcome.failure) == (False, None)
    assert deterministic_view(by_executor) == deterministic_view(by_pool)
    assert [r["seed"] for r in by_executor] == ["0", "1", "2"]
    stopped: list[dict[str, str]] = []
    outcome = LocalExecutor(1).run(
        scenes, tasks, lambda t, row, path: stopped.append(row), lambda: len(stopped) >= 1
    )
    assert outcome.interrupted and len(stopped) == 1
