"""Disturbances and vehicle faults of a flight: wind, sensor noise, motor faults, payload.

Pure numpy: the models here only produce numbers; :mod:`apfsa_mj.sim` applies them to
MuJoCo (the faults in :mod:`apfsa_mj.sim.vehicle`, the wind force in
:mod:`apfsa_mj.sim.simulation`) and the flight loop (:mod:`apfsa_mj.flight.loop`) feeds
the noisy state to the guidance and the controller. Units are SI: m, s, m/s, rad, N, kg.

Wind
    The air moves with velocity ``w(t) = w_mean + g(t)`` in the world frame. Each
    component of the gust ``g`` is a first-order Gauss-Markov process (the first-order
    form of the Dryden spectrum, with correlation time ``tau = L / V``),

    ``g[k+1] = a g[k] + sigma sqrt(1 - a^2) n[k]``, ``a = exp(-dt / tau)``,
    ``n[k] ~ N(0, 1)``,

    stationary with standard deviation ``sigma = gust`` horizontally and
    ``vertical_ratio * gust`` vertically (Dryden at low altitude: about half), and drawn
    from that stationary distribution at ``t = 0``. The UAV feels the drag of the air
    moving past it, ``F = 0.5 rho CdA |v_rel| v_rel`` with ``v_rel = w - v_uav``, applied
    at its centre of mass. The default ``CdA = 0.05 m^2`` (drag coefficient times frontal
    area of a 1.3 kg quadrotor, about 1.0 x 0.05 m^2) and ``rho = 1.225 kg/m^3`` give
    0.0306 N per (m/s)^2: 0.28 N in a 3 m/s wind (2 % of the 13 N weight), 1.1 N at
    6 m/s, 2.5 N in a 9 m/s gust. The drag is applied only while a wind is configured
    (``mean != 0`` or ``gust > 0``); the nominal vehicle has no aerodynamic drag.
Dryden turbulence
    Instead of the Gauss-Markov gusts, the gust ``g`` may be Dryden turbulence
    (:class:`DrydenConfig`, :class:`DrydenGusts`): the continuous low-altitude model of
    MIL-F-8785C (also in MIL-HDBK-1797), with the spectra

    ``Phi_u(W) = sigma_u^2 (2 L_u / pi) / (1 + (L_u W)^2)``,
    ``Phi_v(W) = sigma_v^2 (L_v / pi) (1 + 3 (L_v W)^2) / (1 + (L_v W)^2)^2``
    (``Phi_w`` likewise with ``L_w``, ``sigma_w``)

    over the spatial frequency ``W`` [rad/m], turned into time by the airspeed ``V``
    (Taylor's frozen turbulence, ``w = W V``). Below 1000 ft (304.8 m) the scale lengths
    and intensities follow the altitude ``h`` (in feet in the formulas, clamped to
    10..1000 ft): ``L_w = h``, ``L_u = L_v = h / (0.177 + 0.000823 h)^1.2``,
    ``sigma_w = 0.1 W20``, ``sigma_u = sigma_v = sigma_w / (0.177 + 0.000823 h)^0.4``,
    with ``W20`` the wind speed at 20 ft: 15 kt for light, 30 kt for moderate and 45 kt
    for severe turbulence. ``u`` is along the mean wind (world ``x`` without one), ``v``
    horizontal across it, ``w`` vertical. Each component is sampled exactly at the
    control period: ``u`` is the first-order process with ``tau = L_u / V``; ``v`` and
    ``w`` are the state-space form of the second-order filter
    ``sigma sqrt(L / (pi V)) (1 + sqrt(3) (L / V) s) / (1 + (L / V) s)^2``, stepped with
    its exact transition matrix and process noise, so the samples have the spectra's
    autocorrelations ``R_u(t) = sigma_u^2 exp(-t / T_u)`` and
    ``R_v(t) = sigma_v^2 exp(-t / T_v) (1 - t / (2 T_v))`` (``T = L / V``).
Linear drag
    Besides the wind's quadratic drag, the vehicle may feel a force proportional to its
    velocity relative to the air, ``F = c (w - v_uav)`` (rotor drag and body drag at low
    speed; ``c`` [N s/m], ``linear_drag``). It acts whenever ``c > 0``, wind or not.
Motor lag
    Each rotor's thrust follows its command through a first-order lag with time constant
    ``motor_lag`` [s] (MuJoCo actuator dynamics, :func:`apfsa_mj.sim.vehicle.with_motor_lag`);
    the controller does not know it. :data:`X2_MOTOR_LAG_S` is the value used when one is
    asked for without a number.
Sensor noise
    The guidance and the controller see the true state plus zero-mean Gaussian noise:
    position [m], velocity [m/s], body rates [rad/s] added per component, and the
    attitude turned by a random rotation vector with the given standard deviation per
    axis [rad]. With ``correlation_time = 0`` the noise is white (independent every
    control step); with ``correlation_time > 0`` it is a first-order Gauss-Markov
    process with the same standard deviation (a slowly wandering bias, as a GNSS
    position error is).
Motor faults
    Motor ``i`` produces ``thrust_scale`` times the thrust (and reaction torque) it is
    commanded; the controller does not know and commands as usual.
Payload mass error
    The vehicle's mass and inertia are ``1 + payload_mass_error`` times what the
    controller believes (``0.2``: an unmodelled payload of 20 % of the mass).

Everything defaults to today's vehicle: no motor lag, no linear drag, Gauss-Markov gusts
(none unless asked); the new settings appear in :meth:`Disturbances.to_dict` only when
set, so the scene files (and the hashes of runs) of earlier work stay as they were.

Everything random comes from one :class:`numpy.random.SeedSequence` of the run's seed,
split into independent streams for the wind and for the noise, so a seeded run is
reproducible and turning the noise on or off does not change the wind.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from apfsa_mj.config import require
from apfsa_mj.scene.vector import Vec3
from controllers.vehicle import (
    FLAT_STATE_SIZE,
    STATE_BODY_RATES,
    STATE_POSITION,
    STATE_QUATERNION,
    STATE_VELOCITY,
)

__all__ = [
    "DRYDEN_INTENSITIES",
    "X2_MOTOR_LAG_S",
    "DisturbanceGenerator",
    "Disturbances",
    "DrydenConfig",
    "DrydenGusts",
    "MotorFault",
    "SensorNoiseConfig",
    "WindConfig",
]

X2_MOTOR_LAG_S = 0.05
"""A typical first-order thrust time constant [s] of the motors of a 1.3 kg, 13 N per
rotor quadrotor of the Skydio X2 class (about 9-inch propellers). MuJoCo Menagerie's X2
model has no motor dynamics and Skydio publishes none; published identifications of
brushless motors with propellers of this size give about 20 to 80 ms, the range the
robustness sweep covers, and 50 ms is its middle. Used when a motor lag is asked for
without a value (``--motor-lag``)."""

_KNOT = 1852.0 / 3600.0  # m/s
_FOOT = 0.3048  # m

DRYDEN_INTENSITIES: dict[str, float] = {
    "light": 15.0 * _KNOT,
    "moderate": 30.0 * _KNOT,
    "severe": 45.0 * _KNOT,
}
"""The wind speed at 20 ft, ``W20`` [m/s], of MIL-F-8785C's low-altitude turbulence
intensities (15, 30 and 45 knots)."""

# Indices of the flat state's elements (the slices of controllers.vehicle), for the
# element-wise additions of DisturbanceGenerator.measure.
_STATE_INDEX = range(FLAT_STATE_SIZE)
_PX, _PY, _PZ = _STATE_INDEX[STATE_POSITION]
_QW, _QX, _QY, _QZ = _STATE_INDEX[STATE_QUATERNION]
_VX, _VY, _VZ = _STATE_INDEX[STATE_VELOCITY]
_WX, _WY, _WZ = _STATE_INDEX[STATE_BODY_RATES]

def _finite(value: float) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(
        value
    )


@dataclass(frozen=True)
class DrydenConfig:
    """Dryden turbulence of MIL-F-8785C at low altitude (see the module docstring).

    Attributes:
        w20: Wind speed at 20 ft ``W20`` [m/s], > 0: 7.72 (light), 15.43 (moderate),
            23.15 (severe; :data:`DRYDEN_INTENSITIES`).
        altitude: Altitude ``h`` [m] of the scale lengths and intensities, > 0 (used
            clamped to 10..1000 ft, 3.048..304.8 m).
        airspeed: Airspeed ``V`` [m/s] that turns the spatial spectra into time, > 0
            (the cruise speed of the flight).
    """

    w20: float = DRYDEN_INTENSITIES["moderate"]
    altitude: float = 5.0
    airspeed: float = 3.0

    def __post_init__(self) -> None:
        require(_finite(self.w20) and self.w20 > 0.0, f"wind.dryden.w20: {self.w20} must be > 0")
        require(
            _finite(self.altitude) and self.altitude > 0.0,
            f"wind.dryden.altitude: {self.altitude} must be > 0",
        )
        require(
            _finite(self.airspeed) and self.airspeed > 0.0,
            f"wind.dryden.airspeed: {self.airspeed} must be > 0",
        )

    @classmethod
    def of(cls, intensity: str, altitude: float = 5.0, airspeed: float = 3.0) -> DrydenConfig:
        """The turbulence of a named intensity (``light``, ``moderate``, ``severe``).

        Raises:
            ConfigError: For another name.
        """
        require(
            intensity in DRYDEN_INTENSITIES,
            f"Dryden intensity {intensity!r} must be one of {', '.join(DRYDEN_INTENSITIES)}",
        )
        return cls(w20=DRYDEN_INTENSITIES[intensity], altitude=altitude, airspeed=airspeed)

    @property
    def intensity(self) -> str:
        """The intensity's name when ``w20`` is one of them, else ``W20 = x m/s``."""
        for name, value in DRYDEN_INTENSITIES.items():
            if abs(self.w20 - value) < 1e-9:
                return name
        return f"W20 = {self.w20:g} m/s"

    @property
    def _h_ft(self) -> float:
        return min(max(self.altitude / _FOOT, 10.0), 1000.0)

    @property
    def scale_lengths(self) -> tuple[float, float, float]:
        """``(L_u, L_v, L_w)`` [m]."""
        h = self._h_ft
        horizontal = h / (0.177 + 0.000823 * h) ** 1.2
        return horizontal * _FOOT, horizontal * _FOOT, h * _FOOT

    @property
    def sigmas(self) -> tuple[float, float, float]:
        """``(sigma_u, sigma_v, sigma_w)`` [m/s]."""
        h = self._h_ft
        sigma_w = 0.1 * self.w20
        horizontal = sigma_w / (0.177 + 0.000823 * h) ** 0.4
        return horizontal, horizontal, sigma_w

    @property
    def time_constants(self) -> tuple[float, float, float]:
        """``(T_u, T_v, T_w) = L / V`` [s]."""
        lu, lv, lw = self.scale_lengths
        return lu / self.airspeed, lv / self.airspeed, lw / self.airspeed

    def to_dict(self) -> dict[str, Any]:
        """The ``"dryden"`` object of the scene format."""
        return {"w20": self.w20, "altitude": self.altitude, "airspeed": self.airspeed}


@dataclass(frozen=True)
class WindConfig:
    """Mean wind plus gusts (Gauss-Markov, or Dryden), felt as drag (module docstring).

    Attributes:
        mean: Mean air velocity in the world frame [m/s].
        gust: Standard deviation of each horizontal Gauss-Markov gust component [m/s],
            >= 0 (0 with ``dryden``).
        correlation_time: Correlation time ``tau`` of the gusts [s], > 0.
        vertical_ratio: Vertical gust standard deviation over ``gust``, >= 0.
        drag_area: Drag coefficient times reference area ``CdA`` [m^2], > 0.
        air_density: Air density ``rho`` [kg/m^3], > 0.
        dryden: Dryden turbulence as the gusts instead (None: Gauss-Markov).
    """

    mean: Vec3 = (0.0, 0.0, 0.0)
    gust: float = 0.0
    correlation_time: float = 2.0
    vertical_ratio: float = 0.5
    drag_area: float = 0.05
    air_density: float = 1.225
    dryden: DrydenConfig | None = None

    def __post_init__(self) -> None:
        require(
            len(self.mean) == 3 and all(_finite(v) for v in self.mean),
            f"wind.mean: {list(self.mean)!r} must be 3 finite numbers",
        )
        object.__setattr__(self, "mean", tuple(float(v) for v in self.mean))
        require(_finite(self.gust) and self.gust >= 0.0, f"wind.gust: {self.gust} must be >= 0")
        require(
            _finite(self.correlation_time) and self.correlation_time > 0.0,
            f"wind.correlation_time: {self.correlation_time} must be > 0",
        )
        require(
            _finite(self.vertical_ratio) and self.vertical_ratio >= 0.0,
            f"wind.vertical_ratio: {self.vertical_ratio} must be >= 0",
        )
        require(
            _finite(self.drag_area) and self.drag_area > 0.0,
            f"wind.drag_area: {self.drag_area} must be > 0",
        )
        require(
            _finite(self.air_density) and self.air_density > 0.0,
            f"wind.air_density: {self.air_density} must be > 0",
        )
        require(
            self.dryden is None or self.gust == 0.0,
            "wind.dryden: the gusts are either Gauss-Markov (gust > 0) or Dryden, not both",
        )

    @property
    def active(self) -> bool:
        """Whether any wind blows (a mean or gusts)."""
        return self.gust > 0.0 or self.dryden is not None or any(v != 0.0 for v in self.mean)

    @property
    def drag_constant(self) -> float:
        """``0.5 rho CdA`` [N / (m/s)^2]: the drag is this times ``|v_rel|^2``."""
        return 0.5 * self.air_density * self.drag_area

    @property
    def mean_speed(self) -> float:
        """``|w_mean|`` [m/s]."""
        return math.hypot(*self.mean)


@dataclass(frozen=True)
class SensorNoiseConfig:
    """Noise on the state the guidance and the controller see (standard deviations).

    Attributes:
        position: Position noise per axis [m], >= 0.
        velocity: Velocity noise per axis [m/s], >= 0.
        attitude: Attitude noise, a rotation vector per axis [rad], >= 0.
        rate: Body-rate noise per axis [rad/s], >= 0.
        correlation_time: 0 for white noise, else the correlation time of a
            Gauss-Markov noise with the same standard deviation [s], >= 0.
    """

    position: float = 0.0
    velocity: float = 0.0
    attitude: float = 0.0
    rate: float = 0.0
    correlation_time: float = 0.0

    def __post_init__(self) -> None:
        for name in ("position", "velocity", "attitude", "rate", "correlation_time"):
            value = getattr(self, name)
            require(_finite(value) and value >= 0.0, f"noise.{name}: {value} must be >= 0")

    @property
    def active(self) -> bool:
        """Whether any noise is added."""
        return any(v > 0.0 for v in (self.position, self.velocity, self.attitude, self.rate))


@dataclass(frozen=True)
class MotorFault:
    """A weakened motor.

    Attributes:
        motor: Motor index in the model's order (0 front-left, 1 front-right, 2 rear-left,
            3 rear-right).
        thrust_scale: Fraction of the commanded thrust it produces, in ``[0, 1]``
            (0.7: a motor at 70 %).
    """

    motor: int
    thrust_scale: float

    def __post_init__(self) -> None:
        require(
            isinstance(self.motor, int) and not isinstance(self.motor, bool) and self.motor >= 0,
            f"motor_faults.motor: {self.motor!r} must be an integer >= 0",
        )
        require(
            _finite(self.thrust_scale) and 0.0 <= self.thrust_scale <= 1.0,
            f"motor_faults.thrust_scale: {self.thrust_scale} must be in [0, 1]",
        )


@dataclass(frozen=True)
class Disturbances:
    """Everything that makes a flight harder than the nominal one.

    Attributes:
        wind: Wind and gusts.
        noise: Sensor noise on the state the guidance and the controller see.
        motor_faults: Weakened motors (at most one entry per motor).
        payload_mass_error: Fractional error of the mass (and inertia) the controller
            believes, > -1: the true mass is ``(1 + e)`` times the nominal one.
        motor_lag: Time constant of every rotor's first-order thrust lag [s], >= 0
            (0: the thrust follows the command at once, today's vehicle).
        linear_drag: Coefficient ``c`` of the drag force ``c (w - v)`` [N s/m], >= 0.
    """

    wind: WindConfig = field(default_factory=WindConfig)
    noise: SensorNoiseConfig = field(default_factory=SensorNoiseConfig)
    motor_faults: tuple[MotorFault, ...] = ()
    payload_mass_error: float = 0.0
    motor_lag: float = 0.0
    linear_drag: float = 0.0

    def __post_init__(self) -> None:
        object.__setattr__(self, "motor_faults", tuple(self.motor_faults))
        motors = [f.motor for f in self.motor_faults]
        twice = [m for m in motors if motors.count(m) > 1]
        require(not twice, f"motor_faults: motor {twice[0] if twice else ''} appears twice")
        require(
            _finite(self.payload_mass_error) and self.payload_mass_error > -1.0,
            f"payload: {self.payload_mass_error} must be > -1 (the mass stays positive)",
        )
        require(
            _finite(self.motor_lag) and 0.0 <= self.motor_lag <= 10.0,
            f"motor_lag: {self.motor_lag} must be in [0, 10] s",
        )
        require(
            _finite(self.linear_drag) and 0.0 <= self.linear_drag <= 1000.0,
            f"linear_drag: {self.linear_drag} must be in [0, 1000] N s/m",
        )

    @classmethod
    def none(cls) -> Disturbances:
        """No wind, no noise, no faults: the nominal flight."""
        return cls()

    @property
    def active(self) -> bool:
        """Whether anything differs from the nominal flight."""
        return (
            self.wind.active
            or self.noise.active
            or any(f.thrust_scale != 1.0 for f in self.motor_faults)
            or self.payload_mass_error != 0.0
            or self.motor_lag > 0.0
            or self.linear_drag > 0.0
        )

    @property
    def faults_active(self) -> bool:
        """Whether the vehicle itself differs from the nominal one (motors, mass)."""
        return self.payload_mass_error != 0.0 or any(
            f.thrust_scale != 1.0 for f in self.motor_faults
        )

    def thrust_scales(self, motors: int) -> list[float]:
        """Thrust scale of each of ``motors`` motors (1.0 where there is no fault)."""
        scales = [1.0] * motors
        for fault in self.motor_faults:
            scales[fault.motor] = fault.thrust_scale
        return scales

    def to_dict(self) -> dict[str, Any]:
        """The ``"disturbances"`` section of the scene format."""
        w, n = self.wind, self.noise
        wind: dict[str, Any] = {
            "mean": list(w.mean),
            "gust": w.gust,
            "correlation_time": w.correlation_time,
            "vertical_ratio": w.vertical_ratio,
            "drag_area": w.drag_area,
            "air_density": w.air_density,
        }
        if w.dryden is not None:  # new settings appear only when set (module docstring)
            wind["dryden"] = w.dryden.to_dict()
        out: dict[str, Any] = {
            "wind": wind,
            "noise": {
                "position": n.position,
                "velocity": n.velocity,
                "attitude": n.attitude,
                "rate": n.rate,
                "correlation_time": n.correlation_time,
            },
            "motor_faults": [
                {"motor": f.motor, "thrust_scale": f.thrust_scale} for f in self.motor_faults
            ],
            "payload": self.payload_mass_error,
        }
        if self.motor_lag > 0.0:
            out["motor_lag"] = self.motor_lag
        if self.linear_drag > 0.0:
            out["linear_drag"] = self.linear_drag
        return out

    def describe(self) -> str:
        """A short human-readable summary, e.g. ``wind 3.0 m/s + gusts 3.0 m/s``."""
        parts = []
        if self.wind.active:
            text = f"wind {self.wind.mean_speed:g} m/s"
            if self.wind.gust > 0:
                text += f" + gusts {self.wind.gust:g} m/s"
            dryden = self.wind.dryden
            if dryden is not None:
                turbulence = f"Dryden {dryden.intensity} turbulence"
                text = f"{text} + {turbulence}" if self.wind.mean_speed > 0 else turbulence
            parts.append(text)
        n = self.noise
        for label, value, unit in (
            ("position", n.position, "m"),
            ("velocity", n.velocity, "m/s"),
            ("attitude", n.attitude, "rad"),
            ("rate", n.rate, "rad/s"),
        ):
            if value > 0:
                parts.append(f"{label} noise {value:g} {unit}")
        parts += [
            f"motor {f.motor} at {100 * f.thrust_scale:g} %"
            for f in self.motor_faults
            if f.thrust_scale != 1.0
        ]
        if self.payload_mass_error:
            parts.append(f"payload {100 * self.payload_mass_error:+g} % mass")
        if self.motor_lag > 0.0:
            parts.append(f"motor lag {1000 * self.motor_lag:g} ms")
        if self.linear_drag > 0.0:
            parts.append(f"linear drag {self.linear_drag:g} N s/m")
        return ", ".join(parts) if parts else "none"


def _gauss_markov(dt: float, tau: float) -> tuple[float, float]:
    """``(a, sqrt(1 - a^2))`` of a first-order Gauss-Markov step of ``dt`` [s]."""
    a = math.exp(-dt / tau)
    return a, math.sqrt(max(1.0 - a * a, 0.0))


_SQRT3 = math.sqrt(3.0)


def _second_order(dt: float, tau: float) -> tuple[float, float, float, float, float, float]:
    """The exact step of the Dryden ``v``/``w`` filter of time constant ``tau`` [s].

    The filter ``(1 + sqrt(3) tau s) / (1 + tau s)^2`` in state-space form, with states
    ``x1`` (after the first lag) and ``x2`` (after the second) scaled for a unit
    stationary output variance, has the stationary covariance
    ``P = [[1/2, 1/4], [1/4, 1/4]]`` and output ``y = sqrt(3) x1 + (1 - sqrt(3)) x2``.
    One step of ``dt`` is ``x <- Phi x + L n`` with ``Phi = e^(-dt/tau) [[1, 0],
    [dt/tau, 1]]`` and ``L`` the Cholesky factor of ``P - Phi P Phi^T``.

    Returns:
        ``(phi11, phi21, phi22, l11, l21, l22)``.
    """
    e = math.exp(-dt / tau)
    f11, f21, f22 = e, e * dt / tau, e
    p11, p12, p22 = 0.5, 0.25, 0.25
    # Phi P Phi^T with Phi lower triangular.
    m11 = f11 * f11 * p11
    m21 = f21 * f11 * p11 + f22 * f11 * p12
    m22 = f21 * f21 * p11 + 2.0 * f21 * f22 * p12 + f22 * f22 * p22
    q11, q21, q22 = p11 - m11, p12 - m21, p22 - m22
    l11 = math.sqrt(max(q11, 0.0))
    l21 = q21 / l11 if l11 > 0.0 else 0.0
    l22 = math.sqrt(max(q22 - l21 * l21, 0.0))
    return f11, f21, f22, l11, l21, l22


class DrydenGusts:
    """Dryden turbulence (:class:`DrydenConfig`) sampled every ``dt`` seconds.

    The process starts from its stationary distribution; :attr:`gust` is the gust now
    (world frame) and :meth:`step` advances it by ``dt``.

    Args:
        config: The turbulence.
        dt: Sampling period [s], > 0.
        heading: Unit horizontal direction ``(x, y)`` of the ``u`` component.
        normals: Returns five independent standard normal numbers per call.
    """

    def __init__(
        self,
        config: DrydenConfig,
        dt: float,
        heading: tuple[float, float],
        normals: Callable[[], list[float]],
    ) -> None:
        require(dt > 0.0, f"dt: {dt} must be > 0")
        self.config = config
        self.dt = dt
        self._normals = normals
        self._hx, self._hy = heading
        tu, tv, tw = config.time_constants
        self._su, self._sv, self._sw = config.sigmas
        self._a_u, self._b_u = _gauss_markov(dt, tu)
        self._fv = _second_order(dt, tv)
        self._fw = _second_order(dt, tw)
        n = normals()
        self._u = n[0]
        # Stationary start: the Cholesky factor of [[1/2, 1/4], [1/4, 1/4]] is
        # [[1/sqrt2, 0], [1/(2 sqrt2), 1/(2 sqrt2)]].
        r = 1.0 / math.sqrt(2.0)
        self._v = [r * n[1], 0.5 * r * (n[1] + n[2])]
        self._w = [r * n[3], 0.5 * r * (n[3] + n[4])]
        self.gust = self._world()

    def components(self) -> tuple[float, float, float]:
        """``(u, v, w)`` now [m/s]: along the heading, across it, vertical."""
        return self._components_of(self._u, self._v, self._w)

    def _components_of(
        self, u: float, v: list[float], w: list[float]
    ) -> tuple[float, float, float]:
        """The gust's ``(u, v, w)`` [m/s] of the filters' states ``u``, ``v``, ``w``."""
        return (
            self._su * u,
            self._sv * (_SQRT3 * v[0] + (1.0 - _SQRT3) * v[1]),
            self._sw * (_SQRT3 * w[0] + (1.0 - _SQRT3) * w[1]),
        )

    def _world(self) -> list[float]:
        return self._world_of(self._u, self._v, self._w)

    def _world_of(self, u: float, v: list[float], w: list[float]) -> list[float]:
        """The gust in the world frame [m/s] of the filters' states."""
        cu, cv, cw = self._components_of(u, v, w)
        hx, hy = self._hx, self._hy
        return [cu * hx - cv * hy, cu * hy + cv * hx, cw]

    def step(self) -> list[float]:
        """Advance by ``dt``; return the new gust (world frame) [m/s]."""
        self._u, self._v, self._w = self._advanced(self._u, self._v, self._w, self._normals())
        self.gust = self._world()
        return self.gust

    def _advanced(
        self, u: float, v: list[float], w: list[float], n: list[float]
    ) -> tuple[float, list[float], list[float]]:
        """The filters' states ``(u, v, w)`` one ``dt`` on, driven by the normals ``n``."""
        u = self._a_u * u + self._b_u * n[0]
        out = []
        for (x1, x2), (f11, f21, f22, l11, l21, l22), k in ((v, self._fv, 1), (w, self._fw, 3)):
            out.append([f11 * x1 + l11 * n[k], f21 * x1 + f22 * x2 + l21 * n[k] + l22 * n[k + 1]])
        return u, out[0], out[1]

    def gusts_ahead(self, normals: list[list[float]]) -> list[list[float]]:
        """The gusts after each of ``len(normals)`` steps driven by ``normals``.

        Nothing is stepped: these are what :meth:`step` would return, bit for bit.
        """
        u, v, w = self._u, self._v, self._w
        gusts = []
        for n in normals:
            u, v, w = self._advanced(u, v, w, n)
            gusts.append(self._world_of(u, v, w))
        return gusts


class DisturbanceGenerator:
    """The seeded random processes of one flight, advanced once per control step.

    Args:
        disturbances: What to generate.
        seed: The run's seed; the wind and the noise use independent streams of it.
        dt: Control period [s]: :meth:`wind_force` and :meth:`measure` are each meant
            to be called once per control step.
        block: Normal variates drawn at a time (a speed knob; it does not change the
            numbers drawn).
    """

    def __init__(
        self, disturbances: Disturbances, seed: int, dt: float, block: int = 1024
    ) -> None:
        require(dt > 0.0, f"dt: {dt} must be > 0")
        require(block >= 1, f"block: {block} must be >= 1")
        self.disturbances = disturbances
        self.dt = dt
        self._block = block
        wind_seq, noise_seq = np.random.SeedSequence(seed).spawn(2)
        self._wind_rng = np.random.default_rng(wind_seq)
        self._noise_rng = np.random.default_rng(noise_seq)
        self._wind_buf: list[list[float]] = []
        self._noise_buf: list[list[float]] = []

        w = disturbances.wind
        self._linear = disturbances.linear_drag
        self.wind_active = w.active or self._linear > 0.0
        self._mean = list(w.mean)
        # The quadratic drag acts only while a wind is configured (module docstring).
        self._k_drag = w.drag_constant if w.active else 0.0
        self._sigma_w = [w.gust, w.gust, w.gust * w.vertical_ratio]
        self._a_w, self._b_w = _gauss_markov(dt, w.correlation_time)
        self._gust_on = w.gust > 0.0
        self._gust = (
            [s * g for s, g in zip(self._sigma_w, self._wind_normals(), strict=True)]
            if self._gust_on
            else [0.0, 0.0, 0.0]
        )
        self.dryden: DrydenGusts | None = None
        if w.dryden is not None:
            mx, my = w.mean[0], w.mean[1]
            norm = math.hypot(mx, my)
            heading = (mx / norm, my / norm) if norm > 0.0 else (1.0, 0.0)
            self._dryden_buf: list[list[float]] = []
            self.dryden = DrydenGusts(w.dryden, dt, heading, self._dryden_normals)
            self._gust = self.dryden.gust

        n = disturbances.noise
        self.noise_active = n.active
        self._sigma_n = [n.position] * 3 + [n.velocity] * 3 + [n.attitude] * 3 + [n.rate] * 3
        self._white = n.correlation_time == 0.0
        if self._white:
            self._a_n, self._b_n = 0.0, 1.0
        else:
            self._a_n, self._b_n = _gauss_markov(dt, n.correlation_time)
        self._noise = (
            [s * g for s, g in zip(self._sigma_n, self._noise_normals(), strict=True)]
            if self.noise_active and not self._white
            else [0.0] * 12
        )
        self.wind_force_max = 0.0
        self.wind_speed_sum = 0.0
        self.wind_samples = 0
        self.position_error_sq_sum = 0.0
        self.measurements = 0

    # ------------------------------------------------------------------ random numbers
    def _wind_normals(self) -> list[float]:
        if not self._wind_buf:
            self._wind_buf = self._wind_rng.standard_normal((self._block, 3)).tolist()
            self._wind_buf.reverse()
        return self._wind_buf.pop()

    def _dryden_normals(self) -> list[float]:
        if not self._dryden_buf:
            self._dryden_buf = self._wind_rng.standard_normal((self._block, 5)).tolist()
            self._dryden_buf.reverse()
        return self._dryden_buf.pop()

    def _noise_normals(self) -> list[float]:
        if not self._noise_buf:
            self._noise_buf = self._noise_rng.standard_normal((self._block, 12)).tolist()
            self._noise_buf.reverse()
        return self._noise_buf.pop()

    # ------------------------------------------------------------------ wind
    def wind_constants(self) -> tuple[list[float], float, float]:
        """``(w_mean, 0.5 rho CdA, c)``: the constants of :meth:`wind_force`'s drag law.

        The quadratic coefficient is 0 without a wind, the linear one 0 without linear
        drag.
        """
        return list(self._mean), self._k_drag, self._linear

    def gusts_ahead(self, count: int) -> list[list[float]] | None:
        """The gust each of the next ``count`` :meth:`wind_force` calls will use [m/s].

        Nothing is drawn or advanced: the numbers are those the calls will use, bit for
        bit, read from the normal variates already drawn. None when those do not reach
        (a new block is drawn within the next ``count - 1`` calls).
        """
        gust = list(self._gust)
        if not self._gust_on and self.dryden is None:
            return [gust] * count
        buf = self._wind_buf if self._gust_on else self._dryden_buf
        if len(buf) < count - 1:
            return None
        normals = [buf[-1 - k] for k in range(count - 1)]  # popped from the end
        if not self._gust_on:  # (wind_force's order: the Gauss-Markov gusts first)
            assert self.dryden is not None
            return [gust, *self.dryden.gusts_ahead(normals)]
        gusts = [gust]
        for n in normals:
            gusts.append(self._next_gust(gusts[-1], n))
        return gusts

    def _next_gust(self, g: list[float], n: list[float]) -> list[float]:
        """The Gauss-Markov gust ``dt`` after ``g`` [m/s], driven by the normals ``n``."""
        a, b, s = self._a_w, self._b_w, self._sigma_w
        return [a * g[0] + b * s[0] * n[0], a * g[1] + b * s[1] * n[1],
                a * g[2] + b * s[2] * n[2]]

    def wind_velocity(self) -> list[float]:
        """The air velocity now, ``w_mean + g`` [m/s] (world frame)."""
        return [m + g for m, g in zip(self._mean, self._gust, strict=True)]

    def wind_force(self, velocity: Sequence[float]) -> list[float]:
        """Drag force on the UAV now [N] (world frame), then advance the gusts by ``dt``.

        Args:
            velocity: The UAV's true velocity [m/s] (world frame).

        Returns:
            ``0.5 rho CdA |v_rel| v_rel + c v_rel`` with ``v_rel = w - velocity`` (the
            first term only while a wind is configured, the second with a linear drag
            ``c``); zeros when neither is.
        """
        if not self.wind_active:
            return [0.0, 0.0, 0.0]
        m, g = self._mean, self._gust
        rx = m[0] + g[0] - velocity[0]
        ry = m[1] + g[1] - velocity[1]
        rz = m[2] + g[2] - velocity[2]
        speed = math.sqrt(rx * rx + ry * ry + rz * rz)
        k = self._k_drag * speed
        if self._linear > 0.0:
            k += self._linear
        force = [k * rx, k * ry, k * rz]
        magnitude = k * speed
        if magnitude > self.wind_force_max or not math.isfinite(magnitude):
            self.wind_force_max = magnitude
        wx, wy, wz = m[0] + g[0], m[1] + g[1], m[2] + g[2]
        self.wind_speed_sum += math.sqrt(wx * wx + wy * wy + wz * wz)
        self.wind_samples += 1
        if self._gust_on:
            self._gust = self._next_gust(g, self._wind_normals())
        elif self.dryden is not None:
            self._gust = self.dryden.step()
        return force

    # ------------------------------------------------------------------ noise
    def measure(self, state: list[float]) -> list[float]:
        """The state the guidance and the controller see, then advance the noise by ``dt``.

        Args:
            state: True flat state, 13 floats in the layout of :mod:`controllers.vehicle`
                (``STATE_POSITION``, ``STATE_QUATERNION`` ``(w, x, y, z)``,
                ``STATE_VELOCITY``, ``STATE_BODY_RATES``), as
                :meth:`Simulation.state_flat` returns it.

        Returns:
            A new list in the same layout with the noise added (the quaternion turned
            by the attitude noise and kept of unit length); ``state`` itself when no
            noise is configured.
        """
        if not self.noise_active:
            return state
        buffered = self._noise_buf
        n = buffered.pop() if buffered else self._noise_normals()
        s = self._sigma_n
        e = self._next_error(self._noise, n)
        if not self._white:
            self._noise = e
        self.position_error_sq_sum += e[0] * e[0] + e[1] * e[1] + e[2] * e[2]
        self.measurements += 1
        out = state.copy()
        out[_PX] += e[0]
        out[_PY] += e[1]
        out[_PZ] += e[2]
        out[_VX] += e[3]
        out[_VY] += e[4]
        out[_VZ] += e[5]
        out[_WX] += e[9]
        out[_WY] += e[10]
        out[_WZ] += e[11]
        if s[6] > 0.0:
            # q_seen = q (x) exp(theta / 2), theta the body-frame rotation-vector error.
            hx, hy, hz = 0.5 * e[6], 0.5 * e[7], 0.5 * e[8]
            half = math.sqrt(hx * hx + hy * hy + hz * hz)
            c = math.cos(half)
            k = math.sin(half) / half if half > 1e-12 else 1.0
            dw, dx, dy, dz = c, k * hx, k * hy, k * hz
            w, x, y, z = state[_QW], state[_QX], state[_QY], state[_QZ]
            out[_QW] = w * dw - x * dx - y * dy - z * dz
            out[_QX] = w * dx + x * dw + y * dz - z * dy
            out[_QY] = w * dy - x * dz + y * dw + z * dx
            out[_QZ] = w * dz + x * dy - y * dx + z * dw
        return out

    def noise_ahead(self, count: int) -> list[list[float]] | None:
        """The errors the next ``count`` :meth:`measure` calls will add; nothing is drawn.

        12 numbers each (position, velocity, attitude, rates), bit for bit those the
        calls use. None when the normal variates drawn so far do not reach (a new block
        would be drawn within the next ``count`` calls). Without noise, zeros.
        """
        if not self.noise_active:
            return [[0.0] * 12 for _ in range(count)]
        buf = self._noise_buf
        if len(buf) < count:
            return None
        errors: list[list[float]] = []
        e = self._noise
        for k in range(count):
            e = self._next_error(e, buf[-1 - k])  # the normals are popped from the end
            errors.append(e)
        return errors

    def _next_error(self, e: list[float], n: list[float]) -> list[float]:
        """The sensor error after ``e`` driven by the normals ``n`` (white: ``sigma n``)."""
        s = self._sigma_n
        if self._white:
            return [s[i] * n[i] for i in range(12)]
        a, b = self._a_n, self._b_n
        return [a * e[i] + b * s[i] * n[i] for i in range(12)]

    @property
    def attitude_noise(self) -> bool:
        """Whether the attitude is disturbed (its error turns the measured quaternion)."""
        return self._sigma_n[6] > 0.0

    def stats(self) -> dict[str, float | None]:
        """What the disturbances did so far (None for what is not configured).

        Returns:
            ``wind_force_max_n``: the largest drag force [N]; ``wind_speed_mean_mps``:
            the mean air speed ``|w|`` [m/s]; ``position_error_rms_m``: the RMS of the
            position error the guidance and the controller saw [m].
        """
        wind = self.wind_samples
        seen = self.measurements
        return {
            "wind_force_max_n": self.wind_force_max if wind else None,
            "wind_speed_mean_mps": self.wind_speed_sum / wind if wind else None,
            "position_error_rms_m": math.sqrt(self.position_error_sq_sum / seen) if seen else None,
        }
