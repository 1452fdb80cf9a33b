"""Tests of apfsa_mj.experiments.bench (``apfsa-mj bench``): the files a bench writes."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import pytest

from apfsa_mj.cli import main
from apfsa_mj.experiments.bench import run_bench
from apfsa_mj.experiments.resume import prepare_bench
from apfsa_mj.experiments.spec import BenchConfig
from apfsa_mj.scenarios import resolve_scene
from tests.tiny_bench import EXPECTED_COLUMNS, FLIGHT, PLANNERS, RUNS, SCENES, read_csv


def test_tiny_bench_writes_every_row_in_order(tiny: Path) -> None:
    with (tiny / "runs.csv").open(encoding="utf-8") as handle:
        assert next(csv.reader(handle)) == EXPECTED_COLUMNS
    rows = read_csv(tiny / "runs.csv")
    expected = [(s, p, str(k)) for s in SCENES for p in PLANNERS for k in range(RUNS)]
    assert [(r["scenario"], r["planner"], r["seed"]) for r in rows] == expected
    for row in rows:
        assert row["flown"] == "0" and all(row[c] == "" for c in FLIGHT)
        assert row["success"] in ("0", "1") and row["path_verified"] in ("0", "1")
        straight = resolve_scene(row["scenario"]).straight_line_length
        assert float(row["straight_line_m"]) == pytest.approx(straight, abs=1e-6)
        assert not row["reason"].startswith("error:")
        if row["success"] == "1":
            assert row["reason"] == "reached goal" and row["path_verified"] == "1"
            assert float(row["length_m"]) >= float(row["straight_line_m"]) - 1e-6
    # One configuration hash per scenario and planner.
    hashes = {(r["scenario"], r["planner"]): r["config_hash"] for r in rows}
    assert len(set(hashes.values())) == len(SCENES) * len(PLANNERS)
    # APF-SA leaves the local minimum that stops classic APF, as in the paper.
    by = {(r["scenario"], r["planner"], r["seed"]): r for r in rows}
    assert by[("paper-local-minimum", "apfsa", "0")]["success"] == "1"
    assert by[("paper-local-minimum", "apf", "0")]["success"] == "0"
    summary = read_csv(tiny / "summary.csv")
    assert [(s["scenario"], s["planner"]) for s in summary] == [
        (s, p) for s in SCENES for p in PLANNERS
    ]
    assert (tiny / "summary.md").read_text().count(f"| apfsa | {RUNS} |") == len(SCENES)
    paths = sorted(p.name for p in (tiny / "paths").iterdir())
    assert paths == sorted(f"{s}__{p}__0.json" for s in SCENES for p in PLANNERS)
    manifest = json.loads((tiny / "bench.json").read_text())
    assert manifest["scenarios"] == list(SCENES) and manifest["runs"] == RUNS
    assert manifest["params"][SCENES[0]]["astar"]["cell_m"] > 0


@pytest.mark.parametrize(
    "extra",
    [
        ["--planners", "apfsa,nope"],
        ["--planners", "apfsa,,astar"],
        ["--scenarios", "paper-complex,nowhere"],
        ["--scenarios", "forest:3-1"],
        ["--scenarios", "missing/scene.json"],
        ["--runs", "0"],
        ["--jobs", "-1"],
        ["--jobs", "x"],
        ["--budget", "0"],
        ["--set", "rrt.range_m=2"],
        ["--set", "apfsa.no_such_param=2"],
        ["--set", "apfsa.eta=abc"],
        ["--set", "eta=2"],
        ["--out", "FILE"],
    ],
)
def test_bad_arguments_exit_2_with_one_line_and_write_nothing(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], extra: list[str]
) -> None:
    marker = tmp_path / "a-file"
    marker.write_text("keep")
    out = tmp_path / "out"
    argv = ["bench", "--scenarios", "paper-local-minimum", "--planners", "apfsa",
            "--runs", "2", "--quiet", "--out", str(out)]  # fmt: skip
    argv += [str(marker) if e == "FILE" else e for e in extra]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and err.startswith("apfsa-mj: "), err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a-file"]
    assert marker.read_text() == "keep"


def test_figures_are_png_files_of_real_size(tiny: Path) -> None:
    for scene in SCENES:
        for kind in ("map", "performance"):
            data = (tiny / "figures" / f"{kind}__{scene}.png").read_bytes()
            assert data[:8] == b"\x89PNG\r\n\x1a\n"
            assert len(data) > 20_000


def test_a_bench_stopped_before_its_first_run_writes_empty_results(tmp_path: Path) -> None:
    config = BenchConfig(scenarios=SCENES, planners=PLANNERS, runs=RUNS, jobs=1)
    plan = prepare_bench(config, tmp_path / "out")
    assert not (tmp_path / "out").exists()  # preparing writes nothing
    outcome = run_bench(plan, stop=lambda: True)
    assert outcome.interrupted and outcome.rows == () and outcome.new == 0
    assert outcome.total == len(SCENES) * len(PLANNERS) * RUNS
    assert (tmp_path / "out" / "runs.csv").read_text().splitlines() == [",".join(EXPECTED_COLUMNS)]
    assert read_csv(tmp_path / "out" / "summary.csv") == []
    assert not (tmp_path / "out" / "figures").exists()  # figures are skipped when stopped
    manifest = json.loads((tmp_path / "out" / "bench.json").read_text())
    assert manifest["seeds"] == dict.fromkeys(PLANNERS, RUNS) and manifest["fly_mode"] is None


def test_budgets_run_every_anytime_planner_at_each_budget(tmp_path: Path) -> None:
    out = tmp_path / "budgets"
    args = ["bench", "--scenarios", "paper-unreachable-target", "--planners",
            "apfsa,rrt,rrtstar", "--runs", "2", "--jobs", "1", "--budgets", "0.05,0.1",
            "--budget", "0.2", "--out", str(out), "--quiet"]  # fmt: skip
    assert main(args) == 0
    rows = read_csv(out / "runs.csv")
    labels = [r["label"] for r in rows]
    assert labels == ["apfsa"] * 2 + ["rrt"] * 2 + ["rrtstar@0.05s"] * 2 + ["rrtstar@0.1s"] * 2
    budgets = {r["label"]: r["budget_s"] for r in rows}
    # The anytime planner runs at each budget; RRT (not anytime) once, at --budget.
    assert budgets == {"apfsa": "", "rrt": "0.200000", "rrtstar@0.05s": "0.050000",
                       "rrtstar@0.1s": "0.100000"}  # fmt: skip
    assert len({r["config_hash"] for r in rows if r["planner"] == "rrtstar"}) == 2
    summary = read_csv(out / "summary.csv")
    assert [s["label"] for s in summary] == ["apfsa", "rrt", "rrtstar@0.05s", "rrtstar@0.1s"]
    assert {s["planner"] for s in summary} == {"apfsa", "rrt", "rrtstar"}
    text = (out / "summary.md").read_text()
    assert "anytime planners at 0.05, 0.1 s" in text
    assert "| rrtstar@0.1s |" in text and "## Length against planning time" in text
    manifest = json.loads((out / "bench.json").read_text())
    assert manifest["budgets"] == [0.05, 0.1]
    assert set(manifest["params"]["paper-unreachable-target"]) == set(labels)
    names = sorted(p.name for p in (out / "paths").iterdir())
    assert "paper-unreachable-target__rrtstar@0.05s__0.json" in names
    figures = out / "figures"
    assert (figures / "length_time.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert (figures / "length_time.svg").read_text().lstrip().startswith("<?xml")
    assert (figures / "length_time__paper-unreachable-target.png").is_file()
