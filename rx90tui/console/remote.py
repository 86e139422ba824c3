"""``rx90tui attach``: the console's link to a running daemon over its control socket.

:class:`RemoteBridge` is the same interface as the in-process
:class:`~rx90tui.console.bridge.DaemonBridge` (:class:`~rx90tui.console.link.ConsoleBridge`),
so every panel and key works unchanged. A thread of its own runs the socket's asyncio loop;
what the daemon streams (:mod:`rx90tui.protocols.control`) lands in the same kind of buffers
the UI reads on its timer, and each action is a request whose ``done`` answer settles the
future the panel reports.

What differs from hosting: quitting or losing the terminal only closes this connection — the
daemon keeps running and the arm is not held (the hosting console's hang-up rule does not
apply to an observer); ``read_only`` refuses every action here, before anything is sent, and
the daemon refuses them again for this connection.

The console of ``rx90tui`` itself is one too, *hosted*: the process that hosts the daemon
draws its console in a child process (:func:`rx90tui.console.app.run_console`), which is
handed one end of a socket pair (``fd``) instead of a path. Such a console behaves as the
hosting console: its quit and its hang-up stop the daemon (the parent process does it when
the child ends), and when the daemon stops it ends too, instead of waiting to attach again.
"""

from __future__ import annotations

import asyncio
import concurrent.futures
import contextlib
import getpass
import logging
import socket
import threading
import time
from collections import deque
from collections.abc import Iterator
from dataclasses import replace
from pathlib import Path
from typing import Any

from rx90tui.config import Config
from rx90tui.console.bridge import BridgeError
from rx90tui.control.feed import (
    JOINT_HISTORY_S,
    STREAM_TYPES,
    JointReading,
    LogBuffer,
    LogLine,
    Snapshot,
    last_seconds,
)
from rx90tui.protocols.control import MAX_STREAM_BYTES, decode, encode
from rx90tui.protocols.errors import BadLine
from rx90tui.protocols.ihm_param import FLAG_NAMES
from rx90tui.protocols.p3_ihm import MoveOrder

log = logging.getLogger("rx90tui.console")

#: How long a connection waits for the daemon's ``welcome`` (s).
WELCOME_TIMEOUT_S = 5.0


#: Waits between attempts to attach again once the daemon went (s): quick at first (a
#: restart takes a second or two), then every few seconds, never a busy loop.
REATTACH_FIRST_S = 0.25
REATTACH_MAX_S = 3.0


def reattach_delays(
    first_s: float = REATTACH_FIRST_S, max_s: float = REATTACH_MAX_S
) -> Iterator[float]:
    """The waits before each attempt to attach again: doubling from ``first_s`` to ``max_s``."""
    delay = first_s
    while True:
        yield delay
        delay = min(max_s, delay * 2)


class RemoteError(ValueError):
    """The daemon refused an action (its reason), or the connection is gone."""


class RemoteBridge:
    """A console's link to a daemon over a UNIX socket (see the module docstring).

    ``config``: the local configuration (the arm's model and limits the panels draw with);
    ``name``: how the daemon's log names this console (default ``user@host``); ``fd``: a
    connected socket to the daemon of this process's parent, which this console hosts (the
    module docstring), instead of ``socket_path``.
    """

    hosts_daemon = False

    def __init__(
        self,
        config: Config,
        socket_path: str | Path,
        *,
        read_only: bool = False,
        name: str | None = None,
        fd: int | None = None,
    ) -> None:
        self.config = config
        self.socket_path = Path(socket_path)
        self.fd = fd
        #: The console of the process hosting the daemon (``fd``): see the module docstring.
        self.hosts_daemon = fd is not None
        #: where the daemon is, as messages name it
        self.where = f"the socket pair of rx90tui (fd {fd})" if fd is not None else str(socket_path)
        self.read_only = read_only
        self.name = name or f"{getpass.getuser()}@{socket.gethostname()}"
        #: The name the daemon gave this console (with its pid), once welcomed.
        self.attached_as: str | None = None
        self.stop_reason: str | None = None
        self._loop: asyncio.AbstractEventLoop | None = None
        self._thread: threading.Thread | None = None
        self._writer: asyncio.StreamWriter | None = None
        self._ready = threading.Event()
        self._start_error: str | None = None
        self._connected = False
        self._closing: asyncio.Event | None = None  # made on the connection's loop
        self._snapshot: Snapshot | None = None
        self._log = LogBuffer()
        self._joints: deque[JointReading] = deque()
        self._joints_lock = threading.Lock()
        self._pending: dict[int, concurrent.futures.Future[Any]] = {}
        self._pending_lock = threading.Lock()
        self._next_id = 0
        self._welcomed = False  # on the current connection
        self._refusal: str | None = None
        self._gone_why: str | None = None  # the daemon's "closing" reason
        self._gone: str | None = None
        #: Attempts to attach again since the start (each after a backoff delay).
        self.reattach_attempts = 0

    # -- life cycle ----------------------------------------------------------------------
    def start(self, timeout_s: float = 30.0) -> None:
        """Connect and wait for the daemon's welcome; raises BridgeError saying why not."""
        if self._thread is not None:
            raise BridgeError("the console is already attached")
        self._thread = threading.Thread(
            target=self._thread_main, name="rx90tui-attach", daemon=True
        )
        self._thread.start()
        if not self._ready.wait(min(timeout_s, WELCOME_TIMEOUT_S + 1.0)):
            self._start_error = f"the daemon at {self.where} did not answer"
        if self._start_error is not None:
            self.stop("could not attach")
            raise BridgeError(self._start_error)

    def stop(self, reason: str = "operator quit", timeout_s: float = 15.0) -> None:
        """Detach: close the connection (the daemon keeps running) and end the thread."""
        if self._thread is None:
            return
        if self.stop_reason is None:
            self.stop_reason = reason
        loop = self._loop
        if loop is not None and not loop.is_closed():
            with contextlib.suppress(RuntimeError):  # the loop has just closed
                loop.call_soon_threadsafe(self._close_now)
        self._thread.join(timeout_s)
        self._thread = None

    @property
    def running(self) -> bool:
        return self._connected

    @property
    def gone(self) -> str | None:
        """Why the daemon is gone while this console waits to re-attach (None: attached); a
        hosted console's (``fd``): why its daemon stopped, and it does not wait."""
        return self._gone

    def _thread_main(self) -> None:
        try:
            asyncio.run(self._main())
        except BaseException as exc:  # reported to start() or to the log: end the thread cleanly
            if not self._ready.is_set():
                self._start_error = f"cannot attach to {self.where}: {exc}"
                self._ready.set()
            else:
                log.exception("the connection to the daemon failed")
        finally:
            if self.fd is None:
                self._gone = None  # no longer waiting: this console is closing
            self._lost("the connection to the daemon is closed")

    async def _main(self) -> None:
        """The first attach (its failure is start()'s error), then, each time the daemon
        goes, a wait for it on a backoff and a new attach: the console comes back by itself
        when a daemon answers on the socket again (issue 18)."""
        self._loop = asyncio.get_running_loop()
        self._closing = asyncio.Event()
        why = await self._attach_once()
        if why is not None:
            self._fail(why)
            return
        while not self._closing.is_set() and self.fd is None:
            delays = reattach_delays()
            while not self._closing.is_set():
                with contextlib.suppress(TimeoutError):
                    await asyncio.wait_for(self._closing.wait(), next(delays))
                if self._closing.is_set():
                    return
                self.reattach_attempts += 1
                if await self._attach_once() is None:
                    break  # attached, then gone again: wait for it anew

    async def _attach_once(self) -> str | None:
        """Connect, say hello and follow the stream until it ends; None once welcomed (the
        connection has ended since), else why there was no welcome."""
        try:
            if self.fd is not None:
                reader, writer = await asyncio.open_unix_connection(
                    sock=socket.socket(fileno=self.fd), limit=MAX_STREAM_BYTES
                )
            else:
                reader, writer = await asyncio.open_unix_connection(
                    str(self.socket_path), limit=MAX_STREAM_BYTES
                )
        except FileNotFoundError:
            return f"no daemon at {self.socket_path} (is it running? see --socket)"
        except ConnectionRefusedError:
            return f"no daemon listens at {self.socket_path} (a stale socket?)"
        except PermissionError:
            return f"{self.socket_path}: permission denied (the daemon's user or group only)"
        except OSError as exc:
            return f"cannot connect to {self.where}: {exc.strerror or exc}"
        self._writer = writer
        self._welcomed = False
        self._refusal = None
        assert self._closing is not None
        writer.write(encode({"t": "hello", "name": self.name, "read_only": self.read_only}))
        reading = asyncio.ensure_future(self._read(reader))
        closing = asyncio.ensure_future(self._closing.wait())
        try:
            await asyncio.wait({reading, closing}, return_when=asyncio.FIRST_COMPLETED)
        finally:
            reading.cancel()
            closing.cancel()
            await asyncio.gather(reading, closing, return_exceptions=True)
            self._writer = None
            writer.close()
            with contextlib.suppress(Exception):
                await writer.wait_closed()
        if self._welcomed:
            if not self._closing.is_set():
                self._lost(self._gone_why or "the daemon closed the connection", waiting=True)
            return None
        return self._refusal or f"the daemon at {self.where} closed the connection"

    def _fail(self, why: str) -> None:
        self._start_error = why
        self._ready.set()

    def _close_now(self) -> None:
        if self._closing is not None:
            self._closing.set()

    async def _read(self, reader: asyncio.StreamReader) -> None:
        welcome = asyncio.get_running_loop().time() + WELCOME_TIMEOUT_S
        while True:
            timeout = None if self._welcomed else welcome - asyncio.get_running_loop().time()
            try:
                line = await asyncio.wait_for(reader.readline(), timeout)
            except TimeoutError:  # no welcome: not our daemon, or a stuck one
                return
            except ValueError:  # longer than MAX_STREAM_BYTES: not our daemon's stream
                log.warning("attach: an overlong line from the daemon, skipped")
                continue
            if not line:
                return
            try:
                message = decode(line, STREAM_TYPES)
            except BadLine as exc:
                log.warning("attach: a bad line from the daemon: %s", exc.reason)
                continue
            self._handle(message)

    def _handle(self, message: dict[str, Any]) -> None:
        match message["t"]:
            case "welcome":
                self.attached_as = str(message.get("name"))
                self._welcomed = True
                self._gone_why = None
                with self._joints_lock:  # another daemon, maybe: its clock, its readings
                    self._joints.clear()
                if self._gone is not None:
                    back = f"attached again to the daemon at {self.socket_path}"
                    log.warning("attach: %s", back)
                    self._log.add(time.time(), logging.WARNING, "rx90tui.console", back)
                self._gone = None
                self._connected = True
                self._ready.set()
            case "refused":
                self._refusal = f"the daemon refused this console: {message.get('error')}"
            case "snapshot":
                snap = message.get("snapshot")
                if isinstance(snap, Snapshot):
                    self._snapshot = snap
            case "joints":
                self._add_joints(message.get("readings", ()))
            case "log":
                for line in message.get("lines", ()):
                    if isinstance(line, LogLine):
                        self._log.add(line.wall, line.level, line.logger, line.message)
            case "done":
                self._settle(message)
            case "error":
                log.warning("attach: the daemon refused a line: %s", message.get("error"))
            case "closing":  # said at once; the connection ends once the daemon has stopped
                self._gone_why = f"the daemon stopped ({message.get('reason')})"
                self._lost(self._gone_why, waiting=True)

    def _add_joints(self, rows: Any) -> None:
        with self._joints_lock:
            for row in rows:
                try:
                    t, measured, commanded = row
                    reading = JointReading(float(t), tuple(measured), tuple(commanded))
                except (TypeError, ValueError):
                    continue
                self._joints.append(reading)
            while self._joints and self._joints[-1].t - self._joints[0].t > JOINT_HISTORY_S:
                self._joints.popleft()

    def _settle(self, message: dict[str, Any]) -> None:
        with self._pending_lock:
            future = self._pending.pop(message.get("id"), None)  # type: ignore[arg-type]
        if future is None or future.done():
            return
        if message.get("ok") is True:
            future.set_result(message.get("result"))
        else:
            future.set_exception(RemoteError(str(message.get("error"))))

    def _lost(self, why: str, *, waiting: bool = False) -> None:
        """The connection ended: the console says so; pending actions fail with why.
        ``waiting``: the daemon went (not our own detach) and this console waits for it."""
        if waiting and self.fd is not None:
            self._gone = why  # the daemon of this session stopped: the console ends with it
        elif waiting:
            why = f"{why}; waiting to attach again"
            self._gone = why
        if self._connected and self.stop_reason is None:  # not our own detach
            log.warning("attach: %s", why)
            self._log.add(time.time(), logging.WARNING, "rx90tui.console", why)
        self._connected = False
        snap = self._snapshot
        if snap is not None and snap.running:
            self._snapshot = replace(snap, running=False)
        with self._pending_lock:
            pending, self._pending = self._pending, {}
        for future in pending.values():
            if not future.done():
                future.set_exception(RemoteError(why))

    # -- reading -------------------------------------------------------------------------
    def snapshot(self) -> Snapshot | None:
        return self._snapshot

    def latest_joints(self) -> JointReading | None:
        with self._joints_lock:
            return self._joints[-1] if self._joints else None

    def joint_history(self, seconds: float) -> list[JointReading]:
        with self._joints_lock:
            return last_seconds(self._joints, seconds)

    def log_since(self, seq: int) -> list[LogLine]:
        return self._log.since(seq)

    def note(self, message: str, level: int = logging.INFO) -> None:
        """A console line: in this console's log at once, and in the daemon's (with this
        console's name), so refusals are on record where the cell is."""
        self._log.add(time.time(), level, "rx90tui.console", message)
        self._request("note", {"message": message, "level": level}, check_read_only=False)

    # -- actions -------------------------------------------------------------------------
    def _request(
        self, op: str, args: dict[str, Any], *, check_read_only: bool = True
    ) -> concurrent.futures.Future[Any]:
        future: concurrent.futures.Future[Any] = concurrent.futures.Future()
        if check_read_only and self.read_only:
            why = f"read-only console: {op.replace('_', ' ')} not sent"
            future.set_exception(RemoteError(why))
            return future
        loop, writer = self._loop, self._writer
        if not self._connected or loop is None or writer is None:
            gone = self._gone
            future.set_exception(RemoteError(gone or "not attached to the daemon"))
            return future
        with self._pending_lock:
            self._next_id += 1
            rid = self._next_id
            self._pending[rid] = future
        line = encode({"t": "do", "id": rid, "op": op, "args": args})
        try:
            loop.call_soon_threadsafe(writer.write, line)
        except RuntimeError:  # the loop closed under us
            with self._pending_lock:
                self._pending.pop(rid, None)
            future.set_exception(RemoteError("not attached to the daemon"))
        return future

    def set_param(self, name: str, value: int | float) -> concurrent.futures.Future[Any]:
        return self._request("set_param", {"name": name, "value": value})

    def toggle(self, name: str) -> concurrent.futures.Future[Any]:
        if name not in FLAG_NAMES:
            raise ValueError(f"{name} is not a 0/1 parameter")
        return self._request("toggle", {"name": name})

    def operator_stop(self) -> concurrent.futures.Future[Any]:
        return self._request("operator_stop", {})

    def clear_holds(self) -> concurrent.futures.Future[Any]:
        return self._request("clear_holds", {})

    def set_platform(self, number: int, host: str, port: int) -> concurrent.futures.Future[Any]:
        return self._request("set_platform", {"number": number, "host": host, "port": port})

    def reload_scene(self) -> concurrent.futures.Future[Any]:
        return self._request("reload_scene", {})

    def move(self, order: MoveOrder) -> concurrent.futures.Future[Any]:
        return self._request("move", {"order": order})  # a typed value, rebuilt and checked there

    def start_recording(self, path: str | None = None) -> concurrent.futures.Future[Any]:
        """A name (or a relative path) goes into the daemon's ``[record] directory``, as from
        the console hosting it; an absolute path is kept. The result is the absolute file."""
        return self._request("start_recording", {"path": path or None})

    def stop_recording(self) -> concurrent.futures.Future[Any]:
        return self._request("stop_recording", {})

    def terminal_lost(self, why: str) -> None:
        """An attached console's hang-up is not a safety event: the daemon keeps running and
        the arm is not held (the console hosting the daemon holds it). Only recorded. A
        hosted console's (``fd``) is: its parent process, which hosts the daemon, takes the
        hold when this console ends without a quit."""
        if self.fd is not None:
            self.note(f"the console lost its terminal ({why})")
        else:
            self.note(f"attached console lost its terminal ({why}); the daemon runs on")
