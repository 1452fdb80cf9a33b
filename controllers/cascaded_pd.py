"""Cascaded PD flight controller: position -> acceleration -> attitude -> torque -> motors.

One call of :meth:`CascadedPD.update` maps the vehicle state and a :class:`Reference`
to four actuator commands:

1. **Position/velocity PD.** With ``e_p = p - p_r`` and ``e_v = v - v_r``,
   ``a = -K_p e_p - K_d e_v + a_r`` (per axis gains, ``x``/``y`` share one pair).
   ``a`` is limited to ``|a_xy| <= a_xy,max`` and ``-a_down <= a_z <= a_up``; then the
   vertical integral ``a_i = K_i int (z_r - z) dt`` (bounded, and running only while
   ``|z_r - z|`` is small) is added to ``a_z``. It learns the weight the model lacks
   (an unknown payload, a weak motor), which a PD alone leaves as an offset of
   ``Delta g / K_p`` and as lost climb authority. ``K_i = 0`` gives a pure PD; with
   ``K_i > 0`` the controller has state: one call of :meth:`CascadedPD.update` is one
   control period ``period_s``, and :meth:`CascadedPD.reset` starts a new flight.
2. **Thrust vector.** ``F = m (a - g)``; its tilt from the world ``z`` axis is limited to
   ``theta_max`` by shortening the horizontal part: ``|F_xy| <= F_z tan(theta_max)``.
3. **Desired attitude with yaw hold** (Lee, Leok and McClamroch, 2010):
   ``b3 = F / |F|``, ``b1c = (cos psi_r, sin psi_r, 0)``,
   ``b2 = b3 x b1c / |b3 x b1c|``, ``b1 = b2 x b3``, ``R_d = [b1 b2 b3]``.
   Collective thrust ``T = F . R e3`` (the part of ``F`` along the current body ``z``).
4. **Attitude PD on SO(3).** ``e_R = vee(R_d^T R - R^T R_d) / 2``,
   ``e_W = W - R^T e3 psi_dot_r`` (body rates less the reference's heading rate,
   expressed in the body frame; zero when no rate is given), and
   ``tau = J (-K_R e_R - K_W e_W + R^T e3 psi_ddot_r) + W x J W`` (the heading
   acceleration fed forward). Without the rate, a heading that turns steadily at
   ``psi_dot`` is followed ``psi_dot K_W / K_R`` behind, and stopping the turn asks for
   more yaw torque than the rotors' drag gives.
   Bounded integrals of ``e_R`` (roll/pitch and yaw, ``PDGains.ki_attitude``) are
   added to the angular acceleration: they learn a steady torque (a weak motor) that
   the lag-robust gains alone would meet with an attitude offset.
5. **Mixing** with thrust-first saturation, :class:`~controllers.mixer.Mixer`.

The gains of steps 1 and 4 are accelerations per unit error, so they do not depend on
mass or inertia. All arithmetic is plain Python on floats: for 3-vectors it is several
times faster than numpy, and the controller runs at 100-250 Hz inside a loop that must
stay well above real time. :meth:`CascadedPD.update_flat`, the flight loop's path, runs
a numba-compiled twin of it when numba is installed (:mod:`controllers.compiled`, the
same operations in the same order, checked bit for bit against this reference).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from controllers.compiled import (
    K_BOUND,
    K_BOUND_ATT,
    K_BOUND_ATT_YAW,
    K_C,
    K_CTRL_HI,
    K_CTRL_LO,
    K_GAINS,
    K_GRAVITY,
    K_HI,
    K_INERTIA,
    K_KI,
    K_KI_ATT,
    K_KI_ATT_YAW,
    K_LO,
    K_MASS,
    K_PER_CTRL,
    K_PERIOD,
    K_RP,
    K_SIZE,
    K_TAN,
    K_TMAX,
    K_TMIN,
    K_YAW,
    K_ZONE,
    K_ZONE_ATT,
    pd_kernel,
)
from controllers.mixer import Mixer, MixResult
from controllers.vehicle import (
    STATE_BODY_RATES,
    STATE_POSITION,
    STATE_QUATERNION,
    STATE_VELOCITY,
    VehicleParams,
    VehicleState,
)

__all__ = ["CascadedPD", "ControlOutput", "PDGains", "Reference", "as_floats"]


@dataclass(frozen=True)
class PDGains:
    """Gains and limits of :class:`CascadedPD`.

    The attitude gains trade robustness to motors whose thrust lags the command by an
    unknown first-order time constant ``T`` (X2-class motors: about 50 ms; the
    robustness sweep flies 20-80 ms) against tracking under sensor noise. Per axis, with
    the control period's hold as a 5 ms delay (first-order Pade), the loop
    ``s^3 (T s + 1) + K_W s^2 + K_R s + K_I`` has its least-damped poles at damping
    ratio 0.84 / 0.72 / 0.26 / 0.10 for ``T`` = 0 / 20 / 50 / 80 ms with ``K_R = 135``,
    ``K_W = 19``, ``K_I = 60`` (12 rad/s with no lag; the integral's pole at
    0.48 rad/s). The gains before (220, 26, no integral) gave 0.17 at 50 ms and 0.05 at
    80 ms. Measured (APF-SA, the robustness sweep's 13 scenes x 3 seeds and the 27
    flights of ``benchmarks/flight_quality.py`` at 50 ms of lag): 100 / 16 kept every
    motor off its limits best (worst flight 0.18 % of the steps) but lost 5 and 8 points
    of success under 0.1 m and 0.2 m of sensor noise; 135 / 19 keeps the noise rows of
    220 / 26 (100 %, 95 %) with a worst flight of 0.41 % at 50 ms; 150 / 20 gave 0.63 %.
    Without the integral a weak motor (55 % thrust) left an attitude offset that ended
    12 of 39 flights in a contact or a no-fly violation (90 / 15). Yaw (20, 8,
    ``K_I`` 10; before 30, 10): 0.95 / 1.00 / 0.78 / 0.52 (before 0.92 / 0.99 / 0.63 /
    0.41).

    Attributes:
        kp_xy: Horizontal position gain ``K_p`` [1/s^2] (m/s^2 per m).
        kd_xy: Horizontal velocity gain ``K_d`` [1/s] (m/s^2 per m/s).
        kp_z: Vertical position gain [1/s^2].
        kd_z: Vertical velocity gain [1/s].
        k_attitude: Roll/pitch attitude gain ``K_R`` [1/s^2] (rad/s^2 per unit of
            ``e_R``; ``|e_R| = sin(angle)`` for a rotation about one axis).
        k_rate: Roll/pitch rate gain ``K_W`` [1/s] (rad/s^2 per rad/s).
        k_attitude_yaw: Yaw attitude gain [1/s^2].
        k_rate_yaw: Yaw rate gain [1/s].
        max_accel_xy: Largest commanded horizontal acceleration [m/s^2].
        max_accel_up: Largest commanded upward acceleration [m/s^2].
        max_accel_down: Largest commanded downward acceleration [m/s^2]; below ``|g|``
            so that the thrust vector always points up.
        max_tilt: Largest angle between the thrust vector and the world ``z`` axis [rad].
        ki_z: Vertical integral gain ``K_i`` [1/s^3] (m/s^2 per m s); 0 is a pure PD.
            The integral ``a_i = K_i int (z_r - z) dt`` estimates a vertical
            acceleration the model lacks (an unknown payload, a weak motor) and is added
            after the limits, so the PD keeps its full authority ``a_up`` on top of it.
        max_integral_accel: Bound on ``|a_i|`` [m/s^2] (anti-windup; > 0).
        integral_zone_m: The integral only runs while ``|z_r - z|`` is below this [m]
            (> 0), so a large step does not wind it up; a steady offset is small.
        ki_attitude: Roll/pitch attitude integral gain ``K_I`` [1/s^3] (rad/s^2 per
            unit of ``e_R`` and second); 0 turns it off. The integral
            ``alpha_i = -K_I int e_R dt`` learns a steady torque the model lacks (a
            weak motor: at 55 % of its thrust, about 15 rad/s^2 of roll and pitch),
            which the soft, lag-robust ``K_R`` alone would meet with an attitude offset
            of ``alpha / K_R`` (0.11 rad). With ``K_R = 135, K_W = 19`` its pole is at
            0.48 rad/s and the other poles' damping is unchanged.
        ki_attitude_yaw: Yaw attitude integral gain [1/s^3]; 0 turns it off.
        max_integral_angular_accel: Bound on the roll and pitch integrals [rad/s^2] (> 0).
        max_integral_angular_accel_yaw: Bound on the yaw integral [rad/s^2] (> 0).
        attitude_integral_zone: The attitude integrals run only while ``|e_R|`` is below
            this (> 0), so a large manoeuvre does not wind them up.

    """

    kp_xy: float = 6.0
    kd_xy: float = 4.6
    kp_z: float = 10.0
    kd_z: float = 6.0
    k_attitude: float = 135.0
    k_rate: float = 19.0
    k_attitude_yaw: float = 20.0
    k_rate_yaw: float = 8.0
    max_accel_xy: float = 8.0
    max_accel_up: float = 6.0
    max_accel_down: float = 5.0
    max_tilt: float = math.radians(40.0)
    ki_z: float = 4.0
    max_integral_accel: float = 4.0
    integral_zone_m: float = 0.5
    ki_attitude: float = 60.0
    ki_attitude_yaw: float = 10.0
    max_integral_angular_accel: float = 20.0
    max_integral_angular_accel_yaw: float = 5.0
    attitude_integral_zone: float = 0.3

    def __post_init__(self) -> None:
        for name in (
            "kp_xy",
            "kd_xy",
            "kp_z",
            "kd_z",
            "k_attitude",
            "k_rate",
            "k_attitude_yaw",
            "k_rate_yaw",
            "max_accel_xy",
            "max_accel_up",
            "max_accel_down",
            "max_integral_accel",
            "integral_zone_m",
            "max_integral_angular_accel",
            "max_integral_angular_accel_yaw",
            "attitude_integral_zone",
        ):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"{name}: {value} must be a finite number > 0")
        for name in ("ki_z", "ki_attitude", "ki_attitude_yaw"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0.0):
                raise ValueError(f"{name}: {value} must be a finite number >= 0")
        if not 0.0 < self.max_tilt < math.pi / 2:
            raise ValueError(f"max_tilt: {self.max_tilt} must be in (0, pi/2) rad")


def _zeros3() -> np.ndarray:
    return np.zeros(3)


@dataclass(frozen=True, eq=False)
class Reference:
    """What the vehicle should do now.

    Attributes:
        position: Desired position ``p_r`` of the body origin [m], shape (3,).
        velocity: Desired velocity ``v_r`` [m/s], shape (3,).
        yaw: Desired heading ``psi_r`` [rad] (about world ``z``, 0 = +x).
        acceleration: Feed-forward acceleration ``a_r`` [m/s^2], shape (3,), or None.
        yaw_rate: Heading rate ``dpsi_r/dt`` [rad/s] (a desired body rate).
        yaw_acceleration: Heading acceleration ``d2psi_r/dt2`` [rad/s^2] (fed forward).

    """

    position: np.ndarray
    velocity: np.ndarray = field(default_factory=_zeros3)
    yaw: float = 0.0
    acceleration: np.ndarray | None = None
    yaw_rate: float = 0.0
    yaw_acceleration: float = 0.0

    @classmethod
    def hold(cls, position: Sequence[float], yaw: float = 0.0) -> Reference:
        """Hover at ``position`` [m] with heading ``yaw`` [rad]."""
        return cls(position=np.array(position, dtype=float), yaw=yaw)


@dataclass(frozen=True)
class ControlOutput:
    """Everything one controller update computed (for logging and tests).

    Attributes:
        ctrl: Actuator commands [ctrl units], one per rotor.
        thrusts: Rotor thrusts [N].
        acceleration: Commanded acceleration ``a`` after limiting [m/s^2].
        thrust_vector: Desired force ``F`` after the tilt limit, world frame [N].
        collective: Collective thrust demand ``T`` [N].
        torque: Body torque demand ``tau`` [N m].
        attitude_error: ``e_R`` (dimensionless).
        desired_rotation: ``R_d`` as three rows.
        mix: The mixer's result (saturation scales).

    """

    ctrl: tuple[float, ...]
    thrusts: tuple[float, ...]
    acceleration: tuple[float, float, float]
    thrust_vector: tuple[float, float, float]
    collective: float
    torque: tuple[float, float, float]
    attitude_error: tuple[float, float, float]
    desired_rotation: tuple[tuple[float, float, float], ...]
    mix: MixResult


def as_floats(value: Iterable[float] | np.ndarray) -> list[float]:
    """``value``'s components as Python floats (a numpy array's by ``tolist``)."""
    if isinstance(value, np.ndarray):
        out: list[float] = value.tolist()
        return out
    return [float(v) for v in value]


def _flat_arguments(state: VehicleState, reference: Reference) -> tuple[Any, ...]:
    """``state`` and ``reference`` as the flat arguments of ``compute_flat`` and ``_solve``."""
    return (
        as_floats(state.position),
        as_floats(state.velocity),
        as_floats(state.quaternion),
        as_floats(state.angular_velocity),
        as_floats(reference.position),
        as_floats(reference.velocity),
        float(reference.yaw),
        None if reference.acceleration is None else as_floats(reference.acceleration),
        float(reference.yaw_rate),
        float(reference.yaw_acceleration),
    )


class CascadedPD:
    """Cascaded PD position and geometric attitude controller (see the module docstring).

    Args:
        vehicle: Physical parameters (mass, inertia, gravity, rotors, limits).
        gains: Gains and limits (defaults: :class:`PDGains`).
        period_s: Time between two calls [s] (the control period), for the integral.
        compiled: Run :meth:`update_flat` through the compiled kernel of
            :mod:`controllers.compiled` when it is available (bit-for-bit the same
            commands); False keeps the plain-Python reference.

    """

    def __init__(
        self,
        vehicle: VehicleParams,
        gains: PDGains | None = None,
        period_s: float = 0.01,
        compiled: bool = True,
    ) -> None:
        if not (math.isfinite(period_s) and period_s > 0.0):
            raise ValueError(f"period_s: {period_s} must be a finite number > 0")
        self.vehicle = vehicle
        self.gains = gains or PDGains()
        self.period_s = period_s
        self.integral_accel_z = 0.0
        self.integral_angular_accel = (0.0, 0.0, 0.0)
        self.mixer = Mixer(vehicle)
        self._mass = vehicle.mass
        self._gravity = vehicle.gravity.tolist()
        self._inertia = vehicle.inertia.tolist()
        self._tan_tilt = math.tan(self.gains.max_tilt)
        ctrl_lo = vehicle.ctrl_min.tolist()
        ctrl_hi = vehicle.ctrl_max.tolist()
        self._ctrl_range = list(zip(ctrl_lo, ctrl_hi, strict=True))
        self._per_ctrl = vehicle.thrust_per_ctrl.tolist()
        g = self.gains
        self._k = (
            g.kp_xy,
            g.kd_xy,
            g.kp_z,
            g.kd_z,
            g.k_attitude,
            g.k_rate,
            g.k_attitude_yaw,
            g.k_rate_yaw,
            g.max_accel_xy,
            g.max_accel_up,
            g.max_accel_down,
        )
        self._kernel = pd_kernel() if compiled else None
        self._constants = self._kernel_constants()

    def _kernel_constants(self) -> np.ndarray:
        """The gains, limits and vehicle numbers in the compiled kernel's layout."""
        g, mixer = self.gains, self.mixer
        k = np.zeros(K_SIZE)
        k[K_GAINS] = self._k
        k[K_KI], k[K_ZONE], k[K_BOUND] = g.ki_z, g.integral_zone_m, g.max_integral_accel
        k[K_PERIOD], k[K_MASS], k[K_TAN] = self.period_s, self._mass, self._tan_tilt
        k[K_GRAVITY] = self._gravity
        k[K_INERTIA] = np.asarray(self._inertia, dtype=float).ravel()
        k[K_C] = mixer._c
        k[K_RP] = np.asarray(mixer._rp, dtype=float).ravel()
        k[K_YAW] = mixer._yaw
        k[K_LO], k[K_HI] = mixer._lo, mixer._hi
        k[K_TMIN], k[K_TMAX] = mixer.collective_range
        k[K_PER_CTRL] = self._per_ctrl
        k[K_CTRL_LO] = [lo for lo, _ in self._ctrl_range]
        k[K_CTRL_HI] = [hi for _, hi in self._ctrl_range]
        k[K_KI_ATT], k[K_KI_ATT_YAW], k[K_ZONE_ATT] = (
            g.ki_attitude, g.ki_attitude_yaw, g.attitude_integral_zone
        )
        k[K_BOUND_ATT], k[K_BOUND_ATT_YAW] = (
            g.max_integral_angular_accel, g.max_integral_angular_accel_yaw
        )
        return k

    @property
    def compiled(self) -> bool:
        """Whether :meth:`update_flat` runs the compiled kernel."""
        return self._kernel is not None

    def reset(self) -> None:
        """Forget the integrals (a new flight)."""
        self.integral_accel_z = 0.0
        self.integral_angular_accel = (0.0, 0.0, 0.0)

    def update(self, state: VehicleState, reference: Reference) -> np.ndarray:
        """Actuator commands [ctrl units] for ``state`` and ``reference``, shape (4,)."""
        return np.array(self._solve(*_flat_arguments(state, reference))[0])

    def update_flat(
        self,
        state: Sequence[float],
        ref_position: Sequence[float],
        ref_velocity: Sequence[float],
        ref_yaw: float,
        ref_acceleration: Sequence[float] | None = None,
        ref_yaw_rate: float = 0.0,
        ref_yaw_accel: float = 0.0,
    ) -> list[float]:
        """Actuator commands from a flat 13-float state; the fast path of a flight loop.

        Args:
            state: Position (3), quaternion ``(w, x, y, z)`` (4), velocity (3) and body
                rates (3), the layout of
                :meth:`apfsa_mj.sim.simulation.Simulation.state_flat`.
            ref_position: Desired position [m].
            ref_velocity: Desired velocity [m/s].
            ref_yaw: Desired heading [rad].
            ref_acceleration: Feed-forward acceleration [m/s^2] or None.
            ref_yaw_rate: Heading rate [rad/s].
            ref_yaw_accel: Heading acceleration [rad/s^2].

        Returns:
            Four actuator commands [ctrl units].

        """
        kernel = self._kernel
        if kernel is not None:
            px, py, pz, qw, qx, qy, qz, vx, vy, vz, wx, wy, wz = state
            has_acc = ref_acceleration is not None
            rax, ray, raz = ref_acceleration if ref_acceleration is not None else (0.0, 0.0, 0.0)
            ix, iy, iz = self.integral_angular_accel
            c0, c1, c2, c3, self.integral_accel_z, ix, iy, iz = kernel(
                self._constants, self.integral_accel_z, ix, iy, iz,
                px, py, pz, qw, qx, qy, qz, vx, vy, vz, wx, wy, wz,
                ref_position[0], ref_position[1], ref_position[2],
                ref_velocity[0], ref_velocity[1], ref_velocity[2],
                ref_yaw, has_acc, rax, ray, raz, ref_yaw_rate, ref_yaw_accel,
            )
            self.integral_angular_accel = (ix, iy, iz)
            return [c0, c1, c2, c3]
        return self._solve(
            state[STATE_POSITION],
            state[STATE_VELOCITY],
            state[STATE_QUATERNION],
            state[STATE_BODY_RATES],
            ref_position,
            ref_velocity,
            ref_yaw,
            ref_acceleration,
            ref_yaw_rate,
            ref_yaw_accel,
        )[0]

    def compute(self, state: VehicleState, reference: Reference) -> ControlOutput:
        """Run one update and return every intermediate quantity."""
        return self.compute_flat(*_flat_arguments(state, reference))

    def compute_flat(
        self,
        position: Sequence[float],
        velocity: Sequence[float],
        quaternion: Sequence[float],
        angular_velocity: Sequence[float],
        ref_position: Sequence[float],
        ref_velocity: Sequence[float],
        ref_yaw: float,
        ref_acceleration: Sequence[float] | None = None,
        ref_yaw_rate: float = 0.0,
        ref_yaw_accel: float = 0.0,
    ) -> ControlOutput:
        """:meth:`compute` on plain float sequences (the fast path of a flight loop).

        Args:
            position: Body origin [m].
            velocity: Linear velocity, world frame [m/s].
            quaternion: Orientation ``(w, x, y, z)``.
            angular_velocity: Body rates [rad/s].
            ref_position: Desired position [m].
            ref_velocity: Desired velocity [m/s].
            ref_yaw: Desired heading [rad].
            ref_acceleration: Feed-forward acceleration [m/s^2] or None.
            ref_yaw_rate: Heading rate [rad/s].
            ref_yaw_accel: Heading acceleration [rad/s^2].

        Returns:
            The commands and intermediates.

        """
        out = self._solve(
            position,
            velocity,
            quaternion,
            angular_velocity,
            ref_position,
            ref_velocity,
            ref_yaw,
            ref_acceleration,
            ref_yaw_rate,
            ref_yaw_accel,
        )
        ctrl, thrusts, kept, s_rp, s_yaw, accel, force, collective, torque, error, rot = out
        return ControlOutput(
            ctrl=tuple(ctrl),
            thrusts=tuple(thrusts),
            acceleration=accel,
            thrust_vector=force,
            collective=collective,
            torque=torque,
            attitude_error=error,
            desired_rotation=rot,
            mix=MixResult(tuple(thrusts), kept, s_rp, s_yaw),
        )

    def _solve(
        self,
        position: Sequence[float],
        velocity: Sequence[float],
        quaternion: Sequence[float],
        angular_velocity: Sequence[float],
        ref_position: Sequence[float],
        ref_velocity: Sequence[float],
        ref_yaw: float,
        ref_acceleration: Sequence[float] | None,
        ref_yaw_rate: float = 0.0,
        ref_yaw_accel: float = 0.0,
    ) -> tuple[Any, ...]:
        """Run the controller's arithmetic; return commands and intermediates as a tuple."""
        kp_xy, kd_xy, kp_z, kd_z, k_att, k_rate, k_att_yaw, k_rate_yaw, a_xy, a_up, a_down = self._k
        # --- 1. position / velocity PD -> acceleration ---
        ax = -kp_xy * (position[0] - ref_position[0]) - kd_xy * (velocity[0] - ref_velocity[0])
        ay = -kp_xy * (position[1] - ref_position[1]) - kd_xy * (velocity[1] - ref_velocity[1])
        az = -kp_z * (position[2] - ref_position[2]) - kd_z * (velocity[2] - ref_velocity[2])
        if ref_acceleration is not None:
            ax += ref_acceleration[0]
            ay += ref_acceleration[1]
            az += ref_acceleration[2]
        horizontal = math.hypot(ax, ay)
        if horizontal > a_xy:
            shrink = a_xy / horizontal
            ax *= shrink
            ay *= shrink
        az = min(max(az, -a_down), a_up)
        ki_z = self.gains.ki_z
        if ki_z > 0.0:
            e_z = ref_position[2] - position[2]
            if abs(e_z) < self.gains.integral_zone_m:
                bound = self.gains.max_integral_accel
                bias = self.integral_accel_z + ki_z * e_z * self.period_s
                self.integral_accel_z = min(max(bias, -bound), bound)
            az += self.integral_accel_z

        # --- 2. thrust vector F = m (a - g), tilt-limited ---
        m = self._mass
        fx = m * (ax - self._gravity[0])
        fy = m * (ay - self._gravity[1])
        fz = m * (az - self._gravity[2])
        fz = max(fz, 1e-6)
        f_horizontal = math.hypot(fx, fy)
        f_horizontal_max = fz * self._tan_tilt
        if f_horizontal > f_horizontal_max:
            shrink = f_horizontal_max / f_horizontal
            fx *= shrink
            fy *= shrink

        # --- current rotation R from (w, x, y, z) ---
        qw, qx, qy, qz = quaternion[0], quaternion[1], quaternion[2], quaternion[3]
        norm = math.sqrt(qw * qw + qx * qx + qy * qy + qz * qz)
        qw, qx, qy, qz = qw / norm, qx / norm, qy / norm, qz / norm
        r00 = 1.0 - 2.0 * (qy * qy + qz * qz)
        r01 = 2.0 * (qx * qy - qw * qz)
        r02 = 2.0 * (qx * qz + qw * qy)
        r10 = 2.0 * (qx * qy + qw * qz)
        r11 = 1.0 - 2.0 * (qx * qx + qz * qz)
        r12 = 2.0 * (qy * qz - qw * qx)
        r20 = 2.0 * (qx * qz - qw * qy)
        r21 = 2.0 * (qy * qz + qw * qx)
        r22 = 1.0 - 2.0 * (qx * qx + qy * qy)

        # --- 3. desired attitude: b3 along F, heading from the yaw reference ---
        f_norm = math.sqrt(fx * fx + fy * fy + fz * fz)
        b3x, b3y, b3z = fx / f_norm, fy / f_norm, fz / f_norm
        c1x, c1y = math.cos(ref_yaw), math.sin(ref_yaw)
        # b2 = b3 x b1c with b1c = (c1x, c1y, 0); never degenerate since b3z > 0.
        b2x = -b3z * c1y
        b2y = b3z * c1x
        b2z = b3x * c1y - b3y * c1x
        n2 = math.sqrt(b2x * b2x + b2y * b2y + b2z * b2z)
        b2x, b2y, b2z = b2x / n2, b2y / n2, b2z / n2
        b1x = b2y * b3z - b2z * b3y
        b1y = b2z * b3x - b2x * b3z
        b1z = b2x * b3y - b2y * b3x
        collective = fx * r02 + fy * r12 + fz * r22

        # --- 4. attitude error e_R = vee(M - M^T) / 2 with M = R_d^T R ---
        # M[i][j] = b_i . R[:, j]
        m01 = b1x * r01 + b1y * r11 + b1z * r21
        m02 = b1x * r02 + b1y * r12 + b1z * r22
        m10 = b2x * r00 + b2y * r10 + b2z * r20
        m12 = b2x * r02 + b2y * r12 + b2z * r22
        m20 = b3x * r00 + b3y * r10 + b3z * r20
        m21 = b3x * r01 + b3y * r11 + b3z * r21
        erx = 0.5 * (m21 - m12)
        ery = 0.5 * (m02 - m20)
        erz = 0.5 * (m10 - m01)
        wx, wy, wz = angular_velocity[0], angular_velocity[1], angular_velocity[2]
        # the heading's rate and acceleration about world z, in the body frame (R^T e3)
        alx = -k_att * erx - k_rate * (wx - ref_yaw_rate * r20) + ref_yaw_accel * r20
        aly = -k_att * ery - k_rate * (wy - ref_yaw_rate * r21) + ref_yaw_accel * r21
        alz = -k_att_yaw * erz - k_rate_yaw * (wz - ref_yaw_rate * r22) + ref_yaw_accel * r22
        # the attitude integrals: a steady torque the model lacks (a weak motor)
        g = self.gains
        ix, iy, iz = self.integral_angular_accel
        if erx * erx + ery * ery + erz * erz < g.attitude_integral_zone * g.attitude_integral_zone:
            step = g.ki_attitude * self.period_s
            bound = g.max_integral_angular_accel
            ix = min(max(ix - step * erx, -bound), bound)
            iy = min(max(iy - step * ery, -bound), bound)
            bound = g.max_integral_angular_accel_yaw
            iz = min(max(iz - g.ki_attitude_yaw * self.period_s * erz, -bound), bound)
            self.integral_angular_accel = (ix, iy, iz)
        alx += ix
        aly += iy
        alz += iz
        j = self._inertia
        jwx = j[0][0] * wx + j[0][1] * wy + j[0][2] * wz
        jwy = j[1][0] * wx + j[1][1] * wy + j[1][2] * wz
        jwz = j[2][0] * wx + j[2][1] * wy + j[2][2] * wz
        tx = j[0][0] * alx + j[0][1] * aly + j[0][2] * alz + (wy * jwz - wz * jwy)
        ty = j[1][0] * alx + j[1][1] * aly + j[1][2] * alz + (wz * jwx - wx * jwz)
        tz = j[2][0] * alx + j[2][1] * aly + j[2][2] * alz + (wx * jwy - wy * jwx)

        # --- 5. mixing ---
        thrusts, kept, s_rp, s_yaw = self.mixer.mix_flat(collective, tx, ty, tz)
        ctrl = [
            min(max(f / k, lo), hi)
            for f, k, (lo, hi) in zip(thrusts, self._per_ctrl, self._ctrl_range, strict=True)
        ]
        return (
            ctrl,
            thrusts,
            kept,
            s_rp,
            s_yaw,
            (ax, ay, az),
            (fx, fy, fz),
            collective,
            (tx, ty, tz),
            (erx, ery, erz),
            ((b1x, b2x, b3x), (b1y, b2y, b3y), (b1z, b2z, b3z)),
        )
