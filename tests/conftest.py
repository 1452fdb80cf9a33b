"""Test session settings (offscreen MuJoCo rendering uses EGL: there is no display) and
shared fixtures."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

os.environ.setdefault("MUJOCO_GL", "egl")


@pytest.fixture(scope="session")
def tiny(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The folder of a tiny bench (tests/tiny_bench.py), run once per test process."""
    from apfsa_mj.cli import main
    from tests.tiny_bench import tiny_args

    out = tmp_path_factory.mktemp("bench") / "tiny"
    assert main(tiny_args(out)) == 0
    return out
