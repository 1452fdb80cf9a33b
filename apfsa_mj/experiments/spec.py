"""What a bench runs: its configuration, its runs (tasks) and the scenario lists.

* :class:`BenchConfig`: scenarios, planners, seeds, processes, budgets and overrides,
  whether and how each plan is flown, and what is stored and drawn.
* :class:`Task`: one run, ``(scenario, planner, seed)`` with its configuration hash.
* :func:`expand_scenarios`: ``family:A-B`` ranges into scenario names.

Nothing here builds a scene or touches the disk; :mod:`apfsa_mj.experiments.resume`
turns a configuration into the runs of a bench.
"""

from __future__ import annotations

import math
import os
import re
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from typing import Any, ClassVar

from apfsa_mj.config import require
from apfsa_mj.exceptions import ConfigError
from apfsa_mj.planners import get_spec

__all__ = ["BenchConfig", "RunKey", "Task", "expand_scenarios", "run_label"]

RunKey = tuple[str, str, int, str]
"""What identifies a run: ``(scenario, planner, seed, config_hash)``."""

# ``family:A-B``: a range of seeded scenes (a name syntax, not a tunable).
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
        budgets: Time budgets [s] at which every anytime planner
            (:func:`apfsa_mj.planners.anytime_planners`; RRT*, BIT*, ...) runs, each a
            planner of its own in the summary (``rrtstar@0.2s``); None runs them once,
            at ``budget_s``. The equal-budget comparison of length against time.
        overrides: ``{planner: {parameter: value}}`` applied after ``budget_s`` (the
            CLI's ``--set PLANNER.PARAM=VALUE``).
        fly: Also fly each plan in MuJoCo
            (:func:`apfsa_mj.experiments.task.fly_plan`).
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
        paths: Store the representative runs' paths (``paths/``); False stores none
            (and no run is representative).
        figures: Draw the figures at the end.
        compare_to: Planners (labels) whose paired length ratios against every other
            planner ``paired.csv`` and ``summary.md`` report (the first planner when
            none of them is benchmarked).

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
    budgets: tuple[float, ...] | None = None
    overrides: Mapping[str, Mapping[str, Any]] = field(default_factory=dict)
    fly: bool = False
    fly_mode: str = "track"
    budgeted_planners: tuple[str, ...] = (
        "rrt",
        "rrtstar",
        "informed_rrtstar",
        "rrtconnect",
        "bitstar",
        "aorrtc",
    )
    seedless_planners: tuple[str, ...] = ("astar",)
    seedless_runs: int | None = None
    representative_seed: int = 0
    paths: bool = True
    figures: bool = True
    compare_to: tuple[str, ...] = ("apfsa", "apfsa-plus")

    # Limits, not settings: a bench builds every scene and every task before its first
    # run, so more than these is refused at once (one line) instead of working for
    # minutes (or running out of memory) before it prints anything.
    MAX_SCENARIOS: ClassVar[int] = 10_000
    MAX_RUNS: ClassVar[int] = 1_000_000

    def __post_init__(self) -> None:
        """Check the ranges (names are checked by the preparation)."""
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
            self.budgets is None
            or (
                len(self.budgets) > 0
                and all(math.isfinite(b) and b > 0.0 for b in self.budgets)
                and len(set(self.budgets)) == len(self.budgets)
            ),
            f"budgets {self.budgets} must be distinct finite numbers of seconds > 0",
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

    @property
    def flown_as(self) -> str | None:
        """How every run is flown (``fly_mode``), None when the bench does not fly."""
        return self.fly_mode if self.fly else None

    def seeds_for(self, planner: str) -> range:
        """Seeds run for ``planner``."""
        if planner in self.seedless_planners and self.seedless_runs is not None:
            return range(min(self.runs, self.seedless_runs))
        return range(self.runs)

    def representative_for(self, planner: str) -> int | None:
        """Seed of ``planner``'s representative run (None when no path is stored)."""
        if not self.paths:
            return None
        seeds = self.seeds_for(planner)
        return self.representative_seed if self.representative_seed in seeds else seeds[0]

    def budgets_for(self, planner: str) -> tuple[float | None, ...]:
        """The budgets of ``planner``'s runs.

        Each of ``budgets`` for an anytime planner in a budget sweep, else ``(None,)``
        (one set of runs at ``budget_s``).
        """
        if self.budgets is not None and get_spec(planner).anytime:
            return tuple(self.budgets)
        return (None,)

    def planner_overrides(self, planner: str, budget: float | None = None) -> dict[str, Any]:
        """The budget, then the ``overrides`` of ``planner``.

        The budget is ``budget`` (a sweep's, for an anytime planner) or ``budget_s`` (for
        a budgeted planner); an override of ``time_budget_s`` in ``overrides`` wins
        over ``budget_s`` but not over a sweep's budget.
        """
        merged: dict[str, Any] = {}
        if self.budget_s is not None and planner in self.budgeted_planners:
            merged["time_budget_s"] = self.budget_s
        merged.update(self.overrides.get(planner, {}))
        if budget is not None:
            merged["time_budget_s"] = budget
        return merged


@dataclass(frozen=True)
class Task:
    """One run: plan ``planner`` on ``scenario`` with ``seed``.

    Attributes:
        scenario: Scenario label (as in ``runs.csv``).
        planner: Planner name.
        seed: Seed.
        config_hash: Hash of the scene, planner and parameters
            (:func:`apfsa_mj.experiments.resume.config_hash`).
        overrides: Planner parameter overrides (after the scene's own).
        representative: Whether the path is stored and drawn.
        fly: Whether to fly the plan.
        fly_mode: How to fly it (see :attr:`BenchConfig.fly_mode`).
        budget_s: The time budget of a budget sweep's run [s] (None outside a sweep).

    """

    scenario: str
    planner: str
    seed: int
    config_hash: str
    overrides: Mapping[str, Any]
    representative: bool
    fly: bool
    fly_mode: str = "track"
    budget_s: float | None = None

    @property
    def label(self) -> str:
        """The planner as the summary names it (:func:`run_label`)."""
        return run_label(self.planner, self.budget_s)

    @property
    def key(self) -> RunKey:
        """``(scenario, planner, seed, config_hash)``."""
        return (self.scenario, self.planner, self.seed, self.config_hash)


def run_label(planner: str, sweep_budget: float | None) -> str:
    """``planner``, or ``planner@Bs`` for a run of a budget sweep at ``B`` seconds."""
    return planner if sweep_budget is None else f"{planner}@{sweep_budget:g}s"


def expand_scenarios(
    specs: Iterable[str], limit: int | None = None
) -> tuple[str, ...]:
    """Expand ``family:A-B`` ranges into ``family:A .. family:B``; drop duplicates.

    Args:
        specs: Scenario specs.
        limit: Most scenarios (default :attr:`BenchConfig.MAX_SCENARIOS`): every scene
            is built before the first run, so a huge range is refused at once instead of
            building for minutes.

    Raises:
        ConfigError: For an empty spec, a range with ``A > B``, or more than ``limit``
            scenarios.

    """
    cap = BenchConfig.MAX_SCENARIOS if limit is None else limit
    out: list[str] = []
    seen: set[str] = set()
    for raw in specs:
        spec = raw.strip()
        if not spec:
            raise ConfigError("empty scenario name")
        match = _RANGE.match(spec)
        if match:
            first, last = int(match.group(2)), int(match.group(3))
            if first > last:
                raise ConfigError(f"scenario range {spec!r}: {first} > {last}")
            if last - first + 1 > cap - len(out):
                raise ConfigError(
                    f"scenario range {spec!r}: {last - first + 1} scenes; a bench takes at most "
                    f"{cap} scenarios in all (each scene is built before the first run)"
                )
            names: Iterable[str] = (f"{match.group(1)}:{i}" for i in range(first, last + 1))
        else:
            names = [spec]
        for name in names:
            if name not in seen:
                seen.add(name)
                out.append(name)
        if len(out) > cap:
            raise ConfigError(f"{len(out)} scenarios; a bench takes at most {cap}")
    return tuple(out)
