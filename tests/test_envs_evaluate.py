"""Evaluating a policy (``apfsa_mj.envs.evaluate``) with the bench's rows and statistics."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest

from apfsa_mj.envs.evaluate import (
    EpisodeProgress,
    EvaluationConfig,
    evaluate_policy,
    load_policy,
)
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


def test_a_rerun_reuses_the_finished_episodes_and_keeps_other_rows(
    scenes: tuple[str, str], tmp_path: Path
) -> None:
    out = tmp_path / "eval"
    one = EvaluationConfig(policy="tests.policies:straight", scenarios=(scenes[0],),
                           episodes=1, policy_kwargs={"speed": 5.0})
    seen: list[int] = []

    def durable(p: EpisodeProgress) -> None:
        # Each row is in runs.csv as soon as its episode ends (a kill keeps it).
        seen.append(len(read_runs(out / "runs.csv")))

    first = evaluate_policy(one, out=out, progress=durable)
    assert seen == [1] and first.reused == 0
    (row0,) = read_runs(out / "runs.csv")
    # More episodes of the same configuration: seed 0 is reused as written (its wall
    # time included), only seed 1 is flown.
    two = dataclasses.replace(one, episodes=2)
    again = evaluate_policy(two, out=out)
    assert again.reused == 1 and len(again.rows) == 2
    rows = read_runs(out / "runs.csv")
    assert rows[0] == row0 and rows[1]["seed"] == "1" and rows[1]["success"] == "1"
    # Another configuration in the same folder: the earlier rows are kept aside, not lost,
    # and come back when that configuration is asked for again.
    faster = dataclasses.replace(one, policy_kwargs={"speed": 4.0})
    other = evaluate_policy(faster, out=out)
    assert other.reused == 0 and read_runs(out / "runs.csv")[0]["config_hash"] != row0[
        "config_hash"]
    assert read_runs(out / "stale-runs.csv") == rows
    back = evaluate_policy(two, out=out)
    assert back.reused == 2 and read_runs(out / "runs.csv") == rows
    # Where the episodes are recorded is not part of the key.
    recorded = dataclasses.replace(two, env_kwargs={"record_dir": str(tmp_path / "episodes")})
    assert evaluate_policy(recorded, out=out).reused == 2


def test_an_edited_scene_file_is_flown_again(tmp_path: Path) -> None:
    scene = tmp_path / "open.json"
    save_scene(corridor(name="open"), scene)
    config = EvaluationConfig(policy="tests.policies:straight", scenarios=(str(scene),),
                              episodes=1, policy_kwargs={"speed": 5.0})
    evaluate_policy(config, out=tmp_path / "eval")
    save_scene(corridor(name="open", goal=(45.0, 10.0, 3.0)), scene)
    assert evaluate_policy(config, out=tmp_path / "eval").reused == 0


def test_error_rows_are_flown_again(scenes: tuple[str, str], tmp_path: Path) -> None:
    config = EvaluationConfig(policy="tests.policies:crashing", scenarios=(scenes[0],),
                              episodes=1)
    assert evaluate_policy(config, out=tmp_path).errors == 1
    again = evaluate_policy(config, out=tmp_path)
    assert again.reused == 0 and again.errors == 1
