"""The simulation layer: the only part of apfsa-mj that imports MuJoCo.

``world`` builds a scene into an ``MjModel`` with ``mujoco.MjSpec``; ``simulation``
steps it with the quadrotor's motors and reads its contact and distance sensors;
``rendering`` draws offscreen images with ``mujoco.Renderer``.
"""

from __future__ import annotations


def mujoco_version() -> str:
    """The version of the MuJoCo bindings in use."""
    from apfsa_mj.sim._mujoco import mujoco

    return str(mujoco.__version__)
