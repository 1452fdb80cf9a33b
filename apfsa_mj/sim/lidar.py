"""A simulated lidar: range readings along fixed directions, by MuJoCo's own ray casting.

:class:`Lidar` casts ``N`` rays from the UAV's body origin with ``mujoco.mj_multiRay``
against the geoms of the compiled world: the trees, the ground and the moving spheres
(geom group 0; the no-fly spheres, group 1, are measured only on request, since a real
sensor would not see them) and never the UAV itself. A ray that hits nothing within
``max_range_m`` reads ``max_range_m``. In a culled world built for the sensor's range
(``WorldConfig(sensed_range=...)``) the rays are cast in its *sight world*
(:func:`~apfsa_mj.sim.world.build_sight_spec`: the ground, the terrain, the pool's
slots and the sight slots beyond the UAV's reach, which the physics never steps), with
each moving sphere put first where the stepped world has it.

The beams are a grid of ``azimuths`` evenly spaced around the vertical axis (the first
one straight ahead) times ``elevations_deg`` layers, laid out elevation-major:
reading ``i * azimuths + j`` is layer ``i``, azimuth ``j``. They turn with the UAV's
heading (``frame="heading"``: a gimballed sensor, level whatever the tilt), with its
full attitude (``"body"``: a strapped-down one) or not at all (``"world"``: azimuth 0
is world ``+x``).

A reading runs at every environment step. With numba it is one compiled call
(:func:`cast_kernel`): the beams' turn by the heading, MuJoCo's own ``mj_multiRay``
(the C function of the library the bindings load, :mod:`apfsa_mj.sim.native`) and the
readings from its hits. :func:`lidar_kernels` compiles the turn and the readings alone
(used where MuJoCo's library may not be called from compiled code). All are the same
floating-point operations as the numpy forms, which stay the reference (the tests
compare them bit for bit); without numba, or with ``APFSA_MJ_JIT=0``, the numpy forms
and the bindings' ``mj_multiRay`` run.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from apfsa_mj import constants
from apfsa_mj.config import require
from apfsa_mj.exceptions import ConfigError
from apfsa_mj.geometry.compiled import built_once, rebound
from apfsa_mj.sim._mujoco import mujoco
from apfsa_mj.sim.native import function_addresses, intrinsics
from apfsa_mj.sim.simulation import Simulation
from apfsa_mj.sim.world import uav_name
from controllers.vehicle import STATE_POSITION, STATE_QUATERNION

__all__ = ["LIDAR_FRAMES", "Lidar", "LidarConfig", "cast_beams", "cast_kernel",
           "lidar_kernels", "ranges_of_hits", "turn_by_heading"]

LIDAR_FRAMES = ("heading", "body", "world")

_FLOAT32, _FLOAT64 = np.dtype(np.float32), np.dtype(np.float64)  # the readings' types

# Geom groups the rays see (apfsa_mj.constants): the trees (with the ground and the
# movers) and, on request, the no-fly spheres, of the full world or the culled world's
# slots; the UAV's own geoms are excluded by body.


@dataclass(frozen=True)
class LidarConfig:
    """The beams of a :class:`Lidar`.

    Attributes:
        azimuths: Beams per layer, evenly spaced over 360 degrees, the first straight
            ahead (>= 1).
        elevations_deg: Elevation of each layer above the horizontal plane [deg], in
            (-90, 90).
        max_range_m: Range of the sensor [m] (> 0): farther hits, and no hit, read this.
        frame: ``"heading"``, ``"body"`` or ``"world"`` (see the module docstring).
        see_no_fly: Whether the rays also stop at the no-fly spheres.

    At most ``MAX_BEAMS`` beams (azimuths times layers): each is one MuJoCo ray per
    control step and one observation entry, so a larger grid is refused rather than
    left to allocate and cast without bound.
    """

    MAX_BEAMS: ClassVar[int] = 4096

    azimuths: int = 16
    elevations_deg: tuple[float, ...] = (-20.0, 0.0, 20.0)
    max_range_m: float = 20.0
    frame: str = "heading"
    see_no_fly: bool = False

    def __post_init__(self) -> None:
        require(
            isinstance(self.azimuths, int) and self.azimuths >= 1,
            f"lidar.azimuths: {self.azimuths!r} must be an integer >= 1",
        )
        object.__setattr__(self, "elevations_deg", tuple(float(e) for e in self.elevations_deg))
        require(len(self.elevations_deg) >= 1, "lidar.elevations_deg: give at least one layer")
        require(
            self.azimuths * len(self.elevations_deg) <= self.MAX_BEAMS,
            f"lidar: {self.azimuths} azimuths x {len(self.elevations_deg)} layers = "
            f"{self.azimuths * len(self.elevations_deg)} beams; at most {self.MAX_BEAMS}",
        )
        require(
            all(-90.0 < e < 90.0 for e in self.elevations_deg),
            f"lidar.elevations_deg: {list(self.elevations_deg)} must be in (-90, 90) deg",
        )
        require(
            math.isfinite(self.max_range_m) and self.max_range_m > 0.0,
            f"lidar.max_range_m: {self.max_range_m} must be a finite number > 0",
        )
        require(
            self.frame in LIDAR_FRAMES,
            f"lidar.frame: {self.frame!r} must be one of {', '.join(LIDAR_FRAMES)}",
        )

    @property
    def beams(self) -> int:
        """Number of readings, ``azimuths * len(elevations_deg)``."""
        return self.azimuths * len(self.elevations_deg)

    def directions(self) -> np.ndarray:
        """Unit beam directions in the sensor's frame, shape (beams, 3), elevation-major."""
        az = np.arange(self.azimuths) * (2.0 * math.pi / self.azimuths)
        rows = []
        for elevation in np.radians(self.elevations_deg):
            c, s = math.cos(elevation), math.sin(elevation)
            rows.append(np.column_stack([c * np.cos(az), c * np.sin(az), np.full_like(az, s)]))
        return np.concatenate(rows, axis=0)


def _yaw(quaternion: Sequence[float]) -> float:
    """Heading [rad] of the attitude ``(w, x, y, z)``: its body ``x`` axis about world ``z``."""
    w, x, y, z = quaternion
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def turn_by_heading(
    local_x: np.ndarray, local_y: np.ndarray, c: float, s: float, dirs: np.ndarray
) -> None:
    """Turn the beams by the heading ``psi`` (``c = cos psi``, ``s = sin psi``), in place.

    ``dirs[i, 0] = c x_i - s y_i`` and ``dirs[i, 1] = s x_i + c y_i`` for the beams'
    sensor-frame components ``(x_i, y_i)``; ``dirs[i, 2]`` (the elevation) is left as it is.
    """
    for i in range(local_x.shape[0]):
        x = local_x[i]
        y = local_y[i]
        dirs[i, 0] = c * x - s * y
        dirs[i, 1] = s * x + c * y


def ranges_of_hits(dist: np.ndarray, geom: np.ndarray, max_range: float, out: np.ndarray) -> None:
    """The readings from ``mj_multiRay``'s hits, into ``out``.

    ``min(dist, max_range)``, and ``max_range`` where no geom was hit (MuJoCo reads
    geom -1 there).
    """
    for i in range(dist.shape[0]):
        d = dist[i]
        if geom[i] < 0 or d > max_range:
            out[i] = max_range
        else:
            out[i] = d


def cast_beams(
    fn: int, m: int, d: int, origin: np.ndarray, turn: bool, local_x: np.ndarray,
    local_y: np.ndarray, c: float, s: float, dirs: np.ndarray, groups: np.ndarray,
    body: int, geom: np.ndarray, dist: np.ndarray, max_range: float, out: np.ndarray,
) -> None:
    """One reading of every beam, compiled: the turn, MuJoCo's ``mj_multiRay``, the ranges.

    :func:`turn_by_heading` of ``dirs`` (when ``turn``), then ``mj_multiRay`` (at address
    ``fn``, of the ``mjModel*`` ``m`` and ``mjData*`` ``d``) from ``origin`` along the
    rows of ``dirs`` against the geom ``groups``, excluding ``body``, into ``geom`` and
    ``dist``, then :func:`ranges_of_hits` into ``out``: what :meth:`Lidar.read` does
    with three calls from Python, in one.
    """
    if turn:
        turn_by_heading(local_x, local_y, c, s, dirs)
    call_multiray(fn, m, d, origin, dirs, groups, body, geom, dist, dist.shape[0], max_range)
    ranges_of_hits(dist, geom, max_range, out)


def _compiled_only(*args: Any) -> Any:
    """A name :func:`cast_beams` binds to a compiled function (:func:`_build`)."""
    raise NotImplementedError("cast_beams runs compiled only")


call_multiray = _compiled_only

_CACHE: dict[str, Any] = {}


def _build() -> Any:
    try:
        import numba
    except ImportError:
        return None
    jit = numba.njit(cache=True)
    turn, ranges = jit(turn_by_heading), jit(ranges_of_hits)
    calls = intrinsics()
    cast = None
    if calls is not None:
        cast = jit(rebound(cast_beams, {"turn_by_heading": turn, "ranges_of_hits": ranges,
                                        "call_multiray": calls["call_multiray"]}))
    return turn, ranges, cast


def lidar_kernels() -> Any:
    """``(turn_by_heading, ranges_of_hits)`` compiled, or None (no numba, ``APFSA_MJ_JIT=0``)."""
    built = built_once(_CACHE, _build)
    return None if built is None else built[:2]


def cast_kernel() -> Any:
    """:func:`cast_beams` compiled, or None.

    None without numba, with ``APFSA_MJ_JIT=0``, or where compiled code may not call
    MuJoCo (:func:`apfsa_mj.sim.native.function_addresses`).
    """
    built = built_once(_CACHE, _build)
    if built is None or built[2] is None or function_addresses("mj_multiRay") is None:
        return None
    return built[2]


def _rows(ids: list[int]) -> slice | np.ndarray:
    """``ids`` as a slice when they are consecutive (cheaper to copy through), else an array."""
    if ids == list(range(ids[0], ids[0] + len(ids))):
        return slice(ids[0], ids[0] + len(ids))
    return np.array(ids)


class Lidar:
    """Range readings of the UAV in a :class:`~apfsa_mj.sim.simulation.Simulation`.

    Args:
        sim: The simulation (its model and data are read live).
        config: The beams.
    """

    def __init__(self, sim: Simulation, config: LidarConfig | None = None) -> None:
        self.config = cfg = config or LidarConfig()
        pool = sim.pool
        held = pool.size.held_radius - pool.size.skin if pool is not None else math.inf
        if held < cfg.max_range_m:
            # A culled world holds only the obstacles near the UAV: farther ones the
            # beams would pass through.
            raise ConfigError(
                f"lidar.max_range_m: {cfg.max_range_m:g} m reaches beyond the "
                f"{held:g} m around the UAV that this culled world holds; build it with "
                "WorldConfig(sensed_range=the range) or obstacle_pool=False"
            )
        self._sim = sim
        self._model = sim.model
        self._data = sim.data
        self._body = int(sim.model.body(uav_name(constants.UAV_BODY)).id)
        # The movers' geom positions to copy from the stepped world before each cast in
        # a sight world: (geom_xpos there, its rows, the stepped world's, its rows).
        self._movers: tuple[np.ndarray, Any, np.ndarray, Any] | None = None
        if pool is not None and pool.sight_model is not None:
            self._model, self._data = pool.sight_model, pool.sight_data
            self._body = -1  # no UAV there
            movers = len(sim.scene.moving_spheres)
            if movers:
                names = [f"{constants.MOVER_PREFIX}{i}" for i in range(movers)]
                source = [int(sim.model.geom(n).id) for n in names]
                target = [int(self._model.geom(n).id) for n in names]
                self._movers = (self._data.geom_xpos, _rows(target),
                                sim.data.geom_xpos, _rows(source))
        self._local = cfg.directions()
        groups = np.zeros(6, dtype=np.uint8)
        groups[constants.TREE_GROUP] = groups[constants.TREE_SLOT_GROUP] = 1
        if cfg.see_no_fly:
            groups[constants.NO_FLY_GROUP] = groups[constants.NO_FLY_SLOT_GROUP] = 1
        self._groups = groups
        self._n = n = cfg.beams
        self._heading = cfg.frame == "heading"
        self._range = float(cfg.max_range_m)
        self._geom = np.zeros(n, dtype=np.int32)
        self._dist = np.zeros(n, dtype=np.float64)
        self._origin = np.zeros(3)
        self._dirs = self._local.reshape(-1).copy()  # the rays MuJoCo casts, (beams * 3,)
        self._dirs3 = self._dirs.reshape(n, 3)  # a view
        self._local_x = self._local[:, 0].copy()
        self._local_y = self._local[:, 1].copy()
        self._scratch = (np.empty(n), np.empty(n))
        self._no_hit = np.empty(n, dtype=bool)
        compiled = lidar_kernels()
        self._turn: Any = None  # the compiled kernels, or None for the numpy forms
        self._ranges: Any = None
        if compiled is not None:
            self._turn, self._ranges = compiled
        # The whole reading in one compiled call (MuJoCo's ray casting called from it).
        self._cast: Any = cast_kernel()
        if self._cast is not None:
            functions = function_addresses("mj_multiRay")
            assert functions is not None  # cast_kernel() checked it
            self._multiray = functions[0]
            self._addresses = (int(self._model._address), int(self._data._address))

    @property
    def beams(self) -> int:
        """Number of readings."""
        return self._n

    @property
    def ray_model(self) -> mujoco.MjModel:
        """The model the rays are cast in (the sight world's, or the simulation's).

        :meth:`hit_geoms` are geom ids of this model.
        """
        return self._model

    def world_directions(self, quaternion: Sequence[float] | None = None) -> np.ndarray:
        """Beam directions in the world frame for the attitude ``quaternion`` (w, x, y, z).

        None uses the UAV's attitude in the simulation now. Shape (beams, 3), a copy.
        """
        return self._turned(quaternion).copy()

    def _turned(self, quaternion: Sequence[float] | None) -> np.ndarray:
        """The beams turned into the world frame, in the ray buffer (beams, 3)."""
        frame = self.config.frame
        dirs = self._dirs3
        if frame == "world":
            return dirs
        q = list(self._sim.state_flat()[STATE_QUATERNION] if quaternion is None else quaternion)
        if frame == "heading":
            yaw = _yaw(q)
            c, s = math.cos(yaw), math.sin(yaw)
            x, y = self._local_x, self._local_y
            if self._turn is not None:
                self._turn(x, y, c, s, dirs)
                return dirs
            # dirs[:, 0] = c x - s y and dirs[:, 1] = s x + c y, without temporaries.
            a, b = self._scratch
            np.multiply(x, c, out=a)
            np.multiply(y, s, out=b)
            np.subtract(a, b, out=dirs[:, 0])
            np.multiply(x, s, out=a)
            np.multiply(y, c, out=b)
            np.add(a, b, out=dirs[:, 1])
            return dirs
        flat = np.zeros(9)
        quat = np.asarray(q, dtype=float)
        mujoco.mju_quat2Mat(flat, quat / np.linalg.norm(quat))
        dirs[:] = self._local @ flat.reshape(3, 3).T
        return dirs

    def read(
        self,
        position: Sequence[float] | None = None,
        quaternion: Sequence[float] | None = None,
        out: np.ndarray | None = None,
    ) -> np.ndarray:
        """Range along each beam [m], shape (beams,), in ``[0, max_range_m]``.

        Args:
            position: Origin of the rays [m]; None: the UAV's body origin now.
            quaternion: Attitude that turns the beams (``frame`` "heading" or "body");
                None: the UAV's attitude now.
            out: Where to write the readings (a float64 or float32 array of shape
                (beams,), e.g. a slice of an observation); None: a new float64 array.

        Returns:
            ``out``, or the new array.

        The geoms are where the last physics step put them: the static ones exactly, a
        moving sphere where it was at the start of that step (at most one timestep
        behind its motion law). With numba, the beams' turn, MuJoCo's ``mj_multiRay``
        and the readings run in one compiled call (:func:`cast_beams`); otherwise as
        three steps from Python, the same operations.
        """
        if position is None or quaternion is None:
            state = self._sim.state_flat()
            position = state[STATE_POSITION] if position is None else position
            quaternion = state[STATE_QUATERNION] if quaternion is None else quaternion
        self._origin[:] = position
        if out is None:
            readings = np.empty(self._n)
        elif (
            not isinstance(out, np.ndarray)
            or out.shape != (self._n,)
            or (out.dtype is not _FLOAT32 and out.dtype is not _FLOAT64  # (the quick test)
                and out.dtype not in (np.float32, np.float64))
        ):
            # (the compiled reading writes n values, unchecked)
            raise ValueError(
                f"out: expected a float32 or float64 array of shape ({self._n},), got "
                f"{getattr(out, 'dtype', type(out).__name__)} {np.shape(out)}"
            )
        else:
            readings = out
        if self._movers is not None:
            into, rows, source, source_rows = self._movers
            into[rows] = source[source_rows]  # the moving spheres as the stepped world has them
        if self._cast is not None:
            heading = self._heading
            c = s = 0.0
            if heading:
                yaw = _yaw(quaternion)
                c, s = math.cos(yaw), math.sin(yaw)
            elif self.config.frame == "body":
                self._turned(quaternion)
            m, d = self._addresses
            self._cast(self._multiray, m, d, self._origin, heading,
                       self._local_x, self._local_y, c, s, self._dirs3, self._groups,
                       self._body, self._geom, self._dist, self._range, readings)
            return readings
        self._turned(quaternion)
        mujoco.mj_multiRay(
            self._model,
            self._data,
            self._origin,
            self._dirs,
            self._groups,
            1,
            self._body,
            self._geom,
            self._dist,
            None,
            self._n,
            self._range,
        )
        if self._ranges is not None:
            self._ranges(self._dist, self._geom, self._range, readings)
            return readings
        ranges = np.minimum(self._dist, self._range)
        np.less(self._geom, 0, out=self._no_hit)
        ranges[self._no_hit] = self._range  # no hit (MuJoCo reads -1)
        readings[:] = ranges
        return readings

    def hit_geoms(self) -> np.ndarray:
        """Geom id (of :attr:`ray_model`) each beam of the last :meth:`read` hit (-1: none).

        Shape (beams,).
        """
        return self._geom.copy()

    def geom_names(self) -> list[str]:
        """Name of the geom each beam of the last :meth:`read` hit (``""``: none).

        In a culled world a tree or no-fly zone is named by the slot holding it
        (``tree_slot_<k>``, or ``tree_sight_<k>`` beyond the UAV's reach).
        """
        model = self._model
        return [model.geom(int(g)).name if g >= 0 else "" for g in self._geom]
