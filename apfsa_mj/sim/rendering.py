"""Offscreen stills of a scene's MuJoCo world (``mujoco.Renderer``, EGL by default).

The UAV is shown hovering at the scene's start and every mover at its position at
``t = 0``. MuJoCo is imported through :mod:`apfsa_mj.sim._mujoco`, which selects EGL unless
``MUJOCO_GL`` is already set.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from apfsa_mj import constants
from apfsa_mj.exceptions import ConfigError
from apfsa_mj.scene import Scene
from apfsa_mj.sim._mujoco import mujoco
from apfsa_mj.sim.world import WorldConfig, build_world

__all__ = ["CAMERAS", "render_still"]

CAMERAS = (constants.OVERVIEW_CAMERA, constants.CHASE_CAMERA)


def render_still(
    scene: Scene,
    camera: str = constants.OVERVIEW_CAMERA,
    width: int = 640,
    height: int = 480,
    config: WorldConfig | None = None,
) -> np.ndarray:
    """Render ``scene`` from one of its cameras.

    Args:
        scene: The scene.
        camera: ``"overview"`` or ``"chase"``.
        width: Image width [px], >= 1.
        height: Image height [px], >= 1.
        config: World settings; the offscreen buffer is enlarged to fit the image.

    Returns:
        RGB image, shape ``(height, width, 3)``, ``uint8``.

    Raises:
        ConfigError: For an unknown camera or a size outside ``[1, max_render_size]``.

    """
    if camera not in CAMERAS:
        raise ConfigError(f"--camera {camera!r}: must be one of {', '.join(CAMERAS)}")
    base = config or WorldConfig()
    largest = base.max_render_size
    if not (1 <= width <= largest and 1 <= height <= largest):
        raise ConfigError(
            f"image size {width}x{height}: width and height must be in [1, {largest}] px"
        )
    config = dataclasses.replace(
        base,
        render_width=max(base.render_width, width),
        render_height=max(base.render_height, height),
    )
    world = build_world(scene, config)
    model = world.model
    data = mujoco.MjData(model)
    key = model.key(constants.UAV_PREFIX + constants.UAV_HOVER_KEY).id
    mujoco.mj_resetDataKeyframe(model, data, key)
    joint = model.joint(constants.UAV_PREFIX + constants.UAV_FREEJOINT)
    adr = int(joint.qposadr[0])
    data.qpos[adr : adr + 3] = scene.start_array
    for i in range(len(scene.moving_spheres)):
        mocap = int(model.body(f"{constants.MOVER_PREFIX}{i}").mocapid[0])
        data.mocap_pos[mocap] = scene.mover_centers(0.0)[i]
    mujoco.mj_forward(model, data)
    renderer = mujoco.Renderer(model, height=height, width=width)
    try:
        renderer.update_scene(data, camera=camera)
        image: np.ndarray = renderer.render().copy()
    finally:
        renderer.close()
    return image
