"""The V+ terminal link: pyserial on its own thread, one command in flight at a time.

How the real terminal behaves (README "Connecting the real RX90"; sources: the published
driver that moves an RX90 over this terminal, ``sdobz/staubli_robot``
``staubli/robot/machine.py``, and the Adept V+ Language User's Guide v17, terminal keys
p. 202): a command ends with CR; the controller may echo it; its output follows, then the
``.`` prompt. **``do move`` returns its prompt only when the motion is done**, and until then
the terminal reads nothing but **Ctrl-C**, which aborts the current monitor command.

So:

- Commands wait in one queue that one lock guards (:class:`_Job`; ``urgent`` ones go to its
  head); the link's thread takes them one by one: write the command and CR, read until
  :func:`~rx90tui.robots.vplus_protocol.split_reply` finds its prompt or its question
  (answered when the caller gave an answer). Each job has its own deadline: a move's comes
  from the move (the caller says how long the controller needs).
- :meth:`VPlusLink.interrupt` writes ``\\x03`` to the port **at once**, from any thread,
  bypassing the queue, while a command is in flight, and cancels the queued ``droppable``
  jobs (motion): none of them is written after it. The command in flight then ends at the
  prompt that follows, within ``interrupt_timeout_s``.
- A job whose awaiting task is cancelled before it is written is never written.
- The echo is tolerated, not required; CR LF and LF both end lines.

The event loop awaits a future and never blocks. Output that arrives between commands (an
E-stop report, …) is handed to ``on_stray``. Timeouts are wall-clock seconds (the serial line
is real I/O, not the daemon's clock).
"""

from __future__ import annotations

import asyncio
import contextlib
import dataclasses
import logging
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass

import serial

from rx90tui.robots.vplus_protocol import Reply, normalise, split_reply
from rx90tui.workers import Worker, call_soon_guarded, os_error_words

log = logging.getLogger(__name__)

#: How long one serial read waits for a byte (s): the granularity of timeouts and of stop.
_READ_SLICE_S = 0.01

#: Ctrl-C: aborts the monitor command in progress (V+ terminal keys).
CTRL_C = b"\x03"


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
    """The command was never written: a stop went ahead of it, or its caller gave up."""


_QUEUED, _WRITTEN, _CANCELLED, _DONE = "queued", "written", "cancelled", "done"


@dataclass(eq=False)
class _Job:
    command: str
    timeout_s: float
    answer: str | None
    droppable: bool
    done: Callable[[Reply | None, BaseException | None], None]
    #: a raw exchange (the streaming program): the reply is the first line this accepts
    until: Callable[[str], bool] | None = None
    state: str = _QUEUED
    deadline: float = 0.0  # wall clock, set when written; an interrupt shortens it
    interrupted: bool = False  # Ctrl-C was written while it was in flight
    #: its caller gave up (the awaited future is cancelled): read from the link's thread,
    #: because ``Task.cancel`` cancels the future at once, before the task's own ``except``
    abandoned: Callable[[], bool] = lambda: False


_CLOSE = "\x00close"


class VPlusLink:
    """One serial port to a V+ controller; see the module docstring.

    ``device``: the port path; ``baud``: 8N1 at this rate; ``on_stray(line)``: called on the
    link's thread for output nobody asked for; ``interrupt_timeout_s``: how long the command
    in flight may take to end after a Ctrl-C.
    """

    def __init__(
        self,
        device: str,
        baud: int = 9600,
        *,
        on_stray: Callable[[str], None] | None = None,
        interrupt_timeout_s: float = 2.0,
    ) -> None:
        self.device = device
        self.baud = int(baud)
        self.interrupt_timeout_s = float(interrupt_timeout_s)
        self._on_stray = on_stray
        self._serial: serial.Serial | None = None
        self._jobs: deque[_Job] = deque()
        self._lock = threading.Condition()  # guards _jobs, _taken, _current and job states
        self._write_lock = threading.Lock()  # one writer on the port at a time
        self._taken: _Job | None = None  # taken by the thread, not yet written
        self._current: _Job | None = None  # written, its reply not finished
        self._worker: Worker | None = None
        self._closed = False  # no job is taken any more (set under _lock, with the last drop)
        self._pending = ""  # text read but not yet part of a reply
        self.echo_seen = False  # this controller echoes: a prompt before the echo is stray
        self.bytes_sent = 0
        self.bytes_read = 0
        #: wall-clock times (``time.monotonic``) at which Ctrl-C was written
        self.interrupts: list[float] = []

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
            raise LinkLost("", f"cannot open {self.device}: {os_error_words(exc)}") from None
        self._serial = port
        self._worker = Worker(f"vplus {self.device}", lambda worker: self._run())
        self._worker.start()

    @property
    def is_open(self) -> bool:
        return (
            not self._closed
            and self._serial is not None
            and self._worker is not None
            and self._worker.alive
        )

    @property
    def in_flight(self) -> str | None:
        """The command written whose reply is not finished, if any."""
        job = self._current
        return None if job is None else job.command

    def close(self) -> None:
        """Stop the thread (after the command in flight) and close the port; queued commands
        fail with :class:`CommandDropped`. Blocking: call it off the loop."""
        worker, self._worker = self._worker, None
        with self._lock:  # from now on a new command fails at once: none can be left waiting
            self._closed = True
            if worker is not None and worker.alive:
                self._jobs.appendleft(_Job(_CLOSE, 0.0, None, False, lambda r, e: None))
                self._lock.notify()
        if worker is not None:
            worker.stop_blocking(10.0)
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
        ``answer``) at most ``timeout_s`` after it is written. ``urgent``: ahead of everything
        queued; ``droppable``: motion, cancelled by :meth:`interrupt`. Raises
        :class:`LinkError`."""
        return await self._submit(_Job(command, timeout_s, answer, droppable, _no_done), urgent)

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
        job = _Job(line, timeout_s, None, droppable, _no_done, until)
        return await self._submit(job, urgent)

    async def _submit(self, job: _Job, urgent: bool) -> Reply:
        if not self.is_open:
            raise LinkLost(job.command, f"the link to {self.device} is not open")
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

            call_soon_guarded(loop, settle)  # a closed loop: nobody waits any more

        job.done = done
        job.abandoned = future.cancelled
        with self._lock:  # checked and queued at once: a closing link drops or refuses it
            if self._closed:
                raise LinkLost(job.command, f"the link to {self.device} is closed")
            if urgent:
                self._jobs.appendleft(job)
            else:
                self._jobs.append(job)
            self._lock.notify()
        try:
            return await future
        except asyncio.CancelledError:
            with self._lock:  # not written yet: it never will be
                if job.state == _QUEUED:
                    job.state = _CANCELLED
                    with contextlib.suppress(ValueError):
                        self._jobs.remove(job)
            raise

    def interrupt(self) -> bool:
        """The stop, from any thread, never queued: cancel every queued motion command and
        write Ctrl-C at once if a motion command (``droppable``) is in flight (its reply then ends at the prompt that
        follows, within ``interrupt_timeout_s``). True if Ctrl-C was written."""
        with self._write_lock:
            with self._lock:
                self._cancel_queued_motion()
                job = self._current
                if job is None or job.state != _WRITTEN or job.interrupted or not job.droppable:
                    return False  # nothing in flight, or not motion (a `where` is not cut)
                job.interrupted = True
                job.deadline = min(job.deadline, time.monotonic() + self.interrupt_timeout_s)
            port = self._serial
            if port is None:
                return False
            try:
                port.write(CTRL_C)
                port.flush()
            except (serial.SerialException, OSError) as exc:
                log.error("V+ link: Ctrl-C not written to %s: %s", self.device, exc)
                return False
            self.bytes_sent += 1
            self.interrupts.append(time.monotonic())
            return True

    def interrupt_queued(self) -> None:
        """Cancel every queued motion command (none is written after this); no Ctrl-C."""
        with self._lock:
            self._cancel_queued_motion()

    def _cancel_queued_motion(self) -> None:
        for job in [*self._jobs, *([self._taken] if self._taken else [])]:
            if job.droppable and job.state == _QUEUED:
                job.state = _CANCELLED
                job.done(None, CommandDropped(job.command, "dropped: a stop went ahead"))
        self._jobs = deque(j for j in self._jobs if j.state == _QUEUED)

    def _drop_all(self, why: str) -> None:
        with self._lock:
            jobs, self._jobs = list(self._jobs), deque()
            for job in jobs:
                if job.command != _CLOSE and job.state == _QUEUED:
                    job.state = _CANCELLED
                    job.done(None, CommandDropped(job.command, why))

    # --- the thread --------------------------------------------------------------------
    def _take(self) -> _Job:
        with self._lock:
            while True:
                while not self._jobs:
                    self._lock.wait()
                job = self._jobs.popleft()
                if job.state == _QUEUED:
                    self._taken = job
                    return job

    def _run(self) -> None:
        while True:
            job = self._take()
            if job.command == _CLOSE:
                self._taken = None
                return
            try:
                reply = self._perform(job)
            except LinkError as exc:
                job.done(None, exc)
                if isinstance(exc, LinkLost):
                    with self._lock:
                        self._closed = True  # the port is gone: nothing more is queued
                    self._drop_all(str(exc))
                    return
            except Exception as exc:  # a bug must fail the command, not kill the thread silently
                log.exception("V+ link: command %r failed", job.command)
                job.done(None, LinkError(job.command, f"link failure: {exc!r}"))
            else:
                if reply is not None:
                    job.done(reply, None)
            finally:
                with self._lock:
                    self._taken = None
                    self._current = None
                    if job.state == _WRITTEN:
                        job.state = _DONE

    def _perform(self, job: _Job) -> Reply | None:
        port = self._serial
        assert port is not None
        if job.until is None:
            self._flush_stray(port)
        with self._write_lock:
            with self._lock:
                if job.state != _QUEUED or job.abandoned():
                    job.state = _CANCELLED
                    return None  # cancelled between the queue and the port: never written
                job.state = _WRITTEN
                written = time.monotonic()
                job.deadline = written + job.timeout_s
                self._taken, self._current = None, job
            self._write(port, job.command)
        reply = self._exchange(port, job) if job.until is not None else self._transact(port, job)
        return dataclasses.replace(
            reply,
            interrupted=reply.interrupted or job.interrupted,
            elapsed_s=time.monotonic() - written,
        )

    def _expired(self, job: _Job, text: str) -> None:
        if time.monotonic() > job.deadline:
            got = normalise(text).strip().replace("\n", " | ")
            after = " after Ctrl-C" if job.interrupted else ""
            raise LinkTimeout(
                job.command, f"no reply within {job.timeout_s:.3g} s{after} (got {got[-120:]!r})"
            )

    def _transact(self, port: serial.Serial, job: _Job) -> Reply:
        text = ""
        first: Reply | None = None
        current = job.command
        while True:
            split = split_reply(current, text, expect_echo=self.echo_seen)
            if split is not None:
                reply, rest = split
                if reply.echoed:
                    self.echo_seen = True
                if reply.question is not None and job.answer is not None and first is None:
                    # answer once; the reply goes on after the answer's echo
                    first = reply
                    current, text = job.answer, ""
                    with self._write_lock:
                        self._write(port, job.answer)
                    continue
                self._pending = rest
                if self._on_stray is not None:
                    for line in reply.stray:  # printed before our echo: nobody asked for it
                        self._on_stray(line)
                if first is not None:
                    return Reply(
                        job.command,
                        first.lines + (first.question or "",) + reply.lines,
                        reply.error or first.error,
                        reply.question,
                        first.stray + reply.stray,
                    )
                return reply
            self._expired(job, text)
            text += self._read(port, job.command)

    def _exchange(self, port: serial.Serial, job: _Job) -> Reply:
        assert job.until is not None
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
                if job.until(got):
                    rest = "\n".join(parts[i + 1 :]) if i + 1 < len(parts) else ""
                    self._pending = rest
                    errors = [x for x in seen if x.startswith("*")]
                    return Reply(job.command, tuple(seen), errors[0] if errors else None)
            self._expired(job, text)
            text += self._read(port, job.command)

    def _write(self, port: serial.Serial, command: str) -> None:
        data = command.encode("ascii") + b"\r"
        try:
            port.write(data)
            port.flush()
        except (serial.SerialException, OSError) as exc:
            raise LinkLost(
                command, f"write to {self.device} failed: {os_error_words(exc)}"
            ) from None
        self.bytes_sent += len(data)

    def _read(self, port: serial.Serial, command: str) -> str:
        try:
            waiting = port.in_waiting
            data = port.read(waiting or 1)
        except (serial.SerialException, OSError) as exc:
            raise LinkLost(
                command, f"read from {self.device} failed: {os_error_words(exc)}"
            ) from None
        self.bytes_read += len(data)
        return data.decode("ascii", errors="replace")

    def _flush_stray(self, port: serial.Serial) -> None:
        """Output since the last reply (unsolicited): report it, line by line."""
        try:
            waiting = port.in_waiting
            data = port.read(waiting) if waiting else b""
        except (serial.SerialException, OSError) as exc:
            raise LinkLost("", f"read from {self.device} failed: {os_error_words(exc)}") from None
        self.bytes_read += len(data)
        text = normalise(self._pending + data.decode("ascii", errors="replace"))
        self._pending = ""
        for line in text.split("\n"):
            line = line.strip()
            if line and line != "." and self._on_stray is not None:
                self._on_stray(line)


def _no_done(reply: Reply | None, error: BaseException | None) -> None:
    """A job's completion before :meth:`VPlusLink._submit` binds the awaiting future."""
