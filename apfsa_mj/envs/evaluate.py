"""Evaluate any policy on the environment, with the bench's statistics and files.

:func:`evaluate_policy` flies ``episodes`` episodes (seeds ``0 .. episodes - 1``) of a
policy on each scenario in :class:`~apfsa_mj.envs.forest_nav.ForestNavEnv` and writes
what the bench writes for a planner, from the same code
(:mod:`apfsa_mj.experiments.table`, :func:`apfsa_mj.experiments.summary.summarize`), so
that a trained policy and APF-SA (:class:`~apfsa_mj.envs.expert.GuidancePolicy`) get
the same table:

``runs.csv``
    One row per episode in the bench's columns
    (:data:`~apfsa_mj.experiments.table.RUN_COLUMNS`), the episode read as a run:
    ``success`` is reaching the goal, ``path_verified`` that MuJoCo's sensors saw no
    contact and no no-fly violation, ``length_m`` the length flown, ``energy_j`` the
    paper's energy (eq. 5) of it, ``planning_time_s`` the episode's wall time (policy
    and simulation), ``sa_escapes`` those of the policy when it counts them; the
    flight columns are the episode's ``metrics.json`` numbers.
``summary.csv``
    :func:`~apfsa_mj.experiments.summary.summarize` of the rows: success rate, length
    statistics and the ratio to the straight line, collision-free rate, times.
``summary.md``
    The same per scenario, with the mean energy.
``evaluation.json``
    The policy, its arguments, the environment's settings and the scenarios.
``stale-runs.csv``
    Rows the folder held that this evaluation does not ask for (kept, as the bench
    keeps them, and reused when a later evaluation asks for them again).

Resuming, as the bench does: an episode's key is ``(scenario, policy name, seed,
config_hash)``, the hash covering the policy, its arguments, the environment's
settings (not where episodes are recorded) and the scene's content. Every row is
appended to ``runs.csv`` as its episode ends, so a stopped or killed evaluation keeps
what finished; a re-run with the same ``out`` reuses every finished row it asks for
and flies only the others (rows that ended in an exception are flown again). A
``runs.csv`` that is not a bench results file is refused before anything is written.

A policy is given as ``"module:callable"``: ``callable(env, **policy_kwargs)`` returns
the policy, which is called as ``action = policy(obs, info)`` after each ``reset`` and
``step`` (a class such as ``GuidancePolicy``, or a function that loads a trained model
and returns its ``predict``). An exception in an episode becomes a row whose ``reason``
starts with ``"error:"``, as in the bench.
"""

from __future__ import annotations

import hashlib
import importlib
import json
import math
import statistics
import time
import traceback
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from types import MappingProxyType
from typing import Any

from apfsa_mj.envs.forest_nav import ForestNavEnv
from apfsa_mj.exceptions import ApfsaError, ConfigError
from apfsa_mj.experiments.pool import Journal
from apfsa_mj.experiments.resume import jsonable, read_runs, split_rows
from apfsa_mj.experiments.spec import BenchConfig, expand_scenarios
from apfsa_mj.experiments.summary import summarize
from apfsa_mj.experiments.table import (
    ERROR_PREFIX,
    RUN_COLUMNS,
    flag_cell,
    float_cell,
    is_error,
    write_runs,
    write_summary,
)
from apfsa_mj.io import atomic_write_text

__all__ = [
    "EpisodeProgress",
    "EvaluationConfig",
    "EvaluationOutcome",
    "PreparedEvaluation",
    "episode_row",
    "evaluate_policy",
    "load_policy",
    "prepare_evaluation",
]

Policy = Callable[[Any, Mapping[str, Any]], Any]


def load_policy(text: str) -> Callable[..., Policy]:
    """The callable named ``"module:callable"`` (dots allowed after the colon).

    Raises:
        ConfigError: For a malformed name, a module that cannot be imported, a missing
            attribute or one that is not callable.
    """
    module_name, sep, attribute = text.partition(":")
    if not sep or not module_name or not attribute:
        raise ConfigError(
            f"policy {text!r}: expected MODULE:CALLABLE, e.g. apfsa_mj.envs:GuidancePolicy"
        )
    try:
        target: Any = importlib.import_module(module_name)
    except Exception as err:  # an import error of any kind is the user's input
        raise ConfigError(
            f"policy {text!r}: cannot import {module_name} ({type(err).__name__}: {err})"
        ) from None
    for part in attribute.split("."):
        if not hasattr(target, part):
            raise ConfigError(f"policy {text!r}: {module_name} has no attribute {attribute}")
        target = getattr(target, part)
    if not callable(target):
        raise ConfigError(f"policy {text!r}: {attribute} is not callable")
    factory: Callable[..., Policy] = target
    return factory


# Environment settings that change where an episode is written, not how it flies.
_NOT_HASHED = frozenset({"record_dir", "record_video"})


def _frozen(mapping: Mapping[str, Any] | None) -> Mapping[str, Any]:
    return MappingProxyType(dict(mapping or {}))


@dataclass(frozen=True)
class EvaluationConfig:
    """What :func:`evaluate_policy` runs.

    Attributes:
        policy: ``"module:callable"`` of the policy factory.
        scenarios: Scenario labels: built-in names, ``family:A-B`` ranges (expanded),
            family names (each episode draws ``family:SEED``) or scene files.
        episodes: Episodes per scenario, seeds ``0 .. episodes - 1`` (>= 1).
        policy_kwargs: Keyword arguments of the factory after the environment.
        env_kwargs: Keyword arguments of :class:`ForestNavEnv` besides ``scene``.
        label: The policy's name in the tables (the ``planner`` column); empty: the
            callable's name.
    """

    policy: str
    scenarios: tuple[str, ...]
    episodes: int = 10
    policy_kwargs: Mapping[str, Any] = field(default_factory=lambda: _frozen(None))
    env_kwargs: Mapping[str, Any] = field(default_factory=lambda: _frozen(None))
    label: str = ""

    def __post_init__(self) -> None:
        episodes = self.episodes
        if isinstance(episodes, bool) or not isinstance(episodes, int) or episodes < 1:
            raise ConfigError(f"episodes: {self.episodes!r} must be an integer >= 1")
        object.__setattr__(self, "scenarios", expand_scenarios(self.scenarios))
        if not self.scenarios:
            raise ConfigError("scenarios: give at least one")
        total = len(self.scenarios) * episodes
        if total > BenchConfig.MAX_RUNS:
            raise ConfigError(
                f"{len(self.scenarios)} scenarios x {episodes} episodes = {total} episodes; "
                f"an evaluation takes at most {BenchConfig.MAX_RUNS}, as a bench does"
            )
        object.__setattr__(self, "policy_kwargs", _frozen(self.policy_kwargs))
        object.__setattr__(self, "env_kwargs", _frozen(self.env_kwargs))

    @property
    def name(self) -> str:
        """The policy's name in the tables."""
        return self.label or self.policy.partition(":")[2].split(".")[-1]

    def config_hash(self, scenario: str, scene: Mapping[str, Any] | None = None) -> str:
        """12 hex digits keying the configuration of ``scenario``'s rows.

        Args:
            scenario: The scenario label.
            scene: The scene's content (``Scene.to_dict()``; a family's first member
                for a family), so that an edited scene file is not reused.
        """
        env_kwargs = {k: v for k, v in self.env_kwargs.items() if k not in _NOT_HASHED}
        text = json.dumps(
            jsonable(
                {
                    "policy": self.policy,
                    "policy_kwargs": dict(self.policy_kwargs),
                    "env_kwargs": env_kwargs,
                    "scenario": scenario,
                    "scene": None if scene is None else dict(scene),
                }
            ),
            sort_keys=True,
        )
        return hashlib.sha256(text.encode()).hexdigest()[:12]


@dataclass(frozen=True)
class EpisodeProgress:
    """What the progress callback is told after every episode.

    Attributes:
        done: Episodes finished (reused ones included).
        total: Episodes in the evaluation.
        last: The row just finished.
        elapsed_s: Wall time since the start [s].
        reused: Episodes whose row an earlier evaluation in the folder had written.
    """

    done: int
    total: int
    last: Mapping[str, str]
    elapsed_s: float
    reused: int = 0


@dataclass(frozen=True)
class EvaluationOutcome:
    """What :func:`evaluate_policy` did.

    Attributes:
        rows: The ``runs.csv`` rows of the finished episodes, in order.
        summary: The rows of ``summary.csv``.
        interrupted: Whether ``stop`` ended it early (the episode in progress is lost).
        errors: Episodes that raised an exception.
        files: Files written.
        reused: Rows reused from an earlier evaluation in ``out``.
    """

    rows: tuple[Mapping[str, str], ...]
    summary: tuple[Mapping[str, Any], ...]
    interrupted: bool
    errors: int
    files: tuple[Path, ...]
    reused: int = 0


def episode_row(
    scenario: str, name: str, seed: int, config_hash: str, info: Mapping[str, Any],
    wall_s: float, sa_escapes: int = 0,
) -> dict[str, str]:
    """The ``runs.csv`` row of a finished episode from its final ``info`` (see the module)."""
    clearances = [float(v) for v in info["min_clearance_m"].values() if v is not None]
    clean = not info["collided"] and info["no_fly_violations"]["total_events"] == 0
    row = dict.fromkeys(RUN_COLUMNS, "")
    row.update(
        scenario=scenario,
        planner=name,
        seed=str(seed),
        config_hash=config_hash,
        success=flag_cell(bool(info["reached"])),
        reason=str(info["end_reason"]).replace("\n", " "),
        length_m=float_cell(float(info["flown_length_m"])),
        straight_line_m=float_cell(float(info["straight_line_m"])),
        planning_time_s=float_cell(wall_s),
        energy_j=float_cell(float(info["energy_paper_j"])),
        sa_escapes=str(int(sa_escapes)),
        waypoints=str(int(info["control_steps"])),
        path_verified=flag_cell(clean),
        path_clearance_m=float_cell(min(clearances) if clearances else math.inf),
        movers_clear="",
        reproducible="1",
        flown="1",
        reached=flag_cell(bool(info["reached"])),
        collided=flag_cell(bool(info["collided"])),
        contacts=str(int(info["contacts"]["total_events"])),
        no_fly_violations=str(int(info["no_fly_violations"]["total_events"])),
        end_reason=str(info["end_reason"]).replace("\n", " "),
        min_clearance_m=float_cell(min(clearances) if clearances else math.inf),
    )
    return row


def _error_row(
    scenario: str, name: str, seed: int, config_hash: str, err: Exception
) -> dict[str, str]:
    row = dict.fromkeys(RUN_COLUMNS, "")
    where = traceback.extract_tb(err.__traceback__)[-1] if err.__traceback__ else None
    at = f" ({Path(where.filename).name}:{where.lineno})" if where is not None else ""
    row.update(
        scenario=scenario, planner=name, seed=str(seed), config_hash=config_hash,
        success="0", reason=f"{ERROR_PREFIX} {type(err).__name__}: {err}{at}".replace("\n", " "),
        sa_escapes="0", waypoints="0", path_verified="0", reproducible="1", flown="0",
    )
    return row


def _run_episode(
    env: ForestNavEnv, policy: Policy, seed: int, stop: Callable[[], bool]
) -> tuple[Mapping[str, Any] | None, float]:
    """Fly one episode; its final info (None when stopped) and wall time [s]."""
    start = time.perf_counter()
    obs, info = env.reset(seed=seed)
    while True:
        if stop():
            return None, time.perf_counter() - start
        obs, _, terminated, truncated, info = env.step(policy(obs, info))
        if terminated or truncated:
            return info, time.perf_counter() - start


@dataclass
class PreparedEvaluation:
    """An evaluation ready to fly: every scenario's environment and policy built.

    Attributes:
        config: The configuration.
        envs: The environment of each scenario.
        policies: The policy of each scenario (one per environment).
        hashes: The ``config_hash`` of each scenario's rows.
    """

    config: EvaluationConfig
    envs: dict[str, ForestNavEnv]
    policies: dict[str, Policy]
    hashes: dict[str, str] = field(default_factory=dict)

    def close(self) -> None:
        """Close the environments."""
        for env in self.envs.values():
            env.close()


def prepare_evaluation(config: EvaluationConfig) -> PreparedEvaluation:
    """Build every scenario's environment and policy, so that bad input costs nothing.

    Raises:
        ConfigError: For a bad policy name, scenario, environment setting or policy
            argument.
    """
    factory = load_policy(config.policy)
    prepared = PreparedEvaluation(config, {}, {})
    try:
        for scenario in config.scenarios:
            env = ForestNavEnv(scenario, label=config.name, **dict(config.env_kwargs))
            prepared.envs[scenario] = env
            prepared.hashes[scenario] = config.config_hash(scenario, env.scene.to_dict())
            try:
                policy = factory(env, **dict(config.policy_kwargs))
            except ApfsaError:
                raise
            except TypeError as err:
                raise ConfigError(f"policy {config.policy}: {err}") from None
            if not callable(policy):
                raise ConfigError(
                    f"policy {config.policy}: it returned a {type(policy).__name__}, "
                    "not a callable policy(obs, info)"
                )
            prepared.policies[scenario] = policy
    except BaseException:
        prepared.close()
        raise
    return prepared


def folder_rows(
    prepared: PreparedEvaluation, out: Path
) -> tuple[dict[tuple[str, str, int, str], dict[str, str]], list[dict[str, str]]]:
    """The rows of ``out`` that this evaluation reuses (by key), and the others.

    Rows that ended in an exception are neither (they are flown again).

    Raises:
        ConfigError: When ``out`` holds a ``runs.csv`` or ``stale-runs.csv`` that is
            not a bench results file.
    """
    cfg = prepared.config
    wanted = {
        (scenario, cfg.name, seed, prepared.hashes[scenario])
        for scenario in cfg.scenarios
        for seed in range(cfg.episodes)
    }
    finished, stale = split_rows(out, wanted)
    return finished, list(stale.values())


def evaluate_policy(
    config: EvaluationConfig | PreparedEvaluation,
    out: Path | None = None,
    progress: Callable[[EpisodeProgress], None] | None = None,
    stop: Callable[[], bool] | None = None,
) -> EvaluationOutcome:
    """Fly every episode of ``config`` and, with ``out``, write the files (see the module).

    Every scenario's environment and the policy are built (:func:`prepare_evaluation`)
    and ``out`` is checked (and its rows read) before the first episode, so a bad name,
    setting or folder costs nothing and writes nothing. With ``out``, the episodes whose
    rows the folder already holds are reused, not flown (see the module). The
    environments are closed at the end.

    Raises:
        ConfigError: For a bad policy name, scenario, environment setting, policy
            argument or output folder (before any episode).
    """
    prepared = config if isinstance(config, PreparedEvaluation) else prepare_evaluation(config)
    cfg = prepared.config
    should_stop = stop or (lambda: False)
    name = cfg.name
    rows: list[dict[str, str]] = []
    interrupted = False
    journal: Journal | None = None
    reused = 0
    try:
        finished: dict[tuple[str, str, int, str], dict[str, str]] = {}
        if out is not None:
            from apfsa_mj.outputs.run_folder import prepare_output_folder

            finished, stale = folder_rows(prepared, out)  # refuses a foreign runs.csv now
            prepare_output_folder(out)
            if stale:
                write_runs(out / "stale-runs.csv", stale)
            else:
                (out / "stale-runs.csv").unlink(missing_ok=True)
            write_runs(out / "runs.csv", list(finished.values()))
            journal = Journal(out / "runs.csv")
        t_start = time.perf_counter()
        total = len(cfg.scenarios) * cfg.episodes
        for scenario in cfg.scenarios:
            env, policy = prepared.envs[scenario], prepared.policies[scenario]
            digest = prepared.hashes[scenario]
            for seed in range(cfg.episodes):
                earlier = finished.get((scenario, name, seed, digest))
                if earlier is not None:
                    rows.append(earlier)
                    reused += 1
                    continue
                try:
                    info, wall = _run_episode(env, policy, seed, should_stop)
                except Exception as err:  # the policy's own failure is a row, as in the bench
                    rows.append(_error_row(scenario, name, seed, digest, err))
                else:
                    if info is None:
                        interrupted = True
                        break
                    escapes = int(getattr(policy, "escapes", 0) or 0)
                    rows.append(episode_row(scenario, name, seed, digest, info, wall, escapes))
                if journal is not None:
                    journal.append(rows[-1])
                if progress is not None:
                    progress(
                        EpisodeProgress(
                            len(rows), total, rows[-1], time.perf_counter() - t_start, reused
                        )
                    )
            if interrupted:
                break
    finally:
        if journal is not None:
            journal.close()
        prepared.close()
    files: list[Path] = []
    parsed: Sequence[Mapping[str, str]] = rows
    if out is not None:
        files = _write(prepared, out, rows)
        parsed = read_runs(out / "runs.csv")
    summary = summarize(parsed, cfg.scenarios, [name])
    return EvaluationOutcome(
        rows=tuple(rows),
        summary=tuple(summary),
        interrupted=interrupted,
        errors=sum(is_error(r) for r in rows),
        files=tuple(files),
        reused=reused,
    )


def _write(
    prepared: PreparedEvaluation, out: Path, rows: Sequence[Mapping[str, str]]
) -> list[Path]:
    """runs.csv, summary.csv, summary.md, evaluation.json (atomically); their paths."""
    config = prepared.config
    write_runs(out / "runs.csv", rows)
    parsed = read_runs(out / "runs.csv")  # the summaries use exactly what the file says
    summary = summarize(parsed, config.scenarios, [config.name])
    write_summary(out / "summary.csv", summary)
    atomic_write_text(out / "summary.md", summary_markdown(config, summary, parsed))
    manifest = {
        "policy": config.policy,
        "label": config.name,
        "policy_kwargs": jsonable(dict(config.policy_kwargs)),
        "env_kwargs": jsonable(dict(config.env_kwargs)),
        "scenarios": list(config.scenarios),
        "episodes": config.episodes,
        "config_hashes": dict(prepared.hashes),
    }
    atomic_write_text(out / "evaluation.json", json.dumps(manifest, indent=2) + "\n")
    return [out / name for name in ("runs.csv", "summary.csv", "summary.md", "evaluation.json")]


def _cell(value: Any, digits: int = 2, pct: bool = False) -> str:
    if value is None:
        return "–"
    return f"{100.0 * value:.0f}%" if pct else f"{value:.{digits}f}"


def mean_energy(rows: Sequence[Mapping[str, str]], scenario: str) -> float | None:
    """Mean paper energy (eq. 5) [J] of the successful episodes of ``scenario``."""
    values = [
        float(r["energy_j"]) for r in rows
        if r["scenario"] == scenario and r["success"] == "1" and r["path_verified"] == "1"
    ]
    return statistics.fmean(values) if values else None


def summary_markdown(
    config: EvaluationConfig,
    summary: Sequence[Mapping[str, Any]],
    rows: Sequence[Mapping[str, str]],
) -> str:
    """``summary.md``: one line per scenario of the bench's statistics, then definitions."""
    lines = [
        f"# Policy evaluation: {config.name}",
        "",
        f"Policy: `{config.policy}` {json.dumps(jsonable(dict(config.policy_kwargs)))}  ",
        f"Environment: {json.dumps(jsonable(dict(config.env_kwargs)))}  ",
        f"Episodes per scenario: {config.episodes} (seeds 0..{config.episodes - 1})",
        "",
        "| scenario | episodes | success | collision-free | length mean [m] | length / straight "
        "| energy mean [J] | wall time median / p95 [s] | errors |",
        "|---|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for s in summary:
        lines.append(
            f"| {s['scenario']} | {s['runs']} | {_cell(s['success_rate'], pct=True)} "
            f"| {_cell(s['collision_free_rate'], pct=True)} | {_cell(s['length_mean_m'], 1)} "
            f"| {_cell(s['length_over_straight_mean'], 3)} "
            f"| {_cell(mean_energy(rows, s['scenario']), 0)} "
            f"| {_cell(s['time_median_s'])} / {_cell(s['time_p95_s'])} | {s['errors']} |"
        )
    lines += [
        "",
        "Success: the episode reached the goal and MuJoCo's contact and distance sensors saw "
        "no contact and no no-fly violation. Lengths, ratios and energies (the paper's eq. 5) "
        "are over successful episodes; collision-free is over all flown episodes. Wall time "
        "is of the whole episode (policy and simulation) and depends on the machine.",
        "",
    ]
    return "\n".join(lines)
