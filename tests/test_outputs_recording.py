"""The Rerun recording (``apfsa_mj.outputs.recording``): entities, the sim_time timeline."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import rerun.chunk

from apfsa_mj.flight.log import FlightRecorder
from apfsa_mj.outputs.recording import TIMELINE, write_recording
from apfsa_mj.scene import Cylinder, Sphere
from apfsa_mj.sim.simulation import Simulation
from tests.flight import RecordedRun, corridor, line_log

RERUN = Path(sys.executable).with_name("rerun")


def _chunks(path: Path) -> dict[str, list[rerun.chunk.Chunk]]:
    out: dict[str, list[rerun.chunk.Chunk]] = {}
    for chunk in rerun.chunk.RrdReader(str(path)).stream():
        out.setdefault(chunk.entity_path, []).append(chunk)
    return out


def _verify(path: Path) -> None:
    proc = subprocess.run(
        [str(RERUN), "rrd", "verify", str(path)], capture_output=True, text=True, check=False
    )
    assert proc.returncode == 0, proc.stderr


def test_recording_holds_the_scene_the_flight_and_the_plots(recorded: RecordedRun) -> None:
    out, metrics, scene = recorded.out, recorded.metrics, recorded.scene
    chunks = _chunks(out / "run.rrd")
    for entity in (
        "/world/trees",
        "/world/no_fly",
        "/world/movers/0/sphere",
        "/world/planned_path",
        "/world/uav/body",
        "/world/bounds",
    ):
        assert entity in chunks and all(c.is_static for c in chunks[entity]), entity
    for entity in (
        "/world/uav",
        "/world/movers/0",
        "/world/flown_path",
        "/world/forces/attractive",
        "/world/forces/repulsive",
        "/world/forces/resultant",
        "/plots/speed",
        "/plots/altitude",
        "/plots/motors",
        "/plots/clearance_trees",
        "/plots/energy_j",  # the paper's energy (eq. 5) beside the rotor energy
        "/plots/body_rate",
    ):
        assert entity in chunks, entity
        assert any("sim_time" in c.timeline_names for c in chunks[entity]), entity
    # The logged poses reproduce the flown length of metrics.json.
    batch = next(c for c in chunks["/world/uav"] if not c.is_static).to_record_batch()
    names = batch.schema.names
    translations = np.array(
        [row[0] for row in batch.column(names.index("Transform3D:translation")).to_pylist()]
    )
    assert len(translations) == metrics["control_steps"]
    flown = np.linalg.norm(np.diff(translations, axis=0), axis=1).sum()
    assert flown == pytest.approx(metrics["flown_length_m"], rel=1e-4)
    trees = chunks["/world/trees"][0].to_record_batch()
    radii = trees.column(trees.schema.names.index("Cylinders3D:radii")).to_pylist()[0]
    assert radii == pytest.approx(list(scene.cylinder_radii))


def test_rerun_cli_verifies_the_recording(recorded: RecordedRun) -> None:
    _verify(recorded.out / "run.rrd")


def test_a_log_is_written_with_its_escapes_and_series_on_the_sim_time_timeline(
    tmp_path: Path,
) -> None:
    scene = corridor(
        cylinders=(Cylinder(center=(30.0, 14.0), radius=1.0, height=6.0),),
        spheres=(Sphere(center=(40.0, 4.0, 4.0), radius=2.0),),
    )
    sim = Simulation.from_scene(scene)
    log = line_log(sim, scene.start, (4.0, 0.0, 0.0), rows=120, escape_ticks=(5, 20))
    series = {"speed": (log.t, log.speed), "made_up": (log.t[::2], np.arange(60.0))}
    path = write_recording(
        tmp_path / "run.rrd", scene, log, planned_path=None, series=series, recording_id="rid"
    )
    assert path == tmp_path / "run.rrd" and sorted(p.name for p in tmp_path.iterdir()) == [
        "run.rrd"
    ]
    _verify(path)
    chunks = _chunks(path)
    for entity in (
        "/world/uav",
        "/world/flown_path",
        "/world/sa_escapes",
        "/events",
        "/world/forces/resultant",
        "/plots/speed",
        "/plots/made_up",
    ):
        timed = [c for c in chunks[entity] if not c.is_static]
        assert timed and all(TIMELINE in c.timeline_names for c in timed), entity
    # No movers and no plan in this recording.
    assert not any(e.startswith("/world/movers") for e in chunks)
    assert "/world/planned_path" not in chunks
    # One escape point per escape tick, at the tick's time.
    escapes = sum(c.num_rows for c in chunks["/world/sa_escapes"] if not c.is_static)
    assert escapes == 2
    # The CLI's listing shows one pose per control step and one value per series sample.
    listing = subprocess.run(
        [str(RERUN), "rrd", "print", "-v", str(path)], capture_output=True, text=True, check=True
    ).stdout
    rows = {m[2]: int(m[1]) for m in re.finditer(r"with (\d+) rows .*? - (/\S+) -", listing)}
    assert rows["/world/uav"] == 120 and rows["/plots/made_up"] == 60


def test_an_empty_log_still_gives_a_valid_recording_of_the_scene(tmp_path: Path) -> None:
    scene = corridor(cylinders=(Cylinder(center=(30.0, 14.0), radius=1.0, height=6.0),))
    empty = FlightRecorder(nq=7, n_movers=0).finish()
    path = write_recording(tmp_path / "run.rrd", scene, empty)
    _verify(path)
    chunks = _chunks(path)
    assert "/world/trees" in chunks and "/world/uav/body" in chunks
    assert "/world/uav" not in chunks and "/world/flown_path" not in chunks


def test_the_terrain_is_a_mesh_coloured_by_height_in_the_recording(tmp_path: Path) -> None:
    from apfsa_mj.outputs.recording import terrain_mesh
    from tests.terrain import ridge_scene

    scene = ridge_scene()
    terrain = scene.terrain
    assert terrain is not None
    vertices, triangles, colours = terrain_mesh(terrain)
    assert len(vertices) == terrain.rows * terrain.cols
    np.testing.assert_allclose(vertices[:, 2], terrain.heights.ravel())
    np.testing.assert_allclose(
        vertices[:, 2], terrain.height(vertices[:, 0], vertices[:, 1]), atol=1e-9
    )
    assert len(triangles) == 2 * (terrain.rows - 1) * (terrain.cols - 1)
    # The first cell's triangles follow MuJoCo's diagonal: (0,0)-(0,1)-(1,1), (0,0)-(1,1)-(1,0).
    cols = terrain.cols
    assert triangles[0].tolist() == [0, 1, cols + 1]
    assert triangles[len(triangles) // 2].tolist() == [0, cols + 1, cols]
    # Higher ground is paler: the colour's brightness grows with the height (on average).
    brightness = colours.astype(float).sum(axis=1)
    assert np.corrcoef(brightness, vertices[:, 2])[0, 1] > 0.5
    # A big terrain is strided to at most 256 samples a side.
    from apfsa_mj.scene.terrain import Terrain

    big = Terrain(origin=(0.0, 0.0), cell=1.0, elevation=np.zeros((1000, 600)))
    assert len(terrain_mesh(big)[0]) <= 256 * 256
    sim = Simulation.from_scene(scene)
    log = line_log(sim, scene.start, (0.0, 0.0, 1.0), rows=10)
    path = write_recording(tmp_path / "run.rrd", scene, log)
    _verify(path)
    chunks = _chunks(path)
    assert "/world/terrain" in chunks and all(c.is_static for c in chunks["/world/terrain"])
