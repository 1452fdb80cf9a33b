"""What a closed-loop flight records: one row per control step, one per guidance tick.

The flight loop appends rows while it flies; :meth:`FlightRecorder.finish` turns them into a
:class:`FlightLog` of numpy arrays that the metrics, the CSV writer, the Rerun recording
and the video replay all read. Nothing here imports MuJoCo.

Memory stays proportional to the flight and small per row: the recorder keeps at most
``block`` rows as Python lists and packs each full block into numpy arrays (about 300
bytes per control step), and ``trajectory.csv`` is formatted and written a block of
rows at a time.
"""

from __future__ import annotations

import csv
import dataclasses
import io
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field

import numpy as np

from apfsa_mj.io import atomic_write_chunks
from apfsa_mj.scene.terrain import Terrain
from controllers.cascaded_pd import as_floats

Vector = Sequence[float] | np.ndarray

# Column groups of trajectory.csv, in order; the first four are fixed by the format.
CSV_COLUMNS: tuple[str, ...] = (
    "t", "x", "y", "z",
    "vx", "vy", "vz",
    "qw", "qx", "qy", "qz",
    "wx", "wy", "wz",
    "motor1", "motor2", "motor3", "motor4",
    "ref_x", "ref_y", "ref_z", "ref_vx", "ref_vy", "ref_vz", "ref_yaw",
    "tree_contact", "ground_contact", "mover_contact", "no_fly_violation", "out_of_bounds",
)

TERRAIN_COLUMNS: tuple[str, ...] = ("agl", "terrain_contact")
"""Columns that ``trajectory.csv`` adds, after :data:`CSV_COLUMNS`, for a scene with
terrain: the UAV centre's height above the ground beneath it [m], and the terrain contact
flag (contact sensor)."""


@dataclass(frozen=True)
class FlightLog:
    """A flight, as arrays. ``N`` control steps, ``G`` guidance ticks, ``K`` movers.

    Attributes:
        t: Simulation time of each control step [s], shape (N,).
        position: UAV position in the world frame [m], (N, 3).
        velocity: UAV linear velocity in the world frame [m/s], (N, 3).
        quaternion: UAV attitude ``(w, x, y, z)``, (N, 4).
        angular_velocity: UAV body angular velocity [rad/s], (N, 3).
        motor: The four motor commands (thrust) [N], (N, 4).
        ref_position: Guidance reference position [m], (N, 3).
        ref_velocity: Guidance reference velocity [m/s], (N, 3).
        ref_yaw: Guidance reference yaw [rad], (N,).
        tree_contact: Trees in contact (from contact sensors), (N,) int.
        ground_contact: Ground contact flag (contact sensor), (N,) int.
        mover_contact: Movers in contact (contact sensors), (N,) int.
        no_fly_violation: No-fly spheres entered (distance sensors), (N,) int.
        out_of_bounds: UAV centre outside the scene bounds, (N,) int.
        mover_positions: Mover centres [m], (N, K, 3).
        qpos: MuJoCo ``qpos`` of each control step, (N, nq), for the video replay.
        guidance_t: Time of each guidance tick [s], (G,).
        attractive: Attractive force at each tick, (G, 3).
        repulsive: Repulsive force at each tick, (G, 3).
        resultant: Resultant force at each tick, (G, 3).
        temperature: SA temperature at each tick, (G,).
        escape: Whether the tick started an SA escape, (G,) bool.
        agl: Height of the UAV centre above the ground beneath it [m], (N,), for a
            scene with terrain (None without: the height is ``z``).
        terrain_contact: Terrain contact flag (contact sensor), (N,) int, with ``agl``.
    """

    t: np.ndarray
    position: np.ndarray
    velocity: np.ndarray
    quaternion: np.ndarray
    angular_velocity: np.ndarray
    motor: np.ndarray
    ref_position: np.ndarray
    ref_velocity: np.ndarray
    ref_yaw: np.ndarray
    tree_contact: np.ndarray
    ground_contact: np.ndarray
    mover_contact: np.ndarray
    no_fly_violation: np.ndarray
    out_of_bounds: np.ndarray
    mover_positions: np.ndarray
    qpos: np.ndarray
    guidance_t: np.ndarray
    attractive: np.ndarray
    repulsive: np.ndarray
    resultant: np.ndarray
    temperature: np.ndarray
    escape: np.ndarray
    agl: np.ndarray | None = None
    terrain_contact: np.ndarray | None = None

    def __len__(self) -> int:
        return len(self.t)

    @property
    def speed(self) -> np.ndarray:
        """``|v|`` per control step [m/s]."""
        return np.linalg.norm(self.velocity, axis=1)

    @property
    def flown_length(self) -> float:
        """Length of the polyline through the logged positions [m]."""
        if len(self.position) < 2:
            return 0.0
        return float(np.linalg.norm(np.diff(self.position, axis=0), axis=1).sum())

    def csv_rows(self) -> np.ndarray:
        """The trajectory table, one row per control step, columns :attr:`columns`."""
        return _csv_block(self, 0, len(self))

    def write_csv(self, path: str, block: int = 4096) -> None:
        """Write ``trajectory.csv`` (header, then one row per control step), atomically.

        The text is formatted and written ``block`` rows at a time.
        """
        atomic_write_chunks(path, self._csv_chunks(block))

    @property
    def columns(self) -> tuple[str, ...]:
        """The columns of :meth:`csv_rows` (and ``trajectory.csv``)."""
        return CSV_COLUMNS + (TERRAIN_COLUMNS if self.agl is not None else ())

    def _csv_chunks(self, block: int) -> Iterator[str]:
        n_float = len(CSV_COLUMNS) - 5
        terrain = self.agl is not None
        buffer = io.StringIO()
        writer = csv.writer(buffer, lineterminator="\n")
        writer.writerow(self.columns)
        for start in range(0, len(self), block):
            rows = _csv_block(self, start, start + block)
            for row in rows.tolist():
                out: list[str | int] = [
                    f"{v:.7g}" if i else f"{v:.6f}" for i, v in enumerate(row[:n_float])
                ]
                out += [int(v) for v in row[n_float : n_float + 5]]
                if terrain:
                    out += [f"{row[n_float + 5]:.7g}", int(row[n_float + 6])]
                writer.writerow(out)
            yield buffer.getvalue()
            buffer.seek(0)
            buffer.truncate()
        yield buffer.getvalue()


def _csv_block(log: FlightLog, lo: int, hi: int) -> np.ndarray:
    """Rows ``lo:hi`` of :meth:`FlightLog.csv_rows`."""
    flags = np.stack(
        [log.tree_contact[lo:hi], log.ground_contact[lo:hi], log.mover_contact[lo:hi],
         log.no_fly_violation[lo:hi], log.out_of_bounds[lo:hi]],
        axis=1,
    )
    parts = [log.t[lo:hi], log.position[lo:hi], log.velocity[lo:hi], log.quaternion[lo:hi],
             log.angular_velocity[lo:hi], log.motor[lo:hi], log.ref_position[lo:hi],
             log.ref_velocity[lo:hi], log.ref_yaw[lo:hi], flags]
    if log.agl is not None and log.terrain_contact is not None:
        parts += [log.agl[lo:hi], log.terrain_contact[lo:hi]]
    return np.column_stack(parts)


def with_terrain(log: FlightLog, terrain: Terrain, contact_rows: Sequence[int]) -> FlightLog:
    """``log`` with its height above ``terrain`` and the terrain contact flag per row.

    Args:
        log: The flight log.
        terrain: The scene's terrain.
        contact_rows: Rows whose step touched the terrain (contact sensor).
    """
    p = log.position
    agl = p[:, 2] - terrain.height(p[:, 0], p[:, 1]) if len(p) else np.zeros(0)
    flag = np.zeros(len(p), dtype=int)
    rows = np.asarray(contact_rows, dtype=np.int64)
    flag[rows[rows < len(p)]] = 1
    return dataclasses.replace(log, agl=agl, terrain_contact=flag)


_CONTROL_WIDTH = 30  # floats of one control row (the CSV columns)
_GUIDANCE_WIDTH = 12  # floats of one guidance tick


@dataclass
class FlightRecorder:
    """Collects rows during a flight; cheap to append to in the control loop.

    Control rows are written into numpy blocks of ``block`` rows (allocated as they are
    needed), so a long flight keeps about 300 bytes per control step and no Python
    object per row; guidance ticks wait as Python lists until ``block`` of them came.

    Args:
        nq: Size of MuJoCo's ``qpos``.
        n_movers: Number of moving spheres.
        block: Rows packed at a time (>= 1).
    """

    nq: int
    n_movers: int
    block: int = 4096
    _guidance: list[list[float]] = field(default_factory=list)
    _packed: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = field(default_factory=list)
    _packed_guidance: list[np.ndarray] = field(default_factory=list)
    _rows: int = 0
    _fill: int = 0  # rows written in the current block
    _current: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None

    def _block(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The block being written (a new one when there is none)."""
        current = self._current
        if current is None:
            n = self.block
            current = self._current = (
                np.empty((n, _CONTROL_WIDTH)),
                np.empty((n, self.nq)),
                np.empty((n, self.n_movers, 3)),
            )
        return current

    def control_step(
        self,
        t: float,
        position: Vector,
        velocity: Vector,
        quaternion: Vector,
        angular_velocity: Vector,
        motor: Vector,
        ref_position: Vector,
        ref_velocity: Vector,
        ref_yaw: float,
        flags: tuple[int, int, int, int, int],
        mover_positions: np.ndarray,
        qpos: np.ndarray,
    ) -> None:
        """Append one control step (arrays are copied)."""
        control, qpos_rows, mover_rows = self._block()
        i = self._fill
        control[i] = [t, *position, *velocity, *quaternion, *angular_velocity, *motor,
                      *ref_position, *ref_velocity, ref_yaw, *flags]
        qpos_rows[i] = qpos
        mover_rows[i] = np.reshape(mover_positions, (self.n_movers, 3))
        self._fill = i + 1
        self._rows += 1
        if self._fill == self.block:
            self._pack()

    def control_rows(self, rows: np.ndarray, qpos: np.ndarray, movers: np.ndarray) -> None:
        """Append several control steps at once (copied).

        ``rows`` in the 30 columns of :meth:`control_step`'s row; ``qpos`` and the
        movers' centres one row each.
        """
        done, count = 0, len(rows)
        while done < count:
            control, qpos_rows, mover_rows = self._block()
            i = self._fill
            take = min(count - done, self.block - i)
            control[i:i + take] = rows[done:done + take]
            qpos_rows[i:i + take] = qpos[done:done + take]
            mover_rows[i:i + take] = movers[done:done + take]
            self._fill = i + take
            done += take
            if self._fill == self.block:
                self._pack()
        self._rows += count

    def guidance_tick(
        self,
        t: float,
        attractive: np.ndarray,
        repulsive: np.ndarray,
        resultant: np.ndarray,
        temperature: float,
        escape: bool,
    ) -> None:
        """Append one guidance tick."""
        self._guidance.append(
            [t, *as_floats(attractive), *as_floats(repulsive), *as_floats(resultant),
             temperature, float(escape)]
        )
        if len(self._guidance) >= self.block:
            self._packed_guidance.append(
                np.array(self._guidance, dtype=float).reshape(-1, _GUIDANCE_WIDTH)
            )
            self._guidance = []

    def __len__(self) -> int:
        return self._rows

    def _pack(self) -> None:
        """Keep the rows written so far in the current block; the next rows go to a new one."""
        current, fill = self._current, self._fill
        if current is None or fill == 0:
            return
        if fill == self.block:  # a full block is kept as it is
            self._packed.append(current)
        else:
            self._packed.append((current[0][:fill].copy(), current[1][:fill].copy(),
                                 current[2][:fill].copy()))
        self._current, self._fill = None, 0

    def finish(self) -> FlightLog:
        """Freeze what was recorded into a :class:`FlightLog` (the recorder stays usable)."""
        self._pack()
        if self._packed:
            c = np.concatenate([p[0] for p in self._packed])
            qpos = np.concatenate([p[1] for p in self._packed])
            movers = np.concatenate([p[2] for p in self._packed])
            self._packed = [(c, qpos, movers)]
        else:
            c = np.zeros((0, _CONTROL_WIDTH))
            qpos = np.zeros((0, self.nq))
            movers = np.zeros((0, self.n_movers, 3))
        pending = np.array(self._guidance, dtype=float).reshape(-1, _GUIDANCE_WIDTH)
        g = np.concatenate([*self._packed_guidance, pending])
        return FlightLog(
            t=c[:, 0],
            position=c[:, 1:4],
            velocity=c[:, 4:7],
            quaternion=c[:, 7:11],
            angular_velocity=c[:, 11:14],
            motor=c[:, 14:18],
            ref_position=c[:, 18:21],
            ref_velocity=c[:, 21:24],
            ref_yaw=c[:, 24],
            tree_contact=c[:, 25].astype(int),
            ground_contact=c[:, 26].astype(int),
            mover_contact=c[:, 27].astype(int),
            no_fly_violation=c[:, 28].astype(int),
            out_of_bounds=c[:, 29].astype(int),
            mover_positions=movers,
            qpos=qpos,
            guidance_t=g[:, 0],
            attractive=g[:, 1:4],
            repulsive=g[:, 4:7],
            resultant=g[:, 7:10],
            temperature=g[:, 10],
            escape=g[:, 11].astype(bool),
        )
