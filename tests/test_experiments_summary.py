"""Tests of apfsa_mj.experiments.summary: the statistics of summary.csv and summary.md."""

from __future__ import annotations

import statistics
from pathlib import Path

import pytest

from apfsa_mj.experiments.statistics import bootstrap_mean, wilson_interval
from apfsa_mj.experiments.summary import (
    IntervalSettings,
    paired_comparisons,
    quantile,
    summarize,
)
from apfsa_mj.experiments.table import RUN_COLUMNS
from tests.tiny_bench import PLANNERS, SCENES, read_csv


def p95(values: list[float]) -> float:
    if len(values) == 1:
        return values[0]
    return statistics.quantiles(values, n=20, method="inclusive")[18]


def test_summary_equals_numbers_recomputed_from_runs_csv(tiny: Path) -> None:
    rows = read_csv(tiny / "runs.csv")
    summary = {(s["scenario"], s["planner"]): s for s in read_csv(tiny / "summary.csv")}
    ok = [r for r in rows if r["success"] == "1" and r["path_verified"] == "1"]
    assert 0 < len(ok) < len(rows)  # some failures, so success rates are tested too
    for scenario in SCENES:
        best = min(float(r["length_m"]) for r in ok if r["scenario"] == scenario)
        for planner in PLANNERS:
            group = [r for r in rows if (r["scenario"], r["planner"]) == (scenario, planner)]
            good = [r for r in group if r in ok]
            lengths = [float(r["length_m"]) for r in good]
            times = [float(r["planning_time_s"]) for r in group]
            want: dict[str, float | None] = {
                "runs": len(group),
                "successes": len(good),
                "success_rate": len(good) / len(group),
                "time_median_s": statistics.median(times),
                "time_p95_s": p95(times),
                "sa_escapes_mean": statistics.mean(int(r["sa_escapes"]) for r in group),
                "errors": 0,
                "flown": 0,
                "collision_free_rate": None,
                "movers_clear_rate": None,  # these scenes have no moving spheres
            }
            if lengths:
                want |= {
                    "length_best_m": min(lengths),
                    "length_mean_m": statistics.mean(lengths),
                    "length_worst_m": max(lengths),
                    "length_over_straight_mean": statistics.mean(
                        float(r["length_m"]) / float(r["straight_line_m"]) for r in good
                    ),
                    "ratio_to_best_best": min(lengths) / best,
                    "ratio_to_best_mean": statistics.mean(lengths) / best,
                    "ratio_to_best_worst": max(lengths) / best,
                }
            else:
                want |= dict.fromkeys(("length_best_m", "length_mean_m", "ratio_to_best_mean"))
            got = summary[(scenario, planner)]
            for key, value in want.items():
                if value is None:
                    assert got[key] == "", (scenario, planner, key)
                else:
                    assert float(got[key]) == pytest.approx(value, abs=2e-6), (
                        scenario, planner, key,
                    )  # fmt: skip


def test_summary_markdown_shows_the_summary(tiny: Path) -> None:
    text = (tiny / "summary.md").read_text()
    for s in read_csv(tiny / "summary.csv"):
        if s["length_mean_m"]:
            assert f"{float(s['length_best_m']):.1f} / {float(s['length_worst_m']):.1f}" in text
            mean = (
                f"{float(s['length_mean_m']):.1f} [{float(s['length_mean_ci_low_m']):.1f}, "
                f"{float(s['length_mean_ci_high_m']):.1f}]"
            )
            assert mean in text
        low, high = float(s["success_ci_low"]), float(s["success_ci_high"])
        assert f"[{100 * low:.0f}%, {100 * high:.0f}%]" in text
    assert "## Paired comparisons" in text and "## Length against planning time" in text
    assert "straight line" in text and "obstacle density" in text


def test_summary_intervals_are_those_of_the_statistics_module(tiny: Path) -> None:
    rows = read_csv(tiny / "runs.csv")
    for s in read_csv(tiny / "summary.csv"):
        group = [r for r in rows if (r["scenario"], r["planner"]) == (s["scenario"], s["planner"])]
        ok = [r for r in group if r["success"] == "1" and r["path_verified"] == "1"]
        wilson = wilson_interval(len(ok), len(group))
        assert float(s["success_ci_low"]) == pytest.approx(wilson.low, abs=2e-6)
        assert float(s["success_ci_high"]) == pytest.approx(wilson.high, abs=2e-6)
        if ok:
            mean = bootstrap_mean([float(r["length_m"]) for r in ok], resamples=4000, seed=0)
            assert float(s["length_mean_ci_low_m"]) == pytest.approx(mean.low, abs=2e-6)
            assert float(s["length_mean_ci_high_m"]) == pytest.approx(mean.high, abs=2e-6)
            assert float(s["length_mean_ci_low_m"]) <= float(s["length_mean_m"])
            assert float(s["length_mean_m"]) <= float(s["length_mean_ci_high_m"])
        # The scene's difficulty is reported beside every planner's row.
        assert 0.0 <= float(s["straight_obstruction"]) <= 1.0
        assert 0.0 < float(s["obstacle_density"]) < 1.0
        assert float(s["narrowest_passage_m"]) > 0.0


def test_paired_csv_marks_a_difference_only_when_the_interval_excludes_1(tiny: Path) -> None:
    paired = read_csv(tiny / "paired.csv")
    assert paired, "the tiny bench compares apfsa with the others"
    assert {p["a"] for p in paired} == {"apfsa"}
    for p in paired:
        low, high = float(p["ratio_ci_low"]), float(p["ratio_ci_high"])
        assert low <= float(p["ratio_mean"]) <= high
        assert p["differs"] == ("1" if low > 1.0 or high < 1.0 else "0")
    table = [line for line in (tiny / "summary.md").read_text().splitlines()
             if line.startswith("| apfsa |")]  # fmt: skip
    marked = sum(line.count("**shorter**") + line.count("**longer**") for line in table)
    assert marked == sum(p["differs"] == "1" for p in paired)


def test_paired_comparisons_pair_by_seed_and_broadcast_a_seedless_planner() -> None:
    def row(planner: str, seed: int, length: float, ok: str = "1") -> dict[str, str]:
        return {"scenario": "s", "planner": planner, "label": planner, "seed": str(seed),
                "success": ok, "path_verified": ok, "length_m": str(length)}  # fmt: skip

    rows = [row("a", 0, 10.0), row("a", 1, 12.0), row("a", 2, 11.0, ok="0"),
            row("b", 0, 10.0), row("b", 1, 10.0), row("b", 2, 10.0),
            row("c", 0, 8.0)]  # fmt: skip
    found = paired_comparisons(rows, ["s"], [("a", "b"), ("a", "c")], IntervalSettings())
    out = {(p["a"], p["b"], p["scenario"]): p for p in found}
    ab = out[("a", "b", "s")]
    assert ab["pairs"] == 2  # seed 2 failed for a
    assert ab["ratio_mean"] == pytest.approx((1.0 + 1.2) / 2)
    ac = out[("a", "c", "s")]  # c ran one seed only: it pairs with every seed of a
    assert ac["pairs"] == 2 and ac["ratio_mean"] == pytest.approx((10 / 8 + 12 / 8) / 2)
    assert ac["differs"] == 1  # both ratios are above 1
    assert out[("a", "b", "all")]["pairs"] == 2


def test_quantile_is_linear_interpolation() -> None:
    assert quantile([3.0, 1.0, 2.0, 4.0], 0.5) == pytest.approx(2.5)
    assert quantile([1.0, 2.0, 3.0, 4.0, 5.0], 0.95) == pytest.approx(4.8)
    assert quantile([7.0], 0.95) == 7.0


def row(planner: str, seed: int, **cells: str) -> dict[str, str]:
    out = dict.fromkeys(RUN_COLUMNS, "")
    out.update(scenario="s", planner=planner, seed=str(seed), success="0", reason="stuck",
               straight_line_m="10.0", planning_time_s="1.0", sa_escapes="0",
               path_verified="0", flown="0")  # fmt: skip
    out.update(cells)
    return out


def ok(length: str) -> dict[str, str]:
    return {"success": "1", "reason": "reached goal", "path_verified": "1", "length_m": length}


def test_errors_flights_unverified_paths_and_the_best_of_all_planners() -> None:
    rows = [
        row("a", 0, **ok("12.0"), planning_time_s="2.0", sa_escapes="3"),
        row("a", 1, **ok("15.0"), planning_time_s="4.0", sa_escapes="1"),
        row("a", 2, reason="error: RuntimeError: boom", planning_time_s="99.0"),
        row("b", 0, **ok("20.0"), flown="1", reached="1", collided="0"),
        row("b", 1, **ok("30.0"), flown="1", reached="0", collided="1"),
        row("b", 2, **{**ok("11.0"), "path_verified": "0"}, flown="1", reached="0", collided="0"),
        row("c", 0),  # never succeeds
    ]
    a, b, c = summarize(rows, ["s"], ["a", "b", "c", "never-run"])
    assert (a["runs"], a["successes"], a["errors"]) == (3, 2, 1)
    assert a["success_rate"] == pytest.approx(2 / 3)
    assert (a["time_median_s"], a["time_p95_s"]) == (3.0, pytest.approx(3.9))  # errors left out
    assert a["sa_escapes_mean"] == pytest.approx(4 / 3)  # over all runs
    assert (a["length_best_m"], a["length_mean_m"], a["length_worst_m"]) == (12.0, 13.5, 15.0)
    assert a["length_over_straight_mean"] == pytest.approx(1.35)
    assert a["ratio_to_best_best"] == 1.0  # 12 m is the best any planner verified
    assert b["ratio_to_best_mean"] == pytest.approx(25.0 / 12.0)
    assert (a["flown"], a["collision_free_rate"], a["flight_success_rate"]) == (0, None, None)
    assert b["successes"] == 2  # the unverified 11 m path does not count
    assert b["flown"] == 3 and b["collision_free_rate"] == pytest.approx(2 / 3)
    assert b["flight_success_rate"] == pytest.approx(1 / 3)
    assert (c["successes"], c["length_best_m"], c["ratio_to_best_mean"]) == (0, None, None)
    assert a["movers_clear_rate"] is None
    moving = summarize([row("a", 0, **ok("12.0"), movers_clear="1"),
                        row("a", 1, **ok("13.0"), movers_clear="0"),
                        row("a", 2, movers_clear="")], ["s"], ["a"])  # fmt: skip
    assert moving[0]["movers_clear_rate"] == 0.5  # over successful runs
