"""One address rule (issue 10): every path that sets a platform address accepts and refuses
the same strings — the ``100`` codec, the shared state, the console's check, configuration."""

from __future__ import annotations

import pytest

from rx90tui.clock import SimulatedClock
from rx90tui.config import parse_config
from rx90tui.console.bridge import validate_platform
from rx90tui.core.events import EventBus
from rx90tui.core.state import DaemonState
from rx90tui.errors import ConfigError
from rx90tui.protocols.errors import BadLine
from rx90tui.protocols.p3_ihm import SetPlatform, parse_ihm_line
from tests.conftest import LineClient, wait_for

GOOD_HOSTS = ["tabasco", "satan", "127.0.0.1", "0.0.0.0", "my-host.lab.example", "a" * 29, "A1"]
BAD_HOSTS = [
    "",
    "a" * 30,
    "my_host",  # underscore: not RFC 1123 (was accepted by the state, the console, config)
    "tabasco.",  # trailing dot
    "-tabasco",
    "256.0.0.1",
    "010.0.0.1",  # leading zero: octal to inet_aton
    "123",
    "::1",  # no IPv6 in the original
    "host name",  # white space (was accepted by the state and config)
    " tabasco",  # was stripped by config, accepted by the state
    "tabasco\t",
    "hôte",
]


def accepted_by_each_path(host: str) -> dict[str, bool]:
    """Whether each of the four paths accepts ``host`` for platform 0 at port 5001."""
    verdict: dict[str, bool] = {}
    try:
        SetPlatform(0, 5001, host)
        verdict["codec"] = True
    except BadLine:
        verdict["codec"] = False
    state = DaemonState(EventBus(SimulatedClock()))
    try:
        state.set_platform(0, host, 5001, "test")
        verdict["state"] = True
    except ValueError:
        verdict["state"] = False
    try:
        validate_platform(0, host, 5001)
        verdict["console"] = True
    except ValueError:
        verdict["console"] = False
    try:
        parse_config({"platforms": {"opto": {"host": host, "port": 5001}}})
        verdict["config"] = True
    except ConfigError:
        verdict["config"] = False
    return verdict


@pytest.mark.parametrize("host", GOOD_HOSTS)
def test_every_path_accepts_the_same_hosts(host: str) -> None:
    assert accepted_by_each_path(host) == dict.fromkeys(
        ("codec", "state", "console", "config"), True
    )
    if host and not any(c.isspace() for c in host):
        assert parse_ihm_line(f"100 0 5001 {host}") == SetPlatform(0, 5001, host)


@pytest.mark.parametrize("host", BAD_HOSTS)
def test_every_path_refuses_the_same_hosts(host: str) -> None:
    assert accepted_by_each_path(host) == dict.fromkeys(
        ("codec", "state", "console", "config"), False
    )


@pytest.mark.parametrize(("number", "port"), [(5, 5001), (9, 5000), (-1, 5001), (0, 0), (0, 70000)])
def test_every_path_refuses_the_same_numbers_and_ports(number: int, port: int) -> None:
    with pytest.raises(BadLine):
        SetPlatform(number, port, "tabasco")
    with pytest.raises(ValueError):
        DaemonState(EventBus(SimulatedClock())).set_platform(number, "tabasco", port, "test")
    with pytest.raises(ValueError):
        validate_platform(number, "tabasco", port)


async def test_100_beyond_the_five_platforms_is_refused_over_the_legacy_port(
    daemon_factory,
) -> None:
    """``100 9 5000 host`` used to create a platform P9 that no panel showed."""
    d = await daemon_factory()
    c = await LineClient.connect(d.ihm_listener.port)
    await c.send("100 9 5000 host")
    await wait_for(lambda: d.state.rejected["ihm"] == 1, what="the line rejected")
    assert [p.number for p in d.state.platforms] == [0, 1, 2, 3, 4]
    assert await c.ask_states()  # the connection is kept
    await c.close()
