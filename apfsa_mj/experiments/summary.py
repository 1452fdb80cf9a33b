"""The bench's summary: per scenario and planner statistics, and ``summary.md``.

:func:`summarize` computes the rows of ``summary.csv``
(:data:`~apfsa_mj.experiments.table.SUMMARY_COLUMNS`) from the rows of ``runs.csv`` as
they read back from the file, with confidence intervals
(:mod:`apfsa_mj.experiments.statistics`); :func:`paired_comparisons` the rows of
``paired.csv`` (:data:`~apfsa_mj.experiments.table.PAIRED_COLUMNS`);
:func:`length_time_points` the points of the length-against-time figure; and
:func:`summary_markdown` lays them out: one table per scenario, the paired comparisons,
length against planning time, then the definitions.
"""

from __future__ import annotations

import json
import math
import statistics
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from apfsa_mj.experiments.resume import BenchPlan, jsonable
from apfsa_mj.experiments.statistics import (
    Interval,
    bootstrap_mean,
    paired_ratio,
    quantile,
    wilson_interval,
)
from apfsa_mj.experiments.table import is_error
from apfsa_mj.geometry.difficulty import SceneDifficulty

__all__ = [
    "ALL_SCENARIOS",
    "IntervalSettings",
    "comparison_pairs",
    "length_time_points",
    "paired_comparisons",
    "quantile",
    "summarize",
    "summary_markdown",
]

# The label of the pooled comparison over every scenario in paired.csv.
ALL_SCENARIOS = "all"


@dataclass(frozen=True)
class IntervalSettings:
    """How the summary's confidence intervals are computed.

    Attributes:
        confidence: Confidence level of every interval [-], in (0, 1).
        resamples: Bootstrap resamples [-], >= 1.
        seed: Seed of the bootstrap's random generator (the same rows give the same
            intervals).

    """

    confidence: float = 0.95
    resamples: int = 4000
    seed: int = 0


def _succeeded(row: Mapping[str, str]) -> bool:
    return row["success"] == "1" and row["path_verified"] == "1"


def _label(row: Mapping[str, str]) -> str:
    return row.get("label") or row["planner"]


def _best_lengths(groups: Mapping[tuple[str, str], list[Mapping[str, str]]]) -> dict[str, float]:
    best: dict[str, float] = {}
    for (scenario, _), group in groups.items():
        for row in group:
            if _succeeded(row):
                best[scenario] = min(best.get(scenario, math.inf), float(row["length_m"]))
    return best


def _group(rows: Iterable[Mapping[str, str]]) -> dict[tuple[str, str], list[Mapping[str, str]]]:
    groups: dict[tuple[str, str], list[Mapping[str, str]]] = {}
    for row in rows:
        groups.setdefault((row["scenario"], _label(row)), []).append(row)
    return groups


def summarize(
    rows: Iterable[Mapping[str, str]],
    scenarios: Sequence[str],
    planners: Sequence[str],
    difficulty: Mapping[str, SceneDifficulty] | None = None,
    intervals: IntervalSettings | None = None,
) -> list[dict[str, Any]]:
    """Per (scenario, planner) statistics of ``runs.csv`` rows, in the given order.

    ``planners`` are the rows' labels (the planner's name, ``planner@Bs`` in a budget
    sweep). Definitions (every statistic over the rows of that scenario and planner):

    * ``success_rate``: runs with ``success`` (the one rule: safe at the path's own
      times) and ``path_verified``, over ``runs``; ``success_ci_*``: its Wilson
      interval. ``static_success_rate``: runs with ``static_success`` (the paper's
      verdict, moving spheres ignored), over ``runs``.
    * ``length_*``: best (shortest) / mean / worst (longest) length of successful runs;
      ``length_mean_ci_*_m``: the mean's percentile bootstrap interval.
    * ``length_over_straight_mean``: mean of ``length_m / straight_line_m`` over them.
    * ``ratio_to_best_*``: best / mean / worst of ``length_m / L*`` over them, where
      ``L*`` is the shortest successful path *any* planner of the bench found on the
      scenario; ``ratio_to_best_mean_ci_*``: the mean's bootstrap interval.
    * ``time_median_s``, ``time_p95_s``: median and 95th percentile (linear
      interpolation) of ``planning_time_s`` over all runs without an error.
    * ``movers_clear_rate``: on a scene with moving spheres, runs whose static-only path
      succeeded and that, flown at the result's own times, stay clear of them, over
      those runs. ``retimed``: of them, how many velocity tuning retimed.
    * ``straight_obstruction``, ``obstacle_density``: the scene's
      (:class:`~apfsa_mj.geometry.difficulty.SceneDifficulty`, when given);
      ``narrowest_passage_m``: ``passage_m`` of the run that found ``L*``.
    * ``collision_free_rate``: flown runs without a collision, over flown runs;
      ``flight_success_rate``: flown runs that reached the goal without a collision.

    Statistics without data are None.
    """
    cfg = intervals or IntervalSettings()
    groups = _group(rows)
    best_any = _best_lengths(groups)
    passage: dict[str, str] = {}
    for (scenario, _), group in groups.items():
        for row in group:
            if _succeeded(row) and float(row["length_m"]) == best_any.get(scenario):
                passage.setdefault(scenario, row.get("passage_m", ""))
    out: list[dict[str, Any]] = []
    for scenario in scenarios:
        hard = difficulty.get(scenario) if difficulty is not None else None
        for label in planners:
            group = groups.get((scenario, label), [])
            if not group:
                continue
            ok = [r for r in group if _succeeded(r)]
            lengths = [float(r["length_m"]) for r in ok]
            over = [float(r["length_m"]) / float(r["straight_line_m"]) for r in ok]
            ratios = [x / best_any[scenario] for x in lengths] if lengths else []
            errors = [r for r in group if is_error(r)]
            times = [float(r["planning_time_s"]) for r in group if r not in errors]
            flown = [r for r in group if r["flown"] == "1"]
            timed = [r for r in group if r.get("movers_clear", "") != ""]
            wilson = wilson_interval(len(ok), len(group), cfg.confidence)
            mean_ci = _mean_interval(lengths, cfg)
            ratio_ci = _mean_interval(ratios, cfg)
            cell = passage.get(scenario, "")
            out.append(
                {
                    "scenario": scenario,
                    "planner": group[0]["planner"],
                    "label": label,
                    "budget_s": _float_or_none(group[0].get("budget_s", "")),
                    "runs": len(group),
                    "successes": len(ok),
                    "success_rate": len(ok) / len(group),
                    "success_ci_low": wilson.low,
                    "success_ci_high": wilson.high,
                    "static_success_rate": (
                        sum(r.get("static_success") == "1" for r in group) / len(group)
                    ),
                    "length_best_m": min(lengths) if lengths else None,
                    "length_mean_m": statistics.fmean(lengths) if lengths else None,
                    "length_mean_ci_low_m": mean_ci.low if mean_ci else None,
                    "length_mean_ci_high_m": mean_ci.high if mean_ci else None,
                    "length_worst_m": max(lengths) if lengths else None,
                    "length_over_straight_mean": statistics.fmean(over) if over else None,
                    "ratio_to_best_best": min(ratios) if ratios else None,
                    "ratio_to_best_mean": statistics.fmean(ratios) if ratios else None,
                    "ratio_to_best_mean_ci_low": ratio_ci.low if ratio_ci else None,
                    "ratio_to_best_mean_ci_high": ratio_ci.high if ratio_ci else None,
                    "ratio_to_best_worst": max(ratios) if ratios else None,
                    "time_median_s": statistics.median(times) if times else None,
                    "time_p95_s": quantile(times, 0.95) if times else None,
                    "sa_escapes_mean": statistics.fmean(int(r["sa_escapes"]) for r in group),
                    "movers_clear_rate": (
                        sum(r["movers_clear"] == "1" for r in timed) / len(timed) if timed else None
                    ),
                    "retimed": (
                        sum(r.get("retimed") == "1" for r in timed)
                        if any(r.get("retimed", "") != "" for r in timed)
                        else None
                    ),
                    "straight_obstruction": hard.straight_obstruction if hard else None,
                    "obstacle_density": hard.obstacle_density if hard else None,
                    "narrowest_passage_m": float(cell) if cell else None,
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


def _float_or_none(text: str) -> float | None:
    return float(text) if text else None


def _mean_interval(values: Sequence[float], cfg: IntervalSettings) -> Interval | None:
    if not values:
        return None
    return bootstrap_mean(values, cfg.confidence, cfg.resamples, cfg.seed)


def paired_comparisons(
    rows: Iterable[Mapping[str, str]],
    scenarios: Sequence[str],
    pairs: Sequence[tuple[str, str]],
    intervals: IntervalSettings | None = None,
) -> list[dict[str, Any]]:
    """Paired length ratios ``a / b`` (rows of ``paired.csv``), per scenario and pooled.

    Runs of ``a`` and ``b`` (labels) on the same scenario with the same seed form a pair
    when both succeeded; a planner that ran one seed only (a seedless planner) pairs its
    one run with every seed of the other. For each pair of labels, each scenario with a
    pair gives the mean ratio and its bootstrap interval over the seeds
    (:func:`~apfsa_mj.experiments.statistics.paired_ratio`), and ``"all"`` pools every
    scenario's pairs, resampled within each scenario. ``differs`` is 1 when the interval
    excludes 1.
    """
    cfg = intervals or IntervalSettings()
    lengths: dict[tuple[str, str], dict[int, float]] = {}
    for row in rows:
        if _succeeded(row):
            lengths.setdefault((row["scenario"], _label(row)), {})[int(row["seed"])] = float(
                row["length_m"]
            )
    counts: dict[tuple[str, str], int] = {}
    for row in rows:
        key = (row["scenario"], _label(row))
        counts[key] = counts.get(key, 0) + 1
    out: list[dict[str, Any]] = []
    for a, b in pairs:
        pooled_a: list[float] = []
        pooled_b: list[float] = []
        strata: list[str] = []
        for scenario in scenarios:
            la = lengths.get((scenario, a), {})
            lb = lengths.get((scenario, b), {})
            xa, xb = _pair_up(la, lb, counts.get((scenario, a), 0), counts.get((scenario, b), 0))
            if not xa:
                continue
            pooled_a += xa
            pooled_b += xb
            strata += [scenario] * len(xa)
            out.append(_paired_row(scenario, a, b, paired_ratio(
                xa, xb, None, cfg.confidence, cfg.resamples, cfg.seed
            )))
        if pooled_a:
            out.append(_paired_row(ALL_SCENARIOS, a, b, paired_ratio(
                pooled_a, pooled_b, strata, cfg.confidence, cfg.resamples, cfg.seed
            )))
    return out


def _pair_up(
    a: Mapping[int, float], b: Mapping[int, float], runs_a: int, runs_b: int
) -> tuple[list[float], list[float]]:
    """The paired lengths of two planners on one scenario (seedless ones broadcast)."""
    if runs_a == 1 and len(a) == 1 and runs_b > 1:
        (value,) = a.values()
        return [value] * len(b), list(b.values())
    if runs_b == 1 and len(b) == 1 and runs_a > 1:
        (value,) = b.values()
        return list(a.values()), [value] * len(a)
    seeds = sorted(set(a) & set(b))
    return [a[s] for s in seeds], [b[s] for s in seeds]


def _paired_row(scenario: str, a: str, b: str, ratio: Interval) -> dict[str, Any]:
    return {
        "scenario": scenario,
        "a": a,
        "b": b,
        "pairs": ratio.n,
        "ratio_mean": ratio.estimate,
        "ratio_ci_low": ratio.low,
        "ratio_ci_high": ratio.high,
        "differs": int(ratio.excludes(1.0)),
    }


def comparison_pairs(labels: Sequence[str], focus: Sequence[str]) -> list[tuple[str, str]]:
    """The pairs ``paired.csv`` compares.

    Each label of ``focus`` present against every other label (the first label against
    every other when none of ``focus`` is present).
    """
    present = [f for f in focus if f in labels] or list(labels[:1])
    pairs: list[tuple[str, str]] = []
    for a in present:
        pairs += [(a, b) for b in labels if b != a and (b, a) not in pairs]
    return pairs


def length_time_points(summary: Sequence[Mapping[str, Any]]) -> list[dict[str, Any]]:
    """The length-against-time figure's points of one scenario's summary rows.

    One point per label with a success: ``planner``, ``label``, ``budget_s``,
    ``time_s`` (median planning time), ``ratio`` (mean ratio to the best path) and its
    interval ``ratio_low``, ``ratio_high``.
    """
    return [
        {
            "planner": s["planner"],
            "label": s["label"],
            "budget_s": s["budget_s"],
            "time_s": s["time_median_s"],
            "ratio": s["ratio_to_best_mean"],
            "ratio_low": s["ratio_to_best_mean_ci_low"],
            "ratio_high": s["ratio_to_best_mean_ci_high"],
        }
        for s in summary
        if s["ratio_to_best_mean"] is not None and s["time_median_s"] is not None
    ]


def _md(value: Any, digits: int = 1, pct: bool = False) -> str:
    if value is None:
        return "–"
    if pct:
        return f"{100.0 * value:.0f}%"
    return f"{value:.{digits}f}"


def _ci(value: Any, low: Any, high: Any, digits: int, pct: bool = False) -> str:
    """``value [low, high]`` (percentages with ``pct``), ``–`` without a value."""
    if value is None:
        return "–"
    return f"{_md(value, digits, pct)} [{_md(low, digits, pct)}, {_md(high, digits, pct)}]"


def _paired_cell(row: Mapping[str, Any] | None) -> str:
    """A paired comparison: the ratio and its interval.

    The verdict (**shorter** / **longer**) only where the interval excludes 1.
    """
    if row is None:
        return "–"
    text = _ci(row["ratio_mean"], row["ratio_ci_low"], row["ratio_ci_high"], 4)
    if row["differs"]:
        text += " **shorter**" if row["ratio_mean"] < 1.0 else " **longer**"
    return text


def summary_markdown(
    plan: BenchPlan,
    summary: Sequence[Mapping[str, Any]],
    paired: Sequence[Mapping[str, Any]] = (),
    difficulty: Mapping[str, SceneDifficulty] | None = None,
) -> str:
    """``summary.md``: one table per scenario, paired comparisons, length against time."""
    cfg = plan.config
    labels = plan.labels
    seeds = ", ".join(f"{p} {len(cfg.seeds_for(p))}" for p in plan.planners)
    budget = (
        f"{cfg.budget_s:g} s" if cfg.budget_s is not None else "planner defaults"
    )
    if cfg.budgets is not None:
        budget += "; anytime planners at " + ", ".join(f"{b:g}" for b in cfg.budgets) + " s"
    lines = [
        "# Planner comparison",
        "",
        f"Scenarios: {', '.join(plan.scenarios)}  ",
        f"Planners: {', '.join(labels)}; runs (seeds 0..n-1) per scenario: {seeds}  ",
        "Sampling planners' time budget: "
        + budget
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
        hard = difficulty.get(scenario) if difficulty is not None else None
        passage = entries[0]["narrowest_passage_m"]
        about = [f"Straight line start-goal: {scene.straight_line_length:.1f} m"]
        if hard is not None:
            about.append(hard.describe())
        if passage is not None:
            about.append(f"narrowest passage on the best path {passage:.1f} m")
        about.append(f"{len(scene.moving_spheres)} moving spheres")
        lines += [
            f"## {scenario}",
            "",
            "; ".join(about),
            "",
            "| planner | runs | success [95% CI] | static-only success "
            "| length mean [95% CI] [m] | best / worst [m] "
            "| vs best of all: mean [95% CI] | time median / p95 [s] | SA escapes "
            "| clear of movers | retimed | flight collision-free |",
            "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
        ]
        for s in entries:
            success = _ci(s["success_rate"], s["success_ci_low"], s["success_ci_high"], 0, True)
            length = _ci(
                s["length_mean_m"], s["length_mean_ci_low_m"], s["length_mean_ci_high_m"], 1
            )
            spread = f"{_md(s['length_best_m'])} / {_md(s['length_worst_m'])}"
            ratio = _ci(
                s["ratio_to_best_mean"],
                s["ratio_to_best_mean_ci_low"],
                s["ratio_to_best_mean_ci_high"],
                3,
            )
            times = f"{_md(s['time_median_s'], 3)} / {_md(s['time_p95_s'], 3)}"
            flight = (
                f"{_md(s['collision_free_rate'], pct=True)} of {s['flown']}" if s["flown"] else "–"
            )
            errors = f" ({s['errors']} errors)" if s["errors"] else ""
            retimed = "–" if s["retimed"] is None else str(s["retimed"])
            lines.append(
                f"| {s['label']} | {s['runs']} | {success}{errors} "
                f"| {_md(s['static_success_rate'], pct=True)} | {length} | {spread} "
                f"| {ratio} | {times} | {_md(s['sa_escapes_mean'], 2)} "
                f"| {_md(s['movers_clear_rate'], pct=True)} | {retimed} | {flight} |"
            )
        lines.append("")
    lines += _paired_section(plan, paired)
    lines += _length_time_section(plan, by_scenario)
    lines += [
        "Success: the planner reached the goal and its path passed the exact check "
        "(`geometry.check_path`) with the moving spheres at the path's own times. "
        "RRT, RRT-Connect, RRT*, Informed RRT*, BIT*, AORRTC and A* plan without the "
        "moving spheres; their paths are then timed by velocity tuning (speeds within "
        "the scene's limits, hovering where needed) and fail when no timing clears the "
        "spheres. Static-only success: the paper's verdict, the goal reached clear of "
        "the static obstacles with the moving spheres ignored. Clear of movers: of those "
        "paths, the ones that stay clear of the moving spheres at their times; retimed: "
        "how many of them velocity tuning had to slow down or hold. Intervals are 95 %: "
        "Wilson for success rates, percentile bootstrap for means and paired ratios. "
        'Lengths and ratios are over successful runs; "vs best of all" divides by the '
        "shortest successful path any planner found on the scenario. Planning times are "
        "wall-clock over all runs (they depend on the machine and its load); budgeted "
        "runs that ended on the clock (`reproducible` = 0 in runs.csv) may differ from "
        "run to run.",
        "",
    ]
    return "\n".join(lines)


def _paired_section(plan: BenchPlan, paired: Sequence[Mapping[str, Any]]) -> list[str]:
    """The paired comparisons as one table: a row per pair, a column per scenario."""
    if not paired:
        return []
    cells = {(p["a"], p["b"], p["scenario"]): p for p in paired}
    pairs = list(dict.fromkeys((p["a"], p["b"]) for p in paired))
    columns = [*plan.scenarios, ALL_SCENARIOS]
    lines = [
        "## Paired comparisons",
        "",
        "Mean of the length ratio a / b over runs with the same scenario and seed where "
        "both succeeded, with its 95 % bootstrap interval (all: every scenario, resampled "
        "within each); **shorter** / **longer** only where the interval excludes 1.",
        "",
        "| a | b | " + " | ".join(columns) + " |",
        "|---|---|" + "---:|" * len(columns),
    ]
    for a, b in pairs:
        lines.append(
            f"| {a} | {b} | "
            + " | ".join(_paired_cell(cells.get((a, b, c))) for c in columns)
            + " |"
        )
    lines.append("")
    return lines


def _length_time_section(
    plan: BenchPlan, by_scenario: Mapping[str, Sequence[Mapping[str, Any]]]
) -> list[str]:
    """Length (mean ratio to the best path) against median planning time, per planner."""
    lines = [
        "## Length against planning time",
        "",
        "Mean ratio to the best path found on the scenario [95% CI] at the median "
        "planning time (figures/length_time.png); anytime planners once per budget.",
        "",
        "| planner | " + " | ".join(plan.scenarios) + " |",
        "|---|" + "---:|" * len(plan.scenarios),
    ]
    for label in plan.labels:
        cells = []
        for scenario in plan.scenarios:
            entry = next((s for s in by_scenario.get(scenario, []) if s["label"] == label), None)
            if entry is None or entry["ratio_to_best_mean"] is None:
                cells.append("–")
                continue
            ratio = _ci(
                entry["ratio_to_best_mean"],
                entry["ratio_to_best_mean_ci_low"],
                entry["ratio_to_best_mean_ci_high"],
                4,
            )
            cells.append(f"{ratio} at {_md(entry['time_median_s'], 3)} s")
        lines.append(f"| {label} | " + " | ".join(cells) + " |")
    lines.append("")
    return lines
