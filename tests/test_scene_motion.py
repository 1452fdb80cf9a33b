"""Motion laws: the sinusoid, its derivatives and bounds, and every caller asking the same law."""

from __future__ import annotations

import copy
import math

import numpy as np
import pytest

from apfsa_mj.exceptions import SceneError
from apfsa_mj.geometry.clearance import point_clearances, segment_mover_clearance
from apfsa_mj.geometry.paths import path_mover_clearances
from apfsa_mj.planners.fields import ClassicField, FieldEvaluator, obstacle_clearances
from apfsa_mj.scene import MoverMotions, MovingSphere, Scene, SinusoidMotion, scene_from_dict
from apfsa_mj.scene.motion import MOTION_LAWS, motion_from_dict
from tests.test_scene_parse import VALID

H = 1e-6  # central-difference step [s]
LAWS = (
    SinusoidMotion(direction=(0.0, 2.0, 0.0), amplitude=4.0, omega=0.5, phase=0.25),
    SinusoidMotion(direction=(1.0, -1.0, 0.5), amplitude=2.5, omega=-1.3, phase=2.0),
    SinusoidMotion(direction=(0.0, 0.0, 3.0), amplitude=1.0, omega=0.0),
)


def mover_scene() -> Scene:
    return Scene(
        bounds=((0.0, 0.0, 0.0), (40.0, 40.0, 20.0)),
        uav_radius=0.3,
        start=(1.0, 1.0, 1.0),
        goal=(39.0, 39.0, 9.0),
        moving_spheres=(
            MovingSphere((20.0, 20.0, 5.0), 2.0, LAWS[0]),
            MovingSphere((10.0, 30.0, 8.0), 1.0, LAWS[1]),
            MovingSphere((30.0, 10.0, 6.0), 1.5, LAWS[2]),
        ),
    )


def test_moving_centre_follows_the_motion_law() -> None:
    scene = scene_from_dict(copy.deepcopy(VALID))
    mover = scene.moving_spheres[0]
    for t in (0.0, 0.7, 3.1, 12.5):
        # c(t) = center + A sin(w t + p) u/|u| with u = (0, 2, 0) -> unit (0, 1, 0).
        expected = np.array([10.0, 30.0 + 4.0 * math.sin(0.5 * t + 0.25), 6.0])
        np.testing.assert_allclose(mover.center_at(t), expected, rtol=0, atol=1e-12)
        np.testing.assert_allclose(scene.mover_centers(t)[0], expected, rtol=0, atol=1e-12)
        velocity = np.array([0.0, 4.0 * 0.5 * math.cos(0.5 * t + 0.25), 0.0])
        np.testing.assert_allclose(scene.mover_velocities(t)[0], velocity, atol=1e-12)


@pytest.mark.parametrize("law", LAWS)
def test_velocity_is_the_finite_difference_of_the_offset(law: SinusoidMotion) -> None:
    ts = np.linspace(-3.0, 20.0, 47)
    fd = (law.offset(ts + H) - law.offset(ts - H)) / (2.0 * H)
    np.testing.assert_allclose(law.velocity(ts), fd, atol=1e-7)
    assert law.velocity(ts).shape == law.offset(ts).shape == (47, 3)
    assert law.offset(1.0).shape == (3,)


def test_stacked_laws_match_each_law_and_their_finite_differences() -> None:
    motions = MoverMotions.of(LAWS)
    ts = np.linspace(0.0, 15.0, 31)
    offsets = motions.offsets(ts)
    assert offsets.shape == (31, 3, 3)
    for k, law in enumerate(LAWS):
        np.testing.assert_allclose(offsets[:, k], law.offset(ts), atol=1e-12)
        np.testing.assert_allclose(motions.velocities(ts)[:, k], law.velocity(ts), atol=1e-12)
    np.testing.assert_array_equal(motions.offsets(2.5), offsets[5])  # one time: (K, 3)
    fd = (motions.offsets(ts + H) - motions.offsets(ts - H)) / (2.0 * H)
    np.testing.assert_allclose(motions.velocities(ts), fd, atol=1e-7)
    empty = MoverMotions.of([])
    assert empty.offsets(1.0).shape == (0, 3) and empty.max_speed == 0.0


@pytest.mark.parametrize("law", LAWS)
def test_the_scalar_offset_is_the_vectorised_one(law: SinusoidMotion) -> None:
    for t in np.linspace(-5.0, 25.0, 61):
        np.testing.assert_allclose(
            law.offset_scalar(float(t)), law.offset(t), rtol=1e-15, atol=1e-15
        )
        assert all(isinstance(v, float) for v in law.offset_scalar(float(t)))


@pytest.mark.parametrize("law", LAWS)
def test_bounds_and_the_swept_segment(law: SinusoidMotion) -> None:
    ts = np.linspace(0.0, 200.0, 200_001)
    speed = np.linalg.norm(law.velocity(ts), axis=1)
    reach = np.linalg.norm(law.offset(ts), axis=1)
    assert law.max_speed == abs(law.amplitude * law.omega)
    assert speed.max() <= law.max_speed + 1e-12
    assert law.max_excursion == law.amplitude
    assert reach.max() <= law.max_excursion + 1e-12
    if law.omega:
        assert speed.max() == pytest.approx(law.max_speed, rel=1e-6)
        assert reach.max() == pytest.approx(law.max_excursion, rel=1e-6)
    rest = np.array([1.0, 2.0, 3.0])
    a, b = law.swept_segment(rest)
    np.testing.assert_allclose(a, rest - law.amplitude * law.unit_direction)
    np.testing.assert_allclose(b, rest + law.amplitude * law.unit_direction)
    # Every position lies on the segment.
    c = rest + law.offset(ts[::1000])
    s = np.clip((c - a) @ (b - a) / ((b - a) @ (b - a)), 0.0, 1.0)
    np.testing.assert_allclose(a + s[:, None] * (b - a), c, atol=1e-12)
    motions = MoverMotions.of([law])
    assert motions.max_speed == law.max_speed
    np.testing.assert_array_equal(motions.max_excursions, [law.max_excursion])


def test_file_format_round_trip_and_registry() -> None:
    law = LAWS[1]
    assert MOTION_LAWS["sinusoid"] is SinusoidMotion
    again = motion_from_dict(law.to_dict(), "m")
    assert again == law
    assert law.to_dict()["type"] == "sinusoid"
    with pytest.raises(SceneError, match=r"m\.type: \[1\] is not a known motion type"):
        motion_from_dict({"type": [1]}, "m")
    with pytest.raises(SceneError, match=r"m: 3 must be an object"):
        motion_from_dict(3, "m")


def test_every_caller_asks_the_same_law() -> None:
    """Scene, movers, the potential fields and the exact checker place a mover alike."""
    scene = mover_scene()
    evaluator = FieldEvaluator(
        scene, ClassicField(1.0, 1.0, 5.0), skin=3.0, reach=0.5, rho_floor=1e-9
    )
    times = np.linspace(0.0, 30.0, 41)
    stacked = scene.mover_motions.offsets(times)  # as path_mover_clearances does
    probe = np.array([21.0, 19.0, 6.0])
    for n, t in enumerate(times):
        centers = scene.mover_centers(float(t))
        for i, m in enumerate(scene.moving_spheres):
            np.testing.assert_allclose(m.center_at(float(t)), centers[i], atol=1e-12)
            np.testing.assert_allclose(evaluator.mover_center(i, float(t)), centers[i], atol=1e-12)
            np.testing.assert_allclose(np.array(m.center) + stacked[n, i], centers[i], atol=1e-12)
        expected = float((np.linalg.norm(probe - centers, axis=1) - scene.mover_radii).min())
        expected -= scene.uav_radius
        # A hover at ``probe`` from t to t: the checker samples the movers at time t.
        hover = path_mover_clearances(scene, np.stack([probe, probe]), np.array([t, t]))
        assert hover[0] == pytest.approx(expected, abs=1e-12)
        assert segment_mover_clearance(scene, probe, probe, t, t) == pytest.approx(
            expected, abs=1e-12
        )
        assert point_clearances(scene, probe, float(t)).movers == pytest.approx(expected, abs=1e-12)
        rho, _ = obstacle_clearances(scene, probe, float(t))
        assert rho.min() == pytest.approx(expected, abs=1e-12)
    assert evaluator.mover_speeds == [m.motion.max_speed for m in scene.moving_spheres]
