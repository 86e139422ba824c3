"""Configuration: every key optional, shipped files valid, one clear message for a bad key."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from rx90tui.config import load_config, parse_config
from rx90tui.errors import ConfigError

ROOT = Path(__file__).resolve().parents[1]


def test_empty_file_gives_the_defaults(tmp_path: Path) -> None:
    path = tmp_path / "empty.toml"
    path.write_text("")
    cfg = load_config(path)
    assert cfg.platforms["ihm"] == ("127.0.0.1", 7031)
    assert cfg.platforms["dreams"] == ("127.0.0.1", 7032)
    assert cfg.daemon.telemetry_rate_hz == 50.0


def test_shipped_default_file_equals_the_built_in_defaults() -> None:
    shipped = load_config(ROOT / "config" / "rx90tui.toml")
    builtin = parse_config({})
    a, b = shipped.to_mapping(), builtin.to_mapping()
    a.pop("source"), b.pop("source")
    assert a == b


def test_lab_file_is_valid_and_listens_with_an_allow_list() -> None:
    lab = load_config(ROOT / "config" / "lab.toml")
    assert lab.platforms["souris"] == ("satan", 5003)
    assert lab.platforms["opto"] == ("tabasco", 5001)
    assert lab.platforms["ihm"][0] != "127.0.0.1"
    assert lab.daemon.ihm_allow


def test_a_file_with_only_ports_is_valid(tmp_path: Path) -> None:
    path = tmp_path / "ports.toml"
    path.write_text("[platforms.ihm]\nport = 17031\n[platforms.dreams]\nport = 17032\n")
    cfg = load_config(path)
    assert cfg.platforms["ihm"] == ("127.0.0.1", 17031)


@pytest.mark.parametrize(
    ("text", "key"),
    [
        ("[platforms.opto]\nport = 0\n", "platforms.opto.port"),  # 0 only for listeners
        ("[platforms.ihm]\nport = 70000\n", "platforms.ihm.port"),
        ("[platforms.opto]\nhost = 5\n", "platforms.opto.host"),
        ("[platforms.nowhere]\nport = 1\n", "platforms.nowhere"),
        ("[params]\nSiteM = 7\n", "params.SiteM"),
        ("[params]\nCoefDem = -1.0\n", "params.CoefDem"),
        ("[params]\nRX90_Stat = 1\n", "params.RX90_Stat"),
        ("[daemon]\ntelemetry_rate_hz = 0\n", "daemon.telemetry_rate_hz"),
        ("[daemon]\nihm_allow = ['not an ip']\n", "daemon.ihm_allow"),
        ("[daemon]\nstates_reply = 'some'\n", "daemon.states_reply"),
        ("[bogus]\n", "bogus"),
        ("[telemetry]\nunit = 'grad'\n", "telemetry.unit"),
        ("[teleop]\nwatchdog_s = -1\n", "teleop.watchdog_s"),
        ("[record]\nflush_interval_s = 5\n", "record.flush_interval_s"),
        ("not toml = = =\n", "(syntax)"),
    ],
)
def test_bad_file_names_the_key(tmp_path: Path, text: str, key: str) -> None:
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(ConfigError) as info:
        load_config(path)
    assert info.value.key.startswith(key)
    assert str(path) in str(info.value)


@pytest.mark.parametrize("before_command", [False, True])
def test_the_program_does_not_start_on_a_bad_file(tmp_path: Path, before_command: bool) -> None:
    path = tmp_path / "bad.toml"
    path.write_text("[params]\nSiteM = 9\n")
    args = (
        ["--config", str(path), "daemon"] if before_command else ["daemon", "--config", str(path)]
    )
    proc = subprocess.run(
        [sys.executable, "-m", "rx90tui", *args],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert proc.returncode == 2
    assert "params.SiteM" in proc.stderr and "configuration error" in proc.stderr


def test_missing_file_is_a_clear_error(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="cannot read"):
        load_config(tmp_path / "missing.toml")


@pytest.mark.parametrize(
    ("ihm", "dreams"),
    [
        ('host = "127.0.0.1"\nport = 27031', 'host = "127.0.0.1"\nport = 27031'),
        ('host = "0.0.0.0"\nport = 27031', 'host = "127.0.0.1"\nport = 27031'),
        ('host = "localhost"\nport = 27031', 'host = "127.0.0.1"\nport = 27031'),
    ],
)
def test_two_listeners_on_one_address_are_a_configuration_error(
    tmp_path: Path, ihm: str, dreams: str
) -> None:
    """It used to start and fail with "address already in use", pointing at another program."""
    path = tmp_path / "dup.toml"
    path.write_text(f"[platforms.ihm]\n{ihm}\n[platforms.dreams]\n{dreams}\n")
    proc = subprocess.run(
        [sys.executable, "-m", "rx90tui", "daemon", "--config", str(path)],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert proc.returncode == 2, proc.stderr
    assert "configuration error" in proc.stderr
    assert "platforms.ihm" in proc.stderr and "platforms.dreams" in proc.stderr
    assert "already in use" not in proc.stderr


def test_listeners_on_different_ports_or_any_free_port_are_fine() -> None:
    parse_config({"platforms": {"ihm": {"port": 0}, "dreams": {"port": 0}}})
    parse_config({"platforms": {"ihm": {"host": "0.0.0.0", "port": 7031}}})


@pytest.mark.parametrize(
    ("text", "key"),
    [
        ("[daemon]\nremote_listen = 1\n", "daemon.remote_listen"),
        ("[daemon]\nfirst_line_keeps_clutch = 'yes'\n", "daemon.first_line_keeps_clutch"),
        ("[daemon]\nhold_shows_as = 'red'\n", "daemon.hold_shows_as"),
        ("[platforms.opto]\nhost = 'my_host'\n", "platforms.opto.host"),
    ],
)
def test_new_daemon_keys_and_the_host_rule_name_the_key(
    tmp_path: Path, text: str, key: str
) -> None:
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(ConfigError) as info:
        load_config(path)
    assert info.value.key == key


@pytest.mark.parametrize(
    ("content", "key", "problem"),
    [
        (bytes(range(256)), "(file)", "not UTF-8: byte 0x80 on line 2; it holds NUL bytes"),
        ("[params]\nSiteM = 1\n".encode("utf-16"), "(file)", "it is UTF-16"),
        (
            ("[params]\nSusp = 0\nweird = " + "{ b = " * 500 + "1" + " }" * 500 + "\n").encode(),
            "weird",
            "nested too deep to read (line 3)",
        ),
        (b'[control]\ngroup = "nosuch-rx90"\n', "control.group", "no group 'nosuch-rx90'"),
    ],
    ids=["binary", "utf-16", "nested-500", "unknown-group"],
)
def test_an_unreadable_file_is_one_line_naming_the_file_and_the_key(
    tmp_path: Path, content: bytes, key: str, problem: str
) -> None:
    """Issue 18 point 5: a binary or UTF-16 file gave a UnicodeDecodeError traceback, inline
    tables 500 deep a RecursionError of 3,000 lines, and an unknown [control] group was found
    only once the daemon had bound its ports. Each is one line, exit 2, before anything runs."""
    path = tmp_path / "bad.toml"
    path.write_bytes(content)
    proc = subprocess.run(
        [sys.executable, "-m", "rx90tui", "daemon", "--config", str(path)],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert proc.returncode == 2, proc.stderr
    assert proc.stderr.count("\n") == 1, proc.stderr
    assert proc.stderr.startswith(f"rx90tui: configuration error: {path}: {key}: ")
    assert problem in proc.stderr
