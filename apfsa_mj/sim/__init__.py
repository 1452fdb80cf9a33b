"""The simulation layer: the only part of apfsa-mj that imports MuJoCo.

``world`` builds a scene into an ``MjModel`` with ``mujoco.MjSpec`` (by default a culled
world whose ``pool`` of obstacle slots is filled around the UAV); ``vehicle`` reads the
quadrotor's parameters from it and builds the vehicle faults into a copy; ``simulation``
steps it with the quadrotor's motors and the movers; ``monitor`` turns its contact and
distance sensors into collision flags and counts; ``divergence`` notices when the
physics comes apart and captures MuJoCo's warnings; ``rendering`` draws offscreen images
with ``mujoco.Renderer``; ``lidar`` casts range readings with ``mujoco.mj_multiRay`` (the
environment's simulated lidar, :mod:`apfsa_mj.envs`).
"""

from __future__ import annotations


def mujoco_version() -> str:
    """The version of the MuJoCo bindings in use."""
    from apfsa_mj.sim._mujoco import mujoco

    return str(mujoco.__version__)
