"""Tests of apfsa_mj.outputs.figures: the path map and the performance comparison."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from apfsa_mj.experiments.summary import summarize
from apfsa_mj.outputs.figures import (
    MapPath,
    load_map_path,
    path_map_figure,
    performance_figure,
    write_scenario_figures,
)
from apfsa_mj.scenarios import resolve_scene
from tests.tiny_bench import PLANNERS, SCENES, read_csv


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
    assert first[0] == pytest.approx(scene.start[:2]) and first[-1] == pytest.approx(scene.goal[:2])


def test_performance_figure_has_three_length_bars_per_planner(tiny: Path) -> None:
    rows = read_csv(tiny / "runs.csv")
    summary = [s for s in summarize(rows, SCENES, PLANNERS) if s["scenario"] == SCENES[1]]
    fig = performance_figure(summary)
    lengths, times = fig.axes[:2]
    bars = [p for p in lengths.patches if p.get_height() > 0 and not math.isnan(p.get_height())]
    succeeded = [s for s in summary if s["successes"] > 0]
    assert 0 < len(succeeded) < len(summary)  # classic APF fails here
    assert len(bars) == 3 * len(succeeded)  # best, mean, worst; none without a success
    assert len(times.patches) == len(PLANNERS)


def test_load_map_path_reads_a_path_file(tmp_path: Path) -> None:
    path = tmp_path / "p.json"
    path.write_text(json.dumps({"waypoints": [[0, 0, 1], [1, 2, 3]], "success": True, "seed": 4}))
    loaded = load_map_path(path, "apfsa")
    assert loaded is not None and (loaded.planner, loaded.success, loaded.seed) == (
        "apfsa",
        True,
        4,
    )
    assert np.array_equal(loaded.waypoints, [[0, 0, 1], [1, 2, 3]])
    unverified = {"waypoints": [[0, 0, 1]], "success": True, "path_verified": False}
    path.write_text(json.dumps(unverified))
    failed = load_map_path(path, "apfsa")
    assert failed is not None and failed.success is False
    path.write_text(json.dumps({"waypoints": [], "success": True}))
    assert load_map_path(path, "apfsa") is None
    path.write_text("{not json")
    assert load_map_path(path, "apfsa") is None
    assert load_map_path(tmp_path / "missing.json", "apfsa") is None


def test_scenario_figures_are_written_as_png(tiny: Path, tmp_path: Path) -> None:
    scene = resolve_scene(SCENES[0])
    paths = [MapPath("apfsa", np.array([scene.start, scene.goal]), True)]
    summary = [s for s in summarize(read_csv(tiny / "runs.csv"), SCENES, PLANNERS)
               if s["scenario"] == SCENES[0]]  # fmt: skip
    written = write_scenario_figures(tmp_path, "x", SCENES[0], scene, paths, summary, PLANNERS, 0)
    assert written == [
        tmp_path / "map__x.png",
        tmp_path / "performance__x.png",
        tmp_path / "length_time__x.png",
    ]
    assert all(p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" for p in written)
    only_map = write_scenario_figures(tmp_path, "y", SCENES[0], scene, paths, [], PLANNERS, 0)
    assert only_map == [tmp_path / "map__y.png"]
    assert sorted(p.name for p in tmp_path.iterdir()) == [
        "length_time__x.png", "map__x.png", "map__y.png", "performance__x.png",
    ]  # fmt: skip
