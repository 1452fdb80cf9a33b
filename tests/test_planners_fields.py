"""Potential fields (eqs. 9-16): forces are negative gradients; the modified fields' claims."""

from __future__ import annotations

import dataclasses
import itertools
from collections.abc import Callable

import numpy as np
import pytest

from apfsa_mj.geometry import point_clearances
from apfsa_mj.planners.apf import ApfParams
from apfsa_mj.planners.apfsa import ApfsaParams
from apfsa_mj.planners.fields import (
    ClassicField,
    FieldEvaluator,
    ModifiedField,
    classic_attraction,
    classic_repulsion,
    classic_repulsion_kernel,
    modified_attraction,
    modified_repulsion,
    obstacle_clearances,
    repulsion,
    total_potential,
)
from apfsa_mj.scenarios import get_scene
from apfsa_mj.scene import Cylinder, MovingSphere, Scene, SinusoidMotion, Sphere, validated

RHO0 = 5.0
H = 1e-5  # central-difference step [m]


def field_scene() -> Scene:
    """A tree, a no-fly sphere and a moving sphere close together, goal nearby."""
    return validated(
        Scene(
            name="fields",
            bounds=((0.0, 0.0, 0.0), (40.0, 40.0, 20.0)),
            uav_radius=0.3,
            start=(2.0, 2.0, 5.0),
            goal=(30.0, 22.0, 7.0),
            cylinders=(Cylinder(center=(20.0, 20.0), radius=1.2, height=9.0),),
            spheres=(Sphere(center=(24.0, 17.0, 8.0), radius=2.0),),
            moving_spheres=(
                MovingSphere(
                    center=(17.0, 24.0, 6.0),
                    radius=1.5,
                    motion=SinusoidMotion(direction=(1.0, 0.5, 0.2), amplitude=2.0, omega=0.7),
                ),
            ),
        )
    )


def numerical_gradient(u: Callable[[np.ndarray], float], x: np.ndarray) -> np.ndarray:
    """Central finite differences of ``u`` at ``x``."""
    grad = np.zeros(3)
    for axis in range(3):
        step = np.zeros(3)
        step[axis] = H
        grad[axis] = (u(x + step) - u(x - step)) / (2.0 * H)
    return grad


def assert_force_is_negative_gradient(force: np.ndarray, u: Callable[[np.ndarray], float],
                                      x: np.ndarray) -> None:
    expected = -numerical_gradient(u, x)
    scale = float(np.linalg.norm(force))
    assert scale > 0.0
    np.testing.assert_allclose(force, expected, rtol=1e-5, atol=1e-5 * scale)


def points_near_obstacles(scene: Scene, t: float, count: int, seed: int) -> list[np.ndarray]:
    """Random points with clearance in (0.15, rho0 - 0.15) to at least one obstacle."""
    rng = np.random.default_rng(seed)
    out: list[np.ndarray] = []
    while len(out) < count:
        x = rng.uniform([12.0, 12.0, 0.5], [30.0, 30.0, 14.0])
        rho, _ = obstacle_clearances(scene, x, t)
        if rho.min() > 0.15 and np.any(rho < RHO0 - 0.15) and np.all(np.abs(rho - RHO0) > 0.01):
            out.append(x)
    return out


# ----------------------------------------------------------------------------------------
# Forces are the negative gradients of their potentials
# ----------------------------------------------------------------------------------------


@pytest.mark.parametrize("seed", range(3))
def test_classic_attraction_is_negative_gradient(seed: int) -> None:
    rng = np.random.default_rng(seed)
    goal = rng.uniform(0.0, 50.0, 3)
    for _ in range(20):
        x = rng.uniform(0.0, 50.0, 3)
        value = classic_attraction(x, goal, eta=1.7)
        np.testing.assert_allclose(value.force, -1.7 * (x - goal), rtol=1e-12)
        assert_force_is_negative_gradient(
            value.force, lambda p: classic_attraction(p, goal, 1.7).potential, x
        )


@pytest.mark.parametrize("seed", range(3))
def test_modified_attraction_is_negative_gradient_and_eq_12(seed: int) -> None:
    rng = np.random.default_rng(seed)
    goal = rng.uniform(0.0, 50.0, 3)
    eta, eps, ds = 1.3, 2.0, 0.5
    for _ in range(20):
        # Include points near the goal, where the exponential term matters.
        x = goal + rng.normal(size=3) * rng.choice([0.3, 2.0, 20.0])
        value = modified_attraction(x, goal, eta, eps, ds)
        rho_g = float(np.linalg.norm(x - goal))
        magnitude = eta * (rho_g + np.exp(-(rho_g - eps * ds)))
        np.testing.assert_allclose(value.force, magnitude * (goal - x) / rho_g, rtol=1e-12)
        assert_force_is_negative_gradient(
            value.force, lambda p: modified_attraction(p, goal, eta, eps, ds).potential, x
        )


@pytest.mark.parametrize("t", [0.0, 3.1])
def test_classic_repulsion_is_negative_gradient(t: float) -> None:
    scene = field_scene()
    for x in points_near_obstacles(scene, t, 25, seed=int(t * 10)):
        value = classic_repulsion(x, scene, t, beta=40.0, rho0=RHO0)
        assert_force_is_negative_gradient(
            value.force, lambda p: classic_repulsion(p, scene, t, 40.0, RHO0).potential, x
        )
        np.testing.assert_array_equal(value.towards_goal, np.zeros(3))


@pytest.mark.parametrize(("mu", "t"), [(1.0, 0.0), (2.0, 1.7), (0.5, 4.0)])
def test_modified_repulsion_is_negative_gradient_and_eqs_15_16(mu: float, t: float) -> None:
    scene = field_scene()
    beta = 3.0
    goal = scene.goal_array
    for x in points_near_obstacles(scene, t, 25, seed=int(10 * mu + t)):
        value = modified_repulsion(x, scene, t, beta=beta, rho0=RHO0, mu=mu)
        assert_force_is_negative_gradient(
            value.force,
            lambda p: modified_repulsion(p, scene, t, beta, RHO0, mu).potential,
            x,
        )
        # Eq. (15): F_rep1 = rho_g^mu times the classic repulsive force.
        rho_g = float(np.linalg.norm(x - goal))
        classic = classic_repulsion(x, scene, t, beta=beta, rho0=RHO0)
        np.testing.assert_allclose(value.away, rho_g**mu * classic.force, rtol=1e-12)
        # Eq. (16): |F_rep2| = mu/2 beta sum (1/rho - 1/rho0)^2 rho_g^(mu-1), towards the goal.
        rho, _ = obstacle_clearances(scene, x, t)
        active = rho[rho < RHO0]
        magnitude = 0.5 * mu * beta * np.sum((1.0 / active - 1.0 / RHO0) ** 2) * rho_g ** (mu - 1)
        np.testing.assert_allclose(value.towards_goal, magnitude * (goal - x) / rho_g, rtol=1e-12)
        # F_rep1 points away from the obstacles: it raises the clearance of the nearest.
        _, grad = obstacle_clearances(scene, x, t)
        nearest = int(np.argmin(rho))
        if np.count_nonzero(rho < RHO0) == 1:
            assert value.away @ grad[nearest] > 0.0


def test_repulsion_is_zero_beyond_rho0() -> None:
    scene = field_scene()
    x = np.array([3.0, 3.0, 15.0])
    assert obstacle_clearances(scene, x, 0.0)[0].min() > RHO0
    assert classic_repulsion(x, scene, 0.0, 40.0, RHO0).potential == 0.0
    value = modified_repulsion(x, scene, 0.0, 3.0, RHO0, 1.0)
    assert value.potential == 0.0
    np.testing.assert_array_equal(value.force, np.zeros(3))


def test_clearance_is_surface_distance_minus_uav_radius() -> None:
    scene = field_scene()
    rng = np.random.default_rng(5)
    for _ in range(50):
        x = rng.uniform([10.0, 10.0, 0.0], [30.0, 30.0, 15.0])
        t = float(rng.uniform(0.0, 10.0))
        rho, _ = obstacle_clearances(scene, x, t)
        c = point_clearances(scene, x, t)
        assert rho[0] == pytest.approx(c.trees, abs=1e-12)
        assert rho[1] == pytest.approx(c.no_fly, abs=1e-12)
        assert rho[2] == pytest.approx(c.movers, abs=1e-12)


def test_moving_spheres_repel_where_they_are_at_that_time() -> None:
    scene = field_scene()
    mover = scene.moving_spheres[0]
    # A point just beside the mover's position at t = 0 but far from it half a period later.
    t_near = 0.0
    t_far = np.pi / (2.0 * mover.motion.omega)  # full amplitude away
    c = mover.center_at(t_near)
    x = c + np.array([0.0, 0.0, mover.radius + scene.uav_radius + 1.0])
    near = classic_repulsion(x, scene, t_near, 40.0, RHO0)
    far = classic_repulsion(x, scene, t_far, 40.0, RHO0)
    assert near.potential > far.potential
    assert near.force[2] > 0.0  # pushed up, away from the mover below


# ----------------------------------------------------------------------------------------
# The modified fields' claims (Section III-B)
# ----------------------------------------------------------------------------------------


def test_rep2_points_towards_the_goal() -> None:
    scene = field_scene()
    for x in points_near_obstacles(scene, 0.0, 30, seed=11):
        towards = modified_repulsion(x, scene, 0.0, 3.0, RHO0, 1.0).towards_goal
        to_goal = scene.goal_array - x
        assert towards @ to_goal > 0.0
        cosine = towards @ to_goal / (np.linalg.norm(towards) * np.linalg.norm(to_goal))
        assert cosine == pytest.approx(1.0, abs=1e-12)


@pytest.mark.parametrize("mu", [0.5, 1.0, 2.0])
def test_modified_repulsion_vanishes_at_the_goal(mu: float) -> None:
    scene = get_scene("paper-unreachable-target")
    goal = scene.goal_array
    beta = 1.0
    rho_goal, _ = obstacle_clearances(scene, goal)
    assert rho_goal.min() < RHO0  # the goal lies within an obstacle's repulsion range
    direction = np.array([-1.0, 0.0, 0.0])  # the approach from the start
    potentials = []
    away = []
    for distance in (1.0, 0.1, 0.01, 0.001, 0.0):
        x = goal + distance * direction
        value = modified_repulsion(x, scene, 0.0, beta, RHO0, mu)
        potentials.append(value.potential)
        away.append(float(np.linalg.norm(value.away)))
    assert potentials[-1] == 0.0 and away[-1] == 0.0
    assert all(a > b for a, b in itertools.pairwise(potentials))
    assert away[1] > away[2] > away[3] > away[4]  # ~ rho_g^mu once the clearance settles
    # Classic repulsion at the goal does not vanish.
    assert classic_repulsion(goal, scene, 0.0, beta, RHO0).potential > 0.0


def test_goal_is_the_minimum_of_the_modified_potential_only() -> None:
    scene = get_scene("paper-unreachable-target")
    goal = scene.goal_array
    modified_params = ApfsaParams()
    classic_params = ApfParams()
    modified = ModifiedField(modified_params.eta, modified_params.beta, modified_params.rho0,
                             modified_params.mu, modified_params.eps, modified_params.ds)
    classic = ClassicField(classic_params.eta, classic_params.beta, classic_params.rho0)
    rng = np.random.default_rng(3)
    samples = []
    while len(samples) < 300:
        x = goal + rng.uniform(-4.0, 4.0, 3)
        if obstacle_clearances(scene, x)[0].min() > 0.05:
            samples.append(x)
    u_goal = total_potential(modified, scene, goal)
    assert all(total_potential(modified, scene, x) > u_goal for x in samples)
    # With the classic fields some free point near the goal lies lower than the goal.
    c_goal = total_potential(classic, scene, goal)
    assert min(total_potential(classic, scene, x) for x in samples) < c_goal


@pytest.mark.parametrize("field", [ModifiedField(1.0, 1.0, RHO0, 1.0, 1.0, 0.25),
                                   ClassicField(1.0, 125.0, RHO0)])
def test_a_floor_repels_like_an_obstacle_surface(field: ClassicField | ModifiedField) -> None:
    """The floor ``z = floor_m`` is one more obstacle: clearance ``z - floor_m``, force up."""
    open_field = validated(Scene(name="open", bounds=((0.0, 0.0, 0.0), (40.0, 40.0, 20.0)),
                                 uav_radius=0.3, start=(2.0, 2.0, 5.0), goal=(30.0, 22.0, 7.0)))
    floored = dataclasses.replace(open_field, floor_m=2.0)
    x = np.array([10.0, 10.0, 3.5])
    rho, grad = obstacle_clearances(floored, x)
    assert rho == pytest.approx([1.5]) and grad.tolist() == [[0.0, 0.0, 1.0]]
    assert obstacle_clearances(open_field, x)[0].size == 0  # no floor, no ground term

    def potential(p: np.ndarray) -> float:
        return total_potential(field, floored, p) - total_potential(field, open_field, p)

    evaluator = FieldEvaluator(floored, field, skin=3.0, reach=0.25, rho_floor=1e-9)
    ev = evaluator.evaluate(*x, 0.0)
    away = np.array(ev.f_rep1)
    assert away[2] > 0.0 and away[:2] == pytest.approx([0.0, 0.0])  # straight up
    # Eq. (11) or (13)-(16): the ground's repulsion is the negative gradient of its potential.
    assert_force_is_negative_gradient(away + np.array(ev.f_rep2), potential, x)
    assert ev.static_clearance == evaluator.exact_below  # the floor is a bound, not an obstacle
    # Beyond rho0 above the floor it no longer repels.
    high = evaluator.evaluate(10.0, 10.0, 2.0 + RHO0 + 0.5, 0.0)
    assert high.u_rep == 0.0 and high.f_rep1 == (0.0, 0.0, 0.0)


# ----------------------------------------------------------------------------------------
# The fast evaluator agrees with the vectorised functions
# ----------------------------------------------------------------------------------------


@pytest.mark.parametrize(("name", "floor"), [("paper-complex", 0.0), ("forest:4", 0.0),
                                             ("forest:4", 2.0), ("paper-mountain", 0.0)])
def test_field_evaluator_matches_vectorised_fields(name: str, floor: float) -> None:
    scene = dataclasses.replace(get_scene(name), floor_m=floor)
    fields = [ModifiedField(1.0, 1.0, RHO0, 1.0, 1.0, 0.25), ClassicField(1.0, 125.0, RHO0)]
    rng = np.random.default_rng(8)
    for field in fields:
        evaluator = FieldEvaluator(scene, field, skin=3.0, reach=0.25, rho_floor=1e-9)
        x = scene.start_array.copy()
        for _ in range(300):  # a random walk, so the neighbour list is rebuilt on the way
            x = np.clip(x + rng.normal(size=3) * 2.0, scene.lower, scene.upper)
            t = float(rng.uniform(0.0, 60.0))
            if obstacle_clearances(scene, x, t)[0].min() <= 0.0:
                continue
            ev = evaluator.evaluate(*x, t)
            rep = modified_repulsion if isinstance(field, ModifiedField) else None
            if rep is not None:
                ref = modified_repulsion(x, scene, t, field.beta, RHO0, 1.0)
                att = modified_attraction(x, scene.goal_array, 1.0, 1.0, 0.25)
            else:
                ref = classic_repulsion(x, scene, t, field.beta, RHO0)
                att = classic_attraction(x, scene.goal_array, 1.0)
            scale = max(1.0, float(np.linalg.norm(ref.force)))
            np.testing.assert_allclose(ev.f_rep1, ref.away, rtol=1e-9, atol=1e-9 * scale)
            np.testing.assert_allclose(ev.f_rep2, ref.towards_goal, rtol=1e-9, atol=1e-9 * scale)
            np.testing.assert_allclose(ev.f_att, att.force, rtol=1e-12, atol=1e-9)
            assert ev.u_rep == pytest.approx(ref.potential, rel=1e-9, abs=1e-12)
            assert ev.u_att == pytest.approx(att.potential, rel=1e-12)
            c = point_clearances(scene, x, t)
            cutoff = evaluator.exact_below
            assert ev.static_clearance == pytest.approx(
                min(c.trees, c.no_fly, c.terrain, cutoff), abs=1e-9
            )
            assert ev.mover_clearance == pytest.approx(min(c.movers, cutoff), abs=1e-9)
        assert evaluator.rebuilds > 1


def test_the_terrain_repels_like_an_obstacle_with_rho_its_clearance() -> None:
    from apfsa_mj.geometry.terrain import terrain_index
    from tests.terrain import ridge_scene

    scene = ridge_scene()
    ridge = terrain_index(scene)
    assert ridge is not None
    p = np.array([24.0, 20.0, 9.0])  # on the ridge's west slope, within rho0 of it
    rho, grad = obstacle_clearances(scene, p)
    d, g = ridge.point_distance_gradient(p)
    assert rho[-1] == pytest.approx(d - scene.uav_radius) and rho[-1] < RHO0
    np.testing.assert_allclose(grad[-1], g)
    field = ClassicField(1.0, 125.0, RHO0)
    rep = repulsion(field, scene, p)
    # One obstacle: eq. (11)'s force is -dU/drho grad(rho), away from the slope.
    _, du = classic_repulsion_kernel(rho[-1], field.beta, RHO0)
    np.testing.assert_allclose(rep.force, -du * g)
    assert rep.force[0] < 0.0 and rep.force[2] > 0.0  # back and up, off the west slope
