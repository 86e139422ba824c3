"""DREAMS telemetry over real sockets: the exact P2 line, DREAMS_Stat, slow clients dropped."""

from __future__ import annotations

import asyncio
import re

import numpy as np

from rx90tui.clock import SimulatedClock
from rx90tui.core.events import JointsSampled
from rx90tui.protocols.p2_telemetry import parse_telemetry
from tests.conftest import LineClient, make_config, wait_for

LINE = re.compile(
    r"^TM TmPacket Telemetrie (-?\d+\.\d{6}) (-?\d+\.\d{6}), (-?\d+\.\d{6}), (-?\d+\.\d{6}), "
    r"(-?\d+\.\d{6}), (-?\d+\.\d{6}), (-?\d+\.\d{6});\n$"
)


async def test_telemetry_line_is_exactly_p2_and_time_starts_at_zero(daemon_factory) -> None:
    d = await daemon_factory(params={"DREAMS_Telem": 1})
    c = await LineClient.connect(d.dreams_listener.port)
    await wait_for(lambda: d.state["DREAMS_Stat"] == 1, what="DREAMS_Stat")
    lines = [await c.readline() for _ in range(5)]
    for line in lines:
        assert LINE.match(line), line
    t0, q = parse_telemetry(d.config.telemetry, lines[0])
    assert 0.0 <= t0 < 0.5  # seconds since the session's first sample
    np.testing.assert_allclose(q, d.motion.measured.q, atol=1e-5)
    times = [parse_telemetry(d.config.telemetry, line)[0] for line in lines]
    assert all(b > a for a, b in zip(times, times[1:], strict=False))
    await c.close()


async def test_telemetry_rate_follows_configuration(daemon_factory) -> None:
    """On the daemon's clock (simulated: a loaded machine's late wake-ups skip real ticks),
    one line every 1/telemetry_rate_hz, and each says its tick's time."""
    clock = SimulatedClock()
    d = await daemon_factory(
        make_config(params={"DREAMS_Telem": 1}, daemon={"telemetry_rate_hz": 100.0}),
        clock=clock,
    )
    c = await LineClient.connect(d.dreams_listener.port)
    lines: list[str] = []

    async def read() -> None:
        while len(lines) < 21:
            lines.append(await c.readline())

    reading = asyncio.ensure_future(read())
    assert await clock.run_until(reading.done, timeout=10.0)  # 10 s of the daemon's clock
    t = [parse_telemetry(d.config.telemetry, line)[0] for line in lines]
    assert np.allclose(np.diff(t), 0.01, atol=1e-6)  # one line per 10 ms, none skipped
    await c.close()


async def test_dreams_telem_gates_the_stream_and_stat_follows_connections(daemon_factory) -> None:
    d = await daemon_factory(params={"DREAMS_Telem": 0})
    c = await LineClient.connect(d.dreams_listener.port)
    await wait_for(lambda: d.state["DREAMS_Stat"] == 1)
    sent_before = d.telemetry_lines
    ticks = []
    d.bus.subscribe(ticks.append, {JointsSampled})  # one per telemetry tick
    await wait_for(lambda: len(ticks) >= 5, what="five telemetry ticks")
    assert d.telemetry_lines == sent_before  # nothing was sent in them
    d.state.set_params({"DREAMS_Telem": 1}, "console")
    assert (await c.readline()).startswith("TM TmPacket Telemetrie ")
    await c.close()
    await wait_for(lambda: d.state["DREAMS_Stat"] == 0, what="DREAMS_Stat back to 0")
    again = await LineClient.connect(d.dreams_listener.port)  # reconnect
    assert (await again.readline()).startswith("TM TmPacket")
    assert d.state["DREAMS_Stat"] == 1
    await again.close()


async def test_two_dreams_clients_both_receive(daemon_factory) -> None:
    d = await daemon_factory(params={"DREAMS_Telem": 1})
    a = await LineClient.connect(d.dreams_listener.port)
    b = await LineClient.connect(d.dreams_listener.port)
    assert LINE.match(await a.readline()) and LINE.match(await b.readline())
    await a.close(), await b.close()


async def test_a_client_that_stops_reading_is_dropped_and_others_continue(daemon_factory) -> None:
    cfg = make_config(
        params={"DREAMS_Telem": 1},
        daemon={"client_buffer_bytes": 4096, "telemetry_rate_hz": 1000.0},
    )
    d = await daemon_factory(cfg)
    # a client with a tiny receive buffer that never reads
    import socket

    sock = socket.socket()
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
    sock.setblocking(False)
    await asyncio.get_running_loop().sock_connect(sock, ("127.0.0.1", d.dreams_listener.port))
    good = await LineClient.connect(d.dreams_listener.port)
    await wait_for(
        lambda: d.dreams.telemetry.dropped_clients == 1, timeout=20, what="stalled client dropped"
    )
    assert LINE.match(await good.readline())
    assert len(d.dreams.telemetry.clients) == 1
    sock.close()
    await good.close()
