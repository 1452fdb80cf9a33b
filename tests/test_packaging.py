"""A non-editable install ships the MJCF inside the package and finds it there."""

from __future__ import annotations

import os
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
# One worker builds the wheel: pip builds in the checkout's build/ directory, and two
# workers building at once under -n 2 can race there (a build error was seen once).
pytestmark = pytest.mark.xdist_group("packaging")


@pytest.fixture(scope="module")
def wheel(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("wheel")
    subprocess.run(
        [sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation",
         "-q", "-w", str(out), str(ROOT)],
        check=True,
        capture_output=True,
        cwd=out,
    )
    (found,) = out.glob("apfsa_mj-*.whl")
    return found


def test_wheel_contains_models_controllers_and_markers(wheel: Path) -> None:
    names = set(zipfile.ZipFile(wheel).namelist())
    for required in (
        "apfsa_mj/models/quadrotor.xml",
        "apfsa_mj/models/arena.xml",
        "apfsa_mj/py.typed",
        "controllers/__init__.py",
        "controllers/py.typed",
    ):
        assert required in names, required
    assert not any(n.startswith("tests/") for n in names)


def test_unpacked_wheel_finds_models_through_the_package(wheel: Path, tmp_path: Path) -> None:
    site = tmp_path / "site"
    zipfile.ZipFile(wheel).extractall(site)
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    code = (
        "import apfsa_mj.constants as c, mujoco;"
        "print(c.QUADROTOR_XML);"
        "mujoco.MjModel.from_xml_path(str(c.QUADROTOR_XML))"
    )
    env = {**os.environ, "PYTHONPATH": str(site)}
    proc = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, cwd=elsewhere, env=env,
        check=False,
    )
    assert proc.returncode == 0, proc.stderr
    assert Path(proc.stdout.strip()).is_relative_to(site)


def test_wheel_ships_every_module_of_the_checkout(wheel: Path) -> None:
    names = set(zipfile.ZipFile(wheel).namelist())
    for package in ("apfsa_mj", "controllers"):
        for source in (ROOT / package).rglob("*.py"):
            relative = source.relative_to(ROOT).as_posix()
            assert relative in names, f"{relative} is missing from the wheel"


def test_wheel_offers_ray_as_an_optional_extra(wheel: Path) -> None:
    archive = zipfile.ZipFile(wheel)
    (metadata,) = [n for n in archive.namelist() if n.endswith(".dist-info/METADATA")]
    lines = archive.read(metadata).decode().splitlines()
    assert "Provides-Extra: ray" in lines
    requires = [line for line in lines if line.startswith("Requires-Dist: ray")]
    assert requires and all('extra == "ray"' in r or 'extra == "dev"' in r for r in requires)
    assert "apfsa_mj/experiments/ray_pool.py" in archive.namelist()
