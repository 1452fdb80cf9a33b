"""Tests of apfsa_mj.experiments.table: the CSV columns, cells and files of a bench."""

from __future__ import annotations

import csv
import io
import math
from pathlib import Path

from apfsa_mj.experiments.resume import read_runs
from apfsa_mj.experiments.table import (
    FLIGHT_COLUMNS,
    PAIRED_COLUMNS,
    RUN_COLUMNS,
    SUMMARY_COLUMNS,
    csv_text,
    flag_cell,
    float_cell,
    is_error,
    summary_cell,
    write_runs,
    write_summary,
)
from tests.tiny_bench import EXPECTED_COLUMNS, FLIGHT


def test_runs_csv_columns_are_the_file_format() -> None:
    assert list(RUN_COLUMNS) == EXPECTED_COLUMNS
    assert list(FLIGHT_COLUMNS) == ["flown", *FLIGHT]
    assert SUMMARY_COLUMNS[:4] == ("scenario", "planner", "label", "budget_s")
    assert len(set(SUMMARY_COLUMNS)) == len(SUMMARY_COLUMNS) == 33
    assert PAIRED_COLUMNS[:3] == ("scenario", "a", "b") and "differs" in PAIRED_COLUMNS


def test_cells() -> None:
    assert float_cell(1.0 / 3.0) == "0.333333"
    assert float_cell(2.0) == "2.000000"
    assert float_cell(math.inf) == "inf" and float_cell(-math.inf) == "-inf"
    assert float_cell(math.nan) == "nan" and float_cell(None) == ""
    assert (flag_cell(True), flag_cell(False)) == ("1", "0")
    assert summary_cell(None) == "" and summary_cell(0.5) == "0.500000"
    assert summary_cell(3) == "3" and summary_cell("apfsa") == "apfsa"
    assert is_error({"reason": "error: RuntimeError: boom"})
    assert not is_error({"reason": "reached goal"})


def test_csv_text_quotes_and_fills_missing_cells() -> None:
    text = csv_text(("a", "b", "c"), [{"a": "x, y", "c": 'say "hi"'}], header=True)
    assert text == 'a,b,c\n"x, y",,"say ""hi"""\n'
    assert csv_text(("a",), [{"a": "1"}], header=False) == "1\n"
    assert list(csv.reader(io.StringIO(text))) == [["a", "b", "c"], ["x, y", "", 'say "hi"']]


def test_written_runs_read_back_unchanged(tmp_path: Path) -> None:
    rows = []
    for seed in range(3):
        row = dict.fromkeys(RUN_COLUMNS, "")
        row.update(scenario="demo", planner="apfsa", seed=str(seed), reason="a, b\nc")
        rows.append(row)
    path = write_runs(tmp_path / "runs.csv", rows)
    assert read_runs(path) == rows
    summary = [{"scenario": "demo", "planner": "apfsa", "runs": 3, "success_rate": 2 / 3,
                "length_best_m": None}]  # fmt: skip
    text = write_summary(tmp_path / "summary.csv", summary).read_text()
    header, line = text.splitlines()
    assert header.split(",") == list(SUMMARY_COLUMNS)
    cells = dict(zip(SUMMARY_COLUMNS, line.split(","), strict=True))
    assert (cells["runs"], cells["success_rate"], cells["length_best_m"]) == ("3", "0.666667", "")
