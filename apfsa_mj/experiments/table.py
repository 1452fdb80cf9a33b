"""The bench's CSV files: their columns, how a cell is written, how a file is written.

``runs.csv`` has one row per run (:data:`RUN_COLUMNS`), ``summary.csv`` one per scenario
and planner (:data:`SUMMARY_COLUMNS`), ``paired.csv`` one per scenario and pair of
planners (:data:`PAIRED_COLUMNS`). Every cell is text: floats with six decimals
(:func:`float_cell`), flags ``"0"`` / ``"1"`` (:func:`flag_cell`), ``""`` for none. A
run that raised an exception has a ``reason`` starting with :data:`ERROR_PREFIX`
(:func:`is_error`). Files are written whole and atomically (:func:`write_csv`); the
append-only journal of a running bench is :class:`apfsa_mj.experiments.pool.Journal`.
"""

from __future__ import annotations

import csv
import io
import math
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

from apfsa_mj.io import atomic_write_text

__all__ = [
    "ERROR_PREFIX",
    "FLIGHT_COLUMNS",
    "PAIRED_COLUMNS",
    "ROW_FORMAT",
    "RUN_COLUMNS",
    "SUMMARY_COLUMNS",
    "WALL_CLOCK_COLUMNS",
    "csv_text",
    "flag_cell",
    "float_cell",
    "is_error",
    "summary_cell",
    "write_csv",
    "write_runs",
    "write_summary",
]

# Column layout of runs.csv (a file format, not a tunable).
FLIGHT_COLUMNS: tuple[str, ...] = (
    "flown",
    "reached",
    "collided",
    "contacts",
    "no_fly_violations",
    "end_reason",
    "min_clearance_m",
    # Flight quality (metrics.json's flight_quality, apfsa_mj.flight.quality).
    "flight_time_s",
    "ref_accel_p99",
    "ref_accel_max",
    "flown_accel_p99",
    "flown_accel_max",
    "ref_jerk_p99",
    "flown_jerk_p99",
    "body_rate_p99",
    "motor_limit_fraction",
    "min_height_m",
    "energy_paper_j",
    "energy_rotor_j",
)
RUN_COLUMNS: tuple[str, ...] = (
    "scenario",
    "planner",
    "seed",
    "config_hash",
    "label",
    "budget_s",
    "success",
    "reason",
    "length_m",
    "straight_line_m",
    "planning_time_s",
    "energy_j",
    "sa_escapes",
    "waypoints",
    "path_verified",
    "path_clearance_m",
    "static_success",
    "movers_clear",
    "retimed",
    "arrival_s",
    "passage_m",
    "reproducible",
    *FLIGHT_COLUMNS,
)
# Columns that depend on the wall clock even for a reproducible run.
WALL_CLOCK_COLUMNS: tuple[str, ...] = ("planning_time_s",)
SUMMARY_COLUMNS: tuple[str, ...] = (
    "scenario",
    "planner",
    "label",
    "budget_s",
    "runs",
    "successes",
    "success_rate",
    "success_ci_low",
    "success_ci_high",
    "static_success_rate",
    "length_best_m",
    "length_mean_m",
    "length_mean_ci_low_m",
    "length_mean_ci_high_m",
    "length_worst_m",
    "length_over_straight_mean",
    "ratio_to_best_best",
    "ratio_to_best_mean",
    "ratio_to_best_mean_ci_low",
    "ratio_to_best_mean_ci_high",
    "ratio_to_best_worst",
    "time_median_s",
    "time_p95_s",
    "sa_escapes_mean",
    "movers_clear_rate",
    "retimed",
    "straight_obstruction",
    "obstacle_density",
    "narrowest_passage_m",
    "errors",
    "flown",
    "collision_free_rate",
    "flight_success_rate",
)
# Version of the row semantics, part of every config hash and of bench.json (3: success
# is the timed verdict, with the static-only one beside it).
ROW_FORMAT = 3
# Columns of paired.csv: one paired comparison of two planners' lengths.
PAIRED_COLUMNS: tuple[str, ...] = (
    "scenario",
    "a",
    "b",
    "pairs",
    "ratio_mean",
    "ratio_ci_low",
    "ratio_ci_high",
    "differs",
)
# Start of the ``reason`` of a run that raised an exception.
ERROR_PREFIX = "error:"


def is_error(row: Mapping[str, str]) -> bool:
    """Whether the run of ``row`` raised an exception (it is retried by the next bench)."""
    return row["reason"].startswith(ERROR_PREFIX)


def float_cell(value: float | None) -> str:
    """A float with six decimals; ``inf`` / ``nan`` as Python writes them; None as ``""``."""
    if value is None:
        return ""
    if not math.isfinite(value):
        return str(value)
    return f"{value:.6f}"


def flag_cell(value: bool) -> str:
    """``"1"`` or ``"0"``."""
    return "1" if value else "0"


def summary_cell(value: Any) -> str:
    """A cell of ``summary.csv``: None as ``""``, floats as :func:`float_cell`."""
    if value is None:
        return ""
    if isinstance(value, float):
        return float_cell(value)
    return str(value)


def csv_text(columns: Sequence[str], rows: Iterable[Mapping[str, Any]], header: bool) -> str:
    """CSV text of ``rows`` in ``columns`` (a missing cell is empty), one line per row."""
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    if header:
        writer.writerow(columns)
    for row in rows:
        writer.writerow([row.get(c, "") for c in columns])
    return buf.getvalue()


def write_csv(path: Path, columns: Sequence[str], rows: Iterable[Mapping[str, Any]]) -> Path:
    """Write a header and ``rows`` to ``path`` atomically; return the path."""
    atomic_write_text(path, csv_text(columns, rows, header=True))
    return path


def write_runs(path: Path, rows: Iterable[Mapping[str, str]]) -> Path:
    """Write ``runs.csv`` (or ``stale-runs.csv``) whole and atomically; return the path."""
    return write_csv(path, RUN_COLUMNS, rows)


def write_summary(path: Path, summary: Iterable[Mapping[str, Any]]) -> Path:
    """Write ``summary.csv`` (cells by :func:`summary_cell`) atomically; return the path."""
    return write_csv(
        path, SUMMARY_COLUMNS, ({k: summary_cell(v) for k, v in s.items()} for s in summary)
    )
