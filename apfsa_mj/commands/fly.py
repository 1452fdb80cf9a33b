"""``apfsa-mj fly``: fly a planner through a scene in MuJoCo and write the evidence.

Every argument is checked, the scene built and the run folder claimed (checked, locked
and probed with a staging folder beside it, :func:`~apfsa_mj.outputs.run_folder.
claim_run_folder`) before the flight starts, so a bad argument prints one line, exits
with status 2 and leaves nothing behind. A second run on the same ``--out`` while the
first goes on gets one line and exit 2; a rerun replaces the folder whole. SIGINT
(Ctrl-C) or SIGTERM ends the flight as ``interrupted`` and writes the files of what ran
(a second signal cuts the video short); the exit status is then 130 or 143. When the
files cannot be written (a full disk) the summary is still printed, the earlier folder
is left as it was, and one line says why (exit 2).
"""

from __future__ import annotations

import argparse
import re
import sys
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any

from apfsa_mj.commands.common import (
    ProgressLine,
    StopSignals,
    non_negative_int,
    output_dir,
    positive_float,
    positive_int,
)
from apfsa_mj.commands.disturbance_args import (
    add_disturbance_arguments,
    disturbances_from_args,
    non_negative_float,
)
from apfsa_mj.config import apply_overrides, parse_assignments
from apfsa_mj.exceptions import ConfigError
from apfsa_mj.planners import planner_names

if TYPE_CHECKING:
    from apfsa_mj.flight.result import Progress
    from apfsa_mj.run.spec import RunSpec

DEFAULT_SCENARIO = "demo"
RECORDINGS = Path("recordings")


def _slug(text: str, limit: int = 60) -> str:
    """A file-name form of ``text``, at most ``limit`` characters (a hash keeps it distinct)."""
    from apfsa_mj.io import short_name

    return short_name(re.sub(r"[^A-Za-z0-9._-]+", "-", text).strip("-.") or "scene", limit)


def _new_folder(base: Path) -> Path:
    """``base``, or ``base-2``, ``base-3``, ... when it exists (the default run folder)."""
    path, n = base, 1
    while path.exists() or path.is_symlink():
        n += 1
        path = base.with_name(f"{base.name}-{n}")
    return path


def _inputs(args: argparse.Namespace) -> list[str]:
    """The files the run reads (a scene file), which its run folder must not hold."""
    from apfsa_mj.scenarios import is_builtin_name

    text = args.scene or args.scenario
    return [text] if text and not is_builtin_name(text) else []


def _flight_overrides(args: argparse.Namespace) -> dict[str, object]:
    """The flight settings given on the command line: the flags, then ``--flight-set``."""
    overrides: dict[str, object] = {}
    if args.mode is not None:
        overrides["mode"] = args.mode
    for name in ("control_rate_hz", "guidance_rate_hz", "time_limit_s", "timestep"):
        value = getattr(args, name)
        if value is not None:
            overrides[name] = value
    if args.safety_margin is not None:
        overrides["safety_margin_m"] = args.safety_margin
    overrides.update(parse_assignments(args.flight_set, "--flight-set"))
    return overrides


def build_spec(args: argparse.Namespace) -> RunSpec:
    """The run the arguments describe, every setting checked; creates nothing.

    Raises:
        ConfigError: For a bad argument, scene or setting (one line, exit 2).
    """
    from apfsa_mj.outputs.run_folder import check_run_folder
    from apfsa_mj.run.options import OutputOptions
    from apfsa_mj.run.spec import RunSpec, resolve_checked_scene
    from apfsa_mj.sim.rendering import VideoConfig

    if args.scene is not None and args.scenario is not None:
        raise ConfigError("give a scene file or --scenario NAME, not both")
    scene = resolve_checked_scene(args.scene or args.scenario or DEFAULT_SCENARIO)
    video_config = apply_overrides(
        VideoConfig(), {"layout": args.video_layout, "fps": args.video_fps}, "video"
    )
    stamp = time.strftime("%Y%m%d-%H%M%S")
    out = output_dir(args.out) if args.out else _new_folder(
        RECORDINGS / f"{stamp}_{_slug(scene.name)}_{args.planner}_s{args.seed}"
    )
    if args.out is None:
        output_dir(str(RECORDINGS))
    check_run_folder(out, inputs=_inputs(args))
    return RunSpec.build(
        scene,
        args.planner,
        seed=args.seed,
        planner_overrides=parse_assignments(args.set),
        flight_overrides=_flight_overrides(args),
        disturbances=disturbances_from_args(
            scene.disturbances,
            args,
            altitude=max(0.5 * (scene.start[2] + scene.goal[2]), 3.048),  # >= 10 ft
            airspeed=0.5 * (scene.speed.min + scene.speed.max),
        ),
        outputs=OutputOptions(out, video=not args.no_video, video_config=video_config),
    )


def _run(args: argparse.Namespace) -> int:
    from apfsa_mj.outputs.run_folder import claim_run_folder
    from apfsa_mj.run.fly import RunFilesError, fly
    from apfsa_mj.run.options import RunHooks

    spec = build_spec(args)
    assert spec.outputs is not None
    out = Path(spec.outputs.out_dir)
    config, scene = spec.flight, spec.scene
    line = ProgressLine()
    stop = StopSignals("finishing and saving what ran (again to cut the video short)")

    def flight_progress(p: Progress) -> None:
        line.show(
            f"[fly] t = {p.sim_time:6.1f} s of at most {p.time_limit:.0f} s, "
            f"{p.distance_to_goal:6.1f} m to goal, {p.speed:4.1f} m/s"
        )

    def video_progress(done: int, total: int) -> None:
        line.show(f"[video] frame {done} / {total}", final=done in (1, total))

    # Everything is checked and the folder is ours: the only thing left is to fly.
    with claim_run_folder(out, inputs=_inputs(args)) as folder:
        disturbed = scene.disturbances.describe()
        print(f"flying {scene.name} with {spec.planner} ({config.mode} mode, "
              f"seed {spec.seed}, safety margin {config.safety_margin_m:g} m, disturbances: "
              f"{disturbed}) -> {out}", file=sys.stderr)
        with stop.installed():
            try:
                result = fly(
                    spec,
                    hooks=RunHooks(
                        progress=flight_progress, stop_requests=stop,
                        video_progress=video_progress,
                    ),
                    run_folder=folder,
                )
            except RunFilesError as err:
                line.close()
                _summary(err.result.metrics)
                raise
    line.close()
    m = result.metrics
    _summary(m)
    print(f"files: {out}/ ({', '.join(sorted(m['files'].values()))})")
    if stop():
        return stop.exit_status
    return 0


def _summary(m: dict[str, Any]) -> None:
    """The one-line result of a flight, on stdout."""
    clearance = ", ".join(
        f"{k} {v:.2f} m" for k, v in m["min_clearance_m"].items() if v is not None
    )
    print(
        f"{'REACHED' if m['reached'] else 'NOT REACHED'}: {m['end_reason']}; flown "
        f"{m['flown_length_m']:.1f} m (planned {m['planned_length_m']:.1f} m) in "
        f"{m['flight_time_s']:.1f} s; contacts {m['contacts']['total_events']}, no-fly "
        f"violations {m['no_fly_violations']['total_events']}; min clearance {clearance or '-'}"
    )


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``fly`` command."""
    parser = sub.add_parser(
        "fly",
        help="fly a planner through a scene in MuJoCo (the default command)",
        description="Fly the quadrotor through a scene under a planner's guidance and write "
        "metrics.json, trajectory.csv, run.rrd and video.mp4.",
    )
    parser.add_argument("scene", nargs="?", help="scene file or built-in name (default demo)")
    parser.add_argument("--scenario", help="built-in scene name (alternative to SCENE)")
    parser.add_argument("--planner", default="apfsa", choices=planner_names(),
                        help="planner (default apfsa)")
    parser.add_argument("--mode", choices=("guide", "track"), default=None,
                        help="guide: online APF/APF-SA from the measured state (default for "
                        "reactive planners); track: fly the planned path (default otherwise; "
                        "a scene file's flight.mode comes before these defaults)")
    parser.add_argument("--seed", type=non_negative_int, default=0, help="seed (default 0)")
    parser.add_argument("--out", help="run folder (default recordings/<run-id>)")
    parser.add_argument("--no-video", action="store_true", help="skip video.mp4")
    parser.add_argument("--video-layout", default="side-by-side",
                        choices=("side-by-side", "chase", "overview"))
    parser.add_argument("--video-fps", type=positive_int, default=25,
                        help="video frames per second of simulated time (default 25)")
    parser.add_argument("--set", action="append", default=[], metavar="NAME=VALUE",
                        help="planner parameter override (repeatable)")
    parser.add_argument("--flight-set", action="append", default=[], metavar="NAME=VALUE",
                        help="flight setting override by dotted path (repeatable), e.g. "
                        "goal_tolerance_m=0.5, guidance.position_filter_gain=0.4, "
                        "gains.kp_xy=5")
    parser.add_argument("--control-rate-hz", type=positive_float, default=None)
    parser.add_argument("--guidance-rate-hz", type=positive_float, default=None)
    parser.add_argument("--time-limit-s", type=positive_float, default=None)
    parser.add_argument("--timestep", type=positive_float, default=None,
                        help="physics timestep [s] (default 0.005)")
    parser.add_argument("--safety-margin", type=non_negative_float, default=None, metavar="M",
                        help="clearance [m] planning and guidance keep beyond the UAV's "
                        "radius (default: the scene's flight.safety_margin_m, else 0.3)")
    add_disturbance_arguments(parser)
    parser.set_defaults(handler=_run)
