"""The scene's ``"terrain"`` section: format, surface, files, and one line for each bad case."""

from __future__ import annotations

import copy
import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from apfsa_mj.cli import main
from apfsa_mj.exceptions import SceneError
from apfsa_mj.scene import load_scene, save_scene, scene_from_dict, validated
from apfsa_mj.scene.terrain import MAX_TERRAIN_SAMPLES, Terrain
from tests.terrain import ridge_dict, ridge_elevation, ridge_scene

ISSUE_EXAMPLE = {"origin": [0.0, 0.0], "cell": 5.0,
                 "elevation": [[0.0, 0.4, 1.1], [0.2, 0.9, 2.5], [0.3, 1.8, 4.0]]}


def test_the_issue_s_example_section_loads_as_written() -> None:
    scene = scene_from_dict({
        "bounds": [[0, 0, 0], [10, 10, 20]], "uav_radius": 0.3,
        "start": [1, 1, 5], "goal": [9, 9, 10], "terrain": ISSUE_EXAMPLE,
    })
    t = scene.terrain
    assert t is not None and (t.rows, t.cols) == (3, 3)
    # elevation[i][j] is at x = j * cell, y = i * cell: rows along y.
    assert t.height_at(10.0, 0.0) == pytest.approx(1.1, abs=1e-6)
    assert t.height_at(0.0, 10.0) == pytest.approx(0.3, abs=1e-6)
    assert t.height_at(5.0, 5.0) == pytest.approx(0.9, abs=1e-6)


def test_between_samples_the_surface_uses_mujoco_s_diagonal() -> None:
    # One cell with corners 0 (0,0), 1 (x+1), 2 (y+1), 0 (x+1,y+1): the diagonal runs
    # from (0,0) to (1,1), so the height at the centre is the mean of those two: 0.
    t = Terrain(origin=(0.0, 0.0), cell=1.0,
                elevation=np.array([[0.0, 1.0], [2.0, 0.0]]))
    assert t.height_at(0.5, 0.5) == pytest.approx(0.0, abs=1e-12)
    # Below the diagonal (u > v) the triangle (0,0),(1,0),(1,1): plane 0 + u*1 - v*1.
    assert t.height_at(0.75, 0.25) == pytest.approx(0.5, abs=1e-6)
    # Above it the triangle (0,0),(1,1),(0,1): plane 0 + 2 v - 2 u.
    assert t.height_at(0.25, 0.75) == pytest.approx(1.0, abs=1e-6)


def test_trees_stand_on_the_ground_and_reach_down_the_slope() -> None:
    data = ridge_dict(cylinders=[{"center": [24.0, 20.0], "radius": 1.0, "height": 5.0}])
    scene = scene_from_dict(data)
    tree = scene.cylinders[0]
    ground = scene.terrain.height_at(24.0, 20.0)  # type: ignore[union-attr]
    assert tree.ground == pytest.approx(ground)
    assert tree.top == pytest.approx(ground + 5.0)
    # The trunk's base is at or below the ground everywhere under its footprint.
    angles = np.linspace(0.0, 2.0 * np.pi, 64)
    rim = scene.terrain.height(24.0 + np.cos(angles), 20.0 + np.sin(angles))  # type: ignore[union-attr]
    assert tree.base <= rim.min() + 1e-9 and tree.base < ground
    assert scene.cylinder_heights[0] == pytest.approx(tree.top)
    # The file keeps the height above the ground.
    assert scene.to_dict()["cylinders"][0]["height"] == 5.0


def test_without_terrain_every_scene_is_as_before() -> None:
    data = ridge_dict(cylinders=[{"center": [24.0, 20.0], "radius": 1.0, "height": 5.0}])
    del data["terrain"]
    scene = scene_from_dict(data)
    assert scene.terrain is None and "terrain" not in scene.to_dict()
    assert scene.cylinders[0].base == 0.0 and scene.cylinders[0].top == 5.0


def test_a_scene_with_inline_terrain_round_trips(tmp_path: Path) -> None:
    scene = ridge_scene()
    save_scene(scene, tmp_path / "s.json")
    again = load_scene(tmp_path / "s.json")
    assert again.terrain == scene.terrain
    assert validated(scene).terrain == scene.terrain


def test_elevation_files_npy_and_16_bit_png_load_beside_the_scene(tmp_path: Path) -> None:
    from PIL import Image

    grid = np.rint(ridge_elevation() * 100.0).astype(np.uint16)  # centimetres
    np.save(tmp_path / "dem.npy", grid.astype(float) / 100.0)
    Image.fromarray(grid).save(tmp_path / "dem.png")
    inline = ridge_scene()
    for name, extra in (("dem.npy", {}), ("dem.png", {"elevation_scale": 0.01})):
        data = ridge_dict()
        data["terrain"] = {"origin": [0.0, 0.0], "cell": 2.0, "elevation_file": name, **extra}
        (tmp_path / "scene.json").write_text(json.dumps(data))
        scene = load_scene(tmp_path / "scene.json")
        assert scene.terrain is not None and scene.terrain.elevation_file == name
        np.testing.assert_allclose(scene.terrain.elevation, grid / 100.0, atol=1e-9)
        assert np.abs(scene.terrain.elevation - inline.terrain.elevation).max() < 0.006  # type: ignore[union-attr]
        assert scene.to_dict()["terrain"]["elevation_file"] == name


def _with_terrain(**section: Any) -> dict[str, Any]:
    data = ridge_dict()
    data["terrain"] = {**data["terrain"], **section}
    return data


def _grid(i: int, j: int, value: float) -> list[list[float]]:
    rows: list[list[float]] = ridge_elevation().tolist()
    rows[i][j] = value
    return rows


def _ragged() -> list[list[float]]:
    rows = ridge_elevation().tolist()
    rows[3] = rows[3][:-1]
    return rows


MALFORMED_TERRAIN: list[tuple[dict[str, Any], str]] = [
    (_with_terrain(elevation=_ragged()),
     "terrain.elevation[3]: has 30 samples, row 0 has 31"),
    (_with_terrain(elevation=_grid(2, 5, float("nan"))),
     "terrain.elevation[2][5]: nan must be finite"),
    (_with_terrain(elevation=_grid(4, 1, -0.5)),
     "terrain.elevation[4][1]: -0.5 must be >= 0"),
    (_with_terrain(elevation=[[1.0, 2.0]]), "at least 2 x 2"),
    (_with_terrain(elevation=ridge_elevation()[:, :20].tolist()),
     "does not cover the bounds on the +x side"),
    (_with_terrain(origin=[0.0, 3.0]), "does not cover the bounds on the -y side"),
    (_with_terrain(cell=-1.0), "terrain.cell: -1.0 must be > 0"),
    (_with_terrain(elevation=[["a", 1.0], [1.0, 1.0]]), "terrain.elevation[0][0]"),
    (_with_terrain(elevation_file="dem.npy"), "exactly one of elevation or elevation_file"),
    (dict(ridge_dict(), start=[5.0, 20.0, 0.2]), "start: [5.0, 20.0, 0.2] lies below the ground"),
    (dict(ridge_dict(), goal=[55.0, 20.0, 0.55]), "goal: [55.0, 20.0, 0.55] must be at least"),
    (dict(ridge_dict(), spheres=[{"center": [30.0, 20.0, 5.0], "radius": 2.0}]),
     "spheres[0].center: [30.0, 20.0, 5.0] lies below the ground"),
]


@pytest.mark.parametrize(("data", "message"), MALFORMED_TERRAIN,
                         ids=[m[1][:40] for m in MALFORMED_TERRAIN])
def test_each_malformed_terrain_is_one_scene_error(data: dict[str, Any], message: str) -> None:
    with pytest.raises(SceneError) as err:
        scene_from_dict(copy.deepcopy(data))
    assert message in str(err.value)


def test_a_30000_by_30000_inline_grid_is_refused_before_it_is_read() -> None:
    row = [1.0] * 30_000
    data = _with_terrain(elevation=[row] * 30_000)  # one list shared: cheap to build
    with pytest.raises(SceneError, match="has 30000 x 30000 samples, more than the"):
        scene_from_dict(data)
    assert MAX_TERRAIN_SAMPLES < 30_000 * 30_000


def _files(tmp_path: Path) -> list[tuple[str, str]]:
    """Elevation files that must each be refused with one line (name, message)."""
    # A 30,000 x 30,000 .npy: only its header, which is all that is read before refusing.
    header = {"descr": "<f8", "fortran_order": False, "shape": (30_000, 30_000)}
    with (tmp_path / "huge.npy").open("wb") as handle:
        np.lib.format.write_array_header_1_0(handle, header)
    (tmp_path / "broken.npy").write_bytes(b"\x93NUMPY garbage")
    np.save(tmp_path / "nan.npy", np.where(ridge_elevation() > 5, np.nan, 1.0))
    np.save(tmp_path / "negative.npy", ridge_elevation() - 3.0)
    np.save(tmp_path / "cube.npy", np.zeros((3, 3, 3)))
    (tmp_path / "dem.txt").write_text("1 2 3")
    from PIL import Image

    Image.fromarray(np.zeros((21, 31), dtype=np.uint8)).save(tmp_path / "eight.png")
    return [
        ("missing.npy", "terrain.elevation_file: missing.npy: no such file"),
        ("huge.npy", "has 30000 x 30000 samples, more than the"),
        ("broken.npy", "broken.npy: cannot read"),
        ("nan.npy", "must be finite"),
        ("negative.npy", "must be >= 0"),
        ("cube.npy", "not a 2D grid"),
        ("dem.txt", "must be a .npy or a 16-bit .png file"),
        ("eight.png", "not a 16-bit greyscale PNG"),
    ]


def test_bad_elevation_files_exit_2_with_one_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    for name, message in _files(tmp_path):
        data = ridge_dict()
        data["terrain"] = {"origin": [0.0, 0.0], "cell": 2.0, "elevation_file": name}
        scene_file = tmp_path / "scene.json"
        scene_file.write_text(json.dumps(data))
        status = main(["scene", "validate", str(scene_file)])
        out, err = capsys.readouterr()
        assert status == 2, name
        assert out == ""
        assert len(err.strip().splitlines()) == 1, err
        assert message in err, (name, err)
        assert "Traceback" not in err


@pytest.mark.parametrize(("data", "message"), MALFORMED_TERRAIN[:6],
                         ids=[m[1][:40] for m in MALFORMED_TERRAIN[:6]])
def test_malformed_terrain_in_a_file_exits_2_with_one_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], data: dict[str, Any], message: str
) -> None:
    file = tmp_path / "bad.json"
    text = json.dumps(data)  # NaN as the literal NaN, which the loader refuses
    file.write_text(text)
    status = main(["scene", "validate", str(file)])
    out, err = capsys.readouterr()
    assert status == 2 and out == ""
    assert len(err.strip().splitlines()) == 1
    expected = "not valid JSON" if "nan" in message else message
    assert expected in err


def test_a_file_terrain_is_written_by_name_or_inline_for_a_standalone_copy(
    tmp_path: Path,
) -> None:
    np.save(tmp_path / "dem.npy", ridge_elevation())
    data = ridge_dict()
    data["terrain"] = {"origin": [0.0, 0.0], "cell": 2.0, "elevation_file": "dem.npy"}
    (tmp_path / "scene.json").write_text(json.dumps(data))
    scene = load_scene(tmp_path / "scene.json")
    assert scene.to_dict()["terrain"]["elevation_file"] == "dem.npy"
    standalone = scene.to_dict(inline_terrain=True)
    assert "elevation_file" not in standalone["terrain"]
    assert scene_from_dict(standalone).terrain == scene.terrain
