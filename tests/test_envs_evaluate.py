"""Evaluating a policy (``apfsa_mj.envs.evaluate``) with the bench's rows and statistics."""

from __future__ import annotations

from pathlib import Path

import pytest

from apfsa_mj.envs.evaluate import EvaluationConfig, evaluate_policy, load_policy
from apfsa_mj.exceptions import ConfigError
from apfsa_mj.experiments.resume import read_runs
from apfsa_mj.experiments.summary import summarize
from apfsa_mj.experiments.table import RUN_COLUMNS, SUMMARY_COLUMNS
from apfsa_mj.scene import Cylinder, save_scene
from tests.flight import corridor


@pytest.fixture(scope="module")
def scenes(tmp_path_factory: pytest.TempPathFactory) -> tuple[str, str]:
    """Two scene files: an open corridor and one with a tree on the line."""
    folder = tmp_path_factory.mktemp("scenes")
    open_file, tree_file = folder / "open.json", folder / "tree.json"
    save_scene(corridor(name="open"), open_file)
    save_scene(corridor(name="tree", cylinders=(
        Cylinder(center=(30.0, 10.0), radius=1.5, height=10.0),)), tree_file)
    return str(open_file), str(tree_file)


def test_rows_and_summary_are_the_bench_s(scenes: tuple[str, str], tmp_path: Path) -> None:
    open_file, tree_file = scenes
    config = EvaluationConfig(
        policy="tests.policies:straight",
        scenarios=(open_file, tree_file),
        episodes=2,
        policy_kwargs={"speed": 4.0},
        env_kwargs={"flight": {"time_limit_s": 40.0}},
    )
    done: list[int] = []
    outcome = evaluate_policy(config, out=tmp_path / "eval", progress=lambda p: done.append(p.done))
    assert done == [1, 2, 3, 4] and not outcome.interrupted and outcome.errors == 0
    rows = read_runs(tmp_path / "eval" / "runs.csv")
    assert [(r["scenario"], r["seed"]) for r in rows] == [
        (open_file, "0"), (open_file, "1"), (tree_file, "0"), (tree_file, "1")]
    assert all(set(r) == set(RUN_COLUMNS) for r in rows)
    open_rows, tree_rows = rows[:2], rows[2:]
    assert all(r["success"] == r["path_verified"] == r["reached"] == "1" for r in open_rows)
    assert all(r["reason"] == "reached goal" and r["planner"] == "straight" for r in open_rows)
    assert all(r["collided"] == "1" and r["success"] == "0" for r in tree_rows)
    assert all(r["end_reason"] == "collision" for r in tree_rows)
    length = float(open_rows[0]["length_m"])
    assert length == pytest.approx(50.0, rel=0.03)
    assert float(open_rows[0]["energy_j"]) == pytest.approx(40.0 * length, rel=1e-5)
    summary = {s["scenario"]: s for s in outcome.summary}
    assert summary == {s["scenario"]: s for s in summarize(rows, config.scenarios, ["straight"])}
    assert summary[open_file]["success_rate"] == 1.0
    assert summary[open_file]["collision_free_rate"] == 1.0
    assert summary[tree_file]["success_rate"] == 0.0
    assert summary[tree_file]["collision_free_rate"] == 0.0
    header = (tmp_path / "eval" / "summary.csv").read_text().splitlines()[0]
    assert header == ",".join(SUMMARY_COLUMNS)
    md = (tmp_path / "eval" / "summary.md").read_text()
    assert "| 100% | 100% |" in md and f"{40.0 * length:.0f}" in md


def test_a_failing_policy_is_an_error_row(scenes: tuple[str, str]) -> None:
    config = EvaluationConfig(policy="tests.policies:crashing", scenarios=(scenes[0],),
                              episodes=2)
    outcome = evaluate_policy(config)
    assert outcome.errors == 2
    assert all(r["reason"].startswith("error: RuntimeError: policy broke") for r in outcome.rows)
    assert outcome.summary[0]["errors"] == 2


def test_stop_keeps_the_finished_episodes(scenes: tuple[str, str], tmp_path: Path) -> None:
    finished: list[int] = []

    def stop() -> bool:
        return len(finished) >= 1

    config = EvaluationConfig(policy="tests.policies:straight", scenarios=(scenes[0],),
                              episodes=3, policy_kwargs={"speed": 5.0})
    outcome = evaluate_policy(config, out=tmp_path, progress=lambda p: finished.append(p.done),
                              stop=stop)
    assert outcome.interrupted and len(outcome.rows) == 1
    assert len(read_runs(tmp_path / "runs.csv")) == 1


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("no_colon", "MODULE:CALLABLE"),
        ("no_such_module_xyz:f", "cannot import"),
        ("tests.policies:missing", "no attribute"),
        ("tests.policies:NOT_CALLABLE", "not callable"),
    ],
)
def test_bad_policy_names(text: str, message: str) -> None:
    with pytest.raises(ConfigError, match=message):
        load_policy(text)


def test_bad_configurations_fail_before_any_episode(scenes: tuple[str, str],
                                                    tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="episodes"):
        EvaluationConfig(policy="tests.policies:straight", scenarios=(scenes[0],), episodes=0)
    with pytest.raises(ConfigError, match="unexpected keyword"):
        evaluate_policy(EvaluationConfig(policy="tests.policies:straight",
                                         scenarios=(scenes[0],), policy_kwargs={"sped": 1}),
                        out=tmp_path / "x")
    with pytest.raises(ConfigError, match="observation"):
        evaluate_policy(EvaluationConfig(policy="tests.policies:straight",
                                         scenarios=(scenes[0],),
                                         env_kwargs={"observation": "pixels"}),
                        out=tmp_path / "y")
    assert not (tmp_path / "x").exists() and not (tmp_path / "y").exists()
