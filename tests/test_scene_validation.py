"""Field checks of the scene format: each error names the path, the value and the rule."""

from __future__ import annotations

from typing import Any

import pytest

from apfsa_mj.exceptions import SceneError
from apfsa_mj.scene.validation import (
    fields,
    fmt,
    json_object,
    non_negative,
    number,
    positive,
    required,
    vec3,
    vector,
)


@pytest.mark.parametrize(
    ("check", "value", "message"),
    [
        (number, True, "x: true must be a number"),
        (number, "1", 'x: "1" must be a number'),
        (number, float("nan"), "x: NaN must be finite"),
        (number, 1e400, "must be finite"),
        (positive, 0, "x: 0 must be > 0"),
        (non_negative, -0.5, "x: -0.5 must be >= 0"),
        (vec3, [1, 2], "x: [1, 2] must be a list of 3 numbers"),
        (json_object, [1], "x: [1] must be an object"),
    ],
)
def test_each_check_names_the_field_value_and_rule(check: Any, value: Any, message: str) -> None:
    with pytest.raises(SceneError) as info:
        check(value, "x")
    assert message in str(info.value)


def test_checks_return_floats() -> None:
    assert number(3, "x") == 3.0 and isinstance(number(3, "x"), float)
    assert positive(0.5, "x") == 0.5
    assert non_negative(0, "x") == 0.0
    assert vec3([1, 2, 3], "x") == (1.0, 2.0, 3.0)
    assert vector([1, 2], "x", 2) == (1.0, 2.0)


def test_nested_paths_name_the_element() -> None:
    with pytest.raises(SceneError, match=r"p\[1\]: null must be a number"):
        vec3([1, None, 3], "p")
    with pytest.raises(SceneError, match=r"a\.b: missing \(required\)"):
        required({}, "b", "a")
    with pytest.raises(SceneError, match=r"^b: missing"):
        required({}, "b", "")
    with pytest.raises(SceneError, match=r"s\.z: unknown field \(allowed: x, y\)"):
        fields({"x": 1, "z": 2}, "s", ("x", "y"))
    assert fields({"x": 1}, "s", ("x", "y")) == {"x": 1}
    assert required({"b": 2}, "b", "a") == 2


def test_long_values_are_shortened() -> None:
    text = fmt(list(range(100)))
    assert len(text) == 60 and text.endswith("...")
    assert fmt(object()).startswith("<object")
