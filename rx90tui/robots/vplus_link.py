"""The V+ terminal link: pyserial on its own thread, one command in flight at a time.

Commands are queued by priority (an ``urgent`` command — the stop — goes ahead of everything
queued, and the queued motion is dropped) and run one by one on the link's thread: write the
command and CR, read until :func:`~rx90tui.robots.vplus_protocol.split_reply` finds its prompt
or its question, answer the question when the caller gave an answer. The event loop awaits a
future and never blocks. Output that arrives between commands (an E-stop report, …) is handed
to ``on_stray``.

Timeouts are wall-clock seconds (the serial line is real I/O, not the daemon's clock).
"""

from __future__ import annotations

import asyncio
import contextlib
import itertools
import logging
import queue
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import serial

from rx90tui.robots.vplus_protocol import Reply, normalise, split_reply

log = logging.getLogger(__name__)

#: How long one serial read waits for a byte (s): the granularity of timeouts and of stop.
_READ_SLICE_S = 0.02


class LinkError(Exception):
    """The link failed: ``command`` is what was in flight ("" when none)."""

    def __init__(self, command: str, reason: str) -> None:
        super().__init__(f"{reason} (command {command!r})" if command else reason)
        self.command = command
        self.reason = reason


class LinkTimeout(LinkError):
    """The controller did not finish its reply in time (silent, or the cable is out)."""


class LinkLost(LinkError):
    """The serial device failed (unplugged adapter, closed port)."""


class CommandDropped(LinkError):
    """The command was dropped from the queue before it ran (a stop went ahead of it)."""


@dataclass(order=True)
class _Job:
    priority: int
    seq: int
    command: str = field(compare=False)
    timeout_s: float = field(compare=False)
    answer: str | None = field(compare=False)
    droppable: bool = field(compare=False)
    done: Callable[[Reply | None, BaseException | None], None] = field(compare=False)
    #: a raw exchange (the streaming program): the reply is the first line this accepts
    until: Callable[[str], bool] | None = field(default=None, compare=False)


_URGENT, _NORMAL = 0, 1
_CLOSE = "\x00close"


class VPlusLink:
    """One serial port to a V+ controller; see the module docstring.

    ``device``: the port path; ``baud``: 8N1 at this rate; ``on_stray(line)``: called on the
    link's thread for output nobody asked for.
    """

    def __init__(
        self,
        device: str,
        baud: int = 9600,
        *,
        on_stray: Callable[[str], None] | None = None,
    ) -> None:
        self.device = device
        self.baud = int(baud)
        self._on_stray = on_stray
        self._serial: serial.Serial | None = None
        self._jobs: queue.PriorityQueue[_Job] = queue.PriorityQueue()
        self._seq = itertools.count()
        self._thread: threading.Thread | None = None
        self._pending = ""  # text read but not yet part of a reply
        self.bytes_sent = 0
        self.bytes_read = 0
        self.in_flight: str | None = None

    # --- life --------------------------------------------------------------------------
    def open(self) -> None:
        """Open the port (blocking: call it off the loop) and start the link's thread."""
        port = serial.Serial()
        port.port = self.device
        port.baudrate = self.baud
        port.bytesize, port.parity, port.stopbits = 8, "N", 1
        port.timeout = _READ_SLICE_S
        port.write_timeout = 2.0
        try:
            port.open()
        except (serial.SerialException, OSError) as exc:
            raise LinkLost("", f"cannot open {self.device}: {exc}") from None
        self._serial = port
        self._thread = threading.Thread(target=self._run, name=f"vplus {self.device}", daemon=True)
        self._thread.start()

    @property
    def is_open(self) -> bool:
        return self._serial is not None and self._thread is not None and self._thread.is_alive()

    def close(self) -> None:
        """Stop the thread (after the command in flight) and close the port; queued commands
        fail with :class:`CommandDropped`."""
        thread = self._thread
        if thread is not None and thread.is_alive():
            self._jobs.put(_Job(_URGENT, -1, _CLOSE, 0.0, None, False, lambda r, e: None))
            thread.join(10.0)
        self._thread = None
        self._drop_all("the link closed")
        if self._serial is not None:
            with contextlib.suppress(serial.SerialException, OSError):
                self._serial.close()
            self._serial = None

    # --- commands ----------------------------------------------------------------------
    async def run(
        self,
        command: str,
        *,
        timeout_s: float,
        answer: str | None = None,
        urgent: bool = False,
        droppable: bool = False,
    ) -> Reply:
        """Send ``command``, wait for its reply (its prompt, or its question when there is no
        ``answer``). ``urgent``: ahead of everything queued, and the queued ``droppable``
        commands are dropped. Raises :class:`LinkError`."""
        return await self._submit(command, timeout_s, answer, urgent, droppable, None)

    async def _submit(
        self,
        command: str,
        timeout_s: float,
        answer: str | None,
        urgent: bool,
        droppable: bool,
        until: Callable[[str], bool] | None,
    ) -> Reply:
        if not self.is_open:
            raise LinkLost(command, f"the link to {self.device} is not open")
        loop = asyncio.get_running_loop()
        future: asyncio.Future[Reply] = loop.create_future()

        def done(reply: Reply | None, error: BaseException | None) -> None:
            def settle() -> None:
                if future.done():
                    return
                if error is not None:
                    future.set_exception(error)
                else:
                    future.set_result(reply)  # type: ignore[arg-type]

            # a closed loop (RuntimeError): nobody waits any more
            with contextlib.suppress(RuntimeError):
                loop.call_soon_threadsafe(settle)

        if urgent:
            self._drop_droppable()
        self._jobs.put(
            _Job(
                _URGENT if urgent else _NORMAL,
                next(self._seq),
                command,
                timeout_s,
                answer,
                droppable,
                done,
                until,
            )
        )
        return await future

    async def exchange(
        self,
        line: str,
        until: Callable[[str], bool],
        *,
        timeout_s: float,
        urgent: bool = False,
        droppable: bool = False,
    ) -> Reply:
        """A raw exchange with a program that owns the terminal (no monitor echo or prompt):
        send ``line`` and CR, read lines until one that ``until`` accepts (a whole line, or a
        pending partial one: the prompt ``.`` has no line end). The reply's ``lines`` are the
        lines read, the accepted one last; ``error`` the first ``*`` line among them (so
        ``until`` should accept ``*`` lines: an error ends the exchange).
        Otherwise as :meth:`run`."""
        return await self._submit(line, timeout_s, None, urgent, droppable, until)

    def _drop_droppable(self) -> None:
        kept: list[_Job] = []
        while True:
            try:
                job = self._jobs.get_nowait()
            except queue.Empty:
                break
            if job.droppable:
                job.done(None, CommandDropped(job.command, "dropped: a stop went ahead of it"))
            else:
                kept.append(job)
        for job in kept:
            self._jobs.put(job)

    def _drop_all(self, why: str) -> None:
        while True:
            try:
                job = self._jobs.get_nowait()
            except queue.Empty:
                return
            if job.command != _CLOSE:
                job.done(None, CommandDropped(job.command, why))

    # --- the thread --------------------------------------------------------------------
    def _run(self) -> None:
        while True:
            job = self._jobs.get()
            if job.command == _CLOSE:
                return
            self.in_flight = job.command
            try:
                if job.until is not None:
                    reply = self._exchange(job.command, job.timeout_s, job.until)
                else:
                    reply = self._transact(job.command, job.timeout_s, job.answer)
            except LinkError as exc:
                job.done(None, exc)
                if isinstance(exc, LinkLost):
                    self._drop_all(str(exc))
                    return
            except Exception as exc:  # a bug must fail the command, not kill the thread silently
                log.exception("V+ link: command %r failed", job.command)
                job.done(None, LinkError(job.command, f"link failure: {exc!r}"))
            else:
                job.done(reply, None)
            finally:
                self.in_flight = None

    def _transact(self, command: str, timeout_s: float, answer: str | None) -> Reply:
        port = self._serial
        assert port is not None
        self._flush_stray(port)
        self._write(port, command)
        deadline = time.monotonic() + timeout_s
        text = ""
        first: Reply | None = None
        current = command
        while True:
            split = split_reply(current, text)
            if split is not None:
                reply, rest = split
                if reply.question is not None and answer is not None and first is None:
                    # answer once; the reply goes on after the answer's echo
                    first = reply
                    current, text = answer, ""
                    self._write(port, answer)
                    continue
                self._pending = rest
                if self._on_stray is not None:
                    for line in reply.stray:  # printed before our echo: nobody asked for it
                        self._on_stray(line)
                if first is not None:
                    return Reply(
                        command,
                        first.lines + (first.question or "",) + reply.lines,
                        reply.error or first.error,
                        reply.question,
                        first.stray + reply.stray,
                    )
                return reply
            if time.monotonic() > deadline:
                got = normalise(text).strip().replace("\n", " | ")
                raise LinkTimeout(command, f"no reply within {timeout_s:g} s (got {got[-120:]!r})")
            text += self._read(port, command)

    def _exchange(self, line: str, timeout_s: float, until: Callable[[str], bool]) -> Reply:
        port = self._serial
        assert port is not None
        self._write(port, line)
        deadline = time.monotonic() + timeout_s
        text = self._pending
        self._pending = ""
        while True:
            parts = normalise(text).split("\n")
            seen: list[str] = []
            for i, raw in enumerate(parts):
                got = raw.strip()
                if not got:
                    continue
                partial = i == len(parts) - 1
                if partial and got != ".":
                    break  # a line still arriving (only the prompt comes without an end)
                seen.append(got)
                if until(got):
                    rest = "\n".join(parts[i + 1 :]) if i + 1 < len(parts) else ""
                    self._pending = rest
                    errors = [x for x in seen if x.startswith("*")]
                    return Reply(line, tuple(seen), errors[0] if errors else None)
            if time.monotonic() > deadline:
                got = normalise(text).strip().replace("\n", " | ")
                raise LinkTimeout(line, f"no reply within {timeout_s:g} s (got {got[-120:]!r})")
            text += self._read(port, line)

    def _write(self, port: serial.Serial, command: str) -> None:
        data = command.encode("ascii") + b"\r"
        try:
            port.write(data)
            port.flush()
        except (serial.SerialException, OSError) as exc:
            raise LinkLost(command, f"write to {self.device} failed: {exc}") from None
        self.bytes_sent += len(data)

    def _read(self, port: serial.Serial, command: str) -> str:
        try:
            waiting = port.in_waiting
            data = port.read(waiting or 1)
        except (serial.SerialException, OSError) as exc:
            raise LinkLost(command, f"read from {self.device} failed: {exc}") from None
        self.bytes_read += len(data)
        return data.decode("ascii", errors="replace")

    def _flush_stray(self, port: serial.Serial) -> None:
        """Output since the last reply (unsolicited): report it, line by line."""
        try:
            waiting = port.in_waiting
            data = port.read(waiting) if waiting else b""
        except (serial.SerialException, OSError) as exc:
            raise LinkLost("", f"read from {self.device} failed: {exc}") from None
        self.bytes_read += len(data)
        text = normalise(self._pending + data.decode("ascii", errors="replace"))
        self._pending = ""
        for line in text.split("\n"):
            line = line.strip()
            if line and line != "." and self._on_stray is not None:
                self._on_stray(line)
