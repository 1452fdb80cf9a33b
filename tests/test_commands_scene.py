"""``apfsa-mj scene``: validate, list, export; bad input exits 2 with one line."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest

from apfsa_mj.cli import main
from apfsa_mj.scenarios import SCENARIOS, get_scene
from apfsa_mj.scene import load_scene
from tests.test_scene_parse import MALFORMED, broken


def run_cli(args: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str, str]:
    status = main(args)
    out, err = capsys.readouterr()
    return status, out, err


@pytest.mark.parametrize(("path", "value", "message"), MALFORMED, ids=[m[2] for m in MALFORMED])
def test_validate_rejects_each_rule_with_one_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], path: str, value: Any, message: str
) -> None:
    file = tmp_path / "bad.json"
    file.write_text(json.dumps(broken(path, value)))
    status, out, err = run_cli(["scene", "validate", str(file)], capsys)
    assert status == 2
    assert out == ""
    lines = err.strip().splitlines()
    assert len(lines) == 1
    assert message in lines[0]
    assert "Traceback" not in err


def test_validate_accepts_a_valid_file(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    file = tmp_path / "ok.json"
    file.write_text(json.dumps(broken("name", "fine")))
    status, out, _ = run_cli(["scene", "validate", str(file)], capsys)
    assert status == 0
    assert out.startswith("ok  fine:")
    # One line, with how hard the scene is.
    assert out.count("\n") == 1
    assert "straight line" in out and "% blocked" in out and "obstacle density" in out
    assert "narrowest passage on A*'s path" in out or "A* finds no path" in out


def test_list_names_every_builtin(capsys: pytest.CaptureFixture[str]) -> None:
    status, out, _ = run_cli(["scene", "list"], capsys)
    assert status == 0
    for name in SCENARIOS:
        assert name in out
    assert "forest:SEED" in out


@pytest.mark.parametrize("name", [*SCENARIOS, "forest:0", "forest:41"])
def test_export_writes_the_registered_scene(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], name: str
) -> None:
    out_file = tmp_path / "scene.json"
    status, _, _ = run_cli(["scene", "export", name, "--out", str(out_file)], capsys)
    assert status == 0
    assert load_scene(out_file) == get_scene(name)


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["scene", "export", "nowhere", "--out", "X"], "unknown scenario 'nowhere'"),
        (["scene", "export", "forest:-3", "--out", "X"], "the seed must be >= 0"),
        (["scene", "export", "demo", "--out", "{tmp}"], "is a directory"),
        (["scene", "export", "demo", "--out", "{tmp}/no/such/dir/s.json"], "does not exist"),
        (["scene", "export", "demo"], "the following arguments are required: --out"),
        (["scene", "validate", "{tmp}"], "is a directory"),
        (["scene", "frobnicate"], "invalid choice: 'frobnicate'"),
        (["scene", "generate", "--size", "100", "100", "--trees", "5000", "--out", "{tmp}/f.json"],
         "5000 trees do not fit in 100 x 100 m"),
        (["scene", "generate", "--size", "200", "200", "--trees", "3000", "--gap", "2", "--out",
          "{tmp}/f.json"], "placed only"),
        (["scene", "generate", "--size", "0", "100", "--out", "{tmp}/f.json"], "--size"),
        (["scene", "generate", "--trees", "5", "--density", "3", "--out", "{tmp}/f.json"],
         "not allowed with argument"),
        (["nonsense"], "invalid choice: 'nonsense'"),
    ],
)
def test_bad_arguments_exit_2_with_one_line_and_write_nothing(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], args: list[str], message: str
) -> None:
    args = [a.replace("{tmp}", str(tmp_path)) for a in args]
    before = sorted(tmp_path.rglob("*"))
    status, out, err = run_cli(args, capsys)
    assert status == 2
    assert out == ""
    assert len(err.strip().splitlines()) == 1, err
    assert message in err
    assert sorted(tmp_path.rglob("*")) == before
    assert not Path("X").exists()


def test_console_script_has_no_traceback(tmp_path: Path) -> None:
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps(broken("cylinders.0.radius", -1.0)))
    proc = subprocess.run(
        [sys.executable, "-m", "apfsa_mj", "scene", "validate", str(bad)],
        capture_output=True,
        text=True,
        check=False,
    )
    assert proc.returncode == 2
    assert proc.stdout == ""
    assert proc.stderr.strip().endswith("cylinders[0].radius: -1.0 must be > 0")
    assert len(proc.stderr.strip().splitlines()) == 1


def test_generate_writes_a_seeded_forest_of_the_size_and_density_asked_for(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out_file = tmp_path / "big.json"
    args = ["scene", "generate", "--size", "800", "500", "--density", "20", "--no-fly", "6",
            "--seed", "4", "--out", str(out_file)]
    status, out, _ = run_cli(args, capsys)
    assert status == 0 and "800 trees" in out
    scene = load_scene(out_file)
    assert len(scene.cylinders) == 800 and len(scene.spheres) == 6
    assert scene.bounds == ((0.0, 0.0, 0.0), (800.0, 500.0, 20.0))
    again = tmp_path / "again.json"
    assert run_cli([*args[:-1], str(again)], capsys)[0] == 0
    assert load_scene(again).cylinders == scene.cylinders  # the seed reproduces it


def test_validate_describes_a_km_scale_area_where_a_star_declines(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """A valid 3 km area is ok: its difficulty is measured on the grids' scale, and A*'s
    refusal of a 1 m grid over it is said on the line, not turned into an error."""
    big = tmp_path / "big.json"
    args = ["scene", "generate", "--size", "3000", "3000", "--density", "2", "--no-fly", "3",
            "--seed", "1", "--out", str(big)]  # fmt: skip
    assert run_cli(args, capsys)[0] == 0
    status, out, err = run_cli(["scene", "validate", str(big)], capsys)
    assert status == 0 and err == "", err
    assert out.startswith("ok  ") and "1800 trees" in out
    assert "obstacle density" in out and "A* declines: planner.astar.cell_m" in out
