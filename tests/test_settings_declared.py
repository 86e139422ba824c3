"""Settings by declaration (issue 21): one generic parser, the same messages for every table —
the key, the value, what is allowed — and nothing half-applied."""

from __future__ import annotations

import dataclasses

import pytest

from rx90tui.errors import ConfigError
from rx90tui.robots.settings import RobotSettings
from rx90tui.settings_util import parse_table, setting


@dataclasses.dataclass(frozen=True)
class _Example:
    rate_hz: float = setting(50.0, lo=1.0, hi=1000.0, doc="how often")
    tries: int = setting(3, lo=1, hi=20, doc="how many")
    mode: str = setting("a", choices=("a", "b"), doc="which")
    name: str = setting("x", doc="a string")
    on: bool = setting(False, doc="a switch")


@pytest.mark.parametrize(
    ("table", "key", "words"),
    [
        ({"rate_hz": 0.5}, "ex.rate_hz", "within [1, 1000], got 0.5"),
        ({"rate_hz": "fast"}, "ex.rate_hz", "finite number"),
        ({"rate_hz": float("nan")}, "ex.rate_hz", "finite number"),
        ({"tries": 2.5}, "ex.tries", "integer"),
        ({"tries": True}, "ex.tries", "integer"),
        ({"mode": "c"}, "ex.mode", "one of a, b, got 'c'"),
        ({"name": 3}, "ex.name", "string"),
        ({"on": 1}, "ex.on", "true or false"),
        ({"nope": 1}, "ex.nope", "unknown key (known: mode, name, on, rate_hz, tries)"),
    ],
)
def test_every_bad_value_names_its_key_the_value_and_what_is_allowed(table, key, words) -> None:
    with pytest.raises(ConfigError) as caught:
        parse_table(_Example, "ex", table, "cell.toml")
    assert caught.value.key == key and words in str(caught.value)


def test_a_good_table_gives_the_values_and_the_defaults_for_the_rest() -> None:
    got = parse_table(_Example, "ex", {"rate_hz": 100, "mode": "b", "on": True}, None)
    assert got == _Example(rate_hz=100.0, mode="b", on=True)
    assert isinstance(got.rate_hz, float)


def test_every_robot_setting_is_declared_with_a_doc() -> None:
    for f in dataclasses.fields(RobotSettings):
        assert f.metadata.get("doc"), f"robot.{f.name} has no doc"
    with pytest.raises(ConfigError, match="robot.baud"):
        RobotSettings.from_mapping({"baud": 1234})
    with pytest.raises(ConfigError, match="robot.move_timeout_margin"):
        RobotSettings.from_mapping({"move_timeout_margin": 0.5})
