"""Settings by declaration (issue 21): one generic parser, the same messages for every table —
the key, the value, what is allowed — and nothing half-applied."""

from __future__ import annotations

import dataclasses
import typing

import pytest

from rx90tui.config import Config, parse_config
from rx90tui.errors import ConfigError
from rx90tui.robots.settings import RobotSettings
from rx90tui.settings_util import parse_table, setting

#: The tables declared setting by setting (``[params]``, ``[platforms]``, ``[telemetry]`` and
#: ``[igrip]`` are tables of another shape: the legacy fields, the addresses, the line format).
DECLARED = (
    "daemon", "demo", "arm", "teleop", "record", "optotrak", "robot", "foxglove", "control",
    "ros2", "scene",
)  # fmt: skip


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


def test_every_table_of_the_configuration_is_declared_setting_by_setting() -> None:
    """Issue 21: each setting of each table once, with its doc, parsed by the one function
    (no hand-written ``from_mapping`` ladder left), and every ``Config`` field typed."""
    config = parse_config({})
    tables = {name: getattr(config, name) for name in DECLARED}
    for section, settings in tables.items():
        for f in dataclasses.fields(settings):
            assert "doc" in f.metadata, f"[{section}] {f.name} is not declared with setting()"
            assert f.metadata["doc"], f"[{section}] {f.name} has no doc"
    hints = typing.get_type_hints(Config)
    assert not [name for name, hint in hints.items() if hint is typing.Any]


@pytest.mark.parametrize(
    ("section", "table", "key", "words"),
    [
        ("daemon", {"max_clients": 0}, "daemon.max_clients", "within 1..1024, got 0"),
        ("daemon", {"states_reply": "some"}, "daemon.states_reply", "one of states, all"),
        ("daemon", {"log_file": 3}, "daemon.log_file", "a file path (a string), got 3"),
        ("demo", {"site": "ihm"}, "demo.site", "one of opto, fob, souris, got 'ihm'"),
        ("demo", {"rate_hz": 0}, "demo.rate_hz", "within [1, 2000], got 0"),
        ("arm", {"tool_xyz_m": [0, 0]}, "arm.tool_xyz_m", "list of 3 numbers, got [0, 0]"),
        ("optotrak", {"max_rms_mm": 0}, "optotrak.max_rms_mm", "within [0.01, 50], got 0"),
        ("scene", {"tool_radius_m": 1}, "scene.tool_radius_m", "within [0, 0.5], got 1"),
        ("scene", {"shapes": []}, "scene.shapes", "unknown key (known: box, cylinder, plane"),
        ("ros2", {"tf_rate_hz": "fast"}, "ros2.tf_rate_hz", "finite number, got 'fast'"),
    ],
)
def test_each_migrated_table_names_the_file_the_key_the_value_and_what_is_allowed(
    section, table, key, words
) -> None:
    with pytest.raises(ConfigError) as caught:
        parse_config({section: table}, "cell.toml")
    assert caught.value.key == key and words in str(caught.value)
    assert str(caught.value).startswith("cell.toml: ")
