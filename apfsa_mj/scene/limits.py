"""What a scene may hold: the size and number limits that keep every run bounded.

A scene that passes validation must not be able to make a planner allocate without
bound, a loop run without end or the physics represent nonsense. The limits below are
checked by :func:`apfsa_mj.scene.parse.scene_from_dict` (and :func:`~apfsa_mj.scene.
parse.load_scene`, which checks the file itself first); each refusal is one
:class:`~apfsa_mj.exceptions.SceneError` naming the field, the value and the limit,
e.g. ``bounds[1][0]: 1e+308 must be <= 100000 (largest coordinate)``.

======================  ==================  =================================================
limit                   default             why
======================  ==================  =================================================
``max_file_bytes``      64 MiB              a scene file is read whole; 40,000 trees are
                                            about 3 MiB
``max_coordinate_m``    100 km              every point: bounds, start, goal, centres
``max_extent_m``        10 km               each side of ``bounds``: the planners' grids and
                                            indexes are sized by it
``max_length_m``        10 km               radii, heights, motion amplitudes
``max_obstacles``       200,000             trees, no-fly spheres and movers together: the
                                            MuJoCo model holds one geom (and one sensor)
                                            per obstacle
``max_omega``           100 rad/s           a mover's angular frequency, well below the
                                            200 Hz physics' Nyquist rate (628 rad/s)
``max_mover_speed``     50 m/s              a mover's top speed ``A |w|``: the exact checks
                                            sample its motion every 5 cm
``min_speed_mps``       0.1 m/s             ``speed.min``: time limits and waypoint times
                                            grow with 1 / speed
``max_speed_mps``       100 m/s             ``speed.max``
``max_air_speed_mps``   100 m/s             each component of the mean wind, and the gusts
``max_noise``           1000 (m, m/s,       sensor noise standard deviations
                        rad, rad/s)
``max_time_s``          1e6 s               correlation times of gusts and noise
======================  ==================  =================================================

The limits are a property of the format, documented here and in the README; code that
needs other ones passes its own :class:`SceneLimits`.
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["SceneLimits"]


@dataclass(frozen=True)
class SceneLimits:
    """Largest (and smallest) values a valid scene may hold (see the module docstring).

    Attributes:
        max_file_bytes: Largest scene file read [bytes].
        max_coordinate_m: Largest ``|x|``, ``|y|``, ``|z|`` of any point [m].
        max_extent_m: Largest side of ``bounds`` [m].
        max_length_m: Largest radius, height or motion amplitude [m].
        max_obstacles: Most trees, no-fly spheres and movers together.
        max_omega: Largest ``|w|`` of a mover's motion [rad/s].
        max_mover_speed: Largest top speed of a mover [m/s].
        min_speed_mps: Smallest ``speed.min`` [m/s].
        max_speed_mps: Largest ``speed.max`` [m/s].
        max_air_speed_mps: Largest component of the mean wind and largest gust
            intensity [m/s].
        max_noise: Largest sensor-noise standard deviation (m, m/s, rad, rad/s).
        max_time_s: Largest correlation time [s].
    """

    max_file_bytes: int = 64 * 2**20
    max_coordinate_m: float = 100_000.0
    max_extent_m: float = 10_000.0
    max_length_m: float = 10_000.0
    max_obstacles: int = 200_000
    max_omega: float = 100.0
    max_mover_speed: float = 50.0
    min_speed_mps: float = 0.1
    max_speed_mps: float = 100.0
    max_air_speed_mps: float = 100.0
    max_noise: float = 1000.0
    max_time_s: float = 1e6
