"""The local control socket: attached consoles read the cell and act on it (issue 13).

A UNIX socket, never TCP: only who can open the file (mode 0600, the daemon's user; 0660 with
a configured group) can connect, and every connection is named by its peer's credentials
(``SO_PEERCRED``: pid and uid), so the log says which console did what.

What travels is written in :mod:`rx90tui.protocols.control`. The stream (snapshots, joint
readings, log lines, from the daemon's :class:`~rx90tui.control.feed.Feed`) is encoded once
for every console and written without awaiting; a console with more than
``client_buffer_bytes`` unsent is dropped (:class:`~rx90tui.net.outbox.Outbox`): an attached
console can never slow the control loop. Actions run on the daemon's loop, through the same
daemon methods as the in-process console's, each answered with its outcome.

Bad input (garbage, a huge line, an unknown action, a request before ``hello``) is answered
with an error, logged with the console's name and counted; the connection stays up.
"""

from __future__ import annotations

import asyncio
import contextlib
import grp
import inspect
import logging
import os
import socket
import stat
import struct
from collections.abc import AsyncIterator, Awaitable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

from rx90tui.control.feed import Feed, JointReading, Snapshot
from rx90tui.control.settings import ControlSettings
from rx90tui.daemon import Daemon
from rx90tui.net import streams
from rx90tui.net.linereader import TOO_LONG, read_lines
from rx90tui.net.outbox import Outbox
from rx90tui.operations import Operations
from rx90tui.protocols.control import (
    MAX_REQUEST_BYTES,
    READ_ONLY_OPS,
    decode,
    encode,
    parse_request,
)
from rx90tui.protocols.errors import BadLine
from rx90tui.protocols.p3_ihm import MoveOrder
from rx90tui.tasks import wait_event


class Session(Protocol):
    """What the server uses of :class:`rx90tui.runtime.Session` (which owns the server)."""

    daemon: Daemon
    operations: Operations


#: The typed values a request may carry (a move order travels as itself, validated when built).
REQUEST_TYPES: dict[str, type] = {"MoveOrder": MoveOrder}


log = logging.getLogger("rx90tui.control")

#: How often the stream is sent when no snapshot wakes it (s): joint readings go out at least
#: this often, and a change reaches every console within a snapshot's coalescing plus this.
STREAM_PERIOD_S = 0.05
#: Joint history a console receives when it attaches (s), for its Telemetry plot.
HISTORY_ON_ATTACH_S = 20.0
#: Log lines a console receives when it attaches, and at most in one message.
LOG_BATCH = 500
#: Seconds a connection to the socket path has to say ``hello`` before it is closed. An
#: adopted one (the console process of ``rx90tui``) has no deadline: its process starts
#: (Textual, numpy: seconds on a loaded or cold machine) after its socket pair is adopted,
#: and its parent watches it; if it dies, its end closes.
HELLO_TIMEOUT_S = 5.0
#: The longest console name kept from a ``hello`` (characters).
NAME_CHARS = 40


class ControlSocketError(OSError):
    """The control socket cannot be served (in use by another daemon, not a socket...)."""


@dataclass
class _Console:
    """One attached console."""

    client_id: int
    name: str
    writer: asyncio.StreamWriter
    read_only: bool = True
    greeted: bool = False
    refusal: str = ""  # why its hello was refused (no slot of its kind)
    requests: int = 0
    errors: int = 0
    extra: dict[str, Any] = field(default_factory=dict)

    @property
    def source(self) -> str:
        """What the state's events and the log name this console's actions by."""
        return f"console {self.name}"


def peer_credentials(writer: asyncio.StreamWriter) -> tuple[int, int] | None:
    """The connecting process's ``(pid, uid)`` from the kernel (``SO_PEERCRED``), if known."""
    sock = writer.get_extra_info("socket")
    if sock is None or not hasattr(socket, "SO_PEERCRED"):
        return None
    try:
        raw = sock.getsockopt(socket.SOL_SOCKET, socket.SO_PEERCRED, struct.calcsize("3i"))
    except OSError:
        return None
    pid, uid, _gid = struct.unpack("3i", raw)
    return pid, uid


def clean_name(value: Any) -> str:
    """A console's own name from its ``hello``, printable and short (it goes into log lines)."""
    text = value if isinstance(value, str) else ""
    text = "".join(c for c in text if c.isprintable())[:NAME_CHARS].strip()
    return text or "console"


def check_socket_free(path: Path) -> None:
    """Raise :class:`ControlSocketError` if a daemon answers at ``path``; remove a stale one.

    A socket file left by a daemon that died is stale: connecting to it is refused. Anything
    else at that path (a regular file) is not ours to remove.
    """
    try:
        mode = path.lstat().st_mode
    except FileNotFoundError:
        return
    if not stat.S_ISSOCK(mode):
        raise ControlSocketError(f"control socket {path}: exists and is not a socket")
    probe = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    try:
        probe.settimeout(1.0)
        probe.connect(str(path))
    except (ConnectionRefusedError, FileNotFoundError):
        log.info("removing the stale control socket %s", path)
        with contextlib.suppress(FileNotFoundError):
            path.unlink()
        return
    except OSError as exc:
        raise ControlSocketError(f"control socket {path}: {exc.strerror or exc}") from None
    finally:
        probe.close()
    raise ControlSocketError(
        f"control socket {path} is in use: another daemon is running there "
        "(stop it, or set [control] socket to another path)"
    )


class ControlServer:
    """Serves a session's feed and actions on a UNIX socket (see the module docstring)."""

    def __init__(self, session: Session, feed: Feed, settings: ControlSettings) -> None:
        self.session = session
        self.feed = feed
        self.settings = settings
        self.path = settings.socket_path()
        self.outbox = Outbox("control", settings.client_buffer_bytes, log)
        self.consoles: dict[int, _Console] = {}
        #: seconds a connection to the path has to say hello (an adopted one: no deadline)
        self.hello_timeout_s = HELLO_TIMEOUT_S
        self._server: asyncio.AbstractServer | None = None
        self._inode: int | None = None
        self._tasks: set[asyncio.Task[None]] = set()
        self._closing = False  # close() began: the connections' cancellation is ours
        self._stream_task: asyncio.Task[None] | None = None
        self._wake = asyncio.Event()
        self._next_id = 0
        self._sent_snapshot: Snapshot | None = None
        self._sent_joints_t = float("-inf")
        self._sent_log_seq = 0
        #: Lines refused (garbage, too long, unknown actions), all consoles together.
        self.rejected = 0
        self.refused_connections = 0

    # -- life cycle ----------------------------------------------------------------------
    async def start(self) -> None:
        """Listen at the socket path with its mode; raises :class:`ControlSocketError`."""
        path = self.path
        group_id = self._group_id()
        path.parent.mkdir(
            mode=0o750 if group_id is not None else 0o700, parents=True, exist_ok=True
        )
        check_socket_free(path)
        sock = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        # The socket file is created by bind() with the process's umask: bind under a umask
        # that leaves it the owner's only, so it is never reachable by others, even briefly.
        old_umask = os.umask(0o177)
        try:
            sock.bind(str(path))
        except OSError as exc:
            sock.close()
            raise ControlSocketError(f"control socket {path}: {exc.strerror or exc}") from None
        finally:
            os.umask(old_umask)
        if group_id is not None:
            os.chown(path, -1, group_id)
            os.chmod(path, 0o660)
        self._inode = path.stat().st_ino
        self._server = await streams.start_unix_server(
            self._accept, sock=sock, limit=MAX_REQUEST_BYTES
        )
        self.feed.on_snapshot.append(self._snapshot_taken)
        self._stream_task = asyncio.ensure_future(self._stream())
        log.info("control socket: %s (mode %o)", path, stat.S_IMODE(path.stat().st_mode))

    def _group_id(self) -> int | None:
        if not self.settings.group:
            return None
        try:
            return grp.getgrnam(self.settings.group).gr_gid
        except KeyError:
            raise ControlSocketError(
                f"control socket: [control] group {self.settings.group!r} does not exist"
            ) from None

    async def close(self, reason: str = "the daemon stopped") -> None:
        """Tell every console the daemon stops, close them and remove the socket file."""
        self._closing = True
        with contextlib.suppress(ValueError):
            self.feed.on_snapshot.remove(self._snapshot_taken)
        if self._server is None:
            return
        self._server.close()
        self._server = None
        if self._stream_task is not None:
            self._stream_task.cancel()
            await asyncio.gather(self._stream_task, return_exceptions=True)
        self._send_stream()  # the last snapshot, with the arm at rest
        self.outbox.send(encode({"t": "closing", "reason": reason}))
        for console in list(self.consoles.values()):
            with contextlib.suppress(Exception):
                await asyncio.wait_for(console.writer.drain(), 1.0)
        for task in list(self._tasks):
            task.cancel()
        if self._tasks:
            await asyncio.gather(*self._tasks, return_exceptions=True)
        with contextlib.suppress(OSError):
            if self.path.stat().st_ino == self._inode:  # not a socket someone else made since
                self.path.unlink()
        log.info("control socket closed")

    # -- connections ---------------------------------------------------------------------
    def adopt(self, sock: socket.socket) -> None:
        """Serve ``sock``, a connected socket, as if it had connected to the socket path:
        the console's own process (``rx90tui`` draws its console in a process of its own,
        :func:`rx90tui.console.app.run_console`) is this session's from its start, over one
        end of a socket pair, whatever the socket path and even before anyone else may
        attach. On the daemon's loop."""
        task = asyncio.ensure_future(self._adopted(sock))
        self._tasks.add(task)
        task.add_done_callback(self._tasks.discard)

    async def _adopted(self, sock: socket.socket) -> None:
        reader, writer = await streams.open_unix_connection(sock, limit=MAX_REQUEST_BYTES)
        await self._accept(reader, writer, adopted=True)

    def count(self, *, read_only: bool) -> int:
        """Consoles attached (greeted) that are read-only, or read-write."""
        return sum(c.greeted and c.read_only == read_only for c in self.consoles.values())

    async def _refuse(self, writer: asyncio.StreamWriter, who: str, why: str) -> None:
        self.refused_connections += 1
        log.warning("refused a console (%s): %s", who, why)
        writer.write(encode({"t": "refused", "error": why}))
        with contextlib.suppress(Exception):
            await asyncio.wait_for(writer.drain(), 1.0)
        writer.close()

    async def _accept(
        self,
        reader: asyncio.StreamReader,
        writer: asyncio.StreamWriter,
        adopted: bool = False,
    ) -> None:
        creds = peer_credentials(writer)
        pid = f"pid {creds[0]}" if creds else "pid ?"
        # Connections that have not said hello yet are bounded on their own: they cannot
        # know yet whether they are operators or observers.
        if sum(not c.greeted for c in self.consoles.values()) >= self.settings.max_clients:
            why = f"limit of {self.settings.max_clients} connections waiting for their hello"
            await self._refuse(writer, pid, why)
            return
        self._next_id += 1
        console = _Console(self._next_id, pid, writer)
        console.extra["pid"] = pid
        self.consoles[console.client_id] = console
        task = asyncio.current_task()
        assert task is not None
        self._tasks.add(task)
        # One line reader for the whole connection: a request sent in the same write as
        # the hello is in its buffer, and is served next (issue 21, fault 4).
        lines = read_lines(reader, MAX_REQUEST_BYTES)
        try:
            hello_timeout_s = None if adopted else self.hello_timeout_s
            async with asyncio.timeout(hello_timeout_s):  # (None: no deadline)
                await self._hello(console, lines)
            if console.greeted:
                await self._serve(console, lines)
            elif console.refusal:
                await self._refuse(writer, console.name, console.refusal)
        except TimeoutError:
            log.warning("console %s: no hello within %g s: closed", console.name, hello_timeout_s)
        except (ConnectionError, asyncio.IncompleteReadError):
            pass
        except asyncio.CancelledError:
            if not self._closing:
                raise
            # close() cancelled it: end normally (a task of start_unix_server that ends
            # cancelled is an ERROR traceback on CPython 3.11: see rx90tui.net.server)
        finally:
            self._tasks.discard(task)
            self.consoles.pop(console.client_id, None)
            self.outbox.remove(console.client_id)
            if console.greeted:
                log.info("console %s detached", console.name)
            await lines.aclose()
            writer.close()

    async def _hello(self, console: _Console, lines: AsyncIterator[bytes | object]) -> None:
        async for line in lines:
            try:
                message = self._decode(line)
                if message["t"] != "hello":
                    raise BadLine('say "hello" first')
            except BadLine as exc:
                self._refuse_line(console, exc.reason)
                continue
            console.read_only = message.get("read_only") is not False
            console.name = f"{clean_name(message.get('name'))} {console.extra['pid']}"
            console.refusal = self._no_slot(console.read_only)
            if console.refusal:
                return
            console.greeted = True
            mode = "read-only" if console.read_only else "read-write"
            log.info("console %s attached (%s)", console.name, mode)
            self._write(
                console, {"t": "welcome", "name": console.name, "read_only": console.read_only}
            )
            self._send_initial(console)
            self.outbox.add(console.client_id, console.name, console.writer)
            return

    def _no_slot(self, read_only: bool) -> str:
        """Why a console of this kind cannot attach now ("" if it can): read-only consoles
        and read-write ones each have their own limit."""
        if read_only and self.count(read_only=True) >= self.settings.max_observers:
            return f"limit of {self.settings.max_observers} read-only consoles (observers)"
        if not read_only and self.count(read_only=False) >= self.settings.max_clients:
            return f"limit of {self.settings.max_clients} read-write consoles"
        return ""

    async def _serve(self, console: _Console, lines: AsyncIterator[bytes | object]) -> None:
        async for line in lines:
            try:
                message = self._decode(line)
                if message["t"] != "do":
                    raise BadLine(f"unknown message type {message['t'][:32]!r}")
                rid, op, args = parse_request(message)
            except BadLine as exc:
                self._refuse_line(console, exc.reason)
                continue
            self._write(console, await self._run(console, rid, op, args))

    def _decode(self, line: bytes | object) -> dict[str, Any]:
        if line is TOO_LONG:
            raise BadLine(f"line longer than {MAX_REQUEST_BYTES} bytes")
        assert isinstance(line, bytes)
        return decode(line, REQUEST_TYPES, bounded=True)

    def _refuse_line(self, console: _Console, why: str) -> None:
        self.rejected += 1
        console.errors += 1
        log.warning("console %s: bad line: %s", console.name, why)
        self._write(console, {"t": "error", "error": why})

    def _write(self, console: _Console, message: dict[str, Any]) -> None:
        transport = console.writer.transport
        if transport is None or transport.is_closing():
            return  # it left mid-action: the action is done, nobody to tell
        console.writer.write(encode(message))

    # -- actions -------------------------------------------------------------------------
    async def _run(
        self, console: _Console, rid: int, op: str, args: dict[str, Any]
    ) -> dict[str, Any]:
        """Run one action on the daemon's loop; the ``done`` message with its outcome (an
        action that waits for the disk, a recording's start or stop, is awaited: the loop goes
        on meanwhile, and this console's next request waits for it)."""
        console.requests += 1
        if console.read_only and op not in READ_ONLY_OPS:
            why = f"this console is read-only: {op.replace('_', ' ')} refused"
            log.warning("console %s: %s", console.name, why)
            return {"t": "done", "id": rid, "ok": False, "error": why}
        try:
            result = self._action(console, op, args)
            if inspect.isawaitable(result):
                result = await result
        except (ValueError, TypeError, KeyError) as exc:
            console.errors += 1
            why = str(exc) or type(exc).__name__
            if op != "note":
                log.warning("console %s: %s refused: %s", console.name, op, why)
            return {"t": "done", "id": rid, "ok": False, "error": why}
        except Exception as exc:  # a daemon bug must be told to the console, not kill its link
            console.errors += 1
            log.exception("console %s: %s failed", console.name, op)
            return {"t": "done", "id": rid, "ok": False, "error": f"{op} failed: {exc}"}
        if op != "note":
            log.info("console %s: %s: done", console.name, _show_action(op, args))
        return {"t": "done", "id": rid, "ok": True, "result": result}

    def _action(self, console: _Console, op: str, args: dict[str, Any]) -> Any:
        ops = self.session.operations  # the daemon's one set of commands
        source = console.source
        match op:
            case "set_param":
                return ops.set_params({_text(args, "name"): args["value"]}, source)
            case "toggle":
                return ops.toggle(_text(args, "name"), source)
            case "operator_stop":
                return ops.stop(source)
            case "clear_holds":
                return ops.clear_holds(source)
            case "set_platform":
                return ops.set_platform(
                    _int(args, "number"), _text(args, "host"), _int(args, "port"), source
                )
            case "move":
                order = args.get("order")
                if not isinstance(order, MoveOrder):
                    raise ValueError("a move needs its order (a MoveOrder value)")
                return ops.move(order, source)
            case "reload_scene":
                return ops.reload_scene(source)
            case "start_recording":
                path = args.get("path")
                file = path if isinstance(path, str) and path else None
                return self._recorded(ops.start_recording(file, source))
            case "stop_recording":
                return self._recorded(ops.stop_recording(source))
            case "note":
                level = args.get("level", logging.INFO)
                level = min(level, logging.WARNING) if isinstance(level, int) else logging.INFO
                logging.getLogger("rx90tui.console").log(
                    level, "[%s] %s", console.name, str(args.get("message", ""))[:500]
                )
                return None
        raise ValueError(f"unknown action {op!r}")

    async def _recorded(self, change: Awaitable[str]) -> str:
        """A recording started or stopped: its file (absolute), once the change is made."""
        result = await change
        self.feed.take_snapshot()
        return result

    # -- the stream ----------------------------------------------------------------------
    def _snapshot_taken(self, _snap: Snapshot) -> None:
        self._wake.set()

    async def _stream(self) -> None:
        """Send what is new to every console: at each snapshot, and every STREAM_PERIOD_S."""
        while True:
            await wait_event(self._wake, STREAM_PERIOD_S)
            self._wake.clear()
            if self.outbox.clients:
                self._send_stream()
            else:  # nobody listens: encode nothing, but do not send old news to the next one
                self._sent_snapshot = self.feed.snapshot()
                self._sent_log_seq = self.feed.log.seq
                latest = self.feed.latest_joints()
                if latest is not None:
                    self._sent_joints_t = latest.t

    def _send_stream(self) -> None:
        snap = self.feed.snapshot()
        if snap is not None and snap is not self._sent_snapshot:
            self._sent_snapshot = snap
            self.outbox.send(encode({"t": "snapshot", "snapshot": snap}))
        joints = self.feed.joints_after(self._sent_joints_t)
        if joints:
            self._sent_joints_t = joints[-1].t
            self.outbox.send(encode({"t": "joints", "readings": _joint_rows(joints)}))
        lines = self.feed.log_since(self._sent_log_seq)[-LOG_BATCH:]
        if lines:
            self._sent_log_seq = lines[-1].seq
            self.outbox.send(encode({"t": "log", "lines": lines}))

    def _send_initial(self, console: _Console) -> None:
        """What a console shows at once: the snapshot, the recent joints and log lines."""
        snap = self.feed.snapshot()
        if snap is not None:
            self._write(console, {"t": "snapshot", "snapshot": snap})
        history = self.feed.joint_history(HISTORY_ON_ATTACH_S)
        # only up to what the stream has sent: the next batch carries the rest, no duplicate
        history = [r for r in history if r.t <= self._sent_joints_t]
        if history:
            self._write(console, {"t": "joints", "readings": _joint_rows(history)})
        lines = [
            line for line in self.feed.log_since(0)[-LOG_BATCH:] if line.seq <= self._sent_log_seq
        ]
        if lines:
            self._write(console, {"t": "log", "lines": lines})


def _joint_rows(readings: list[JointReading]) -> list[list[Any]]:
    """Joint readings as compact rows ``[t, measured..., commanded...]`` (not tagged objects:
    at 50 Hz the tags would be most of the bytes)."""
    return [[r.t, list(r.measured_rad), list(r.commanded_rad)] for r in readings]


def _text(args: dict[str, Any], key: str) -> str:
    value = args.get(key)
    if not isinstance(value, str):
        raise ValueError(f"{key} must be a string")
    return value


def _int(args: dict[str, Any], key: str) -> int:
    value = args.get(key)
    if isinstance(value, bool) or not isinstance(value, int):
        raise ValueError(f"{key} must be an integer")
    return value


def _show_action(op: str, args: dict[str, Any]) -> str:
    """``op`` and its arguments for a log line, bounded."""
    shown = " ".join(f"{k}={v}" for k, v in args.items())
    return f"{op} {shown}"[:200] if shown else op
