"""Figures of the planner comparison (matplotlib, Agg canvas, PNG).

* :func:`path_map_figure`: the paper's path comparison map, every planner's path over
  the scene, top view and 3D.
* :func:`performance_figure`: the paper's performance comparison, best / mean / worst
  path length and planning time per planner, as bar charts.
* :func:`length_time_figure`: length (mean ratio to the best path, with its interval)
  against median planning time, one panel per scenario: anytime planners as a line
  over their budgets, every other planner as a point at its own time.
* :func:`write_scenario_figures`: the three, for one scenario of a bench, as PNG files.

Figures take plain data: a scene, paths (:class:`MapPath`, or path files read by
:func:`load_map_path`) and summary rows (dicts); the bench
(:mod:`apfsa_mj.experiments`) calls them.

Figures are built on :class:`matplotlib.figure.Figure` with an Agg canvas, never through
``pyplot``, so no global backend or figure registry is touched. Files are written
atomically (temporary file and rename).
"""

from __future__ import annotations

import io
import json
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.collections import LineCollection
from matplotlib.figure import Figure
from matplotlib.patches import Circle, Rectangle

from apfsa_mj.io import atomic_write_bytes
from apfsa_mj.scene import Scene

__all__ = [
    "FigureStyle",
    "MapPath",
    "length_time_figure",
    "load_map_path",
    "path_map_figure",
    "performance_figure",
    "save_figure",
    "save_png",
    "write_scenario_figures",
]


@dataclass(frozen=True)
class FigureStyle:
    """Look of the figures.

    Attributes:
        dpi: Resolution of the PNG files [dots per inch].
        map_size: Size of a path map ``(width, height)`` [inch].
        performance_size: Size of a performance figure ``(width, height)`` [inch].
        colormap: Matplotlib colormap the planner colours are drawn from.
        z_exaggeration: Vertical exaggeration of the 3D view [-] (the paper's scenes
            are flat: 200 x 200 x 20 m).
        length_time_top: Top of the length axis of the length-against-time figure
            [-] (ratio to the best path); longer means are written at the top instead.

    """

    dpi: int = 120
    map_size: tuple[float, float] = (14.0, 6.5)
    performance_size: tuple[float, float] = (12.0, 4.8)
    colormap: str = "tab10"
    z_exaggeration: float = 3.0
    length_time_top: float = 1.10


@dataclass(frozen=True)
class MapPath:
    """One planner's path on a map.

    Attributes:
        planner: Planner name (the line's label).
        waypoints: Path, shape (N, 3) [m].
        success: Whether the run succeeded (failed paths are drawn dashed).
        seed: Seed of the run.

    """

    planner: str
    waypoints: np.ndarray
    success: bool
    seed: int = 0


def planner_colors(planners: Sequence[str], style: FigureStyle) -> dict[str, Any]:
    """Return a fixed colour per planner, in the bench's planner order."""
    from matplotlib import colormaps

    cmap = colormaps[style.colormap]
    return {p: cmap(i % cmap.N) for i, p in enumerate(planners)}


def _sphere_mesh(center: Sequence[float], radius: float, n: int = 12) -> tuple[np.ndarray, ...]:
    u, v = np.meshgrid(np.linspace(0, 2 * np.pi, n), np.linspace(0, np.pi, n // 2 + 1))
    return (
        center[0] + radius * np.cos(u) * np.sin(v),
        center[1] + radius * np.sin(u) * np.sin(v),
        center[2] + radius * np.cos(v),
    )


def path_map_figure(
    scene: Scene,
    paths: Sequence[MapPath],
    title: str = "",
    style: FigureStyle | None = None,
    planners: Sequence[str] | None = None,
) -> Figure:
    """Draw the path comparison map: top view (left) and 3D view (right).

    Trees, no-fly spheres and moving spheres (at ``t = 0``, with their range of motion)
    are drawn as patches and collections; each path is exactly one line per axes,
    labelled with its planner's name (``" (failed)"`` appended for a failed run).

    Args:
        scene: The scene.
        paths: One path per planner.
        title: Figure title.
        style: Look (defaults when None).
        planners: Planner order for the colours (that of ``paths`` when None).

    Returns:
        The figure; ``fig.axes[0]`` is the top view, ``fig.axes[1]`` the 3D view.

    """
    st = style or FigureStyle()
    colors = planner_colors(planners or [p.planner for p in paths], st)
    fig = Figure(figsize=st.map_size, dpi=st.dpi)
    FigureCanvasAgg(fig)
    top = fig.add_subplot(1, 2, 1)
    ax3 = fig.add_subplot(1, 2, 2, projection="3d")
    lo, hi = scene.bounds

    top.add_patch(
        Rectangle(lo[:2], hi[0] - lo[0], hi[1] - lo[1], fill=False, edgecolor="0.5", lw=0.8)
    )
    for c in scene.cylinders:
        top.add_patch(Circle(c.center, c.radius, facecolor="#3b7a2a", edgecolor="none"))
    for s in scene.spheres:
        top.add_patch(
            Circle(s.center[:2], s.radius, facecolor="#d62728", alpha=0.25, edgecolor="#d62728")
        )
    if scene.moving_spheres:
        ranges = []
        for m, c0 in zip(scene.moving_spheres, scene.mover_centers(0.0), strict=True):
            top.add_patch(
                Circle(c0[:2], m.radius, facecolor="#ff7f0e", alpha=0.3, edgecolor="#ff7f0e")
            )
            ranges.append([end[:2] for end in m.swept_segment()])
        top.add_collection(LineCollection(ranges, colors="#ff7f0e", linestyles="dotted"))
    for p in paths:
        w = np.asarray(p.waypoints, dtype=float).reshape(-1, 3)
        label = p.planner if p.success else f"{p.planner} (failed)"
        top.plot(
            w[:, 0],
            w[:, 1],
            color=colors.get(p.planner),
            lw=1.6,
            ls="-" if p.success else "--",
            label=label,
        )
        ax3.plot(
            w[:, 0],
            w[:, 1],
            w[:, 2],
            color=colors.get(p.planner),
            lw=1.6,
            ls="-" if p.success else "--",
            label=label,
        )
    for ax_pts in (top,):
        ax_pts.scatter(
            [scene.start[0]], [scene.start[1]], marker="o", s=60, c="k", zorder=5, label="start"
        )
        ax_pts.scatter(
            [scene.goal[0]],
            [scene.goal[1]],
            marker="*",
            s=140,
            c="gold",
            edgecolors="k",
            zorder=5,
            label="goal",
        )
    top.set_xlim(lo[0], hi[0])
    top.set_ylim(lo[1], hi[1])
    top.set_aspect("equal")
    top.set_xlabel("x [m]")
    top.set_ylabel("y [m]")
    top.set_title("top view")
    top.legend(loc="best", fontsize=8)

    from mpl_toolkits.mplot3d.art3d import Line3DCollection

    trunks = [
        [(c.center[0], c.center[1], c.base), (c.center[0], c.center[1], c.top)]
        for c in scene.cylinders
    ]
    if trunks:
        ax3.add_collection3d(Line3DCollection(trunks, colors="#3b7a2a", linewidths=1.2))
    for s in scene.spheres:
        ax3.plot_wireframe(*_sphere_mesh(s.center, s.radius), color="#d62728", lw=0.3)
    for m, c0 in zip(scene.moving_spheres, scene.mover_centers(0.0), strict=True):
        ax3.plot_wireframe(*_sphere_mesh(c0, m.radius), color="#ff7f0e", lw=0.3)
    ax3.scatter([scene.start[0]], [scene.start[1]], [scene.start[2]], marker="o", s=40, c="k")
    ax3.scatter(
        [scene.goal[0]],
        [scene.goal[1]],
        [scene.goal[2]],
        marker="*",
        s=90,
        c="gold",
        edgecolors="k",
    )
    ax3.set_xlim(lo[0], hi[0])
    ax3.set_ylim(lo[1], hi[1])
    ax3.set_zlim(lo[2], hi[2])
    span = hi[0] - lo[0]
    ax3.set_box_aspect((1.0, (hi[1] - lo[1]) / span, st.z_exaggeration * (hi[2] - lo[2]) / span))
    ax3.set_xlabel("x [m]")
    ax3.set_ylabel("y [m]")
    ax3.set_zlabel("z [m]")
    ax3.set_title(f"3D view (height x{st.z_exaggeration:g})")
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    return fig


def performance_figure(
    summary: Sequence[Mapping[str, Any]],
    title: str = "",
    style: FigureStyle | None = None,
) -> Figure:
    """Draw the performance comparison of one scenario: path length and planning time.

    Args:
        summary: That scenario's summary rows, one per planner, with the keys
            ``planner``, ``success_rate``, ``length_best_m``, ``length_mean_m``,
            ``length_worst_m``, ``time_median_s`` and ``time_p95_s`` (None where a
            statistic has no data), as the bench's ``summary.csv`` has them.
        title: Figure title.
        style: Look (defaults when None).

    Returns:
        The figure; ``fig.axes[0]`` holds best / mean / worst length per planner (no bar
        where a planner never succeeded), ``fig.axes[1]`` the median planning time with
        a whisker to the 95th percentile (log scale).

    """
    st = style or FigureStyle()
    planners = [s.get("label") or s["planner"] for s in summary]
    colors = planner_colors(planners, st)
    fig = Figure(figsize=st.performance_size, dpi=st.dpi)
    FigureCanvasAgg(fig)
    ax_len = fig.add_subplot(1, 2, 1)
    ax_time = fig.add_subplot(1, 2, 2)
    x = np.arange(len(planners))
    width = 0.26
    keys = (
        ("length_best_m", "best", 0.45),
        ("length_mean_m", "mean", 0.75),
        ("length_worst_m", "worst", 1.0),
    )
    for k, (key, label, alpha) in enumerate(keys):
        values = [np.nan if s[key] is None else float(s[key]) for s in summary]
        ax_len.bar(
            x + (k - 1) * width,
            values,
            width,
            label=label,
            alpha=alpha,
            color=[colors[p] for p in planners],
            edgecolor="k",
            linewidth=0.5,
        )
    found = [float(s["length_best_m"]) for s in summary if s["length_best_m"] is not None]
    worst = [float(s["length_worst_m"]) for s in summary if s["length_worst_m"] is not None]
    if found:  # lengths differ by percent: start the axis near the shortest path
        ax_len.set_ylim(0.9 * min(found), 1.05 * max(worst))
    bottom = ax_len.get_ylim()[0]
    for i, s in enumerate(summary):
        top = s["length_worst_m"]
        ax_len.annotate(
            f"{100.0 * float(s['success_rate']):.0f}%",
            (float(i), float(top) if top is not None else bottom),
            textcoords="offset points",
            xytext=(0, 3),
            ha="center",
            fontsize=8,
        )
    ax_len.set_xticks(x, planners, rotation=15)
    ax_len.set_ylabel("path length [m] (bars: best / mean / worst; text: success)")
    ax_len.set_title("path length")
    handles = [
        Rectangle((0, 0), 1, 1, facecolor="0.4", alpha=alpha, edgecolor="k") for _, _, alpha in keys
    ]
    ax_len.legend(handles, [label for _, label, _ in keys], fontsize=8, loc="best")

    med = np.array(
        [np.nan if s["time_median_s"] is None else float(s["time_median_s"]) for s in summary]
    )
    p95 = np.array([np.nan if s["time_p95_s"] is None else float(s["time_p95_s"]) for s in summary])
    floor = 1e-4
    med_plot = np.maximum(med, floor)
    err = np.vstack([np.zeros_like(med_plot), np.maximum(p95 - med_plot, 0.0)])
    ax_time.bar(
        x,
        med_plot,
        0.6,
        color=[colors[p] for p in planners],
        edgecolor="k",
        linewidth=0.5,
        yerr=err,
        capsize=4,
    )
    ax_time.set_yscale("log")
    ax_time.set_xticks(x, planners, rotation=15)
    ax_time.set_ylabel("planning time [s] (median, whisker to p95)")
    ax_time.set_title("planning time")
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    return fig


def length_time_figure(
    panels: Mapping[str, Sequence[Mapping[str, Any]]],
    planners: Sequence[str],
    style: FigureStyle | None = None,
) -> Figure:
    """Length against planning time: one panel per scenario.

    Args:
        panels: Per scenario title, its points: dicts with ``planner``, ``label``,
            ``budget_s`` (None outside a budget sweep), ``time_s`` (median planning
            time [s]), ``ratio`` (mean length over the best path found) and
            ``ratio_low``, ``ratio_high`` (its interval), as
            :func:`apfsa_mj.experiments.summary.length_time_points` gives them.
        planners: Planner order for the colours and the legend.
        style: Look (defaults when None).

    Returns:
        The figure; one axes per panel, time on a log scale. A planner with several
        budgets is a line through its points in budget order; APF-SA and APF-SA+ are
        stars.
    """
    st = style or FigureStyle()
    colors = planner_colors(planners, st)
    n = max(1, len(panels))
    cols = min(n, 4)
    rows = (n + cols - 1) // cols
    fig = Figure(figsize=(4.2 * cols, 3.6 * rows + 0.6), dpi=st.dpi)
    FigureCanvasAgg(fig)
    for k, (title, points) in enumerate(panels.items()):
        ax = fig.add_subplot(rows, cols, k + 1)
        for planner in planners:
            mine = [p for p in points if p["planner"] == planner]
            if not mine:
                continue
            mine.sort(key=lambda p: (p["budget_s"] is None, p["budget_s"] or 0.0))
            t = np.array([max(float(p["time_s"]), 1e-4) for p in mine])
            r = np.array([float(p["ratio"]) for p in mine])
            err = np.array(
                [
                    [float(p["ratio"]) - float(p["ratio_low"]) for p in mine],
                    [float(p["ratio_high"]) - float(p["ratio"]) for p in mine],
                ]
            )
            marker = "*" if planner in ("apfsa", "apfsa-plus") else "o"
            ax.errorbar(
                t,
                r,
                yerr=np.maximum(err, 0.0),
                color=colors[planner],
                marker=marker,
                markersize=10 if marker == "*" else 5,
                ls="-" if len(mine) > 1 else "none",
                lw=1.2,
                capsize=3,
                label=planner,
            )
        ratios = [float(p["ratio"]) for p in points]
        if ratios and max(ratios) > st.length_time_top:  # keep the near-optimal ones legible
            ax.set_ylim(min(0.998, min(ratios) - 0.002), st.length_time_top)
            above = [p for p in points if float(p["ratio"]) > st.length_time_top]
            for k, p in enumerate(above):
                x = max(float(p["time_s"]), 1e-4)
                ax.plot([x], [st.length_time_top], marker="^", color=colors[p["planner"]],
                        clip_on=False, ls="none")  # fmt: skip
                ax.annotate(
                    f"{float(p['ratio']):.2f}",
                    (x, st.length_time_top),
                    textcoords="offset points",
                    xytext=(4, -10 - 9 * k),
                    fontsize=7,
                    color=colors[p["planner"]],
                )
        ax.set_xscale("log")
        ax.set_xlabel("median planning time [s]")
        ax.set_ylabel("mean length / best path found")
        ax.set_title(title, fontsize=10)
        ax.grid(True, which="both", alpha=0.3)
    handles, names = [], []
    for ax in fig.axes:
        for h, name in zip(*ax.get_legend_handles_labels(), strict=True):
            if name not in names:
                handles.append(h)
                names.append(name)
    if handles:
        fig.legend(handles, names, loc="lower center", ncol=min(len(names), 6), fontsize=8)
    fig.suptitle("path length against planning time (95% intervals)")
    fig.tight_layout(rect=(0.0, 0.08 if handles else 0.0, 1.0, 0.96))
    return fig


def save_figure(fig: Figure, path: str | os.PathLike[str]) -> Path:
    """Render ``fig`` to a PNG or SVG file (by the suffix) atomically; return the path."""
    target = Path(path)
    kind = "svg" if target.suffix.lower() == ".svg" else "png"
    buf = io.BytesIO()
    if kind == "svg":
        import matplotlib

        with matplotlib.rc_context({"svg.hashsalt": "apfsa-mj", "svg.fonttype": "none"}):
            fig.savefig(buf, format="svg", metadata={"Date": None})
    else:
        fig.savefig(buf, format="png", dpi=fig.dpi)
    atomic_write_bytes(target, buf.getvalue())  # OutputError on a full disk, ...
    return target


def save_png(fig: Figure, path: str | os.PathLike[str]) -> Path:
    """Render ``fig`` to a PNG file atomically; return the path."""
    return save_figure(fig, path)


def load_map_path(path: Path, planner: str) -> MapPath | None:
    """Read a path file (the ``plan`` command's JSON format) as ``planner``'s map path.

    A run is drawn as failed unless the file says ``success`` (and, when present,
    ``path_verified``).

    Returns:
        The path, or None when the file cannot be read or holds no waypoints.

    """
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    waypoints = np.asarray(data.get("waypoints", []), dtype=float).reshape(-1, 3)
    if len(waypoints) == 0:
        return None
    success = bool(data.get("success")) and bool(data.get("path_verified", True))
    return MapPath(planner, waypoints, success, int(data.get("seed", 0)))


def write_scenario_figures(
    folder: Path,
    slug: str,
    scenario: str,
    scene: Scene,
    paths: Sequence[MapPath],
    summary: Sequence[Mapping[str, Any]],
    planners: Sequence[str],
    seed: int,
    style: FigureStyle | None = None,
) -> list[Path]:
    """Write ``map__<slug>.png`` and, given summary rows, the performance figures.

    These are ``performance__<slug>.png`` and ``length_time__<slug>.png``.

    Args:
        folder: Existing folder to write into.
        slug: File-name form of the scenario.
        scenario: Scenario label (in the titles).
        scene: The scene.
        paths: The representative path of each planner.
        summary: The scenario's summary rows (see :func:`performance_figure`); empty
            writes no performance figure.
        planners: Planner order for the colours.
        seed: Seed of the representative runs (in the map's title).
        style: Look (defaults when None).

    Returns:
        The files written.

    """
    written = [
        save_png(
            path_map_figure(
                scene,
                paths,
                title=f"{scenario}: paths (seed {seed})",
                style=style,
                planners=planners,
            ),
            folder / f"map__{slug}.png",
        )
    ]
    if summary:
        fig = performance_figure(summary, title=f"{scenario}: performance", style=style)
        written.append(save_png(fig, folder / f"performance__{slug}.png"))
        points = [
            {
                "planner": s["planner"],
                "label": s.get("label") or s["planner"],
                "budget_s": s.get("budget_s"),
                "time_s": s["time_median_s"],
                "ratio": s.get("ratio_to_best_mean"),
                "ratio_low": s.get("ratio_to_best_mean_ci_low"),
                "ratio_high": s.get("ratio_to_best_mean_ci_high"),
            }
            for s in summary
            if s.get("ratio_to_best_mean") is not None and s["time_median_s"] is not None
        ]
        if points:
            order = list(dict.fromkeys(p["planner"] for p in points))
            fig = length_time_figure({scenario: points}, order, style)
            written.append(save_png(fig, folder / f"length_time__{slug}.png"))
    return written
