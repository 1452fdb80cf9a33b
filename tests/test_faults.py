"""Disturbances in the MuJoCo loop: faults the controller does not know, the noisy state it
sees, divergence that still leaves complete files, the safety margin, determinism, SIGTERM.
"""

from __future__ import annotations

import csv
import dataclasses
import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import mediapy
import numpy as np
import pytest

from apfsa_mj.cli import main
from apfsa_mj.flight.guidance import FieldGuidance
from apfsa_mj.flight.metrics import reproducible_view
from apfsa_mj.flight.runner import DIVERGED, FlightConfig, fly, scene_flight_config
from apfsa_mj.outputs.video import VideoConfig, configure_ffmpeg, frame_indices
from apfsa_mj.scenarios import get_scene
from apfsa_mj.scene import Cylinder, EnergyModel, Scene, load_scene, validated
from apfsa_mj.scene.disturbances import Disturbances, MotorFault, SensorNoiseConfig, WindConfig
from apfsa_mj.sim.simulation import Simulation
from controllers import CascadedPD, Reference

GUIDE = FlightConfig(mode="guide")
RERUN = Path(sys.executable).with_name("rerun")


def corridor(**fields: Any) -> Scene:
    """A 60 m corridor from (5, 10, 3) to (55, 10, 3) with a tree near the line."""
    base: dict[str, Any] = {
        "name": "corridor",
        "bounds": ((0.0, 0.0, 0.0), (60.0, 20.0, 10.0)),
        "uav_radius": 0.3,
        "start": (5.0, 10.0, 3.0),
        "goal": (55.0, 10.0, 3.0),
        "cylinders": (Cylinder(center=(30.0, 10.5), radius=1.5, height=10.0),),
    }
    return validated(Scene(**{**base, **fields}))


def strict_json(path: Path) -> Any:
    """Parse ``path`` as JSON that has no NaN or Infinity literals."""

    def reject(token: str) -> None:
        raise ValueError(f"{token} in {path.name}")

    return json.loads(path.read_text(), parse_constant=reject)


# --- the controller against a fault it does not know ------------------------------------


def test_the_vertical_integral_removes_the_offset_a_payload_leaves_a_pure_pd() -> None:
    """+20 % unknown payload: a pure PD settles ``0.2 g / K_p`` low; the integral of the
    default gains brings the UAV back to its reference."""
    from controllers import PDGains
    from tests.flight import STEPS_PER_CONTROL
    from tests.flight import fly as fly_controller

    hold = (5.0, 10.0, 3.0)
    settled = {}
    for ki_z in (0.0, PDGains().ki_z):
        sim = Simulation.from_scene(corridor(), disturbances=Disturbances(payload_mass_error=0.2))
        sim.reset(list(hold), yaw=0.0)
        gains = PDGains(ki_z=ki_z)
        ctl = CascadedPD(sim.vehicle, gains, period_s=STEPS_PER_CONTROL * sim.timestep)
        record = fly_controller(sim, lambda t: Reference.hold(hold), 12.0, ctl)
        settled[ki_z] = float(np.mean(record.position[record.t > 10.0, 2]))
        assert not any(st.violation or st.diverged for st in record.status)
    assert 3.0 - settled[0.0] == pytest.approx(0.2 * 9.81 / PDGains().kp_z, rel=0.05)
    assert abs(3.0 - settled[PDGains().ki_z]) < 0.01


# --- what the guidance and the controller see -------------------------------------------


def test_guidance_and_controller_see_the_noisy_state_and_the_log_the_true_one(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    controller_seen: list[list[float]] = []
    guidance_seen: list[np.ndarray] = []

    class RecordingPD(CascadedPD):
        def update_flat(self, state: Any, *args: Any, **kwargs: Any) -> list[float]:
            controller_seen.append(list(state))
            return super().update_flat(state, *args, **kwargs)

    original = FieldGuidance.update

    def recording_update(self: FieldGuidance, position: np.ndarray, *args: Any) -> Any:
        guidance_seen.append(np.array(position))
        return original(self, position, *args)

    monkeypatch.setattr("apfsa_mj.flight.runner.CascadedPD", RecordingPD)
    monkeypatch.setattr(FieldGuidance, "update", recording_update)
    noise = SensorNoiseConfig(position=0.05, velocity=0.1)
    scene = corridor(disturbances=Disturbances(noise=noise))
    result = fly(scene, "apfsa", config=dataclasses.replace(GUIDE, time_limit_s=4.0),
                 video=False)
    log = result.log
    seen = np.array(controller_seen)
    n = len(seen)
    assert n >= 300 and len(log) == n + 1  # plus the final state
    position_error = seen[:, 0:3] - log.position[:n]
    velocity_error = seen[:, 7:10] - log.velocity[:n]
    assert position_error.std(axis=0) == pytest.approx([0.05] * 3, rel=0.2)
    assert velocity_error.std(axis=0) == pytest.approx([0.1] * 3, rel=0.2)
    assert np.array_equal(seen[:, 3:7], log.quaternion[:n])  # no attitude noise configured
    # Guidance ticks every 4th control step and sees the same measurement.
    ticks = np.array(guidance_seen)
    assert np.array_equal(ticks, seen[::4, 0:3][: len(ticks)])
    reported = result.metrics["disturbances"]["position_error_rms_m"]
    assert reported == pytest.approx(float(np.sqrt((position_error**2).sum(1).mean())), rel=1e-6)


# --- divergence: a clean end and complete files ------------------------------------------


def hurricane() -> Scene:
    """A deliberately unstable configuration: a 10 km/s wind. Its drag, sampled at the
    100 Hz control rate, is numerically unstable beyond |v_rel| = m / (0.5 rho CdA dt)
    = 4.3 km/s; the bounds and the energy budget are huge so that nothing else ends the
    run first."""
    big = 1e9
    return validated(Scene(
        name="hurricane", bounds=((-big, -big, 0.0), (big, big, big)), uav_radius=0.3,
        start=(0.0, 0.0, 5.0), goal=(50.0, 0.0, 5.0), energy=EnergyModel(w_max=1e300),
        disturbances=Disturbances(wind=WindConfig(mean=(0.0, 1e4, 0.0))),
    ))


def test_an_unstable_configuration_diverges_and_still_writes_every_file(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
) -> None:
    monkeypatch.chdir(tmp_path)  # MuJoCo would log warnings to ./MUJOCO_LOG.TXT
    out = tmp_path / "run"
    result = fly(hurricane(), "apfsa", config=GUIDE, out_dir=out,
                 video_config=VideoConfig(layout="chase"))
    m = strict_json(out / "metrics.json")
    assert m["end_reason"] == DIVERGED == "simulation diverged"
    assert "mjWARN_BADQACC" in m["divergence"]
    assert "QACC" in m["divergence"]  # MuJoCo's own text, captured
    assert not (tmp_path / "MUJOCO_LOG.TXT").exists()
    assert m == json.loads(json.dumps(result.metrics))
    with (out / "trajectory.csv").open() as handle:
        rows = list(csv.DictReader(handle))
    assert len(rows) == m["control_steps"] >= 2
    assert all(math.isfinite(float(r["y"])) for r in rows)
    verify = subprocess.run([str(RERUN), "rrd", "verify", str(out / "run.rrd")],
                            capture_output=True, text=True, check=False)
    assert verify.returncode == 0, verify.stderr
    configure_ffmpeg()
    video = mediapy.read_video(str(out / "video.mp4"))
    assert len(video) >= 1 and video.shape[1:] == (480, 640, 3)
    assert sorted(m["files"]) == ["plan", "recording", "scene", "trajectory", "video"]


def test_a_nan_in_the_state_ends_the_run_as_diverged_with_finite_files(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
) -> None:
    monkeypatch.chdir(tmp_path)
    real_step = Simulation.step

    def poisoned(self: Simulation, n: int = 1) -> Any:
        if self.time > 1.0:
            self.data.qvel[0] = math.nan  # as a NaN from a broken model would
        return real_step(self, n)

    monkeypatch.setattr(Simulation, "step", poisoned)
    out = tmp_path / "run"
    fly(corridor(), "apfsa", config=GUIDE, out_dir=out, video=False)
    m = strict_json(out / "metrics.json")
    assert m["end_reason"] == "simulation diverged"
    assert m["divergence"].startswith("MuJoCo warning") or "non-finite" in m["divergence"]
    assert 1.0 < m["flight_time_s"] < 1.1
    assert m["flown_length_m"] > 0 and math.isfinite(m["flown_length_m"])
    verify = subprocess.run([str(RERUN), "rrd", "verify", str(out / "run.rrd")],
                            capture_output=True, text=True, check=False)
    assert verify.returncode == 0, verify.stderr


# --- safety margin ------------------------------------------------------------------------


def test_a_larger_safety_margin_gives_a_larger_flown_clearance() -> None:
    scene = corridor()
    flown = {}
    for margin in (0.0, 1.0, 2.0):
        m = fly(scene, "apfsa", config=dataclasses.replace(GUIDE, safety_margin_m=margin),
                video=False).metrics
        assert m["reached"], m["end_reason"]
        assert m["configuration"]["flight"]["safety_margin_m"] == margin
        flown[margin] = m["min_clearance_m"]["trees"]
    assert flown[0.0] < flown[1.0] < flown[2.0], flown
    assert flown[1.0] > 0.9 * 1.0 and flown[2.0] > 0.9 * 2.0, flown


def test_safety_margin_from_the_cli_and_from_the_scene_file(
    tmp_path: Path, capsys: pytest.CaptureFixture[str],
) -> None:
    data = corridor().to_dict()
    data["flight"] = {"safety_margin_m": 1.5}
    scene_file = tmp_path / "corridor.json"
    scene_file.write_text(json.dumps(data))
    assert main(["fly", str(scene_file), "--out", str(tmp_path / "a"), "--no-video"]) == 0
    assert main(["fly", str(scene_file), "--out", str(tmp_path / "b"), "--no-video",
                 "--safety-margin", "0.2"]) == 0
    capsys.readouterr()
    a = json.loads((tmp_path / "a" / "metrics.json").read_text())
    b = json.loads((tmp_path / "b" / "metrics.json").read_text())
    assert a["configuration"]["flight"]["safety_margin_m"] == 1.5  # the scene's
    assert b["configuration"]["flight"]["safety_margin_m"] == 0.2  # the flag wins
    assert a["min_clearance_m"]["trees"] > 1.5 * 0.9 > b["min_clearance_m"]["trees"]
    # The library applies the scene's section when it is given no config, not otherwise.
    scene = load_scene(scene_file)
    assert scene_flight_config(scene).safety_margin_m == 1.5
    assert scene_flight_config(corridor()) == FlightConfig()


# --- determinism with disturbances -------------------------------------------------------


STORM = Disturbances(
    wind=WindConfig(mean=(0.0, 2.0, 0.0), gust=3.0),
    noise=SensorNoiseConfig(position=0.05, velocity=0.05, attitude=0.005),
    motor_faults=(MotorFault(1, 0.7),),
    payload_mass_error=0.2,
)


def test_same_seed_same_metrics_and_path_with_disturbances() -> None:
    scene = dataclasses.replace(get_scene("paper-local-minimum"), disturbances=STORM)
    a = fly(scene, "apfsa", seed=3, config=GUIDE, video=False)
    b = fly(scene, "apfsa", seed=3, config=GUIDE, video=False)
    assert a.metrics["reached"], a.metrics["end_reason"]
    assert reproducible_view(a.metrics) == reproducible_view(b.metrics)
    assert np.array_equal(a.log.position, b.log.position)
    assert np.array_equal(a.log.motor, b.log.motor)
    assert a.metrics["configuration"]["disturbances"] == STORM.to_dict()
    # The seed drives the gusts and the noise: another seed flies another path.
    c = fly(scene, "apfsa", seed=4, config=GUIDE, video=False)
    assert c.metrics["disturbances"]["wind_speed_mean_mps"] != pytest.approx(
        a.metrics["disturbances"]["wind_speed_mean_mps"], rel=1e-9)
    assert len(c.log) != len(a.log) or not np.array_equal(c.log.position, a.log.position)


# --- SIGTERM during fly ------------------------------------------------------------------


def test_sigterm_stops_the_flight_and_keeps_readable_files(tmp_path: Path) -> None:
    long = validated(Scene(
        name="long", bounds=((0.0, 0.0, 0.0), (3000.0, 20.0, 10.0)), uav_radius=0.3,
        start=(5.0, 10.0, 3.0), goal=(2995.0, 10.0, 3.0),
    ))
    scene_file = tmp_path / "long.json"
    scene_file.write_text(json.dumps(long.to_dict()))
    out = tmp_path / "run"
    proc = subprocess.Popen(
        [sys.executable, "-m", "apfsa_mj", "fly", str(scene_file), "--planner", "astar",
         "--out", str(out), "--timestep", "0.001", "--video-layout", "chase",
         "--video-fps", "5", "--gust", "2", "--noise-pos", "0.02"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=tmp_path,
        env={**os.environ, "PYTHONUNBUFFERED": "1"},
    )
    assert proc.stderr is not None
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline:
        line = proc.stderr.readline()
        if line.lstrip("\r").startswith("[fly]") or not line:
            break
    time.sleep(0.3)
    proc.send_signal(signal.SIGTERM)
    stdout, stderr = proc.communicate(timeout=120)
    assert proc.returncode == 143, stderr
    assert "Traceback" not in stderr and "SIGTERM received" in stderr
    m = strict_json(out / "metrics.json")
    assert m["end_reason"] == "interrupted"
    assert m["final_distance_to_goal_m"] > 10.0
    assert m["video_note"] is None  # one signal: the video of what ran is complete
    verify = subprocess.run([str(RERUN), "rrd", "verify", str(out / "run.rrd")],
                            capture_output=True, text=True, check=False)
    assert verify.returncode == 0, verify.stderr
    configure_ffmpeg()
    frames = mediapy.read_video(str(out / "video.mp4"))
    assert len(frames) == len(frame_indices(np.arange(m["control_steps"]) * 0.01, 5)) > 1
    assert not list(out.glob(".*tmp*"))
    assert "NOT REACHED: interrupted" in stdout
