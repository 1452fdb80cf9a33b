"""Tests of apfsa_mj.commands.executor_args: --executor, --ray-address and --ray-retries."""

from __future__ import annotations

import socket
import sys
from pathlib import Path

import pytest

from apfsa_mj.cli import main
from apfsa_mj.commands.executor_args import executor_note

BENCH = ["bench", "--scenarios", "paper-local-minimum", "--planners", "apf", "--runs", "1",
         "--quiet"]  # fmt: skip
ROBUSTNESS = ["robustness", "--scenarios", "paper-local-minimum", "--planners", "apf",
              "--runs", "1", "--wind", "0", "--noise", "none", "--motor", "none",
              "--no-combined", "--quiet"]  # fmt: skip


def free_port() -> int:
    """A loopback port where nothing listens (bound, then released)."""
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return int(probe.getsockname()[1])


@pytest.mark.parametrize("command", [BENCH, ROBUSTNESS], ids=["bench", "robustness"])
def test_ray_without_ray_installed_says_how_to_install_it(
    command: list[str], tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
) -> None:
    monkeypatch.setitem(sys.modules, "ray", None)  # ``import ray`` fails as if not installed
    out = tmp_path / "out"
    assert main([*command, "--executor", "ray", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1
    assert 'pip install "apfsa-mj[ray]"' in err and "Traceback" not in err
    assert not out.exists()


def test_the_local_executor_needs_no_ray(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.setitem(sys.modules, "ray", None)
    out = tmp_path / "out"
    assert main([*BENCH, "--jobs", "1", "--no-figures", "--out", str(out)]) == 0
    assert "bench: 1 runs (1 new, 0 reused) in" in capsys.readouterr().out
    assert (out / "runs.csv").read_text().count("\n") == 2


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (["--ray-address", "auto"], "--ray-address auto: needs --executor ray"),
        (["--ray-retries", "3"], "--ray-retries 3: needs --executor ray"),
        (["--executor", "ray", "--ray-address", "nonsense"], "expected HOST:PORT or auto"),
        (["--executor", "ray", "--ray-address", "127.0.0.1:0"], "expected HOST:PORT or auto"),
        (["--executor", "ray", "--ray-retries", "-1"], "must be >= 0"),
        (["--executor", "dask"], "invalid choice"),
    ],
)
def test_bad_executor_flags_exit_2_with_one_line_and_write_nothing(
    extra: list[str], message: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "out"
    assert main([*BENCH, *extra, "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and message in err, err
    assert not out.exists()


def test_an_address_where_no_cluster_listens_is_refused_at_once(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    import ray

    assert not ray.is_initialized()  # else the address would not be dialled
    address = f"127.0.0.1:{free_port()}"
    out = tmp_path / "out"
    assert main([*BENCH, "--executor", "ray", "--ray-address", address, "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert f"--ray-address {address}: no Ray cluster answers there" in err
    assert len(err.strip().splitlines()) == 1 and not out.exists()


def test_the_executor_note_is_empty_for_local_and_counts_ray_workers() -> None:
    assert executor_note("local", 2, 0) == ""
    assert executor_note("ray", 2, 0) == "ray: 2 workers"
    assert executor_note("ray", 1, 3) == "ray: 1 worker, 3 retried"
