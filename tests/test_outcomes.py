"""End reasons (``apfsa_mj.outcomes``): the texts of plan.json and metrics.json, one set."""

from __future__ import annotations

import ast
from pathlib import Path

from apfsa_mj import outcomes

# The texts are part of the output formats (plan.json's reason, metrics.json's
# end_reason): other tools read them, so they must not change.
FORMAT = {
    "REACHED": "reached goal",
    "ENERGY_EXCEEDED": "energy budget exceeded",
    "STUCK": "stuck in local minimum",
    "BLOCKED": "next step would collide",
    "STEP_BUDGET": "step budget exhausted",
    "TEMPERATURE_EXHAUSTED": "SA temperature exhausted",
    "NO_PATH": "no path found",
    "TIME_BUDGET": "time budget exhausted",
    "COLLISION": "collision",
    "TERRAIN_COLLISION": "terrain collision",
    "NO_FLY": "no-fly violation",
    "LEFT_BOUNDS": "left bounds",
    "BELOW_FLOOR": "below minimum height",
    "TIME_LIMIT": "time limit",
    "DIVERGED": "simulation diverged",
    "INTERRUPTED": "interrupted",
    "MOVER_IN_THE_WAY": "moving sphere in the way",
}


def test_the_end_reason_texts_are_those_of_the_output_formats() -> None:
    defined = {name: value for name, value in vars(outcomes).items() if name.isupper()}
    assert defined == FORMAT
    assert len(set(defined.values())) == len(defined)  # no two reasons share a text
    assert outcomes.planner_stopped(outcomes.STUCK) == "planner: stuck in local minimum"
    assert outcomes.no_plan(outcomes.NO_PATH) == "no plan: no path found"


def test_no_other_module_defines_an_end_reason_of_its_own() -> None:
    """Every reason text is named once: no ``NAME = "reached goal"`` outside outcomes."""
    package = Path(outcomes.__file__).parent
    texts = set(FORMAT.values())
    found = []
    for path in sorted(package.rglob("*.py")):
        if path.name == "outcomes.py":
            continue
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Assign | ast.AnnAssign) and isinstance(
                node.value, ast.Constant
            ) and node.value.value in texts:
                found.append(f"{path.relative_to(package)}:{node.lineno}")
    assert found == []
