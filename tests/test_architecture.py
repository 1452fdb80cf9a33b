"""The dependency rule of the package, checked with import-linter.

The contracts live in ``pyproject.toml`` (``[tool.importlinter]``): the layers from the
command line down to the foundation modules, MuJoCo only in the simulation layer, no
recording, video or plotting library below the outputs layer, and ``controllers`` free of
``apfsa_mj``. These tests run ``lint-imports`` on the package as it is, and on a copy with
a deliberate violation, to show that the check can fail.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
LINT_IMPORTS = Path(sys.executable).with_name("lint-imports")


def lint_imports(root: Path) -> subprocess.CompletedProcess[str]:
    """Run ``lint-imports`` on the packages under ``root`` with its pyproject.toml."""
    env = dict(os.environ, PYTHONPATH=str(root))
    return subprocess.run(
        [str(LINT_IMPORTS), "--config", str(root / "pyproject.toml"), "--no-cache"],
        cwd=root,
        env=env,
        capture_output=True,
        text=True,
        check=False,
        timeout=120,
    )


def import_cycles(*packages: str) -> list[list[str]]:
    """Every group of modules that import each other, directly or in a ring (Tarjan).

    ``TYPE_CHECKING`` imports count: a type that two modules need lives in the lower one.
    """
    import grimp

    graph = grimp.build_graph(*packages, cache_dir=None)
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    groups: list[list[str]] = []

    def visit(module: str) -> None:
        index[module] = low[module] = len(index)
        stack.append(module)
        on_stack.add(module)
        for other in sorted(graph.find_modules_directly_imported_by(module)):
            if other not in index:
                visit(other)
                low[module] = min(low[module], low[other])
            elif other in on_stack:
                low[module] = min(low[module], index[other])
        if low[module] == index[module]:
            group = []
            while True:
                member = stack.pop()
                on_stack.discard(member)
                group.append(member)
                if member == module:
                    break
            if len(group) > 1:
                groups.append(sorted(group))

    for module in sorted(graph.modules):
        if module not in index:
            visit(module)
    return groups


def copy_of_the_package(tmp_path: Path) -> Path:
    """The packages and pyproject.toml copied under ``tmp_path``."""
    for name in ("apfsa_mj", "controllers"):
        shutil.copytree(ROOT / name, tmp_path / name, ignore=shutil.ignore_patterns("__pycache__"))
    shutil.copy(ROOT / "pyproject.toml", tmp_path / "pyproject.toml")
    return tmp_path


def test_every_import_contract_is_kept() -> None:
    result = lint_imports(ROOT)
    assert result.returncode == 0, result.stdout + result.stderr
    assert "BROKEN" not in result.stdout
    assert "0 broken" in result.stdout


def test_no_two_modules_import_each_other() -> None:
    assert import_cycles("apfsa_mj", "controllers") == []


def test_the_cycle_finder_finds_a_ring(tmp_path: Path) -> None:
    ring = tmp_path / "ring"
    ring.mkdir()
    (ring / "__init__.py").write_text("")
    (ring / "a.py").write_text("import ring.b\n")
    (ring / "b.py").write_text("import ring.c\n")
    (ring / "c.py").write_text("import ring.a\n")
    (ring / "d.py").write_text("import ring.a\n")
    sys.path.insert(0, str(tmp_path))
    try:
        assert import_cycles("ring") == [["ring.a", "ring.b", "ring.c"]]
    finally:
        sys.path.remove(str(tmp_path))


@pytest.mark.parametrize(
    ("module", "line", "message"),
    [
        # geometry sits below the flight layer
        (
            "apfsa_mj/geometry/_upward.py",
            "import apfsa_mj.flight\n",
            "apfsa_mj.geometry is not allowed to import apfsa_mj.flight",
        ),
        # planners are pure numpy: MuJoCo belongs to apfsa_mj.sim
        (
            "apfsa_mj/planners/_mujoco_here.py",
            "import mujoco\n",
            "apfsa_mj.planners is not allowed to import mujoco",
        ),
        # controllers stand alone
        (
            "controllers/_uses_apfsa.py",
            "import apfsa_mj.scene\n",
            "controllers is not allowed to import apfsa_mj",
        ),
        # the environment sits above the bench and the run: never the other way round
        ("apfsa_mj/experiments/_uses_env.py", "import apfsa_mj.envs\n",
         "apfsa_mj.experiments is not allowed to import apfsa_mj.envs"),
        # and only apfsa_mj.sim talks to MuJoCo, the lidar included
        ("apfsa_mj/envs/_mujoco_here.py", "import mujoco\n",
         "apfsa_mj.envs is not allowed to import mujoco"),
    ],
)
def test_a_deliberate_violation_breaks_a_contract(
    tmp_path: Path, module: str, line: str, message: str
) -> None:
    root = copy_of_the_package(tmp_path)
    (root / module).write_text(f'"""A deliberate violation."""\n\n{line}')
    result = lint_imports(root)
    assert result.returncode != 0
    assert message in result.stdout, result.stdout
