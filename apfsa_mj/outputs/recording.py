"""Write a flight as a Rerun recording (``run.rrd``) on the simulation time line.

Entities (all under the ``sim_time`` time line, scene entities static):

* ``world/terrain`` (``Mesh3D``, coloured by height; at most 256 x 256 samples, strided),
  ``world/trees`` (``Cylinders3D``), ``world/no_fly`` (translucent ``Ellipsoids3D``),
  ``world/bounds`` (``Boxes3D``), ``world/start_goal`` (``Points3D``);
* ``world/movers/<i>``: ``Transform3D`` per control step, child ``sphere`` (``Ellipsoids3D``);
* ``world/uav``: ``Transform3D`` per control step, child ``body`` (a ``Boxes3D`` marker);
* ``world/planned_path`` and ``world/flown_path`` (``LineStrips3D``);
* ``world/forces/{attractive,repulsive,resultant}`` (``Arrows3D`` per guidance tick);
* ``world/sa_escapes`` (``Points3D``) and ``events`` (``TextLog``) for SA escapes;
* ``plots/<name>``: ``Scalars`` time series (speed, altitude, clearance, motors, ...).

A blueprint opens a 3D view beside the plots.
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from pathlib import Path

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from apfsa_mj.exceptions import OutputError
from apfsa_mj.flight.log import FlightLog
from apfsa_mj.io import atomic_write_bytes, replace_refusal
from apfsa_mj.scene import Scene
from apfsa_mj.scene.terrain import Terrain
from apfsa_mj.sim.world import terrain_texture

TIMELINE = "sim_time"
APPLICATION_ID = "apfsa-mj"

Series = Mapping[str, tuple[np.ndarray, np.ndarray]]


def _blueprint(series_names: list[str]) -> rrb.Blueprint:
    plots = [rrb.TimeSeriesView(origin=f"/plots/{name}", name=name) for name in series_names]
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Spatial3DView(origin="/world", name="3D"),
            rrb.Vertical(*plots) if plots else rrb.TextLogView(origin="/events"),
            column_shares=[3, 2],
        ),
        collapse_panels=True,
    )


def _quat_xyzw(wxyz: np.ndarray) -> np.ndarray:
    return np.asarray(wxyz, dtype=float)[:, [1, 2, 3, 0]]


def terrain_mesh(
    terrain: Terrain, max_samples: int = 256
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(vertices (V, 3), triangles (T, 3), colours (V, 3) uint8)`` of ``terrain``.

    The samples strided to at most ``max_samples`` a side, triangulated along MuJoCo's
    diagonal, coloured as the video's texture (:func:`apfsa_mj.sim.world.terrain_texture`).
    """
    step = max(1, -(-max(terrain.rows, terrain.cols) // max_samples))
    h = terrain.heights[::step, ::step]
    rows, cols = h.shape
    ys = terrain.origin[1] + terrain.cell * step * np.arange(rows)
    xs = terrain.origin[0] + terrain.cell * step * np.arange(cols)
    gx, gy = np.meshgrid(xs, ys)
    vertices = np.column_stack([gx.ravel(), gy.ravel(), h.ravel()])
    i, j = np.meshgrid(np.arange(rows - 1), np.arange(cols - 1), indexing="ij")
    v00 = (i * cols + j).ravel()
    v01, v10, v11 = v00 + 1, v00 + cols, v00 + cols + 1
    triangles = np.concatenate(
        [np.column_stack([v00, v01, v11]), np.column_stack([v00, v11, v10])]
    )
    colours = terrain_texture(terrain, max_size=max_samples).reshape(-1, 3)
    return vertices, triangles, colours


def _log_scene(rec: rr.RecordingStream, scene: Scene) -> None:
    if scene.terrain is not None:
        vertices, triangles, colours = terrain_mesh(scene.terrain)
        rec.log(
            "world/terrain",
            rr.Mesh3D(
                vertex_positions=vertices, triangle_indices=triangles, vertex_colors=colours
            ),
            static=True,
        )
    if scene.cylinders:
        h = scene.cylinder_heights
        centers = np.column_stack([scene.cylinder_centers, 0.5 * h])
        rec.log(
            "world/trees",
            rr.Cylinders3D(
                lengths=h, radii=scene.cylinder_radii, centers=centers,
                colors=[[110, 80, 50]], fill_mode="solid",
            ),
            static=True,
        )
    if scene.spheres:
        rec.log(
            "world/no_fly",
            rr.Ellipsoids3D(
                centers=scene.sphere_centers,
                half_sizes=np.repeat(scene.sphere_radii[:, None], 3, axis=1),
                colors=[[230, 40, 40, 70]], fill_mode="solid",
            ),
            static=True,
        )
    lo, hi = scene.lower, scene.upper
    rec.log(
        "world/bounds",
        rr.Boxes3D(centers=[(lo + hi) / 2], half_sizes=[(hi - lo) / 2], colors=[[150, 150, 150]]),
        static=True,
    )
    rec.log(
        "world/start_goal",
        rr.Points3D(
            [scene.start, scene.goal], colors=[[40, 200, 40], [250, 200, 0]], radii=1.0,
            labels=["start", "goal"],
        ),
        static=True,
    )


def write_recording(
    path: str | os.PathLike[str],
    scene: Scene,
    log: FlightLog,
    planned_path: np.ndarray | None = None,
    series: Series | None = None,
    recording_id: str | None = None,
) -> Path:
    """Write ``log`` (and the scene) to an ``.rrd`` file.

    The recording is encoded in memory and written with
    :func:`apfsa_mj.io.atomic_write_bytes` (a temporary name, then a rename), so the
    file is complete or absent. Rerun's own file sink is not used: when its disk is
    full it logs the error and then blocks the process forever in ``flush``.

    Args:
        path: Target ``.rrd`` path.
        scene: The scene flown.
        log: The flight.
        planned_path: Planned waypoints (M, 3) [m], if any.
        series: Extra time series ``{name: (t, values)}``; ``values`` (N,) or (N, k).
        recording_id: Rerun recording id (default: the file's folder name).

    Returns:
        The written path.

    Raises:
        OutputError: When the file cannot be written (a full disk, ...) or ``path`` is
            not a regular file outputs may replace; nothing is left behind.
    """
    target = Path(path)
    refusal = replace_refusal(target)
    if refusal is not None:
        raise OutputError(f"{target}: {refusal}")
    series = dict(series or {})
    rec = rr.RecordingStream(APPLICATION_ID, recording_id=recording_id or target.parent.name)
    stream = rr.binary_stream(recording=rec)
    rec.send_blueprint(_blueprint(list(series)), make_active=False, make_default=True)
    try:
        _log_scene(rec, scene)
        time = [rr.TimeColumn(TIMELINE, duration=log.t)]
        if len(log):
            rec.send_columns(
                "world/uav",
                indexes=time,
                columns=rr.Transform3D.columns(
                    translation=log.position, quaternion=_quat_xyzw(log.quaternion)
                ),
            )
        rec.log(
            "world/uav/body",
            rr.Boxes3D(half_sizes=[[0.25, 0.25, 0.06]], colors=[[30, 120, 255]], fill_mode="solid"),
            static=True,
        )
        for i, radius in enumerate(scene.mover_radii):
            if len(log):
                rec.send_columns(
                    f"world/movers/{i}",
                    indexes=time,
                    columns=rr.Transform3D.columns(translation=log.mover_positions[:, i, :]),
                )
            rec.log(
                f"world/movers/{i}/sphere",
                rr.Ellipsoids3D(half_sizes=[[radius] * 3], colors=[[250, 130, 0, 140]],
                                fill_mode="solid"),
                static=True,
            )
        if planned_path is not None and len(planned_path) > 1:
            rec.log(
                "world/planned_path",
                rr.LineStrips3D([np.asarray(planned_path)], colors=[[250, 200, 0]], radii=0.15),
                static=True,
            )
        if len(log) > 1:
            rec.set_time(TIMELINE, duration=float(log.t[-1]))
            rec.log(
                "world/flown_path",
                rr.LineStrips3D([log.position], colors=[[30, 120, 255]], radii=0.12),
            )
        _log_guidance(rec, log)
        for name, (t, values) in series.items():
            v = np.asarray(values, dtype=float)
            rec.send_columns(
                f"plots/{name}",
                indexes=[rr.TimeColumn(TIMELINE, duration=np.asarray(t, dtype=float))],
                columns=rr.Scalars.columns(scalars=v),
            )
        rec.flush()
        data = stream.read(flush=True) or b""
    finally:
        rec.disconnect()
    atomic_write_bytes(target, data)
    return target


def _log_guidance(rec: rr.RecordingStream, log: FlightLog) -> None:
    g = len(log.guidance_t)
    if g == 0:
        return
    # Force arrows start at the UAV position at each guidance tick, scaled to <= 5 m.
    idx = np.clip(np.searchsorted(log.t, log.guidance_t), 0, max(len(log.t) - 1, 0))
    origins = log.position[idx] if len(log.t) else np.zeros((g, 3))
    scale = max(float(np.linalg.norm(log.resultant, axis=1).max()), 1e-9) / 5.0
    time = [rr.TimeColumn(TIMELINE, duration=log.guidance_t)]
    colors = {"attractive": [40, 200, 40], "repulsive": [230, 40, 40], "resultant": [250, 250, 250]}
    for name, vectors in (
        ("attractive", log.attractive),
        ("repulsive", log.repulsive),
        ("resultant", log.resultant),
    ):
        rec.send_columns(
            f"world/forces/{name}",
            indexes=time,
            columns=rr.Arrows3D.columns(origins=origins, vectors=vectors / scale).partition(
                [1] * g
            ),
        )
        rec.log(f"world/forces/{name}", rr.Arrows3D.from_fields(colors=[colors[name]]),
                static=True)
    escapes = np.flatnonzero(log.escape)
    for k in escapes:
        rec.set_time(TIMELINE, duration=float(log.guidance_t[k]))
        rec.log("world/sa_escapes", rr.Points3D([origins[k]], colors=[[200, 0, 200]], radii=0.8))
        rec.log("events", rr.TextLog(f"SA escape at t = {log.guidance_t[k]:.2f} s"))
