"""The README's Gymnasium example prints what the README says it prints."""

from __future__ import annotations

import contextlib
import io
import re
from pathlib import Path

README = Path(__file__).resolve().parent.parent / "README.md"


def _example() -> tuple[str, str]:
    """The first Python block of the README's Gymnasium section, and the line it prints."""
    text = README.read_text(encoding="utf-8")
    section = text[text.index("## Gymnasium environment"):]
    code = re.search(r"```python\n(.*?)```", section, re.S)
    printed = re.search(r"This prints `([^`]+)`", section)
    assert code is not None and printed is not None
    return code.group(1), printed.group(1)


def test_the_readme_s_environment_example_prints_what_the_readme_says() -> None:
    code, expected = _example()
    assert "GuidancePolicy" in code and "env.reset(seed=" in code  # the example itself
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        exec(compile(code, str(README), "exec"), {"__name__": "readme_example"})
    assert out.getvalue().strip() == expected
