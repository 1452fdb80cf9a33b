"""The bench's summary: per scenario and planner statistics, and ``summary.md``.

:func:`summarize` computes the rows of ``summary.csv``
(:data:`~apfsa_mj.experiments.table.SUMMARY_COLUMNS`) from the rows of ``runs.csv`` as
they read back from the file; :func:`summary_markdown` lays them out as one table per
scenario, followed by the definitions.
"""

from __future__ import annotations

import json
import math
import statistics
from collections.abc import Iterable, Mapping, Sequence
from typing import Any

from apfsa_mj.experiments.resume import BenchPlan, jsonable
from apfsa_mj.experiments.table import is_error

__all__ = ["quantile", "summarize", "summary_markdown"]


def quantile(values: Sequence[float], q: float) -> float:
    """Quantile ``q`` in ``[0, 1]`` by linear interpolation (numpy's default method)."""
    data = sorted(values)
    if not data:
        raise ValueError("quantile of no values")
    pos = q * (len(data) - 1)
    lo = math.floor(pos)
    hi = min(lo + 1, len(data) - 1)
    return data[lo] + (data[hi] - data[lo]) * (pos - lo)


def _succeeded(row: Mapping[str, str]) -> bool:
    return row["success"] == "1" and row["path_verified"] == "1"


def summarize(
    rows: Iterable[Mapping[str, str]], scenarios: Sequence[str], planners: Sequence[str]
) -> list[dict[str, Any]]:
    """Per (scenario, planner) statistics of ``runs.csv`` rows, in the given order.

    Definitions (every statistic over the rows of that scenario and planner):

    * ``success_rate``: runs with ``success`` and ``path_verified``, over ``runs``.
    * ``length_*``: best (shortest) / mean / worst (longest) length of successful runs.
    * ``length_over_straight_mean``: mean of ``length_m / straight_line_m`` over them.
    * ``ratio_to_best_*``: best / mean / worst of ``length_m / L*`` over them, where
      ``L*`` is the shortest successful path *any* planner of the bench found on the
      scenario.
    * ``time_median_s``, ``time_p95_s``: median and 95th percentile (linear
      interpolation) of ``planning_time_s`` over all runs without an error.
    * ``movers_clear_rate``: on a scene with moving spheres, successful runs whose path,
      flown at its own waypoint times, stays clear of them (``movers_clear``), over
      successful runs. The static baselines (RRT, RRT*, A*) do not see moving spheres;
      their times are those of flying the path at the scene's top speed.
    * ``collision_free_rate``: flown runs without a collision, over flown runs;
      ``flight_success_rate``: flown runs that reached the goal without a collision.

    Statistics without data are None.
    """
    groups: dict[tuple[str, str], list[Mapping[str, str]]] = {}
    for row in rows:
        groups.setdefault((row["scenario"], row["planner"]), []).append(row)
    best_any: dict[str, float] = {}
    for (scenario, _), group in groups.items():
        for row in group:
            if _succeeded(row):
                length = float(row["length_m"])
                best_any[scenario] = min(best_any.get(scenario, math.inf), length)
    out: list[dict[str, Any]] = []
    for scenario in scenarios:
        for planner in planners:
            group = groups.get((scenario, planner), [])
            if not group:
                continue
            ok = [r for r in group if _succeeded(r)]
            lengths = [float(r["length_m"]) for r in ok]
            over = [float(r["length_m"]) / float(r["straight_line_m"]) for r in ok]
            ratios = [x / best_any[scenario] for x in lengths] if lengths else []
            errors = [r for r in group if is_error(r)]
            times = [float(r["planning_time_s"]) for r in group if r not in errors]
            flown = [r for r in group if r["flown"] == "1"]
            timed = [r for r in ok if r["movers_clear"] != ""]
            out.append(
                {
                    "scenario": scenario,
                    "planner": planner,
                    "runs": len(group),
                    "successes": len(ok),
                    "success_rate": len(ok) / len(group),
                    "length_best_m": min(lengths) if lengths else None,
                    "length_mean_m": statistics.fmean(lengths) if lengths else None,
                    "length_worst_m": max(lengths) if lengths else None,
                    "length_over_straight_mean": statistics.fmean(over) if over else None,
                    "ratio_to_best_best": min(ratios) if ratios else None,
                    "ratio_to_best_mean": statistics.fmean(ratios) if ratios else None,
                    "ratio_to_best_worst": max(ratios) if ratios else None,
                    "time_median_s": statistics.median(times) if times else None,
                    "time_p95_s": quantile(times, 0.95) if times else None,
                    "sa_escapes_mean": statistics.fmean(int(r["sa_escapes"]) for r in group),
                    "movers_clear_rate": (
                        sum(r["movers_clear"] == "1" for r in timed) / len(timed) if timed else None
                    ),
                    "errors": len(errors),
                    "flown": len(flown),
                    "collision_free_rate": (
                        sum(r["collided"] == "0" for r in flown) / len(flown) if flown else None
                    ),
                    "flight_success_rate": (
                        sum(r["collided"] == "0" and r["reached"] == "1" for r in flown)
                        / len(flown)
                        if flown
                        else None
                    ),
                }
            )
    return out


def _md(value: Any, digits: int = 1, pct: bool = False) -> str:
    if value is None:
        return "–"
    if pct:
        return f"{100.0 * value:.0f}%"
    return f"{value:.{digits}f}"


def summary_markdown(plan: BenchPlan, summary: Sequence[Mapping[str, Any]]) -> str:
    """``summary.md``: one table per scenario, then the definitions."""
    cfg = plan.config
    planners = plan.planners
    seeds = ", ".join(f"{p} {len(cfg.seeds_for(p))}" for p in planners)
    lines = [
        "# Planner comparison",
        "",
        f"Scenarios: {', '.join(plan.scenarios)}  ",
        f"Planners: {', '.join(planners)}; runs (seeds 0..n-1) per scenario: {seeds}  ",
        "Sampling planners' time budget: "
        + (f"{cfg.budget_s:g} s" if cfg.budget_s is not None else "planner defaults")
        + (f"; overrides: {json.dumps(jsonable(dict(cfg.overrides)))}" if cfg.overrides else "")
        + (f"; flown in MuJoCo (mode {cfg.fly_mode})" if cfg.fly else "; not flown"),
        "",
    ]
    by_scenario: dict[str, list[Mapping[str, Any]]] = {}
    for s in summary:
        by_scenario.setdefault(s["scenario"], []).append(s)
    for scenario in plan.scenarios:
        entries = by_scenario.get(scenario, [])
        if not entries:
            continue
        scene = plan.scenes[scenario]
        lines += [
            f"## {scenario}",
            "",
            f"Straight line start-goal: {scene.straight_line_length:.1f} m",
            "",
            "| planner | runs | success | length best / mean / worst [m] | length / straight "
            "| vs best of all: best / mean / worst | time median / p95 [s] | SA escapes "
            "| clear of movers | flight collision-free |",
            "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
        ]
        for s in entries:
            lengths = " / ".join(
                _md(s[k]) for k in ("length_best_m", "length_mean_m", "length_worst_m")
            )
            ratios = " / ".join(
                _md(s[k], 3)
                for k in ("ratio_to_best_best", "ratio_to_best_mean", "ratio_to_best_worst")
            )
            times = f"{_md(s['time_median_s'], 3)} / {_md(s['time_p95_s'], 3)}"
            flight = (
                f"{_md(s['collision_free_rate'], pct=True)} of {s['flown']}" if s["flown"] else "–"
            )
            errors = f" ({s['errors']} errors)" if s["errors"] else ""
            lines.append(
                f"| {s['planner']} | {s['runs']} | {_md(s['success_rate'], pct=True)}{errors} "
                f"| {lengths} | {_md(s['length_over_straight_mean'], 3)} | {ratios} | {times} "
                f"| {_md(s['sa_escapes_mean'], 2)} | {_md(s['movers_clear_rate'], pct=True)} "
                f"| {flight} |"
            )
        lines.append("")
    lines += [
        "Success: the planner reached the goal and its path passed the exact check "
        "(`geometry.check_path`, static obstacles). Clear of movers (scenes with moving "
        "spheres): successful paths that, flown at their own waypoint times, stay clear "
        "of the moving spheres; RRT, RRT* and A* plan without them, timed at the top "
        "speed. Lengths and ratios are over "
        'successful runs; "vs best of all" divides by the shortest successful path any '
        "planner found on the scenario. Planning times are wall-clock over all runs "
        "(they depend on the machine and its load); budgeted runs that ended on the "
        "clock (`reproducible` = 0 in runs.csv) may differ from run to run.",
        "",
    ]
    return "\n".join(lines)
