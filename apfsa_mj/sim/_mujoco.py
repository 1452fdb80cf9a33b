"""MuJoCo, imported with an offscreen-capable OpenGL backend.

MuJoCo picks its OpenGL backend once, when it is first imported, from ``MUJOCO_GL``.
Offscreen rendering on a machine without a display needs EGL, so this module sets
``MUJOCO_GL=egl`` unless the user already chose a backend, and then imports MuJoCo.
Modules of apfsa-mj import MuJoCo as ``from apfsa_mj.sim._mujoco import mujoco``.
"""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")

import mujoco

__all__ = ["mujoco"]
