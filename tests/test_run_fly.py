"""``apfsa_mj.run.fly``: plan, fly, write; its output options and hooks; determinism."""

from __future__ import annotations

import csv
import dataclasses
import json
import math
import subprocess
import sys
from pathlib import Path
from typing import Any

import mediapy
import numpy as np
import pytest

from apfsa_mj import outcomes
from apfsa_mj.exceptions import ConfigError
from apfsa_mj.flight.config import FlightConfig
from apfsa_mj.flight.loop import Flight
from apfsa_mj.flight.metrics import reproducible_view
from apfsa_mj.flight.result import Progress
from apfsa_mj.outputs.video import configure_ffmpeg
from apfsa_mj.run.fly import fly
from apfsa_mj.run.options import OutputOptions, RunHooks
from apfsa_mj.run.spec import RunSpec
from apfsa_mj.scenarios import get_scene
from apfsa_mj.scene import Cylinder, EnergyModel, Scene
from apfsa_mj.scene.disturbances import Disturbances, MotorFault, SensorNoiseConfig, WindConfig
from apfsa_mj.sim.rendering import VideoConfig
from tests.flight import corridor, straight_plan

TRACK = FlightConfig(mode="track")
GUIDE = FlightConfig(mode="guide")
RERUN = Path(sys.executable).with_name("rerun")
TREE = Cylinder(center=(30.0, 10.5), radius=1.5, height=10.0)


def strict_json(path: Path) -> Any:
    """Parse ``path`` as JSON that has no NaN or Infinity literals."""

    def reject(token: str) -> None:
        raise ValueError(f"{token} in {path.name}")

    return json.loads(path.read_text(), parse_constant=reject)


def test_a_clear_corridor_is_planned_and_flown_to_the_goal() -> None:
    scene = corridor()
    result = fly(RunSpec.build(scene, "astar", flight=TRACK))
    m = result.metrics
    assert m["reached"], m["end_reason"]
    assert m["collided"] is False
    assert np.linalg.norm(result.log.position[-1] - scene.goal_array) < 1.0
    assert m["flown_length_m"] == pytest.approx(50.0, rel=0.03)
    # The plan was made (A*, on the planning view) and is reported.
    assert result.plan.planner == "astar" and result.plan.success
    assert m["planned_length_m"] == pytest.approx(result.plan.length_m)


def test_without_outputs_nothing_is_written(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.chdir(tmp_path)
    result = fly(
        RunSpec.build(corridor(), "astar", flight=dataclasses.replace(TRACK, time_limit_s=1.0))
    )
    assert list(tmp_path.iterdir()) == []
    assert result.out_dir is None and result.files == {}
    assert "files" not in result.metrics and "video_note" not in result.metrics


def test_a_given_plan_is_flown_instead_of_planning() -> None:
    scene = corridor()
    plan = straight_plan(scene)
    result = fly(RunSpec.build(scene, "astar", flight=TRACK), plan=plan)
    assert result.plan is plan
    assert result.metrics["planned_length_m"] == pytest.approx(50.0)
    assert result.metrics["reached"]


def test_guide_mode_needs_a_reactive_planner(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="cannot guide online"):
        fly(
            RunSpec.build(
                corridor(), "astar", flight=GUIDE, outputs=OutputOptions(tmp_path / "run")
            )
        )
    assert list(tmp_path.iterdir()) == []


def test_the_hooks_see_progress_stop_the_flight_and_count_frames(tmp_path: Path) -> None:
    reports: list[Progress] = []
    frames: list[tuple[int, int]] = []
    polls = [0]

    def stop_requests() -> int:  # asked to stop once the second report (5 s) came
        polls[0] += 1
        return int(len(reports) >= 2)

    hooks = RunHooks(
        progress=reports.append,
        stop_requests=stop_requests,
        video_progress=lambda done, total: frames.append((done, total)),
    )
    out = tmp_path / "run"
    result = fly(
        RunSpec.build(
            corridor(),
            "astar",
            flight=TRACK,
            outputs=OutputOptions(out, video_config=VideoConfig(layout="chase", fps=5)),
        ),
        hooks=hooks,
    )
    m = result.metrics
    assert m["end_reason"] == outcomes.INTERRUPTED
    # Stopped at the next poll after the 500th control step: the next step in Python, or
    # the end of the next compiled run of steps (at most to the next guidance tick).
    steps = m["control_steps"] - 1  # the log's rows: the steps, then the final state
    assert 500 < steps <= 500 + TRACK.control_per_guidance
    assert polls[0] >= 2 * 250 // TRACK.control_per_guidance
    # A report every 250 control steps, while the UAV closes in on the goal.
    assert [round(p.sim_time, 6) for p in reports] == [2.5, 5.0]
    assert all(p.time_limit == TRACK.time_limit(corridor()) for p in reports)
    assert reports[1].distance_to_goal < reports[0].distance_to_goal < 50.0
    assert reports[1].speed > 0.5
    # The interrupted flight's video is complete (the stop came before it rendered).
    total = frames[-1][1]
    assert frames == [(k, total) for k in range(1, total + 1)]
    assert m["video_note"] is None and (out / "video.mp4").is_file()


def test_same_seed_same_metrics() -> None:
    scene = corridor(cylinders=(TREE,))
    a = fly(RunSpec.build(scene, "astar", flight=TRACK)).metrics
    b = fly(RunSpec.build(scene, "astar", flight=TRACK)).metrics
    assert reproducible_view(a) == reproducible_view(b)


STORM = Disturbances(
    wind=WindConfig(mean=(0.0, 2.0, 0.0), gust=3.0),
    noise=SensorNoiseConfig(position=0.05, velocity=0.05, attitude=0.005),
    motor_faults=(MotorFault(1, 0.7),),
    payload_mass_error=0.2,
)


def test_same_seed_same_metrics_and_path_with_disturbances() -> None:
    scene = dataclasses.replace(get_scene("paper-local-minimum"), disturbances=STORM)
    a = fly(RunSpec.build(scene, "apfsa", seed=3, flight=GUIDE))
    b = fly(RunSpec.build(scene, "apfsa", seed=3, flight=GUIDE))
    assert a.metrics["reached"], a.metrics["end_reason"]
    assert reproducible_view(a.metrics) == reproducible_view(b.metrics)
    assert np.array_equal(a.log.position, b.log.position)
    assert np.array_equal(a.log.motor, b.log.motor)
    assert a.metrics["configuration"]["disturbances"] == STORM.to_dict()
    # The seed drives the gusts and the noise: another seed flies another path.
    c = fly(RunSpec.build(scene, "apfsa", seed=4, flight=GUIDE))
    assert c.metrics["disturbances"]["wind_speed_mean_mps"] != pytest.approx(
        a.metrics["disturbances"]["wind_speed_mean_mps"], rel=1e-9
    )
    assert len(c.log) != len(a.log) or not np.array_equal(c.log.position, a.log.position)


# --- divergence: a clean end and complete files ------------------------------------------


def hurricane() -> Scene:
    """A deliberately unstable configuration: a 10 km/s wind. Its drag, sampled at the
    100 Hz control rate, is numerically unstable beyond |v_rel| = m / (0.5 rho CdA dt)
    = 4.3 km/s; the bounds and the energy budget are huge so that nothing else ends the
    run first. It breaks the scene format's limits on purpose (apfsa_mj.scene.limits), so
    it is built in code, not validated: the flight must still end cleanly."""
    big = 1e9
    return (
        Scene(
            name="hurricane",
            bounds=((-big, -big, 0.0), (big, big, big)),
            uav_radius=0.3,
            start=(0.0, 0.0, 5.0),
            goal=(50.0, 0.0, 5.0),
            energy=EnergyModel(w_max=1e300),
            disturbances=Disturbances(wind=WindConfig(mean=(0.0, 1e4, 0.0))),
        )
    )


def test_an_unstable_configuration_diverges_and_still_writes_every_file(
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    monkeypatch.chdir(tmp_path)  # MuJoCo would log warnings to ./MUJOCO_LOG.TXT
    out = tmp_path / "run"
    result = fly(
        RunSpec.build(
            hurricane(),
            "apfsa",
            flight=GUIDE,
            outputs=OutputOptions(out, video_config=VideoConfig(layout="chase")),
        )
    )
    m = strict_json(out / "metrics.json")
    assert m["end_reason"] == outcomes.DIVERGED == "simulation diverged"
    assert "mjWARN_BADQACC" in m["divergence"]
    assert "QACC" in m["divergence"]  # MuJoCo's own text, captured
    assert not (tmp_path / "MUJOCO_LOG.TXT").exists()
    assert m == json.loads(json.dumps(result.metrics))
    with (out / "trajectory.csv").open() as handle:
        rows = list(csv.DictReader(handle))
    assert len(rows) == m["control_steps"] >= 2
    assert all(math.isfinite(float(r["y"])) for r in rows)
    verify = subprocess.run(
        [str(RERUN), "rrd", "verify", str(out / "run.rrd")],
        capture_output=True,
        text=True,
        check=False,
    )
    assert verify.returncode == 0, verify.stderr
    configure_ffmpeg()
    video = mediapy.read_video(str(out / "video.mp4"))
    assert len(video) >= 1 and video.shape[1:] == (480, 640, 3)
    assert sorted(m["files"]) == ["plan", "recording", "scene", "trajectory", "video"]


def test_a_nan_in_the_state_ends_the_run_as_diverged_with_finite_files(
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    monkeypatch.chdir(tmp_path)
    real_tick = Flight._guidance_tick

    def poisoned(self: Flight, seen: list[float], t: float) -> Any:
        if t > 1.0:  # the physics gets a NaN, as from a broken model, whichever path steps
            self.sim.data.qvel[0] = math.nan
        return real_tick(self, seen, t)

    monkeypatch.setattr(Flight, "_guidance_tick", poisoned)
    out = tmp_path / "run"
    fly(
        RunSpec.build(
            corridor(cylinders=(TREE,)),
            "apfsa",
            flight=GUIDE,
            outputs=OutputOptions(out, video=False),
        )
    )
    m = strict_json(out / "metrics.json")
    assert m["end_reason"] == "simulation diverged"
    assert m["divergence"].startswith("MuJoCo warning") or "non-finite" in m["divergence"]
    assert 1.0 < m["flight_time_s"] < 1.1
    assert m["flown_length_m"] > 0 and math.isfinite(m["flown_length_m"])
    verify = subprocess.run(
        [str(RERUN), "rrd", "verify", str(out / "run.rrd")],
        capture_output=True,
        text=True,
        check=False,
    )
    assert verify.returncode == 0, verify.stderr


# --- the vehicle with lagging motors flies demo ------------------------------------------


@pytest.mark.parametrize(
    ("tau", "gains"),
    [
        (0.02, {}),
        # The X2 class's lag, with the default (lag-robust) gains: the attitude gains
        # tuned for instant motors (220, 26) let demo's low passes touch the ground here
        # and kept a motor at its limit on 3.2 % of the steps.
        (0.05, {}),
    ],
)
def test_with_lagging_motors_apfsa_flies_demo_to_the_goal_without_contact(
    tau: float, gains: dict[str, float]
) -> None:
    spec = RunSpec.build(
        get_scene("demo"), "apfsa", flight_overrides=gains,
        disturbances=Disturbances(motor_lag=tau),
    )
    m = fly(spec).metrics
    assert m["end_reason"] == outcomes.REACHED
    assert m["contacts"]["total_events"] == 0 and m["no_fly_violations"]["total_events"] == 0
    assert m["configuration"]["disturbances"]["motor_lag"] == tau
    assert m["disturbances"]["summary"] == f"motor lag {1000 * tau:g} ms"
    assert m["flight_quality"]["motor_limit_fraction"] < 0.005  # issue 18's bound
