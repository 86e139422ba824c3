"""The reconnecting client shared by the site client and the IGRIP mirror: why an attempt
failed (logged once, then rate-limited), and a stop() that ends the task even during connect."""

from __future__ import annotations

import asyncio
import contextlib
import errno
import logging

import pytest

from rx90tui.clock import SimulatedClock
from rx90tui.core.events import EventBus
from rx90tui.core.platforms import OPTO
from rx90tui.core.state import DaemonState
from rx90tui.net.reconnect import RETRY_LOG_INTERVAL_S
from rx90tui.net.site_client import SiteClient
from tests.conftest import SiteServer, free_port, wait_for


def site_client(port: int, clock: SimulatedClock, **kwargs) -> SiteClient:
    state = DaemonState(EventBus(clock))
    state.set_platform(OPTO, "127.0.0.1", port, "test")
    return SiteClient(
        state, clock, OPTO, on_sample=lambda *a: None, on_connection=lambda *a: None, **kwargs
    )


def warnings(caplog: pytest.LogCaptureFixture) -> list[str]:
    return [
        r.getMessage()
        for r in caplog.records
        if r.name == "rx90tui.site" and r.levelno == logging.WARNING
    ]


async def test_a_refused_site_is_reported_once_with_its_reason_then_rate_limited(caplog) -> None:
    caplog.set_level(logging.DEBUG, "rx90tui.site")
    clock = SimulatedClock()
    client = site_client(free_port(), clock, backoff_initial_s=0.1, backoff_max_s=1.0)
    client.start()
    await wait_for(lambda: client.attempts >= 1, what="a first attempt")
    assert client.state["Opto_Stat"] == -1
    assert warnings(caplog) == [
        f"site Opto {client.state.platforms[OPTO].address}: cannot connect: connection refused; "
        "retrying (every 1 s at most)"
    ]
    assert client.state.platforms[OPTO].last_message == "connect failed: connection refused"
    # retrying for just under the interval: many attempts, no more warnings
    while clock.now() < 1000.0 + RETRY_LOG_INTERVAL_S - 2:
        await clock.advance(0.5)
        await wait_for(lambda: clock.pending, what="the attempt done, the client sleeping")
    assert client.attempts > 20 and len(warnings(caplog)) == 1
    # past the interval: one reminder, counting the attempts it did not log
    await clock.run_until(lambda: len(warnings(caplog)) == 2, timeout=5, step=0.25)
    assert "still cannot connect: connection refused" in warnings(caplog)[1]
    site = await SiteServer().start(int(client.state.platforms[OPTO].port))
    await clock.run_until(lambda: client.connected, timeout=3, step=0.25)
    await wait_for(lambda: client.state["Opto_Stat"] == 1, what="reconnected")
    assert any("connected after" in r.getMessage() for r in caplog.records)
    await client.stop()
    await site.stop()


@pytest.mark.parametrize(
    ("error", "reason"),
    [
        (OSError(errno.EHOSTUNREACH, "No route to host"), "no route to host"),
        (OSError(errno.ENETUNREACH, "Network is unreachable"), "no route to host"),
        (ConnectionRefusedError(errno.ECONNREFUSED, "Connection refused"), "connection refused"),
        (None, "timed out after 0.05 s"),
    ],
)
async def test_the_reason_of_a_failed_attempt_is_said(caplog, error, reason) -> None:
    caplog.set_level(logging.INFO, "rx90tui.site")

    async def opener(host: str, port: int):
        if error is None:
            await asyncio.Event().wait()  # a connect that never completes: the timeout ends it
        raise error

    client = site_client(5001, SimulatedClock(), open_connection=opener, connect_timeout_s=0.05)
    client.start()
    await wait_for(lambda: warnings(caplog), what="the warning")
    assert f"cannot connect: {reason};" in warnings(caplog)[0]
    await asyncio.wait_for(client.stop(), 5)


async def test_stop_during_connect_ends_the_task() -> None:
    connecting = asyncio.Event()

    async def hanging(host: str, port: int):
        connecting.set()
        await asyncio.Event().wait()

    client = site_client(5001, SimulatedClock(), open_connection=hanging, connect_timeout_s=60)
    client.start()
    await wait_for(connecting.is_set, what="connecting")
    await asyncio.wait_for(client.stop(), 5)
    assert client.task is None and client.state["Opto_Stat"] == 0
    assert client.state["SockListen_Stat"] == 0


async def test_stop_ends_the_task_even_if_the_connect_swallows_the_cancel() -> None:
    """What Python 3.11's ``wait_for`` could do: the connect completes and the cancel is lost;
    the task must not go on to read the site (nor sleep) and leave stop() waiting forever."""
    site = await SiteServer().start()
    connecting = asyncio.Event()

    async def swallowing(host: str, port: int):
        connecting.set()
        with contextlib.suppress(asyncio.CancelledError):  # swallowed
            await asyncio.Event().wait()
        return await asyncio.open_connection("127.0.0.1", site.port)

    client = site_client(site.port, SimulatedClock(), open_connection=swallowing)
    client.start()
    await wait_for(connecting.is_set, what="connecting")
    await asyncio.wait_for(client.stop(), 5)
    assert client.task is None and not client.connected
    assert client.state["Opto_Stat"] == 0
    await site.stop()
