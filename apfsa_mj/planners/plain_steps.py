"""The potential-field stepper's plain step, compiled: runs of steps in one numba call.

Most steps of a planned track are *plain*: no escape target is held, the goal is
farther than ``goal_tolerance``, the UAV is not trapped, the step's segment passes the
Lipschitz bound (:mod:`apfsa_mj.planners.potential`, step 5), the energy budget holds and
the obstacle neighbour list (:class:`~apfsa_mj.planners.fields.FieldEvaluator`) needs no
rebuild and holds no moving sphere. :func:`plain_steps` takes such steps one after the
other with the same floating-point operations in the same order as
:meth:`PotentialFieldStepper._advance <apfsa_mj.planners.potential.PotentialFieldStepper>`
and its field evaluation, and returns at the first step that is not plain, *before*
changing anything for it: the stepper then takes that step in Python and calls it again.
The Python stepper stays the reference (the tests compare whole tracks, bit for bit).

Bit for bit includes the one function whose compiled form differs: ``math.hypot`` in
numba is the C library's, CPython's is its own correctly rounded ``vector_norm``; the
kernel uses :func:`controllers.compiled.cpython_hypot`, CPython's algorithm, as the
compiled PD does, and is not handed out unless its compiled form equals the running
interpreter's ``math.hypot`` on a fixed sample.

Without numba, or with ``APFSA_MJ_JIT=0``, :func:`plain_step_kernel` returns None and
every step runs in Python.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from apfsa_mj.geometry.compiled import built_once, rebound
from apfsa_mj.geometry.primitives import (
    cylinder_distance_gradient_scalar,
    sphere_distance_gradient_scalar,
)
from apfsa_mj.geometry.terrain_kernels import terrain_kernels
from apfsa_mj.planners.fields import classic_repulsion_kernel
from apfsa_mj.scene import Vec3
from controllers.compiled import cpython_hypot

__all__ = [
    "PARAMETERS",
    "ROW",
    "STATE",
    "load_plain_steps",
    "plain_step_kernel",
    "read_only",
    "read_state",
    "set_center",
    "write_state",
]

_CACHE: dict[str, Any] = {}

# Slots of the parameter vector (fixed per stepper).
PARAMETERS = (
    "eta", "beta", "rho0", "mu", "eps", "ds", "modified", "rho_floor", "uav_radius",
    "floor_m", "exact_below", "skin", "goal_x", "goal_y", "goal_z", "lo_x", "lo_y", "lo_z",
    "hi_x", "hi_y", "hi_z", "v_min", "v_span", "speed_force_half", "force_threshold",
    "reversal_cos", "window", "min_progress", "window_spacing", "max_steps", "w_per_m",
    "w_max", "goal_tolerance", "terrain", "terrain_x0", "terrain_y0", "terrain_cell",
    "scan_cells", "bound_slack", "step", "center_x", "center_y", "center_z",
)
# The slots by name, for the kernels (numba reads module integers as constants).
_ETA = 0
_BETA = 1
_RHO0 = 2
_MU = 3
_EPS = 4
_DS = 5
_MODIFIED = 6
_RHO_FLOOR = 7
_UAV_RADIUS = 8
_FLOOR_M = 9
_EXACT_BELOW = 10
_SKIN = 11
_GOAL_X = 12
_GOAL_Y = 13
_GOAL_Z = 14
_LO_X = 15
_LO_Y = 16
_LO_Z = 17
_HI_X = 18
_HI_Y = 19
_HI_Z = 20
_V_MIN = 21
_V_SPAN = 22
_SPEED_FORCE_HALF = 23
_FORCE_THRESHOLD = 24
_REVERSAL_COS = 25
_WINDOW = 26
_MIN_PROGRESS = 27
_WINDOW_SPACING = 28
_MAX_STEPS = 29
_W_PER_M = 30
_W_MAX = 31
_GOAL_TOLERANCE = 32
_TERRAIN = 33
_TERRAIN_X0 = 34
_TERRAIN_Y0 = 35
_TERRAIN_CELL = 36
_SCAN_CELLS = 37
_BOUND_SLACK = 38
_STEP = 39
_CENTER_X = 40
_CENTER_Y = 41
_CENTER_Z = 42

# Slots of the state vector (read and written back by the stepper).
STATE = (
    "x", "y", "z", "t", "travelled", "last_x", "last_y", "last_z", "has_last",
    "previous_x", "previous_y", "previous_z", "has_previous", "steps", "samples",
)
_S_X = 0
_S_Y = 1
_S_Z = 2
_S_T = 3
_S_TRAVELLED = 4
_S_LAST_X = 5
_S_LAST_Y = 6
_S_LAST_Z = 7
_S_HAS_LAST = 8
_S_PREVIOUS_X = 9
_S_PREVIOUS_Y = 10
_S_PREVIOUS_Z = 11
_S_HAS_PREVIOUS = 12
_S_STEPS = 13
_S_SAMPLES = 14

# Columns of a step row.
ROW = (
    "x", "y", "z", "dt", "speed", "f_att_x", "f_att_y", "f_att_z", "f_rep_x", "f_rep_y",
    "f_rep_z", "f_res_x", "f_res_y", "f_res_z", "potential", "clearance", "t",
)


def _add_obstacle(
    rho: float, gx: float, gy: float, gz: float, static_min: float, s_u: float,
    sgx: float, sgy: float, sgz: float, rho0: float, beta: float, floor: float,
) -> tuple[float, float, float, float, float]:
    """One obstacle at clearance ``rho`` [m] (unit gradient ``g``) added to the sums.

    The body of :meth:`FieldEvaluator.evaluate`'s obstacle loops: the smallest
    clearance, and within ``rho0`` the classic kernel at ``max(rho, rho_floor)``.
    """
    if rho < static_min:
        static_min = rho
    if rho < rho0:
        u, du = classic_repulsion_kernel(rho if rho > floor else floor, beta, rho0)
        s_u += u
        sgx += du * gx
        sgy += du * gy
        sgz += du * gz
    return static_min, s_u, sgx, sgy, sgz


def _evaluate(
    x: float, y: float, z: float, p: Any, cylinders: Any, spheres: Any, heights: Any,
    cell_max: Any,
) -> tuple[bool, float, float, float, float, float, float, float, float, float, float,
           float, float, float]:
    """:meth:`FieldEvaluator.evaluate` over the neighbour arrays (no moving sphere).

    Returns ``(ok, u_att, u_rep, f_att, f_rep1, f_rep2, rho_g, static_clearance)``
    flattened; ``ok`` is False when the terrain query is too wide for its kernel (the
    evaluator then takes the terrain index's pyramid path).
    """
    rho0 = p[_RHO0]
    beta = p[_BETA]
    floor = p[_RHO_FLOOR]
    r_uav = p[_UAV_RADIUS]
    s_u = 0.0
    sgx = 0.0
    sgy = 0.0
    sgz = 0.0
    static_min = p[_EXACT_BELOW]
    for k in range(cylinders.shape[0]):
        d, gx, gy, gz = cylinder_distance_gradient_scalar(
            x - cylinders[k, 0], y - cylinders[k, 1], z, cylinders[k, 2], cylinders[k, 3]
        )
        static_min, s_u, sgx, sgy, sgz = _add_obstacle(
            d - r_uav, gx, gy, gz, static_min, s_u, sgx, sgy, sgz, rho0, beta, floor
        )
    for k in range(spheres.shape[0]):
        d, gx, gy, gz = sphere_distance_gradient_scalar(
            x - spheres[k, 0], y - spheres[k, 1], z - spheres[k, 2], spheres[k, 3]
        )
        static_min, s_u, sgx, sgy, sgz = _add_obstacle(
            d - r_uav, gx, gy, gz, static_min, s_u, sgx, sgy, sgz, rho0, beta, floor
        )
    if p[_TERRAIN] > 0.0:  # the terrain: one more static obstacle
        d, gx, gy, gz = _point_distance(
            x, y, z, p[_EXACT_BELOW] + r_uav, heights, cell_max, p[_TERRAIN_X0],
            p[_TERRAIN_Y0], p[_TERRAIN_CELL], int(p[_SCAN_CELLS]),
        )
        if math.isnan(d):
            return (False, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
        static_min, s_u, sgx, sgy, sgz = _add_obstacle(
            d - r_uav, gx, gy, gz, static_min, s_u, sgx, sgy, sgz, rho0, beta, floor
        )
    if p[_FLOOR_M] > 0.0:  # the floor plane
        rho = z - p[_FLOOR_M]
        if rho < rho0:
            u, du = classic_repulsion_kernel(rho if rho > floor else floor, beta, rho0)
            s_u += u
            sgz += du
    vx = p[_GOAL_X] - x
    vy = p[_GOAL_Y] - y
    vz = p[_GOAL_Z] - z
    rho_g = math.sqrt(vx * vx + vy * vy + vz * vz)
    if rho_g > 0.0:
        vx /= rho_g
        vy /= rho_g
        vz /= rho_g
    eta = p[_ETA]
    if p[_MODIFIED] > 0.0:  # the paper's modified fields, eqs. (12)-(16)
        boost = math.exp(-(rho_g - p[_EPS] * p[_DS]))
        u_att = eta * (0.5 * rho_g * rho_g - boost)
        du_att = eta * (rho_g + boost)
        if rho_g <= 0.0:
            u_rep, c1, c2 = 0.0, 0.0, 0.0
        else:
            scale = rho_g ** p[_MU]
            u_rep, c1, c2 = scale * s_u, scale, p[_MU] * scale / rho_g * s_u
    else:  # Khatib's, eqs. (9)-(11)
        u_att = 0.5 * eta * rho_g * rho_g
        du_att = eta * rho_g
        u_rep, c1, c2 = s_u, 1.0, 0.0
    return (
        True, u_att, u_rep, du_att * vx, du_att * vy, du_att * vz,
        -c1 * sgx, -c1 * sgy, -c1 * sgz, c2 * vx, c2 * vy, c2 * vz, rho_g, static_min,
    )


def _near_center(x: float, y: float, z: float, p: Any) -> bool:
    """Whether the neighbour list built at the centre still serves ``(x, y, z)``."""
    dx = x - p[_CENTER_X]
    dy = y - p[_CENTER_Y]
    dz = z - p[_CENTER_Z]
    return not (dx * dx + dy * dy + dz * dz > p[_SKIN] * p[_SKIN])


def _plain_steps(  # the same operations as PotentialFieldStepper._advance (plain steps)
    state: Any, samples: Any, p: Any, cylinders: Any, spheres: Any, heights: Any,
    cell_max: Any, rows: Any,
) -> int:
    """Take plain steps from ``state`` into ``rows`` until one is not plain; their number.

    ``state`` and ``samples`` (the progress window, ``state[_S_SAMPLES]`` rows of
    ``(x, y, z, travelled)``) hold what the steps change and are updated after each
    plain step; a step that is not plain changes nothing.
    """
    x, y, z, t = state[_S_X], state[_S_Y], state[_S_Z], state[_S_T]
    if not _near_center(x, y, z, p):
        return 0
    ok, u_att, u_rep, fax, fay, faz, r1x, r1y, r1z, r2x, r2y, r2z, rho_g, static_a = (
        _evaluate(x, y, z, p, cylinders, spheres, heights, cell_max)
    )
    if not ok:
        return 0
    window = int(p[_WINDOW])
    mover = p[_EXACT_BELOW]  # no moving sphere in the list: its clearance is exact_below
    n = 0
    while n < rows.shape[0]:
        # _record(here), provisionally.
        travelled = state[_S_TRAVELLED]
        if state[_S_HAS_LAST] > 0.0:
            dx = state[_S_LAST_X] - x
            dy = state[_S_LAST_Y] - y
            dz = state[_S_LAST_Z] - z
            travelled += math.sqrt(dx * dx + dy * dy + dz * dz)
        count = int(state[_S_SAMPLES])
        append = count == 0
        if not append:
            dx = samples[count - 1, 0] - x
            dy = samples[count - 1, 1] - y
            dz = samples[count - 1, 2] - z
            append = math.sqrt(dx * dx + dy * dy + dz * dz) >= p[_WINDOW_SPACING]
        if state[_S_STEPS] >= p[_MAX_STEPS]:
            return n  # the step budget: a terminal step
        # Forces and speed.
        frx = r1x + r2x
        fry = r1y + r2y
        frz = r1z + r2z
        fsx = fax + frx
        fsy = fay + fry
        fsz = faz + frz
        force = math.sqrt(fsx * fsx + fsy * fsy + fsz * fsz)
        speed = p[_V_MIN] + p[_V_SPAN] * force / (force + p[_SPEED_FORCE_HALF])
        potential = u_att + u_rep
        clearance = static_a if static_a <= mover else mover
        if rho_g <= p[_GOAL_TOLERANCE]:
            return n  # the goal within reach
        # Trap detection on the window as it would be after this step's record.
        attraction = math.sqrt(fax * fax + fay * fay + faz * faz)
        if force == 0.0 or force < p[_FORCE_THRESHOLD] * attraction:
            return n
        first = 0
        last_row = count - 1
        size = count
        if append:
            size = count + 1 if count < window else window
            first = 0 if count < window else 1
        if size >= window:
            f0 = samples[first, 0]
            f1 = samples[first, 1]
            f2 = samples[first, 2]
            f3 = samples[first, 3]
            if append:
                l0, l1, l2, l3 = x, y, z, travelled
            else:
                l0 = samples[last_row, 0]
                l1 = samples[last_row, 1]
                l2 = samples[last_row, 2]
                l3 = samples[last_row, 3]
            flown = l3 - f3
            if flown > 0.0:
                dx = f0 - l0
                dy = f1 - l1
                dz = f2 - l2
                if math.sqrt(dx * dx + dy * dy + dz * dz) < p[_MIN_PROGRESS] * flown:
                    return n
        if state[_S_HAS_PREVIOUS] > 0.0:
            qx = state[_S_PREVIOUS_X]
            qy = state[_S_PREVIOUS_Y]
            qz = state[_S_PREVIOUS_Z]
            turn = (qx * fsx + qy * fsy + qz * fsz) / force
            if turn < p[_REVERSAL_COS]:
                return n
        scale = p[_STEP] / force
        tx = min(max(x + scale * fsx, p[_LO_X]), p[_HI_X])
        ty = min(max(y + scale * fsy, p[_LO_Y]), p[_HI_Y])
        tz = min(max(z + scale * fsz, p[_LO_Z]), p[_HI_Z])
        dx = x - tx
        dy = y - ty
        dz = z - tz
        length = math.sqrt(dx * dx + dy * dy + dz * dz)
        dt = length / speed
        if length == 0.0:
            return n
        # _segment_ok: in bounds, the end evaluated, the Lipschitz bound.
        if not (
            p[_LO_X] <= tx <= p[_HI_X] and p[_LO_Y] <= ty <= p[_HI_Y]
            and p[_LO_Z] <= tz <= p[_HI_Z]
        ):
            return n
        if not _near_center(tx, ty, tz, p):
            return n  # the end needs a new neighbour list
        t_b = t + dt
        ok, bu_att, bu_rep, bfax, bfay, bfaz, b1x, b1y, b1z, b2x, b2y, b2z, brho_g, static_b = (
            _evaluate(tx, ty, tz, p, cylinders, spheres, heights, cell_max)
        )
        if not ok:
            return n
        c_a = static_a if static_a <= mover else mover
        if c_a <= 0.0 or static_b <= 0.0:
            return n
        if static_a + static_b - length <= 2.0 * p[_BOUND_SLACK]:
            return n  # the bound is inconclusive: the exact check runs in Python
        # _commit: the energy budget of eq. (5).
        dx = x - tx
        dy = y - ty
        dz = z - tz
        step_m = math.sqrt(dx * dx + dy * dy + dz * dz)
        if travelled * p[_W_PER_M] + step_m * p[_W_PER_M] > p[_W_MAX]:
            return n
        # The step is plain: write its record and its row back.
        state[_S_TRAVELLED] = travelled
        state[_S_LAST_X] = x
        state[_S_LAST_Y] = y
        state[_S_LAST_Z] = z
        state[_S_HAS_LAST] = 1.0
        if append:
            if count == window:
                for r in range(window - 1):
                    for c in range(4):
                        samples[r, c] = samples[r + 1, c]
                count -= 1
            samples[count, 0] = x
            samples[count, 1] = y
            samples[count, 2] = z
            samples[count, 3] = travelled
            state[_S_SAMPLES] = count + 1
        state[_S_PREVIOUS_X] = fsx / force
        state[_S_PREVIOUS_Y] = fsy / force
        state[_S_PREVIOUS_Z] = fsz / force
        state[_S_HAS_PREVIOUS] = 1.0
        state[_S_STEPS] += 1.0
        row = rows[n]
        row[0] = tx
        row[1] = ty
        row[2] = tz
        row[3] = dt
        row[4] = speed
        row[5] = fax
        row[6] = fay
        row[7] = faz
        row[8] = frx
        row[9] = fry
        row[10] = frz
        row[11] = fsx
        row[12] = fsy
        row[13] = fsz
        row[14] = potential
        row[15] = clearance
        row[16] = t_b
        n += 1
        x, y, z, t = tx, ty, tz, t_b
        state[_S_X] = x
        state[_S_Y] = y
        state[_S_Z] = z
        state[_S_T] = t
        u_att, u_rep, fax, fay, faz = bu_att, bu_rep, bfax, bfay, bfaz
        r1x, r1y, r1z, r2x, r2y, r2z = b1x, b1y, b1z, b2x, b2y, b2z
        rho_g, static_a = brho_g, static_b
    return n


def _point_distance(*args: Any) -> tuple[float, float, float, float]:  # pragma: no cover
    """Placeholder name, bound to the terrain's compiled point query when built."""
    raise RuntimeError("plain_steps runs compiled only")


def _build() -> Any:
    try:
        import numba
    except ImportError:
        return None
    terrain = terrain_kernels()
    if terrain is None:
        return None
    jit = numba.njit(cache=True)
    hypot = jit(cpython_hypot)
    if not _is_cpythons_hypot(hypot):
        return None
    cylinder = jit(rebound(cylinder_distance_gradient_scalar, {"hypot": hypot}))
    repulsion = jit(classic_repulsion_kernel)
    add = jit(rebound(_add_obstacle, {"classic_repulsion_kernel": repulsion}))
    evaluate = jit(rebound(_evaluate, {
        "cylinder_distance_gradient_scalar": cylinder,
        "sphere_distance_gradient_scalar": jit(sphere_distance_gradient_scalar),
        "_point_distance": terrain[3], "_add_obstacle": add,
        "classic_repulsion_kernel": repulsion,
    }))
    near = jit(_near_center)
    steps = jit(rebound(_plain_steps, {"_evaluate": evaluate, "_near_center": near}))
    return steps, hypot, cylinder


def _is_cpythons_hypot(hypot: Any) -> bool:
    """Whether the compiled ``hypot`` is this interpreter's :func:`math.hypot` on a sample."""
    rng = np.random.default_rng(12)
    sample = rng.normal(size=(4000, 2)) * rng.choice([1e-3, 1.0, 30.0, 1e4], size=(4000, 1))
    pairs = [*sample.tolist(), (0.0, 0.0), (3.0, 4.0), (1e-310, 2e-310), (-5.0, 0.0)]
    return all(hypot(x, y) == math.hypot(x, y) for x, y in pairs)


def plain_step_kernel() -> Any:
    """``(plain_steps, cpython_hypot, cylinder_gradient)`` compiled, or None.

    None without numba, with ``APFSA_MJ_JIT=0``, or when the compiled hypot is not this
    interpreter's :func:`math.hypot` on a fixed sample.
    """
    return built_once(_CACHE, _build)


def load_plain_steps() -> None:
    """Load the compiled plain steps now (from numba's cache, or compile them).

    numba loads a kernel at its first call; a bench calls this before any planner's
    clock, so that no planning time includes it. The call takes no step.
    """
    kernel = plain_step_kernel()
    if kernel is None:
        return
    grid = read_only(np.zeros((2, 2)))
    kernel[0](np.zeros(len(STATE)), np.zeros((2, 4)), np.zeros(len(PARAMETERS)),
              np.zeros((0, 4)), np.zeros((0, 4)), grid, grid, np.zeros((0, len(ROW))))


def set_center(params: np.ndarray, center: Vec3) -> None:
    """Put the neighbour list's centre [m] into the parameter vector."""
    params[_CENTER_X], params[_CENTER_Y], params[_CENTER_Z] = center


def write_state(
    state: np.ndarray, samples: np.ndarray, here: Vec3, t: float, travelled: float,
    last: Vec3 | None, previous: Vec3 | None, steps: int,
    window: Sequence[tuple[float, float, float, float]],
) -> None:
    """Fill the state vector and the progress window from a stepper's state.

    ``last``: the position of the last recorded step (None before the first);
    ``previous``: the unit direction of the last regular step (None after an escape);
    ``window``: the progress window's samples ``(x, y, z, travelled)``, oldest first.
    """
    state[_S_X], state[_S_Y], state[_S_Z] = here
    state[_S_T] = t
    state[_S_TRAVELLED] = travelled
    state[_S_HAS_LAST] = 0.0 if last is None else 1.0
    if last is not None:
        state[_S_LAST_X], state[_S_LAST_Y], state[_S_LAST_Z] = last
    state[_S_HAS_PREVIOUS] = 0.0 if previous is None else 1.0
    if previous is not None:
        state[_S_PREVIOUS_X], state[_S_PREVIOUS_Y], state[_S_PREVIOUS_Z] = previous
    state[_S_STEPS] = steps
    state[_S_SAMPLES] = len(window)
    if window:
        samples[: len(window)] = window


def read_state(
    state: np.ndarray, samples: np.ndarray
) -> tuple[float, Vec3, Vec3, int, list[tuple[float, float, float, float]]]:
    """``(travelled, last, previous, steps, window)`` after at least one plain step."""
    s = state.tolist()
    last = (s[_S_LAST_X], s[_S_LAST_Y], s[_S_LAST_Z])
    previous = (s[_S_PREVIOUS_X], s[_S_PREVIOUS_Y], s[_S_PREVIOUS_Z])
    window = [(x, y, z, d) for x, y, z, d in samples[: int(s[_S_SAMPLES])].tolist()]
    return s[_S_TRAVELLED], last, previous, int(s[_S_STEPS]), window


def read_only(array: np.ndarray) -> np.ndarray:
    """A read-only view of ``array`` (no copy).

    numba compiles one version of a kernel per argument type, and an array's type
    includes whether it is writable: the terrain grids go to the kernel as read-only
    views, with or without a terrain, so that one version serves every stepper.
    """
    view = array.view()
    view.flags.writeable = False
    return view
