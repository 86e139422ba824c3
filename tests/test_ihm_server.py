"""The legacy IHM port over real sockets: 10 / 100 / 1000, bad lines, several clients."""

from __future__ import annotations

import asyncio
import contextlib
import logging

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from rx90tui.core.events import LineRejected, ParamChanged, StateChanged
from rx90tui.protocols.errors import BadLine
from rx90tui.protocols.lines import decode_line
from rx90tui.protocols.p3_ihm import AskStates, parse_ihm_line
from tests.conftest import LineClient, make_config, wait_for


async def test_1000_replies_the_eight_states(daemon_factory) -> None:
    d = await daemon_factory(params={"RobotRX90": 1})
    c = await LineClient.connect(d.ihm_listener.port)
    await wait_for(lambda: d.state["RX90_Stat"] == 1, what="robot up")
    reply = await c.ask_states()
    assert reply == [str(int(v)) for v in d.state.states()]
    assert len(reply) == 8 and reply[0] == "1"  # RX90_Stat
    await c.close()


async def test_1000_replies_all_nineteen_when_configured(daemon_factory) -> None:
    d = await daemon_factory(make_config(daemon={"states_reply": "all"}))
    c = await LineClient.connect(d.ihm_listener.port)
    reply = await c.ask_states()
    assert len(reply) == 19
    assert float(reply[9]) == d.state["CoefDem"]
    await c.close()


async def test_10_sets_parameters_and_is_logged_with_its_source(daemon_factory) -> None:
    d = await daemon_factory()
    events = []
    d.bus.subscribe(events.append, {ParamChanged})
    c = await LineClient.connect(d.ihm_listener.port)
    await c.send("10 1 0 3 1 0 1 1 0 0 0.5 0.25")
    await wait_for(lambda: d.state["Retard"] == 0.25, what="Retard applied")
    p = d.state.params()
    assert (p["IHM_Telem"], p["DREAMS_Telem"], p["ABS_POS"], p["ABS_ORI"], p["CoefDem"]) == (
        1,
        0,
        1,
        1,
        0.5,
    )
    assert all(e.source.startswith("ihm 127.0.0.1:") for e in events)
    await c.close()


async def test_10_with_19_values_ignores_the_states(daemon_factory) -> None:
    d = await daemon_factory()
    c = await LineClient.connect(d.ihm_listener.port)
    await c.send("10 0 1 3 1 0 0 0 1 0 1 0  1 1 1 1 1 1 1 1")
    await wait_for(lambda: d.state["Susp"] == 1)
    assert d.state["Opto_Stat"] == 0
    await c.close()


async def test_a_legacy_line_does_not_undo_another_front_end(daemon_factory) -> None:
    """SPEC §2.3: each connection applies only what it changed since its previous 10 line."""
    d = await daemon_factory()
    a = await LineClient.connect(d.ihm_listener.port)
    b = await LineClient.connect(d.ihm_listener.port)
    base = "10 0 1 3 1 0 0 0 {susp} 0 {coef} 0"
    await a.send(base.format(susp=0, coef=1))
    await b.send(base.format(susp=0, coef=1))
    await a.ask_states(), await b.ask_states()  # both lines processed
    d.state.set_params({"Retard": 0.5}, "console")  # the console changes Retard
    await a.send(base.format(susp=1, coef=1))  # A changes Susp only
    await b.send(base.format(susp=0, coef=2))  # B changes CoefDem only
    await a.ask_states(), await b.ask_states()
    assert d.state["Susp"] == 1 and d.state["CoefDem"] == 2.0 and d.state["Retard"] == 0.5
    await a.close(), await b.close()


BAD_LINES = [
    "7 1 2 3",  # unknown first token
    "10 0 1 3",  # wrong count
    "10 0 1 7 1 0 0 0 0 0 1 0",  # SiteM 7
    "10 0 1 3 1 0 0 0 0 0 nan 0",  # outside the number grammar
    "10 0 1 3 1 0 0 0 0 0 0x10 0",
    "10 2 1 3 1 0 0 0 0 0 1 0",  # flag 2
    "100 0 0 127.0.0.1",  # port 0
    "100 0 70000 127.0.0.1",  # port 70000
    "10000 0 0 0 0 0 0 0 -1",  # negative duration
    "1000 1",
    "",
]


async def test_bad_lines_are_rejected_whole_counted_and_the_connection_kept(daemon_factory) -> None:
    d = await daemon_factory()
    rejected = []
    d.bus.subscribe(rejected.append, {LineRejected})
    c = await LineClient.connect(d.ihm_listener.port)
    before = d.state.values()
    for line in BAD_LINES:
        await c.send(line)
    await c.send(b"10 0 1 3 1 0 0 0 0 0 1 \xe9\n")  # not ASCII
    await c.send(b"1" * 5000 + b"\n")  # over 4 KiB
    reply = await c.ask_states()  # the connection is still up and answers
    assert len(reply) == 8
    assert d.state.values() == before
    assert d.state.rejected["ihm"] == len(BAD_LINES) + 2
    assert all(e.source.startswith("ihm 127.0.0.1:") and e.payload.reason for e in rejected)
    await c.close()


async def test_crlf_tabs_and_trailing_blanks_are_accepted(daemon_factory) -> None:
    d = await daemon_factory()
    c = await LineClient.connect(d.ihm_listener.port)
    await c.send(b"10\t0  1 3 1 0 0 0 1 0 1.0 0   \r\n")
    await c.send(b"1000 \r\n")
    reply = (await c.readline()).split()
    assert len(reply) == 8 and d.state["Susp"] == 1 and d.state.rejected["ihm"] == 0
    await c.close()


async def test_ten_megabytes_without_newline_harm_no_one(daemon_factory) -> None:
    d = await daemon_factory()
    flood = await LineClient.connect(d.ihm_listener.port)
    other = await LineClient.connect(d.ihm_listener.port)
    chunk = b"9" * (1 << 20)
    for _ in range(10):
        flood.writer.write(chunk)
        await flood.writer.drain()
        assert len(await other.ask_states()) == 8  # the other client is served meanwhile
    await flood.send("")  # the end of the long line, then a good one
    await flood.send("10 0 1 3 1 0 0 0 1 0 1 0")
    assert len(await flood.ask_states()) == 8
    assert d.state["Susp"] == 1 and d.state.rejected["ihm"] == 1
    await flood.close(), await other.close()


async def test_two_clients_at_once_every_reply_reflects_a_whole_update(daemon_factory) -> None:
    d = await daemon_factory(make_config(daemon={"states_reply": "all"}))
    writer_client = await LineClient.connect(d.ihm_listener.port)
    reader_client = await LineClient.connect(d.ihm_listener.port)
    # the two lines differ in three fields at once; a reply must show one or the other whole
    lines = ["10 0 1 3 1 0 0 0 0 0 1 0", "10 0 1 3 1 0 1 1 1 0 2 0"]
    whole = {("0", "0", "0", "1"), ("1", "1", "1", "2")}

    async def hammer() -> None:
        for i in range(200):
            await writer_client.send(lines[i % 2])

    task = asyncio.ensure_future(hammer())
    replies = []
    while not task.done() or len(replies) < 20:
        r = await reader_client.ask_states()
        replies.append((r[5], r[6], r[7], r[9].rstrip(".0") or "0"))
    await task
    assert all(r in whole for r in replies), replies
    await writer_client.close(), await reader_client.close()


async def test_100_for_a_listener_reopens_it_and_keeps_open_connections(daemon_factory) -> None:
    from tests.conftest import free_port

    d = await daemon_factory()
    c = await LineClient.connect(d.ihm_listener.port)
    new_port = free_port()
    await c.send(f"100 3 {new_port} 127.0.0.1")
    await wait_for(lambda: d.ihm_listener.port == new_port, what="IHM listener moved")
    assert len(await c.ask_states()) == 8  # the open connection stays
    fresh = await LineClient.connect(new_port)
    assert len(await fresh.ask_states()) == 8
    await c.close(), await fresh.close()


async def test_allow_list_refuses_other_addresses(daemon_factory) -> None:
    d = await daemon_factory(make_config(daemon={"ihm_allow": ["10.99.0.0/16"]}))
    c = await LineClient.connect(d.ihm_listener.port)
    assert await asyncio.wait_for(c.reader.read(), 5) == b""  # closed at once
    await wait_for(lambda: d.ihm_listener.refused == 1)


printable = st.text(alphabet=st.characters(min_codepoint=1, max_codepoint=127), max_size=80)
mutated = st.builds(
    lambda base, i, ch: base[:i] + ch + base[i + 1 :],
    st.sampled_from(
        ["10 0 1 3 1 0 0 0 0 0 1 0", "100 0 5001 host", "1000", "10000 0 0 0 0 0 0 0 1"]
    ),
    st.integers(0, 20),
    st.sampled_from(["x", " ", "-", ".", "e", "9", "\t", "1e999", "nan", ""]),
)


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(lines=st.lists(st.one_of(printable, mutated), min_size=1, max_size=8))
def test_random_lines_never_break_the_server(lines) -> None:
    """Random and mutated lines: afterwards the daemon still answers 1000 correctly."""
    from rx90tui.daemon import Daemon

    async def check() -> None:
        d = Daemon(make_config(params={"SiteM": 3, "RobotRX90": 0}))
        await d.start()
        try:
            c = await LineClient.connect(d.ihm_listener.port)
            asks = 0
            for line in lines:
                data = line.replace("\n", " ").replace("\r", " ").encode("ascii", "replace")
                await c.send(data)
                with contextlib.suppress(BadLine):
                    asks += isinstance(parse_ihm_line(decode_line(data)), AskStates)
            for _ in range(asks):  # the replies to the random lines' own 1000s
                assert len((await c.readline()).split()) == 8
            reply = await c.ask_states()  # still answering, with a well-formed line
            assert len(reply) == 8 and all(v in ("-1", "0", "1") for v in reply)
            # the reply is exactly the states as they were at some instant while it was asked
            # (a selected site's connection attempts change them meanwhile)
            await wait_for(lambda: d.settled)
            seen = {tuple(str(int(v)) for v in d.state.states())}
            d.bus.subscribe(
                lambda _e: seen.add(tuple(str(int(v)) for v in d.state.states())), {StateChanged}
            )
            reply = await c.ask_states()
            assert tuple(reply) in seen
            await c.close()
        finally:
            await d.stop()

    asyncio.run(check())


async def test_connection_limit_refuses_the_extra_client_and_serves_the_others(
    daemon_factory,
) -> None:
    d = await daemon_factory(make_config(daemon={"max_clients": 2}))
    a = await LineClient.connect(d.ihm_listener.port)
    b = await LineClient.connect(d.ihm_listener.port)
    await wait_for(lambda: len(d.state.clients_of("ihm")) == 2)
    extra = await LineClient.connect(d.ihm_listener.port)
    assert await asyncio.wait_for(extra.reader.read(), 5) == b""  # closed at once
    assert d.ihm_listener.refused == 1
    assert len(await a.ask_states()) == 8 and len(await b.ask_states()) == 8
    await a.close()
    await wait_for(lambda: len(d.state.clients_of("ihm")) == 1)
    again = await LineClient.connect(d.ihm_listener.port)  # room again
    assert len(await again.ask_states()) == 8
    await b.close(), await again.close()


async def test_a_client_that_asks_and_never_reads_is_dropped(daemon_factory) -> None:
    import socket

    d = await daemon_factory(make_config(daemon={"client_buffer_bytes": 4096}))
    sock = socket.socket()
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
    sock.setblocking(False)
    loop = asyncio.get_running_loop()
    await loop.sock_connect(sock, ("127.0.0.1", d.ihm_listener.port))
    other = await LineClient.connect(d.ihm_listener.port)
    await wait_for(lambda: len(d.state.clients_of("ihm")) == 2)
    for _ in range(200):  # ~1 MB of requests whose replies are never read
        await loop.sock_sendall(sock, b"1000\n" * 1000)
        if len(d.state.clients_of("ihm")) == 1:
            break
    await wait_for(lambda: len(d.state.clients_of("ihm")) == 1, timeout=10, what="reader dropped")
    assert len(await other.ask_states()) == 8
    sock.close()
    await other.close()


@pytest.mark.parametrize("error", [ConnectionResetError, BrokenPipeError])
async def test_lines_sent_just_before_a_reset_are_still_read(error: type[OSError]) -> None:
    """A peer that sends a line and closes with our data unread is reset by its kernel;
    asyncio's ``read()`` then raises and drops what it had buffered, so the last request (a
    STOP) was lost, under load only. The line reader serves the buffered lines, then raises.
    When our write to it fails first (the console feed's next push), the error the reader
    gets is a broken pipe, not a reset: the same (test_attach's last action lost in CI)."""
    import asyncio

    from rx90tui.net.linereader import read_lines

    reader = asyncio.StreamReader()
    reader.feed_data(b"1000\n10 0 1 0 1 0 0 0 1 0 1 0\nhalf a li")
    reader.set_exception(error("reset by peer"))
    got = []
    with pytest.raises(error):
        async for line in read_lines(reader):
            got.append(line)
    assert got == [b"1000\n", b"10 0 1 0 1 0 0 0 1 0 1 0\n"]  # never the partial line


async def test_a_daemon_that_stops_with_clients_connected_logs_no_error(
    daemon_factory, caplog: pytest.LogCaptureFixture
) -> None:
    """Two Java IHMs and a DREAMS display still connected when the daemon stops: their
    connections close, and nothing is logged as an error (CPython 3.11 logged each cancelled
    connection task as an ``Exception in callback`` traceback)."""
    from tests.conftest import stop_daemon

    d = await daemon_factory()
    clients = [await LineClient.connect(d.ihm_listener.port) for _ in range(2)]
    clients.append(await LineClient.connect(d.dreams_listener.port))
    await clients[0].send("1000")
    await wait_for(lambda: len(d.ihm_listener._tasks) == 2, what="both IHM clients served")
    caplog.clear()
    with caplog.at_level(logging.WARNING):
        await stop_daemon(d)
        for client in clients:  # each sees its connection close
            await asyncio.wait_for(client.reader.read(), 5)
        await asyncio.sleep(0)  # the connection tasks' done-callbacks run
    errors = [r for r in caplog.records if r.levelno >= logging.ERROR]
    assert errors == [], [r.getMessage() for r in errors]
