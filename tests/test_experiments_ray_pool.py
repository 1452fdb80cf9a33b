"""Tests of apfsa_mj.experiments.ray_pool (``--executor ray``) on a local 2-CPU Ray instance.

The same sweep gives the same rows as the local pool (bench and robustness); a killed
Ray worker costs only its run (retried, or an error row when out of tries); a killed
driver keeps every finished row and the rerun resumes without duplicates; a SIGTERM to
the process group stops in order. One Ray instance serves the module (the tests share
one pytest-xdist worker: ``xdist_group``); drivers in subprocesses join it by address.
"""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from apfsa_mj.cli import main
from apfsa_mj.experiments import ray_pool
from apfsa_mj.experiments.bench import BenchProgress, run_bench
from apfsa_mj.experiments.executor import ExecutorConfig
from apfsa_mj.experiments.resume import prepare_bench
from apfsa_mj.experiments.spec import BenchConfig, Task
from apfsa_mj.experiments.task import TaskRunner
from apfsa_mj.scenarios import get_scene
from tests.tiny_bench import PLANNERS, RUNS, SCENES, deterministic_view, group_ends, read_csv
from tests.tiny_bench import tiny_args as tiny_bench_args

# A log line of Ray's C++ backend: "[YYYY-MM-DD hh:mm:ss,ms LEVEL pid tid] file.cc:line: ..."
RAY_LOG_LINE = re.compile(r"^\[\d{4}-\d\d-\d\d [\d:,]+ [DIWEF] \d+ \d+\] \w+\.cc:\d+:")

pytestmark = pytest.mark.xdist_group("ray")
os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")  # no network here, nor prompts

TINY_TOTAL = len(SCENES) * len(PLANNERS) * RUNS
# Seconds a Ray worker needs to pick up a task, or a driver to start; generous for CI.
PATIENCE_S = 120.0


@pytest.fixture(scope="module")
def cluster() -> Iterator[str]:
    """A local Ray instance of 2 CPUs in this process; yields its address."""
    import ray

    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False,
             logging_level="WARNING")  # fmt: skip
    try:
        yield str(ray.get_runtime_context().gcs_address)
    finally:
        ray.shutdown()


def strip_times(rows: list[dict[str, str]]) -> list[dict[str, str]]:
    """summary.csv rows without the planning-time columns."""
    return [{k: v for k, v in r.items() if "time" not in k} for r in rows]


def path_documents(folder: Path) -> dict[str, Any]:
    """The stored paths of a bench, without their wall-clock times."""
    docs = {}
    for file in sorted((folder / "paths").iterdir()):
        doc = json.loads(file.read_text())
        doc.pop("planning_time_s")
        docs[file.name] = doc
    return docs


def task_workers() -> list[int]:
    """PIDs of this instance's Ray workers running a sweep's task right now."""
    found = []
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            title = Path(f"/proc/{entry}/cmdline").read_bytes()
            parent = int(Path(f"/proc/{entry}/stat").read_text().rsplit(")", 1)[1].split()[1])
            raylet = int(Path(f"/proc/{parent}/stat").read_text().rsplit(")", 1)[1].split()[1])
        except (OSError, ValueError, IndexError):
            continue
        # Ray titles a worker after the task it runs; its parent is the raylet that
        # this test process started.
        if title.startswith(b"ray::run_bench_task") and raylet == os.getpid():
            found.append(int(entry))
    return found


class WorkerKiller(threading.Thread):
    """Kills (SIGKILL) the first Ray worker seen running a task once ``armed`` is set."""

    def __init__(self) -> None:
        super().__init__(daemon=True)
        self.killed: list[int] = []
        self.armed = threading.Event()
        self.done = threading.Event()

    def run(self) -> None:
        deadline = time.monotonic() + PATIENCE_S
        self.armed.wait(PATIENCE_S)
        while not self.done.is_set() and time.monotonic() < deadline:
            pids = task_workers()
            if pids and pids[0] in task_workers():  # still on a task: kill it mid-run
                os.kill(pids[0], signal.SIGKILL)
                self.killed.append(pids[0])
                return
            time.sleep(0.02)


def test_a_bench_on_ray_writes_the_files_of_the_local_pool(
    cluster: str, tiny: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "ray"
    args = [a for a in tiny_bench_args(out, "--executor", "ray") if a != "--quiet"]
    assert main(args) == 0
    err = capsys.readouterr().err
    assert "ray: 2 workers" in err  # the progress line names Ray's workers
    assert deterministic_view(read_csv(out / "runs.csv")) == deterministic_view(
        read_csv(tiny / "runs.csv")
    )
    assert strip_times(read_csv(out / "summary.csv")) == strip_times(read_csv(tiny / "summary.csv"))
    assert path_documents(out) == path_documents(tiny)
    maps = sorted(p.name for p in (tiny / "figures").glob("map__*.png"))
    assert len(maps) == len(SCENES)
    for name in maps:  # the path maps, drawn from the same rows and paths, are identical
        assert (out / "figures" / name).read_bytes() == (tiny / "figures" / name).read_bytes()
    assert sorted(p.name for p in (out / "figures").iterdir()) == sorted(
        p.name for p in (tiny / "figures").iterdir()
    )
    manifest = json.loads((out / "bench.json").read_text())
    assert manifest["executor"] == {"kind": "ray", "address": cluster, "workers": 2}
    assert "executor" not in json.loads((tiny / "bench.json").read_text())


FLOWN = BenchConfig(scenarios=("paper-unreachable-target",), planners=PLANNERS, runs=RUNS,
                    jobs=2, fly=True, figures=False)  # fmt: skip


def test_a_flown_bench_survives_a_killed_worker_with_one_retry_and_equals_local(
    cluster: str, tmp_path: Path
) -> None:
    local = run_bench(prepare_bench(FLOWN, tmp_path / "local"))
    assert local.errors == 0 and local.executor == "local"
    seen: list[BenchProgress] = []
    killer = WorkerKiller()

    def progress(p: BenchProgress) -> None:
        seen.append(p)
        if p.done >= RUNS:  # APF's quick runs are done: the workers are flying now
            killer.armed.set()

    killer.start()
    try:
        on_ray = run_bench(
            prepare_bench(FLOWN, tmp_path / "ray"),
            progress=progress,
            executor=ExecutorConfig(kind="ray", task_retries=2),
        )
    finally:
        killer.done.set()
        killer.join()
    assert len(killer.killed) == 1
    assert on_ray.retried == 1 and on_ray.errors == 0 and not on_ray.interrupted
    assert (on_ray.executor, on_ray.workers) == ("ray", 2)
    assert {(p.executor, p.workers) for p in seen} == {("ray", 2)}
    rows = read_csv(tmp_path / "ray" / "runs.csv")
    assert len(rows) == len(local.rows) == len(PLANNERS) * RUNS
    assert sum(r["flown"] == "1" for r in rows) >= 2 * RUNS  # apfsa and astar fly
    assert deterministic_view(rows) == deterministic_view(read_csv(tmp_path / "local" / "runs.csv"))


def test_a_run_whose_worker_dies_on_every_try_is_an_error_row_that_the_rerun_retries(
    cluster: str, tmp_path: Path
) -> None:
    config = BenchConfig(scenarios=("paper-local-minimum",), planners=("astar",), runs=3,
                         jobs=2, figures=False)  # fmt: skip
    out = tmp_path / "bench"
    killer = WorkerKiller()
    killer.armed.set()  # every run plans A* for a second or so
    killer.start()
    try:
        first = run_bench(prepare_bench(config, out), executor=ExecutorConfig("ray", None, 0))
    finally:
        killer.done.set()
        killer.join()
    assert len(killer.killed) == 1
    assert first.retried == 0 and first.errors == 1 and len(first.rows) == 3
    (bad,) = [r for r in read_csv(out / "runs.csv") if r["reason"].startswith("error:")]
    assert "WorkerCrashedError" in bad["reason"] and "worker process died once" in bad["reason"]
    assert bad["success"] == "0" and bad["straight_line_m"]
    again = run_bench(prepare_bench(config, out), executor=ExecutorConfig("ray"))
    assert (again.new, again.reused, again.errors) == (1, 2, 0)
    assert [r["seed"] for r in read_csv(out / "runs.csv")] == ["0", "1", "2"]


def test_a_killed_driver_keeps_its_rows_and_the_rerun_resumes_without_duplicates(
    cluster: str, tiny: Path, tmp_path: Path
) -> None:
    out = tmp_path / "killed"
    args = tiny_bench_args(out, "--executor", "ray", "--ray-address", cluster, "--no-figures")
    proc = subprocess.Popen([sys.executable, "-m", "apfsa_mj", *args],
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)  # fmt: skip
    runs_csv = out / "runs.csv"
    deadline = time.monotonic() + PATIENCE_S
    while time.monotonic() < deadline and proc.poll() is None:
        if runs_csv.exists() and len(runs_csv.read_text().splitlines()) >= 4:
            break
        time.sleep(0.02)
    proc.kill()  # SIGKILL: no chance to write anything more
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == -signal.SIGKILL, err
    partial = read_csv(runs_csv)
    assert 3 <= len(partial) < TINY_TOTAL
    deadline = time.monotonic() + 30.0  # Ray ends the dead driver's tasks
    while task_workers() and time.monotonic() < deadline:
        time.sleep(0.1)
    assert not task_workers()
    assert main(tiny_bench_args(out, "--executor", "ray", "--no-figures")) == 0
    resumed = read_csv(runs_csv)
    keys = [(r["scenario"], r["planner"], r["seed"]) for r in resumed]
    assert len(keys) == len(set(keys)) == TINY_TOTAL
    assert all(r in resumed for r in partial)  # the killed driver's rows are reused as they were
    assert deterministic_view(resumed) == deterministic_view(read_csv(tiny / "runs.csv"))


def test_sigterm_to_the_group_stops_a_bench_on_its_own_ray_instance_in_order(
    cluster: str, tiny: Path, tmp_path: Path
) -> None:
    out = tmp_path / "stopped"
    args = tiny_bench_args(out, "--executor", "ray", "--no-figures")  # starts its own instance
    proc = subprocess.Popen([sys.executable, "-m", "apfsa_mj", *args],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)  # fmt: skip
    runs_csv = out / "runs.csv"
    deadline = time.monotonic() + PATIENCE_S
    while time.monotonic() < deadline and proc.poll() is None:
        if runs_csv.exists() and len(runs_csv.read_text().splitlines()) >= 3:
            break
        time.sleep(0.02)
    # To the whole group, as a shell stops a job: Ray's own processes get it too.
    os.killpg(proc.pid, signal.SIGTERM)
    _, err = proc.communicate(timeout=PATIENCE_S)
    # The signal also ends the local instance's raylet. When the driver's own handler
    # runs first (most of the time) the bench stops in order: 143 and one line. On a
    # loaded machine Ray's core worker in the driver can see its raylet gone first and
    # end the process itself with status 1 (Ray's behaviour, not ours). Either way the
    # finished rows are kept and the rerun completes them.
    assert proc.returncode in (143, 1), err
    assert group_ends(proc.pid, timeout=30.0)
    partial = read_csv(runs_csv)
    assert 2 <= len(partial) < TINY_TOTAL
    if proc.returncode == 143:  # stopped in order: one line, summaries of those rows
        # Ray's own C++ backend may log to stderr as the group's signal reaches its
        # workers ("[2026-12-16 21:25:33,460 E ...] core_worker.cc:609: ... lost
        # objects"); the bench's own words are one line.
        ours = [line for line in err.strip().splitlines() if not RAY_LOG_LINE.match(line)]
        assert len(ours) == 1 and "SIGTERM" in ours[0], err
        assert sum(int(s["runs"]) for s in read_csv(out / "summary.csv")) == len(partial)
    assert main(tiny_bench_args(out, "--executor", "ray", "--no-figures")) == 0
    assert deterministic_view(read_csv(runs_csv)) == deterministic_view(read_csv(tiny / "runs.csv"))


def test_ctrl_c_on_a_driver_of_a_cluster_cancels_its_runs_and_exits_130(
    cluster: str, tmp_path: Path
) -> None:
    out = tmp_path / "interrupted"
    args = tiny_bench_args(out, "--executor", "ray", "--ray-address", cluster, "--no-figures")
    proc = subprocess.Popen([sys.executable, "-m", "apfsa_mj", *args],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)  # fmt: skip
    runs_csv = out / "runs.csv"
    deadline = time.monotonic() + PATIENCE_S
    while time.monotonic() < deadline and proc.poll() is None:
        if runs_csv.exists() and len(runs_csv.read_text().splitlines()) >= 3:
            break
        time.sleep(0.02)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=PATIENCE_S)
    assert proc.returncode == 130, err
    assert len(err.strip().splitlines()) == 1 and "SIGINT" in err, err
    assert 2 <= len(read_csv(runs_csv)) < TINY_TOTAL
    deadline = time.monotonic() + 30.0  # the runs it had in flight on the cluster end
    while task_workers() and time.monotonic() < deadline:
        time.sleep(0.1)
    assert not task_workers()


ROBUSTNESS = [
    "robustness", "--scenarios", "paper-unreachable-target", "--planners", "apfsa",
    "--runs", "1", "--jobs", "2", "--wind", "0,6", "--noise", "none", "--motor", "none",
    "--no-combined", "--quiet",
]  # fmt: skip


def test_robustness_on_ray_equals_the_local_sweep(
    cluster: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    local, on_ray = tmp_path / "local", tmp_path / "ray"
    assert main([*ROBUSTNESS, "--out", str(local)]) == 0
    assert main([*ROBUSTNESS, "--out", str(on_ray), "--executor", "ray"]) == 0
    assert "on ray: 2 workers" in capsys.readouterr().out
    runs = read_csv(on_ray / "runs.csv")
    assert len(runs) == 2 and all(r["flown"] == "1" for r in runs)
    assert deterministic_view(runs) == deterministic_view(read_csv(local / "runs.csv"))
    for name in ("robustness.csv", "robustness.md"):
        assert (on_ray / name).read_text() == (local / name).read_text(), name


def test_the_scenes_are_put_once_and_each_worker_fetches_them_once(
    cluster: str, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import ray

    puts: list[Any] = []
    real_put = ray.put

    def counting_put(value: Any, **kwargs: Any) -> Any:
        puts.append(value)
        return real_put(value, **kwargs)

    monkeypatch.setattr(ray, "put", counting_put)
    config = BenchConfig(scenarios=("paper-local-minimum", "paper-unreachable-target"),
                         planners=("apf",), runs=4, jobs=2, figures=False)  # fmt: skip
    outcome = run_bench(prepare_bench(config, tmp_path / "bench"), executor=ExecutorConfig("ray"))
    assert len(outcome.rows) == 8 and outcome.errors == 0
    assert len(puts) == 1 and set(puts[0]) == set(config.scenarios)

    # The task side, here in the driver: the first task of a sweep fetches the scenes,
    # the next ones reuse them (and the planners); a new sweep's scenes replace them.
    fetched: list[Any] = []
    real_get = ray.get

    def counting_get(ref: Any, **kwargs: Any) -> Any:
        fetched.append(ref)
        return real_get(ref, **kwargs)

    monkeypatch.setattr(ray, "get", counting_get)
    monkeypatch.setattr(ray_pool, "_RUNNER", {})
    scenes = {"lm": get_scene("paper-local-minimum")}
    first, second = [real_put(scenes)], [real_put(scenes)]
    tasks = [Task("lm", "apf", seed, "h", {}, False, False) for seed in range(3)]
    rows = [ray_pool.run_bench_task(first, t)[0] for t in tasks]
    assert len(fetched) == 1
    assert [r["seed"] for r in rows] == ["0", "1", "2"]
    assert rows == [TaskRunner(scenes).run(t)[0] | {"planning_time_s": r["planning_time_s"]}
                    for t, r in zip(tasks, rows, strict=True)]  # fmt: skip
    ray_pool.run_bench_task(second, tasks[0])
    assert len(fetched) == 2 and list(ray_pool._RUNNER) == [second[0].hex()]
