"""Test session settings: offscreen MuJoCo rendering uses EGL (there is no display)."""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")
