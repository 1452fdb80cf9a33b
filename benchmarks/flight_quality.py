"""What guidance asks of the quadrotor, and what it flies: flight quality from trajectory.csv.

Flies, through the command line (``python -m apfsa_mj fly ... --no-video``, seed 0),
the default ``apfsa-mj fly`` (APF-SA on ``demo``) and the paper scenarios and
``forest:0-9`` under APF-SA and APF-SA+, then reads each run folder's
``trajectory.csv`` and ``metrics.json`` and prints one row per flight: success, flight
time, the commanded (reference) and flown acceleration (p99 / max), the jerk p99
(reference / flown), the body-rate p99, the fraction of steps with a motor at a limit,
the lowest height of the UAV centre above the ground (with its ground clearance), and
the paper's energy (eq. 5) beside the rotor energy. The figures are
:func:`apfsa_mj.flight.quality.flight_quality` on the CSV's columns, so a flight flown
before and after a change is measured the same way.

Usage::

    python benchmarks/flight_quality.py --out /tmp/fq [--jobs 2]
        [--flight-set reference.mode=direct --flight-set min_agl_m=0]
        [--flights demo:apfsa,forest:0:apfsa-plus] [--reuse] [--motor-lag 0.05]

``--reuse`` reads the run folders already under ``--out`` instead of flying again.
"""

from __future__ import annotations

import argparse
import concurrent.futures
import csv
import json
import subprocess
import sys
from pathlib import Path

import numpy as np

from apfsa_mj.flight.quality import flight_quality
from apfsa_mj.scenarios import get_scene
from apfsa_mj.sim.simulation import Simulation

PAPER = ("paper-local-minimum", "paper-unreachable-target", "paper-complex")
FORESTS = tuple(f"forest:{i}" for i in range(10))
DEFAULT_FLIGHTS = (
    ("demo", "apfsa"),
    *((scene, planner) for planner in ("apfsa", "apfsa-plus") for scene in (*PAPER, *FORESTS)),
)


def folder(out: Path, scene: str, planner: str) -> Path:
    return out / f"{scene.replace(':', '-')}--{planner}"


def fly_one(
    out: Path, scene: str, planner: str, flight_set: list[str], motor_lag: float | None = None
) -> tuple[str, int]:
    """Fly one (scene, planner) into its folder; return the folder name and exit status."""
    target = folder(out, scene, planner)
    extra = [arg for item in flight_set for arg in ("--flight-set", item)]
    if motor_lag is not None:
        extra += ["--motor-lag", str(motor_lag)]
    proc = subprocess.run(
        [sys.executable, "-m", "apfsa_mj", "fly", scene, "--planner", planner, "--seed", "0",
         "--no-video", "--out", str(target), *extra],
        capture_output=True, text=True, check=False,
    )
    if proc.returncode not in (0, 1):
        print(f"{scene} {planner}: exit {proc.returncode}: {proc.stderr.strip()[-300:]}",
              file=sys.stderr)
    return target.name, proc.returncode


def read_columns(path: Path) -> dict[str, np.ndarray]:
    with path.open(newline="") as handle:
        rows = list(csv.reader(handle))
    header, body = rows[0], np.array(rows[1:], dtype=float)
    return {name: body[:, i] for i, name in enumerate(header)}


def row(out: Path, scene: str, planner: str, ctrl: tuple[np.ndarray, np.ndarray]) -> dict:
    run = folder(out, scene, planner)
    metrics = json.loads((run / "metrics.json").read_text())
    c = read_columns(run / "trajectory.csv")

    def vec(*names: str) -> np.ndarray:
        return np.stack([c[n] for n in names], axis=1)

    q = flight_quality(
        c["t"], vec("x", "y", "z"), vec("vx", "vy", "vz"), vec("ref_vx", "ref_vy", "ref_vz"),
        vec("wx", "wy", "wz"), vec("motor1", "motor2", "motor3", "motor4"), *ctrl,
        uav_radius=float(json.loads((run / "scene.json").read_text())["uav_radius"]),
    )
    return {"scene": scene, "planner": planner, "metrics": metrics, "quality": q}


def print_table(rows: list[dict]) -> None:
    print("| flight | success | flight time | reference accel p99 / max | flown accel p99 / max "
          "| jerk p99 ref / flown | body rate p99 | motor at a limit | lowest height (ground "
          "clearance) | energy paper / rotor |")
    print("|---|---|---:|---:|---:|---:|---:|---:|---:|---:|")
    for r in rows:
        m, q = r["metrics"], r["quality"]
        reason = "yes" if m["reached"] else f"no: {m['end_reason']}"
        print(
            f"| {r['scene']} ({r['planner']}) | {reason} | {m['flight_time_s']:.1f} s "
            f"| {q.reference_accel_p99:.1f} / {q.reference_accel_max:.1f} m/s^2 "
            f"| {q.flown_accel_p99:.1f} / {q.flown_accel_max:.1f} m/s^2 "
            f"| {q.reference_jerk_p99:.0f} / {q.flown_jerk_p99:.0f} m/s^3 "
            f"| {q.body_rate_p99:.2f} rad/s | {100 * q.motor_limit_fraction:.2f} % "
            f"| {q.min_height_m:.2f} m ({q.min_ground_clearance_m:.2f} m) "
            f"| {m['energy_paper_j'] / 1000:.1f} / {m['energy_rotor_j'] / 1000:.1f} kJ |"
        )
    ok = sum(bool(r["metrics"]["reached"]) for r in rows)
    print(f"\n{ok} of {len(rows)} reached the goal; worst reference accel "
          f"{max(r['quality'].reference_accel_max for r in rows):.1f} m/s^2, lowest height "
          f"{min(r['quality'].min_height_m for r in rows):.2f} m, contacts "
          f"{sum(r['metrics']['contacts']['total_events'] for r in rows)}")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--flight-set", action="append", default=[])
    parser.add_argument("--flights", help="comma-separated scene:planner (default: all)")
    parser.add_argument("--reuse", action="store_true")
    parser.add_argument("--motor-lag", type=float, default=None,
                        help="fly with this first-order motor lag [s] (fly --motor-lag)")
    args = parser.parse_args()
    flights = list(DEFAULT_FLIGHTS)
    if args.flights:
        pairs = [item.rsplit(":", 1) for item in args.flights.split(",")]
        flights = [(scene, planner) for scene, planner in pairs]
    args.out.mkdir(parents=True, exist_ok=True)
    if not args.reuse:
        with concurrent.futures.ThreadPoolExecutor(args.jobs) as pool:
            list(pool.map(
                lambda f: fly_one(args.out, f[0], f[1], args.flight_set, args.motor_lag), flights
            ))
    vehicle = Simulation.from_scene(get_scene("demo")).vehicle
    ctrl = (vehicle.ctrl_min, vehicle.ctrl_max)
    print_table([row(args.out, scene, planner, ctrl) for scene, planner in flights])
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
