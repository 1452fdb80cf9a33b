"""``apfsa-mj evaluate-policy``: the command line around ``apfsa_mj.envs.evaluate``."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from apfsa_mj.cli import main
from apfsa_mj.experiments.resume import read_runs
from apfsa_mj.scene import save_scene
from tests.flight import corridor


@pytest.fixture(scope="module")
def scene_file(tmp_path_factory: pytest.TempPathFactory) -> str:
    path = tmp_path_factory.mktemp("scene") / "open.json"
    save_scene(corridor(name="open"), path)
    return str(path)


def test_expert_evaluation_writes_the_bench_files(
    scene_file: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "eval"
    status = main(["evaluate-policy", "apfsa_mj.envs:GuidancePolicy", "--scenarios", scene_file,
                   "--episodes", "1", "--set", "planner=apfsa-plus", "--env-set",
                   "observe.lidar.azimuths=8", "--gust", "0.5", "--out", str(out),
                   "--record", str(tmp_path / "episodes")])
    assert status == 0
    (row,) = read_runs(out / "runs.csv")
    assert row["planner"] == "GuidancePolicy" and row["success"] == "1"
    manifest = json.loads((out / "evaluation.json").read_text())
    assert manifest["policy_kwargs"] == {"planner": "apfsa-plus"}
    assert manifest["env_kwargs"]["disturbances"] == {"wind": {"gust": 0.5}}
    (episode,) = (tmp_path / "episodes").iterdir()
    metrics = json.loads((episode / "metrics.json").read_text())
    assert metrics["disturbances"]["summary"] != "none"
    assert float(row["length_m"]) == pytest.approx(metrics["flown_length_m"], abs=1e-6)
    printed = capsys.readouterr().out
    assert f"{scene_file} | 1 | 100% | 100% |" in printed


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["nope_module_q:f"], "cannot import"),
        (["apfsa_mj.envs:GuidancePolicy", "--set", "planner=rrt"], "cannot guide online"),
        (["apfsa_mj.envs:GuidancePolicy", "--env-set", "action=motors"], "velocity actions"),
        (["apfsa_mj.envs:GuidancePolicy", "--env-set", "reward.nope=1"], "nope"),
        (["apfsa_mj.envs:GuidancePolicy", "--scenarios", "nowhere-scene"], "nowhere-scene"),
        (["apfsa_mj.envs:GuidancePolicy", "--episodes", "0"], "episodes"),
        (["apfsa_mj.envs:GuidancePolicy", "--gust", "-1"], "gust"),
    ],
)
def test_bad_input_is_one_line_and_exit_2(
    args: list[str], message: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "never"
    assert main(["evaluate-policy", *args, "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("apfsa-mj") and message in err[0]
    assert not out.exists()
