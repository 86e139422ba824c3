"""Attached consoles (issue 13): the control socket, ``RemoteBridge``, ``rx90tui attach``.

Everything goes through a real UNIX socket: the daemon is a console hosting it in-process
(``DaemonBridge``) or the headless ``rx90tui daemon`` in a subprocess; the attached consoles
are the real Textual app driven by Pilot over a :class:`RemoteBridge`.
"""

from __future__ import annotations

import asyncio
import json
import logging
import os
import re
import signal
import socket
import stat
from collections.abc import AsyncIterator, Callable
from pathlib import Path
from typing import Any

import pytest
from textual.widgets import Static

from rx90tui.config import parse_config
from rx90tui.console.app import ConfirmQuit, ConsoleApp, ConsoleEnd, create_app
from rx90tui.console.bridge import BridgeError, DaemonBridge
from rx90tui.console.remote import RemoteBridge
from rx90tui.control.server import ControlSocketError
from rx90tui.core.holds import OPERATOR_STOP, TERMINAL_LOST
from tests.conftest import free_port
from tests.procs import Program, ports_config

NARROW = (80, 24)


def make_config(
    sock: Path,
    params: dict[str, Any] | None = None,
    record: dict[str, Any] | None = None,
    teleop: dict[str, Any] | None = None,
    **control: Any,
):
    return parse_config(
        {
            "record": record or {},
            "teleop": teleop or {},
            "platforms": {
                name: {"port": free_port()} for name in ("ihm", "dreams", "opto", "fob", "souris")
            },
            "igrip": {"port": free_port()},
            "params": params or {},
            "control": {"socket": str(sock), **control},
        }
    )


async def until(predicate: Callable[[], Any], timeout: float = 5.0, what: str = "condition") -> Any:
    loop = asyncio.get_running_loop()
    end = loop.time() + timeout
    while True:
        value = predicate()
        if value:
            return value
        if loop.time() > end:
            raise AssertionError(f"timed out waiting for {what}")
        await asyncio.sleep(0.01)


@pytest.fixture(autouse=True)
def no_idle_wait(monkeypatch: pytest.MonkeyPatch) -> None:
    """Pilot's idle wait never ends while a daemon thread runs (see test_console.py)."""

    async def yield_briefly(min_sleep: float = 0.0, max_sleep: float = 0.0) -> None:
        for _ in range(3):
            await asyncio.sleep(0.002)

    monkeypatch.setattr("textual.pilot.wait_for_idle", yield_briefly)
    monkeypatch.setattr("textual.app.wait_for_idle", yield_briefly)


@pytest.fixture
def sock(own_control_socket: str) -> Path:
    return Path(own_control_socket) / "c.sock"


@pytest.fixture
async def started() -> AsyncIterator[Callable[..., Any]]:
    """Start bridges of either kind; stop them (attached ones first) after the test."""
    bridges: list[Any] = []

    async def start(bridge: Any) -> Any:
        await asyncio.to_thread(bridge.start)
        bridges.append(bridge)
        return bridge

    yield start
    for bridge in reversed(bridges):
        await asyncio.to_thread(bridge.stop, "test over")


def text_of(app: ConsoleApp, selector: str) -> str:
    return str(app.query_one(selector, Static).render())


class Raw:
    """A raw client of the control socket: what a buggy or hostile local program sends."""

    def __init__(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        self.reader, self.writer = reader, writer

    @classmethod
    async def connect(cls, path: Path) -> Raw:
        reader, writer = await asyncio.open_unix_connection(str(path), limit=1 << 24)
        return cls(reader, writer)

    def send(self, data: bytes | dict[str, Any]) -> None:
        self.writer.write(data if isinstance(data, bytes) else json.dumps(data).encode() + b"\n")

    async def next(self, kind: str, timeout: float = 5.0) -> dict[str, Any]:
        """The next message of type ``kind`` (skipping the stream)."""
        async with asyncio.timeout(timeout):
            while True:
                line = await self.reader.readline()
                assert line, f"the daemon closed the connection before a {kind!r}"
                message = json.loads(line)
                if message["t"] == kind:
                    return message

    async def close(self) -> None:
        self.writer.close()


# -- the socket ------------------------------------------------------------------------------
async def test_the_socket_is_the_owners_only_and_a_second_daemon_refuses_it(
    started, sock: Path
) -> None:
    host = await started(DaemonBridge(make_config(sock)))
    mode = sock.stat().st_mode
    assert stat.S_ISSOCK(mode) and stat.S_IMODE(mode) == 0o600
    second = DaemonBridge(make_config(sock))
    with pytest.raises(BridgeError, match=r"control socket .* is in use: another daemon"):
        await asyncio.to_thread(second.start)
    assert host.running and sock.exists()  # the first one is untouched
    await asyncio.to_thread(host.stop, "test over")
    assert not sock.exists()  # removed by the daemon that made it


async def test_a_stale_socket_is_replaced_and_a_file_is_not(started, sock: Path) -> None:
    stale = socket.socket(socket.AF_UNIX)
    stale.bind(str(sock))
    stale.close()  # a daemon that died: the file stays, nobody listens
    await started(DaemonBridge(make_config(sock)))
    bridge = await started(RemoteBridge(make_config(sock), sock))
    assert bridge.running
    other = sock.with_name("plain")
    other.write_text("not a socket")
    with pytest.raises(ControlSocketError, match="not a socket"):
        from rx90tui.control.server import check_socket_free

        check_socket_free(other)
    assert other.read_text() == "not a socket"


async def test_attaching_where_no_daemon_runs_says_so(sock: Path) -> None:
    bridge = RemoteBridge(make_config(sock), sock)
    with pytest.raises(BridgeError, match=r"no daemon at .*c\.sock"):
        await asyncio.to_thread(bridge.start)


async def test_bad_input_is_answered_counted_and_harmless(started, sock: Path) -> None:
    host = await started(DaemonBridge(make_config(sock)))
    server = host.session.control
    raw = await Raw.connect(sock)
    raw.send({"t": "do", "id": 1, "op": "operator_stop"})  # before hello
    assert "hello" in (await raw.next("error"))["error"]
    raw.send({"t": "hello", "name": "raw\x1b[31m", "read_only": False})
    welcome = await raw.next("welcome")
    assert welcome["name"].startswith("raw[31m pid ")  # control characters never reach the log
    raw.send(b"\xff\xfe garbage\n")
    assert "UTF-8" in (await raw.next("error"))["error"]
    raw.send(b"[1, 2]\n")
    assert "object" in (await raw.next("error"))["error"]
    raw.send(b"x" * 200_000 + b"\n")
    assert "longer than" in (await raw.next("error"))["error"]
    raw.send({"t": "do", "id": 2, "op": "shutdown_everything"})
    assert "unknown action" in (await raw.next("error"))["error"]
    raw.send({"t": "do", "id": 3, "op": "set_param", "args": {"name": "SiteM", "value": 7}})
    done = await raw.next("done")
    assert done == {"t": "done", "id": 3, "ok": False, "error": done["error"]}
    assert "SiteM must be one of" in done["error"]
    raw.send({"t": "do", "id": 4, "op": "move", "args": {"kind": 0, "values": [1, 2]}})
    assert not (await raw.next("done"))["ok"]
    assert host.daemon.state["SiteM"] == 3 and server.rejected == 5
    # the connection is still up and acts normally
    raw.send({"t": "do", "id": 5, "op": "set_param", "args": {"name": "Susp", "value": 1}})
    assert (await raw.next("done"))["result"] == {"Susp": 1}
    assert host.daemon.state["Susp"] == 1
    assert any("bad line" in line.message and "raw" in line.message for line in host.log_since(0))
    # a client that disconnects mid-action: the action is done, nobody is hurt
    raw.send({"t": "do", "id": 6, "op": "set_param", "args": {"name": "Susp", "value": 0}})
    await raw.close()
    await until(lambda: host.daemon.state["Susp"] == 0, what="the last action applied")
    await until(lambda: not server.consoles, what="the connection forgotten")
    assert host.running


async def test_deep_nesting_and_huge_numbers_are_answered_as_bad_lines(
    started, sock: Path, caplog: pytest.LogCaptureFixture
) -> None:
    """Issue 18 point 2: 20,000 ``[``, 5,000 ``{`` inside a hello and a 5,000-digit ``id``
    made the decoder raise (RecursionError, ValueError): the connection was dropped without a
    reply and the daemon logged a traceback. Each is an error line; the connection stays up."""
    host = await started(DaemonBridge(make_config(sock)))
    server = host.session.control
    raw = await Raw.connect(sock)
    raw.send(b'{"t": "hello", "name": ' + b'{"n": ' * 5000 + b"0" + b"}" * 5000 + b"}\n")
    assert "nested 5001 deep" in (await raw.next("error"))["error"]
    raw.send({"t": "hello", "name": "deep", "read_only": False})
    await raw.next("welcome")
    raw.send(b"[" * 20_000 + b"]" * 20_000 + b"\n")
    assert "nested 20000 deep" in (await raw.next("error"))["error"]
    raw.send(b'{"t": "do", "id": ' + b"7" * 5000 + b', "op": "operator_stop"}\n')
    assert "number of 5000 characters" in (await raw.next("error"))["error"]
    raw.send(b'{"t": "do", "id": 1, "op": "set_param", "args": {"name": "Susp", "value": 1e999}}\n')
    assert "out of range" in (await raw.next("error"))["error"]
    raw.send(b'{"t": "do", "id": 2, "op": "set_param", "args": {"name": "Susp", "value": NaN}}\n')
    assert "NaN is not a number" in (await raw.next("error"))["error"]
    # brackets inside strings are text, not nesting
    raw.send({"t": "do", "id": 3, "op": "note", "args": {"message": "[" * 100}})
    assert (await raw.next("done"))["ok"]
    raw.send({"t": "do", "id": 4, "op": "set_param", "args": {"name": "Susp", "value": 1}})
    assert (await raw.next("done"))["result"] == {"Susp": 1}
    assert server.rejected == 5 and host.running
    assert not [r for r in caplog.records if r.exc_info], "a traceback was logged"
    await raw.close()


async def test_a_request_pipelined_with_the_hello_is_answered(started, sock: Path) -> None:
    """Issue 21 fault 4: ``hello`` and a request in one write; the request was lost (the hello
    and the requests each had their own line reader, the first one's buffer dropped)."""
    host = await started(DaemonBridge(make_config(sock)))
    raw = await Raw.connect(sock)
    hello = {"t": "hello", "name": "eager", "read_only": False}
    stop = {"t": "do", "id": 1, "op": "operator_stop"}
    raw.send(json.dumps(hello).encode() + b"\n" + json.dumps(stop).encode() + b"\n")
    await raw.next("welcome")
    done = await raw.next("done")
    assert done["id"] == 1 and done["ok"], done
    assert any(h.name == OPERATOR_STOP for h in host.daemon.state.holds.latched)
    await raw.close()


async def test_observers_never_take_an_operators_slot(started, sock: Path) -> None:
    """Issue 18 point 1: eight read-only tabs filled the eight console slots and the operator's
    own ``rx90tui attach`` was refused, with no STOP. Observers have their own limit."""
    host = await started(DaemonBridge(make_config(sock, max_clients=2, max_observers=2)))
    server = host.session.control
    for n in range(2):
        await started(RemoteBridge(host.config, sock, read_only=True, name=f"viewer {n}"))
    extra = RemoteBridge(host.config, sock, read_only=True, name="viewer 3")
    with pytest.raises(BridgeError, match=r"limit of 2 read-only consoles \(observers\)"):
        await asyncio.to_thread(extra.start)
    # the observers are full, the operators' slots are not: STOP is reachable
    operator = await started(RemoteBridge(host.config, sock, name="operator"))
    await asyncio.to_thread(lambda: operator.operator_stop().result(5))
    assert any(h.name == OPERATOR_STOP for h in host.daemon.state.holds.latched)
    await started(RemoteBridge(host.config, sock, name="second"))
    third = RemoteBridge(host.config, sock, name="third")
    with pytest.raises(BridgeError, match="limit of 2 read-write consoles"):
        await asyncio.to_thread(third.start)
    assert server.count(read_only=True) == 2 and server.count(read_only=False) == 2
    assert server.refused_connections == 2
    assert any("refused a console (viewer 3 pid" in line.message for line in host.log_since(0))


async def test_a_console_that_never_reads_is_dropped_and_the_others_carry_on(
    started, sock: Path
) -> None:
    host = await started(DaemonBridge(make_config(sock, client_buffer_bytes=16 * 1024)))
    reader = await started(RemoteBridge(host.config, sock))
    stuck = socket.socket(socket.AF_UNIX)  # a plain socket: nothing reads it in the background
    stuck.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
    stuck.connect(str(sock))
    stuck.sendall(b'{"t": "hello", "name": "stuck"}\n')
    server = host.session.control
    await until(lambda: len(server.consoles) == 2, what="both attached")
    # The stuck one never reads: its unsent data grows past the limit, and it is dropped.
    await until(lambda: server.outbox.dropped_clients == 1, timeout=30, what="stuck dropped")
    version = host.snapshot().version
    await asyncio.to_thread(lambda: reader.set_param("Susp", 1).result(5))
    await until(
        lambda: reader.snapshot().version > version and reader.snapshot().fields["Susp"] == 1,
        what="the reading console still follows",
    )
    stuck.close()


async def test_a_recording_from_an_attached_console_goes_to_the_sessions_directory(
    started, sock: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Issue 18 point 8: a recording started from an attached console went into the daemon's
    working directory (a checkout, or ``/`` under systemd), the panel showed a bare name and
    ``k`` could not find it. It goes into ``[record] directory``; the console shows the
    absolute path, and calibrating opens that file."""
    from textual.widgets import Input

    from rx90tui.console.calibrate import CalibrateModal

    monkeypatch.chdir(tmp_path)  # the daemon's working directory: not where the file goes
    sessions = tmp_path / "lab" / "sessions"  # made when the first recording starts
    host = await started(DaemonBridge(make_config(sock, record={"directory": str(sessions)})))
    remote = await started(RemoteBridge(host.config, sock, name="rec"))
    app = create_app(remote, handle_signals=False)
    async with app.run_test(size=NARROW) as pilot:
        await pilot.press("7")
        app.query_one("#record-path", Input).value = "run1.jsonl"
        await pilot.press("r")
        await until(lambda: "● REC" in text_of(app, "#status-line"), what="recording")
        await until(
            lambda: str(sessions / "run1.jsonl") in text_of(app, "#record-status"),
            what=f"the absolute path shown: {text_of(app, '#record-status')!r}",
        )
        await pilot.press("k")  # calibrate: stops the recording, opens its file
        modal = await until(
            lambda: isinstance(app.screen, CalibrateModal) and app.screen, what="calibrate"
        )
        assert modal.session == str(sessions / "run1.jsonl")
        await until(lambda: modal.query("#calibrate-title"), timeout=10, what="modal drawn")
        await pilot.press("escape")
        await until(lambda: not isinstance(app.screen, CalibrateModal), what="modal closed")
    assert (sessions / "run1.jsonl").stat().st_size > 0
    assert not (tmp_path / "run1.jsonl").exists()
    # a recording with no name typed: named after its start, in the same directory
    file = await asyncio.to_thread(lambda: remote.start_recording(None).result(5))
    assert Path(file).parent == sessions and Path(file).name.startswith("session-")
    await asyncio.to_thread(lambda: remote.stop_recording().result(5))


# -- the consoles ----------------------------------------------------------------------------
async def test_two_attached_consoles_and_a_read_only_one_see_each_change(
    started, sock: Path
) -> None:
    """One hosting console's daemon; two attached consoles (one read-only) and the legacy IHM
    port change things at once; every console shows every change within one refresh of the
    snapshot that carries it (the daemon sends a snapshot at each change: no wall clock is
    read here, a loaded machine only slows the refreshes down)."""
    host = await started(DaemonBridge(make_config(sock, {"Susp": 0})))
    state = host.daemon.state
    left = await started(RemoteBridge(host.config, sock, name="left"))
    right = await started(RemoteBridge(host.config, sock, name="right"))
    watcher = await started(RemoteBridge(host.config, sock, read_only=True, name="watch"))
    reader, writer = await asyncio.open_connection("127.0.0.1", host.daemon.ihm_listener.port)
    a = create_app(left, handle_signals=False)
    b = create_app(watcher, handle_signals=False)
    a_refreshes, b_refreshes = counting_refreshes(a), counting_refreshes(b)

    async def both_show_within_one_refresh() -> tuple[str, str]:
        version = host.snapshot().version
        return (
            await shown_after_the_next_refresh(a, left, version, a_refreshes),
            await shown_after_the_next_refresh(b, watcher, version, b_refreshes),
        )

    async with a.run_test(size=NARROW) as pa, b.run_test(size=NARROW) as pb:
        await until(lambda: "closed" in text_of(a, "#status-line"), what="a drawn")
        await until(lambda: "closed" in text_of(b, "#status-line"), what="b drawn")
        # the clutch from the left console: both consoles show it at their next refresh
        await pa.press("f8")
        await until(lambda: state["Susp"] == 1, what="clutch applied")
        await until(lambda: host.snapshot().fields.get("Susp") == 1, what="the clutch's snapshot")
        shown_a, shown_b = await both_show_within_one_refresh()
        assert "OPEN" in shown_a and "OPEN" in shown_b
        # the legacy side at the same time: SiteM 0 (and Susp 0 again)
        writer.write(b"10 0 1 0 1 0 0 0 0 0 1 0\n")
        await until(lambda: state["SiteM"] == 0, what="the IHM's line applied")
        await until(lambda: host.snapshot().fields.get("SiteM") == 0, what="the IHM's snapshot")
        shown_a, shown_b = await both_show_within_one_refresh()
        assert "site Opto" in shown_a and "site Opto" in shown_b
        # the right console (no UI) acts too; the left one's STOP, then its clear
        await asyncio.to_thread(lambda: right.set_param("CoefDem", 2).result(5))
        await pa.press("f9")
        await until(lambda: state.holds.get(OPERATOR_STOP), what="stop from an attached console")
        assert state.holds.get(OPERATOR_STOP).source.startswith("console left pid ")
        await until(lambda: "HOLD operator_stop" in text_of(b, "#status-line"), what="b sees")
        # the read-only console refuses every action, STOP included, and says why
        await pb.press("f10")
        await pb.press("f8")
        await pb.press("f9")
        await until(lambda: len(b._notifications) >= 3, what="three refusals shown")
        assert all("read-only" in n.message for n in b._notifications)
        assert state.holds.get(OPERATOR_STOP) and state["Susp"] == 0
        await pa.press("f10")
        await until(lambda: not state.holds.get(OPERATOR_STOP), what="cleared from the left")
    # the daemon's log says which console did what
    messages = [line.message for line in host.log_since(0)]
    assert any("console left pid" in m and "operator_stop" in m for m in messages)
    assert any("console right pid" in m and "CoefDem" in m for m in messages)
    assert any("watch pid" in m and "attached (read-only)" in m for m in messages)
    writer.close()


async def test_a_read_only_console_says_so_and_greys_what_it_cannot_do(started, sock: Path) -> None:
    """Issue 18 point 9: a read-only console looked exactly like a full one (STOP, Clutch,
    Clear and Toggle offered), and after a refused toggle its outcome line said "toggle
    DREAMS_Telem sent" for good. It says READ-ONLY in the status line and the title, greys
    the actions, and says "refused: read-only" where the outcome is shown."""
    from rx90tui.console.keybar import KeyBar

    host = await started(DaemonBridge(make_config(sock)))
    watcher = await started(RemoteBridge(host.config, sock, read_only=True, name="watch"))
    app = create_app(watcher, handle_signals=False)
    async with app.run_test(size=NARROW) as pilot:
        await until(lambda: "READ-ONLY" in text_of(app, "#status-line"), what="READ-ONLY")
        assert text_of(app, "#status-line").startswith(" READ-ONLY ")
        assert "READ-ONLY" in app.title and "READ-ONLY" in app.sub_title
        keybar = app.query_one(KeyBar)
        enabled = {key: on for key, _shown, _d, on, _g in keybar.entries()}
        assert enabled["f8"] is enabled["f9"] is enabled["f10"] is enabled["d"] is False
        assert enabled["2"] is True  # showing another panel is no action on the cell
        before = host.daemon.state["DREAMS_Telem"]
        await pilot.press("1", "d")  # Parameters: toggle DREAMS_Telem
        await until(
            lambda: text_of(app, "#param-message").startswith("refused: read-only"),
            what=f"the refusal on the outcome line: {text_of(app, '#param-message')!r}",
        )
        assert host.daemon.state["DREAMS_Telem"] == before
    # a console that may act shows none of it
    operator = await started(RemoteBridge(host.config, sock, name="operator"))
    app = create_app(operator, handle_signals=False)
    async with app.run_test(size=NARROW):
        await until(lambda: "clutch" in text_of(app, "#status-line"), what="a status line")
        assert "READ-ONLY" not in text_of(app, "#status-line") + app.title
        enabled = {key: on for key, _shown, _d, on, _g in app.query_one(KeyBar).entries()}
        assert enabled["f9"] is True


def counting_refreshes(app: ConsoleApp) -> Callable[[], int]:
    """Count the console's UI refreshes (its 10 Hz redraw); returns the counter's reader.
    Set before the app runs: its timer takes the method then."""
    count = 0
    refresh = app.refresh_view

    def counted() -> None:
        nonlocal count
        refresh()
        count += 1

    app.refresh_view = counted  # type: ignore[method-assign]
    return lambda: count


async def shown_after_the_next_refresh(
    app: ConsoleApp, bridge: RemoteBridge, version: int, refreshes: Callable[[], int]
) -> str:
    """The status line once the console holds a snapshot of at least ``version`` and has
    redrawn once since: what the operator sees "within one refresh" of that change."""
    await until(lambda: bridge.snapshot().version >= version, what="the snapshot arrived")
    seen = refreshes()
    await until(lambda: refreshes() > seen, what="one refresh")
    return text_of(app, "#status-line")


async def test_held_never_outlives_the_hold_on_an_attached_console(started, sock: Path) -> None:
    """Issue 18 point 6: with the demo engaged, ``s``, ``x``, ``s`` within a second, then
    ``x``, on an attached console: the status line kept "HELD ×2 latched hold
    (operator_stop…)" for about 3 s while the arm was already following. It leaves HELD and
    the hold within one refresh of the clear. The same with STOP during recurring holds (the
    jump rule at CoefDem 100 trips on nearly every sample): the count ends at the STOP."""
    # (a loaded machine's demo samples can come over 100 ms apart: no watchdog hold here)
    host = await started(DaemonBridge(make_config(sock, teleop={"watchdog_s": 5.0}), demo=True))
    state = host.daemon.state
    bridge = await started(RemoteBridge(host.config, sock, name="operator"))
    app = create_app(bridge, handle_signals=False)
    refreshes = counting_refreshes(app)
    async with app.run_test(size=NARROW) as pilot:
        await until(
            lambda: text_of(app, "#status-line").startswith(" ENGAGED "),
            timeout=20,
            what="the demo engaged",
        )
        await pilot.press("s")
        await until(lambda: state.holds.get(OPERATOR_STOP), what="the first STOP")
        await pilot.press("x")
        await until(lambda: not state.holds.get(OPERATOR_STOP), what="the first clear")
        await pilot.press("s")
        await until(lambda: state.holds.get(OPERATOR_STOP), what="the second STOP")
        await until(lambda: "HOLD operator_stop" in text_of(app, "#status-line"), what="HOLD")
        await pilot.press("x")
        await until(lambda: not state.holds.get(OPERATOR_STOP), what="the second clear")
        await until(lambda: not host.snapshot().holds, what="the clear's snapshot")
        line = await shown_after_the_next_refresh(app, bridge, host.snapshot().version, refreshes)
        assert "HELD" not in line and "HOLD" not in line, line
        await until(lambda: state.teleop.status == "engaged", what="following again")
        # recurring holds (HELD ×N), then STOP: the line is the STOP's at once
        await asyncio.to_thread(lambda: bridge.set_param("CoefDem", 100).result(5))
        await until(lambda: "HELD ×" in text_of(app, "#status-line"), timeout=15, what="HELD ×N")
        await pilot.press("s")
        await until(lambda: state.holds.get(OPERATOR_STOP), what="STOP while HELD")
        await until(lambda: host.snapshot().holds, what="the STOP's snapshot")
        line = await shown_after_the_next_refresh(app, bridge, host.snapshot().version, refreshes)
        assert "HELD" not in line and "HOLD operator_stop" in line, line
        await asyncio.to_thread(lambda: bridge.set_param("CoefDem", 1).result(5))
        await pilot.press("x")
        await until(lambda: not state.holds.get(OPERATOR_STOP), what="the clear")
        await until(lambda: not host.snapshot().holds, what="the clear's snapshot")
        line = await shown_after_the_next_refresh(app, bridge, host.snapshot().version, refreshes)
        assert "HELD" not in line and "HOLD" not in line, line


async def test_an_attached_consoles_quit_and_hangup_leave_the_daemon_running(
    started, sock: Path
) -> None:
    host = await started(DaemonBridge(make_config(sock)))
    bridge = await started(RemoteBridge(host.config, sock))
    app = create_app(bridge, handle_signals=False)
    async with app.run_test(size=NARROW) as pilot:
        await pilot.press("q")
        await until(lambda: isinstance(app.screen, ConfirmQuit), what="the quit dialog")
        dialog = str(app.screen.query_one(Static).render())
        assert "the daemon keeps running" in dialog and "stops with it" not in dialog
        await pilot.press("y")
        await until(lambda: not app.is_running, what="quit")
    await asyncio.to_thread(bridge.stop, app.exit_reason)
    assert host.running and host.snapshot().running and not host.daemon.state.holds.active
    # a hang-up of an attached console: no hold (the hosting console's rule does not apply)
    again = await started(RemoteBridge(host.config, sock))
    app = create_app(again, handle_signals=False)
    async with app.run_test(size=NARROW):
        app.terminal_lost("SIGHUP")
    await until(lambda: not host.session.control.consoles, what="detached")
    assert host.daemon.state.holds.get(TERMINAL_LOST) is None
    assert not host.daemon.state.holds.active and host.running


async def test_an_attached_console_says_the_daemon_is_gone_and_attaches_again(
    started, sock: Path
) -> None:
    """Issue 18 point 12: attached consoles kept saying "the daemon keeps running" after it
    stopped, and did not attach again when a daemon came back. The console says so in the
    status line, the title, an action's outcome and the quit dialog, waits, and attaches
    again by itself (on a backoff) once a daemon answers on the same socket."""
    config = make_config(sock)
    first = DaemonBridge(config)
    await asyncio.to_thread(first.start)
    bridge = await started(RemoteBridge(config, sock, name="operator"))
    app = create_app(bridge, handle_signals=False)
    async with app.run_test(size=NARROW) as pilot:
        await until(lambda: "clutch" in text_of(app, "#status-line"), what="attached")
        await asyncio.to_thread(first.stop, "maintenance")
        await until(lambda: bridge.gone, what="the console knows")
        assert "the daemon stopped (" in bridge.gone and "waiting" in bridge.gone
        await until(lambda: "DAEMON GONE" in text_of(app, "#status-line"), what="the line")
        assert "waiting to attach again" in text_of(app, "#status-line")
        assert "DAEMON GONE" in app.sub_title
        await pilot.press("f8")  # an action's outcome says why nothing happened
        await until(lambda: app._notifications, what="the refusal")
        assert "waiting to attach again" in list(app._notifications)[-1].message
        await pilot.press("q")
        await until(lambda: isinstance(app.screen, ConfirmQuit), what="the quit dialog")
        dialog = str(app.screen.query_one(Static).render())
        assert "The daemon is gone" in dialog and "keeps running" not in dialog
        await pilot.press("n")  # stay: wait for it
        await until(lambda: not isinstance(app.screen, ConfirmQuit), what="dialog closed")
        # a daemon again on the same socket: the console attaches by itself, live
        second = await started(DaemonBridge(config))
        await until(lambda: bridge.running and bridge.gone is None, timeout=10, what="back")
        await until(lambda: "clutch closed" in text_of(app, "#status-line"), what="live line")
        assert app.sub_title == "attached"
        await asyncio.to_thread(lambda: bridge.set_param("Susp", 1).result(5))
        assert second.daemon.state["Susp"] == 1
        await until(lambda: "OPEN" in text_of(app, "#status-line"), what="live data")
    assert 1 <= bridge.reattach_attempts < 20  # a backoff, no busy loop
    assert any("attached again" in line.message for line in bridge.log_since(0))


def test_attaching_again_backs_off_to_a_few_seconds() -> None:
    from rx90tui.console.remote import REATTACH_MAX_S, reattach_delays

    delays = reattach_delays()
    waits = [next(delays) for _ in range(10)]
    assert waits[0] <= 0.5 and waits == sorted(waits) and waits[-1] == REATTACH_MAX_S <= 5


async def test_rx90tui_attach_quits_and_the_headless_daemon_runs_on(tmp_path: Path) -> None:
    """The real program: ``rx90tui daemon`` serves the socket; an attached console (here
    its bridge with the app via Pilot) quits; the daemon still answers the legacy port."""
    ihm = free_port()
    sock = Path(os.environ["XDG_RUNTIME_DIR"]) / "rx90tui" / "control.sock"
    config = ports_config(tmp_path / "c.toml", {"ihm": ihm, "dreams": free_port()})
    daemon = Program("daemon", "--config", str(config))
    try:
        daemon.wait_line(r"control socket: .*control\.sock \(mode 600\)")
        assert stat.S_IMODE(sock.stat().st_mode) == 0o600
        bridge = RemoteBridge(parse_config({}), sock)
        await asyncio.to_thread(bridge.start)
        app = create_app(bridge, handle_signals=False)
        async with app.run_test(size=NARROW) as pilot:
            await until(lambda: "IDLE" in text_of(app, "#status-line"), what="drawn")
            await pilot.press("f9")
            await until(lambda: "HOLD operator_stop" in text_of(app, "#status-line"), what="stop")
            await pilot.press("f10", "q", "y")
            await until(lambda: not app.is_running, what="quit")
        await asyncio.to_thread(bridge.stop, "operator quit")
        daemon.wait_line(r"console .* detached")
        assert daemon.proc.poll() is None
        reader, writer = await asyncio.open_connection("127.0.0.1", ihm)
        writer.write(b"1000\n")
        async with asyncio.timeout(5):
            assert len((await reader.readline()).split()) == 8
        writer.close()
    finally:
        daemon.signal(signal.SIGTERM)
        assert daemon.wait() == 0
    assert not sock.exists()


# -- the hand, live and delayed (issue 13, "The arm, drawn") ---------------------------------
def test_a_snapshot_with_the_hand_poses_round_trips_through_the_codec() -> None:
    """The live and delayed hand and teleoperation's target survive the control socket's JSON
    exactly (what an attached console draws is what the daemon had)."""
    from rx90tui.control.feed import STREAM_TYPES, Snapshot
    from rx90tui.core.state import TeleopStatus
    from rx90tui.protocols.control import decode, encode

    snap = Snapshot(
        version=3,
        taken_wall=1.5,
        fields={"Retard": 0.5, "SiteM": 0},
        platforms=(),
        holds=(),
        teleop=TeleopStatus("engaged", "position relative"),
        clients=(),
        rejected={},
        last_change={},
        move=None,
        move_refusal=None,
        ihm_port=None,
        dreams_port=None,
        site_lines=0,
        telemetry_lines=0,
        recording=None,
        live_hand=(0.5, -0.125, 0.3, 0.1, -0.2, 3.0),
        delayed_hand=(0.45, -0.1, 0.31, 0.0, 0.0, -3.1),
        teleop_target=(0.6, 0.0, 0.2, 0.0, 1.5, 0.0),
    )
    back = decode(encode({"t": "snapshot", "snapshot": snap}), STREAM_TYPES)["snapshot"]
    assert back == snap
    assert back.live_hand == snap.live_hand and back.delayed_hand == snap.delayed_hand


async def test_an_attached_console_gets_the_live_and_the_delayed_hand(started, sock: Path) -> None:
    """Demo site streaming, ``Retard`` 0.5 s: the daemon's snapshot carries the live hand and
    the delayed one (apart: the hand moves), and an attached console receives the same."""
    host = await started(DaemonBridge(make_config(sock, {"Retard": 0.5}), demo=True))
    remote = await started(RemoteBridge(host.config, sock, name="hand"))

    def both(snap: Any) -> bool:
        return snap is not None and snap.live_hand is not None and snap.delayed_hand is not None

    snap = await until(lambda: both(remote.snapshot()) and remote.snapshot(), timeout=10)
    assert len(snap.live_hand) == 6 and len(snap.delayed_hand) == 6
    teleop = host.daemon.teleop
    # The simulated hand moves: half a second apart, the live and delayed poses differ.
    await until(
        lambda: (s := remote.snapshot()) and s.live_hand[:3] != s.delayed_hand[:3],
        what="live and delayed apart",
    )
    assert teleop.live_pose is not None and teleop.delayed_pose is not None
    host_snap = host.snapshot()
    assert host_snap is not None and both(host_snap)


# -- rx90tui serve: the read-only console in a browser ---------------------------------------------
def test_serve_without_the_web_extra_names_it(tmp_path: Path) -> None:
    """Without textual-serve, ``rx90tui serve`` says which extra to install, and fails."""
    blocked = tmp_path / "blocked"
    blocked.mkdir()
    (blocked / "textual_serve.py").write_text("raise ImportError('textual-serve is absent')\n")
    import subprocess
    import sys

    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(blocked), *sys.path])}
    done = subprocess.run(
        [sys.executable, "-m", "rx90tui", "serve", "--port", str(free_port())],
        capture_output=True,
        text=True,
        timeout=60,
        env=env,
    )
    assert done.returncode == 2
    assert "pip install 'rx90tui[web]'" in done.stderr and "textual-serve" in done.stderr


def _listening_addresses(port: int) -> set[str]:
    """The local addresses (kernel hex) of the TCP sockets listening on ``port``."""
    out = set()
    for table in ("/proc/net/tcp", "/proc/net/tcp6"):
        with open(table) as f:
            for row in f.readlines()[1:]:
                fields = row.split()
                address, hex_port = fields[1].split(":")
                if int(hex_port, 16) == port and fields[3] == "0A":  # 0A: LISTEN
                    out.add(address)
    return out


SERVE_URL = (
    r"rx90tui serve: (http://127\.0\.0\.1:\d+/([A-Za-z0-9_-]{32})/) shows a read-only console"
)


async def _when_up(http: Any, url: str) -> Any:
    """``GET url`` once the server has bound its port."""
    import aiohttp

    async with asyncio.timeout(30):
        while True:
            try:
                response = await http.get(url)
                await response.read()
                return response
            except aiohttp.ClientConnectionError:
                await asyncio.sleep(0.05)  # still binding


async def test_serve_answers_http_on_loopback_only_with_its_token(tmp_path: Path) -> None:
    """``rx90tui serve``: the page is served on 127.0.0.1 (only), under the token it printed;
    anything without the token is 403 (issue 18 point 1: any local user saw the cell)."""
    import aiohttp

    port = free_port()
    server = Program("serve", "--port", str(port), "--socket", str(tmp_path / "c.sock"))
    try:
        url, token = re.search(SERVE_URL, server.wait_line(SERVE_URL)).groups()
        assert url == f"http://127.0.0.1:{port}/{token}/"
        async with aiohttp.ClientSession() as http:
            page = await _when_up(http, url)
            assert page.status == 200 and "rx90tui (read-only)" in await page.text()
            root = f"http://127.0.0.1:{port}"
            wrong = token[:-1] + ("a" if token[-1] != "a" else "b")
            for path in ("/", "/ws", "/static/js/textual.js", f"/{wrong}/", f"/{token}x/"):
                response = await http.get(root + path)
                assert response.status == 403, path
            # the page's own files are served under the token
            assert (await http.get(f"{url}static/js/textual.js")).status == 200
        # loopback only: every listening socket on that port is bound to 127.0.0.1
        assert _listening_addresses(port) == {"0100007F"}
        assert not any(token in line for line in server.lines[1:]), "the token was logged"
    finally:
        server.signal(signal.SIGINT)
        server.wait()


def _gone(pid: int) -> bool:
    """The process ended and was reaped (or is a zombie: it runs no more)."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] == "Z"
    except FileNotFoundError:
        return True


async def test_serve_refuses_another_origin_and_a_viewer_too_many_and_ends_its_consoles(
    started, sock: Path
) -> None:
    """Issue 18 points 1 and 7, through the real program: a WebSocket from another site's page
    is 403; past ``--max-viewers`` a tab gets 503; each viewer is a read-only console of its
    own name at the observers' priority; a tab closed early ends its console, and ``serve``'s
    end ends the others (before, each child stayed attached, at full CPU, after serve)."""
    import aiohttp

    host = await started(DaemonBridge(make_config(sock)))
    control = host.session.control
    port = free_port()
    serve = Program("serve", "--port", str(port), "--socket", str(sock), "--max-viewers", "2")
    drains: list[asyncio.Task[None]] = []

    async def drain(ws: Any) -> None:  # read the screen, as a browser does
        async for _message in ws:
            pass

    def viewers() -> dict[int, Any]:
        return {
            int(c.name.split()[2]): c
            for c in control.consoles.values()
            if c.greeted and c.name.startswith("web viewer ")
        }

    try:
        url, _token = re.search(SERVE_URL, serve.wait_line(SERVE_URL)).groups()
        ws_url = "ws" + url[4:] + "ws?width=80&height=24"
        origin = f"http://127.0.0.1:{port}"
        async with aiohttp.ClientSession() as http:
            await _when_up(http, url)
            for other in ("http://evil.example", f"http://127.0.0.1:{port + 1}", None):
                with pytest.raises(aiohttp.WSServerHandshakeError) as refused:
                    await http.ws_connect(ws_url, origin=other)
                assert refused.value.status == 403, other
            # a tab that closes at once: its console ends (it may have attached meanwhile)
            early = await http.ws_connect(ws_url, origin=origin)
            await early.close()
            line = serve.wait_line(r"viewer 1 from 127\.0\.0\.1: console pid \d+", timeout=60)
            early_pid = int(line.rsplit("pid ", 1)[1])
            serve.wait_line(r"viewer 1 from 127\.0\.0\.1 left: its console ended", timeout=60)
            assert _gone(early_pid)
            tabs = [await http.ws_connect(ws_url, origin=origin) for _ in range(2)]
            drains += [asyncio.ensure_future(drain(ws)) for ws in tabs]
            with pytest.raises(aiohttp.WSServerHandshakeError) as refused:
                await http.ws_connect(ws_url, origin=origin)
            assert refused.value.status == 503
            attached = await until(
                lambda: len(viewers()) == 2 and viewers(), timeout=90, what="two viewers"
            )
            assert 1 not in attached and set(attached) == {2, 3}
            pids = {}
            for number, console in attached.items():
                assert console.read_only
                assert console.name.startswith(f"web viewer {number} (127.0.0.1) pid ")
                pids[number] = int(console.name.rsplit("pid ", 1)[1])
                expected = min(19, os.getpriority(os.PRIO_PROCESS, 0) + 19)
                assert os.getpriority(os.PRIO_PROCESS, pids[number]) == expected
            await tabs[0].close()
            await until(lambda: 2 not in viewers(), timeout=30, what="viewer 2 detached")
            await until(lambda: _gone(pids[2]), timeout=30, what="viewer 2's console ended")
            assert 3 in viewers()
        serve.signal(signal.SIGINT)
        assert serve.wait() == 0
        await until(lambda: not viewers(), timeout=30, what="viewer 3 detached")
        assert _gone(pids[3]) and _gone(early_pid)
    finally:
        for task in drains:
            task.cancel()
        if serve.proc.poll() is None:
            serve.signal(signal.SIGINT)
            serve.wait()


def test_serve_allows_four_viewers_by_default() -> None:
    from rx90tui.commands import build_parser

    args = build_parser().parse_args(["serve"])
    assert args.max_viewers == 4
    assert build_parser().parse_args(["serve", "--max-viewers", "2"]).max_viewers == 2


async def test_rx90tui_attach_runs_below_the_daemons_cpu_priority(started, sock: Path) -> None:
    """The real ``rx90tui attach`` on a pseudo-terminal lowers its own priority (nice 10 by
    default): two consoles competing with the daemon at its priority made its control cycle
    late (bench/console_latency.py); the daemon's process keeps its own."""
    import pty
    import subprocess
    import sys

    host = await started(DaemonBridge(make_config(sock)))
    control = host.session.control
    master, slave = pty.openpty()
    env = {**os.environ, "TERM": "xterm-256color", "COLUMNS": "80", "LINES": "24"}
    proc = subprocess.Popen(
        [sys.executable, "-m", "rx90tui", "attach", "--socket", str(sock)],
        stdin=slave,
        stdout=slave,
        stderr=slave,
        env=env,
        start_new_session=True,
    )
    os.close(slave)

    def drain() -> None:  # read what the console draws, so that it never blocks writing it
        with contextlib.suppress(OSError):
            while os.read(master, 65536):
                pass

    import contextlib
    import threading

    drainer = threading.Thread(target=drain, daemon=True)
    drainer.start()
    try:
        console = await until(
            lambda: next(iter(control.consoles.values()), None), timeout=30, what="attached"
        )
        pid = int(console.name.rsplit("pid ", 1)[1].split()[0])
        assert pid == proc.pid
        # nice values stop at 19: a test run that is itself niced still sees the console lower
        # (once it is drawn: its start runs at the caller's priority)
        expected = min(19, os.getpriority(os.PRIO_PROCESS, 0) + 10)
        await until(
            lambda: os.getpriority(os.PRIO_PROCESS, pid) == expected, timeout=30, what="nice 10"
        )
    finally:
        proc.send_signal(signal.SIGHUP)  # losing its terminal only detaches it
        await asyncio.to_thread(proc.wait, 30)
        await asyncio.to_thread(drainer.join, 5)  # the pty reads EIO once the console ended
        os.close(master)
    assert host.running


async def test_a_move_order_travels_as_a_typed_value_and_a_bad_one_is_refused_whole(
    started, sock: Path
) -> None:
    """Issue 21: the attached path sends the MoveOrder itself (rebuilt and validated by its
    own constructor), not six values re-encoded by hand; a malformed one is an error."""
    from rx90tui.core.events import MoveReported

    host = await started(DaemonBridge(make_config(sock)))
    seen: list = []
    host.daemon.bus.subscribe(seen.append, {MoveReported})
    raw = await Raw.connect(sock)
    raw.send({"t": "hello", "name": "mover", "read_only": False})
    await raw.next("welcome")
    bad = {"$": "MoveOrder", "kind": 0, "values": ["a", 0, 0, 0, 0, 0], "duration_s": 1.0}
    raw.send({"t": "do", "id": 1, "op": "move", "args": {"order": bad}})
    refused = await raw.next("error")
    assert "MoveOrder" in refused["error"], refused
    raw.send({"t": "do", "id": 2, "op": "move", "args": {"kind": 0, "values": [0] * 6}})
    done = await raw.next("done")
    assert done["id"] == 2 and not done["ok"] and "MoveOrder" in done["error"], done
    good = {"$": "MoveOrder", "kind": 0, "values": [0, -1.0, 2.3, 0, 1.0, 0], "duration_s": 1.0}
    raw.send({"t": "do", "id": 3, "op": "move", "args": {"order": good}})
    done = await raw.next("done")
    assert done["id"] == 3 and done["ok"], done
    await until(lambda: len(seen) == 1, what="the move reported")
    assert seen[0].source.startswith("console mover") or "mover" in seen[0].source
    await raw.close()


async def test_the_console_process_of_rx90tui_is_adopted_hosts_and_ends_with_its_daemon(
    started, sock: Path, caplog: pytest.LogCaptureFixture
) -> None:
    """``rx90tui`` draws its console in a child process, on one end of a socket pair that the
    daemon's control server adopts as a console connection (``run_console``). Both ends here:
    the adopted connection serves the same feed and actions as the socket path; the console
    says it hosts the daemon (quitting stops it), and when the daemon stops it ends, instead
    of waiting to attach again as an attached console does."""
    host = await started(DaemonBridge(make_config(sock)))
    ours, theirs = socket.socketpair(socket.AF_UNIX, socket.SOCK_STREAM)
    await asyncio.to_thread(lambda: host.submit(host.session.control.adopt, ours).result(5))
    bridge = await started(RemoteBridge(host.config, "not used", fd=theirs.detach()))
    assert bridge.hosts_daemon
    app = create_app(bridge, handle_signals=False)
    async with app.run_test(size=NARROW) as pilot:
        await until(lambda: "clutch" in text_of(app, "#status-line"), what="the live line")
        assert "attached" not in app.sub_title
        await asyncio.to_thread(lambda: bridge.toggle("Susp").result(5))
        assert host.daemon.state["Susp"] == 1
        await pilot.press("q")
        await until(lambda: isinstance(app.screen, ConfirmQuit), what="the quit dialog")
        dialog = str(app.screen.query_one(Static).render())
        assert "The daemon stops with it" in dialog and "keeps running" not in dialog
        await pilot.press("n")
        await until(lambda: not isinstance(app.screen, ConfirmQuit), what="dialog closed")
        caplog.clear()
        await asyncio.to_thread(host.stop, "maintenance")
        await until(lambda: not app.is_running, what="the console to end with its daemon")
    # the console's connection, cancelled by the stop, is no error (CPython 3.11 logged one)
    assert not [r.getMessage() for r in caplog.records if r.levelno >= logging.ERROR]
    assert app.exit_reason is not None and app.exit_reason.startswith("the daemon stopped")
    assert "maintenance" in app.exit_reason
    assert app.exit_kind is ConsoleEnd.DAEMON_STOPPED  # its exit status: HOSTED_DAEMON_STOPPED
    assert bridge.reattach_attempts == 0


async def test_the_console_process_may_take_its_time_to_say_hello(started, sock: Path) -> None:
    """A connection to the socket path that does not say hello in time is closed; the
    console process's adopted one is not: on a loaded or cold machine its start (Textual,
    numpy) took longer than the deadline, and its console closed before it drew (seen in
    the tmux test). Adopted first, it waits longer than the path's client here."""
    host = await started(DaemonBridge(make_config(sock)))
    control = host.session.control
    control.hello_timeout_s = 0.3
    ours, theirs = socket.socketpair(socket.AF_UNIX, socket.SOCK_STREAM)
    await asyncio.to_thread(lambda: host.submit(control.adopt, ours).result(5))
    reader, writer = await asyncio.open_unix_connection(sock=theirs)
    silent = await Raw.connect(sock)
    async with asyncio.timeout(10):
        assert await silent.reader.read() == b""  # closed by the daemon: its deadline passed
    adopted = Raw(reader, writer)
    adopted.send({"t": "hello", "name": "late", "read_only": False})
    welcome = await adopted.next("welcome")
    assert welcome["t"] == "welcome"
    await adopted.close()


def test_a_console_process_on_a_bad_socket_says_so_in_one_line(sock: Path) -> None:
    """``attach --hosted-fd`` on a descriptor that is not a socket: one clear line naming
    the descriptor (not a socket path it never used), no traceback."""
    import subprocess
    import sys

    done = subprocess.run(
        [sys.executable, "-m", "rx90tui", "attach", "--hosted-fd", "99", "--socket", str(sock)],
        stdin=subprocess.DEVNULL,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert done.returncode == 1
    assert done.stderr.strip().splitlines() == [
        "rx90tui attach: cannot connect to the socket pair of rx90tui (fd 99): Bad file descriptor"
    ]
