"""A real-time controller over TCP (``--robot stream``): one setpoint line per control cycle.

For labs whose arm runs its own real-time controller, as the original's Orccad task did. The
daemon drives this backend exactly like the simulated arm: the motion controller calls
:meth:`StreamRobot.command` every control period (its setpoints already within the ranges,
VMAX and the braking clamp), and this backend writes one line per call:
``[robot] stream_format`` (default ``{t:.4f} {q1:.6f} … {q6:.6f}``: the daemon clock's time in
seconds, then the six joints in ``stream_units``). Each setpoint passes
:class:`~rx90tui.robots.limits.SetpointLimiter` first: nothing out of range or faster than
VMAX is ever sent.

The controller sends its measured joints back the same way, one line at its own rate: seven
numbers (its time, then six joints in ``stream_units``) separated by spaces, commas or
semicolons. A line that is not that is logged with its source, counted (``bad_lines``), shown
to the operator, and ignored.

Faults: no measured line for ``silence_timeout_s``, the connection closed or failed, or the
controller not reading what is sent → ``status`` −1 with the reason (the daemon latches the
``robot_link`` hold; the motion holds). The backend then reconnects by itself with capped
exponential backoff (``reconnect_initial_s`` doubling to ``reconnect_max_s``, on the daemon's
clock); once connected ``status`` is 1 again, and the hold stays until the operator clears
it. ``RobotRX90`` = 0 closes the connection (``status`` 0).

The setpoints are written by the motion controller's control thread itself, on a duplicate of
the connection's socket, without blocking (a full send buffer is the "not reading" fault): no
event-loop work stands between a control wake-up and its line. The measured lines are read on
the daemon's event loop.

Joints rad at this interface; times seconds of the daemon's clock.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import math
import re
import socket
import threading
from collections.abc import Callable

import numpy as np

from rx90tui.arm.robot import RX90_STAT_FAULT, RX90_STAT_OFF, RX90_STAT_ON, JointState, RobotBase
from rx90tui.arm.settings import ArmSettings
from rx90tui.arm.trajectory import JointLimits
from rx90tui.clock import Clock
from rx90tui.net.reconnect import describe_connect_error
from rx90tui.robots.errors import RobotLinkError
from rx90tui.robots.limits import SetpointLimiter
from rx90tui.robots.settings import RobotSettings
from rx90tui.workers import call_soon_guarded, os_error_words

log = logging.getLogger(__name__)

Report = Callable[[str, str], None]  # (level "info"/"warning"/"error", message)

_SEPARATORS = re.compile(r"[\s,;]+")
#: The setpoint socket's send buffer (bytes; the kernel doubles it): when it is full the
#: controller is declared not reading (a fault), a few seconds of lines at 250 Hz after it
#: stopped (with what its own receive buffer took).
WRITE_BACKLOG_BYTES = 64 * 1024
#: The longest measured line accepted (bytes); longer is a fault, not a line.
LINE_LIMIT_BYTES = 4096


def parse_measured(line: str, units: str) -> tuple[float, np.ndarray]:
    """A measured line: the controller's time (s) and six joints (rad). ValueError else."""
    cells = [c for c in _SEPARATORS.split(line.strip()) if c]
    if len(cells) != 7:
        raise ValueError(f"expected 7 numbers (time, six joints), got {len(cells)}: {line!r}")
    try:
        values = [float(c) for c in cells]
    except ValueError:
        raise ValueError(f"not a number in {line!r}") from None
    if not all(math.isfinite(v) for v in values):
        raise ValueError(f"a value is not finite in {line!r}")
    q = np.asarray(values[1:])
    return values[0], np.radians(q) if units == "deg" else q


def format_setpoint(fmt: str, t: float, q_rad: np.ndarray, units: str) -> str:
    """One setpoint line (without its LF) in the configured format and units."""
    q = np.degrees(q_rad) if units == "deg" else np.asarray(q_rad)
    return fmt.format(t=t, **{f"q{i + 1}": float(v) for i, v in enumerate(q)})


class StreamRobot(RobotBase):
    """See the module docstring."""

    #: A real arm: ``RobotRX90`` starts at 0 and the daemon connects only on request.
    powers_on_request = True

    def __init__(
        self,
        settings: RobotSettings,
        arm: ArmSettings,
        clock: Clock,
        *,
        report: Report | None = None,
    ) -> None:
        self.name = f"real-time controller at {settings.host}:{settings.port}"
        self.settings = settings
        self._clock = clock
        self._report_cb = report
        self._limiter = SetpointLimiter(JointLimits.from_settings(arm))
        self._status = RX90_STAT_OFF
        self._fault: str | None = None
        super().__init__(JointState.at_rest(clock.now(), arm.start_pose_rad))
        self._writer: asyncio.StreamWriter | None = None
        # the control thread's side: the setpoint socket, under its lock
        self._send_lock = threading.Lock()
        self._sock: socket.socket | None = None
        self._loop: asyncio.AbstractEventLoop | None = None
        self._reader_task: asyncio.Task | None = None
        self._reconnect_task: asyncio.Task | None = None
        self._last_rx = -math.inf
        self._wanted = False  # RobotRX90 = 1: reconnect after a fault
        self.setpoints_sent = 0
        self.lines_received = 0
        self.bad_lines = 0
        self.connections = 0

    # --- the Robot interface (status, fault, measured: RobotBase) ----------------------
    def command(self, setpoint: JointState) -> None:
        """Send this control cycle's setpoint, from the calling thread (never blocks)."""
        with self._send_lock:
            sock = self._sock
            if self._status != RX90_STAT_ON or sock is None:
                return
            now = self._clock.now()
            try:
                q = self._limiter.limit(setpoint.q, now)
            except ValueError as exc:  # a NaN with nothing before it: never sent
                self._on_loop(self._say, "error", f"stream: setpoint not sent: {exc}")
                return
            line = format_setpoint(self.settings.stream_format, now, q, self.settings.stream_units)
            data = line.encode("ascii") + b"\n"
            try:
                sent = sock.send(data)
            except BlockingIOError:
                sent = 0
            except OSError as exc:
                self._send_failed(f"write failed: {os_error_words(exc)}")
                return
            if sent != len(data):  # a line cut short would corrupt the stream: reconnect
                self._send_failed("the controller does not read its setpoints (send buffer full)")
                return
            self.setpoints_sent += 1

    def _send_failed(self, reason: str) -> None:
        """(Under the send lock.) Stop sending; the fault is handled on the loop."""
        sock, self._sock = self._sock, None
        if sock is not None:
            sock.close()
        self._on_loop(self._failed, reason)

    def _on_loop(self, callback: Callable[..., None], *args: object) -> None:
        if self._loop is not None:
            call_soon_guarded(self._loop, callback, *args)

    async def connect(self) -> None:
        """Connect and wait for the first measured line (the arm's joints); ``status`` 1.
        Raises :class:`RobotLinkError` (``status`` −1) naming why."""
        self._wanted = True
        await self._cancel(self._reconnect_task)
        self._reconnect_task = None
        try:
            await self._open()
        except RobotLinkError as exc:
            self._set_fault(f"connect failed: {exc}")
            raise

    async def disconnect(self) -> None:
        """Close the connection, stop reconnecting; ``status`` 0."""
        self._wanted = False
        await self._cancel(self._reconnect_task)
        self._reconnect_task = None
        await self._close()
        if self._status != RX90_STAT_OFF:
            self._say("info", f"stream: {self.name} released")
        self._status = RX90_STAT_OFF
        self._fault = None

    # --- internals ---------------------------------------------------------------------
    async def _open(self) -> None:
        s = self.settings
        await self._close()
        try:
            async with asyncio.timeout(s.connect_timeout_s):
                reader, writer = await asyncio.open_connection(
                    s.host, s.port, limit=LINE_LIMIT_BYTES
                )
        except (OSError, TimeoutError) as exc:
            why = describe_connect_error(exc, s.connect_timeout_s)
            raise RobotLinkError(f"cannot connect to {s.host}:{s.port}: {why}") from None
        try:
            async with asyncio.timeout(s.silence_timeout_s + s.connect_timeout_s):
                first = await self._first_measure(reader)
        except (TimeoutError, OSError, ValueError, asyncio.IncompleteReadError) as exc:
            writer.close()
            why = "no measured joints in time" if isinstance(exc, TimeoutError) else str(exc)
            raise RobotLinkError(f"{s.host}:{s.port}: {why}") from None
        self._set_measured(first)
        self._loop = asyncio.get_running_loop()
        with self._send_lock:
            self._limiter.reset(first, self._clock.now())
            self._sock = _setpoint_socket(writer)
        self._writer = writer
        self._last_rx = self._clock.now()
        self._fault = None
        self._status = RX90_STAT_ON
        self.connections += 1
        self._reader_task = asyncio.ensure_future(self._read(reader))
        self._say("info", f"stream: connected to {self.name}; joints read back")

    async def _first_measure(self, reader: asyncio.StreamReader) -> np.ndarray:
        while True:
            raw = await reader.readline()
            if not raw:
                raise ValueError("the controller closed the connection")
            q = self._joints_of(raw)
            if q is not None:
                return q

    def _joints_of(self, raw: bytes) -> np.ndarray | None:
        """The joints of one measured line, counted; None for a bad line (reported)."""
        try:
            _, q = parse_measured(raw.decode("ascii"), self.settings.stream_units)
        except (ValueError, UnicodeDecodeError) as exc:
            self._bad_line(str(exc))
            return None
        self.lines_received += 1
        return q

    async def _read(self, reader: asyncio.StreamReader) -> None:
        """Measured lines until the connection ends or falls silent (checked on the clock)."""
        watchdog = asyncio.ensure_future(self._watch())
        try:
            while True:
                try:
                    raw = await reader.readline()
                except (OSError, ValueError) as exc:  # reset; a line over the limit
                    self._failed(f"read failed: {exc}")
                    return
                if not raw:
                    self._failed("the controller closed the connection")
                    return
                q = self._joints_of(raw)
                if q is None:
                    continue
                self._last_rx = self._clock.now()
                self._set_measured(q)
        finally:
            watchdog.cancel()

    async def _watch(self) -> None:
        timeout = self.settings.silence_timeout_s
        while self._status == RX90_STAT_ON:
            await self._clock.sleep(timeout / 4)
            silent = self._clock.now() - self._last_rx
            if self._status == RX90_STAT_ON and silent > timeout:
                self._failed(f"no measured joints for {silent:.2f} s (timeout {timeout:g} s)")
                return

    def _failed(self, reason: str) -> None:
        """A fault while connected: −1, close, reconnect with backoff (when still wanted)."""
        if self._status != RX90_STAT_ON:
            return
        self._set_fault(f"stream link failed: {reason}")
        self._close_setpoints()
        writer, self._writer = self._writer, None
        if writer is not None:
            writer.close()
        if self._wanted and self._reconnect_task is None:
            self._reconnect_task = asyncio.ensure_future(self._reconnect())

    async def _reconnect(self) -> None:
        s = self.settings
        delay = s.reconnect_initial_s
        try:
            while self._wanted:
                await self._clock.sleep(delay)
                try:
                    await self._open()
                except RobotLinkError as exc:
                    self._fault = f"stream link failed; reconnecting: {exc}"
                    log.warning("stream: reconnect failed (next in %g s): %s", delay, exc)
                    delay = min(delay * 2.0, s.reconnect_max_s)
                    continue
                self._say("info", "stream: reconnected (clear the hold to move again)")
                return
        finally:
            if self._reconnect_task is asyncio.current_task():
                self._reconnect_task = None

    def _bad_line(self, why: str) -> None:
        self.bad_lines += 1
        # every bad line is counted; the operator is told of the 1st, 10th, 100th…
        if math.log10(self.bad_lines).is_integer():
            self._say("warning", f"stream: bad measured line #{self.bad_lines} ignored: {why}")

    def _set_measured(self, q: np.ndarray) -> None:
        now = self._clock.now()
        previous = self._measured
        dt = now - previous.t
        v = (q - previous.q) / dt if dt > 0 else np.zeros(6)
        self._measured = JointState(now, np.asarray(q, dtype=float), v, np.zeros(6))

    def _set_fault(self, reason: str) -> None:
        self._status = RX90_STAT_FAULT
        self._fault = reason
        self._measured = JointState.at_rest(self._clock.now(), self._measured.q)
        self._say("error", reason)
        self._status_changed()

    def _close_setpoints(self) -> None:
        with self._send_lock:
            sock, self._sock = self._sock, None
        if sock is not None:
            sock.close()

    async def _close(self) -> None:
        task, self._reader_task = self._reader_task, None
        # the reader first: it would take our own close for the controller's (a fault)
        await self._cancel(task)
        self._close_setpoints()
        writer, self._writer = self._writer, None
        if writer is not None:
            writer.close()
            with contextlib.suppress(OSError):
                await writer.wait_closed()

    @staticmethod
    async def _cancel(task: asyncio.Task | None) -> None:
        if task is not None and task is not asyncio.current_task():
            task.cancel()
            await asyncio.gather(task, return_exceptions=True)

    def _say(self, level: str, message: str) -> None:
        getattr(log, level if level in ("info", "error") else "warning")("%s", message)
        if self._report_cb is not None:
            try:
                self._report_cb(level, message)
            except Exception:  # the operator's display must not break the link
                log.exception("robot report failed")


def _setpoint_socket(writer: asyncio.StreamWriter) -> socket.socket:
    """A non-blocking duplicate of the connection's socket, for the control thread's writes
    (the transport only reads: nothing else is ever written on it)."""
    raw = writer.get_extra_info("socket")
    sock = socket.fromfd(raw.fileno(), raw.family, raw.type)
    sock.setblocking(False)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, WRITE_BACKLOG_BYTES)
    return sock
