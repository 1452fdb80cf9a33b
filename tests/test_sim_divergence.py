"""Divergence: a MuJoCo warning or a non-finite state is reported, the state is kept, and
MuJoCo's warning texts are captured instead of printed and logged."""

from __future__ import annotations

import math
from pathlib import Path

import mujoco
import pytest

from apfsa_mj.exceptions import SimulationError
from apfsa_mj.sim.divergence import DivergenceDetector, captured_warnings
from apfsa_mj.sim.simulation import Simulation
from tests.flight import open_scene


def test_divergence_is_reported_and_the_state_is_kept(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.chdir(tmp_path)  # MuJoCo logs its warning to ./MUJOCO_LOG.TXT
    sim = Simulation.from_scene(open_scene())
    sim.step(20)
    sim.data.qvel[0] = math.nan
    status = sim.step(4)
    assert status.diverged and sim.diverged
    assert "QVEL" in sim.divergence or "non-finite" in sim.divergence
    time = sim.time
    assert time > 0.09  # not reset to the initial state
    assert sim.step(10).diverged and sim.time == time  # nothing more is stepped
    with pytest.raises(SimulationError):
        sim.raise_if_diverged()
    sim.reset()
    assert not sim.diverged and not sim.step(1).diverged


def test_a_mujoco_warning_is_named_with_the_time_and_its_text_is_captured(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.chdir(tmp_path)
    sim = Simulation.from_scene(open_scene())
    sim.step(2)
    sim.data.qvel[2] = math.inf
    with captured_warnings() as texts:
        assert sim.step(1).diverged
    assert sim.divergence.startswith("MuJoCo warning mjWARN_BADQVEL")
    assert sim.divergence.endswith(f" at t = {sim.time:.3f} s")
    assert texts and "QVEL" in texts[0]
    assert not (tmp_path / "MUJOCO_LOG.TXT").exists()  # captured, not logged


def test_the_previous_warning_handler_comes_back_after_the_block() -> None:
    seen: list[str] = []
    mujoco.set_mju_user_warning(seen.append)
    try:
        with captured_warnings() as texts:
            diverge_one_step()
        assert texts and not seen  # inside: only the block's list
        diverge_one_step()
        assert seen  # after: the previous handler again
    finally:
        mujoco.set_mju_user_warning(None)


def ball() -> tuple[mujoco.MjModel, mujoco.MjData]:
    """A free ball: qpos[0:3] is its position."""
    model = mujoco.MjModel.from_xml_string(
        "<mujoco><worldbody><body><freejoint/><geom size='0.1'/></body></worldbody></mujoco>"
    )
    return model, mujoco.MjData(model)


def diverge_one_step() -> None:
    """Step a ball with a NaN velocity: MuJoCo warns (mjWARN_BADQVEL)."""
    model, data = ball()
    data.qvel[0] = math.nan
    mujoco.mj_step(model, data)


def test_a_non_finite_position_without_a_warning_is_divergence_too() -> None:
    _, data = ball()
    detector = DivergenceDetector(data, slice(0, 3))
    assert not detector.check() and detector.reason == ""
    data.qpos[1] = math.nan  # not stepped: MuJoCo has counted no warning
    data.time = 1.25
    assert detector.check()
    assert detector.reason == "non-finite state at t = 1.250 s"
    detector.reset()
    assert detector.reason == ""


def test_warnings_counted_before_a_reset_are_the_new_baseline(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.chdir(tmp_path)
    model, data = ball()
    detector = DivergenceDetector(data, slice(0, 3))
    data.qvel[0] = math.nan
    with captured_warnings():
        mujoco.mj_step(model, data)  # counts mjWARN_BADQVEL and resets the data
    assert data.warning.number.sum() > 0
    assert detector.check() and "mjWARN_BADQVEL" in detector.reason
    detector.reset()  # the counter stays, but it is no longer news
    assert not detector.check() and detector.reason == ""
