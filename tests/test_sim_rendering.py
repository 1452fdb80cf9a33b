"""Offscreen stills of a scene's world: the sky above, the ground below, the scene's own
objects in view, the camera asked for, and sizes checked."""

from __future__ import annotations

import numpy as np
import pytest

from apfsa_mj import constants
from apfsa_mj.exceptions import ConfigError
from apfsa_mj.scenarios import get_scene
from apfsa_mj.scene import Cylinder
from apfsa_mj.sim.rendering import render_still
from tests.flight import open_scene


def test_render_still_returns_rgb_of_the_scene() -> None:
    image = render_still(get_scene("forest:0"), "overview", width=96, height=64)
    assert image.shape == (64, 96, 3) and image.dtype == np.uint8
    rgb = image.astype(float)
    top = rgb[:6].mean(axis=(0, 1))
    assert top[2] > top[0] and top.mean() > 100.0  # a light blue sky, not a black frame
    assert rgb.std() > 10.0


def test_the_scene_s_trees_are_in_the_overview() -> None:
    """A grove in the middle of an empty box adds a brown patch to the centre of the view."""
    grove = [Cylinder((x, y), 2.5, 18.0) for x in (-10.0, 0.0, 10.0) for y in (-10.0, 0.0, 10.0)]
    empty = render_still(open_scene(start=(-40.0, -40.0, 5.0)), width=96, height=64)
    trees = render_still(
        open_scene(start=(-40.0, -40.0, 5.0), cylinders=grove), width=96, height=64
    )
    changed = np.abs(trees.astype(float) - empty.astype(float)).max(axis=-1) > 30.0
    assert changed.sum() > 60  # a visible patch ...
    rows, cols = np.nonzero(changed)
    assert 38 < cols.mean() < 58 and 16 < rows.mean() < 48  # ... around the centre ...
    red, green, blue = trees[changed].astype(float).mean(axis=0)
    assert red > green > blue  # ... of tree bark, not of grass


def test_the_chase_camera_shows_another_view_than_the_overview() -> None:
    scene = open_scene()
    overview = render_still(scene, constants.OVERVIEW_CAMERA, width=80, height=60)
    chase = render_still(scene, constants.CHASE_CAMERA, width=80, height=60)
    assert np.abs(chase.astype(float) - overview.astype(float)).mean() > 5.0
    # The UAV is dark against the ground at the centre of the chase view.
    centre = chase[25:38, 32:48].astype(float).min(axis=-1)
    assert centre.min() < 0.5 * chase.astype(float).mean()


@pytest.mark.parametrize(
    ("camera", "width", "height", "message"),
    [
        ("top", 64, 48, "must be one of overview, chase"),
        ("overview", 0, 48, r"must be in \[1, 8192\]"),
        ("overview", 64, 9000, r"must be in \[1, 8192\]"),
    ],
)
def test_an_unknown_camera_or_size_is_a_config_error(
    camera: str, width: int, height: int, message: str
) -> None:
    with pytest.raises(ConfigError, match=message):
        render_still(open_scene(), camera, width=width, height=height)


def test_an_image_larger_than_the_default_buffer_is_rendered() -> None:
    image = render_still(open_scene(), width=700, height=500)
    assert image.shape == (500, 700, 3)
    assert image.astype(float).std() > 10.0
