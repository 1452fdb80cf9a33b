"""``apfsa-mj scene``: validate, list, export, generate and render scenes.

``scene validate`` prints one line: the scene and how hard it is (straight-line
obstruction, obstacle density, and the narrowest passage on grid A*'s path).
"""

from __future__ import annotations

import argparse
import json

from apfsa_mj.commands.common import non_negative_int, output_file, positive_float, positive_int
from apfsa_mj.constants import CHASE_CAMERA, OVERVIEW_CAMERA
from apfsa_mj.exceptions import ConfigError
from apfsa_mj.geometry.difficulty import narrowest_passage, scene_difficulty
from apfsa_mj.io import atomic_write_text
from apfsa_mj.planners import make_planner
from apfsa_mj.run.spec import check_scene_sections
from apfsa_mj.scenarios import FAMILIES, SCENARIOS, get_scene, resolve_scene
from apfsa_mj.scenarios.forest import ForestConfig, make_forest
from apfsa_mj.scene import Scene, load_scene
from apfsa_mj.scene.limits import SceneLimits
from apfsa_mj.scene.parse import validated


def describe(scene: Scene) -> str:
    """A one-line summary of a scene."""
    lo, hi = scene.bounds
    size = " x ".join(f"{b - a:g}" for a, b in zip(lo, hi, strict=True))
    return (
        f"{scene.name}: {size} m, {len(scene.cylinders)} trees, {len(scene.spheres)} no-fly "
        f"zones, {len(scene.moving_spheres)} moving objects, start-goal "
        f"{scene.straight_line_length:.1f} m"
    )


def difficulty_line(scene: Scene) -> str:
    """How hard ``scene`` is, in a few words (:mod:`apfsa_mj.geometry.difficulty`).

    The narrowest passage is measured on grid A*'s path (the near-optimal reference);
    where A* finds none within its default settings, the line says so.
    """
    hard = scene_difficulty(scene)
    try:
        result = make_planner("astar", scene).plan()
    except ConfigError as err:  # e.g. A*'s grid would not fit this machine at its cell_m
        return f"{hard.describe()}, no narrowest passage (A* declines: {err})"
    if result.success or result.extra.get("velocity_tuning") is not None:
        route = f"narrowest passage on A*'s path {narrowest_passage(scene, result.waypoints):.1f} m"
    else:
        route = f"A* finds no path ({result.reason})"
    return f"{hard.describe()}, {route}"


def _validate(args: argparse.Namespace) -> int:
    scene = load_scene(args.file)
    check_scene_sections(scene, file=args.file)  # planner and flight settings, as runs read them
    print(f"ok  {describe(scene)}; {difficulty_line(scene)}")
    return 0


def _list(args: argparse.Namespace) -> int:
    del args
    for name, scenario in SCENARIOS.items():
        print(f"{name:<28} {scenario.summary}")
    for prefix, family in FAMILIES.items():
        print(f"{prefix + ':SEED':<28} {family.summary}")
    return 0


def _export(args: argparse.Namespace) -> int:
    out = output_file(args.out)
    scene = get_scene(args.name)
    atomic_write_text(out, json.dumps(scene.to_dict(), indent=2) + "\n")
    print(f"wrote {out}  ({describe(scene)})")
    return 0


def _generate(args: argparse.Namespace) -> int:
    out = output_file(args.out)
    lx, ly = args.size
    largest = SceneLimits().max_extent_m
    for flag, value in (("--size", lx), ("--size", ly), ("--height", args.height)):
        if value > largest:
            raise ConfigError(
                f"{flag} {value:g}: must be <= {largest:g} m (largest side of a scene)"
            )
    margin = min(10.0, 0.25 * min(lx, ly))
    config = ForestConfig(
        size=(lx, ly, args.height),
        start=(margin, margin, min(4.0, 0.5 * args.height)),
        goal=(lx - margin, ly - margin, min(6.0, 0.5 * args.height)),
        trees=args.trees,
        density_per_ha=args.density,
        tree_gap=args.gap,
        no_fly=args.no_fly,
        endpoint_clearance=min(5.0, 0.5 * margin),
    )
    name = args.name or f"forest {lx:g}x{ly:g} seed {args.seed}"
    # Through the file format's rules, so that generate never writes what validate refuses.
    scene = validated(make_forest(args.seed, config, name=name))
    atomic_write_text(out, json.dumps(scene.to_dict(), indent=1) + "\n")
    print(f"wrote {out}  ({describe(scene)})")
    return 0


def _render(args: argparse.Namespace) -> int:
    out = output_file(args.out, inputs=[args.scene])
    if out.suffix.lower() != ".png":
        raise ConfigError(f"--out {args.out}: must be a .png file")
    scene = resolve_scene(args.scene)
    # Imported here so that the other scene commands never load MuJoCo or OpenGL.
    from apfsa_mj.outputs.images import write_png
    from apfsa_mj.sim.rendering import render_still

    image = render_still(scene, args.camera, width=args.width, height=args.height)
    write_png(out, image)
    print(f"wrote {out}  ({args.width}x{args.height}, {args.camera} camera, {describe(scene)})")
    return 0


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``scene`` command and its sub-commands."""
    parser = sub.add_parser("scene", help="validate, list, export or render scenes")
    scene_sub = parser.add_subparsers(dest="scene_command", metavar="ACTION")
    parser.set_defaults(handler=lambda _args: (parser.print_help(), 2)[1])

    validate = scene_sub.add_parser("validate", help="check a scene file")
    validate.add_argument("file", help="scene JSON file")
    validate.set_defaults(handler=_validate)

    listing = scene_sub.add_parser("list", help="list the built-in scenes")
    listing.set_defaults(handler=_list)

    export = scene_sub.add_parser("export", help="write a built-in scene as JSON")
    export.add_argument("name", help="built-in name, e.g. demo or forest:3")
    export.add_argument("--out", required=True, help="JSON file to write")
    export.set_defaults(handler=_export)

    generate = scene_sub.add_parser(
        "generate",
        help="draw a seeded forest of any size and density as a scene file "
        "(start and goal at opposite corners)",
    )
    generate.add_argument(
        "--size", nargs=2, type=positive_float, metavar=("LX", "LY"), default=(2000.0, 2000.0),
        help="footprint [m] (default 2000 2000)",
    )
    generate.add_argument("--height", type=positive_float, default=20.0, help="box height [m]")
    count = generate.add_mutually_exclusive_group()
    count.add_argument("--trees", type=non_negative_int, default=120, help="number of trees")
    count.add_argument(
        "--density", type=positive_float, default=0.0, help="trees per hectare (instead of --trees)"
    )
    generate.add_argument(
        "--gap", type=positive_float, default=2.0, help="least gap between trunks [m]"
    )
    generate.add_argument("--no-fly", type=non_negative_int, default=0, help="no-fly spheres")
    generate.add_argument("--seed", type=non_negative_int, default=0)
    generate.add_argument("--name", default="", help="scene name")
    generate.add_argument("--out", required=True, help="JSON file to write")
    generate.set_defaults(handler=_generate)

    render = scene_sub.add_parser("render", help="render a still image of a scene (PNG)")
    render.add_argument("scene", metavar="NAME|FILE", help="built-in name or scene JSON file")
    render.add_argument("--out", required=True, help="PNG file to write")
    render.add_argument(
        "--camera",
        choices=(OVERVIEW_CAMERA, CHASE_CAMERA),
        default=OVERVIEW_CAMERA,
        help="overview of the whole scene, or the chase camera behind the UAV at the start",
    )
    render.add_argument("--width", type=positive_int, default=640, help="image width [px]")
    render.add_argument("--height", type=positive_int, default=480, help="image height [px]")
    render.set_defaults(handler=_render)
