"""The paper's comparison of planners: run a prepared bench and write its results.

A bench plans every (scenario, planner, seed) combination of a
:class:`~apfsa_mj.experiments.spec.BenchConfig`, verifies each path with
:func:`apfsa_mj.geometry.check_path`, optionally flies it in MuJoCo, and writes into
one output folder. The pieces, one module each:

* :mod:`~apfsa_mj.experiments.spec`: what a bench runs (configuration, tasks);
* :mod:`~apfsa_mj.experiments.resume`: checking it, building its scenes and tasks,
  and which rows of an earlier bench in the folder it reuses
  (:func:`~apfsa_mj.experiments.resume.prepare_bench`);
* :mod:`~apfsa_mj.experiments.task`: one run (plan, exact check, flight);
* :mod:`~apfsa_mj.experiments.executor`: where the runs execute (this machine's worker
  processes, :mod:`~apfsa_mj.experiments.pool`, or Ray,
  :mod:`~apfsa_mj.experiments.ray_pool`); :mod:`~apfsa_mj.experiments.pool` also has
  the journal;
* :mod:`~apfsa_mj.experiments.table`: the CSV columns and files;
* :mod:`~apfsa_mj.experiments.summary`: the statistics and ``summary.md``;
* this module: :func:`run_bench`, which runs a prepared bench and writes

``runs.csv``
    One row per run (:data:`~apfsa_mj.experiments.table.RUN_COLUMNS`), sorted by
    scenario order, planner order and seed. Written atomically at the start and at the
    end; while the bench runs, every finished row is appended to it at once (flushed
    and ``fsync``-ed), so an interrupted or killed bench keeps every finished run.
``summary.csv``, ``summary.md``
    Per scenario and planner (:data:`~apfsa_mj.experiments.table.SUMMARY_COLUMNS`),
    computed from the rows as they read back from ``runs.csv``
    (:func:`~apfsa_mj.experiments.summary.summarize`), with confidence intervals and
    each scene's difficulty (:mod:`apfsa_mj.geometry.difficulty`); ``summary.md`` also
    has the paired comparisons and length against planning time.
``paired.csv``
    Paired length ratios of ``compare_to`` against every other planner, per scenario
    and over all (:func:`~apfsa_mj.experiments.summary.paired_comparisons`).
``paths/<scenario>__<planner>__<seed>.json``
    The path of every planner's representative run (seed
    :attr:`~apfsa_mj.experiments.spec.BenchConfig.representative_seed`), in the
    ``plan`` command's JSON format.
``figures/map__<scenario>.png``, ``figures/performance__<scenario>.png``
    The paper's path comparison map and performance comparison
    (:mod:`apfsa_mj.outputs.figures`).
``figures/length_time.png`` (and ``.svg``), ``figures/length_time__<scenario>.png``
    Length (mean ratio to the best path, 95 % interval) against median planning time,
    every planner as a point, anytime planners as a line over their budgets.
``bench.json``
    The configuration: scenarios, planners, seeds, resolved parameters and hashes.
``stale-runs.csv``
    Rows found in the folder that do not belong to this bench (other scenarios,
    planners or seeds, or another configuration); kept, never lost, and reused when a
    later bench asks for them again (see :mod:`~apfsa_mj.experiments.resume`).

Determinism
    Rows are sorted, so an interrupted and resumed bench ends with the same
    ``runs.csv`` as an uninterrupted one except in the wall-clock columns
    (:data:`~apfsa_mj.experiments.table.WALL_CLOCK_COLUMNS`). Runs that ended on a
    wall-clock budget (OMPL's RRT* and Informed RRT*, RRT when it found no path in
    time; ``reproducible`` is 0) may also differ in their path columns: where such a
    run stops depends on the machine's load.

Stopping (the ``stop`` callable of :func:`run_bench`) submits nothing more, terminates
the workers (their runs in progress are lost) and writes ``runs.csv`` and the summaries
for what finished; figures are skipped. No function here prints; progress goes to an
optional callback.

Executors
    The runs execute where the ``executor`` argument of :func:`run_bench` says
    (:class:`~apfsa_mj.experiments.executor.ExecutorConfig`: this machine's worker
    processes by default, or Ray); the rows are the same either way (see
    :mod:`~apfsa_mj.experiments.executor`), and every row is recorded here, on the
    driver, as its run finishes. The executor is started (a Ray instance, or a cluster
    joined) before anything is written, so one that cannot start leaves the folder as
    it was.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from apfsa_mj.exceptions import ApfsaError
from apfsa_mj.experiments.executor import Executor, ExecutorConfig, open_executor
from apfsa_mj.experiments.pool import Journal
from apfsa_mj.experiments.resume import BenchPlan, jsonable, read_runs
from apfsa_mj.experiments.spec import RunKey, Task
from apfsa_mj.experiments.summary import (
    comparison_pairs,
    length_time_points,
    paired_comparisons,
    summarize,
    summary_markdown,
)
from apfsa_mj.experiments.table import (
    PAIRED_COLUMNS,
    ROW_FORMAT,
    WALL_CLOCK_COLUMNS,
    is_error,
    summary_cell,
    write_csv,
    write_runs,
    write_summary,
)
from apfsa_mj.geometry.difficulty import SceneDifficulty, scene_difficulty
from apfsa_mj.io import atomic_write_text

__all__ = ["BenchOutcome", "BenchProgress", "run_bench"]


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
        executor: Where the runs execute (``"local"`` or ``"ray"``).
        workers: Worker processes the runs execute on now (for Ray, the CPUs the
            cluster gives, capped by ``jobs``).
        retried: Runs submitted again because their worker process died (Ray).

    """

    done: int
    total: int
    reused: int
    errors: int
    elapsed_s: float
    last: Mapping[str, str] | None
    executor: str = "local"
    workers: int = 1
    retried: int = 0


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
        executor: Where the runs executed (``"local"`` or ``"ray"``).
        workers: Worker processes at the end (for Ray, the cluster's CPUs, capped by
            ``jobs``).
        retried: Runs submitted again because their worker process died (Ray).

    """

    rows: tuple[Mapping[str, str], ...]
    total: int
    new: int
    reused: int
    errors: int
    interrupted: bool
    elapsed_s: float
    files: tuple[Path, ...]
    executor: str = "local"
    workers: int = 1
    retried: int = 0


def run_bench(
    plan: BenchPlan,
    progress: Callable[[BenchProgress], None] | None = None,
    stop: Callable[[], bool] | None = None,
    executor: ExecutorConfig | Executor | None = None,
) -> BenchOutcome:
    """Run every task of ``plan`` not finished yet and write the results.

    Args:
        plan: From :func:`apfsa_mj.experiments.resume.prepare_bench`.
        progress: Called after every finished run (and once at the start).
        stop: Polled a few times per second; when it returns True the bench stops
            (see the module docstring) and the outcome is marked interrupted.
        executor: Where the runs execute: a configuration (started here before
            anything is written, and closed at the end), an executor already open
            (used and left open), or None for this machine's worker processes
            (``plan.config.jobs`` of them).

    Returns:
        The :class:`BenchOutcome`.

    Raises:
        ApfsaError: When a worker process died (the finished rows are written first),
            or the executor cannot start (nothing is written).

    """
    t_start = time.perf_counter()
    if executor is None or isinstance(executor, ExecutorConfig):
        opened = open_executor(executor or ExecutorConfig(), plan.config.jobs)
        try:
            return _run_bench(plan, progress, stop, opened, t_start)
        finally:
            opened.close()
    return _run_bench(plan, progress, stop, executor, t_start)


def _run_bench(
    plan: BenchPlan,
    progress: Callable[[BenchProgress], None] | None,
    stop: Callable[[], bool] | None,
    executor: Executor,
    t_start: float,
) -> BenchOutcome:
    """:func:`run_bench` on an open executor."""
    should_stop = stop or (lambda: False)
    out = plan.out
    out.mkdir(parents=True, exist_ok=True)
    (out / "paths").mkdir(exist_ok=True)
    rows: dict[RunKey, Mapping[str, str]] = dict(plan.finished)
    if plan.stale:
        write_runs(out / "stale-runs.csv", plan.stale)
    else:
        (out / "stale-runs.csv").unlink(missing_ok=True)
    write_runs(out / "runs.csv", plan.in_order(rows))
    files = [_write_manifest(plan, executor)]
    todo = plan.todo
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
                    executor=executor.kind,
                    workers=executor.workers,
                    retried=executor.retried,
                )
            )

    journal = Journal(out / "runs.csv")

    def record(task: Task, row: dict[str, str], path: dict[str, Any] | None) -> None:
        if path is not None:
            atomic_write_text(plan.path_file(task), json.dumps(path) + "\n")
        journal.append(row)
        rows[task.key] = row
        counts["new"] += 1
        if is_error(row):
            counts["errors"] += 1
        report(row)

    report(None)
    try:
        ran = executor.run(plan.scenes, todo, record, should_stop)
    finally:
        journal.close()
    interrupted, failure = ran.interrupted, ran.failure

    final = plan.in_order(rows)
    files += _write_results(plan, final)
    interrupted = interrupted or should_stop()
    if failure is not None:
        raise ApfsaError(failure)
    if plan.config.figures and not interrupted:
        files += _write_figures(plan, read_runs(out / "runs.csv"), should_stop)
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
        executor=executor.kind,
        workers=executor.workers,
        retried=executor.retried,
    )


def _write_manifest(plan: BenchPlan, executor: Executor) -> Path:
    """Write ``bench.json`` (the configuration, parameters and hashes) atomically.

    A bench on Ray also records ``executor`` (kind, cluster address and workers at the
    start); ``jobs`` is this machine's worker processes either way.
    """
    cfg = plan.config
    manifest = {
        "format": ROW_FORMAT,
        "scenarios": list(plan.scenarios),
        "planners": plan.planners,
        "runs": cfg.runs,
        "seeds": {p: len(cfg.seeds_for(p)) for p in plan.planners},
        "budget_s": cfg.budget_s,
        "budgets": None if cfg.budgets is None else list(cfg.budgets),
        "labels": plan.labels,
        "budgeted_planners": list(cfg.budgeted_planners),
        "overrides": jsonable({k: dict(v) for k, v in cfg.overrides.items()}),
        "fly": cfg.fly,
        "fly_mode": cfg.flown_as,
        "jobs": cfg.workers,
        "representative_seed": cfg.representative_seed,
        "config_hashes": plan.hashes,
        "params": plan.params,
        "wall_clock_columns": list(WALL_CLOCK_COLUMNS),
    }
    if executor.kind != "local":
        manifest["executor"] = {
            "kind": executor.kind,
            "address": executor.address,
            "workers": executor.workers,
        }
    path = plan.out / "bench.json"
    atomic_write_text(path, json.dumps(manifest, indent=2) + "\n")
    return path


def _difficulty(plan: BenchPlan) -> dict[str, SceneDifficulty]:
    """The difficulty of every scenario's scene (:func:`scene_difficulty`)."""
    return {label: scene_difficulty(plan.scenes[label]) for label in plan.scenarios}


def _write_results(plan: BenchPlan, rows: Sequence[Mapping[str, str]]) -> list[Path]:
    """Write runs.csv, summary.csv, paired.csv and summary.md atomically; return them."""
    out = plan.out
    write_runs(out / "runs.csv", rows)
    parsed = read_runs(out / "runs.csv")  # summaries use exactly what the file says
    difficulty = _difficulty(plan)
    summary = summarize(parsed, plan.scenarios, plan.labels, difficulty)
    write_summary(out / "summary.csv", summary)
    pairs = comparison_pairs(plan.labels, plan.config.compare_to)
    paired = paired_comparisons(parsed, plan.scenarios, pairs)
    write_csv(
        out / "paired.csv",
        PAIRED_COLUMNS,
        ({k: summary_cell(v) for k, v in p.items()} for p in paired),
    )
    atomic_write_text(
        out / "summary.md", summary_markdown(plan, summary, paired, difficulty)
    )
    return [out / "runs.csv", out / "summary.csv", out / "paired.csv", out / "summary.md"]


def _write_figures(
    plan: BenchPlan, rows: Sequence[Mapping[str, str]], stop: Callable[[], bool]
) -> list[Path]:
    """Write the figures (the module docstring).

    Per scenario ``map__``, ``performance__`` and ``length_time__``; over all scenarios
    ``length_time.png`` and ``length_time.svg``.

    Args:
        plan: The bench (scenes, representative runs, output folder).
        rows: The bench's rows (as read from ``runs.csv``).
        stop: Polled between scenarios; True stops early.

    Returns:
        The files written.

    """
    from apfsa_mj.outputs.figures import (
        length_time_figure,
        load_map_path,
        save_figure,
        write_scenario_figures,
    )

    folder = plan.out / "figures"
    folder.mkdir(parents=True, exist_ok=True)
    labels = plan.labels
    summary = summarize(rows, plan.scenarios, labels)
    finished = {(r["scenario"], r["planner"], r["seed"], r["config_hash"]) for r in rows}
    written: list[Path] = []
    panels: dict[str, list[dict[str, Any]]] = {}
    for scenario in plan.scenarios:
        if stop():
            break
        paths = []
        for task in plan.tasks:
            if task.scenario != scenario or not task.representative:
                continue
            if (task.scenario, task.planner, str(task.seed), task.config_hash) not in finished:
                continue
            loaded = load_map_path(plan.path_file(task), task.label)
            if loaded is not None:
                paths.append(loaded)
        entries = [s for s in summary if s["scenario"] == scenario]
        written += write_scenario_figures(
            folder,
            plan.slugs[scenario],
            scenario,
            plan.scenes[scenario],
            paths,
            entries,
            labels,
            plan.config.representative_seed,
        )
        panels[scenario] = length_time_points(entries)
    if panels and not stop():
        fig = length_time_figure(panels, plan.planners)
        written += [
            save_figure(fig, folder / "length_time.png"),
            save_figure(fig, folder / "length_time.svg"),
        ]
    return written
