"""``apfsa-mj bench``: the paper's comparison of planners over many seeded runs.

Parsing, progress display and printing only; the work is :mod:`apfsa_mj.experiments`
(:func:`~apfsa_mj.experiments.resume.prepare_bench`, then
:func:`~apfsa_mj.experiments.bench.run_bench`). Every argument is checked and every
scene built before the output folder is created, so a bad argument prints one line,
exits with status 2 and writes nothing. SIGINT (Ctrl-C) and SIGTERM stop the bench:
nothing more is started, the workers are terminated, runs.csv and the summaries are
written for the runs that finished, one line says so, and the exit status is 130
(SIGINT) or 143 (SIGTERM). Running the same command again resumes. When some runs
raised an exception (``reason`` ``error: ...`` in runs.csv), the exit status is 1; the
next bench with the same ``--out`` retries them.
"""

from __future__ import annotations

import argparse
import sys
import time
from typing import Any

from apfsa_mj.commands.common import (
    ProgressLine,
    StopSignals,
    locked_folder,
    output_dir,
    positive_float,
    positive_int,
)
from apfsa_mj.commands.executor_args import (
    add_executor_arguments,
    executor_from_args,
    executor_note,
    started_executor,
)
from apfsa_mj.config import parse_assignments
from apfsa_mj.exceptions import ConfigError
from apfsa_mj.experiments.bench import BenchOutcome, BenchProgress, run_bench
from apfsa_mj.experiments.resume import prepare_bench, reread
from apfsa_mj.experiments.spec import BenchConfig, expand_scenarios
from apfsa_mj.planners import anytime_planners, planner_names

_DEFAULTS = BenchConfig()
# Above this many scenes a line says that they are being built (it takes a while).
_MANY_SCENES = 50


def _names(text: str) -> tuple[str, ...]:
    """Argparse type: a comma-separated list of non-empty names."""
    items = tuple(item.strip() for item in text.split(","))
    if not items or any(not item for item in items):
        raise argparse.ArgumentTypeError(f"{text!r}: expected a comma-separated list of names")
    return items


# The largest time budget [s] a planner accepts (``time_budget_s`` of the OMPL planners
# and A*): a larger --budgets value is refused here, whichever planners run.
_MAX_BUDGET_S = 3600.0


def _budgets(text: str) -> tuple[float, ...]:
    """Argparse type: comma-separated distinct budgets in seconds, each in (0, 3600]."""
    out: list[float] = []
    for item in text.split(","):
        try:
            value = float(item)
        except ValueError:
            raise argparse.ArgumentTypeError(
                f"{text!r}: expected comma-separated seconds, e.g. 0.05,0.2,1,5"
            ) from None
        if not (0.0 < value <= _MAX_BUDGET_S):
            raise argparse.ArgumentTypeError(
                f"{text!r}: budget {item} must be in (0, {_MAX_BUDGET_S:g}] seconds"
            )
        if value in out:
            raise argparse.ArgumentTypeError(f"{text!r}: budget {item} is given twice")
        out.append(value)
    return tuple(out)


def _overrides(items: list[str]) -> dict[str, dict[str, str]]:
    """``--set PLANNER.PARAM=VALUE`` items as ``{planner: {param: value}}``."""
    out: dict[str, dict[str, str]] = {}
    for name, value in parse_assignments(items).items():
        planner, dot, param = name.partition(".")
        if not dot or not planner or not param:
            raise ConfigError(f"--set {name}={value}: expected PLANNER.PARAM=VALUE")
        out.setdefault(planner, {})[param] = value
    return out


class _BenchProgress:
    """Formats :class:`BenchProgress` for a :class:`ProgressLine` (bar, rate, last run)."""

    def __init__(self, line: ProgressLine) -> None:
        self.line = line
        self.first_new: tuple[float, int] | None = None

    def __call__(self, p: BenchProgress) -> None:
        now = time.perf_counter()
        if p.last is not None and self.first_new is None:
            self.first_new = (now, p.done - 1)
        width = 24
        filled = int(width * p.done / p.total) if p.total else width
        bar = "#" * filled + "." * (width - filled)
        rate = ""
        if self.first_new is not None and p.done > self.first_new[1]:
            elapsed = now - self.first_new[0]
            new = p.done - self.first_new[1]
            if elapsed > 0 and new > 1:
                per_s = (new - 1) / elapsed
                left = (p.total - p.done) / per_s if per_s > 0 else 0.0
                rate = f" {per_s:.1f} runs/s, {_duration(left)} left"
        last = ""
        if p.last is not None:
            ok = "ok" if p.last["success"] == "1" else "failed"
            last = f" | {p.last['scenario']} {p.last['planner']} #{p.last['seed']} {ok}"
        errors = f", {p.errors} errors" if p.errors else ""
        note = executor_note(p.executor, p.workers, p.retried)
        where = f"{',' if rate else ''} {note}" if note else ""
        text = f"bench [{bar}] {p.done}/{p.total} ({p.reused} reused{errors}){rate}{where}{last}"
        self.line.show(text, final=p.done == p.total or p.last is None)

    def close(self) -> None:
        """End the line."""
        self.line.close()


def _duration(seconds: float) -> str:
    seconds = max(0.0, seconds)
    if seconds < 90:
        return f"{seconds:.0f}s"
    if seconds < 5400:
        return f"{seconds / 60:.1f}min"
    return f"{seconds / 3600:.1f}h"


def _config(args: argparse.Namespace) -> BenchConfig:
    return BenchConfig(
        scenarios=args.scenarios,
        planners=args.planners,
        runs=args.runs,
        jobs=args.jobs,
        budget_s=args.budget,
        budgets=args.budgets,
        overrides=_overrides(args.set or []),
        fly=args.fly,
        fly_mode=args.fly_mode,
        seedless_runs=args.seedless_runs,
        figures=not args.no_figures,
    )


def _run(args: argparse.Namespace) -> int:
    out = output_dir(args.out)
    executor_config = executor_from_args(args)
    config = _config(args)
    scenes = len(expand_scenarios(config.scenarios))  # refuses a huge range at once
    if scenes > _MANY_SCENES and not args.quiet:
        print(f"bench: building {scenes} scenes ...", file=sys.stderr, flush=True)
    plan = prepare_bench(config, out)  # everything checked; nothing written yet

    stop = StopSignals()
    progress = None if args.quiet else _BenchProgress(ProgressLine())
    with (
        started_executor(executor_config, plan.config.jobs) as executor,
        locked_folder(out),
        stop.installed(),
    ):
        plan = reread(plan)  # the folder's rows as they are, now that it is ours
        try:
            outcome = run_bench(
                plan, progress=progress, stop=lambda: stop() > 0, executor=executor
            )
        finally:
            if progress is not None:
                progress.close()
    if stop():
        print(
            f"apfsa-mj: bench stopped by {stop.name}: {len(outcome.rows)} of {outcome.total} "
            f"runs finished, runs.csv and summaries written to {plan.out} for those; run the "
            "same command again to resume",
            file=sys.stderr,
        )
        return stop.exit_status
    _report(outcome, plan.out, args.quiet)
    return 1 if outcome.errors else 0


def _report(outcome: BenchOutcome, out: Any, quiet: bool) -> None:
    if not quiet:
        print((out / "summary.md").read_text(encoding="utf-8"))
    note = executor_note(outcome.executor, outcome.workers, outcome.retried)
    where = f" on {note}" if note else ""
    print(
        f"bench: {outcome.total} runs ({outcome.new} new, {outcome.reused} reused) in "
        f"{outcome.elapsed_s:.1f} s{where} -> {out}/ (runs.csv, summary.csv, paired.csv, "
        "summary.md, figures/)"
    )
    if outcome.errors:
        print(
            f"apfsa-mj: {outcome.errors} runs raised an exception (reason 'error: ...' in "
            "runs.csv); they are retried by the next bench with this --out",
            file=sys.stderr,
        )


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``bench`` command."""
    parser = sub.add_parser(
        "bench",
        help="compare planners over many seeded runs (the paper's comparison)",
        description=(
            "Plan every scenario with every planner for seeds 0..runs-1 in parallel "
            "processes (or as Ray tasks on a cluster: --executor ray), verify each path "
            "exactly, and write runs.csv, summary.csv, "
            "summary.md, paths/ and figures/ into --out. A re-run with the same --out "
            "skips finished runs (keyed by scenario, planner, seed and a hash of the "
            "scene and the planner's resolved parameters); Ctrl-C or SIGTERM keeps every "
            "finished run. planning_time_s is wall-clock, and runs that end on a time "
            "budget (RRT*, Informed RRT*) may differ between runs. Exit status: 0, 1 when "
            "some runs raised an exception (retried by the next bench), 2 for bad "
            "arguments (nothing written), 130 / 143 when stopped by SIGINT / SIGTERM."
        ),
    )
    parser.add_argument(
        "--scenarios",
        type=_names,
        default=_DEFAULTS.scenarios,
        metavar="LIST",
        help="comma-separated built-in names, scene files, family:SEED or family:A-B "
        f"ranges (default: {','.join(_DEFAULTS.scenarios)})",
    )
    parser.add_argument(
        "--planners",
        type=_names,
        default=_DEFAULTS.planners,
        metavar="LIST",
        help=f"comma-separated planners, of {','.join(planner_names())} "
        f"(default: {','.join(_DEFAULTS.planners)})",
    )
    parser.add_argument(
        "--runs",
        type=positive_int,
        default=_DEFAULTS.runs,
        help=f"seeds 0..RUNS-1 per scenario and planner (default {_DEFAULTS.runs})",
    )
    parser.add_argument(
        "--seedless-runs",
        type=positive_int,
        default=None,
        metavar="N",
        help="run only seeds 0..N-1 for planners that use no randomness "
        f"({','.join(_DEFAULTS.seedless_planners)}) (default: all RUNS)",
    )
    parser.add_argument(
        "--jobs",
        type=positive_int,
        default=0,
        help="worker processes (default: one per CPU); with --executor ray, the most runs "
        "at once (default: one per CPU of the cluster)",
    )
    parser.add_argument(
        "--budget",
        type=positive_float,
        default=None,
        metavar="SECONDS",
        help="time budget of the sampling planners "
        f"({','.join(_DEFAULTS.budgeted_planners)}) (default: their own, 1 s)",
    )
    parser.add_argument(
        "--budgets",
        type=_budgets,
        default=None,
        metavar="LIST",
        help="run every anytime planner "
        f"({','.join(anytime_planners())}) at each of these time budgets [s], e.g. "
        "0.05,0.2,1,5: the summary and figures/length_time.png then give length against "
        "planning time (the others run once, at --budget)",
    )
    parser.add_argument(
        "--set",
        action="append",
        metavar="PLANNER.PARAM=VALUE",
        help="override a planner parameter (repeatable; applied after --budget)",
    )
    parser.add_argument(
        "--fly", action="store_true", help="also fly each plan in MuJoCo (flight columns)"
    )
    parser.add_argument(
        "--fly-mode",
        choices=("track", "auto"),
        default=_DEFAULTS.fly_mode,
        help="with --fly: 'track' flies each planned path (default); 'auto' lets apf and "
        "apfsa guide online instead",
    )
    parser.add_argument(
        "--out", default="recordings/bench", help="output folder (default recordings/bench)"
    )
    parser.add_argument("--no-figures", action="store_true", help="skip the PNG figures")
    add_executor_arguments(parser)
    parser.add_argument(
        "--quiet", action="store_true", help="no progress line and no summary table"
    )
    parser.set_defaults(handler=_run)
