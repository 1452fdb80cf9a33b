"""Tests of ``apfsa-mj bench``: rows, resuming, signals, summaries, bad input, figures."""

from __future__ import annotations

import csv
import json
import math
import os
import shutil
import signal
import statistics
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest

import apfsa_mj.experiments.bench as bench
from apfsa_mj.cli import main
from apfsa_mj.outputs.figures import MapPath, path_map_figure, performance_figure
from apfsa_mj.scenarios import resolve_scene

SCENES = ("paper-local-minimum", "paper-unreachable-target")
PLANNERS = ("apf", "apfsa", "astar")
RUNS = 3
EXPECTED_COLUMNS = [
    "scenario", "planner", "seed", "config_hash", "success", "reason", "length_m",
    "straight_line_m", "planning_time_s", "energy_j", "sa_escapes", "waypoints",
    "path_verified", "path_clearance_m", "movers_clear", "reproducible", "flown", "reached",
    "collided", "contacts", "no_fly_violations", "end_reason", "min_clearance_m",
]  # fmt: skip
FLIGHT = ["reached", "collided", "contacts", "no_fly_violations", "end_reason",
          "min_clearance_m"]  # fmt: skip


def tiny_args(out: Path, *extra: str, jobs: int = 2) -> list[str]:
    return [
        "bench", "--scenarios", ",".join(SCENES), "--planners", ",".join(PLANNERS),
        "--runs", str(RUNS), "--jobs", str(jobs), "--budget", "0.1", "--out", str(out),
        "--quiet", *extra,
    ]  # fmt: skip


def read_csv(path: Path) -> list[dict[str, str]]:
    with path.open(newline="", encoding="utf-8") as handle:
        return list(csv.DictReader(handle))


@pytest.fixture(scope="module")
def tiny(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("bench") / "tiny"
    assert main(tiny_args(out)) == 0
    return out


@pytest.fixture
def count_runs(monkeypatch: pytest.MonkeyPatch) -> list[bench.Task]:
    """Record every run planned in this process (use --jobs 1)."""
    planned: list[bench.Task] = []
    original = bench._Runner.run

    def counting(self: Any, task: bench.Task) -> Any:
        planned.append(task)
        return original(self, task)

    monkeypatch.setattr(bench._Runner, "run", counting)
    return planned


# ----------------------------------------------------------------------------------------
# Rows, files, resuming
# ----------------------------------------------------------------------------------------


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
    assert (tiny / "summary.md").read_text().count("| apfsa |") == len(SCENES)
    paths = sorted(p.name for p in (tiny / "paths").iterdir())
    assert paths == sorted(f"{s}__{p}__0.json" for s in SCENES for p in PLANNERS)
    manifest = json.loads((tiny / "bench.json").read_text())
    assert manifest["scenarios"] == list(SCENES) and manifest["runs"] == RUNS
    assert manifest["params"][SCENES[0]]["astar"]["cell_m"] > 0


def test_rerun_plans_nothing_and_keeps_the_rows(
    tiny: Path, tmp_path: Path, count_runs: list[bench.Task]
) -> None:
    out = tmp_path / "copy"
    shutil.copytree(tiny, out)
    before = (out / "runs.csv").read_bytes()
    assert main(tiny_args(out, jobs=1)) == 0
    assert count_runs == []
    assert (out / "runs.csv").read_bytes() == before
    assert not (out / "stale-runs.csv").exists()


def test_changed_parameters_replan_only_that_planner(
    tiny: Path, tmp_path: Path, count_runs: list[bench.Task]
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
    tiny: Path, tmp_path: Path, count_runs: list[bench.Task]
) -> None:
    out = tmp_path / "copy"
    shutil.copytree(tiny, out)
    text = (out / "runs.csv").read_text()
    lines = text.splitlines(keepends=True)
    erred = lines[1].split(",")
    erred[5] = "error: RuntimeError: boom"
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


def deterministic_view(rows: list[dict[str, str]]) -> list[dict[str, str]]:
    """Rows without the wall-clock columns (and, for runs that ended on the clock, paths)."""
    out = []
    for row in rows:
        keep = {k: v for k, v in row.items() if k not in bench.WALL_CLOCK_COLUMNS}
        if row["reproducible"] != "1":
            keep = {k: keep[k] for k in ("scenario", "planner", "seed", "config_hash")}
        out.append(keep)
    return out


def group_ends(pgid: int, timeout: float = 10.0) -> bool:
    """Whether every process of group ``pgid`` is gone within ``timeout`` seconds."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        try:
            os.killpg(pgid, 0)
        except ProcessLookupError:
            return True
        time.sleep(0.05)
    return False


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


# ----------------------------------------------------------------------------------------
# Summaries
# ----------------------------------------------------------------------------------------


def p95(values: list[float]) -> float:
    if len(values) == 1:
        return values[0]
    return statistics.quantiles(values, n=20, method="inclusive")[18]


def test_summary_equals_numbers_recomputed_from_runs_csv(tiny: Path) -> None:
    rows = read_csv(tiny / "runs.csv")
    summary = {(s["scenario"], s["planner"]): s for s in read_csv(tiny / "summary.csv")}
    ok = [r for r in rows if r["success"] == "1" and r["path_verified"] == "1"]
    assert 0 < len(ok) < len(rows)  # some failures, so success rates are tested too
    for scenario in SCENES:
        best = min(float(r["length_m"]) for r in ok if r["scenario"] == scenario)
        for planner in PLANNERS:
            group = [r for r in rows if (r["scenario"], r["planner"]) == (scenario, planner)]
            good = [r for r in group if r in ok]
            lengths = [float(r["length_m"]) for r in good]
            times = [float(r["planning_time_s"]) for r in group]
            want: dict[str, float | None] = {
                "runs": len(group),
                "successes": len(good),
                "success_rate": len(good) / len(group),
                "time_median_s": statistics.median(times),
                "time_p95_s": p95(times),
                "sa_escapes_mean": statistics.mean(int(r["sa_escapes"]) for r in group),
                "errors": 0,
                "flown": 0,
                "collision_free_rate": None,
                "movers_clear_rate": None,  # these scenes have no moving spheres
            }
            if lengths:
                want |= {
                    "length_best_m": min(lengths),
                    "length_mean_m": statistics.mean(lengths),
                    "length_worst_m": max(lengths),
                    "length_over_straight_mean": statistics.mean(
                        float(r["length_m"]) / float(r["straight_line_m"]) for r in good
                    ),
                    "ratio_to_best_best": min(lengths) / best,
                    "ratio_to_best_mean": statistics.mean(lengths) / best,
                    "ratio_to_best_worst": max(lengths) / best,
                }
            else:
                want |= dict.fromkeys(("length_best_m", "length_mean_m", "ratio_to_best_mean"))
            got = summary[(scenario, planner)]
            for key, value in want.items():
                if value is None:
                    assert got[key] == "", (scenario, planner, key)
                else:
                    assert float(got[key]) == pytest.approx(value, abs=2e-6), (
                        scenario, planner, key,
                    )  # fmt: skip


def test_movers_clear_tells_which_paths_a_moving_sphere_crosses_in_time(
    tmp_path: Path,
) -> None:
    """A sphere crosses the straight line just when a path flown at top speed passes:
    grid A* (blind to movers) flies into it, APF-SA (which sees it) does not."""
    from apfsa_mj.geometry import check_path
    from apfsa_mj.planners.base import timed_path

    scene_file = tmp_path / "crossing.json"
    scene_file.write_text(json.dumps({
        "name": "crossing", "bounds": [[0, 0, 0], [100, 40, 20]], "uav_radius": 0.3,
        "start": [2, 20, 5], "goal": [98, 20, 5], "cylinders": [], "spheres": [],
        "moving_spheres": [{"center": [50, 20, 5], "radius": 2.0, "motion": {
            "type": "sinusoid", "direction": [0, 1, 0], "amplitude": 4.0, "omega": 0.5,
            "phase": math.pi / 2}}],
    }))  # fmt: skip
    out = tmp_path / "out"
    assert main(["bench", "--scenarios", str(scene_file), "--planners", "apfsa,astar",
                 "--runs", "1", "--jobs", "1", "--out", str(out), "--quiet"]) == 0
    rows = {r["planner"]: r for r in read_csv(out / "runs.csv")}
    assert rows["apfsa"]["success"] == "1" and rows["astar"]["success"] == "1"
    scene = resolve_scene(str(scene_file))
    (astar_path,) = (out / "paths").glob("*__astar__0.json")
    path = json.loads(astar_path.read_text())
    waypoints = np.array(path["waypoints"])
    flown = check_path(scene, waypoints, timed_path(waypoints, scene.speed.max))
    assert not flown.ok and rows["astar"]["movers_clear"] == "0"
    assert rows["apfsa"]["movers_clear"] == "1"
    summary = {s["planner"]: s for s in read_csv(out / "summary.csv")}
    assert float(summary["apfsa"]["movers_clear_rate"]) == 1.0
    assert float(summary["astar"]["movers_clear_rate"]) == 0.0
    assert "| astar | 1 | 100% |" in (out / "summary.md").read_text()


def test_summary_markdown_shows_the_summary(tiny: Path) -> None:
    text = (tiny / "summary.md").read_text()
    for s in read_csv(tiny / "summary.csv"):
        if s["length_mean_m"]:
            assert f"{float(s['length_best_m']):.1f} / {float(s['length_mean_m']):.1f}" in text


def test_quantile_is_linear_interpolation() -> None:
    assert bench.quantile([3.0, 1.0, 2.0, 4.0], 0.5) == pytest.approx(2.5)
    assert bench.quantile([1.0, 2.0, 3.0, 4.0, 5.0], 0.95) == pytest.approx(4.8)
    assert bench.quantile([7.0], 0.95) == 7.0


def test_expand_scenarios_ranges_and_duplicates() -> None:
    assert bench.expand_scenarios(["forest:1-3", "demo", "forest:2", "demo"]) == (
        "forest:1", "forest:2", "forest:3", "demo",
    )  # fmt: skip


# ----------------------------------------------------------------------------------------
# Bad input
# ----------------------------------------------------------------------------------------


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


def test_foreign_runs_csv_is_refused(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "out"
    out.mkdir()
    (out / "runs.csv").write_text("a,b\n1,2\n")
    argv = ["bench", "--scenarios", "paper-local-minimum", "--planners", "apfsa",
            "--runs", "1", "--quiet", "--out", str(out)]  # fmt: skip
    assert main(argv) == 2
    assert "not a bench results file" in capsys.readouterr().err
    assert sorted(p.name for p in out.iterdir()) == ["runs.csv"]


# ----------------------------------------------------------------------------------------
# Figures and flights
# ----------------------------------------------------------------------------------------


def test_figures_are_png_files_of_real_size(tiny: Path) -> None:
    for scene in SCENES:
        for kind in ("map", "performance"):
            data = (tiny / "figures" / f"{kind}__{scene}.png").read_bytes()
            assert data[:8] == b"\x89PNG\r\n\x1a\n"
            assert len(data) > 20_000


def test_map_has_one_line_per_planner_in_each_view(tiny: Path) -> None:
    scene = resolve_scene(SCENES[0])
    paths = []
    for planner in PLANNERS:
        data = json.loads((tiny / "paths" / f"{SCENES[0]}__{planner}__0.json").read_text())
        paths.append(MapPath(planner, data["waypoints"], data["success"]))
    fig = path_map_figure(scene, paths)
    top, view3d = fig.axes[:2]
    assert [line.get_label() for line in top.get_lines()] == [
        "apf (failed)", "apfsa", "astar",
    ]  # fmt: skip
    assert len(view3d.get_lines()) == len(PLANNERS)
    first = top.get_lines()[1].get_xydata()
    assert first[0] == pytest.approx(scene.start[:2]) and first[-1] == pytest.approx(
        scene.goal[:2]
    )


def test_performance_figure_has_three_length_bars_per_planner(tiny: Path) -> None:
    rows = read_csv(tiny / "runs.csv")
    summary = [s for s in bench.summarize(rows, SCENES, PLANNERS) if s["scenario"] == SCENES[1]]
    fig = performance_figure(summary)
    lengths, times = fig.axes[:2]
    bars = [p for p in lengths.patches if p.get_height() > 0 and not math.isnan(p.get_height())]
    succeeded = [s for s in summary if s["successes"] > 0]
    assert 0 < len(succeeded) < len(summary)  # classic APF fails here
    assert len(bars) == 3 * len(succeeded)  # best, mean, worst; none without a success
    assert len(times.patches) == len(PLANNERS)


def test_fly_fills_the_flight_columns(tmp_path: Path) -> None:
    pytest.importorskip("apfsa_mj.run.fly")
    if not bench.flight_available():
        pytest.skip("closed-loop runner not available")
    out = tmp_path / "flown"
    argv = ["bench", "--scenarios", "paper-unreachable-target", "--planners", "apfsa,rrt",
            "--runs", "1", "--jobs", "1", "--budget", "0.2", "--fly", "--quiet",
            "--no-figures", "--out", str(out)]  # fmt: skip
    assert main(argv) == 0
    rows = read_csv(out / "runs.csv")
    for row in rows:
        assert row["flown"] == "1", row
        assert row["reached"] in ("0", "1") and row["collided"] in ("0", "1")
        assert row["end_reason"].startswith("track: ")
        assert int(row["contacts"]) >= 0 and float(row["min_clearance_m"]) > -1.0
    for s in read_csv(out / "summary.csv"):
        assert s["flown"] == "1" and s["collision_free_rate"] != ""
    # A flown bench is another configuration than an unflown one.
    unflown = tmp_path / "unflown"
    assert main([*[a for a in argv if a != "--fly"][:-1], str(unflown)]) == 0
    assert {r["config_hash"] for r in rows}.isdisjoint(
        r["config_hash"] for r in read_csv(unflown / "runs.csv")
    )
