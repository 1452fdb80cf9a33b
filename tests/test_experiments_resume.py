"""Tests of apfsa_mj.experiments.resume: preparing a bench and resuming from its folder."""

from __future__ import annotations

import dataclasses
import json
import shutil
from pathlib import Path
from typing import Any

import pytest

from apfsa_mj.cli import main
from apfsa_mj.experiments.resume import (
    config_hash,
    file_slugs,
    prepare_bench,
    read_runs,
    row_key,
)
from apfsa_mj.experiments.spec import BenchConfig, Task
from apfsa_mj.experiments.table import RUN_COLUMNS
from apfsa_mj.experiments.task import TaskRunner
from apfsa_mj.planners import resolve_params
from apfsa_mj.scenarios import get_scene
from tests.tiny_bench import PLANNERS, RUNS, SCENES, deterministic_view, read_csv, tiny_args


@pytest.fixture
def count_runs(monkeypatch: pytest.MonkeyPatch) -> list[Task]:
    """Record every run planned in this process (use --jobs 1)."""
    planned: list[Task] = []
    original = TaskRunner.run

    def counting(self: Any, task: Task) -> Any:
        planned.append(task)
        return original(self, task)

    monkeypatch.setattr(TaskRunner, "run", counting)
    return planned


def test_rerun_plans_nothing_and_keeps_the_rows(
    tiny: Path, tmp_path: Path, count_runs: list[Task]
) -> None:
    out = tmp_path / "copy"
    shutil.copytree(tiny, out)
    before = (out / "runs.csv").read_bytes()
    assert main(tiny_args(out, jobs=1)) == 0
    assert count_runs == []
    assert (out / "runs.csv").read_bytes() == before
    assert not (out / "stale-runs.csv").exists()


def test_changed_parameters_replan_only_that_planner(
    tiny: Path, tmp_path: Path, count_runs: list[Task]
) -> None:
    out = tmp_path / "copy"
    shutil.copytree(tiny, out)
    old = read_csv(out / "runs.csv")
    assert main(tiny_args(out, "--set", "apfsa.eta=2.0", jobs=1)) == 0
    assert sorted({t.planner for t in count_runs}) == ["apfsa"]
    assert len(count_runs) == len(SCENES) * RUNS
    new = read_csv(out / "runs.csv")
    assert len(new) == len(old)
    changed = [(a, b) for a, b in zip(old, new, strict=True) if a["planner"] == "apfsa"]
    assert all(a["config_hash"] != b["config_hash"] for a, b in changed)
    # The displaced rows are kept, and a bench asking for them again reuses them.
    stale = read_csv(out / "stale-runs.csv")
    assert sorted(r["config_hash"] for r in stale) == sorted(a["config_hash"] for a, _ in changed)
    count_runs.clear()
    assert main(tiny_args(out, jobs=1)) == 0
    assert count_runs == []
    assert read_csv(out / "runs.csv") == old


def test_cut_last_line_and_error_rows_are_run_again(
    tiny: Path, tmp_path: Path, count_runs: list[Task]
) -> None:
    out = tmp_path / "copy"
    shutil.copytree(tiny, out)
    text = (out / "runs.csv").read_text()
    lines = text.splitlines(keepends=True)
    erred = lines[1].split(",")
    erred[RUN_COLUMNS.index("reason")] = "error: RuntimeError: boom"
    # Row 1 becomes an error row; the last row is cut mid-line as by a kill.
    (out / "runs.csv").write_text("".join([lines[0], ",".join(erred), *lines[2:-1]])
                                  + lines[-1][:20])  # fmt: skip
    assert main(tiny_args(out, jobs=1)) == 0
    assert [(t.scenario, t.planner, t.seed) for t in count_runs] == [
        (SCENES[0], PLANNERS[0], 0),
        (SCENES[-1], PLANNERS[-1], RUNS - 1),
    ]
    assert deterministic_view(read_csv(out / "runs.csv")) == deterministic_view(
        read_csv(tiny / "runs.csv")
    )


def test_a_representative_run_without_its_path_file_is_run_again(
    tiny: Path, tmp_path: Path, count_runs: list[Task]
) -> None:
    out = tmp_path / "copy"
    shutil.copytree(tiny, out)
    path_file = out / "paths" / f"{SCENES[1]}__apfsa__0.json"
    kept = json.loads(path_file.read_text())
    path_file.unlink()
    assert main(tiny_args(out, jobs=1)) == 0
    assert [(t.scenario, t.planner, t.seed, t.representative) for t in count_runs] == [
        (SCENES[1], "apfsa", 0, True)
    ]
    again = json.loads(path_file.read_text())
    assert again["waypoints"] == kept["waypoints"]  # APF-SA is deterministic
    assert again["config_hash"] == kept["config_hash"] and again["path_verified"] is True


def test_prepared_tasks_hashes_and_reuse(tiny: Path) -> None:
    config = BenchConfig(scenarios=SCENES, planners=(*PLANNERS, "apfsa"), runs=RUNS + 1,
                         budget_s=0.1)  # fmt: skip
    plan = prepare_bench(config, tiny)
    assert plan.planners == list(PLANNERS)
    assert [t.key[:3] for t in plan.tasks] == [
        (s, p, k) for s in SCENES for p in PLANNERS for k in range(RUNS + 1)
    ]
    assert [t.representative for t in plan.tasks].count(True) == len(SCENES) * len(PLANNERS)
    # Seeds 0..RUNS-1 are in the folder; only the new seed is left to run.
    assert [t.seed for t in plan.todo] == [RUNS] * len(SCENES) * len(PLANNERS)
    assert set(plan.finished) == {row_key(r) for r in read_runs(tiny / "runs.csv")}
    assert plan.hashes[SCENES[0]]["apfsa"] == plan.tasks[RUNS + 1].config_hash
    assert plan.slugs == {s: s for s in SCENES}


def test_config_hash_covers_the_scene_parameters_and_the_flight() -> None:
    scene = get_scene("paper-local-minimum")
    params = resolve_params("apfsa", scene, {})
    digest = config_hash(scene, "apfsa", params, None)
    assert len(digest) == 12 and digest == config_hash(scene, "apfsa", params, None)
    moved = dataclasses.replace(scene, start=(1.0, *scene.start[1:]))
    assert config_hash(moved, "apfsa", params, None) != digest
    assert config_hash(scene, "apfsa", resolve_params("apfsa", scene, {"eta": 2.0}), None) != digest
    assert config_hash(scene, "apfsa", params, "track") != digest
    assert config_hash(scene, "apfsa", params, "auto") != config_hash(
        scene, "apfsa", params, "track"
    )
    renamed = dataclasses.replace(scene, name="other")  # the name is part of the content
    assert config_hash(renamed, "apfsa", params, None) != digest


def test_file_slugs_are_distinct_file_names() -> None:
    slugs = file_slugs(["forest:1", "forest_1", "a/b.json", "///"])
    assert slugs["forest:1"] == "forest_1" and slugs["a/b.json"] == "a_b.json"
    assert slugs["forest_1"].startswith("forest_1-") and slugs["///"] == "scene"
    assert len(set(slugs.values())) == 4


def test_foreign_runs_csv_is_refused(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "out"
    out.mkdir()
    (out / "runs.csv").write_text("a,b\n1,2\n")
    argv = ["bench", "--scenarios", "paper-local-minimum", "--planners", "apfsa",
            "--runs", "1", "--quiet", "--out", str(out)]  # fmt: skip
    assert main(argv) == 2
    assert "not a bench results file" in capsys.readouterr().err
    assert sorted(p.name for p in out.iterdir()) == ["runs.csv"]
