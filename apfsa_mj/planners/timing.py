"""Velocity tuning: timing a static path so that it clears the moving spheres.

A planner that ignores the moving spheres (grid A*, OMPL's) gets them back in a second
stage, the path-velocity decomposition of Kant and Zucker (1986): the path is kept, and
only the speed along it is chosen, within ``scene.speed``, hovering in place where
needed, so that the UAV flown at those times stays clear of every moving sphere.

Path-time search
    The path's arc length ``[0, L]`` is divided into ``N = ceil(L / station_m)`` equal
    steps ``ds = L / N`` (stations ``s_i = i ds``), and time into ticks of
    ``dt = ds / v_max``, so that one tick per station is the top speed. From station
    ``i`` at tick ``j`` the UAV either moves on to station ``i + 1`` in ``m`` ticks, at
    ``v = ds / (m dt) = v_max / m``, for every ``m`` with ``v >= v_min``, or hovers to
    tick ``j + 1``. A move or a hover is allowed when the UAV's clearance to every
    moving sphere stays at least ``clearance_m`` throughout: first by a rigorous
    Lipschitz bound (a clearance changing at most at ``K / duration`` has its minimum
    ``>= (c_a + c_b - K) / 2``, with ``K = ds + v_k * duration`` for sphere ``k``), and
    where that bound is inconclusive by samples no more than ``mover_step_m`` metres of
    relative motion apart, as :func:`apfsa_mj.geometry.check_path` samples. Every tick
    of every station that can be reached is found (a sweep over the stations in order),
    and the earliest tick at the goal is traced back: the fastest timing on that grid,
    waiting only where a sphere is in the way. Arrival is searched up to
    ``max_delay_s`` later than at the top speed.

Result
    The timed path has the same geometry (the static path's waypoints, plus a point
    wherever the speed changes, and a repeated point for each hover), so its length and
    its static clearance are those of the static path. It counts only once
    :func:`apfsa_mj.geometry.check_path` passes it with the moving spheres at its
    times. When no timing is found, the reason names the moving sphere in the way and
    the time (:class:`~apfsa_mj.geometry.MoverConflict`).

A path that clears the moving spheres at the top speed is returned unchanged
(``times`` at the top speed), so a scene without moving spheres is never retimed.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

import numpy as np

from apfsa_mj.config import require
from apfsa_mj.geometry import (
    MoverConflict,
    check_path,
    first_mover_conflict,
    path_mover_clearances,
)
from apfsa_mj.outcomes import mover_in_the_way
from apfsa_mj.scene import Scene

# Slowest move searched, in ticks per station (v_max / 20); an algorithmic bound.
_MOST_TICKS_PER_STATION = 20

__all__ = [
    "TimingOutcome",
    "VelocityTuning",
    "top_speed_times",
    "tune_velocity",
]


@dataclass(frozen=True)
class VelocityTuning:
    """Settings of the velocity tuning (path-time search; module docstring).

    Attributes:
        station_m: Largest step between stations along the path [m], > 0.
        clearance_m: Clearance kept from every moving sphere, beyond ``uav_radius``, at
            the samples of the tuned timing [m], >= 0.
        max_delay_s: Latest arrival searched, beyond the top-speed flight ``L / v_max``
            [s], >= 0 (the search's horizon).
        mover_step_m: Sample spacing of relative motion in the sampled checks [m], > 0.
            Clearance changes by at most the relative displacement, so between samples
            it dips at most ``mover_step_m / 2`` below them: with the defaults
            (``mover_step_m <= 2 clearance_m``) every accepted motion keeps a clearance
            of at least 0, and the final check passes what the search accepted.

    """

    station_m: float = 0.5
    clearance_m: float = 0.05
    max_delay_s: float = 30.0
    mover_step_m: float = 0.1

    def __post_init__(self) -> None:
        require(
            math.isfinite(self.station_m) and self.station_m > 0.0,
            f"station_m {self.station_m} must be > 0",
        )
        require(
            math.isfinite(self.clearance_m) and self.clearance_m >= 0.0,
            f"clearance_m {self.clearance_m} must be >= 0",
        )
        require(
            math.isfinite(self.max_delay_s) and self.max_delay_s >= 0.0,
            f"max_delay_s {self.max_delay_s} must be >= 0",
        )
        require(
            math.isfinite(self.mover_step_m) and self.mover_step_m > 0.0,
            f"mover_step_m {self.mover_step_m} must be > 0",
        )


@dataclass(frozen=True)
class TimingOutcome:
    """What the velocity tuning of a path gives.

    Attributes:
        ok: Whether the path, flown at ``times``, clears every moving sphere (checked by
            :func:`apfsa_mj.geometry.check_path`).
        waypoints: The path [m], shape (N, 3): the static path's points, plus a point
            where the speed changes and a repeated one for each hover.
        times: Time at each waypoint [s], shape (N,), rising strictly.
        retimed: Whether the times differ from flying the path at the top speed.
        delay_s: Arrival time beyond the top-speed flight ``L / v_max`` [s].
        hover_s: Time spent hovering in place [s].
        conflict: When not ``ok``: the moving sphere in the way, and when (for a timing
            found by the search but failing the final check: that check's conflict).
        reason: When not ``ok``: one line naming the sphere and the time; ``""`` else.
        searched: Whether the path-time search ran (False when the top speed was clear).

    """

    ok: bool
    waypoints: np.ndarray
    times: np.ndarray
    retimed: bool
    delay_s: float
    hover_s: float
    conflict: MoverConflict | None
    reason: str
    searched: bool

    def summary(self) -> dict[str, object]:
        """The figures for a result's ``extra`` (plain JSON types)."""
        out: dict[str, object] = {
            "ok": bool(self.ok),
            "retimed": bool(self.retimed),
            "searched": bool(self.searched),
            "delay_s": float(self.delay_s),
            "hover_s": float(self.hover_s),
        }
        if self.conflict is not None:
            out["conflict_sphere"] = self.conflict.sphere
            out["conflict_time_s"] = self.conflict.time_s
            out["conflict_distance_m"] = self.conflict.distance_m
        return out


def top_speed_times(waypoints: np.ndarray, speed: float) -> np.ndarray:
    """Waypoint times [s] of a path flown at constant ``speed`` [m/s] from time 0."""
    w = np.asarray(waypoints, dtype=float)
    if len(w) == 0:
        return np.zeros(0)
    seg = np.linalg.norm(np.diff(w, axis=0), axis=1)
    return np.concatenate([[0.0], np.cumsum(seg)]) / speed


def tune_velocity(
    scene: Scene, waypoints: np.ndarray, tuning: VelocityTuning | None = None
) -> TimingOutcome:
    """Time ``waypoints`` so that the UAV clears every moving sphere (module docstring).

    Args:
        scene: The scene (its ``speed`` limits and moving spheres).
        waypoints: A static path from the start, shape (N, 3) [m].
        tuning: Settings (defaults when None).

    Returns:
        The :class:`TimingOutcome`. Without moving spheres, or when the top speed
        clears them, the path is timed at the top speed (``retimed`` False).

    """
    cfg = tuning or VelocityTuning()
    w = np.asarray(waypoints, dtype=float).reshape(-1, 3)
    v_max, v_min = float(scene.speed.max), float(scene.speed.min)
    fast = top_speed_times(w, v_max)
    if not scene.moving_spheres or len(w) == 0:
        return TimingOutcome(True, w, fast, False, 0.0, 0.0, None, "", searched=False)
    if bool(np.all(path_mover_clearances(scene, w, fast) >= 0.0)):
        return TimingOutcome(True, w, fast, False, 0.0, 0.0, None, "", searched=False)
    if fast[-1] == 0.0:  # a path of no length, inside a moving sphere at t = 0
        conflict = first_mover_conflict(scene, w, fast)
        what = conflict.describe() if conflict is not None else "a moving sphere at t = 0"
        return TimingOutcome(
            False, w, fast, False, 0.0, 0.0, conflict, mover_in_the_way(what), searched=False
        )
    profile = _PathTime(scene, w, cfg).search()
    if isinstance(profile, MoverConflict):
        return TimingOutcome(
            False,
            w,
            fast,
            False,
            0.0,
            0.0,
            profile,
            mover_in_the_way(
                f"{profile.describe()}; no speed profile within {v_min:g}-{v_max:g} m/s, "
                f"hovering where needed and at most {cfg.max_delay_s:g} s late, avoids it"
            ),
            searched=True,
        )
    timed_w, timed_t, hover = profile
    delay = float(timed_t[-1] - fast[-1])
    check = check_path(scene, timed_w, timed_t)
    if not check.ok:  # the search's samples missed a dip the final check found
        conflict = first_mover_conflict(scene, timed_w, timed_t)
        what = conflict.describe() if conflict is not None else check.reason
        return TimingOutcome(
            False,
            w,
            fast,
            False,
            0.0,
            0.0,
            conflict,
            mover_in_the_way(f"{what} (the tuned timing fails the exact check)"),
            searched=True,
        )
    return TimingOutcome(True, timed_w, timed_t, True, delay, hover, None, "", searched=True)


class _PathTime:
    """The path-time grid of one path (module docstring) and its search."""

    def __init__(self, scene: Scene, waypoints: np.ndarray, cfg: VelocityTuning) -> None:
        self.scene = scene
        self.cfg = cfg
        self.w = waypoints
        seg = np.linalg.norm(np.diff(waypoints, axis=0), axis=1)
        self.s0 = np.concatenate([[0.0], np.cumsum(seg)])
        self.length = float(self.s0[-1])
        self.stations = max(1, math.ceil(self.length / cfg.station_m))
        self.ds = self.length / self.stations
        v_max, v_min = float(scene.speed.max), float(scene.speed.min)
        self.dt = self.ds / v_max
        # Moves of m ticks per station: v = v_max / m >= v_min (hovering covers slower).
        self.moves = max(1, min(_MOST_TICKS_PER_STATION, math.floor(v_max / v_min + 1e-9)))
        self.ticks = self.stations + math.ceil(cfg.max_delay_s / self.dt) + 1
        self.t = np.arange(self.ticks) * self.dt
        # Sphere centres at every tick (T, K, 3), radii and speed bounds (K,).
        self.centers = scene.mover_rest_centers + scene.mover_motions.offsets(self.t)
        self.radii = scene.mover_radii
        self.v_k = scene.mover_motions.max_speeds
        self.station_points = self.point(np.arange(self.stations + 1) * self.ds)
        # Spheres that can come near a station at all: the distance from the station to
        # the segment a sphere's centre sweeps bounds its clearance there at any time.
        far = cfg.clearance_m + self.ds + self.v_k * (self.moves * self.dt)
        self.near = _swept_clearance(scene, self.station_points) < far

    # ------------------------------------------------------------------ geometry
    def point(self, s: np.ndarray) -> np.ndarray:
        """Path points at arc lengths ``s`` [m], shape (..., 3)."""
        s = np.clip(np.asarray(s, dtype=float), 0.0, self.length)
        i = np.clip(np.searchsorted(self.s0, s, side="right") - 1, 0, len(self.w) - 2)
        seg_len = self.s0[i + 1] - self.s0[i]
        frac = np.where(seg_len > 0.0, (s - self.s0[i]) / np.where(seg_len > 0, seg_len, 1.0), 0)
        return self.w[i] + frac[..., None] * (self.w[i + 1] - self.w[i])

    def node_clearance(self, station: int, spheres: np.ndarray) -> np.ndarray:
        """Clearance to ``spheres`` (indices) at ``station`` at every tick [m], shape (T, k)."""
        diff = self.centers[:, spheres, :] - self.station_points[station]
        d = np.sqrt(np.einsum("tkj,tkj->tk", diff, diff)) - self.radii[spheres]
        return d - self.scene.uav_radius

    def sampled_ok(
        self, s_a: float, s_b: float, j_a: np.ndarray, m: int, spheres: np.ndarray
    ) -> np.ndarray:
        """Whether each motion ``(s_a, j_a) -> (s_b, j_a + m)`` keeps ``clearance_m``.

        Only ``spheres`` are checked, sampled no more than ``mover_step_m`` metres of
        relative motion apart.
        """
        cfg = self.cfg
        duration = m * self.dt
        span = abs(s_b - s_a) + float(self.v_k[spheres].max()) * duration
        count = max(2, math.ceil(span / cfg.mover_step_m) + 1)
        frac = np.linspace(0.0, 1.0, count)
        points = self.point(s_a + frac * (s_b - s_a))  # (S, 3)
        t = j_a[:, None] * self.dt + frac[None, :] * duration  # (E, S)
        motions = self.scene.mover_motions
        offsets = motions.amplitudes[spheres] * np.sin(
            t[..., None] * motions.omegas[spheres] + motions.phases[spheres]
        )
        centers = (
            self.scene.mover_rest_centers[spheres] + offsets[..., None] * motions.units[spheres]
        )  # (E, S, k, 3)
        diff = centers - points[None, :, None, :]
        d = np.sqrt(np.einsum("eskj,eskj->esk", diff, diff)) - self.radii[spheres]
        return (d.min(axis=(1, 2)) - self.scene.uav_radius) >= cfg.clearance_m

    def edges(
        self,
        c_a: np.ndarray,
        c_b: np.ndarray,
        s_a: float,
        s_b: float,
        m: int,
        start: np.ndarray,
        spheres: np.ndarray,
    ) -> np.ndarray:
        """Allowed motions from ``(s_a, j)`` to ``(s_b, j + m)`` for every tick ``j`` (T,).

        Args:
            c_a: Node clearances at ``s_a`` to ``spheres`` (T, k).
            c_b: Node clearances at ``s_b`` to ``spheres`` (T, k).
            s_a: Arc length of the start [m].
            s_b: Arc length of the end [m].
            m: Duration in ticks (>= 1).
            start: Ticks the motion may start from (T,), the reachable ones.
            spheres: The spheres that can come near (indices).
        """
        margin = self.cfg.clearance_m
        ok = np.zeros(self.ticks, dtype=bool)
        n = self.ticks - m
        if n <= 0:
            return ok
        a, b = c_a[:n], c_b[m:]
        k_bound = abs(s_b - s_a) + self.v_k[spheres] * (m * self.dt)
        ends = (a.min(axis=1) >= margin) & (b.min(axis=1) >= margin) & start[:n]
        sure = ends & np.all(0.5 * (a + b - k_bound) >= margin, axis=1)
        maybe = np.flatnonzero(ends & ~sure)
        ok[:n] = sure
        if len(maybe):
            ok[maybe] = self.sampled_ok(s_a, s_b, maybe, m, spheres)
        return ok

    # ------------------------------------------------------------------ search
    def search(self) -> tuple[np.ndarray, np.ndarray, float] | MoverConflict:
        """The fastest timing on the grid as ``(waypoints, times, hover_s)``, or the conflict."""
        n_st, ticks, moves = self.stations, self.ticks, self.moves
        margin = self.cfg.clearance_m
        reach = np.zeros((n_st + 1, ticks), dtype=bool)
        moved = np.zeros((n_st + 1, ticks), dtype=bool)
        wait_ok: list[np.ndarray] = []
        move_ok: list[list[np.ndarray]] = []
        everywhere = np.ones(ticks, dtype=bool)
        seed = np.zeros(ticks, dtype=bool)
        seed[0] = True
        here = np.flatnonzero(self.near[0])
        if len(here):
            c_here = self.node_clearance(0, here)
            seed[0] = bool(c_here[0].min() >= margin)
            waits = self.edges(c_here, c_here, 0.0, 0.0, 1, everywhere, here)
        else:
            waits = everywhere
        wait_ok.append(waits)
        reach[0] = _close_under_waits(seed, waits)
        if not reach[0].any():
            return self._conflict(0, np.zeros(1, dtype=int))
        for i in range(n_st):
            s_a, s_b = i * self.ds, (i + 1) * self.ds
            spheres = np.flatnonzero(self.near[i] | self.near[i + 1])
            arrive = np.zeros(ticks, dtype=bool)
            oks = []
            if len(spheres):
                c_a = self.node_clearance(i, spheres)
                c_b = self.node_clearance(i + 1, spheres)
            for m in range(1, moves + 1):
                if len(spheres):
                    ok = self.edges(c_a, c_b, s_a, s_b, m, reach[i], spheres)
                else:
                    ok = reach[i].copy()
                    ok[ticks - m :] = False
                oks.append(ok)
                arrive[m:] |= ok[: ticks - m]
            move_ok.append(oks)
            there = np.flatnonzero(self.near[i + 1])
            if len(there):
                first = int(np.argmax(arrive)) if arrive.any() else ticks
                c_there = self.node_clearance(i + 1, there)
                waits = self.edges(c_there, c_there, s_b, s_b, 1, np.arange(ticks) >= first, there)
            else:
                waits = everywhere
            wait_ok.append(waits)
            moved[i + 1] = arrive
            reach[i + 1] = _close_under_waits(arrive, waits)
            if not reach[i + 1].any():
                return self._conflict(i + 1, np.flatnonzero(reach[i]) + 1)
        return self._trace(reach, moved, move_ok, wait_ok)

    def _conflict(self, station: int, ticks: np.ndarray) -> MoverConflict:
        """The sphere in the way at ``station`` (never reached) at the ``ticks`` it was tried.

        Of those ticks, the one where a sphere comes closest names the sphere and the time.
        """
        ticks = np.clip(ticks, 0, self.ticks - 1)
        clearances = self.node_clearance(station, np.arange(len(self.radii)))[ticks]
        k, k_sphere = np.unravel_index(int(np.argmin(clearances)), clearances.shape)
        tick = int(ticks[k])
        clearance = clearances[k]
        sphere = int(k_sphere)
        s = station * self.ds
        position = self.point(np.array(s))
        segment = int(np.clip(np.searchsorted(self.s0, s, side="right") - 1, 0, len(self.w) - 2))
        return MoverConflict(
            sphere=sphere,
            time_s=float(self.t[tick]),
            position=position,
            distance_m=float(s),
            clearance_m=float(clearance[sphere]),
            segment=segment,
        )

    def _trace(
        self,
        reach: np.ndarray,
        moved: np.ndarray,
        move_ok: list[list[np.ndarray]],
        wait_ok: list[np.ndarray],
    ) -> tuple[np.ndarray, np.ndarray, float]:
        """Trace the earliest arrival back; return the timed path and the hover time."""
        i, j = self.stations, int(np.flatnonzero(reach[self.stations])[0])
        nodes = [(i, j)]
        while (i, j) != (0, 0):
            if i > 0 and moved[i, j]:
                m = next(
                    m
                    for m in range(1, self.moves + 1)
                    if j - m >= 0 and move_ok[i - 1][m - 1][j - m]
                )
                i, j = i - 1, j - m
            else:  # hovered from the tick before
                if not (j > 0 and reach[i, j - 1] and wait_ok[i][j - 1]):
                    raise RuntimeError(f"velocity tuning: broken trace at station {i}, tick {j}")
                j -= 1
            nodes.append((i, j))
        nodes.reverse()
        return self._timed_path(nodes)

    def _timed_path(self, nodes: list[tuple[int, int]]) -> tuple[np.ndarray, np.ndarray, float]:
        """Waypoints and times of a chain of grid nodes, constant-speed runs merged."""
        # Break points: where the motion changes (hover, or another speed).
        kinds = []
        for (i0, j0), (i1, j1) in itertools.pairwise(nodes):
            kinds.append(0 if i1 == i0 else j1 - j0)
        keep = [0]
        for k in range(1, len(nodes) - 1):
            if kinds[k] != kinds[k - 1]:
                keep.append(k)
        keep.append(len(nodes) - 1)
        s_pts: list[float] = []
        t_pts: list[float] = []
        for a, b in itertools.pairwise(keep):
            (ia, ja), (ib, jb) = nodes[a], nodes[b]
            sa, sb = ia * self.ds, ib * self.ds
            ta, tb = ja * self.dt, jb * self.dt
            if not s_pts:
                s_pts.append(sa)
                t_pts.append(ta)
            if ib > ia:  # a run at constant speed: the path's vertices on the way
                inner = self.s0[(self.s0 > sa) & (self.s0 < sb)]
                for s in inner:
                    s_pts.append(float(s))
                    t_pts.append(ta + (s - sa) / (sb - sa) * (tb - ta))
            s_pts.append(sb)
            t_pts.append(tb)
        s_arr = np.array(s_pts)
        points = self.point(s_arr)
        # Vertices and the ends exactly as the static path has them.
        for k, s in enumerate(s_arr):
            hit = np.flatnonzero(self.s0 == s)
            if len(hit):
                points[k] = self.w[hit[0]]
        points[0] = self.w[0]
        points[-1] = self.w[-1]
        hover = sum(
            (nodes[k + 1][1] - nodes[k][1]) * self.dt
            for k in range(len(nodes) - 1)
            if kinds[k] == 0
        )
        return points, np.array(t_pts), float(hover)


def _swept_clearance(scene: Scene, points: np.ndarray) -> np.ndarray:
    """Lower bound of each point's clearance to each moving sphere at any time [m], (N, K).

    The distance from the point to the segment the sphere's centre sweeps
    (:meth:`~apfsa_mj.scene.MovingSphere.swept_segment`), less the radii.
    """
    out = np.empty((len(points), len(scene.moving_spheres)))
    for k, sphere in enumerate(scene.moving_spheres):
        a, b = sphere.swept_segment()
        ab = b - a
        denom = float(ab @ ab)
        u = np.zeros(len(points)) if denom == 0.0 else np.clip((points - a) @ ab / denom, 0, 1)
        nearest = a + u[:, None] * ab
        out[:, k] = np.linalg.norm(points - nearest, axis=1) - sphere.radius
    return out - scene.uav_radius


def _close_under_waits(start: np.ndarray, waits: np.ndarray) -> np.ndarray:
    """Ticks reachable from ``start`` by hovering (``waits[j]``: tick ``j`` -> ``j + 1``)."""
    ticks = len(start)
    idx = np.arange(ticks)
    last_start = np.maximum.accumulate(np.where(start, idx, -1))
    # A break at tick j: j cannot be reached by hovering from j - 1.
    breaks = np.concatenate([[0], np.where(~waits[: ticks - 1], idx[1:], 0)])
    last_break = np.maximum.accumulate(breaks)
    return (last_start >= 0) & (last_start >= last_break)
