"""``apfsa-mj plan``: plan a path in a scene with any registered planner and write it as JSON.

The output file is :meth:`~apfsa_mj.planners.base.PlanResult.to_json_dict` (``planner``,
``success`` (the one rule: safe at the path's own ``times``, moving spheres included),
``reason``, ``waypoints``, ``times``, ``length_m``, ``planning_time_s``,
``energy``, ``sa_escapes``, ``seed``) plus ``scene`` (the scene's name), ``params`` (the
parameters the planner ran with) and ``extra`` (planner-specific figures). An honest
failure (e.g. classic APF stuck in a local minimum) is a result, written with exit status
0; bad input exits 2 with one line on stderr and writes nothing.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
from typing import Any

import numpy as np

from apfsa_mj.commands.common import non_negative_int, output_file
from apfsa_mj.config import parse_assignments
from apfsa_mj.exceptions import ConfigError
from apfsa_mj.io import atomic_write_text
from apfsa_mj.planners import make_planner, planner_names
from apfsa_mj.run.spec import resolve_checked_scene


def _jsonable(value: Any) -> Any:
    """``value`` with numpy scalars and arrays turned into JSON types (non-finite -> None)."""
    if isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return _jsonable(value.tolist())
    if isinstance(value, np.generic):
        return _jsonable(value.item())
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, (bool, int, float, str)) or value is None:
        return value
    return str(value)


def _plan(args: argparse.Namespace) -> int:
    out = output_file(args.out, inputs=[args.scene]) if args.out is not None else None
    overrides = parse_assignments(args.set)
    scene = resolve_checked_scene(args.scene)
    try:
        planner = make_planner(args.planner, scene, overrides)
    except ImportError as err:  # an optional backend (e.g. OMPL) is missing
        raise ConfigError(f"planner {args.planner!r} is unavailable: {err}") from None
    result = planner.plan(seed=args.seed)
    params = planner.params
    document = result.to_json_dict()
    document["scene"] = scene.name
    if dataclasses.is_dataclass(params) and not isinstance(params, type):
        document["params"] = dataclasses.asdict(params)
    document["extra"] = result.extra
    if out is not None:
        atomic_write_text(out, json.dumps(_jsonable(document), indent=1) + "\n")
    verdict = "reached goal" if result.success else f"FAILED ({result.reason})"
    tuning = result.extra.get("velocity_tuning")
    if result.success and isinstance(tuning, dict) and tuning.get("retimed"):
        verdict += (
            f" (timed around the moving spheres: {tuning['delay_s']:.1f} s late, "
            f"{tuning['hover_s']:.1f} s hovering)"
        )
    ratio = result.length_m / scene.straight_line_length if scene.straight_line_length else 0.0
    print(
        f"{args.planner} on {scene.name} (seed {args.seed}): {verdict}, "
        f"{result.length_m:.1f} m ({ratio:.3f} x straight line), "
        f"{len(result.waypoints)} waypoints, {result.planning_time_s * 1e3:.1f} ms, "
        f"{result.sa_escapes} SA escapes, energy {result.energy_j / 1e3:.1f} kJ"
        + (f" -> {out}" if out is not None else "")
    )
    return 0


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``plan`` command."""
    parser = sub.add_parser(
        "plan",
        help="plan a path with a planner and write it as JSON",
        description="Plan from the scene's start to its goal and write the PlanResult JSON.",
    )
    parser.add_argument("scene", metavar="SCENE", help="scene file (.json) or built-in name")
    parser.add_argument(
        "--planner", default="apfsa", choices=planner_names(), help="planner (default apfsa)"
    )
    parser.add_argument("--seed", type=non_negative_int, default=0, help="seed (default 0)")
    parser.add_argument("--out", metavar="PATH.json", help="JSON file to write")
    parser.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="NAME=VALUE",
        help="planner parameter override (repeatable), e.g. --set eta=2",
    )
    parser.set_defaults(handler=_plan)
