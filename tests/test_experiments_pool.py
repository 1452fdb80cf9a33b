"""Tests of apfsa_mj.experiments.pool: worker processes, stopping, signals, the journal."""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import pytest

from apfsa_mj.cli import main
from apfsa_mj.experiments.pool import Journal, run_tasks
from apfsa_mj.experiments.resume import read_runs
from apfsa_mj.experiments.spec import Task
from apfsa_mj.experiments.table import RUN_COLUMNS, write_runs
from apfsa_mj.scenarios import get_scene
from tests.tiny_bench import SCENES, deterministic_view, group_ends, read_csv


def tasks(n: int) -> list[Task]:
    return [Task("lm", "apfsa", seed, "h", {}, False, False) for seed in range(n)]


def test_in_process_runs_record_in_order_and_stop_between_runs() -> None:
    scenes = {"lm": get_scene("paper-local-minimum")}
    seen: list[tuple[int, str]] = []

    def record(task: Task, row: dict[str, str], path: dict[str, Any] | None) -> None:
        seen.append((task.seed, row["seed"]))

    assert run_tasks(scenes, tasks(3), 1, record, lambda: False) == (False, None)
    assert seen == [(0, "0"), (1, "1"), (2, "2")]
    seen.clear()
    assert run_tasks(scenes, tasks(3), 1, record, lambda: len(seen) >= 2) == (True, None)
    assert seen == [(0, "0"), (1, "1")]


def test_worker_processes_give_the_rows_of_the_calling_process() -> None:
    scenes = {"lm": get_scene("paper-local-minimum")}
    rows: dict[str, dict[int, dict[str, str]]] = {"here": {}, "pool": {}}
    for where, workers in (("here", 1), ("pool", 2)):

        def record(task: Task, row: dict[str, str], path: Any, where: str = where) -> None:
            rows[where][task.seed] = row

        assert run_tasks(scenes, tasks(3), workers, record, lambda: False) == (False, None)
    assert sorted(rows["pool"]) == [0, 1, 2]
    here = deterministic_view([rows["here"][k] for k in range(3)])
    assert deterministic_view([rows["pool"][k] for k in range(3)]) == here


def test_journal_appends_complete_rows(tmp_path: Path) -> None:
    path = write_runs(tmp_path / "runs.csv", [])
    journal = Journal(path)
    for seed in range(2):
        row = dict.fromkeys(RUN_COLUMNS, "")
        row.update(scenario="demo", planner="apfsa", seed=str(seed), reason="a, b")
        journal.append(row)
        assert [r["seed"] for r in read_runs(path)] == [str(k) for k in range(seed + 1)]
    journal.close()
    assert read_runs(path)[1]["reason"] == "a, b"


@pytest.mark.parametrize(("sig", "status"), [(signal.SIGTERM, 143), (signal.SIGINT, 130)])
def test_signal_keeps_finished_rows_and_resume_completes(
    tmp_path: Path, sig: signal.Signals, status: int
) -> None:
    args = [
        "bench", "--scenarios", ",".join(SCENES), "--planners", "apfsa,astar,rrt",
        "--runs", "6", "--jobs", "2", "--budget", "0.1", "--quiet", "--no-figures",
    ]  # fmt: skip
    total = len(SCENES) * 3 * 6
    out = tmp_path / "killed"
    proc = subprocess.Popen(
        [sys.executable, "-m", "apfsa_mj", *args, "--out", str(out)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,  # its own process group, as a shell job
    )
    runs_csv = out / "runs.csv"
    deadline = time.monotonic() + 60.0
    while time.monotonic() < deadline and proc.poll() is None:
        if runs_csv.exists() and len(runs_csv.read_text().splitlines()) >= 3:
            break
        time.sleep(0.02)
    # To the whole group, as Ctrl-C in a terminal: the workers must leave it to the parent.
    os.killpg(proc.pid, sig)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == status, err
    assert group_ends(proc.pid)
    assert len(err.strip().splitlines()) == 1 and sig.name in err
    partial = read_csv(runs_csv)
    assert 2 <= len(partial) < total
    summary = read_csv(out / "summary.csv")
    assert sum(int(s["runs"]) for s in summary) == len(partial)
    if sig != signal.SIGTERM:
        return
    assert main([*args, "--out", str(out)]) == 0
    resumed = read_csv(runs_csv)
    assert len(resumed) == total
    assert {(r["scenario"], r["planner"], r["seed"]): r for r in partial}.items() <= {
        (r["scenario"], r["planner"], r["seed"]): r for r in resumed
    }.items()
    reference = tmp_path / "reference"
    assert main([*args, "--out", str(reference)]) == 0
    expected = read_csv(reference / "runs.csv")
    assert sum(r["reproducible"] == "1" for r in expected) >= total - 6
    assert deterministic_view(resumed) == deterministic_view(expected)


def children(pid: int) -> list[int]:
    """Process ids whose parent is ``pid`` (from /proc)."""
    found = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[1]) == pid:
            found.append(int(stat.parent.name))
    return found


def cpu_seconds(pid: int) -> float:
    """CPU time (user + system) process ``pid`` has used [s] (0 once it is gone)."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return 0.0
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="needs /proc (Linux)")
def test_workers_die_with_a_parent_killed_by_sigkill(tmp_path: Path) -> None:
    """SIGKILL leaves the parent no time to end its workers: they must end on their own,
    at once, not when their 30 s RRT* runs finish."""
    out = tmp_path / "killed"
    proc = subprocess.Popen(
        [sys.executable, "-m", "apfsa_mj", "bench", "--scenarios", "paper-local-minimum",
         "--planners", "rrtstar", "--runs", "4", "--jobs", "2", "--budget", "30", "--quiet",
         "--no-figures", "--out", str(out)],
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
        start_new_session=True,
    )  # fmt: skip
    try:
        deadline = time.monotonic() + 120.0
        workers: list[int] = []
        while time.monotonic() < deadline and proc.poll() is None:
            workers = [p for p in children(proc.pid)
                       if "spawn_main" in Path(f"/proc/{p}/cmdline").read_text(errors="replace")]
            if len(workers) >= 2 and (out / "runs.csv").exists():
                break
            time.sleep(0.1)
        assert len(workers) >= 2, "the bench did not start its workers"
        # Kill the parent once the workers are well inside their runs (a worker still
        # starting would end anyway, at its first read of the parent's task queue).
        while time.monotonic() < deadline and min(cpu_seconds(w) for w in workers) < 4.0:
            time.sleep(0.2)
        assert min(cpu_seconds(w) for w in workers) >= 4.0
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=30)
        assert group_ends(proc.pid, timeout=10.0), "a worker outlived its killed parent"
    finally:
        if proc.poll() is None:
            proc.kill()
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, signal.SIGKILL)
