"""The paper's comparison of planners: many seeded runs, resumable results, summaries.

A bench plans every (scenario, planner, seed) combination of a :class:`BenchConfig`,
verifies each path with :func:`apfsa_mj.geometry.check_path`, optionally flies it in
MuJoCo, and writes into one output folder:

``runs.csv``
    One row per run (:data:`RUN_COLUMNS`), sorted by scenario order, planner order and
    seed. Written atomically at the start and at the end; while the bench runs, every
    finished row is appended to it at once (flushed and ``fsync``-ed), so an interrupted
    or killed bench keeps every finished run.
``summary.csv``, ``summary.md``
    Per scenario and planner (:data:`SUMMARY_COLUMNS`), computed from the rows as they
    read back from ``runs.csv`` (see :func:`summarize`).
``paths/<scenario>__<planner>__<seed>.json``
    The path of every planner's representative run (seed
    :attr:`BenchConfig.representative_seed`), in the ``plan`` command's JSON format.
``figures/map__<scenario>.png``, ``figures/performance__<scenario>.png``
    The paper's path comparison map and performance comparison (:mod:`apfsa_mj.outputs.figures`).
``bench.json``
    The configuration: scenarios, planners, seeds, resolved parameters and hashes.
``stale-runs.csv``
    Rows found in the folder that do not belong to this bench (other scenarios,
    planners or seeds, or another configuration); kept, never lost, and reused when a
    later bench asks for them again.

Resuming
    A run's key is ``(scenario, planner, seed, config_hash)``; ``config_hash`` is a
    hash of the scene's content, the planner's name, its fully resolved parameters
    (defaults, then the scene file's overrides, then ``--budget`` and ``--set``) and
    whether the run is flown. A re-run with the same folder reuses every row whose key
    it asks for and plans only the others, so a changed configuration never silently
    reuses old rows. The hash covers configuration, not code: after changing a
    planner's implementation, bench into a new folder (or delete its rows). Rows that
    ended in an exception (``reason`` starting with
    ``"error:"``) are retried, and so are representative runs whose path file is
    missing.

Determinism
    Rows are sorted, so an interrupted and resumed bench ends with the same
    ``runs.csv`` as an uninterrupted one except in the wall-clock columns
    (:data:`WALL_CLOCK_COLUMNS`). Runs that ended on a wall-clock budget (OMPL's RRT*
    and Informed RRT*, RRT when it found no path in time; ``reproducible`` is 0) may
    also differ in their path columns: where such a run stops depends on the machine's
    load.

Processes
    With ``jobs > 1`` runs go to a pool of ``spawn``-ed processes, each planning one run
    at a time (OMPL's seed generator is process-wide, so runs must not overlap in one
    process); each process receives the validated scenes once and keeps its planners.
    With ``jobs == 1`` runs execute in the calling process. Stopping (the ``stop``
    callable of :func:`run_bench`) submits nothing more, terminates the workers (their
    runs in progress are lost) and writes ``runs.csv`` and the summaries for what
    finished; figures are skipped.

No function here prints; progress goes to an optional callback.
"""

from __future__ import annotations

import csv
import dataclasses
import hashlib
import io
import json
import math
import multiprocessing
import os
import re
import signal
import statistics
import time
import traceback
from collections.abc import Callable, Iterable, Mapping, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from apfsa_mj.config import require
from apfsa_mj.exceptions import ApfsaError, ConfigError
from apfsa_mj.geometry import check_path
from apfsa_mj.io import atomic_write_text
from apfsa_mj.planners import get_spec, make_planner, resolve_params
from apfsa_mj.planners.base import PlanResult
from apfsa_mj.scenarios import resolve_scene
from apfsa_mj.scene import Scene

__all__ = [
    "FLIGHT_COLUMNS",
    "RUN_COLUMNS",
    "SUMMARY_COLUMNS",
    "WALL_CLOCK_COLUMNS",
    "BenchConfig",
    "BenchOutcome",
    "BenchPlan",
    "BenchProgress",
    "FlightOutcome",
    "Task",
    "checked_out_and_planners",
    "expand_scenarios",
    "flight_available",
    "fly_plan",
    "prepare_bench",
    "read_runs",
    "run_bench",
    "summarize",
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
)
RUN_COLUMNS: tuple[str, ...] = (
    "scenario",
    "planner",
    "seed",
    "config_hash",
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
    "movers_clear",
    "reproducible",
    *FLIGHT_COLUMNS,
)
# Columns that depend on the wall clock even for a reproducible run.
WALL_CLOCK_COLUMNS: tuple[str, ...] = ("planning_time_s",)
SUMMARY_COLUMNS: tuple[str, ...] = (
    "scenario",
    "planner",
    "runs",
    "successes",
    "success_rate",
    "length_best_m",
    "length_mean_m",
    "length_worst_m",
    "length_over_straight_mean",
    "ratio_to_best_best",
    "ratio_to_best_mean",
    "ratio_to_best_worst",
    "time_median_s",
    "time_p95_s",
    "sa_escapes_mean",
    "movers_clear_rate",
    "errors",
    "flown",
    "collision_free_rate",
    "flight_success_rate",
)
# Version of the row semantics, part of every config hash.
_ROW_FORMAT = 2
_ERROR_PREFIX = "error:"
_RANGE = re.compile(r"^([a-z][a-z0-9-]*):(\d+)-(\d+)$")


@dataclass(frozen=True)
class BenchConfig:
    """What a bench runs. Units in brackets.

    Attributes:
        scenarios: Scenario specs, in order: built-in names, ``family:SEED`` names,
            ``family:A-B`` ranges (expanded by :func:`expand_scenarios`) or scene
            files. The default is the paper's three scenarios plus five seeded forests.
        planners: Registered planner names, in order.
        runs: Seeds ``0 .. runs - 1`` per scenario and planner, >= 1.
        jobs: Worker processes, >= 1; 0 means ``os.cpu_count()``.
        budget_s: Time budget [s] of the sampling planners (``time_budget_s`` of the
            planners in ``budgeted_planners``); None keeps their defaults.
        overrides: ``{planner: {parameter: value}}`` applied after ``budget_s`` (the
            CLI's ``--set PLANNER.PARAM=VALUE``).
        fly: Also fly each plan in MuJoCo (:func:`fly_plan`).
        fly_mode: ``"track"``: the UAV tracks each run's planned path (failed plans
            are not flown); ``"auto"``: reactive planners (APF, APF-SA) guide it online
            instead (``apfsa-mj fly``'s default), the others are tracked.
        budgeted_planners: Planners that ``budget_s`` applies to.
        seedless_planners: Planners whose result does not depend on the seed.
        seedless_runs: Seeds run for ``seedless_planners`` (``0 .. seedless_runs - 1``,
            at most ``runs``); None runs all ``runs`` seeds (which also measures the
            spread of their planning time).
        representative_seed: Seed of the run whose path is stored and drawn per
            scenario and planner (the smallest run seed if not run).
        figures: Draw the figures at the end.

    """

    scenarios: tuple[str, ...] = (
        "paper-local-minimum",
        "paper-unreachable-target",
        "paper-complex",
        "forest:0-4",
    )
    planners: tuple[str, ...] = ("apf", "apfsa", "rrt", "rrtstar")
    runs: int = 100
    jobs: int = 0
    budget_s: float | None = None
    overrides: Mapping[str, Mapping[str, Any]] = field(default_factory=dict)
    fly: bool = False
    fly_mode: str = "track"
    budgeted_planners: tuple[str, ...] = ("rrt", "rrtstar", "informed_rrtstar")
    seedless_planners: tuple[str, ...] = ("astar",)
    seedless_runs: int | None = None
    representative_seed: int = 0
    figures: bool = True

    def __post_init__(self) -> None:
        """Check the ranges (names are checked by :func:`prepare_bench`)."""
        require(len(self.scenarios) > 0, "at least one scenario is needed")
        require(len(self.planners) > 0, "at least one planner is needed")
        require(
            self.fly_mode in ("track", "auto"),
            f"fly mode {self.fly_mode!r} must be 'track' or 'auto'",
        )
        require(self.runs >= 1, f"runs {self.runs} must be >= 1")
        require(self.jobs >= 0, f"jobs {self.jobs} must be >= 1 (0: one per CPU)")
        require(
            self.budget_s is None or (math.isfinite(self.budget_s) and self.budget_s > 0.0),
            f"budget {self.budget_s} must be a finite number of seconds > 0",
        )
        require(
            self.seedless_runs is None or self.seedless_runs >= 1,
            f"seedless_runs {self.seedless_runs} must be >= 1",
        )
        require(
            self.representative_seed >= 0,
            f"representative_seed {self.representative_seed} must be >= 0",
        )

    @property
    def workers(self) -> int:
        """Number of worker processes (``jobs``, or the CPU count for 0)."""
        return self.jobs if self.jobs > 0 else max(1, os.cpu_count() or 1)

    def seeds_for(self, planner: str) -> range:
        """Seeds run for ``planner``."""
        if planner in self.seedless_planners and self.seedless_runs is not None:
            return range(min(self.runs, self.seedless_runs))
        return range(self.runs)


@dataclass(frozen=True)
class Task:
    """One run: plan ``planner`` on ``scenario`` with ``seed``.

    Attributes:
        scenario: Scenario label (as in ``runs.csv``).
        planner: Planner name.
        seed: Seed.
        config_hash: Hash of the scene, planner and parameters (see the module docs).
        overrides: Planner parameter overrides (after the scene's own).
        representative: Whether the path is stored and drawn.
        fly: Whether to fly the plan.
        fly_mode: How to fly it (see :attr:`BenchConfig.fly_mode`).

    """

    scenario: str
    planner: str
    seed: int
    config_hash: str
    overrides: Mapping[str, Any]
    representative: bool
    fly: bool
    fly_mode: str = "track"

    @property
    def key(self) -> tuple[str, str, int, str]:
        """``(scenario, planner, seed, config_hash)``."""
        return (self.scenario, self.planner, self.seed, self.config_hash)


@dataclass(frozen=True)
class BenchPlan:
    """A validated bench, ready to run: every scene built, every parameter resolved.

    Attributes:
        config: The configuration.
        out: Output folder (not yet created).
        scenarios: Scenario labels in order (ranges expanded).
        scenes: Scene of each label.
        slugs: File-name form of each label.
        tasks: Every run, in ``runs.csv`` order.
        params: Resolved parameters, ``{scenario: {planner: dict}}``.
        hashes: ``{scenario: {planner: config_hash}}``.
        finished: Rows in the folder that this bench reuses, by key.
        stale: Rows in the folder that do not belong to this bench.

    """

    config: BenchConfig
    out: Path
    scenarios: tuple[str, ...]
    scenes: Mapping[str, Scene]
    slugs: Mapping[str, str]
    tasks: tuple[Task, ...]
    params: Mapping[str, Mapping[str, Mapping[str, Any]]]
    hashes: Mapping[str, Mapping[str, str]]
    finished: Mapping[tuple[str, str, int, str], Mapping[str, str]]
    stale: tuple[Mapping[str, str], ...]

    @property
    def todo(self) -> tuple[Task, ...]:
        """Tasks without a reusable row, in order."""
        return tuple(t for t in self.tasks if t.key not in self.finished)

    def path_file(self, task: Task) -> Path:
        """Where the path of a representative run is stored."""
        return self.out / "paths" / f"{self.slugs[task.scenario]}__{task.planner}__{task.seed}.json"


@dataclass(frozen=True)
class BenchProgress:
    """State reported to the progress callback after every finished run.

    Attributes:
        done: Runs finished (reused ones included).
        total: Runs in the bench.
        reused: Runs taken from an earlier bench.
        errors: Runs that raised an exception.
        elapsed_s: Seconds since the first new run was submitted [s].
        last: The row just finished (None for the initial report).

    """

    done: int
    total: int
    reused: int
    errors: int
    elapsed_s: float
    last: Mapping[str, str] | None


@dataclass(frozen=True)
class BenchOutcome:
    """What :func:`run_bench` did.

    Attributes:
        rows: Every finished row of this bench, in order.
        total: Runs in the bench.
        new: Runs planned now.
        reused: Runs reused from the folder.
        errors: Runs that raised an exception (retried by a later bench).
        interrupted: Whether ``stop`` ended it early.
        elapsed_s: Wall-clock time of the call [s].
        files: Files written (runs, summaries, figures).

    """

    rows: tuple[Mapping[str, str], ...]
    total: int
    new: int
    reused: int
    errors: int
    interrupted: bool
    elapsed_s: float
    files: tuple[Path, ...]


@dataclass(frozen=True)
class FlightOutcome:
    """Result of flying one plan in MuJoCo (the flight columns of ``runs.csv``).

    Attributes:
        reached: Whether the UAV reached the goal.
        collided: Whether any contact sensor fired (trees, ground, movers).
        contacts: Number of contact events.
        no_fly_violations: Number of no-fly-zone entries.
        end_reason: Why the flight ended.
        min_clearance_m: Smallest clearance along the flight [m].

    """

    reached: bool
    collided: bool
    contacts: int
    no_fly_violations: int
    end_reason: str
    min_clearance_m: float


# ----------------------------------------------------------------------------------------
# Validation
# ----------------------------------------------------------------------------------------


def expand_scenarios(specs: Iterable[str]) -> tuple[str, ...]:
    """Expand ``family:A-B`` ranges into ``family:A .. family:B``; drop duplicates.

    Raises:
        ConfigError: For an empty spec or a range with ``A > B``.

    """
    out: list[str] = []
    for raw in specs:
        spec = raw.strip()
        if not spec:
            raise ConfigError("empty scenario name")
        match = _RANGE.match(spec)
        if match:
            first, last = int(match.group(2)), int(match.group(3))
            if first > last:
                raise ConfigError(f"scenario range {spec!r}: {first} > {last}")
            names = [f"{match.group(1)}:{i}" for i in range(first, last + 1)]
        else:
            names = [spec]
        out.extend(n for n in names if n not in out)
    return tuple(out)


def _slug(label: str) -> str:
    text = re.sub(r"[^A-Za-z0-9._-]+", "_", label).strip("_.")
    return text or "scene"


def _jsonable(value: Any) -> Any:
    return json.loads(json.dumps(value, sort_keys=True, default=str))


def config_hash(scene: Scene, planner: str, params: Any, fly: str | None) -> str:
    """Hash that keys a run's configuration (12 hex digits).

    Args:
        scene: The scene (its full content is hashed, not its name).
        planner: Planner name.
        params: Resolved parameter dataclass.
        fly: How the run is flown (None: not flown).

    """
    payload = {
        "format": _ROW_FORMAT,
        "scene": scene.to_dict(),
        "planner": planner,
        "params": dataclasses.asdict(params),
        "fly": fly,
    }
    text = json.dumps(payload, sort_keys=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:12]


def flight_available() -> bool:
    """Whether the closed-loop runner (``apfsa_mj.flight.runner.fly``) can be imported."""
    try:
        import apfsa_mj.run.fly as runner  # type: ignore[import-not-found,unused-ignore]
    except ImportError:
        return False
    return callable(getattr(runner, "fly", None))


def _planner_overrides(config: BenchConfig, planner: str) -> dict[str, Any]:
    """``--budget`` (for budgeted planners), then ``--set`` overrides of ``planner``."""
    merged: dict[str, Any] = {}
    if config.budget_s is not None and planner in config.budgeted_planners:
        merged["time_budget_s"] = config.budget_s
    merged.update(config.overrides.get(planner, {}))
    return merged


def read_runs(path: Path) -> list[dict[str, str]]:
    """Rows of a ``runs.csv`` (or ``stale-runs.csv``); incomplete lines are skipped.

    Raises:
        ConfigError: When the file exists but is not a bench results file.

    """
    if not path.exists():
        return []
    if not path.is_file():
        raise ConfigError(f"{path}: is not a file")
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as err:
        raise ConfigError(f"{path}: cannot be read ({err})") from None
    reader = csv.reader(io.StringIO(text))
    header = next(reader, None)
    if header is None:
        return []
    if tuple(header) != RUN_COLUMNS:
        raise ConfigError(
            f"{path}: not a bench results file of this version (columns differ); "
            "choose another --out"
        )
    rows = []
    complete = text.endswith("\n")
    lines = list(reader)
    for i, values in enumerate(lines):
        if len(values) != len(RUN_COLUMNS):
            continue
        if i == len(lines) - 1 and not complete:
            continue  # the last line was cut by a kill
        rows.append(dict(zip(RUN_COLUMNS, values, strict=True)))
    return rows


def _row_key(row: Mapping[str, str]) -> tuple[str, str, int, str] | None:
    try:
        return (row["scenario"], row["planner"], int(row["seed"]), row["config_hash"])
    except (KeyError, ValueError):
        return None


def checked_out_and_planners(
    out: str | os.PathLike[str], planners: Sequence[str]
) -> tuple[Path, list[str]]:
    """The output folder and the planners without repeats, both checked; writes nothing.

    Raises:
        ConfigError: For an output path that is a file.
        UnknownNameError: For an unknown planner.
    """
    out_path = Path(out)
    if out_path.exists() and not out_path.is_dir():
        raise ConfigError(f"--out {out}: is a file, expected a folder")
    unique = list(dict.fromkeys(planners))
    for name in unique:
        get_spec(name)
    return out_path, unique


def prepare_bench(config: BenchConfig, out: str | os.PathLike[str]) -> BenchPlan:
    """Validate everything and build every scene; write nothing.

    Args:
        config: The bench.
        out: Output folder (may exist; it is not created here).

    Returns:
        The :class:`BenchPlan` for :func:`run_bench`.

    Raises:
        ConfigError: For an unknown planner, a bad override, ``fly`` without the
            closed-loop runner, an output path that is a file, or an existing results
            file that is not a bench's.
        UnknownNameError: For an unknown scenario.
        SceneError: For an invalid scene file.

    """
    out_path, planners = checked_out_and_planners(out, config.planners)
    for name in config.overrides:
        if name not in planners:
            raise ConfigError(
                f"--set {name}.*: planner {name!r} is not benchmarked "
                f"(benchmarked: {', '.join(planners)})"
            )
    if config.fly and not flight_available():
        raise ConfigError(
            "--fly: the closed-loop runner (apfsa_mj.flight.runner.fly) is not available yet"
        )
    labels = expand_scenarios(config.scenarios)
    scenes: dict[str, Scene] = {}
    for label in labels:
        scenes[label] = resolve_scene(label)
    slugs: dict[str, str] = {}
    for label in labels:
        slug = _slug(label)
        if slug in slugs.values():
            slug = f"{slug}-{hashlib.sha256(label.encode()).hexdigest()[:6]}"
        slugs[label] = slug

    params: dict[str, dict[str, dict[str, Any]]] = {}
    hashes: dict[str, dict[str, str]] = {}
    tasks: list[Task] = []
    for label in labels:
        scene = scenes[label]
        params[label], hashes[label] = {}, {}
        for name in planners:
            overrides = _planner_overrides(config, name)
            resolved = resolve_params(name, scene, overrides)
            params[label][name] = _jsonable(dataclasses.asdict(resolved))
            digest = config_hash(scene, name, resolved, config.fly_mode if config.fly else None)
            hashes[label][name] = digest
            seeds = config.seeds_for(name)
            rep = config.representative_seed if config.representative_seed in seeds else seeds[0]
            tasks.extend(
                Task(
                    label,
                    name,
                    seed,
                    digest,
                    overrides,
                    seed == rep,
                    config.fly,
                    config.fly_mode,
                )
                for seed in seeds
            )

    existing = read_runs(out_path / "stale-runs.csv") + read_runs(out_path / "runs.csv")
    wanted = {t.key: t for t in tasks}
    finished: dict[tuple[str, str, int, str], dict[str, str]] = {}
    stale: dict[tuple[str, str, int, str], dict[str, str]] = {}
    for row in existing:  # later rows (runs.csv) win over earlier ones
        key = _row_key(row)
        if key is None:
            continue
        if key in wanted:
            stale.pop(key, None)
            if row["reason"].startswith(_ERROR_PREFIX):
                finished.pop(key, None)
                continue
            finished[key] = row
        else:
            stale[key] = row
    plan = BenchPlan(
        config=config,
        out=out_path,
        scenarios=labels,
        scenes=scenes,
        slugs=slugs,
        tasks=tuple(tasks),
        params=params,
        hashes=hashes,
        finished={},
        stale=tuple(stale.values()),
    )
    keep = {
        key: row
        for key, row in finished.items()
        if not wanted[key].representative or plan.path_file(wanted[key]).is_file()
    }
    return dataclasses.replace(plan, finished=keep)


# ----------------------------------------------------------------------------------------
# One run (in a worker process or in the caller's)
# ----------------------------------------------------------------------------------------


def _fmt(value: float | None) -> str:
    if value is None:
        return ""
    if not math.isfinite(value):
        return str(value)
    return f"{value:.6f}"


def _flag(value: bool) -> str:
    return "1" if value else "0"


def fly_plan(scene: Scene, task: Task, result: PlanResult) -> FlightOutcome | None:
    """Fly one planned run in MuJoCo with the closed-loop runner (``apfsa_mj.flight.runner.fly``).

    This is the bench's one call into the closed loop, made for every run when
    :attr:`BenchConfig.fly` is set. In ``"track"`` mode the UAV tracks ``result``'s path
    (a failed plan is not flown); in ``"guide"`` mode (reactive planners with
    ``fly_mode="auto"``) the planner guides it online from the measured state, seeded
    with the run's seed. Nothing is written to disk and no video is rendered.

    Args:
        scene: The scene.
        task: The run (planner, seed, overrides, ``fly_mode``).
        result: The offline plan of the run.

    Returns:
        The :class:`FlightOutcome`, or None when there is nothing to fly.

    """
    from apfsa_mj.flight.config import FlightConfig
    from apfsa_mj.run.fly import fly

    mode = "guide" if task.fly_mode == "auto" and get_spec(task.planner).reactive else "track"
    if mode == "track" and not result.success:
        return None
    flight = fly(
        scene,
        task.planner,
        seed=task.seed,
        config=FlightConfig(mode=mode),
        overrides=task.overrides,
        plan=result,
    )
    m = flight.metrics
    clearances = [float(v) for v in m["min_clearance_m"].values() if v is not None]
    return FlightOutcome(
        reached=bool(m["reached"]),
        collided=bool(m["collided"]),
        contacts=int(m["contacts"]["total_events"]),
        no_fly_violations=int(m["no_fly_violations"]["total_events"]),
        end_reason=f"{mode}: {m['end_reason']}",
        min_clearance_m=min(clearances) if clearances else math.inf,
    )


class _Runner:
    """Plans tasks on a fixed set of scenes, keeping one planner per configuration."""

    def __init__(self, scenes: Mapping[str, Scene]) -> None:
        self.scenes = dict(scenes)
        self.planners: dict[tuple[str, str, str], Any] = {}

    def run(self, task: Task) -> tuple[dict[str, str], dict[str, Any] | None]:
        """Plan (and fly) one task; exceptions become an ``error:`` row."""
        try:
            return self._run(task)
        except Exception as err:
            row = _empty_row(task, self.scenes[task.scenario])
            where = traceback.extract_tb(err.__traceback__)[-1]
            row["reason"] = (
                f"{_ERROR_PREFIX} {type(err).__name__}: {err} "
                f"({Path(where.filename).name}:{where.lineno})"
            ).replace("\n", " ")
            return row, None

    def _run(self, task: Task) -> tuple[dict[str, str], dict[str, Any] | None]:
        scene = self.scenes[task.scenario]
        key = (task.scenario, task.planner, task.config_hash)
        planner = self.planners.get(key)
        if planner is None:
            planner = make_planner(task.planner, scene, task.overrides)
            self.planners[key] = planner
        result: PlanResult = planner.plan(seed=task.seed)
        check = check_path(scene, result.waypoints)
        movers = (
            check_path(scene, result.waypoints, result.times)
            if scene.moving_spheres and result.success
            else None
        )
        row = _empty_row(task, scene)
        row.update(
            success=_flag(result.success),
            reason=result.reason.replace("\n", " "),
            length_m=_fmt(result.length_m),
            planning_time_s=_fmt(result.planning_time_s),
            energy_j=_fmt(result.energy_j),
            sa_escapes=str(int(result.sa_escapes)),
            waypoints=str(len(result.waypoints)),
            path_verified=_flag(check.ok),
            path_clearance_m=_fmt(check.min_clearance),
            movers_clear="" if movers is None else _flag(movers.ok),
            reproducible=_flag(bool(result.extra.get("reproducible", True))),
        )
        flight = fly_plan(scene, task, result) if task.fly else None
        if flight is not None:
            row.update(
                flown="1",
                reached=_flag(flight.reached),
                collided=_flag(flight.collided),
                contacts=str(int(flight.contacts)),
                no_fly_violations=str(int(flight.no_fly_violations)),
                end_reason=flight.end_reason.replace("\n", " "),
                min_clearance_m=_fmt(flight.min_clearance_m),
            )
        path = None
        if task.representative:
            path = {
                "scenario": task.scenario,
                "config_hash": task.config_hash,
                "path_verified": bool(check.ok),
                **result.to_json_dict(),
            }
        return row, path


def _empty_row(task: Task, scene: Scene) -> dict[str, str]:
    row = dict.fromkeys(RUN_COLUMNS, "")
    row.update(
        scenario=task.scenario,
        planner=task.planner,
        seed=str(task.seed),
        config_hash=task.config_hash,
        success="0",
        straight_line_m=_fmt(scene.straight_line_length),
        sa_escapes="0",
        waypoints="0",
        path_verified="0",
        reproducible="1",
        flown="0",
    )
    return row


_WORKER: list[_Runner] = []  # the worker process's runner (set by its initializer)


def _init_worker(scenes: Mapping[str, Scene]) -> None:
    """Worker initializer: keep the scenes; leave SIGINT and SIGTERM to the parent.

    Ctrl-C in a terminal (or a SIGTERM to the process group) reaches the workers too;
    they ignore it so that the parent can stop in order and keep every finished row. The
    parent ends them with SIGKILL (:func:`_terminate`); should the parent die first,
    they exit when their task queue breaks.
    """
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    # The parent spawned this process with the signals blocked (:func:`_submit`), so
    # none could arrive before they were ignored; a pending one is dropped here.
    signal.pthread_sigmask(signal.SIG_UNBLOCK, _STOP_SIGNALS)
    _WORKER[:] = [_Runner(scenes)]


_STOP_SIGNALS = {signal.SIGINT, signal.SIGTERM}


def _submit(
    executor: ProcessPoolExecutor, task: Task
) -> Future[tuple[dict[str, str], dict[str, Any] | None]]:
    """Submit ``task`` with SIGINT and SIGTERM blocked in this thread.

    ``submit`` may spawn a worker; a spawned process inherits the signal mask, so a
    Ctrl-C that reaches the process group while the worker is still starting waits
    until its initializer ignores it instead of killing it with a traceback. The
    parent's own signal is delivered as soon as the mask is restored.
    """
    previous = signal.pthread_sigmask(signal.SIG_BLOCK, _STOP_SIGNALS)
    try:
        return executor.submit(_worker_run, task)
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, previous)


def _worker_run(task: Task) -> tuple[dict[str, str], dict[str, Any] | None]:
    return _WORKER[0].run(task)


# ----------------------------------------------------------------------------------------
# Writing
# ----------------------------------------------------------------------------------------


def _csv_text(columns: Sequence[str], rows: Iterable[Mapping[str, Any]], header: bool) -> str:
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    if header:
        writer.writerow(columns)
    for row in rows:
        writer.writerow([row.get(c, "") for c in columns])
    return buf.getvalue()


def _sorted_rows(
    plan: BenchPlan, rows: Mapping[tuple[str, str, int, str], Mapping[str, str]]
) -> list[Mapping[str, str]]:
    return [rows[t.key] for t in plan.tasks if t.key in rows]


def _write_manifest(plan: BenchPlan) -> Path:
    cfg = plan.config
    manifest = {
        "format": _ROW_FORMAT,
        "scenarios": list(plan.scenarios),
        "planners": list(dict.fromkeys(cfg.planners)),
        "runs": cfg.runs,
        "seeds": {p: len(cfg.seeds_for(p)) for p in dict.fromkeys(cfg.planners)},
        "budget_s": cfg.budget_s,
        "budgeted_planners": list(cfg.budgeted_planners),
        "overrides": _jsonable({k: dict(v) for k, v in cfg.overrides.items()}),
        "fly": cfg.fly,
        "fly_mode": cfg.fly_mode if cfg.fly else None,
        "jobs": cfg.workers,
        "representative_seed": cfg.representative_seed,
        "config_hashes": plan.hashes,
        "params": plan.params,
        "wall_clock_columns": list(WALL_CLOCK_COLUMNS),
    }
    path = plan.out / "bench.json"
    atomic_write_text(path, json.dumps(manifest, indent=2) + "\n")
    return path


def _write_results(plan: BenchPlan, rows: list[Mapping[str, str]]) -> list[Path]:
    """Write runs.csv, summary.csv and summary.md atomically; return their paths."""
    out = plan.out
    atomic_write_text(out / "runs.csv", _csv_text(RUN_COLUMNS, rows, header=True))
    parsed = read_runs(out / "runs.csv")  # summaries use exactly what the file says
    planners = list(dict.fromkeys(plan.config.planners))
    summary = summarize(parsed, plan.scenarios, planners)
    atomic_write_text(
        out / "summary.csv",
        _csv_text(
            SUMMARY_COLUMNS,
            ({k: _summary_cell(v) for k, v in s.items()} for s in summary),
            header=True,
        ),
    )
    atomic_write_text(out / "summary.md", summary_markdown(plan, summary))
    return [out / "runs.csv", out / "summary.csv", out / "summary.md"]


def _summary_cell(value: Any) -> str:
    if value is None:
        return ""
    if isinstance(value, float):
        return _fmt(value)
    return str(value)


# ----------------------------------------------------------------------------------------
# Summaries
# ----------------------------------------------------------------------------------------


def quantile(values: Sequence[float], q: float) -> float:
    """Quantile ``q`` in ``[0, 1]`` by linear interpolation (numpy's default method)."""
    data = sorted(values)
    if not data:
        raise ValueError("quantile of no values")
    pos = q * (len(data) - 1)
    lo = math.floor(pos)
    hi = min(lo + 1, len(data) - 1)
    return data[lo] + (data[hi] - data[lo]) * (pos - lo)


def _succeeded(row: Mapping[str, str]) -> bool:
    return row["success"] == "1" and row["path_verified"] == "1"


def summarize(
    rows: Iterable[Mapping[str, str]], scenarios: Sequence[str], planners: Sequence[str]
) -> list[dict[str, Any]]:
    """Per (scenario, planner) statistics of ``runs.csv`` rows, in the given order.

    Definitions (every statistic over the rows of that scenario and planner):

    * ``success_rate``: runs with ``success`` and ``path_verified``, over ``runs``.
    * ``length_*``: best (shortest) / mean / worst (longest) length of successful runs.
    * ``length_over_straight_mean``: mean of ``length_m / straight_line_m`` over them.
    * ``ratio_to_best_*``: best / mean / worst of ``length_m / L*`` over them, where
      ``L*`` is the shortest successful path *any* planner of the bench found on the
      scenario.
    * ``time_median_s``, ``time_p95_s``: median and 95th percentile (linear
      interpolation) of ``planning_time_s`` over all runs without an error.
    * ``movers_clear_rate``: on a scene with moving spheres, successful runs whose path,
      flown at its own waypoint times, stays clear of them (``movers_clear``), over
      successful runs. The static baselines (RRT, RRT*, A*) do not see moving spheres;
      their times are those of flying the path at the scene's top speed.
    * ``collision_free_rate``: flown runs without a collision, over flown runs;
      ``flight_success_rate``: flown runs that reached the goal without a collision.

    Statistics without data are None.
    """
    groups: dict[tuple[str, str], list[Mapping[str, str]]] = {}
    for row in rows:
        groups.setdefault((row["scenario"], row["planner"]), []).append(row)
    best_any: dict[str, float] = {}
    for (scenario, _), group in groups.items():
        for row in group:
            if _succeeded(row):
                length = float(row["length_m"])
                best_any[scenario] = min(best_any.get(scenario, math.inf), length)
    out: list[dict[str, Any]] = []
    for scenario in scenarios:
        for planner in planners:
            group = groups.get((scenario, planner), [])
            if not group:
                continue
            ok = [r for r in group if _succeeded(r)]
            lengths = [float(r["length_m"]) for r in ok]
            over = [float(r["length_m"]) / float(r["straight_line_m"]) for r in ok]
            ratios = [x / best_any[scenario] for x in lengths] if lengths else []
            errors = [r for r in group if r["reason"].startswith(_ERROR_PREFIX)]
            times = [float(r["planning_time_s"]) for r in group if r not in errors]
            flown = [r for r in group if r["flown"] == "1"]
            timed = [r for r in ok if r["movers_clear"] != ""]
            out.append(
                {
                    "scenario": scenario,
                    "planner": planner,
                    "runs": len(group),
                    "successes": len(ok),
                    "success_rate": len(ok) / len(group),
                    "length_best_m": min(lengths) if lengths else None,
                    "length_mean_m": statistics.fmean(lengths) if lengths else None,
                    "length_worst_m": max(lengths) if lengths else None,
                    "length_over_straight_mean": statistics.fmean(over) if over else None,
                    "ratio_to_best_best": min(ratios) if ratios else None,
                    "ratio_to_best_mean": statistics.fmean(ratios) if ratios else None,
                    "ratio_to_best_worst": max(ratios) if ratios else None,
                    "time_median_s": statistics.median(times) if times else None,
                    "time_p95_s": quantile(times, 0.95) if times else None,
                    "sa_escapes_mean": statistics.fmean(int(r["sa_escapes"]) for r in group),
                    "movers_clear_rate": (
                        sum(r["movers_clear"] == "1" for r in timed) / len(timed)
                        if timed
                        else None
                    ),
                    "errors": len(errors),
                    "flown": len(flown),
                    "collision_free_rate": (
                        sum(r["collided"] == "0" for r in flown) / len(flown) if flown else None
                    ),
                    "flight_success_rate": (
                        sum(r["collided"] == "0" and r["reached"] == "1" for r in flown)
                        / len(flown)
                        if flown
                        else None
                    ),
                }
            )
    return out


def _md(value: Any, digits: int = 1, pct: bool = False) -> str:
    if value is None:
        return "–"
    if pct:
        return f"{100.0 * value:.0f}%"
    return f"{value:.{digits}f}"


def summary_markdown(plan: BenchPlan, summary: Sequence[Mapping[str, Any]]) -> str:
    """``summary.md``: one table per scenario, then the definitions."""
    cfg = plan.config
    planners = list(dict.fromkeys(cfg.planners))
    seeds = ", ".join(f"{p} {len(cfg.seeds_for(p))}" for p in planners)
    lines = [
        "# Planner comparison",
        "",
        f"Scenarios: {', '.join(plan.scenarios)}  ",
        f"Planners: {', '.join(planners)}; runs (seeds 0..n-1) per scenario: {seeds}  ",
        "Sampling planners' time budget: "
        + (f"{cfg.budget_s:g} s" if cfg.budget_s is not None else "planner defaults")
        + (f"; overrides: {json.dumps(_jsonable(dict(cfg.overrides)))}" if cfg.overrides else "")
        + (f"; flown in MuJoCo (mode {cfg.fly_mode})" if cfg.fly else "; not flown"),
        "",
    ]
    by_scenario: dict[str, list[Mapping[str, Any]]] = {}
    for s in summary:
        by_scenario.setdefault(s["scenario"], []).append(s)
    for scenario in plan.scenarios:
        entries = by_scenario.get(scenario, [])
        if not entries:
            continue
        scene = plan.scenes[scenario]
        lines += [
            f"## {scenario}",
            "",
            f"Straight line start-goal: {scene.straight_line_length:.1f} m",
            "",
            "| planner | runs | success | length best / mean / worst [m] | length / straight "
            "| vs best of all: best / mean / worst | time median / p95 [s] | SA escapes "
            "| clear of movers | flight collision-free |",
            "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
        ]
        for s in entries:
            lengths = " / ".join(
                _md(s[k]) for k in ("length_best_m", "length_mean_m", "length_worst_m")
            )
            ratios = " / ".join(
                _md(s[k], 3)
                for k in ("ratio_to_best_best", "ratio_to_best_mean", "ratio_to_best_worst")
            )
            times = f"{_md(s['time_median_s'], 3)} / {_md(s['time_p95_s'], 3)}"
            flight = (
                f"{_md(s['collision_free_rate'], pct=True)} of {s['flown']}" if s["flown"] else "–"
            )
            errors = f" ({s['errors']} errors)" if s["errors"] else ""
            lines.append(
                f"| {s['planner']} | {s['runs']} | {_md(s['success_rate'], pct=True)}{errors} "
                f"| {lengths} | {_md(s['length_over_straight_mean'], 3)} | {ratios} | {times} "
                f"| {_md(s['sa_escapes_mean'], 2)} | {_md(s['movers_clear_rate'], pct=True)} "
                f"| {flight} |"
            )
        lines.append("")
    lines += [
        "Success: the planner reached the goal and its path passed the exact check "
        "(`geometry.check_path`, static obstacles). Clear of movers (scenes with moving "
        "spheres): successful paths that, flown at their own waypoint times, stay clear "
        "of the moving spheres; RRT, RRT* and A* plan without them, timed at the top "
        "speed. Lengths and ratios are over "
        'successful runs; "vs best of all" divides by the shortest successful path any '
        "planner found on the scenario. Planning times are wall-clock over all runs "
        "(they depend on the machine and its load); budgeted runs that ended on the "
        "clock (`reproducible` = 0 in runs.csv) may differ from run to run.",
        "",
    ]
    return "\n".join(lines)


# ----------------------------------------------------------------------------------------
# Running
# ----------------------------------------------------------------------------------------


class _Journal:
    """Append-only writer of finished rows to runs.csv (flushed and fsync-ed per row)."""

    def __init__(self, path: Path) -> None:
        self.handle = path.open("a", encoding="utf-8", newline="")

    def append(self, row: Mapping[str, str]) -> None:
        self.handle.write(_csv_text(RUN_COLUMNS, [row], header=False))
        self.handle.flush()
        os.fsync(self.handle.fileno())

    def close(self) -> None:
        self.handle.close()


def _terminate(executor: ProcessPoolExecutor) -> None:
    """Cancel queued runs and end the worker processes now (runs in progress are lost)."""
    kill = getattr(executor, "kill_workers", None)  # Python >= 3.14
    if callable(kill):
        kill()
    else:
        # Before 3.14 the pool exposes its processes only as this attribute.
        processes = dict(getattr(executor, "_processes", None) or {})
        for process in processes.values():
            if process.is_alive():
                process.kill()  # SIGKILL: the workers ignore SIGTERM
        for process in processes.values():
            process.join(timeout=5.0)
    executor.shutdown(wait=False, cancel_futures=True)


def run_bench(
    plan: BenchPlan,
    progress: Callable[[BenchProgress], None] | None = None,
    stop: Callable[[], bool] | None = None,
) -> BenchOutcome:
    """Run every task of ``plan`` not finished yet and write the results.

    Args:
        plan: From :func:`prepare_bench`.
        progress: Called after every finished run (and once at the start).
        stop: Polled a few times per second; when it returns True the bench stops
            (see the module docstring) and the outcome is marked interrupted.

    Returns:
        The :class:`BenchOutcome`.

    Raises:
        ApfsaError: When a worker process died (the finished rows are written first).

    """
    t_start = time.perf_counter()
    should_stop = stop or (lambda: False)
    out = plan.out
    out.mkdir(parents=True, exist_ok=True)
    (out / "paths").mkdir(exist_ok=True)
    rows: dict[tuple[str, str, int, str], Mapping[str, str]] = dict(plan.finished)
    if plan.stale:
        atomic_write_text(out / "stale-runs.csv", _csv_text(RUN_COLUMNS, plan.stale, True))
    else:
        (out / "stale-runs.csv").unlink(missing_ok=True)
    atomic_write_text(out / "runs.csv", _csv_text(RUN_COLUMNS, _sorted_rows(plan, rows), True))
    files = [_write_manifest(plan)]
    todo = list(plan.todo)
    total = len(plan.tasks)
    reused = len(plan.finished)
    counts = {"new": 0, "errors": 0}

    def report(last: Mapping[str, str] | None) -> None:
        if progress is not None:
            progress(
                BenchProgress(
                    done=len(rows),
                    total=total,
                    reused=reused,
                    errors=counts["errors"],
                    elapsed_s=time.perf_counter() - t_start,
                    last=last,
                )
            )

    journal = _Journal(out / "runs.csv")

    def record(task: Task, row: dict[str, str], path: dict[str, Any] | None) -> None:
        if path is not None:
            atomic_write_text(plan.path_file(task), json.dumps(path) + "\n")
        journal.append(row)
        rows[task.key] = row
        counts["new"] += 1
        if row["reason"].startswith(_ERROR_PREFIX):
            counts["errors"] += 1
        report(row)

    interrupted = False
    failure: str | None = None
    report(None)
    try:
        if plan.config.workers <= 1 or len(todo) <= 1:
            runner = _Runner(plan.scenes)
            for task in todo:
                if should_stop():
                    interrupted = True
                    break
                record(task, *runner.run(task))
        else:
            interrupted, failure = _run_pool(plan, todo, record, should_stop)
    finally:
        journal.close()

    final = _sorted_rows(plan, rows)
    files += _write_results(plan, final)
    interrupted = interrupted or should_stop()
    if failure is not None:
        raise ApfsaError(failure)
    if plan.config.figures and not interrupted:
        from apfsa_mj.outputs.figures import write_bench_figures

        files += write_bench_figures(plan, read_runs(out / "runs.csv"), should_stop)
        interrupted = should_stop()
    return BenchOutcome(
        rows=tuple(final),
        total=total,
        new=counts["new"],
        reused=reused,
        errors=counts["errors"],
        interrupted=interrupted,
        elapsed_s=time.perf_counter() - t_start,
        files=tuple(files),
    )


def _run_pool(
    plan: BenchPlan,
    todo: list[Task],
    record: Callable[[Task, dict[str, str], dict[str, Any] | None], None],
    should_stop: Callable[[], bool],
) -> tuple[bool, str | None]:
    """Run ``todo`` in worker processes; return ``(interrupted, failure message)``."""
    workers = min(plan.config.workers, len(todo))
    executor = ProcessPoolExecutor(
        max_workers=workers,
        mp_context=multiprocessing.get_context("spawn"),
        initializer=_init_worker,
        initargs=(dict(plan.scenes),),
    )
    pending = list(reversed(todo))
    order = {t.key: i for i, t in enumerate(todo)}
    inflight: dict[Future[tuple[dict[str, str], dict[str, Any] | None]], Task] = {}
    window = 2 * workers  # runs queued ahead, so stopping leaves little to cancel
    try:
        while pending or inflight:
            if should_stop():
                _terminate(executor)
                return True, None
            while pending and len(inflight) < window:
                task = pending.pop()
                inflight[_submit(executor, task)] = task
            done, _ = wait(inflight, timeout=0.2, return_when=FIRST_COMPLETED)
            for future in sorted(done, key=lambda f: order[inflight[f].key]):
                task = inflight.pop(future)
                try:
                    row, path = future.result()
                except BrokenProcessPool:
                    _terminate(executor)
                    if should_stop():
                        return True, None
                    return False, (
                        f"a worker process died while planning {task.scenario} "
                        f"{task.planner} seed {task.seed}; finished runs are kept"
                    )
                record(task, row, path)
    except BaseException:
        _terminate(executor)
        raise
    executor.shutdown(wait=True)
    return False, None
