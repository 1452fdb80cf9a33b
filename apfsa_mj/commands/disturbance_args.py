"""Command-line flags for disturbances and vehicle faults (shared by ``fly`` and others).

Every flag replaces one part of the scene's ``"disturbances"`` section and leaves the
others as the scene file has them:

=====================  ===================================================================
``--wind W|WX,WY,WZ``  mean wind [m/s]: a speed along +x, or a world-frame vector
``--gust G``           gust intensity (standard deviation, horizontal) [m/s]
``--gust-time S``      gust correlation time [s]
``--noise-pos M``      position noise of the state the guidance and the PD see [m]
``--noise-vel V``      velocity noise [m/s]
``--noise-att A``      attitude noise [rad]
``--noise-rate R``     body-rate noise [rad/s]
``--motor-fault I:S``  motor ``I`` gives ``S`` (in [0, 1]) of its thrust (repeatable)
``--payload F``        mass (and inertia) error as a fraction, e.g. 0.2 for +20 %
``--motor-lag [S]``    first-order thrust lag of every motor [s] (alone: 0.05, the X2
                       class's typical value)
``--linear-drag C``    drag force ``C (w - v)`` [N s/m], wind or not
``--turbulence I``     Dryden turbulence as the gusts: ``light``, ``moderate``,
                       ``severe`` or ``W20`` [m/s]; ``none`` for Gauss-Markov again
=====================  ===================================================================
"""

from __future__ import annotations

import argparse
import dataclasses
import math
from typing import Any

from apfsa_mj.commands.common import positive_float
from apfsa_mj.constants import UAV_MOTORS
from apfsa_mj.scene.disturbances import (
    DRYDEN_INTENSITIES,
    X2_MOTOR_LAG_S,
    Disturbances,
    DrydenConfig,
    MotorFault,
)

__all__ = [
    "add_disturbance_arguments",
    "disturbances_from_args",
    "motor_fault",
    "non_negative_float",
    "wind_vector",
]


def _finite(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"{text!r} must be finite")
    return value


def non_negative_float(text: str) -> float:
    """Argparse type: a finite number >= 0."""
    value = _finite(text)
    if value < 0.0:
        raise argparse.ArgumentTypeError(f"{text!r} must be >= 0")
    return value


def wind_vector(text: str) -> tuple[float, float, float]:
    """Argparse type: ``W`` (a speed along +x, >= 0) or ``WX,WY,WZ`` [m/s]."""
    parts = [p.strip() for p in text.split(",")]
    if len(parts) == 1:
        return (non_negative_float(parts[0]), 0.0, 0.0)
    if len(parts) != 3:
        raise argparse.ArgumentTypeError(
            f"{text!r}: expected a speed W or a vector WX,WY,WZ [m/s]"
        )
    x, y, z = (_finite(p) for p in parts)
    return (x, y, z)


def motor_fault(text: str) -> MotorFault:
    """Argparse type: ``INDEX:SCALE``, e.g. ``0:0.7`` (motor 0 at 70 % thrust)."""
    index, sep, scale = text.partition(":")
    if not sep:
        raise argparse.ArgumentTypeError(f"{text!r}: expected INDEX:SCALE, e.g. 0:0.7")
    try:
        motor = int(index)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: motor {index!r} is not an integer") from None
    if not 0 <= motor < len(UAV_MOTORS):
        raise argparse.ArgumentTypeError(
            f"{text!r}: motor {motor} must be 0..{len(UAV_MOTORS) - 1}"
        )
    value = _finite(scale)
    if not 0.0 <= value <= 1.0:
        raise argparse.ArgumentTypeError(f"{text!r}: thrust scale {scale} must be in [0, 1]")
    return MotorFault(motor=motor, thrust_scale=value)


def payload_fraction(text: str) -> float:
    """Argparse type: a mass error fraction > -1."""
    value = _finite(text)
    if value <= -1.0:
        raise argparse.ArgumentTypeError(f"{text!r} must be > -1 (a fraction of the mass)")
    return value


def motor_lag(text: str) -> float:
    """Argparse type: a thrust time constant in [0, 10] s."""
    value = non_negative_float(text)
    if value > 10.0:
        raise argparse.ArgumentTypeError(f"{text!r} must be <= 10 s")
    return value


def linear_drag(text: str) -> float:
    """Argparse type: a drag coefficient in [0, 1000] N s/m."""
    value = non_negative_float(text)
    if value > 1000.0:
        raise argparse.ArgumentTypeError(f"{text!r} must be <= 1000 N s/m")
    return value


def turbulence(text: str) -> float | None:
    """Argparse type: ``light``/``moderate``/``severe``, a ``W20`` [m/s], or ``none``."""
    name = text.strip().lower()
    if name == "none":
        return None
    if name in DRYDEN_INTENSITIES:
        return DRYDEN_INTENSITIES[name]
    try:
        value = float(name)
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"{text!r}: expected {', '.join(DRYDEN_INTENSITIES)}, a wind speed at 20 ft "
            "[m/s] or none"
        ) from None
    if not (math.isfinite(value) and 0.0 < value <= 100.0):
        raise argparse.ArgumentTypeError(f"{text!r} must be a wind speed in (0, 100] m/s")
    return value


def add_disturbance_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the disturbance flags (see the module docstring) to ``parser``."""
    group = parser.add_argument_group(
        "disturbances and faults (each replaces that part of the scene's 'disturbances')"
    )
    group.add_argument("--wind", type=wind_vector, metavar="W|WX,WY,WZ",
                       help="mean wind [m/s]: a speed along +x or a vector")
    group.add_argument("--gust", type=non_negative_float, metavar="M/S",
                       help="gust intensity (standard deviation) [m/s]")
    group.add_argument("--gust-time", type=positive_float, metavar="S",
                       help="gust correlation time [s] (default 2)")
    group.add_argument("--noise-pos", type=non_negative_float, metavar="M",
                       help="position noise (standard deviation) [m]")
    group.add_argument("--noise-vel", type=non_negative_float, metavar="M/S",
                       help="velocity noise [m/s]")
    group.add_argument("--noise-att", type=non_negative_float, metavar="RAD",
                       help="attitude noise [rad]")
    group.add_argument("--noise-rate", type=non_negative_float, metavar="RAD/S",
                       help="body-rate noise [rad/s]")
    group.add_argument("--motor-fault", type=motor_fault, action="append", metavar="I:S",
                       help="motor I produces S (0..1) of its commanded thrust (repeatable)")
    group.add_argument("--payload", type=payload_fraction, metavar="F",
                       help="true mass = (1 + F) x the mass the controller knows, e.g. 0.2")
    group.add_argument("--motor-lag", type=motor_lag, nargs="?", const=X2_MOTOR_LAG_S,
                       metavar="S", help="first-order thrust lag of every motor [s], unknown "
                       f"to the controller (alone: {X2_MOTOR_LAG_S:g}, typical of the X2 class)")
    group.add_argument("--linear-drag", type=linear_drag, metavar="C",
                       help="drag force C (w - v) [N s/m] (rotor and body drag), wind or not")
    group.add_argument("--turbulence", type=turbulence, metavar="I", default=False,
                       help="Dryden turbulence (MIL-F-8785C) as the gusts: light, moderate, "
                       "severe or W20 [m/s] (at the mean of the start and goal altitudes, "
                       "airspeed the scene's mean cruise speed); none: Gauss-Markov gusts")


def disturbances_from_args(
    base: Disturbances, args: argparse.Namespace, altitude: float = 5.0, airspeed: float = 3.0
) -> Disturbances:
    """``base`` with the parts given on the command line replaced.

    ``altitude`` [m] and ``airspeed`` [m/s] are those of a ``--turbulence`` given here
    (the flight's: the mean altitude of its start and goal, its mean cruise speed).

    Raises:
        ConfigError: For a combination the models reject (e.g. a motor twice, a zero
            gust correlation time).
    """
    wind, noise = base.wind, base.noise
    wind_changes: dict[str, Any] = {}
    if args.wind is not None:
        wind_changes["mean"] = args.wind
    if args.gust is not None:
        wind_changes["gust"] = args.gust
    if args.gust_time is not None:
        wind_changes["correlation_time"] = args.gust_time
    w20 = getattr(args, "turbulence", False)
    if w20 is None:
        wind_changes["dryden"] = None
    elif w20 is not False:
        wind_changes["dryden"] = DrydenConfig(w20=w20, altitude=altitude, airspeed=airspeed)
        wind_changes["gust"] = 0.0  # Dryden is the gust model now
    noise_changes = {
        field: value
        for field, value in (
            ("position", args.noise_pos),
            ("velocity", args.noise_vel),
            ("attitude", args.noise_att),
            ("rate", args.noise_rate),
        )
        if value is not None
    }
    return Disturbances(
        wind=dataclasses.replace(wind, **wind_changes),
        noise=dataclasses.replace(noise, **noise_changes),
        motor_faults=tuple(args.motor_fault) if args.motor_fault else base.motor_faults,
        payload_mass_error=base.payload_mass_error if args.payload is None else args.payload,
        motor_lag=base.motor_lag if getattr(args, "motor_lag", None) is None else args.motor_lag,
        linear_drag=(
            base.linear_drag if getattr(args, "linear_drag", None) is None else args.linear_drag
        ),
    )
