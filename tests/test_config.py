"""Overrides of frozen configuration dataclasses (apfsa_mj.config)."""

from __future__ import annotations

from dataclasses import dataclass, field

import pytest

from apfsa_mj.config import apply_overrides, parse_assignments, require, setting_names
from apfsa_mj.exceptions import ConfigError


@dataclass(frozen=True)
class Inner:
    gain: float = 1.0
    window: int = 4
    enabled: bool = True

    def __post_init__(self) -> None:
        require(self.gain > 0, f"gain: {self.gain} must be > 0")


@dataclass(frozen=True)
class Outer:
    name: str = "a"
    rate_hz: float = 100.0
    inner: Inner = field(default_factory=Inner)


def test_a_top_level_setting_is_converted_to_the_field_type() -> None:
    out = apply_overrides(Outer(), {"rate_hz": "50"})
    assert out.rate_hz == 50.0 and isinstance(out.rate_hz, float)
    assert out.inner == Inner()


def test_a_dotted_path_sets_a_nested_field_and_leaves_the_original() -> None:
    base = Outer()
    out = apply_overrides(base, {"inner.gain": "0.4", "inner.window": 8.0})
    assert out.inner.gain == 0.4
    assert out.inner.window == 8 and isinstance(out.inner.window, int)
    assert out.inner.enabled is True
    assert base.inner.gain == 1.0  # frozen copies, the original is untouched


def test_a_mapping_sets_a_nested_group_like_a_json_section() -> None:
    out = apply_overrides(Outer(), {"inner": {"gain": 2, "enabled": "false"}, "name": "b"})
    assert out.inner == Inner(gain=2.0, enabled=False)
    assert out.name == "b"


def test_the_nested_dataclass_checks_its_own_values_with_the_full_path() -> None:
    with pytest.raises(ConfigError, match=r"gain: -1.0 must be > 0"):
        apply_overrides(Outer(), {"inner.gain": -1}, "flight")


@pytest.mark.parametrize(
    ("overrides", "message"),
    [
        (
            {"inner.nope": 1},
            r"^flight\.inner\.nope: unknown parameter \(known: enabled, gain, "
            r"window\)$",
        ),
        ({"nope.gain": 1}, r"^flight\.nope: unknown parameter"),
        (
            {"inner": 3},
            r"^flight\.inner: is a group of settings; set one of them as "
            r"inner\.NAME \(known: enabled, gain, window\)$",
        ),
        ({"rate_hz.x": 3}, r"^flight\.rate_hz: has no setting 'x'"),
        ({"inner.window": 2.5}, r"^flight\.inner\.window: 2\.5 must be an integer$"),
        ({"rate_hz": "fast"}, r"^flight\.rate_hz: 'fast' must be a number$"),
        ({"rate_hz": "inf"}, r"must be finite"),
        ({"inner.enabled": "maybe"}, r"must be true or false"),
    ],
)
def test_bad_overrides_name_the_full_path(overrides: dict[str, object], message: str) -> None:
    with pytest.raises(ConfigError, match=message):
        apply_overrides(Outer(), overrides, "flight")


def test_setting_names_lists_every_leaf_by_its_dotted_path() -> None:
    assert setting_names(Outer()) == [
        "inner.enabled",
        "inner.gain",
        "inner.window",
        "name",
        "rate_hz",
    ]


def test_every_listed_setting_of_the_flight_configuration_can_be_overridden() -> None:
    from apfsa_mj.flight.config import FlightConfig

    config = FlightConfig()
    names = setting_names(config)
    assert "guidance.position_filter_gain" in names and "gains.kp_xy" in names
    for name in names:  # the current value, as text, is accepted everywhere
        value = config
        for part in name.split("."):
            value = getattr(value, part)
        assert apply_overrides(config, {name: str(value)}) == config


def test_parse_assignments_splits_name_and_value() -> None:
    assert parse_assignments(["a=1", " guidance.min_speed = 0.4 "]) == {
        "a": "1",
        "guidance.min_speed": "0.4",
    }
    with pytest.raises(ConfigError, match=r"--flight-set 'x': expected NAME=VALUE"):
        parse_assignments(["x"], "--flight-set")
