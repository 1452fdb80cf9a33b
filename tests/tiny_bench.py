"""Helpers for the experiments tests: a tiny bench through the CLI, and reading its CSVs."""

from __future__ import annotations

import csv
import os
import time
from pathlib import Path

from apfsa_mj.experiments.table import WALL_CLOCK_COLUMNS

SCENES = ("paper-local-minimum", "paper-unreachable-target")
PLANNERS = ("apf", "apfsa", "astar")
RUNS = 3
EXPECTED_COLUMNS = [
    "scenario", "planner", "seed", "config_hash", "label", "budget_s", "success", "reason",
    "length_m", "straight_line_m", "planning_time_s", "energy_j", "sa_escapes", "waypoints",
    "path_verified", "path_clearance_m", "static_success", "movers_clear", "retimed",
    "arrival_s", "passage_m", "reproducible", "flown", "reached", "collided", "contacts",
    "no_fly_violations", "end_reason", "min_clearance_m",
    "flight_time_s", "ref_accel_p99", "ref_accel_max", "flown_accel_p99", "flown_accel_max",
    "ref_jerk_p99", "flown_jerk_p99", "body_rate_p99", "motor_limit_fraction", "min_height_m",
    "energy_paper_j", "energy_rotor_j",
]  # fmt: skip
FLIGHT = ["reached", "collided", "contacts", "no_fly_violations", "end_reason",
          "min_clearance_m", "flight_time_s", "ref_accel_p99", "ref_accel_max",
          "flown_accel_p99", "flown_accel_max", "ref_jerk_p99", "flown_jerk_p99",
          "body_rate_p99", "motor_limit_fraction", "min_height_m", "energy_paper_j",
          "energy_rotor_j"]  # fmt: skip


def tiny_args(out: Path, *extra: str, jobs: int = 2) -> list[str]:
    """``apfsa-mj bench`` arguments of the tiny bench (SCENES x PLANNERS x RUNS)."""
    return [
        "bench", "--scenarios", ",".join(SCENES), "--planners", ",".join(PLANNERS),
        "--runs", str(RUNS), "--jobs", str(jobs), "--budget", "0.1", "--out", str(out),
        "--quiet", *extra,
    ]  # fmt: skip


def read_csv(path: Path) -> list[dict[str, str]]:
    """Rows of a CSV file as dicts."""
    with path.open(newline="", encoding="utf-8") as handle:
        return list(csv.DictReader(handle))


def deterministic_view(rows: list[dict[str, str]]) -> list[dict[str, str]]:
    """Rows without the wall-clock columns (and, for runs that ended on the clock, paths)."""
    out = []
    for row in rows:
        keep = {k: v for k, v in row.items() if k not in WALL_CLOCK_COLUMNS}
        if row["reproducible"] != "1":
            keep = {k: keep[k] for k in ("scenario", "planner", "seed", "config_hash")}
        out.append(keep)
    return out


def group_ends(pgid: int, timeout: float = 10.0) -> bool:
    """Whether every process of group ``pgid`` is gone within ``timeout`` seconds."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        try:
            os.killpg(pgid, 0)
        except ProcessLookupError:
            return True
        time.sleep(0.05)
    return False
