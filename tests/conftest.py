"""Test session settings and shared fixtures.

Offscreen MuJoCo rendering uses EGL (there is no display). ``tiny`` is the folder of a
tiny bench (tests/tiny_bench.py); ``recorded`` is one tracked flight through a small
corridor with every output file written, read back by the tests of the run folder, the
log's CSV, the Rerun recording and the video. Both run once per test process.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import TYPE_CHECKING

import pytest

os.environ.setdefault("MUJOCO_GL", "egl")

if TYPE_CHECKING:
    from tests.flight import RecordedRun


@pytest.fixture(scope="session")
def tiny(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The folder of a tiny bench (tests/tiny_bench.py), run once per test process."""
    from apfsa_mj.cli import main
    from tests.tiny_bench import tiny_args

    out = tmp_path_factory.mktemp("bench") / "tiny"
    assert main(tiny_args(out)) == 0
    return out


@pytest.fixture(scope="session")
def recorded(tmp_path_factory: pytest.TempPathFactory) -> RecordedRun:
    """One tracked flight through a corridor, with every output file written."""
    from apfsa_mj.flight.config import FlightConfig
    from apfsa_mj.run.fly import fly
    from apfsa_mj.run.options import OutputOptions
    from apfsa_mj.run.spec import RunSpec
    from apfsa_mj.scene import Cylinder, MovingSphere, SinusoidMotion, Sphere
    from apfsa_mj.sim.rendering import VideoConfig
    from tests.flight import RecordedRun, corridor

    scene = corridor(
        cylinders=(Cylinder(center=(20.0, 9.0), radius=1.0, height=6.0),),
        spheres=(Sphere(center=(40.0, 14.0, 4.0), radius=2.0),),
        moving_spheres=(
            MovingSphere(
                center=(30.0, 3.0, 8.0),
                radius=1.0,
                motion=SinusoidMotion(direction=(0.0, 0.0, 1.0), amplitude=1.0, omega=1.0),
            ),
        ),
    )
    out = tmp_path_factory.mktemp("run") / "corridor-run"
    outputs = OutputOptions(out, video_config=VideoConfig(fps=10))
    result = fly(RunSpec.build(scene, "astar", flight=FlightConfig(mode="track"), outputs=outputs))
    return RecordedRun(out, result.metrics, scene)
