"""``apfsa-mj robustness``: success and collision-free rates as disturbances grow.

Parsing, progress display and printing only; the work is :mod:`apfsa_mj.experiments.robustness`.
Every argument is checked and every scene built before the output folder is created, so
a bad argument prints one line, exits with status 2 and writes nothing. SIGINT (Ctrl-C)
and SIGTERM stop the sweep: nothing more is started, the workers are terminated,
runs.csv and the robustness table are written for the runs that finished, one line says
so, and the exit status is 130 (SIGINT) or 143 (SIGTERM). Running the same command
again resumes. When some runs raised an exception the exit status is 1; the next sweep
with the same ``--out`` retries them.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import sys

from apfsa_mj.commands.common import (
    ProgressLine,
    StopSignals,
    locked_folder,
    non_negative_int,
    output_dir,
    positive_int,
)
from apfsa_mj.commands.executor_args import (
    add_executor_arguments,
    executor_from_args,
    executor_note,
    started_executor,
)
from apfsa_mj.experiments.bench import BenchProgress
from apfsa_mj.experiments.resume import reread
from apfsa_mj.experiments.robustness import RobustnessConfig, prepare_robustness, run_robustness
from apfsa_mj.experiments.spec import expand_scenarios
from apfsa_mj.scene.disturbances import DRYDEN_INTENSITIES

_DEFAULTS = RobustnessConfig()
# Above this many scenes a line says that they are being built (it takes a while).
_MANY_SCENES = 50


def _names(text: str) -> tuple[str, ...]:
    """Argparse type: a comma-separated list of non-empty names."""
    items = tuple(item.strip() for item in text.split(","))
    if not items or any(not item for item in items):
        raise argparse.ArgumentTypeError(f"{text!r}: expected a comma-separated list of names")
    return items


def _levels(text: str, upper: float | None = None) -> tuple[float, ...]:
    """Comma-separated finite numbers >= 0 (and <= ``upper``); ``none`` for no levels."""
    if text.strip().lower() == "none":
        return ()
    items = [item.strip() for item in text.split(",")]
    out: list[float] = []
    for item in items:
        try:
            value = float(item)
        except ValueError:
            raise argparse.ArgumentTypeError(
                f"{text!r}: {item!r} is not a number (expected a comma-separated list)"
            ) from None
        if not math.isfinite(value) or value < 0.0 or (upper is not None and value > upper):
            bound = f"in [0, {upper:g}]" if upper is not None else ">= 0"
            raise argparse.ArgumentTypeError(f"{text!r}: {item} must be a finite number {bound}")
        out.append(value)
    return tuple(out)


def _non_negative_levels(text: str) -> tuple[float, ...]:
    """Argparse type: comma-separated finite numbers >= 0."""
    return _levels(text)


def _scale_levels(text: str) -> tuple[float, ...]:
    """Argparse type: comma-separated thrust scales in [0, 1]."""
    return _levels(text, upper=1.0)


def _lag_levels(text: str) -> tuple[float, ...]:
    """Argparse type: comma-separated motor time constants in [0, 10] s, or ``none``."""
    return _levels(text, upper=10.0)


def _turbulence_levels(text: str) -> tuple[str, ...]:
    """Argparse type: comma-separated Dryden intensities, or ``none``."""
    if text.strip().lower() == "none":
        return ()
    names = tuple(item.strip().lower() for item in text.split(","))
    for name in names:
        if name not in DRYDEN_INTENSITIES:
            raise argparse.ArgumentTypeError(
                f"{text!r}: {name!r} is not a turbulence intensity "
                f"({', '.join(DRYDEN_INTENSITIES)})"
            )
    return names


def _non_negative(text: str) -> float:
    """Argparse type: one finite number >= 0."""
    values = _levels(text) if text.strip().lower() != "none" else ()
    if len(values) != 1:
        raise argparse.ArgumentTypeError(f"{text!r}: expected one number")
    return values[0]


class _SweepProgress:
    """Formats :class:`BenchProgress` of the sweep for a :class:`ProgressLine`."""

    def __init__(self, line: ProgressLine) -> None:
        self.line = line

    def __call__(self, p: BenchProgress) -> None:
        last = ""
        if p.last is not None:
            last = (f" | {p.last['scenario']} {p.last['planner']} #{p.last['seed']} "
                    f"{p.last['end_reason'] or p.last['reason']}")
        errors = f", {p.errors} errors" if p.errors else ""
        note = executor_note(p.executor, p.workers, p.retried)
        where = f", {note}" if note else ""
        text = (f"robustness {p.done}/{p.total} runs ({p.reused} reused{errors}) "
                f"{p.elapsed_s:.0f} s{where}{last}")
        self.line.show(text, final=p.done == p.total or p.last is None)

    def close(self) -> None:
        """End the line."""
        self.line.close()


def _config(args: argparse.Namespace) -> RobustnessConfig:
    return RobustnessConfig(
        scenarios=args.scenarios,
        planners=args.planners,
        runs=args.runs,
        jobs=args.jobs,
        wind_levels=args.wind,
        gust_ratio=args.gust_ratio,
        noise_levels=args.noise,
        motor_levels=args.motor,
        faulty_motor=args.faulty_motor,
        combined=not args.no_combined,
        motor_lag_levels=args.motor_lag,
        dryden_levels=args.turbulence,
    )


def _run(args: argparse.Namespace) -> int:
    out = output_dir(args.out)
    executor_config = executor_from_args(args)
    config = _config(args)
    scenes = len(expand_scenarios(config.scenarios))  # refuses a huge range at once
    if scenes > _MANY_SCENES and not args.quiet:
        print(f"robustness: building {scenes} scenes ...", file=sys.stderr, flush=True)
    plan = prepare_robustness(config, out)  # everything checked; nothing written
    stop = StopSignals()
    progress = None if args.quiet else _SweepProgress(ProgressLine())
    with (
        started_executor(executor_config, plan.bench.config.jobs) as executor,
        locked_folder(out),
        stop.installed(),
    ):
        plan = dataclasses.replace(plan, bench=reread(plan.bench))  # the rows as they are now
        try:
            outcome = run_robustness(
                plan, progress=progress, stop=lambda: stop() > 0, executor=executor
            )
        finally:
            if progress is not None:
                progress.close()
    bench = outcome.bench
    if stop():
        print(
            f"apfsa-mj: robustness stopped by {stop.name}: {len(bench.rows)} of {bench.total} "
            f"runs finished, runs.csv and robustness.csv/.md written to {plan.out} for those; "
            "run the same command again to resume",
            file=sys.stderr,
        )
        return stop.exit_status
    if not args.quiet:
        print((plan.out / "robustness.md").read_text(encoding="utf-8"))
    note = executor_note(bench.executor, bench.workers, bench.retried)
    where = f" on {note}" if note else ""
    print(
        f"robustness: {bench.total} runs ({bench.new} new, {bench.reused} reused) in "
        f"{bench.elapsed_s:.1f} s{where} -> {plan.out}/ (robustness.csv, robustness.md, "
        "runs.csv)"
    )
    if bench.errors:
        print(
            f"apfsa-mj: {bench.errors} runs raised an exception (reason 'error: ...' in "
            "runs.csv); they are retried by the next sweep with this --out",
            file=sys.stderr,
        )
        return 1
    return 0


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``robustness`` command."""
    d = _DEFAULTS
    parser = sub.add_parser(
        "robustness",
        help="success and collision-free rates against wind, sensor noise, motor faults, "
        "motor lag and turbulence",
        description=(
            "Fly every scenario with every planner under growing disturbances (one factor "
            "at a time: crosswind with gusts, sensor noise, a weakened motor, plus all "
            "combined) for seeds 0..runs-1 in parallel processes (or as Ray tasks: "
            "--executor ray), and write "
            "robustness.csv and robustness.md (success and collision-free rates with the "
            "number of runs behind each) and runs.csv into --out. A re-run with the same "
            "--out skips finished runs; Ctrl-C or SIGTERM keeps every finished run. Exit "
            "status: 0, 1 when some runs raised an exception, 2 for bad arguments "
            "(nothing written), 130 / 143 when stopped by SIGINT / SIGTERM."
        ),
    )
    parser.add_argument("--scenarios", type=_names, default=d.scenarios, metavar="LIST",
                        help="comma-separated built-in names, scene files, family:SEED or "
                        f"family:A-B ranges (default: {','.join(d.scenarios)})")
    parser.add_argument("--planners", type=_names, default=d.planners, metavar="LIST",
                        help=f"comma-separated planners (default: {','.join(d.planners)})")
    parser.add_argument("--runs", type=positive_int, default=d.runs,
                        help=f"seeds 0..RUNS-1 per scenario, condition and planner "
                        f"(default {d.runs})")
    parser.add_argument("--jobs", type=positive_int, default=0,
                        help="worker processes (default: one per CPU); with --executor ray, "
                        "the most runs at once (default: one per CPU of the cluster)")
    parser.add_argument("--wind", type=_non_negative_levels, default=d.wind_levels,
                        metavar="LIST", help="mean crosswind speeds [m/s], or none (default: "
                        f"{','.join(f'{v:g}' for v in d.wind_levels)})")
    parser.add_argument("--gust-ratio", type=_non_negative, default=d.gust_ratio,
                        metavar="R", help=f"gust intensity / mean wind (default {d.gust_ratio:g})")
    parser.add_argument("--noise", type=_non_negative_levels, default=d.noise_levels,
                        metavar="LIST", help="position noise levels [m]; velocity noise "
                        f"{d.velocity_noise_ratio:g}x [m/s], attitude "
                        f"{d.attitude_noise_ratio:g}x [rad] (default: "
                        f"{','.join(f'{v:g}' for v in d.noise_levels)})")
    parser.add_argument("--motor", type=_scale_levels, default=d.motor_levels, metavar="LIST",
                        help="thrust scales of the faulty motor (default: "
                        f"{','.join(f'{v:g}' for v in d.motor_levels)})")
    parser.add_argument("--faulty-motor", type=non_negative_int, default=d.faulty_motor,
                        metavar="I", help=f"which motor weakens (default {d.faulty_motor})")
    parser.add_argument("--motor-lag", type=_lag_levels, default=d.motor_lag_levels,
                        metavar="LIST", help="motor lag time constants [s], e.g. "
                        "0.02,0.05,0.08 (default: none)")
    parser.add_argument("--turbulence", type=_turbulence_levels, default=d.dryden_levels,
                        metavar="LIST", help="Dryden turbulence intensities, of "
                        f"{','.join(DRYDEN_INTENSITIES)} (default: none)")
    parser.add_argument("--no-combined", action="store_true",
                        help="skip the combined condition (gusts 3 m/s, 5 cm noise, motor 70 %%)")
    parser.add_argument("--out", default="recordings/robustness",
                        help="output folder (default recordings/robustness)")
    parser.add_argument("--quiet", action="store_true",
                        help="no progress line and no table on stdout")
    add_executor_arguments(parser)
    parser.set_defaults(handler=_run)
