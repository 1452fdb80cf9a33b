"""Fault injection through the command line: each case of issue 17, reproduced.

Hostile input, full disks and concurrent runs must end in one line on stderr and exit
status 2: no traceback, no hang, nothing clobbered and no temporary file left. Every
command runs as its own process under a timeout, so a hang fails the test instead of
stalling the suite. A full disk is a small tmpfs where mounting one is permitted (root in
a container, as in CI here) and otherwise a writer that fails with ENOSPC.
"""

from __future__ import annotations

import errno
import json
import os
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from apfsa_mj.cli import main
from tests.test_scene_limits import TINY  # the small scene of the limit tests

TIMEOUT_S = 120.0  # far above what any of these takes: only a hang reaches it

QUICK_FLIGHT = ("--no-video", "--time-limit-s", "2")


def cli(*args: str, cwd: Path, timeout: float = TIMEOUT_S) -> subprocess.CompletedProcess[str]:
    """``apfsa-mj ARGS`` as its own process in ``cwd``; a hang fails the test."""
    env = dict(os.environ, MUJOCO_GL="egl")
    return subprocess.run(
        [sys.executable, "-m", "apfsa_mj", *args], cwd=cwd, env=env, capture_output=True,
        text=True, timeout=timeout, check=False,
    )  # fmt: skip


def refused(proc: subprocess.CompletedProcess[str], *words: str) -> str:
    """Assert exit 2 with one error line (naming ``words``) and no traceback; return it."""
    assert "Traceback" not in proc.stderr, proc.stderr
    errors = [line for line in proc.stderr.splitlines() if line.startswith("apfsa-mj: error:")]
    assert proc.returncode == 2 and len(errors) == 1, (proc.returncode, proc.stderr)
    for word in words:
        assert word in errors[0], errors[0]
    return errors[0]


def scene_file(folder: Path, name: str = "tiny.json", **changes: Any) -> Path:
    path = folder / name
    path.write_text(json.dumps({**TINY, **changes}))
    return path


def leftovers(folder: Path) -> list[str]:
    """Temporary files, staging folders and locks anywhere under ``folder``."""
    return sorted(p.name for p in folder.rglob(".*") if ".tmp" in p.name or ".partial-" in
                  p.name or p.name.endswith(".lock"))  # fmt: skip


@pytest.fixture
def full_disk(tmp_path: Path) -> Iterator[Path | None]:
    """A 256 kB tmpfs (None where mounting is not permitted)."""
    mount = tmp_path / "small-disk"
    mount.mkdir()
    try:
        done = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=256k", "tmpfs", str(mount)],
                              capture_output=True, timeout=30, check=False)  # fmt: skip
    except (OSError, subprocess.SubprocessError):
        done = None
    if done is None or done.returncode != 0:
        yield None
        return
    try:
        yield mount
    finally:
        subprocess.run(["umount", "-l", str(mount)], capture_output=True, timeout=30,
                       check=False)  # fmt: skip


# --- 1. a full disk -----------------------------------------------------------------------


@pytest.mark.parametrize("disk", ["tmpfs", "failing writer"])
def test_fly_on_a_full_disk_ends_with_one_line_and_keeps_the_earlier_folder(
    tmp_path: Path, full_disk: Path | None, monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str], disk: str,
) -> None:
    scene = scene_file(tmp_path)
    if disk == "tmpfs" and full_disk is None:
        pytest.skip("needs a small tmpfs (mount not permitted here): the failing writer runs")
    if disk == "failing writer":  # every write fails as on a full disk
        def no_space(fd: int) -> None:
            raise OSError(errno.ENOSPC, "No space left on device")

        monkeypatch.setattr("apfsa_mj.io.os.fsync", no_space)
        out = tmp_path / "run"
        out.mkdir()
        (out / "metrics.json").write_text('{"earlier": true}')
        assert main(["fly", str(scene), "--out", str(out), *QUICK_FLIGHT]) == 2
        stdout, stderr = capsys.readouterr()
        assert "No space left on device" in stderr.splitlines()[-1]
    else:
        out = full_disk / "run"
        out.mkdir()
        (out / "metrics.json").write_text('{"earlier": true}')
        # 5 s of flight: scene, plan and trajectory fit in 256 kB, the Rerun recording
        # does not (before, Rerun's writer then blocked the process for ever).
        proc = cli("fly", str(scene), "--out", str(out), "--no-video", "--time-limit-s", "5",
                   cwd=tmp_path)  # fmt: skip
        refused(proc, "No space left on device", str(out), "is as it was")
        stdout = proc.stdout
        assert leftovers(full_disk) == []
    # The flight's summary is still printed; the earlier run folder is as it was.
    assert stdout.startswith("NOT REACHED: time limit") or stdout.startswith("REACHED")
    assert sorted(p.name for p in out.iterdir()) == ["metrics.json"]
    assert json.loads((out / "metrics.json").read_text()) == {"earlier": True}


def test_rerun_s_writer_cannot_hang_a_run_on_a_full_disk(full_disk: Path | None) -> None:
    if full_disk is None:
        pytest.skip("needs a small tmpfs (mount not permitted here)")
    code = (
        "from apfsa_mj.outputs.recording import write_recording\n"
        "from apfsa_mj.flight.log import FlightRecorder\n"
        "from apfsa_mj.scenarios import get_scene\n"
        "import numpy as np, sys\n"
        "scene = get_scene('demo')\n"
        "log = FlightRecorder(nq=7, n_movers=2).finish()\n"
        "series = {f's{i}': (np.arange(20000.0), np.random.rand(20000)) for i in range(4)}\n"
        "try:\n"
        f"    write_recording({str(full_disk / 'run.rrd')!r}, scene, log, series=series)\n"
        "except OSError as err:\n"
        "    print(err)\n"
        "    sys.exit(2)\n"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=TIMEOUT_S, check=False)  # fmt: skip
    assert proc.returncode == 2 and "No space left on device" in proc.stdout, proc.stderr
    assert list(full_disk.iterdir()) == []


def test_plan_and_bench_on_a_full_disk_end_with_one_line(
    tmp_path: Path, full_disk: Path | None
) -> None:
    if full_disk is None:
        pytest.skip("needs a small tmpfs (mount not permitted here); the fake writer covers fly")
    (full_disk / "filler").write_bytes(b"x" * 250_000)  # leave almost nothing
    scene = scene_file(tmp_path)
    refused(cli("plan", str(scene), "--out", str(full_disk / "plan.json"), cwd=tmp_path),
            "No space left on device")  # fmt: skip
    refused(cli("bench", "--scenarios", str(scene), "--planners", "apf", "--runs", "2",
                "--jobs", "1", "--quiet", "--out", str(full_disk / "bench"), cwd=tmp_path),
            "No space left on device")  # fmt: skip
    assert leftovers(full_disk) == []


# --- 2. endless and blocking scene files ----------------------------------------------------


@pytest.mark.parametrize("kind", ["zero", "fifo"])
def test_an_endless_or_blocking_scene_file_is_refused_before_it_is_read(
    tmp_path: Path, kind: str
) -> None:
    if kind == "zero":
        path, what = "/dev/zero", "is a character device, not a regular file"
    else:
        os.mkfifo(tmp_path / "scene.json")  # no writer: reading would block for ever
        path, what = str(tmp_path / "scene.json"), "is a FIFO, not a regular file"
    refused(cli("scene", "validate", path, cwd=tmp_path), what)
    refused(cli("plan", path, cwd=tmp_path), what)
    refused(cli("fly", path, "--out", str(tmp_path / "run"), cwd=tmp_path), what)
    assert not (tmp_path / "run").exists()


# --- 3. outputs that must not be replaced ---------------------------------------------------


def test_out_never_replaces_a_link_a_fifo_a_device_or_the_input(tmp_path: Path) -> None:
    scene = scene_file(tmp_path)
    kept = tmp_path / "kept.json"
    kept.write_text("mine")
    link = tmp_path / "link.json"
    link.symlink_to(kept)
    fifo = tmp_path / "fifo.json"
    os.mkfifo(fifo)
    for out, what in ((link, "is a symbolic link"), (fifo, "is a FIFO"),
                      (Path("/dev/full"), "is a character device"),
                      (scene, "is the input file")):  # fmt: skip
        refused(cli("plan", str(scene), "--out", str(out), cwd=tmp_path), what)
    refused(cli("scene", "export", "demo", "--out", str(link), cwd=tmp_path), "symbolic link")
    assert kept.read_text() == "mine" and link.is_symlink()
    assert json.loads(scene.read_text()) == TINY  # plan X.json --out X.json kept the scene
    assert Path("/dev/full").is_char_device()
    folder_link = tmp_path / "runs"
    (tmp_path / "real").mkdir()
    folder_link.symlink_to(tmp_path / "real")
    refused(cli("fly", str(scene), "--out", str(folder_link), cwd=tmp_path), "symbolic link")
    project = tmp_path / "project"
    project.mkdir()
    inside = scene_file(project)
    refused(cli("fly", str(inside), "--out", str(project), cwd=tmp_path), "input file")
    assert sorted(p.name for p in project.iterdir()) == ["tiny.json"]
    assert list((tmp_path / "real").iterdir()) == []


# --- 4 and 5. numbers no planner can take ---------------------------------------------------


@pytest.mark.parametrize(
    ("changes", "planner", "what"),
    [
        ({"moving_spheres": [{**TINY["moving_spheres"][0], "motion": {
            **TINY["moving_spheres"][0]["motion"], "omega": 1e300}}]}, "apfsa",
         "omega: 1e+300 must be <= 100"),
        ({"moving_spheres": [{**TINY["moving_spheres"][0], "motion": {
            **TINY["moving_spheres"][0]["motion"], "omega": 1e10}}]}, "apfsa", "omega"),
        ({"moving_spheres": [{**TINY["moving_spheres"][0], "motion": {
            **TINY["moving_spheres"][0]["motion"], "omega": 1e5}}]}, "apfsa", "omega"),
        ({"bounds": [[0, 0, 0], [1e308, 40, 20]]}, "rrt", "bounds[1][0]: 1e+308 must be <="),
        ({"bounds": [[0, 0, 0], [1e6, 1e6, 20]]}, "astar", "bounds[1][0]: 1000000.0 must be"),
        ({"planner": {"apfsa": {"eta": -1}}}, "apfsa", "planner.apfsa.eta = -1.0 must be > 0"),
        ({"planner": {"apfsa": {"etta": 1}}}, "apfsa", "planner.apfsa.etta: unknown parameter"),
        ({"planner": {"astar": {"cell_m": 0.001}}}, "astar", "planner.astar.cell_m 0.001 m"),
    ],
)  # fmt: skip
def test_scenes_that_crashed_or_hung_the_planners_are_refused_by_validation(
    tmp_path: Path, changes: dict[str, Any], planner: str, what: str
) -> None:
    scene = scene_file(tmp_path, **changes)
    refused(cli("scene", "validate", str(scene), cwd=tmp_path), what)
    refused(cli("plan", str(scene), "--planner", planner, cwd=tmp_path), what)


def test_settings_that_would_allocate_without_bound_are_refused_at_once(tmp_path: Path) -> None:
    scene = scene_file(tmp_path)
    started = time.monotonic()
    refused(cli("plan", str(scene), "--planner", "astar", "--set", "cell_m=0.001", cwd=tmp_path),
            "grid cells", "at most 1e+07")  # fmt: skip
    wide = scene_file(tmp_path, "wide.json", bounds=[[0, 0, 0], [10000, 10000, 20]])
    refused(cli("plan", str(wide), "--planner", "astar", cwd=tmp_path), "use a coarser cell_m")
    refused(cli("plan", str(wide), "--planner", "apfsa-plus", cwd=tmp_path), "hint grid")
    assert time.monotonic() - started < TIMEOUT_S / 2


def test_a_401_digit_integer_is_one_line_wherever_a_number_goes(tmp_path: Path) -> None:
    big = "9" * 401
    scene = tmp_path / "big.json"
    scene.write_text(json.dumps(TINY).replace('"height": 12', f'"height": {big}'))
    for args in (("scene", "validate", str(scene)), ("plan", str(scene))):
        refused(cli(*args, cwd=tmp_path), "cylinders[0].height", "larger than a float holds")
    section = tmp_path / "section.json"
    section.write_text(json.dumps({**TINY, "flight": {"safety_margin_m": 0}}).replace(
        '"safety_margin_m": 0', f'"safety_margin_m": {big}'))
    refused(cli("scene", "validate", str(section), cwd=tmp_path), "flight.safety_margin_m")
    refused(cli("plan", str(scene_file(tmp_path)), "--set", f"eta={big}", cwd=tmp_path), "eta")


def test_a_scene_name_of_250_characters_flies_into_a_default_folder(tmp_path: Path) -> None:
    scene = scene_file(tmp_path, name="x" * 250)
    proc = cli("fly", str(scene), *QUICK_FLIGHT, cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    (run,) = (tmp_path / "recordings").iterdir()
    assert len(run.name) < 100 and (run / "metrics.json").is_file()


def test_plan_into_procfs_or_sysfs_is_one_line(tmp_path: Path) -> None:
    scene = scene_file(tmp_path)
    for out in ("/proc/self/plan.json", "/sys/plan.json", "/proc/plan.json"):
        refused(cli("plan", str(scene), "--out", out, cwd=tmp_path))
    refused(cli("plan", str(scene), "--out", str(tmp_path / ("p" * 300 + ".json")),
                cwd=tmp_path), "File name too long")  # fmt: skip


# --- 6. concurrent runs and reruns ----------------------------------------------------------


def test_a_second_fly_on_the_same_out_is_refused_and_the_first_s_folder_is_whole(
    tmp_path: Path,
) -> None:
    scene = scene_file(tmp_path)
    # A 2 km route at the finest timestep: the first run is still flying when the second
    # comes, however slow the machine.
    long = scene_file(tmp_path, "long.json", bounds=[[0, 0, 0], [2000, 40, 20]],
                      goal=[1995, 35, 5])  # fmt: skip
    out = tmp_path / "run"
    first = subprocess.Popen(
        [sys.executable, "-m", "apfsa_mj", "fly", str(long), "--out", str(out), "--no-video",
         "--timestep", "1e-4", "--time-limit-s", "3600"],
        cwd=tmp_path, env=dict(os.environ, MUJOCO_GL="egl"), stdout=subprocess.PIPE,
        stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    try:
        deadline = time.monotonic() + TIMEOUT_S
        while not (tmp_path / ".run.lock").exists() and time.monotonic() < deadline:
            assert first.poll() is None, first.communicate()
            time.sleep(0.05)
        second = cli("fly", str(scene), "--planner", "apf", "--out", str(out), *QUICK_FLIGHT,
                     cwd=tmp_path)  # fmt: skip
        refused(second, f"process {first.pid} is writing there")
        first.send_signal(signal.SIGTERM)
        _, stderr = first.communicate(timeout=TIMEOUT_S)
        assert first.returncode == 143, stderr
    finally:
        if first.poll() is None:
            first.kill()
            first.wait()
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["planner"] == "apfsa" and metrics["end_reason"] == "interrupted"
    assert sorted(p.name for p in out.iterdir()) == [
        "metrics.json", "plan.json", "run.rrd", "scene.json", "trajectory.csv"
    ]
    assert leftovers(tmp_path) == []


def test_a_no_video_rerun_leaves_no_video_of_the_earlier_run(tmp_path: Path) -> None:
    scene = scene_file(tmp_path)
    out = tmp_path / "run"
    with_video = cli("fly", str(scene), "--out", str(out), "--time-limit-s", "1",
                     "--video-fps", "2", cwd=tmp_path)  # fmt: skip
    assert with_video.returncode == 0 and (out / "video.mp4").is_file(), with_video.stderr
    again = cli("fly", str(scene), "--out", str(out), *QUICK_FLIGHT, cwd=tmp_path)
    assert again.returncode == 0, again.stderr
    assert not (out / "video.mp4").exists()
    assert "video" not in json.loads((out / "metrics.json").read_text())["files"]


# --- 8. prompt stops and bounded work --------------------------------------------------------


def test_a_timestep_no_stop_could_interrupt_is_refused(tmp_path: Path) -> None:
    scene = scene_file(tmp_path)
    refused(cli("fly", str(scene), "--timestep", "1e-9", cwd=tmp_path),
            "timestep: 1e-09 must be in [0.0001, 0.005] s")  # fmt: skip
    refused(cli("fly", str(scene), "--control-rate-hz", "0.001", cwd=tmp_path),
            "control_rate_hz")  # fmt: skip


def test_sigterm_ends_a_flight_at_the_finest_timestep_within_seconds(tmp_path: Path) -> None:
    scene = scene_file(tmp_path)
    out = tmp_path / "run"
    proc = subprocess.Popen(
        [sys.executable, "-m", "apfsa_mj", "fly", str(scene), "--out", str(out), "--no-video",
         "--timestep", "1e-4", "--time-limit-s", "600"],
        cwd=tmp_path, env=dict(os.environ, MUJOCO_GL="egl"), stdout=subprocess.PIPE,
        stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    try:
        assert proc.stderr is not None
        deadline = time.monotonic() + TIMEOUT_S
        for line in proc.stderr:  # the flight's first progress line: it is flying
            if line.startswith("[fly]") or time.monotonic() > deadline:
                break
        sent = time.monotonic()
        proc.send_signal(signal.SIGTERM)
        proc.communicate(timeout=TIMEOUT_S)
        elapsed = time.monotonic() - sent
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 143
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["end_reason"] == "interrupted"
    # The flight ends on the next control step (100 physics steps, milliseconds); the
    # rest is writing the files on a shared machine.
    assert elapsed < 30.0


def test_huge_ranges_and_run_counts_are_refused_before_any_work(tmp_path: Path) -> None:
    started = time.monotonic()
    refused(cli("robustness", "--scenarios", "forest:0-99999999", "--out", str(tmp_path / "r"),
                cwd=tmp_path), "100000000 scenes", "at most 10000")  # fmt: skip
    refused(cli("bench", "--scenarios", "paper-local-minimum", "--runs", "1000000000",
                "--out", str(tmp_path / "b"), cwd=tmp_path), "at most 1000000")  # fmt: skip
    assert time.monotonic() - started < TIMEOUT_S / 2
    assert not (tmp_path / "r").exists() and not (tmp_path / "b").exists()


# --- the commands added since: scene generate, evaluate-policy, Ray, lidar, reference ---------


@pytest.mark.parametrize(
    ("args", "words"),
    [
        (("--size", "1e308", "1e308", "--density", "25"), ("--size", "largest side")),
        (("--size", "100", "100", "--trees", "5", "--height", "1e300"), ("--height",)),
    ],
)
def test_scene_generate_never_writes_a_scene_validate_refuses(
    tmp_path: Path, args: tuple[str, ...], words: tuple[str, ...]
) -> None:
    out = tmp_path / "g.json"
    refused(cli("scene", "generate", *args, "--out", str(out), cwd=tmp_path), *words)
    assert not out.exists() and not leftovers(tmp_path)


def test_evaluate_policy_refuses_unbounded_work_and_unwritable_folders_in_one_line(
    tmp_path: Path,
) -> None:
    policy = ("evaluate-policy", "apfsa_mj.envs:GuidancePolicy", "--scenarios", "demo")
    refused(cli(*policy, "--episodes", "100000000000", cwd=tmp_path), "at most 1000000")
    refused(cli(*policy, "--episodes", "9" * 401, cwd=tmp_path), "at most 1000000")
    # a lidar of 3e9 beams once allocated until killed
    refused(cli(*policy, "--episodes", "1", "--env-set", "observe.lidar.azimuths=1000000000",
                cwd=tmp_path), "beams", "at most 4096")  # fmt: skip
    proc = cli(*policy, "--episodes", "1", "--out", "/proc/evaluation", cwd=tmp_path)
    refused(proc, "/proc/evaluation")
    assert proc.stderr.count("\n") == 1  # no header line before the error


def test_reference_limits_ruckig_cannot_plan_are_refused_before_the_flight(
    tmp_path: Path,
) -> None:
    scene = scene_file(tmp_path)
    for setting in ("reference.max_jerk_xy=1e-300", "reference.max_speed_xy=1e300"):
        refused(cli("fly", str(scene), *QUICK_FLIGHT, "--flight-set", setting, cwd=tmp_path),
                setting.split("=")[0], "must be a finite number in")  # fmt: skip
    assert not (tmp_path / "recordings").exists()


def test_ray_retries_beyond_the_cap_are_one_line(tmp_path: Path) -> None:
    pytest.importorskip("ray")
    proc = cli("bench", "--scenarios", str(scene_file(tmp_path)), "--planners", "apf",
               "--runs", "1", "--executor", "ray", "--ray-retries", "9" * 401,
               "--out", str(tmp_path / "b"), cwd=tmp_path)  # fmt: skip
    refused(proc, "--ray-retries", "<= 100")
    assert not (tmp_path / "b").exists()
