"""Quiet control steps in one compiled call: the PD, the motors and MuJoCo's steps together.

A flight spends almost all its control steps with nothing happening: no contact, no
no-fly sphere entered, inside the bounds, the obstacle pool holding what is near, no
end in sight. For such steps the Python loop (:class:`~apfsa_mj.flight.loop.Flight`)
costs several times the physics. :class:`ControlSegment` runs up to ``K`` of them in one
numba call: for each control step ``k`` it

1. logs the step's row (time, true state, motors, reference, flags, ``qpos``, movers),
   as :meth:`Flight.control_tick <apfsa_mj.flight.loop.Flight.control_tick>` does;
2. computes the cascaded PD's motor commands from the true state (or, with sensor noise,
   the state measured with the errors the caller gives) and the reference
   sample ``k`` (:func:`controllers.compiled.pd_kernel`: the same floating-point
   operations as the reference ``CascadedPD._solve``) and clips them to the motors'
   ``ctrlrange`` as :meth:`~apfsa_mj.sim.simulation.Simulation.set_motors` does;
3. applies the wind's drag force for the gust the caller gives (with a wind), as
   :meth:`~apfsa_mj.scene.disturbances.DisturbanceGenerator.wind_force` computes it
   from the true velocity;
4. runs ``physics_per_control`` steps of MuJoCo's own ``mj_step`` (the C function of
   the library the Python bindings load, called from the compiled code), moving the
   movers to their given centres after each, and after each step checks that it was
   *quiet*: every contact sensor of the UAV reads zero, every no-fly distance sensor
   is non-negative, the UAV's centre is inside the bounds, and before each step the
   pool would not have been re-filled (:meth:`ObstaclePool.ensure
   <apfsa_mj.sim.pool.ObstaclePool.ensure>`'s test); after the control step, that no
   MuJoCo warning was counted and the position is finite.

A step that is not quiet is **undone**: the data goes back to its state before the
control step (``mj_setState`` of ``mjSTATE_INTEGRATION``, saved with ``mj_getState``:
time, ``qpos``, ``qvel``, actuator states, controls, applied forces, mocap poses and the
solver's warm start), the PD's integrals are not updated, and the call returns. The
caller then runs that control step through its Python path, which does whatever the
event asks (contact counts, no-fly counts, re-filling the pool, the end reason). So a
flight flown with segments is the flight the Python loop flies, bit for bit (tested).

A control step after which the flight *might* end (below ``floor_end`` or too low above
a terrain, within the goal's tolerance, the energy budget or the time limit within a
margin) is kept and the call returns, so that the caller's exact end test decides.
What the compiled code cannot know is the caller's: the guidance, the reference
(sampled by the caller at the steps' times, given as ``references``), the gusts of a
wind (read ahead by the caller), the length flown (``math.dist``, summed by the caller
from the returned positions), progress reports and stop requests.

A MuJoCo warning counted during the call (a non-finite state, a full constraint arena)
undoes the step like any other event, and the Python path then reports the divergence.
Running short of arena memory within a step is such a warning, not an error (checked:
20 free spheres piled up with ``<size memory="16K"/>`` count ``mjWARN_CNSTRFULL`` every
step, with ``mj_step`` called from Python and from the compiled code alike).

Without numba, or with ``APFSA_MJ_JIT=0``, :func:`control_segment_kernel` is None and
flights use the Python loop.
"""

from __future__ import annotations

import math
import os
from typing import Any

import numpy as np

from apfsa_mj.geometry.compiled import rebound
from apfsa_mj.geometry.terrain_kernels import terrain_kernels
from apfsa_mj.sim._mujoco import mujoco
from apfsa_mj.sim.native import function_addresses, intrinsics
from controllers.compiled import pd_kernel

__all__ = [
    "QUIET",
    "UNDONE",
    "WATCH",
    "ControlSegment",
    "control_segment_kernel",
    "mujoco_functions",
]

# What a segment call's code says about where it stopped.
QUIET = 0  # every control step asked for ran, quiet
WATCH = 1  # the last step ran, and the flight may end after it: test it exactly
UNDONE = 2  # the next step was not quiet (or its command not finite): undone

ROW_WIDTH = 30  # floats of a control row (FlightRecorder's layout)

# The watch vector's slots (float64).
W_POOL_X, W_POOL_Y, W_SKIN2 = 0, 1, 2
W_LOWER, W_UPPER = 3, 6  # three each
W_FLOOR = 9
W_GOAL = 10  # three
W_GOAL_TOL2 = 13
W_FLOWN, W_PER_M, W_MAX = 14, 15, 16
W_START, W_LIMIT = 17, 18
W_TERRAIN = 19  # x0, y0, cell [m] of the terrain's sample grid (three)
W_AGL_FLOOR = 22  # the lowest height above the terrain [m] (-inf: none)
WATCH_WIDTH = 23

#: Relative margin of the approximate end tests (energy, goal, time).
END_MARGIN = 1e-6

_CACHE: dict[str, Any] = {}


def mujoco_functions() -> tuple[int, ...] | None:
    """Addresses of ``mj_step``, ``mj_getState`` and ``mj_setState`` in the loaded MuJoCo.

    None where compiled code may not call it (:func:`apfsa_mj.sim.native.function_addresses`).
    """
    return function_addresses("mj_step", "mj_getState", "mj_setState")


def _compiled_only(*args: Any) -> Any:
    """A name the compiled loop binds to a compiled function (:func:`_build`)."""
    raise NotImplementedError("the control segment runs compiled only")


# Bound in the compiled loop to the PD kernel, the terrain's height and the calls into
# MuJoCo.
solve = terrain_height = call_step = get_state = set_state = _compiled_only


def _clip(value: float, lo: float, hi: float) -> float:
    """``min(max(value, lo), hi)`` with Python's choice among equal arguments."""
    if lo > value:
        value = lo
    if hi < value:
        value = hi
    return value


def _segment(
    fns: Any, handles: Any, ints: Any, pd_k: Any, pd_state: Any,
    qpos: Any, qvel: Any, ctrl: Any, mocap_pos: Any, sensordata: Any, warnings: Any,
    motor_ids: Any, ctrl_lo: Any, ctrl_hi: Any, mover_ids: Any, contact_adr: Any,
    nofly_adr: Any, warnings0: Any, watch: Any, times: Any, references: Any,
    mover_centres: Any, flags0: Any, snapshot: Any,
    rows: Any, qpos_rows: Any, mover_rows: Any, positions: Any,
    xfrc: Any, wind: Any, gusts: Any, heights: Any, noise: Any, seen0: Any,
) -> tuple[int, int]:
    """The compiled loop (see the module docstring). Returns (steps kept, code)."""
    step_fn, get_fn, set_fn = fns[0], fns[1], fns[2]
    m, d = handles[0], handles[1]
    per_control, count, sig = ints[0], ints[1], ints[2]
    ip, iv = ints[3], ints[4]  # qpos address of the position, qvel of the velocity
    body, windy, terrain = ints[5], ints[6] != 0, ints[7] != 0
    noisy, attitude_noise = ints[8] != 0, ints[9] != 0
    n_movers = len(mover_ids)
    nq = len(qpos)
    flown = watch[W_FLOWN]
    for k in range(count):
        # 1. the row: the state before the step, as the Python loop logs it
        row = rows[k]
        row[0] = times[k * per_control]
        for i in range(3):
            row[1 + i] = qpos[ip + i]
            row[4 + i] = qvel[iv + i]
            row[11 + i] = qvel[iv + 3 + i]
        for i in range(4):
            row[7 + i] = qpos[ip + 3 + i]
        ref = references[k]
        for i in range(6):
            row[18 + i] = ref[i]
        row[24] = ref[10]
        for i in range(5):
            row[25 + i] = flags0[i] if k == 0 else 0.0
        for i in range(nq):
            qpos_rows[k, i] = qpos[i]
        for j in range(n_movers):
            for i in range(3):
                mover_rows[k, j, i] = mocap_pos[mover_ids[j], i]
        # 2. the PD (on the true state, or on the measured one) and the motors
        px, py, pz = qpos[ip], qpos[ip + 1], qpos[ip + 2]
        qw, qx, qy, qz = qpos[ip + 3], qpos[ip + 4], qpos[ip + 5], qpos[ip + 6]
        vx, vy, vz = qvel[iv], qvel[iv + 1], qvel[iv + 2]
        wx, wy, wz = qvel[iv + 3], qvel[iv + 4], qvel[iv + 5]
        if noisy and k == 0:  # measured by the caller (its guidance saw it)
            px, py, pz = seen0[0], seen0[1], seen0[2]
            qw, qx, qy, qz = seen0[3], seen0[4], seen0[5], seen0[6]
            vx, vy, vz = seen0[7], seen0[8], seen0[9]
            wx, wy, wz = seen0[10], seen0[11], seen0[12]
        elif noisy:  # DisturbanceGenerator.measure with the error given for step k
            e = noise[k]
            px, py, pz = px + e[0], py + e[1], pz + e[2]
            vx, vy, vz = vx + e[3], vy + e[4], vz + e[5]
            wx, wy, wz = wx + e[9], wy + e[10], wz + e[11]
            if attitude_noise:
                hx, hy, hz = 0.5 * e[6], 0.5 * e[7], 0.5 * e[8]
                half = math.sqrt(hx * hx + hy * hy + hz * hz)
                c = math.cos(half)
                s_half = math.sin(half) / half if half > 1e-12 else 1.0
                dw, dx, dy, dz = c, s_half * hx, s_half * hy, s_half * hz
                tw, tx, ty, tz = qw, qx, qy, qz
                qw = tw * dw - tx * dx - ty * dy - tz * dz
                qx = tw * dx + tx * dw + ty * dz - tz * dy
                qy = tw * dy - tx * dz + ty * dw + tz * dx
                qz = tw * dz + tx * dy - ty * dx + tz * dw
        c0, c1, c2, c3, integral, ix, iy, iz = solve(
            pd_k, pd_state[0], pd_state[1], pd_state[2], pd_state[3],
            px, py, pz, qw, qx, qy, qz, vx, vy, vz, wx, wy, wz,
            ref[0], ref[1], ref[2], ref[3], ref[4], ref[5],
            ref[10], ref[9] != 0.0, ref[6], ref[7], ref[8], ref[11], ref[12],
        )
        if not (math.isfinite(c0) and math.isfinite(c1)
                and math.isfinite(c2) and math.isfinite(c3)):
            return k, UNDONE
        get_state(get_fn, m, d, snapshot, sig)
        ctrl[motor_ids[0]] = _clip(c0, ctrl_lo[0], ctrl_hi[0])
        ctrl[motor_ids[1]] = _clip(c1, ctrl_lo[1], ctrl_hi[1])
        ctrl[motor_ids[2]] = _clip(c2, ctrl_lo[2], ctrl_hi[2])
        ctrl[motor_ids[3]] = _clip(c3, ctrl_lo[3], ctrl_hi[3])
        for i in range(4):
            row[14 + i] = ctrl[motor_ids[i]]
        if windy:  # DisturbanceGenerator.wind_force's drag at the gust given for step k
            g = gusts[k]
            rx = wind[0] + g[0] - qvel[iv]
            ry = wind[1] + g[1] - qvel[iv + 1]
            rz = wind[2] + g[2] - qvel[iv + 2]
            speed = math.sqrt(rx * rx + ry * ry + rz * rz)
            drag = wind[3] * speed
            if wind[4] > 0.0:
                drag += wind[4]
            xfrc[body, 0] = drag * rx
            xfrc[body, 1] = drag * ry
            xfrc[body, 2] = drag * rz
        # 3. the physics, each step quiet or the control step undone
        quiet = True
        for s in range(per_control):
            dx = qpos[ip] - watch[W_POOL_X]
            dy = qpos[ip + 1] - watch[W_POOL_Y]
            if not dx * dx + dy * dy <= watch[W_SKIN2]:
                quiet = False  # the pool would be filled before this step
                break
            call_step(step_fn, m, d)
            if n_movers:
                centres = mover_centres[k * per_control + s]
                for j in range(n_movers):
                    for i in range(3):
                        mocap_pos[mover_ids[j], i] = centres[j, i]
            for a in contact_adr:
                if not sensordata[a] <= 0.0:
                    quiet = False
            for a in nofly_adr:
                if not sensordata[a] >= 0.0:
                    quiet = False
            x, y, z = qpos[ip], qpos[ip + 1], qpos[ip + 2]
            if not (watch[W_LOWER] <= x <= watch[W_UPPER]
                    and watch[W_LOWER + 1] <= y <= watch[W_UPPER + 1]
                    and watch[W_LOWER + 2] <= z <= watch[W_UPPER + 2]):
                quiet = False
            if not quiet:
                break
        if quiet:
            for i in range(len(warnings)):
                if warnings[i] != warnings0[i]:
                    quiet = False
        if not quiet:
            set_state(set_fn, m, d, snapshot, sig)
            return k, UNDONE
        # kept: the integrals, the position flown to
        pd_state[0], pd_state[1], pd_state[2], pd_state[3] = integral, ix, iy, iz
        x, y, z = qpos[ip], qpos[ip + 1], qpos[ip + 2]
        if k > 0:
            ox, oy, oz = positions[k - 1, 0], positions[k - 1, 1], positions[k - 1, 2]
        else:
            ox, oy, oz = row[1], row[2], row[3]
        positions[k, 0], positions[k, 1], positions[k, 2] = x, y, z
        flown += math.sqrt((x - ox) * (x - ox) + (y - oy) * (y - oy) + (z - oz) * (z - oz))
        # 4. might the flight end here? Then the caller's exact test decides.
        gx, gy, gz = x - watch[W_GOAL], y - watch[W_GOAL + 1], z - watch[W_GOAL + 2]
        if (z < watch[W_FLOOR]
                or gx * gx + gy * gy + gz * gz < watch[W_GOAL_TOL2]
                or flown * watch[W_PER_M] > watch[W_MAX]
                or times[(k + 1) * per_control] - watch[W_START] >= watch[W_LIMIT]):
            return k + 1, WATCH
        if terrain and z - terrain_height(heights, watch[W_TERRAIN], watch[W_TERRAIN + 1],
                                          watch[W_TERRAIN + 2], x, y) < watch[W_AGL_FLOOR]:
            return k + 1, WATCH
    return count, QUIET


def _build() -> Any:
    try:
        import numba
    except ImportError:
        return None
    solve = pd_kernel()
    terrain = terrain_kernels()
    calls = intrinsics()
    if solve is None or terrain is None or calls is None:
        return None
    jit = numba.njit(cache=True)
    helpers = {"solve": solve, "terrain_height": terrain[2], "_clip": jit(_clip),
               **calls}
    return jit(rebound(_segment, helpers))


def control_segment_kernel() -> Any:
    """The compiled segment loop, or None.

    None without numba, with ``APFSA_MJ_JIT=0``, without the PD kernel, or when MuJoCo's
    library is not found as :func:`mujoco_functions` requires.
    """
    if os.environ.get("APFSA_MJ_JIT", "1") == "0" or mujoco_functions() is None:
        return None
    if "kernel" not in _CACHE:
        _CACHE["kernel"] = _build()
    return _CACHE["kernel"]


class ControlSegment:
    """Runs quiet control steps of one simulation and its cascaded PD in one compiled call.

    Args:
        sim: The simulation (its model, data, pool and monitor are used live).
        controller: The cascaded PD flying it (:class:`controllers.cascaded_pd.CascadedPD`
            with its compiled kernel; its integrals are read and written).
        per_control: Physics steps per control step.
        max_steps: The most control steps one call runs.

    Raises:
        RuntimeError: When the compiled kernel is not available (check
            :func:`control_segment_kernel` first).
    """

    def __init__(self, sim: Any, controller: Any, per_control: int, max_steps: int) -> None:
        kernel = control_segment_kernel()
        if kernel is None or not controller.compiled:
            raise RuntimeError("the compiled control segment is not available")
        self._kernel = kernel
        self.sim = sim
        self.controller = controller
        self.per_control = per_control
        self.max_steps = max_steps
        model, data = sim.model, sim.data
        functions = mujoco_functions()
        assert functions is not None  # control_segment_kernel() checked it
        self._fns = np.array(functions, dtype=np.int64)
        self._handles = np.array([model._address, data._address], dtype=np.int64)
        sig = int(mujoco.mjtState.mjSTATE_INTEGRATION)
        self._snapshot = np.zeros(mujoco.mj_stateSize(model, sig))
        self._ints = np.array(
            [per_control, 0, sig, sim._position.start, sim._velocity.start, sim._body_id, 0,
             0, 0, 0],
            dtype=np.int64,
        )
        self._heights = np.zeros((1, 1))
        self._no_noise = np.zeros((max_steps, 12))
        self._seen0 = np.zeros(13)
        self._wind = np.zeros(5)  # w_mean (3), 0.5 rho CdA, linear drag
        self._no_gusts = np.zeros((max_steps, 3))
        motor_ids = sim._motor_ids
        self._motor_ids = (
            np.arange(motor_ids.start, motor_ids.stop, dtype=np.int64)
            if isinstance(motor_ids, slice)
            else np.asarray(motor_ids, dtype=np.int64)
        )
        self._ctrl_lo = np.array(sim._ctrl_lo, dtype=float)
        self._ctrl_hi = np.array(sim._ctrl_hi, dtype=float)
        self._mover_ids = np.asarray(sim._mocap_ids, dtype=np.int64)
        monitor = sim.monitor
        self._contact_adr, self._nofly_adr = monitor.quiet_sensor_addresses()
        self._warnings = data.warning.number  # a live view
        self._pd_state = np.zeros(4)
        n_movers = len(self._mover_ids)
        # What a call writes (its first ``kept`` rows are the steps it kept):
        #: The control rows (``FlightRecorder``'s 30 columns).
        self.rows = np.zeros((max_steps, ROW_WIDTH))
        #: ``qpos`` at the start of each control step.
        self.qpos_rows = np.zeros((max_steps, model.nq))
        #: The movers' centres at the start of each control step [m].
        self.mover_rows = np.zeros((max_steps, n_movers, 3))
        #: The UAV's position after each control step [m].
        self.positions = np.zeros((max_steps, 3))
        self._no_movers = np.zeros((max_steps * per_control, n_movers, 3))
        self.watch = np.zeros(WATCH_WIDTH)
        self.watch[W_LOWER:W_LOWER + 3] = sim.scene.lower
        self.watch[W_UPPER:W_UPPER + 3] = sim.scene.upper

    def available(self) -> bool:
        """Whether the simulation is in a state the compiled steps may continue from.

        Not diverged, and the monitor's previous step quiet (no contact, no no-fly
        violation, inside the bounds): otherwise the next step has something to count.
        """
        sim = self.sim
        return not sim.diverged and sim.monitor.quiet

    def run(
        self,
        times: np.ndarray,
        references: np.ndarray,
        flags: tuple[int, ...],
        mover_centres: np.ndarray | None,
        gusts: np.ndarray | None = None,
        noise: np.ndarray | None = None,
        seen: list[float] | None = None,
    ) -> tuple[int, int]:
        """Run ``len(references)`` control steps at most; return (steps kept, code).

        Args:
            times: ``data.time`` before each physics step and after the last, as MuJoCo
                will compute them: ``len(references) * per_control + 1`` values [s].
            references: One row per control step (13 floats: position [m],
                velocity [m/s], acceleration [m/s^2], 1.0 when it is given, yaw [rad],
                yaw rate [rad/s], yaw acceleration [rad/s^2]).
            flags: The flags of the step before (logged in the first row).
            mover_centres: The movers' centres after each physics step, shape
                ``(len(times) - 1, n_movers, 3)`` [m] (None without movers).
            gusts: The gust [m/s] of each control step (``len(references)`` rows), with
                the drag law set by :meth:`set_wind`; None: no wind force is applied.
            noise: The sensor error of each control step (12 numbers a row, the layout
                of :meth:`~apfsa_mj.scene.disturbances.DisturbanceGenerator.noise_ahead`);
                the PD then sees the measured state. None: the true state.
            seen: With ``noise``, what the PD sees at the first step (13 floats, the
                flat state's layout; its row of ``noise`` is not used).

        The :attr:`watch` vector must hold the end tests' values (``W_*`` slots); the
        kept steps' rows are the first rows of :attr:`rows` and the arrays beside it.
        """
        count = len(references)
        self._ints[1] = count
        self._ints[6] = gusts is not None
        self._ints[8] = noise is not None
        if seen is not None:
            self._seen0[:] = seen
        sim, pd = self.sim, self.controller
        pool = sim.pool
        watch = self.watch
        if pool is not None:
            watch[W_POOL_X], watch[W_POOL_Y] = pool.center
            watch[W_SKIN2] = pool._skin2
        else:
            watch[W_SKIN2] = math.inf
        state = self._pd_state
        state[0] = pd.integral_accel_z
        state[1:4] = pd.integral_angular_accel
        kept, code = self._kernel(
            self._fns, self._handles, self._ints, pd._constants, state,
            sim._qpos, sim._qvel, sim._ctrl, sim._mocap_pos, sim.data.sensordata,
            self._warnings, self._motor_ids, self._ctrl_lo, self._ctrl_hi, self._mover_ids,
            self._contact_adr, self._nofly_adr, sim._divergence.baseline, watch, times,
            references, self._no_movers if mover_centres is None else mover_centres,
            np.asarray(flags, dtype=float), self._snapshot,
            self.rows, self.qpos_rows, self.mover_rows, self.positions,
            sim._xfrc, self._wind, self._no_gusts if gusts is None else gusts, self._heights,
            self._no_noise if noise is None else noise, self._seen0,
        )
        if kept:
            pd.integral_accel_z = float(state[0])
            pd.integral_angular_accel = (float(state[1]), float(state[2]), float(state[3]))
            sim.monitor.count_quiet_steps(kept * self.per_control)
        return int(kept), int(code)

    def set_terrain(self, heights: np.ndarray, grid: tuple[float, float, float],
                    agl_floor: float) -> None:
        """Watch the height above a terrain.

        A step that ends below ``agl_floor`` [m] above the ground returns :data:`WATCH`.

        Args:
            heights: The terrain's samples [m], ``(rows, cols)`` (as
                :class:`~apfsa_mj.geometry.terrain.TerrainIndex` holds them).
            grid: ``(x0, y0, cell)`` [m] of the sample grid.
            agl_floor: The height above the ground below which the flight may end [m].
        """
        self._heights = np.ascontiguousarray(heights, dtype=float)
        self.watch[W_TERRAIN:W_TERRAIN + 3] = grid
        self.watch[W_AGL_FLOOR] = agl_floor
        self._ints[7] = 1

    def set_attitude_noise(self, on: bool) -> None:
        """Whether the sensor errors turn the measured attitude (errors 6-8)."""
        self._ints[9] = int(on)

    def set_wind(self, mean: list[float], quadratic: float, linear: float) -> None:
        """The drag law of the wind force: ``k |v_rel| v_rel + c v_rel``.

        ``v_rel = mean + gust - v``, as
        :meth:`~apfsa_mj.scene.disturbances.DisturbanceGenerator.wind_force` has it.
        """
        self._wind[:3] = mean
        self._wind[3], self._wind[4] = quadratic, linear
