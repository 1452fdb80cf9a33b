"""The README's tables of the paper's comparison, from a bench's output folder.

Usage::

    apfsa-mj bench \\
        --scenarios paper-local-minimum,paper-unreachable-target,paper-complex,forest:0-4 \\
        --planners apf,apfsa,apfsa-plus,rrt,rrtconnect,rrtstar,informed_rrtstar,bitstar,\\
    aorrtc,astar --runs 20 --seedless-runs 1 --budget 1.0 --budgets 0.05,0.2,1,5 --jobs 2 \\
        --out recordings/bench-paper
    python benchmarks/paper_claims.py --from-bench recordings/bench-paper \\
        [--svg docs/length_time.svg]

It prints, as Markdown, from ``summary.csv`` and ``paired.csv``:

* per scenario and planner (the anytime ones at ``--budget-label``, 1 s): the mean length
  over the best path found with its 95 % bootstrap interval, the success count and the
  median planning time;
* the paired length ratios of APF-SA and APF-SA+ against RRT* (at that budget) and A*;
* length against planning time: each anytime planner's mean ratio per budget, beside
  APF-SA's and APF-SA+'s, over all scenarios (the mean of the scenarios' means);
* the moving spheres: static-only success against the timed verdict on the scenarios
  with moving spheres.

With ``--svg`` it copies ``figures/length_time.svg`` there. It asserts nothing.
"""

from __future__ import annotations

import argparse
import csv
import shutil
import statistics
import sys
from pathlib import Path

MAIN = ("apf", "apfsa", "apfsa-plus", "rrt", "rrtconnect", "rrtstar", "informed_rrtstar",
        "bitstar", "aorrtc", "astar")  # fmt: skip
ANYTIME = ("rrtstar", "informed_rrtstar", "bitstar", "aorrtc")


def read(path: Path) -> list[dict[str, str]]:
    with path.open(newline="", encoding="utf-8") as handle:
        return list(csv.DictReader(handle))


def ms(seconds: str) -> str:
    return f"{1e3 * float(seconds):.0f} ms" if seconds else "–"


def label_of(planner: str, budget: str, labels: set[str]) -> str:
    swept = f"{planner}@{budget}s"
    return swept if swept in labels else planner


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--from-bench", type=Path, required=True)
    parser.add_argument("--budget-label", default="1", help="budget of the main table [s]")
    parser.add_argument("--svg", type=Path, help="copy figures/length_time.svg here")
    args = parser.parse_args()
    folder = args.from_bench
    summary = read(folder / "summary.csv")
    paired = read(folder / "paired.csv")
    scenarios = list(dict.fromkeys(s["scenario"] for s in summary))
    labels = {s["label"] for s in summary}
    cell = {(s["scenario"], s["label"]): s for s in summary}
    main_labels = [label_of(p, args.budget_label, labels) for p in MAIN]
    main_labels = [m for m in main_labels if any((sc, m) in cell for sc in scenarios)]

    print("Mean length over the best path found [95% CI], successes, median planning time:\n")
    print("| scenario | " + " | ".join(main_labels) + " |")
    print("|---|" + "---:|" * len(main_labels))
    for sc in scenarios:
        cells = []
        for m in main_labels:
            s = cell.get((sc, m))
            if s is None:
                cells.append("–")
            elif not s["ratio_to_best_mean"]:
                cells.append(f"0/{s['runs']}, {ms(s['time_median_s'])}")
            else:
                low = float(s["ratio_to_best_mean_ci_low"])
                high = float(s["ratio_to_best_mean_ci_high"])
                cells.append(
                    f"{float(s['ratio_to_best_mean']):.3f} [{low:.3f}, {high:.3f}], "
                    f"{s['successes']}/{s['runs']}, {ms(s['time_median_s'])}"
                )
        print(f"| {sc} | " + " | ".join(cells) + " |")

    print("\nPaired length ratio a / b (same scene and seed) [95% CI]; bold where it excludes 1:\n")
    refs = [label_of("rrtstar", args.budget_label, labels), "astar",
            label_of("bitstar", args.budget_label, labels)]  # fmt: skip
    columns = [*scenarios, "all"]
    print("| a | b | " + " | ".join(columns) + " |")
    print("|---|---|" + "---:|" * len(columns))
    by = {(p["a"], p["b"], p["scenario"]): p for p in paired}
    for a in ("apfsa", "apfsa-plus"):
        for b in refs:
            cells = []
            for sc in columns:
                p = by.get((a, b, sc))
                if p is None:
                    cells.append("–")
                    continue
                text = (f"{float(p['ratio_mean']):.4f} [{float(p['ratio_ci_low']):.4f}, "
                        f"{float(p['ratio_ci_high']):.4f}]")  # fmt: skip
                cells.append(f"**{text}**" if p["differs"] == "1" else text)
            print(f"| {a} | {b} | " + " | ".join(cells) + " |")

    print("\nLength against planning time, over all scenarios (mean of the scenarios' mean "
          "ratios; median planning time, median over the scenarios):\n")  # fmt: skip
    budgets = sorted({float(s["budget_s"]) for s in summary if "@" in s["label"]})
    print("| planner | " + " | ".join(f"{b:g} s" for b in budgets) + " |")
    print("|---|" + "---:|" * len(budgets))
    for p in ANYTIME:
        cells = []
        for b in budgets:
            rows = [s for s in summary if s["label"] == f"{p}@{b:g}s" and s["ratio_to_best_mean"]]
            ok = sum(int(s["successes"]) for s in rows)
            runs = sum(int(s["runs"]) for s in summary if s["label"] == f"{p}@{b:g}s")
            if not rows:
                cells.append("–")
                continue
            mean = statistics.fmean(float(s["ratio_to_best_mean"]) for s in rows)
            time = statistics.median(float(s["time_median_s"]) for s in rows)
            cells.append(f"{mean:.4f} ({ms(str(time))}, {ok}/{runs})")
        print(f"| {p} | " + " | ".join(cells) + " |")
    for p in ("apfsa", "apfsa-plus", "astar"):
        rows = [s for s in summary if s["label"] == p and s["ratio_to_best_mean"]]
        if rows:
            mean = statistics.fmean(float(s["ratio_to_best_mean"]) for s in rows)
            time = statistics.median(float(s["time_median_s"]) for s in rows)
            print(f"| {p} (own time) | {mean:.4f} at {ms(str(time))} |" + " |" * (len(budgets) - 1))

    movers_scenes = list(dict.fromkeys(s["scenario"] for s in summary
                                       if s["movers_clear_rate"] != ""))  # fmt: skip
    if movers_scenes:
        print("\nScenes with moving spheres: static-only success (the paper's verdict) against "
              "success at the path's own times, and runs retimed:\n")  # fmt: skip
        print("| scenario | planner | static-only | timed | retimed |")
        print("|---|---|---:|---:|---:|")
        for sc in movers_scenes:
            for m in main_labels:
                s = cell.get((sc, m))
                if s is None:
                    continue
                static = round(float(s["static_success_rate"]) * int(s["runs"]))
                print(f"| {sc} | {m} | {static}/{s['runs']} | {s['successes']}/{s['runs']} "
                      f"| {s['retimed'] or '–'} |")  # fmt: skip
    if args.svg is not None:
        args.svg.parent.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(folder / "figures" / "length_time.svg", args.svg)
        print(f"\ncopied {folder / 'figures' / 'length_time.svg'} -> {args.svg}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
