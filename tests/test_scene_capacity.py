"""Scenes too large for this machine's memory are refused with one line, before the work."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from apfsa_mj.cli import main
from apfsa_mj.exceptions import SceneError
from apfsa_mj.scenarios.forest import ForestConfig, make_forest
from apfsa_mj.scene import capacity, load_scene


def test_the_memory_available_is_a_positive_number() -> None:
    free = capacity.available_memory()
    assert free > 0.0


def test_too_many_obstacles_for_the_free_memory_are_one_scene_error(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    monkeypatch.setattr(capacity, "available_memory", lambda: 1e6)  # 1 MB free
    with pytest.raises(SceneError, match=r"forest: 1004 obstacles need about .* too large"):
        make_forest(0, ForestConfig(size=(1000.0, 1000.0, 20.0), goal=(990, 990, 6),
                                    trees=1000))
    capacity.check_obstacles_fit(100, "few")  # 100 x 4 kB fit in 1 MB


def test_a_scene_file_too_large_to_load_is_refused_before_it_is_parsed(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    path = tmp_path / "big.json"
    scene = make_forest(0, ForestConfig(trees=300))
    path.write_text(json.dumps(scene.to_dict()))
    load_scene(path)  # fine with the memory there is
    monkeypatch.setattr(capacity, "available_memory", lambda: 1e5)
    with pytest.raises(SceneError, match="too large"):
        load_scene(path)
    out = tmp_path / "run"
    assert main(["fly", str(path), "--no-video", "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "too large" in err[0]
    assert not out.exists()


def test_a_terrain_too_large_for_the_free_memory_is_refused_before_its_samples_are_read(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    import numpy as np

    from tests.terrain import ridge_dict

    elevation = tmp_path / "dem.npy"
    np.save(elevation, np.ones((401, 601)))  # 241,001 samples, ~0.1 GB through a run
    data = ridge_dict()
    data["terrain"] = {"origin": [0.0, 0.0], "cell": 0.1, "elevation_file": "dem.npy"}
    path = tmp_path / "hills.json"
    path.write_text(json.dumps(data))
    load_scene(path)  # fine with the memory there is
    monkeypatch.setattr(capacity, "available_memory", lambda: 5e7)  # 50 MB free
    with pytest.raises(SceneError, match=r"241001 terrain samples need about 0\.1 GB.*too large"):
        load_scene(path)
    out = tmp_path / "run"
    assert main(["fly", str(path), "--no-video", "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "terrain is too large" in err[0] and "dem.npy" in err[0]
    assert not out.exists()
