"""``apfsa-mj scene render``: an offscreen still of a scene, written atomically as PNG."""

from __future__ import annotations

import json
from pathlib import Path

import mediapy
import numpy as np
import pytest

from apfsa_mj.cli import main
from tests.flight import open_scene


def render(args: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str, str]:
    status = main(["scene", "render", *args])
    out, err = capsys.readouterr()
    return status, out, err


def test_render_writes_an_overview_png_of_the_requested_size(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    png = tmp_path / "demo.png"
    status, out, err = render(
        ["demo", "--out", str(png), "--width", "200", "--height", "150"], capsys
    )
    assert status == 0, err
    assert "wrote" in out and err == ""
    image = mediapy.read_image(png)
    assert image.shape[:2] == (150, 200)
    rgb = image[..., :3].astype(float)
    # Sky on top (blue-ish), ground below (green dominant), and real structure.
    top = rgb[:10].mean(axis=(0, 1))
    middle = rgb[60:110, 60:140].mean(axis=(0, 1))
    assert top[2] > top[0]
    assert middle[1] > middle[0] and middle[1] > middle[2]
    assert rgb.std() > 10.0
    assert sorted(p.name for p in tmp_path.iterdir()) == ["demo.png"]


def test_chase_camera_sees_the_uav_from_behind(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    scene_file = tmp_path / "open.json"
    scene_file.write_text(json.dumps(open_scene().to_dict()))
    chase, overview = tmp_path / "chase.png", tmp_path / "overview.png"
    for camera, png in (("chase", chase), ("overview", overview)):
        status, _, err = render(
            [
                str(scene_file),
                "--out",
                str(png),
                "--camera",
                camera,
                "--width",
                "160",
                "--height",
                "120",
            ],
            capsys,
        )
        assert status == 0, err
    a = mediapy.read_image(chase)[..., :3].astype(float)
    b = mediapy.read_image(overview)[..., :3].astype(float)
    assert np.abs(a - b).mean() > 5.0
    # The UAV is dark against the ground at the centre of the chase view.
    centre = a[50:75, 65:95].min(axis=-1)
    assert centre.min() < 0.5 * a.mean()


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["nosuch", "--out", "{dir}/x.png"], "neither a scene file nor a built-in"),
        (["demo", "--out", "{dir}/x.jpg"], "must be a .png file"),
        (["demo", "--out", "{dir}/missing/x.png"], "does not exist"),
        (["demo", "--out", "{dir}/x.png", "--camera", "top"], "invalid choice"),
        (["demo", "--out", "{dir}/x.png", "--width", "0"], "must be >= 1"),
        (["demo", "--out", "{dir}/x.png", "--height", "100000"], "must be in [1, 8192]"),
        (["{dir}/bad.json", "--out", "{dir}/x.png"], "bounds"),
    ],
)
def test_bad_input_exits_2_with_one_line_and_writes_nothing(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], args: list[str], message: str
) -> None:
    (tmp_path / "bad.json").write_text('{"bounds": 1}')
    status, out, err = render([a.format(dir=tmp_path) for a in args], capsys)
    assert status == 2
    assert out == ""
    assert err.count("\n") == 1 and message in err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bad.json"]
