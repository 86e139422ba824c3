"""Shared test helpers: a daemon on ephemeral loopback ports, legacy clients, condition waits."""

from __future__ import annotations

import asyncio
import contextlib
import os
import socket
import sys
import time
from collections.abc import Callable
from typing import Any

import pytest

# Compiled modules are kept (in __pycache__, ignored by git) for the test run and the
# programs it starts, even where the machine sets PYTHONDONTWRITEBYTECODE (this one does):
# otherwise each of the suite's few hundred processes compiles rx90tui from its source again,
# and each worker rewrites every test module again. Measured on this 2-core machine, a fresh
# clone: the suite's CPU 428 -> 354 s, its wall time 268 -> 223 s.
os.environ.pop("PYTHONDONTWRITEBYTECODE", None)
sys.dont_write_bytecode = False

from hypothesis import settings as hypothesis_settings  # noqa: E402

from rx90tui.config import parse_config  # noqa: E402

# No per-example deadline (Hypothesis's default is 200 ms): a property is a property however
# slowly a loaded machine runs one example; a slow example is not a failure of it.
hypothesis_settings.register_profile("rx90tui", deadline=None)
hypothesis_settings.load_profile("rx90tui")

_GIVEN_PORTS: set[int] = set()


def free_port() -> int:
    """A port that was free a moment ago on 127.0.0.1 (for subprocesses that need a number),
    never one this process gave before: the kernel may hand a just-closed port out again, and
    a test asking for two (an IHM and a DREAMS port) got the same one twice."""
    while True:
        with socket.socket() as s:
            s.bind(("127.0.0.1", 0))
            port = s.getsockname()[1]
        if port not in _GIVEN_PORTS:
            _GIVEN_PORTS.add(port)
            return port


def wait_until(predicate: Callable[[], Any], timeout: float, what: str) -> Any:
    """The blocking twin of :func:`wait_for`, for tests that drive other processes: poll
    ``predicate()`` until it is truthy; fail after ``timeout`` s, naming ``what``."""
    deadline = time.monotonic() + timeout
    while True:
        value = predicate()
        if value:
            return value
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out after {timeout} s waiting for {what}")
        time.sleep(0.05)


async def wait_for(
    predicate: Callable[[], Any], timeout: float = 5.0, what: str = "condition"
) -> Any:
    """Wait (polling the event loop) until ``predicate()`` is truthy; fail after ``timeout`` s."""
    deadline = time.monotonic() + timeout
    while True:
        value = predicate()
        if value:
            return value
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out after {timeout} s waiting for {what}")
        await asyncio.sleep(0.005)


def make_config(params: dict | None = None, site_ports: dict | None = None, **sections: Any):
    """A configuration on ephemeral ports (the IHM and DREAMS listeners bind port 0)."""
    platforms: dict[str, dict] = {"ihm": {"port": 0}, "dreams": {"port": 0}}
    for name, port in (site_ports or {}).items():
        platforms[name] = {"host": "127.0.0.1", "port": port}
    data = {"platforms": platforms, "params": params or {}, **sections}
    return parse_config(data)


class LineClient:
    """A raw TCP line client (a legacy IHM or DREAMS stand-in) for tests."""

    def __init__(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        self.reader, self.writer = reader, writer

    @classmethod
    async def connect(cls, port: int, host: str = "127.0.0.1") -> LineClient:
        reader, writer = await asyncio.open_connection(host, port)
        return cls(reader, writer)

    async def send(self, line: str | bytes) -> None:
        data = line if isinstance(line, bytes) else line.encode("ascii")
        if not data.endswith(b"\n"):
            data += b"\n"
        self.writer.write(data)
        await self.writer.drain()

    async def readline(self, timeout: float = 5.0) -> str:
        line = await asyncio.wait_for(self.reader.readline(), timeout)
        return line.decode("ascii")

    async def ask_states(self, timeout: float = 5.0) -> list[str]:
        """Send ``1000`` and return the reply's values (telemetry lines before it are skipped)."""
        await self.send("1000")
        while True:
            line = await self.readline(timeout)
            assert line, "connection closed before the 1000 reply"
            if not line.startswith("TM "):
                return line.split()

    async def close(self) -> None:
        self.writer.close()
        with contextlib.suppress(ConnectionError):
            await self.writer.wait_closed()


@pytest.fixture
async def daemon_factory():
    """Build and start daemons; every one is stopped at the end of the test."""
    from rx90tui.daemon import Daemon

    started = []

    async def factory(config=None, clock=None, **kwargs):
        d = Daemon(config or make_config(**kwargs), clock=clock)
        await d.start()
        started.append(d)
        return d

    yield factory
    for d in started:
        await stop_daemon(d)


async def stop_daemon(d, timeout_s: float = 30.0) -> None:
    """``d.stop()``; on a simulated clock, time is advanced meanwhile (the stop waits, on the
    daemon's clock, for the arm to brake to rest), bounded by ``timeout_s`` of that clock."""
    from rx90tui.clock import SimulatedClock

    stopping = asyncio.ensure_future(d.stop())
    clock = d.clock
    if isinstance(clock, SimulatedClock):
        end = clock.now() + timeout_s
        while not stopping.done() and clock.now() < end:
            await clock.advance(0.004)
    done, _ = await asyncio.wait({stopping}, timeout=120.0)  # a stop that hangs is a failure
    if not done:
        import io

        stacks = io.StringIO()
        for task in asyncio.all_tasks():
            task.print_stack(file=stacks)
        stopping.cancel()
        raise AssertionError(f"the daemon's stop hung; its tasks:\n{stacks.getvalue()}")
    stopping.result()


class SiteServer:
    """An in-test P1 master site on an ephemeral port: the test decides what it sends."""

    def __init__(self) -> None:
        self.writers: list[asyncio.StreamWriter] = []
        self.server: asyncio.Server | None = None
        self.connections = 0

    async def start(self, port: int = 0) -> SiteServer:
        self.server = await asyncio.start_server(self._accept, "127.0.0.1", port)
        return self

    @property
    def port(self) -> int:
        assert self.server is not None
        return self.server.sockets[0].getsockname()[1]

    async def _accept(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        self.connections += 1
        self.writers.append(writer)
        try:
            while await reader.read(4096):
                pass
        except ConnectionError:
            pass
        finally:
            if writer in self.writers:
                self.writers.remove(writer)

    def send(self, data: str | bytes) -> None:
        raw = data if isinstance(data, bytes) else data.encode("ascii")
        for w in list(self.writers):
            if not w.transport.is_closing():
                w.write(raw)

    def drop_clients(self) -> None:
        for w in list(self.writers):
            w.transport.abort()
        self.writers.clear()

    async def stop(self) -> None:
        self.drop_clients()
        if self.server is not None:
            self.server.close()
            await self.server.wait_closed()
            self.server = None

    close = stop


@pytest.fixture(autouse=True)
def own_control_socket(monkeypatch: pytest.MonkeyPatch):
    """Every test gets its own ``$XDG_RUNTIME_DIR``, so the daemons of tests running side by
    side (and their subprocesses, which inherit it) never share a default control socket. A
    short ``/tmp`` path: a UNIX socket's path is limited to 107 bytes."""
    import shutil
    import tempfile

    directory = tempfile.mkdtemp(prefix="rx90-")
    monkeypatch.setenv("XDG_RUNTIME_DIR", directory)
    # and its own data directory: a recording named by a console goes there, never to ~
    monkeypatch.setenv("XDG_DATA_HOME", os.path.join(directory, "data"))
    monkeypatch.delenv("STATE_DIRECTORY", raising=False)
    yield directory
    shutil.rmtree(directory, ignore_errors=True)


@pytest.fixture(autouse=True)
def own_logging():
    """A command run in-process (``cmd_replay``, a test of the logging itself) configures the
    process's logging for its own stderr; the next test gets the logging back as it was, not
    handlers writing to a stream pytest has closed since."""
    import logging

    loggers = [logging.getLogger(), logging.getLogger("rx90tui")]
    saved = [(logger.handlers[:], logger.level) for logger in loggers]
    yield
    for logger, (handlers, level) in zip(loggers, saved, strict=True):
        logger.handlers[:] = handlers
        logger.setLevel(level)


@pytest.fixture
def emulator_factory():
    """Emulated V+ controllers on ptys (115200 baud unless told), stopped after the test."""
    from rx90tui.sim.vplus_sim import VPlusEmulator

    made: list = []

    def make(**kwargs):
        kwargs.setdefault("baud", 115200)
        kwargs.setdefault("power_press_s", 0.05)
        emu = VPlusEmulator(**kwargs).start()
        made.append(emu)
        return emu

    yield make
    for emu in made:
        emu.stop()
