"""The flight log (``apfsa_mj.flight.log``): recorder rows, the arrays, ``trajectory.csv``."""

from __future__ import annotations

import csv
import io
from pathlib import Path

import numpy as np
import pytest

from apfsa_mj.flight.log import CSV_COLUMNS, FlightLog, FlightRecorder
from tests.flight import RecordedRun


def three_rows() -> FlightLog:
    """A log of 3 control steps (a 3-4-5 triangle flown), 2 guidance ticks, one mover."""
    rec = FlightRecorder(nq=9, n_movers=1)
    positions = [(0.0, 0.0, 1.0), (3.0, 0.0, 1.0), (3.0, 4.0, 1.0)]
    for k, p in enumerate(positions):
        rec.control_step(
            0.01 * k,
            p,
            (1.0, 2.0, 2.0),
            (1.0, 0.0, 0.0, 0.0),
            (0.1, 0.2, 0.3),
            np.array([3.0, 3.1, 3.2, 3.3]) + k,
            (p[0] + 0.5, p[1], p[2]),
            (1.0, 0.0, 0.0),
            0.25 * k,
            (k == 2, 0, 0, int(k == 1), 0),
            np.array([[10.0, 0.0, 2.0 + k]]),
            np.arange(9.0) + 10 * k,
        )
    rec.guidance_tick(
        0.0,
        np.array([1.0, 0.0, 0.0]),
        np.array([0.0, 1.0, 0.0]),
        np.array([1.0, 1.0, 0.0]),
        50.0,
        False,
    )
    rec.guidance_tick(
        0.02,
        np.array([2.0, 0.0, 0.0]),
        np.array([0.0, 2.0, 0.0]),
        np.array([2.0, 2.0, 0.0]),
        45.0,
        True,
    )
    assert len(rec) == 3
    return rec.finish()


def test_the_recorder_freezes_rows_into_arrays() -> None:
    log = three_rows()
    assert len(log) == 3
    np.testing.assert_allclose(log.t, [0.0, 0.01, 0.02])
    np.testing.assert_array_equal(log.position[2], [3.0, 4.0, 1.0])
    np.testing.assert_array_equal(log.velocity[0], [1.0, 2.0, 2.0])
    np.testing.assert_array_equal(log.quaternion[1], [1.0, 0.0, 0.0, 0.0])
    np.testing.assert_array_equal(log.angular_velocity[1], [0.1, 0.2, 0.3])
    np.testing.assert_array_equal(log.motor[1], [4.0, 4.1, 4.2, 4.3])
    np.testing.assert_array_equal(log.ref_position[1], [3.5, 0.0, 1.0])
    np.testing.assert_array_equal(log.ref_yaw, [0.0, 0.25, 0.5])
    np.testing.assert_array_equal(log.tree_contact, [0, 0, 1])
    np.testing.assert_array_equal(log.no_fly_violation, [0, 1, 0])
    assert log.tree_contact.dtype.kind == "i"
    assert log.mover_positions.shape == (3, 1, 3) and log.mover_positions[2, 0, 2] == 4.0
    assert log.qpos.shape == (3, 9) and log.qpos[1, 0] == 10.0
    np.testing.assert_array_equal(log.guidance_t, [0.0, 0.02])
    np.testing.assert_array_equal(log.resultant[1], [2.0, 2.0, 0.0])
    np.testing.assert_array_equal(log.temperature, [50.0, 45.0])
    np.testing.assert_array_equal(log.escape, [False, True])


def test_the_recorder_copies_the_arrays_it_is_given() -> None:
    rec = FlightRecorder(nq=2, n_movers=0)
    qpos = np.array([1.0, 2.0])
    rec.control_step(
        0.0,
        (0, 0, 0),
        (0, 0, 0),
        (1, 0, 0, 0),
        (0, 0, 0),
        (0, 0, 0, 0),
        (0, 0, 0),
        (0, 0, 0),
        0.0,
        (0, 0, 0, 0, 0),
        np.zeros((0, 3)),
        qpos,
    )
    qpos[0] = 99.0
    assert rec.finish().qpos[0, 0] == 1.0


def test_an_empty_log_has_empty_arrays_of_the_right_width() -> None:
    log = FlightRecorder(nq=7, n_movers=2).finish()
    assert len(log) == 0 and log.flown_length == 0.0
    assert log.position.shape == (0, 3) and log.qpos.shape == (0, 7)
    assert log.mover_positions.shape == (0, 2, 3) and log.attractive.shape == (0, 3)


def test_flown_length_and_speed() -> None:
    log = three_rows()
    assert log.flown_length == pytest.approx(3.0 + 4.0)
    np.testing.assert_allclose(log.speed, [3.0, 3.0, 3.0])  # |(1, 2, 2)|


def test_the_csv_has_the_documented_columns_and_reads_back(tmp_path: Path) -> None:
    log = three_rows()
    path = tmp_path / "trajectory.csv"
    log.write_csv(str(path))
    text = path.read_text()
    rows = list(csv.reader(io.StringIO(text)))
    assert tuple(rows[0]) == CSV_COLUMNS and len(CSV_COLUMNS) == 30
    assert len(rows) == 1 + len(log)
    table = np.array([[float(v) for v in row] for row in rows[1:]])
    np.testing.assert_allclose(table, log.csv_rows(), rtol=1e-6, atol=1e-6)
    assert rows[2][0] == "0.010000"  # time with 6 decimals
    assert rows[3][CSV_COLUMNS.index("tree_contact")] == "1"  # flags as integers
    assert rows[2][CSV_COLUMNS.index("no_fly_violation")] == "1"
    assert not list(tmp_path.glob(".*"))  # written through a temporary file, renamed


def test_trajectory_csv_has_one_row_per_control_step(recorded: RecordedRun) -> None:
    out, metrics = recorded.out, recorded.metrics
    with (out / "trajectory.csv").open() as handle:
        rows = list(csv.DictReader(handle))
    assert list(rows[0])[:4] == ["t", "x", "y", "z"]
    assert len(rows) == metrics["control_steps"]
    t = np.array([float(r["t"]) for r in rows])
    assert np.all(np.diff(t) > 0)
    assert np.allclose(np.diff(t), 0.01, atol=1e-6)  # 100 Hz control
    xyz = np.array([[float(r[k]) for k in "xyz"] for r in rows])
    flown = np.linalg.norm(np.diff(xyz, axis=0), axis=1).sum()
    assert flown == pytest.approx(metrics["flown_length_m"], rel=1e-4)
    for column in ("motor1", "ref_x", "tree_contact", "no_fly_violation", "qw"):
        assert column in rows[0]


def _recorded(block: int, rows: int, ticks: int) -> FlightRecorder:
    rng = np.random.default_rng(5)
    rec = FlightRecorder(nq=7, n_movers=2, block=block)
    for k in range(rows):
        v = rng.normal(size=30)
        rec.control_step(
            0.01 * k, v[0:3], v[3:6], v[6:10], v[10:13], v[13:17], v[17:20], v[20:23],
            float(v[23]), (k % 2, 0, 1, 0, k % 3 == 0), rng.normal(size=(2, 3)),
            rng.normal(size=7),
        )
        if k < ticks:
            rec.guidance_tick(0.04 * k, v[0:3], v[3:6], v[6:9], float(v[9]), bool(k % 2))
    return rec


def test_blocks_of_rows_freeze_and_write_the_same_log_as_one_block(tmp_path: Path) -> None:
    small = _recorded(block=3, rows=20, ticks=7)
    whole = _recorded(block=10_000, rows=20, ticks=7)
    assert len(small) == len(whole) == 20
    # Six full blocks of three rows kept as they are; two rows in the seventh.
    assert len(small._packed) == 6 and small._fill == 2
    a, b = small.finish(), whole.finish()
    for name in ("t", "position", "motor", "tree_contact", "mover_positions", "qpos",
                 "guidance_t", "resultant", "escape"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name))
    a.write_csv(str(tmp_path / "a.csv"), block=4)
    b.write_csv(str(tmp_path / "b.csv"))
    text = (tmp_path / "a.csv").read_text()
    assert text == (tmp_path / "b.csv").read_text()
    assert len(text.splitlines()) == 21
    assert not list(tmp_path.glob(".*.tmp"))  # written through a temporary file, renamed


def test_over_terrain_the_csv_adds_height_above_ground_and_the_terrain_flag(
    tmp_path: Path,
) -> None:
    from apfsa_mj.flight.log import TERRAIN_COLUMNS, with_terrain
    from apfsa_mj.scene.terrain import Terrain

    # Ground rising 0.1 m per metre along x: at (0,0) 0 m, at (3,0) and (3,4) 0.3 m.
    terrain = Terrain(origin=(-1.0, -1.0), cell=1.0,
                      elevation=np.tile(0.1 * (np.arange(8.0) - 1.0).clip(0), (8, 1)))
    log = with_terrain(three_rows(), terrain, [2])
    assert log.agl is not None and log.terrain_contact is not None
    np.testing.assert_allclose(log.agl, [1.0, 0.7, 0.7], atol=1e-6)
    assert log.terrain_contact.tolist() == [0, 0, 1]
    path = tmp_path / "trajectory.csv"
    log.write_csv(str(path))
    rows = list(csv.reader(io.StringIO(path.read_text())))
    assert tuple(rows[0]) == CSV_COLUMNS + TERRAIN_COLUMNS == log.columns
    assert [float(r[-2]) for r in rows[1:]] == pytest.approx([1.0, 0.7, 0.7], abs=1e-6)
    assert [r[-1] for r in rows[1:]] == ["0", "0", "1"]
    np.testing.assert_allclose(
        np.array([[float(v) for v in r] for r in rows[1:]]), log.csv_rows(), atol=1e-6
    )
    # Without terrain the columns are as they always were.
    assert three_rows().columns == CSV_COLUMNS


def test_rows_appended_in_runs_are_the_rows_appended_one_by_one() -> None:
    """``control_rows`` (the compiled control steps' runs of rows) across block
    boundaries, between single rows, and after a ``finish``: the same log."""
    one = _recorded(block=3, rows=20, ticks=0)
    log = one.finish()
    rows = np.column_stack([
        log.t, log.position, log.velocity, log.quaternion, log.angular_velocity, log.motor,
        log.ref_position, log.ref_velocity, log.ref_yaw, log.tree_contact,
        log.ground_contact, log.mover_contact, log.no_fly_violation, log.out_of_bounds,
    ])
    runs = FlightRecorder(nq=7, n_movers=2, block=3)
    for start, stop in ((0, 1), (1, 6), (6, 7), (7, 20)):
        if stop - start == 1:  # a single row, as the Python loop logs it
            r = rows[start]
            runs.control_step(r[0], r[1:4], r[4:7], r[7:11], r[11:14], r[14:18], r[18:21],
                              r[21:24], r[24], tuple(int(v) for v in r[25:30]),
                              log.mover_positions[start], log.qpos[start])
        else:
            runs.control_rows(rows[start:stop], log.qpos[start:stop],
                              log.mover_positions[start:stop])
        if start == 6:
            runs.finish()  # the recorder stays usable
    assert len(runs) == 20
    again = runs.finish()
    for name in ("t", "position", "motor", "ref_yaw", "out_of_bounds", "mover_positions",
                 "qpos"):
        np.testing.assert_array_equal(getattr(again, name), getattr(log, name))
