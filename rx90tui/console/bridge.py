"""The link between the daemon and the console: the daemon on its own thread, the UI reads buffers.

Why a thread (issue 5, "a measured fact"): a 4 ms control loop sharing Textual's event loop
was late by tens of milliseconds whenever the UI rendered. The daemon therefore runs on its
own asyncio loop in a dedicated thread of the same process, and the interpreter's switch
interval is shortened (``sys.setswitchinterval``) so that the control thread gets the GIL back
promptly when its sleep ends, even while the UI thread is rendering.

The UI never receives per-sample messages. Subscribers on the daemon thread only write into
small buffers here — the latest :class:`Snapshot` (an immutable copy of the state, swapped by
reference), a ring of joint readings at the telemetry rate, and a ring of log lines — and the
UI reads them on its own timer. Actions go the other way through :meth:`DaemonBridge.submit`,
which runs a function on the daemon's loop (``Daemon.call_soon``) and returns a future.
"""

from __future__ import annotations

import asyncio
import concurrent.futures
import contextlib
import logging
import math
import sys
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import Any

from rx90tui.arm.robot import JointState
from rx90tui.config import Config
from rx90tui.core.events import (
    ConnectionChanged,
    Event,
    HoldChanged,
    JointsSampled,
    LineRejected,
    MoveReported,
    ParamChanged,
    PlatformChanged,
    SafetyActed,
    StateChanged,
    TeleopStatusChanged,
)
from rx90tui.core.holds import Hold
from rx90tui.core.platforms import (
    Platform,
    validate_address,
    validate_platform_number,
)
from rx90tui.core.state import ClientInfo, TeleopStatus
from rx90tui.daemon import Daemon
from rx90tui.demo import demo_config
from rx90tui.protocols.ihm_param import FLAG_NAMES
from rx90tui.protocols.p3_ihm import MoveOrder
from rx90tui.record.recorder import Recorder, default_session_name
from rx90tui.runtime import Session
from rx90tui.sim.site_sim import SiteSimulator

log = logging.getLogger("rx90tui.console")

#: The GIL switch interval while the console runs (s). CPython's default is 5 ms, longer than
#: a control period: a thread woken from its sleep could wait that long for the GIL while the
#: UI thread renders. 0.5 ms bounds that wait well inside the 4 ms period.
SWITCH_INTERVAL_S = 0.0005

#: How often the daemon thread refreshes the snapshot without a state event (s): the platform
#: table's connected flags and the recording's size change without one.
SNAPSHOT_PERIOD_S = 0.1

#: Seconds of joint history kept for the Telemetry plot.
JOINT_HISTORY_S = 20.0

LOG_LINES_KEPT = 2000

#: The events after which the snapshot is taken again.
CHANGE_KINDS = frozenset(
    {
        ParamChanged,
        StateChanged,
        PlatformChanged,
        HoldChanged,
        TeleopStatusChanged,
        LineRejected,
        ConnectionChanged,
        MoveReported,
        SafetyActed,
    }
)


class BridgeError(RuntimeError):
    """The daemon could not start, or did not answer in time."""


@dataclass(frozen=True)
class Change:
    """Who last changed a parameter, and when (wall-clock seconds)."""

    source: str
    wall: float


@dataclass(frozen=True)
class MoveReport:
    """The last move event: its outcome (executed/slowed/rejected/preempted/finished), why,
    and the whole event (``detail``: the order, the plan)."""

    outcome: str
    source: str
    wall: float
    reason: str
    detail: MoveReported


@dataclass(frozen=True)
class RecordingStatus:
    """What the Recording panel shows (a copy of ``Recorder.status()``)."""

    active: bool
    path: str
    bytes_written: int
    events_written: int
    events_dropped: int
    error: str | None


@dataclass(frozen=True)
class Snapshot:
    """An immutable copy of what the console shows, taken on the daemon thread.

    ``version`` grows with every state event, so the UI redraws only when it changed.
    """

    version: int
    taken_wall: float
    fields: dict[str, int | float]
    platforms: tuple[Platform, ...]
    holds: tuple[Hold, ...]
    teleop: TeleopStatus
    clients: tuple[ClientInfo, ...]
    rejected: dict[str, int]
    last_change: dict[str, Change]
    move: MoveReport | None
    move_refusal: str | None
    ihm_port: int | None
    dreams_port: int | None
    site_lines: int
    telemetry_lines: int
    recording: RecordingStatus | None
    demo_site: str | None = None
    arm_mode: str = "hold"  # the motion controller's mode: hold, move, stream, stopping
    running: bool = True


@dataclass(frozen=True)
class JointReading:
    """One telemetry-rate joint reading: monotonic time (s), joints (rad, user convention)."""

    t: float
    measured_rad: tuple[float, ...]
    commanded_rad: tuple[float, ...]


@dataclass(frozen=True)
class LogLine:
    """One line of the daemon's log, numbered so the UI can fetch only what is new."""

    seq: int
    wall: float
    level: int
    logger: str
    message: str

    @property
    def level_name(self) -> str:
        return logging.getLevelName(self.level)


@dataclass
class _LogBuffer:
    """A thread-safe ring of :class:`LogLine` values."""

    lines: deque[LogLine] = field(default_factory=lambda: deque(maxlen=LOG_LINES_KEPT))
    seq: int = 0
    lock: threading.Lock = field(default_factory=threading.Lock)

    def add(self, wall: float, level: int, logger: str, message: str) -> None:
        with self.lock:
            self.seq += 1
            self.lines.append(LogLine(self.seq, wall, level, logger, message))

    def since(self, seq: int) -> list[LogLine]:
        with self.lock:
            if not self.lines or self.lines[-1].seq <= seq:
                return []
            return [line for line in self.lines if line.seq > seq]


class _BufferHandler(logging.Handler):
    """Sends the ``rx90tui`` loggers' records to the console's log ring, not to the terminal."""

    def __init__(self, buffer: _LogBuffer) -> None:
        super().__init__(logging.INFO)
        self.buffer = buffer

    def emit(self, record: logging.LogRecord) -> None:
        try:
            message = record.getMessage()
        except Exception:  # a bad format string must not break the daemon's thread
            message = str(record.msg)
        self.buffer.add(record.created, record.levelno, record.name, message)


def validate_platform(number: int, host: str, port: int) -> None:
    """The one address rule of a ``100 N Port AddIP`` line and of the state, for the panel's
    immediate feedback (:func:`~rx90tui.core.platforms.validate_address`); raises ValueError."""
    validate_platform_number(number, "platform number")
    validate_address(host, port, host_label="host", port_label="port")


class DaemonBridge:
    """Runs a :class:`~rx90tui.daemon.Daemon` on its own thread and buffers what the UI shows.

    ``demo``: also start the simulated master site and select it once started, so the arm
    moves within seconds. ``record``: start a recorder on that file at launch.
    """

    def __init__(
        self,
        config: Config,
        *,
        demo: bool = False,
        record: str | None = None,
        switch_interval_s: float | None = SWITCH_INTERVAL_S,
        select_demo_site: bool = True,
    ) -> None:
        self.config = demo_config(config) if demo else config
        self.demo = demo
        self.record_path = record
        self.switch_interval_s = switch_interval_s
        self.select_demo_site = select_demo_site
        #: The session (daemon, demo site, recorder), built on the daemon thread.
        self.session: Session | None = None
        self._loop: asyncio.AbstractEventLoop | None = None
        self._thread: threading.Thread | None = None
        self._ready = threading.Event()
        self._start_error: BaseException | None = None
        self._previous_switch_interval: float | None = None
        self._log = _LogBuffer()
        self._log_handler = _BufferHandler(self._log)
        self._joints: deque[JointReading] = deque()
        self._joints_lock = threading.Lock()
        self._latest_joints: JointReading | None = None
        self._version = 0
        self._snapshot_pending = False
        self._next_snapshot_t = -math.inf  # the daemon clock's time of the next periodic snapshot
        self._last_snapshot_t = -math.inf
        self._last_change: dict[str, Change] = {}
        self._last_move: MoveReport | None = None
        self._snapshot: Snapshot | None = None
        self._unsubscribe: list[Callable[[], None]] = []
        self.stop_reason: str | None = None
        self._closed = False

    # -- life cycle ----------------------------------------------------------------------
    def start(self, timeout_s: float = 30.0) -> None:
        """Start the daemon thread and wait until the daemon listens; raises BridgeError."""
        if self._thread is not None:
            raise BridgeError("the bridge is already started")
        self._attach_logging()
        if self.switch_interval_s is not None:
            self._previous_switch_interval = sys.getswitchinterval()
            sys.setswitchinterval(self.switch_interval_s)
        self._thread = threading.Thread(
            target=self._thread_main, name="rx90tui-daemon", daemon=True
        )
        self._thread.start()
        if not self._ready.wait(timeout_s):
            raise BridgeError(f"the daemon did not start within {timeout_s:g} s")
        if self._start_error is not None:
            self._restore()
            error = self._start_error
            raise BridgeError(f"the daemon could not start: {error}") from error

    def stop(self, reason: str = "operator quit", timeout_s: float = 15.0) -> None:
        """Stop in the session's stop order (:mod:`rx90tui.runtime`: the arm brakes to rest,
        the daemon closes, then the recording), and join the daemon thread."""
        if self._thread is None:
            return
        if self.stop_reason is None:
            self.stop_reason = reason
        loop, session = self._loop, self.session
        if loop is not None and session is not None and not loop.is_closed():
            log.info("console stopping: %s", reason)
            # RuntimeError: the loop has just closed, nothing is left to stop
            with contextlib.suppress(RuntimeError):
                loop.call_soon_threadsafe(session.request_stop, f"console: {reason}")
        self._thread.join(timeout_s)
        if self._thread.is_alive():
            log.error("the daemon thread did not stop within %g s", timeout_s)
            if loop is not None and not loop.is_closed():
                for task in asyncio.all_tasks(loop):  # say where it is stuck
                    log.error("still running: %r at %s", task, task.get_stack(limit=3))
        self._thread = None
        self._restore()

    @property
    def running(self) -> bool:
        return self._thread is not None and self._thread.is_alive() and self._start_error is None

    def _attach_logging(self) -> None:
        logger = logging.getLogger("rx90tui")
        if logger.getEffectiveLevel() > logging.INFO:
            logger.setLevel(logging.INFO)
        logger.addHandler(self._log_handler)

    def _restore(self) -> None:
        logging.getLogger("rx90tui").removeHandler(self._log_handler)
        if self._previous_switch_interval is not None:
            sys.setswitchinterval(self._previous_switch_interval)
            self._previous_switch_interval = None

    def _thread_main(self) -> None:
        try:
            asyncio.run(self._main())
        except BaseException as exc:  # reported to start() or logged; the thread must end cleanly
            if not self._ready.is_set():
                self._start_error = exc
                self._ready.set()
            else:
                log.exception("the daemon thread failed")

    async def _main(self) -> None:
        self._loop = asyncio.get_running_loop()
        session = self.session = Session(
            self.config,  # demo_config() again is the same configuration
            demo=self.demo,
            record=self.record_path,
            quiet_gc=True,
            select_demo_site=self.select_demo_site,
        )
        self._subscribe(session.daemon)
        try:
            await session.start()
        except BaseException:
            self._unsubscribe_all()
            raise
        self._take_snapshot()
        ticker = asyncio.ensure_future(self._snapshot_ticker())
        self._ready.set()
        try:
            await session.wait()
        finally:
            ticker.cancel()
            await asyncio.gather(ticker, return_exceptions=True)
            await session.stop()
            self._unsubscribe_all()
            self._closed = True  # a snapshot still scheduled must not overwrite the last one
            snap = self._snapshot
            if snap is not None:
                self._snapshot = replace(snap, running=False, recording=self._recording_status())

    def _unsubscribe_all(self) -> None:
        for unsubscribe in self._unsubscribe:
            unsubscribe()
        self._unsubscribe.clear()

    @property
    def daemon(self) -> Daemon | None:
        return None if self.session is None else self.session.daemon

    @property
    def simulator(self) -> SiteSimulator | None:
        return None if self.session is None else self.session.simulator

    @property
    def recorder(self) -> Recorder | None:
        return None if self.session is None else self.session.recorder

    # -- daemon-thread side: subscribers and snapshots --------------------------------------
    def _subscribe(self, daemon: Daemon) -> None:
        bus = daemon.bus
        self._unsubscribe.append(bus.subscribe(self._on_change, CHANGE_KINDS))
        self._unsubscribe.append(bus.subscribe(self._on_joints, {JointsSampled}))
        self._unsubscribe.append(daemon.motion.subscribe(self._after_cycle))

    def _on_change(self, event: Event) -> None:
        self._version += 1
        match event.payload:
            case ParamChanged(name=name):
                self._last_change[name] = Change(event.source, event.wall)
            case MoveReported() as move:
                self._last_move = MoveReport(
                    outcome=move.outcome,
                    source=event.source,
                    wall=event.wall,
                    reason=move.reason or "",
                    detail=move,
                )
        if not self._snapshot_pending and self._loop is not None:
            # Coalesce: one snapshot after the current burst of events (a ``10`` line changes
            # up to eleven parameters), taken once they are all applied.
            self._snapshot_pending = True
            self._loop.call_soon(self._take_snapshot)

    def _on_joints(self, event: Event) -> None:
        joints = event.payload
        assert isinstance(joints, JointsSampled)  # subscribed to these only
        reading = JointReading(joints.tick_t_s, joints.measured_rad, joints.commanded_rad)
        with self._joints_lock:
            self._joints.append(reading)
            while self._joints and reading.t - self._joints[0].t > JOINT_HISTORY_S:
                self._joints.popleft()
            self._latest_joints = reading

    async def _snapshot_ticker(self) -> None:
        """The periodic snapshot, taken just after a control cycle (see :meth:`_after_cycle`).

        This timer only stands in when the control loop is not cycling (it always is while
        the daemon runs: it commands the hold too).
        """
        while True:
            await asyncio.sleep(SNAPSHOT_PERIOD_S)
            if self.daemon is not None and self._clock_now() - self._last_snapshot_t > (
                2 * SNAPSHOT_PERIOD_S
            ):
                self._take_snapshot()

    def _after_cycle(self, commanded: JointState, measured: JointState) -> None:
        """Called by the motion controller after each cycle: the setpoint has been sent.

        The periodic snapshot is scheduled from here so that it runs right after a cycle,
        with most of a period to spare, instead of on a timer of its own that could fall just
        before a control deadline and delay that wake-up. One comparison a cycle otherwise.
        """
        if commanded.t >= self._next_snapshot_t and not self._snapshot_pending:
            self._next_snapshot_t = commanded.t + SNAPSHOT_PERIOD_S
            self._snapshot_pending = True
            self._loop.call_soon(self._take_snapshot)  # type: ignore[union-attr]

    def _recording_status(self) -> RecordingStatus | None:
        recorder = self.recorder
        if recorder is None:
            return None
        s = recorder.status()
        return RecordingStatus(
            active=s.active,
            path=s.path,
            bytes_written=s.bytes_written,
            events_written=s.events_written,
            events_dropped=s.events_dropped,
            error=s.error or None,
        )

    def _clock_now(self) -> float:
        return float(self.daemon.clock.now())

    def _take_snapshot(self) -> None:
        self._snapshot_pending = False
        d = self.daemon
        if d is None or self._closed:
            return
        self._last_snapshot_t = self._clock_now()
        st = d.state
        self._snapshot = Snapshot(
            version=self._version,
            taken_wall=time.time(),
            fields=dict(st.fields),
            platforms=tuple(st.platforms.named()),
            holds=tuple(st.holds.active),
            teleop=st.teleop,
            clients=tuple(st.clients.values()),
            rejected=dict(st.rejected),
            last_change=dict(self._last_change),
            move=self._last_move,
            move_refusal=d.move_refusal(),
            ihm_port=d.ihm_listener.port,
            dreams_port=d.dreams_listener.port,
            site_lines=d.site_client.lines if d.site_client is not None else 0,
            telemetry_lines=d.telemetry_lines,
            recording=self._recording_status(),
            demo_site=self.config.demo.site if self.demo else None,
            arm_mode=d.motion.mode.value,
        )

    # -- UI-thread side: reading ---------------------------------------------------------
    def snapshot(self) -> Snapshot | None:
        """The latest snapshot (None before the daemon started)."""
        return self._snapshot

    def latest_joints(self) -> JointReading | None:
        return self._latest_joints

    def joint_history(self, seconds: float) -> list[JointReading]:
        """Joint readings of the last ``seconds`` (oldest first)."""
        with self._joints_lock:
            if not self._joints:
                return []
            t_end = self._joints[-1].t
            return [r for r in self._joints if t_end - r.t <= seconds]

    def log_since(self, seq: int) -> list[LogLine]:
        """Log lines numbered after ``seq`` (oldest first)."""
        return self._log.since(seq)

    def note(self, message: str, level: int = logging.INFO) -> None:
        """Add a console line to the log (a refusal shown to the operator, an action)."""
        log.log(level, message)

    # -- UI-thread side: actions -----------------------------------------------------------
    def submit(self, fn: Callable[..., Any], *args: Any) -> concurrent.futures.Future[Any]:
        """Run ``fn(*args)`` on the daemon's loop; the future holds its result or exception."""
        future: concurrent.futures.Future[Any] = concurrent.futures.Future()
        daemon = self.daemon
        if daemon is None or not self.running:
            future.set_exception(BridgeError("the daemon is not running"))
            return future

        def call() -> None:
            if not future.set_running_or_notify_cancel():
                return
            try:
                future.set_result(fn(*args))
            except Exception as exc:  # delivered to the UI, which shows it
                future.set_exception(exc)

        try:
            daemon.call_soon(call)
        except RuntimeError as exc:  # the loop closed under us
            future.set_exception(BridgeError(f"the daemon is not running: {exc}"))
        return future

    def set_param(self, name: str, value: int | float) -> concurrent.futures.Future[Any]:
        """Set one parameter from the console. The state validates it (once, for every front
        end): a bad value comes back as the future's ParamValueError, and changes nothing."""
        return self.submit(self._apply_params, {name: value})

    def toggle(self, name: str) -> concurrent.futures.Future[Any]:
        """Flip a 0/1 parameter, reading its value on the daemon thread (never a stale one)."""
        if name not in FLAG_NAMES:
            raise ValueError(f"{name} is not a 0/1 parameter")

        def flip() -> dict[str, int | float]:
            state = self.daemon.state
            return state.set_params({name: 1 - int(state[name])}, "console")

        return self.submit(flip)

    def _apply_params(self, changes: dict[str, int | float]) -> dict[str, int | float]:
        return self.daemon.state.set_params(changes, "console")

    def operator_stop(self) -> concurrent.futures.Future[Any]:
        """The stop key: a latched hold (SPEC §2.3); the arm decelerates and holds."""
        return self.submit(self.daemon.operator_stop, "console")

    def clear_holds(self) -> concurrent.futures.Future[Any]:
        """The explicit clear of every latched hold; the future holds their names."""
        return self.submit(self.daemon.clear_holds, "console")

    def set_platform(self, number: int, host: str, port: int) -> concurrent.futures.Future[Any]:
        """Same effect as ``100 N Port AddIP``. The state validates it with the one address
        rule: a bad address comes back as the future's ValueError, and changes nothing."""
        return self.submit(self.daemon.set_platform, number, host, port, "console")

    def move(self, order: MoveOrder) -> concurrent.futures.Future[Any]:
        """Hand a MoveOrder (protocol units: rad, m, s) to the daemon, as a ``10000`` line."""
        return self.submit(self.daemon.handle_move_order, order, "console")

    def move_stop(self) -> concurrent.futures.Future[Any]:
        """The Move form's stop: the operator's stop (a latched hold)."""
        return self.operator_stop()

    def start_recording(self, path: str | None = None) -> concurrent.futures.Future[Any]:
        """Start recording the session to ``path`` (refused if a recording is active); the
        future's result is the file. Without ``path`` the file is named after the time the
        recording starts (:func:`~rx90tui.record.recorder.default_session_name`)."""

        def start() -> str:
            file = path or default_session_name(self._session().daemon.clock.wall())
            self._session().start_recording(file)
            self._take_snapshot()
            return file

        return self.submit(start)

    def stop_recording(self) -> concurrent.futures.Future[Any]:
        """Stop the active recording; the future holds its path."""

        def stop() -> str:
            path = self._session().stop_recording()
            self._take_snapshot()
            return path

        return self.submit(stop)

    def _session(self) -> Session:
        if self.session is None:
            raise BridgeError("the daemon is not running")
        return self.session

    def terminal_lost(self, why: str) -> None:
        """Losing the console's terminal is a safety event: a latched hold, at once
        (:meth:`Daemon.terminal_lost`). Safe to call from a signal handler: it only schedules
        work on the daemon's loop."""
        daemon = self.daemon
        if daemon is None or not self.running:
            return
        with contextlib.suppress(RuntimeError):  # the daemon's loop just closed
            daemon.call_soon(daemon.terminal_lost, why)
