"""Preparing a bench: every name checked, every scene built, and what the folder holds.

:func:`prepare_bench` turns a :class:`~apfsa_mj.experiments.spec.BenchConfig` into a
:class:`BenchPlan`: scenario labels resolved into scenes, planner parameters resolved
(defaults, then the scene file's overrides, then ``--budget`` and ``--set``), one
:class:`~apfsa_mj.experiments.spec.Task` per run, and the rows of an earlier bench in
the same folder sorted into those this bench reuses and those it keeps aside. It writes
nothing. The robustness sweep builds its own scenes and hands them to
:func:`prepare_runs`, which does the rest.

Resuming
    A run's key is ``(scenario, planner, seed, config_hash)``; ``config_hash``
    (:func:`config_hash`) is a hash of the scene's content, the planner's name, its
    fully resolved parameters and whether (and how) the run is flown. A re-run with the
    same folder reuses every row whose key it asks for and plans only the others, so a
    changed configuration never silently reuses old rows. The hash covers
    configuration, not code: after changing a planner's implementation, bench into a
    new folder (or delete its rows). Rows that ended in an exception (``reason``
    starting with ``"error:"``) are retried, and so are representative runs whose path
    file is missing. Rows of the folder that this bench does not ask for are kept in
    ``stale-runs.csv`` and reused when a later bench asks for them again.
"""

from __future__ import annotations

import csv
import dataclasses
import hashlib
import io
import json
import os
import re
from collections.abc import Container, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from apfsa_mj.exceptions import ConfigError
from apfsa_mj.experiments.spec import BenchConfig, RunKey, Task, expand_scenarios, run_label
from apfsa_mj.experiments.table import ROW_FORMAT, RUN_COLUMNS, is_error
from apfsa_mj.io import short_name
from apfsa_mj.planners import get_spec, resolve_params
from apfsa_mj.run.spec import resolve_checked_scene
from apfsa_mj.scene import Scene

__all__ = [
    "BenchPlan",
    "config_hash",
    "file_slugs",
    "jsonable",
    "output_folder",
    "prepare_bench",
    "prepare_runs",
    "read_runs",
    "registered_planners",
    "reread",
    "row_key",
    "split_rows",
]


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
        params: Resolved parameters, ``{scenario: {label: dict}}`` (the label is the
            planner's name, ``planner@Bs`` in a budget sweep).
        hashes: ``{scenario: {label: config_hash}}``.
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
    finished: Mapping[RunKey, Mapping[str, str]]
    stale: tuple[Mapping[str, str], ...]

    @property
    def todo(self) -> tuple[Task, ...]:
        """Tasks without a reusable row, in order."""
        return tuple(t for t in self.tasks if t.key not in self.finished)

    @property
    def planners(self) -> list[str]:
        """The planners, in order, without repeats."""
        return list(dict.fromkeys(self.config.planners))

    @property
    def labels(self) -> list[str]:
        """The planners as the summary names them, in order.

        With a budget sweep, an anytime planner once per budget (``rrtstar@0.2s``,
        :func:`run_label`).
        """
        return [
            run_label(p, b) for p in self.planners for b in self.config.budgets_for(p)
        ]

    def path_file(self, task: Task) -> Path:
        """Where the path of a representative run is stored."""
        return self.out / "paths" / f"{self.slugs[task.scenario]}__{task.label}__{task.seed}.json"

    def in_order(self, rows: Mapping[RunKey, Mapping[str, str]]) -> list[Mapping[str, str]]:
        """The rows of this bench's tasks, in task (``runs.csv``) order."""
        return [rows[t.key] for t in self.tasks if t.key in rows]


def _slug(label: str) -> str:
    text = re.sub(r"[^A-Za-z0-9._-]+", "_", label).strip("_.")
    # A path file is <slug>__<planner>__<seed>.json: keep it under the 255-byte name limit.
    return short_name(text or "scene", 120)


def file_slugs(labels: Sequence[str]) -> dict[str, str]:
    """A distinct file-name form of every label (a short hash is added to a repeat)."""
    slugs: dict[str, str] = {}
    for label in labels:
        slug = _slug(label)
        if slug in slugs.values():
            slug = f"{slug}-{hashlib.sha256(label.encode()).hexdigest()[:6]}"
        slugs[label] = slug
    return slugs


def jsonable(value: Any) -> Any:
    """``value`` as JSON data (keys sorted, anything else as its ``str``)."""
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
        "format": ROW_FORMAT,
        "scene": scene.to_dict(inline_terrain=True),
        "planner": planner,
        "params": dataclasses.asdict(params),
        "fly": fly,
    }
    text = json.dumps(payload, sort_keys=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:12]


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


def row_key(row: Mapping[str, str]) -> RunKey | None:
    """The key of a ``runs.csv`` row (None for a row without a valid one)."""
    try:
        return (row["scenario"], row["planner"], int(row["seed"]), row["config_hash"])
    except (KeyError, ValueError):
        return None


def output_folder(out: str | os.PathLike[str]) -> Path:
    """The output folder, checked not to be a file; nothing is created.

    Raises:
        ConfigError: For an output path that is a file.

    """
    out_path = Path(out)
    if out_path.exists() and not out_path.is_dir():
        raise ConfigError(f"--out {out}: is a file, expected a folder")
    return out_path


def reread(plan: BenchPlan) -> BenchPlan:
    """``plan`` with the folder's rows read again (after taking the folder's lock)."""
    return prepare_runs(plan.config, plan.out, plan.scenes)


def registered_planners(planners: Sequence[str]) -> list[str]:
    """The planners in order without repeats, each checked to be registered.

    Raises:
        UnknownNameError: For an unknown planner.

    """
    unique = list(dict.fromkeys(planners))
    for name in unique:
        get_spec(name)
    return unique


def prepare_bench(config: BenchConfig, out: str | os.PathLike[str]) -> BenchPlan:
    """Validate everything and build every scene; write nothing.

    Args:
        config: The bench.
        out: Output folder (may exist; it is not created here).

    Returns:
        The :class:`BenchPlan` for :func:`apfsa_mj.experiments.bench.run_bench`.

    Raises:
        ConfigError: For an unknown planner, a bad override, an output path that is a
            file, or an existing results file that is not a bench's.
        UnknownNameError: For an unknown scenario.
        SceneError: For an invalid scene file.

    """
    out_path = output_folder(out)
    planners = registered_planners(config.planners)
    for name in config.overrides:
        if name not in planners:
            raise ConfigError(
                f"--set {name}.*: planner {name!r} is not benchmarked "
                f"(benchmarked: {', '.join(planners)})"
            )
    labels = expand_scenarios(config.scenarios)
    scenes: dict[str, Scene] = {}
    for label in labels:
        scenes[label] = resolve_checked_scene(label)
    return prepare_runs(config, out_path, scenes)


def split_rows(
    out: Path, wanted: Container[RunKey]
) -> tuple[dict[RunKey, dict[str, str]], dict[RunKey, dict[str, str]]]:
    """The rows of ``out``'s ``stale-runs.csv`` then ``runs.csv`` that can be reused.

    Returns ``(finished, stale)``: the finished rows of the ``wanted`` keys (a later row
    wins over an earlier one; an error row is run again), and the rows of other keys
    (another configuration's, kept in ``stale-runs.csv``). Rows without a key are
    dropped.
    """
    finished: dict[RunKey, dict[str, str]] = {}
    stale: dict[RunKey, dict[str, str]] = {}
    for row in read_runs(out / "stale-runs.csv") + read_runs(out / "runs.csv"):
        key = row_key(row)
        if key is None:
            continue
        if key in wanted:
            stale.pop(key, None)
            if is_error(row):
                finished.pop(key, None)
                continue
            finished[key] = row
        else:
            stale[key] = row
    return finished, stale


def prepare_runs(config: BenchConfig, out: Path, scenes: Mapping[str, Scene]) -> BenchPlan:
    """The bench of ``config`` on ``scenes`` (labels in order), with the folder's rows.

    ``config.scenarios`` is not read: ``scenes`` gives the labels. The planners must be
    registered (:func:`registered_planners`) and ``out`` checked
    (:func:`output_folder`). Writes nothing.

    Raises:
        ConfigError: For a bad override, or an existing results file that is not a
            bench's.

    """
    labels = tuple(scenes)
    planners = list(dict.fromkeys(config.planners))
    total = len(labels) * sum(len(config.seeds_for(name)) for name in planners)
    if total > BenchConfig.MAX_RUNS:
        raise ConfigError(
            f"{total} runs ({len(labels)} scenarios x {len(planners)} planners x seeds); a "
            f"bench takes at most {BenchConfig.MAX_RUNS}"
        )
    params: dict[str, dict[str, dict[str, Any]]] = {}
    hashes: dict[str, dict[str, str]] = {}
    tasks: list[Task] = []
    for label in labels:
        scene = scenes[label]
        params[label], hashes[label] = {}, {}
        for name in planners:
            for budget in config.budgets_for(name):
                overrides = config.planner_overrides(name, budget)
                resolved = resolve_params(name, scene, overrides)
                run_as = run_label(name, budget)
                params[label][run_as] = jsonable(dataclasses.asdict(resolved))
                digest = config_hash(scene, name, resolved, config.flown_as)
                hashes[label][run_as] = digest
                rep = config.representative_for(name)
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
                        budget,
                    )
                    for seed in config.seeds_for(name)
                )

    wanted = {t.key: t for t in tasks}
    finished, stale = split_rows(out, wanted)
    plan = BenchPlan(
        config=config,
        out=out,
        scenarios=labels,
        scenes=dict(scenes),
        slugs=file_slugs(labels),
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
