"""``apfsa-mj evaluate-policy``: episodes of any policy, with the bench's statistics.

Parsing, progress display and printing only; the work is
:func:`apfsa_mj.envs.evaluate.evaluate_policy`. The policy, every scenario and every
setting are checked (each scenario's environment and the policy are built, the rows of
``--out`` read) before the output folder is created, so a bad argument prints one line,
exits with status 2 and writes nothing. ``--out`` is locked while the evaluation runs
(a second one on the same folder gets one line), every finished episode is appended to
``runs.csv`` at once, and a re-run with the same ``--out`` reuses the finished episodes
it asks for (as ``bench`` does; rows it does not ask for go to ``stale-runs.csv``).
SIGINT (Ctrl-C) and SIGTERM stop after the current step: the episode in progress is
dropped, the files are written for the episodes that finished, and the exit status is
130 or 143. When some episodes raised an exception (``reason`` ``error:
...``), the exit status is 1. Needs the ``gym`` extra (``pip install 'apfsa-mj[gym]'``).
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import json
import sys
from typing import Any

from apfsa_mj.commands.common import (
    ProgressLine,
    StopSignals,
    locked_folder,
    output_dir,
    positive_int,
)
from apfsa_mj.commands.disturbance_args import add_disturbance_arguments
from apfsa_mj.config import parse_assignments
from apfsa_mj.exceptions import ConfigError, OutputError
from apfsa_mj.io import os_reason

_DEFAULT_SCENARIOS = ("demo", "forest:0-2")


def _names(text: str) -> tuple[str, ...]:
    """Argparse type: a comma-separated list of non-empty names."""
    items = tuple(item.strip() for item in text.split(","))
    if any(not item for item in items):
        raise argparse.ArgumentTypeError(f"{text!r}: expected a comma-separated list of names")
    return items


def _value(text: str) -> Any:
    """A policy argument: JSON when it parses (numbers, true, lists), else the text."""
    try:
        return json.loads(text)
    except ValueError:
        return text


def disturbance_section(args: argparse.Namespace) -> dict[str, Any]:
    """The disturbance flags as a partial scene-file section (only the parts given)."""
    section: dict[str, Any] = {}
    wind = {
        key: value
        for key, value in (
            ("mean", None if args.wind is None else list(args.wind)),
            ("gust", args.gust),
            ("correlation_time", args.gust_time),
        )
        if value is not None
    }
    noise = {
        key: value
        for key, value in (
            ("position", args.noise_pos),
            ("velocity", args.noise_vel),
            ("attitude", args.noise_att),
            ("rate", args.noise_rate),
        )
        if value is not None
    }
    if wind:
        section["wind"] = wind
    if noise:
        section["noise"] = noise
    if args.motor_fault:
        section["motor_faults"] = [
            {"motor": f.motor, "thrust_scale": f.thrust_scale} for f in args.motor_fault
        ]
    if args.payload is not None:
        section["payload"] = args.payload
    return section


def build_config(args: argparse.Namespace) -> Any:
    """The :class:`~apfsa_mj.envs.evaluate.EvaluationConfig` the arguments describe.

    Raises:
        ConfigError: For a bad argument (one line, exit 2); also when Gymnasium is missing.
    """
    try:
        from apfsa_mj.envs.evaluate import EvaluationConfig
    except ModuleNotFoundError as err:
        if err.name and err.name.split(".")[0] == "gymnasium":
            raise ConfigError(
                "evaluate-policy needs Gymnasium: pip install 'apfsa-mj[gym]'"
            ) from None
        raise
    env_kwargs: dict[str, Any] = {}
    env_set = parse_assignments(args.env_set, "--env-set")
    if env_set:
        env_kwargs["config"] = env_set
    flight = parse_assignments(args.flight_set, "--flight-set")
    if flight:
        env_kwargs["flight"] = flight
    section = disturbance_section(args)
    if section:
        env_kwargs["disturbances"] = section
    policy_kwargs = {k: _value(v) for k, v in parse_assignments(args.set).items()}
    return EvaluationConfig(
        policy=args.policy,
        scenarios=args.scenarios,
        episodes=args.episodes,
        policy_kwargs=policy_kwargs,
        env_kwargs=env_kwargs,
        label=args.label or "",
    )


def _run(args: argparse.Namespace) -> int:
    config = build_config(args)
    out = output_dir(args.out) if args.out else None
    if args.record:
        record = output_dir(args.record, "--record")
        config = dataclasses.replace(
            config, env_kwargs={**config.env_kwargs, "record_dir": str(record)}
        )
    from apfsa_mj.envs.evaluate import (
        EpisodeProgress,
        evaluate_policy,
        folder_rows,
        prepare_evaluation,
    )

    prepared = prepare_evaluation(config)  # every scenario, setting and the policy checked
    reusable = 0
    if out is not None:
        try:
            # Fail here, before the header line and any episode, where the folder cannot be
            # made (procfs, sysfs); after every check, so a refused run makes none.
            try:
                out.mkdir(parents=True, exist_ok=True)
            except OSError as err:
                raise OutputError(f"--out {out}: cannot write there ({os_reason(err)})") from None
            reusable = len(folder_rows(prepared, out)[0])  # refuses a foreign runs.csv
        except BaseException:
            prepared.close()
            raise

    line = ProgressLine()
    stop = StopSignals("stopping after this step and writing the finished episodes")

    def progress(p: EpisodeProgress) -> None:
        last = p.last
        verdict = "reached" if last["success"] == "1" else (last["reason"] or "?")
        again = f" ({p.reused} reused)" if p.reused else ""
        line.show(
            f"[evaluate] {p.done}/{p.total} episodes{again}, {p.elapsed_s:.0f} s | "
            f"{last['scenario']} #{last['seed']}: {verdict}",
            final=p.done == p.total,
        )

    print(
        f"evaluating {config.name} ({config.policy}) on {', '.join(config.scenarios)}, "
        f"{config.episodes} episodes each" + (f" -> {out}" if out else "")
        + (f" ({reusable} finished episodes there reused)" if reusable else ""),
        file=sys.stderr,
    )
    held = contextlib.ExitStack()
    try:
        if out is not None:
            held.enter_context(locked_folder(out))
    except BaseException:
        prepared.close()
        raise
    with held, stop.installed():
        outcome = evaluate_policy(
            prepared, out=out, progress=None if args.quiet else progress, stop=lambda: stop() > 0
        )
    line.close()
    if not args.quiet:
        print("scenario | episodes | success | collision-free | length / straight | errors")
        for s in outcome.summary:
            rate = s["success_rate"]
            free = s["collision_free_rate"]
            ratio = s["length_over_straight_mean"]
            print(
                f"{s['scenario']} | {s['runs']} | {100 * rate:.0f}% | "
                f"{'-' if free is None else f'{100 * free:.0f}%'} | "
                f"{'-' if ratio is None else f'{ratio:.3f}'} | {s['errors']}"
            )
    if out is not None:
        print(f"files: {out}/ ({', '.join(p.name for p in outcome.files)})")
    if outcome.interrupted or stop():
        print(
            f"apfsa-mj: stopped; {len(outcome.rows)} finished episodes kept"
            + (f" in {out}; run the same command again to resume" if out else ""),
            file=sys.stderr,
        )
        return stop.exit_status if stop() else 130
    return 1 if outcome.errors else 0


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``evaluate-policy`` command."""
    parser = sub.add_parser(
        "evaluate-policy",
        help="fly a policy through scenarios in the Gymnasium environment and summarise it "
        "as the bench does",
        description="Fly EPISODES episodes (seeds 0..EPISODES-1) of a policy on each scenario "
        "in apfsa_mj/ForestNav-v0 and write runs.csv, summary.csv and summary.md with the "
        "bench's statistics. POLICY is MODULE:CALLABLE; CALLABLE(env, **--set) returns the "
        "policy, called as policy(obs, info). Exit status: 0, 1 when some episodes raised "
        "an exception, 2 for bad arguments (nothing written), 130 / 143 when stopped.",
    )
    parser.add_argument("policy", metavar="POLICY",
                        help="MODULE:CALLABLE, e.g. apfsa_mj.envs:GuidancePolicy")
    parser.add_argument("--scenarios", type=_names, default=_DEFAULT_SCENARIOS, metavar="LIST",
                        help="comma-separated built-in names, scene files, family:SEED, "
                        "family:A-B ranges, or a family name (each episode draws "
                        f"family:SEED) (default: {','.join(_DEFAULT_SCENARIOS)})")
    parser.add_argument("--episodes", type=positive_int, default=10,
                        help="episodes per scenario, seeds 0..N-1 (default 10)")
    parser.add_argument("--set", action="append", default=[], metavar="NAME=VALUE",
                        help="keyword argument of the policy factory, JSON or text "
                        "(repeatable), e.g. planner=apfsa-plus")
    parser.add_argument("--env-set", action="append", default=[], metavar="NAME=VALUE",
                        help="environment setting by dotted path (repeatable), e.g. "
                        "action=motors, observe.lidar.azimuths=32, reward.collision=50")
    parser.add_argument("--flight-set", action="append", default=[], metavar="NAME=VALUE",
                        help="flight setting by dotted path (repeatable), as for fly")
    parser.add_argument("--label", help="the policy's name in the tables (default: CALLABLE)")
    parser.add_argument("--out", help="folder for runs.csv, summary.csv, summary.md; a "
                        "re-run with the same folder reuses its finished episodes "
                        "(default: print the summary only)")
    parser.add_argument("--record", metavar="DIR",
                        help="also write every episode's run folder (metrics.json, "
                        "trajectory.csv, run.rrd) under DIR")
    parser.add_argument("--quiet", action="store_true", help="no progress line and no table")
    add_disturbance_arguments(parser)
    parser.set_defaults(handler=_run)
