"""Robustness sweep: how often planners arrive safely as wind, noise and faults grow.

A sweep flies every (scenario, condition, planner, seed) in MuJoCo, where a *condition*
is one disturbance level (:mod:`apfsa_mj.scene.disturbances`) of one factor, the others held
nominal:

``wind``
    Mean wind of ``W`` m/s across the route (horizontal, perpendicular to the
    start-goal line, to its left) plus gusts of intensity ``gust_ratio * W``.
``noise``
    Sensor noise on the state the guidance and the controller see: position standard
    deviation ``N`` m, velocity ``velocity_noise_ratio * N`` m/s, attitude
    ``attitude_noise_ratio * N`` rad.
``motor``
    Motor ``faulty_motor`` produces ``S`` times its commanded thrust.
``motor-lag``
    Every motor's thrust follows its command through a first-order lag of time
    constant ``tau`` s (MuJoCo actuator dynamics), unknown to the controller.
``dryden``
    Dryden turbulence of MIL-F-8785C (light, moderate or severe) as the gusts, with no
    mean wind, at the mean altitude of the scene's start and goal and its mean cruise
    speed as the airspeed (:class:`~apfsa_mj.scene.disturbances.DrydenConfig`).
``combined``
    All at once (``combined``: gusts, position noise and a motor fault, by default
    gusts of 3 m/s, 5 cm of position noise and one motor at 70 %).

The vehicle factors (``motor-lag``, ``dryden``) have no levels unless asked for, so the
default sweep is the one it has always been.

The nominal condition (no disturbance) is flown once and is the first level of every
factor. Reactive planners (APF, APF-SA) guide the UAV online from the noisy state;
others fly their planned path (:attr:`apfsa_mj.experiments.spec.BenchConfig.fly_mode`
``"auto"``).

The runs go through the bench's machinery: its preparation and resuming
(:func:`apfsa_mj.experiments.resume.prepare_runs`, on the scenes of every condition) and
:func:`apfsa_mj.experiments.bench.run_bench`: the same ``runs.csv`` (one row per run,
keyed by ``(label, planner, seed, config_hash)`` where the label is
``scenario@condition`` and the hash covers the scene *with* its disturbances), the same
processes (``jobs``), the same resuming of an interrupted sweep and the same atomic
writes; no paths are stored and no figures drawn. From ``runs.csv`` this module
writes, atomically (the runs execute on this machine's worker processes or on Ray,
:mod:`apfsa_mj.experiments.executor`, with the same rows either way):

``robustness.csv``
    One row per (factor, level, planner): :data:`TABLE_COLUMNS`.
``robustness.md``
    One table per factor: success rate and collision-free rate of each planner, each
    with the number of runs behind it.
``robustness.json``
    The sweep's configuration and its conditions.

*Success* is reaching the goal (which implies no contact and no no-fly violation: either
ends the run); *collision-free* is no contact sensor (trees, ground, movers) firing.
Runs that raised an exception (``reason`` ``error: ...``) count in neither rate; they
are reported as errors and retried by the next sweep into the same folder.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import statistics
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from apfsa_mj.config import require
from apfsa_mj.constants import UAV_MOTORS
from apfsa_mj.experiments.bench import BenchOutcome, BenchProgress, run_bench
from apfsa_mj.experiments.executor import Executor, ExecutorConfig
from apfsa_mj.experiments.resume import (
    BenchPlan,
    jsonable,
    output_folder,
    prepare_runs,
    read_runs,
    registered_planners,
    row_key,
)
from apfsa_mj.experiments.spec import BenchConfig, expand_scenarios
from apfsa_mj.experiments.table import csv_text, is_error
from apfsa_mj.io import atomic_write_text
from apfsa_mj.run.spec import resolve_checked_scene
from apfsa_mj.scene import Scene
from apfsa_mj.scene.disturbances import (
    DRYDEN_INTENSITIES,
    Disturbances,
    DrydenConfig,
    MotorFault,
    SensorNoiseConfig,
    WindConfig,
)

__all__ = [
    "FACTORS",
    "TABLE_COLUMNS",
    "Condition",
    "RobustnessConfig",
    "RobustnessOutcome",
    "conditions",
    "disturbances_for",
    "prepare_robustness",
    "robustness_table",
    "run_robustness",
]

FACTORS = ("wind", "noise", "motor", "motor-lag", "dryden", "combined")
# Column layout of robustness.csv (a file format, not a tunable).
TABLE_COLUMNS: tuple[str, ...] = (
    "factor",
    "level",
    "unit",
    "condition",
    "planner",
    "runs",
    "successes",
    "success_rate",
    "collision_free",
    "collision_free_rate",
    "errors",
    "clearance_min_m",
    "clearance_median_m",
    # Flight quality: medians over the flown runs, and the lowest height of any.
    "flight_time_median_s",
    "ref_accel_p99_median",
    "ref_accel_max_max",
    "body_rate_p99_median",
    "motor_limit_fraction_median",
    "min_height_min_m",
)
_UNITS = {"wind": "m/s", "noise": "m", "motor": "thrust scale", "motor-lag": "s",
          "dryden": "W20 m/s", "combined": ""}
# Fields of RobustnessConfig added after its first release: robustness.json lists them only
# when they are used, so the manifest of a sweep without them is what it always was.
_LATER_FIELDS = ("motor_lag_levels", "dryden_levels")
_NOMINAL = "nominal"


@dataclass(frozen=True)
class RobustnessConfig:
    """What a robustness sweep flies. Units in brackets.

    Attributes:
        scenarios: Scenario specs as for the bench (built-in names, ``family:SEED``,
            ``family:A-B`` ranges, scene files). A scene file's own disturbances are
            replaced by each condition's.
        planners: Planners compared (reactive ones guide online).
        runs: Seeds ``0 .. runs - 1`` per scenario, condition and planner, >= 1.
        jobs: Worker processes, >= 1; 0 means one per CPU.
        wind_levels: Mean crosswind speeds [m/s], >= 0 (empty: no wind factor; the
            same for the other factors' levels).
        gust_ratio: Gust intensity over the mean wind speed, >= 0.
        gust_correlation_s: Gust correlation time [s], > 0.
        noise_levels: Position noise standard deviations [m], >= 0.
        velocity_noise_ratio: Velocity noise over position noise [1/s], >= 0.
        attitude_noise_ratio: Attitude noise over position noise [rad/m], >= 0.
        motor_levels: Thrust scales of the faulty motor, in [0, 1].
        faulty_motor: Index of the motor that weakens.
        combined: Add the combined condition.
        combined_gust: Its gust intensity [m/s] (no mean wind).
        combined_noise: Its position noise [m] (velocity and attitude noise 0).
        combined_motor: Its faulty motor's thrust scale.
        motor_lag_levels: Motor lag time constants [s], in [0, 10] (empty: none).
        dryden_levels: Dryden turbulence intensities (``light``, ``moderate``,
            ``severe``; empty: none).
    """

    scenarios: tuple[str, ...] = (
        "paper-local-minimum",
        "paper-unreachable-target",
        "paper-complex",
        "forest:0-9",
    )
    planners: tuple[str, ...] = ("apfsa", "apf")
    runs: int = 3
    jobs: int = 0
    wind_levels: tuple[float, ...] = (0.0, 3.0, 6.0, 9.0)
    gust_ratio: float = 0.5
    gust_correlation_s: float = 2.0
    noise_levels: tuple[float, ...] = (0.0, 0.05, 0.1, 0.2)
    velocity_noise_ratio: float = 1.0
    attitude_noise_ratio: float = 0.1
    motor_levels: tuple[float, ...] = (1.0, 0.85, 0.7, 0.55)
    faulty_motor: int = 0
    combined: bool = True
    combined_gust: float = 3.0
    combined_noise: float = 0.05
    combined_motor: float = 0.7
    motor_lag_levels: tuple[float, ...] = ()
    dryden_levels: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        """Check the ranges (names are checked by :func:`prepare_robustness`)."""
        require(len(self.scenarios) > 0, "at least one scenario is needed")
        require(len(self.planners) > 0, "at least one planner is needed")
        require(self.runs >= 1, f"runs {self.runs} must be >= 1")
        require(self.jobs >= 0, f"jobs {self.jobs} must be >= 1 (0: one per CPU)")
        require(
            bool(self.wind_levels or self.noise_levels or self.motor_levels or self.combined
                 or self.motor_lag_levels or self.dryden_levels),
            "nothing to fly: give levels of wind, noise, motor, motor lag or turbulence, or "
            "the combined condition",
        )
        require(
            all(math.isfinite(v) and 0.0 <= v <= 10.0 for v in self.motor_lag_levels),
            f"motor_lag_levels: {list(self.motor_lag_levels)} must be time constants in "
            "[0, 10] s",
        )
        require(
            all(name in DRYDEN_INTENSITIES for name in self.dryden_levels),
            f"dryden_levels: {list(self.dryden_levels)} must be of "
            f"{', '.join(DRYDEN_INTENSITIES)}",
        )
        for name in ("wind_levels", "noise_levels", "motor_levels"):
            levels = getattr(self, name)
            require(
                all(math.isfinite(v) and v >= 0.0 for v in levels),
                f"{name}: {list(levels)} must be finite numbers >= 0",
            )
        require(
            all(v <= 1.0 for v in self.motor_levels),
            f"motor_levels: {list(self.motor_levels)} must be thrust scales in [0, 1]",
        )
        for name in ("gust_ratio", "velocity_noise_ratio", "attitude_noise_ratio",
                     "combined_gust", "combined_noise"):
            value = getattr(self, name)
            require(math.isfinite(value) and value >= 0.0, f"{name}: {value} must be >= 0")
        require(
            math.isfinite(self.gust_correlation_s) and self.gust_correlation_s > 0.0,
            f"gust_correlation_s: {self.gust_correlation_s} must be > 0",
        )
        require(
            0 <= self.faulty_motor < len(UAV_MOTORS),
            f"faulty_motor: {self.faulty_motor} must be 0..{len(UAV_MOTORS) - 1}",
        )
        require(
            0.0 <= self.combined_motor <= 1.0,
            f"combined_motor: {self.combined_motor} must be in [0, 1]",
        )


@dataclass(frozen=True)
class Condition:
    """One disturbance level of one factor.

    Attributes:
        key: Short name, part of the run labels (``wind=3``, ``nominal``).
        factor: One of :data:`FACTORS`, or ``"nominal"``.
        level: The factor's level (m/s, m or thrust scale; 0 for nominal and combined).
        description: Human-readable, e.g. ``crosswind 3 m/s + gusts 1.5 m/s``.
    """

    key: str
    factor: str
    level: float
    description: str


def _num(value: float) -> str:
    return f"{value:g}"


def conditions(config: RobustnessConfig) -> tuple[Condition, ...]:
    """The nominal condition, then every non-nominal level of every factor, in order.

    The nominal condition is there when some factor's levels include it (wind 0, noise
    0 or thrust scale 1).
    """
    out: list[Condition] = []
    if (0.0 in config.wind_levels or 0.0 in config.noise_levels or 1.0 in config.motor_levels
            or 0.0 in config.motor_lag_levels):
        out.append(Condition(_NOMINAL, _NOMINAL, 0.0, "no disturbance"))
    seen = {_NOMINAL}

    def add(cond: Condition) -> None:
        if cond.key not in seen:
            seen.add(cond.key)
            out.append(cond)

    for w in config.wind_levels:
        if w > 0.0:
            gust = config.gust_ratio * w
            add(Condition(f"wind={_num(w)}", "wind", w,
                          f"crosswind {_num(w)} m/s + gusts {_num(gust)} m/s"))
    for n in config.noise_levels:
        if n > 0.0:
            add(Condition(
                f"noise={_num(n)}", "noise", n,
                f"noise position {_num(n)} m, velocity "
                f"{_num(config.velocity_noise_ratio * n)} m/s, attitude "
                f"{_num(config.attitude_noise_ratio * n)} rad",
            ))
    for s in config.motor_levels:
        if s < 1.0:
            add(Condition(f"motor={_num(s)}", "motor", s,
                          f"motor {config.faulty_motor} at {_num(100 * s)} %"))
    for tau in config.motor_lag_levels:
        if tau > 0.0:
            add(Condition(f"motor-lag={_num(tau)}", "motor-lag", tau,
                          f"motor lag {_num(1000 * tau)} ms"))
    for name in config.dryden_levels:
        w20 = DRYDEN_INTENSITIES[name]
        add(Condition(f"dryden={name}", "dryden", w20,
                      f"Dryden {name} turbulence (W20 {w20:.1f} m/s)"))
    if config.combined:
        add(Condition(
            "combined", "combined", 0.0,
            f"gusts {_num(config.combined_gust)} m/s, position noise "
            f"{_num(config.combined_noise)} m, motor {config.faulty_motor} at "
            f"{_num(100 * config.combined_motor)} %",
        ))
    return tuple(out)


def _crosswind(scene: Scene) -> tuple[float, float, float]:
    """Unit horizontal vector perpendicular to the start-goal line, to its left."""
    dx, dy = (scene.goal_array - scene.start_array)[:2].tolist()
    norm = math.hypot(dx, dy)
    if norm == 0.0:
        return (0.0, 1.0, 0.0)
    return (-dy / norm, dx / norm, 0.0)


def disturbances_for(scene: Scene, condition: Condition, config: RobustnessConfig) -> Disturbances:
    """The disturbances of ``condition`` on ``scene`` (the crosswind depends on its route)."""
    if condition.factor == "wind":
        w = condition.level
        cross = _crosswind(scene)
        return Disturbances(wind=WindConfig(
            mean=(w * cross[0], w * cross[1], w * cross[2]),
            gust=config.gust_ratio * w,
            correlation_time=config.gust_correlation_s,
        ))
    if condition.factor == "noise":
        n = condition.level
        return Disturbances(noise=SensorNoiseConfig(
            position=n,
            velocity=config.velocity_noise_ratio * n,
            attitude=config.attitude_noise_ratio * n,
        ))
    if condition.factor == "motor":
        return Disturbances(motor_faults=(MotorFault(config.faulty_motor, condition.level),))
    if condition.factor == "motor-lag":
        return Disturbances(motor_lag=condition.level)
    if condition.factor == "dryden":
        altitude = max(0.5 * (scene.start[2] + scene.goal[2]), 3.048)  # >= 10 ft
        airspeed = 0.5 * (scene.speed.min + scene.speed.max)
        return Disturbances(wind=WindConfig(
            dryden=DrydenConfig(w20=condition.level, altitude=altitude, airspeed=airspeed)
        ))
    if condition.factor == "combined":
        return Disturbances(
            wind=WindConfig(gust=config.combined_gust,
                            correlation_time=config.gust_correlation_s),
            noise=SensorNoiseConfig(position=config.combined_noise),
            motor_faults=(MotorFault(config.faulty_motor, config.combined_motor),),
        )
    return Disturbances.none()


def _label(scenario: str, condition: Condition) -> str:
    return f"{scenario}@{condition.key}"


@dataclass(frozen=True)
class RobustnessPlan:
    """A validated sweep, ready to run.

    Attributes:
        config: The sweep.
        bench: The bench plan that flies its runs.
        scenarios: Base scenario labels (ranges expanded).
        conditions: The conditions.
        origin: ``{run label: (scenario, condition key)}``.
    """

    config: RobustnessConfig
    bench: BenchPlan
    scenarios: tuple[str, ...]
    conditions: tuple[Condition, ...]
    origin: Mapping[str, tuple[str, str]]

    @property
    def out(self) -> Path:
        """Output folder."""
        return self.bench.out


@dataclass(frozen=True)
class RobustnessOutcome:
    """What :func:`run_robustness` did.

    Attributes:
        bench: The bench's outcome (rows, counts, interruption).
        table: The rows of ``robustness.csv``.
        files: Files written.
    """

    bench: BenchOutcome
    table: tuple[Mapping[str, Any], ...]
    files: tuple[Path, ...]


def prepare_robustness(config: RobustnessConfig, out: str | os.PathLike[str]) -> RobustnessPlan:
    """Validate everything and build every scene of the sweep; write nothing.

    Raises:
        ConfigError: For an unknown planner, an output path that is a file, or an
            existing ``runs.csv`` that is not a bench's.
        UnknownNameError: For an unknown scenario.
        SceneError: For an invalid scene file.
    """
    out_path = output_folder(out)
    planners = registered_planners(config.planners)
    bases = expand_scenarios(config.scenarios)
    base_scenes = {label: resolve_checked_scene(label) for label in bases}
    conds = conditions(config)

    scenes: dict[str, Scene] = {}
    origin: dict[str, tuple[str, str]] = {}
    for scenario in bases:
        for cond in conds:
            label = _label(scenario, cond)
            base = base_scenes[scenario]
            scenes[label] = dataclasses.replace(
                base, disturbances=disturbances_for(base, cond, config)
            )
            origin[label] = (scenario, cond.key)
    bench_config = BenchConfig(
        scenarios=tuple(scenes),
        planners=tuple(planners),
        runs=config.runs,
        jobs=config.jobs,
        fly=True,
        fly_mode="auto",
        seedless_planners=(),
        paths=False,
        figures=False,
    )
    # Rows of an earlier sweep in the folder: reuse what this sweep asks for (unless it
    # ended in an error), keep the rest as stale rows.
    bench = prepare_runs(bench_config, out_path, scenes)
    return RobustnessPlan(config=config, bench=bench, scenarios=bases, conditions=conds,
                          origin=origin)


def run_robustness(
    plan: RobustnessPlan,
    progress: Callable[[BenchProgress], None] | None = None,
    stop: Callable[[], bool] | None = None,
    executor: ExecutorConfig | Executor | None = None,
) -> RobustnessOutcome:
    """Fly every run of ``plan`` not finished yet; write the runs and the tables.

    Args:
        plan: From :func:`prepare_robustness`.
        progress: Called after every finished run (see
            :func:`apfsa_mj.experiments.bench.run_bench`).
        stop: Polled a few times per second; True stops the sweep, keeping every
            finished run, and the tables are written for those.
        executor: Where the runs execute (see
            :func:`apfsa_mj.experiments.bench.run_bench`): this machine's worker
            processes by default, or Ray.

    Returns:
        The :class:`RobustnessOutcome`.
    """
    outcome = run_bench(plan.bench, progress=progress, stop=stop, executor=executor)
    rows = read_runs(plan.out / "runs.csv")
    table = robustness_table(plan, rows)
    files = [*outcome.files]
    atomic_write_text(plan.out / "robustness.csv", table_csv(table))
    atomic_write_text(
        plan.out / "robustness.md", table_markdown(plan, table, len(rows), outcome.interrupted)
    )
    atomic_write_text(plan.out / "robustness.json", json.dumps(_manifest(plan), indent=2) + "\n")
    files += [plan.out / n for n in ("robustness.csv", "robustness.md", "robustness.json")]
    return RobustnessOutcome(bench=outcome, table=tuple(table), files=tuple(files))


def _manifest(plan: RobustnessPlan) -> dict[str, Any]:
    config = dataclasses.asdict(plan.config)
    for name in _LATER_FIELDS:
        if not config[name]:
            del config[name]
    return {
        "config": jsonable(config),
        "scenarios": list(plan.scenarios),
        "conditions": [dataclasses.asdict(c) for c in plan.conditions],
        "disturbances": {
            label: plan.bench.scenes[label].disturbances.to_dict() for label in plan.bench.scenarios
        },
        "table_columns": list(TABLE_COLUMNS),
    }


def robustness_table(
    plan: RobustnessPlan, rows: Iterable[Mapping[str, str]]
) -> list[dict[str, Any]]:
    """Per (factor, level, planner) statistics of the sweep's ``runs.csv`` rows.

    The nominal condition is the first level of every factor (``wind`` 0, ``noise`` 0,
    ``motor`` 1.0); ``combined`` has one level. Rows of other sweeps are ignored.
    """
    by_key: dict[tuple[str, str], list[Mapping[str, str]]] = {}
    wanted = {t.key for t in plan.bench.tasks}
    for row in rows:
        if row_key(row) not in wanted:
            continue
        _, cond_key = plan.origin[row["scenario"]]
        by_key.setdefault((cond_key, row["planner"]), []).append(row)
    cfg = plan.config
    planners = list(dict.fromkeys(cfg.planners))
    by_cond = {c.key: c for c in plan.conditions}
    levels: list[tuple[str, float, Condition]] = []
    for factor in FACTORS:
        if factor == "combined":
            if "combined" in by_cond:
                levels.append(("combined", 0.0, by_cond["combined"]))
            continue
        if factor in ("motor-lag", "dryden"):
            given = cfg.motor_lag_levels if factor == "motor-lag" else cfg.dryden_levels
            if not given:
                continue
            if _NOMINAL in by_cond:  # the vehicle factors start from the nominal runs
                levels.append((factor, 0.0, by_cond[_NOMINAL]))
            for cond in plan.conditions:
                if cond.factor == factor:
                    levels.append((factor, cond.level, cond))
            continue
        factor_levels = {"wind": cfg.wind_levels, "noise": cfg.noise_levels,
                         "motor": cfg.motor_levels}[factor]
        nominal_level = 1.0 if factor == "motor" else 0.0
        for level in dict.fromkeys(factor_levels):
            name = _NOMINAL if level == nominal_level else f"{factor}={_num(level)}"
            cond = by_cond[name]
            levels.append((factor, level, cond))
    out: list[dict[str, Any]] = []
    for factor, level, cond in levels:
        for planner in planners:
            group = by_key.get((cond.key, planner), [])
            errors = [r for r in group if is_error(r)]
            flown = [r for r in group if r["flown"] == "1"]
            clearances = [float(r["min_clearance_m"]) for r in flown if r["min_clearance_m"]]
            finite = [c for c in clearances if math.isfinite(c)]
            n = len(flown)
            quality = _quality(flown)
            successes = sum(r["reached"] == "1" for r in flown)
            free = sum(r["collided"] == "0" for r in flown)
            out.append({
                "factor": factor,
                "level": level,
                "unit": _UNITS[factor],
                "condition": cond.description,
                "planner": planner,
                "runs": n,
                "successes": successes,
                "success_rate": successes / n if n else None,
                "collision_free": free,
                "collision_free_rate": free / n if n else None,
                "errors": len(errors),
                "clearance_min_m": min(finite) if finite else None,
                "clearance_median_m": statistics.median(finite) if finite else None,
                **quality,
            })
    return out


def _column(rows: Sequence[Mapping[str, str]], name: str) -> list[float]:
    return [float(r[name]) for r in rows if r.get(name)]


def _quality(flown: Sequence[Mapping[str, str]]) -> dict[str, float | None]:
    """The flight-quality columns of :data:`TABLE_COLUMNS` over ``flown`` rows."""
    def median(name: str) -> float | None:
        values = _column(flown, name)
        return statistics.median(values) if values else None

    peaks = _column(flown, "ref_accel_max")
    heights = _column(flown, "min_height_m")
    return {
        "flight_time_median_s": median("flight_time_s"),
        "ref_accel_p99_median": median("ref_accel_p99"),
        "ref_accel_max_max": max(peaks) if peaks else None,
        "body_rate_p99_median": median("body_rate_p99"),
        "motor_limit_fraction_median": median("motor_limit_fraction"),
        "min_height_min_m": min(heights) if heights else None,
    }


def _cell(value: Any) -> str:
    if value is None:
        return ""
    if isinstance(value, float):
        return f"{value:.6g}"
    return str(value)


def table_csv(table: Sequence[Mapping[str, Any]]) -> str:
    """``robustness.csv``: a header, then one line per row of ``table``."""
    cells = ({c: _cell(row[c]) for c in TABLE_COLUMNS} for row in table)
    return csv_text(TABLE_COLUMNS, cells, header=True)


def _rate(count: int, runs: int) -> str:
    if not runs:
        return "–"
    return f"{100.0 * count / runs:.0f}% of {runs}"


def _fmt(value: float | None, spec: str, scale: float = 1.0) -> str:
    return "–" if value is None else format(value * scale, spec)


def _quality_markdown(table: Sequence[Mapping[str, Any]], planners: list[str]) -> list[str]:
    """The flight-quality table of ``robustness.md``: one line per condition and planner."""
    lines = [
        "## Flight quality",
        "",
        "Medians over the flown runs of the reference (commanded) acceleration's p99, the "
        "body rate's p99, the share of control steps with a motor at a limit and the "
        "flight time; the largest reference acceleration and the lowest height of the UAV "
        "centre above the ground of any run.",
        "",
        "| condition | planner | ref. accel p99 [m/s^2] | ref. accel max [m/s^2] | body rate "
        "p99 [rad/s] | motor at a limit | lowest height [m] | flight time [s] |",
        "|---|---|---:|---:|---:|---:|---:|---:|",
    ]
    seen: set[tuple[str, str]] = set()
    for r in table:
        key = (r["condition"], r["planner"])
        if key in seen or r["planner"] not in planners:
            continue
        seen.add(key)
        lines.append(
            f"| {r['condition']} | {r['planner']} | {_fmt(r['ref_accel_p99_median'], '.1f')} "
            f"| {_fmt(r['ref_accel_max_max'], '.1f')} | {_fmt(r['body_rate_p99_median'], '.2f')} "
            f"| {_fmt(r['motor_limit_fraction_median'], '.2f', 100.0)} % "
            f"| {_fmt(r['min_height_min_m'], '.2f')} | {_fmt(r['flight_time_median_s'], '.1f')} |"
        )
    return [*lines, ""]


def table_markdown(
    plan: RobustnessPlan, table: Sequence[Mapping[str, Any]], rows: int, interrupted: bool
) -> str:
    """``robustness.md``: one table per factor, then the definitions."""
    cfg = plan.config
    planners = list(dict.fromkeys(cfg.planners))
    total = len(plan.bench.tasks)
    lines = [
        "# Robustness sweep",
        "",
        f"Scenarios: {', '.join(plan.scenarios)}  ",
        f"Planners: {', '.join(planners)}; seeds 0..{cfg.runs - 1} per scenario, condition "
        "and planner; reactive planners guide online from the noisy state, others track "
        "their planned path  ",
        f"Runs: {rows} of {total}" + (" (interrupted: run the same command again to "
                                       "resume)" if interrupted or rows < total else ""),
        "",
    ]
    titles = {
        "wind": f"Wind: mean crosswind W [m/s] plus gusts of {_num(cfg.gust_ratio)} W "
                f"(correlation time {_num(cfg.gust_correlation_s)} s)",
        "noise": f"Sensor noise: position N [m], velocity {_num(cfg.velocity_noise_ratio)} N "
                 f"[m/s], attitude {_num(cfg.attitude_noise_ratio)} N [rad]",
        "motor": f"Motor fault: motor {cfg.faulty_motor} produces S of its thrust",
        "motor-lag": "Motor lag: every motor's thrust follows its command with a first-order "
                     "lag of time constant tau [s], unknown to the controller",
        "dryden": "Dryden turbulence (MIL-F-8785C, low altitude) as the gusts, no mean wind",
        "combined": "Combined",
    }
    heads = {"wind": "W [m/s]", "noise": "N [m]", "motor": "S", "motor-lag": "tau [s]",
             "dryden": "turbulence", "combined": "condition"}
    dryden_names = {value: name for name, value in DRYDEN_INTENSITIES.items()}
    for factor in FACTORS:
        entries = [r for r in table if r["factor"] == factor]
        if not entries:
            continue
        lines += [f"## {titles[factor]}", ""]
        header = f"| {heads[factor]} |" + "".join(
            f" {p} success | {p} collision-free |" for p in planners
        )
        lines += [header, "|---|" + "---:|---:|" * len(planners)]
        seen: list[float] = []
        for entry in entries:
            if entry["level"] in seen:
                continue
            seen.append(entry["level"])
            if factor == "combined":
                level = entry["condition"]
            elif factor == "dryden":
                level = dryden_names.get(entry["level"], "none")
            else:
                level = _num(entry["level"])
            cells = []
            for p in planners:
                r = next(x for x in entries if x["level"] == entry["level"] and x["planner"] == p)
                errors = f" ({r['errors']} errors)" if r["errors"] else ""
                cells.append(f" {_rate(r['successes'], r['runs'])}{errors} "
                             f"| {_rate(r['collision_free'], r['runs'])} |")
            lines.append(f"| {level} |" + "".join(cells))
        lines.append("")
    lines += _quality_markdown(table, planners)
    nominal = ("The level 0 of wind and noise and S = 1 of the motor are the same nominal "
               "runs.")
    if cfg.motor_lag_levels or cfg.dryden_levels:
        nominal = ("The level 0 of wind and noise, S = 1 of the motor, tau = 0 of the motor "
                   "lag and no turbulence are the same nominal runs.")
    lines += [
        "Success: the UAV reached the goal (a contact or a no-fly violation ends a run, so "
        "a success is also free of both). Collision-free: no MuJoCo contact sensor (trees, "
        "ground, moving spheres) fired. Each figure is over the runs given after it "
        "(scenarios x seeds); runs that raised an exception count in neither and are "
        f"retried by the next sweep. {nominal}",
        "",
    ]
    return "\n".join(lines)
