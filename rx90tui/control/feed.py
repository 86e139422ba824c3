"""What a console reads of a running daemon: snapshots, joint readings, log lines.

Subscribers on the daemon's loop only write into small buffers here — the latest
:class:`Snapshot` (an immutable copy of the state, swapped by reference), a ring of joint
readings at the telemetry rate, and a ring of log lines. Front ends read them on their own
timer: the in-process console's bridge (:mod:`rx90tui.console.bridge`) from the UI thread,
the control socket (:mod:`rx90tui.control.server`) for attached consoles. The daemon never
waits on a reader.
"""

from __future__ import annotations

import asyncio
import logging
import math
import threading
import time
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace

from rx90tui.arm.model import Pose
from rx90tui.arm.robot import JointState
from rx90tui.core.events import (
    ConnectionChanged,
    Event,
    HoldChanged,
    JointsSampled,
    LineRejected,
    MoveReported,
    OrderedMove,
    ParamChanged,
    PlatformChanged,
    SafetyActed,
    StateChanged,
    TeleopStatusChanged,
)
from rx90tui.core.holds import Hold
from rx90tui.core.platforms import Platform
from rx90tui.core.state import ClientInfo, TeleopStatus
from rx90tui.daemon import Daemon
from rx90tui.record.recorder import Recorder
from rx90tui.scene.status import SceneStatus

#: How often the snapshot is refreshed without a state event (s): the platform table's
#: connected flags and the recording's size change without one.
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
    """An immutable copy of what the console shows, taken on the daemon's loop.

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
    #: The selected master site's hand in World, as (x, y, z m, roll, pitch, yaw rad):
    #: ``live_hand`` its newest sample, ``delayed_hand`` the sample last applied (the live one
    #: ``Retard`` seconds ago), ``teleop_target`` the tool target last streamed; None until
    #: there is one (teleoperation's ``live_pose``, ``delayed_pose``, ``target_pose``).
    live_hand: tuple[float, ...] | None = None
    delayed_hand: tuple[float, ...] | None = None
    teleop_target: tuple[float, ...] | None = None
    #: why the measured joints are not live (the V+ terminal is busy with a move), else None
    measure_note: str | None = None
    #: the scene in force and how its last reload went (None: no daemon view of it)
    scene: SceneStatus | None = None
    #: The selected master site, on the daemon's clock at ``taken_wall``: the age of its
    #: last sample (of its connection before one) and how long its pose has not changed
    #: (s); None when the IHM is the master site (``DaemonView.site_age_s``).
    site_age_s: float | None = None
    site_still_s: float | None = None


@dataclass(frozen=True)
class JointReading:
    """One telemetry-rate joint reading: monotonic time (s), joints (rad, user convention)."""

    t: float
    measured_rad: tuple[float, ...]
    commanded_rad: tuple[float, ...]


@dataclass(frozen=True)
class LogLine:
    """One line of the daemon's log, numbered so a reader can fetch only what is new."""

    seq: int
    wall: float
    level: int
    logger: str
    message: str

    @property
    def level_name(self) -> str:
        return logging.getLevelName(self.level)


#: Every dataclass a snapshot, a joint reading or a log line is made of, by name: what the
#: control socket's reader may rebuild (:func:`rx90tui.protocols.control.from_plain`).
STREAM_TYPES: dict[str, type] = {
    cls.__name__: cls
    for cls in (
        Snapshot,
        Change,
        MoveReport,
        RecordingStatus,
        JointReading,
        LogLine,
        Platform,
        Hold,
        TeleopStatus,
        ClientInfo,
        MoveReported,
        OrderedMove,
        SceneStatus,
    )
}


def last_seconds(readings: Sequence[JointReading], seconds: float) -> list[JointReading]:
    """The readings within ``seconds`` of the newest one (oldest first): what a console's
    charts show, from the daemon's ring or from an attached console's copy of it."""
    if not readings:
        return []
    t_end = readings[-1].t
    return [r for r in readings if t_end - r.t <= seconds]


def _xyz_rpy(pose: Pose | None) -> tuple[float, ...] | None:
    """``pose`` as (x, y, z m, roll, pitch, yaw rad), or None (plain floats: JSON-able)."""
    return None if pose is None else pose.to_xyz_rpy()


@dataclass
class LogBuffer:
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


class BufferHandler(logging.Handler):
    """Sends the ``rx90tui`` loggers' records to a :class:`LogBuffer`."""

    def __init__(self, buffer: LogBuffer) -> None:
        super().__init__(logging.INFO)
        self.buffer = buffer

    def emit(self, record: logging.LogRecord) -> None:
        try:
            message = record.getMessage()
        except Exception:  # a bad format string must not break the daemon's thread
            message = str(record.msg)
        self.buffer.add(record.created, record.levelno, record.name, message)

    def attach(self) -> None:
        """Receive the ``rx90tui`` loggers' records from INFO up."""
        logger = logging.getLogger("rx90tui")
        if logger.getEffectiveLevel() > logging.INFO:
            logger.setLevel(logging.INFO)
        logger.addHandler(self)

    def detach(self) -> None:
        logging.getLogger("rx90tui").removeHandler(self)


class Feed:
    """The buffers of one daemon, written on its loop (see the module docstring).

    ``log``: the ring the log lines go to; without one the feed has its own, filled while it
    runs (:meth:`start` … :meth:`close`). Call :meth:`bind` before the daemon starts (so the
    start-up events count), :meth:`start` once it listens, :meth:`close` once it stopped.
    """

    def __init__(self, log: LogBuffer | None = None) -> None:
        self.log = log if log is not None else LogBuffer()
        self._own_handler = None if log is not None else BufferHandler(self.log)
        self.daemon: Daemon | None = None
        self._recorder: Callable[[], Recorder | None] = lambda: None
        self._demo_site: str | None = None
        self._loop: asyncio.AbstractEventLoop | None = None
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
        self._ticker: asyncio.Task[None] | None = None
        self._closed = False
        #: Called on the daemon's loop after each new snapshot (the control server's wake-up).
        self.on_snapshot: list[Callable[[Snapshot], None]] = []

    # -- life cycle ----------------------------------------------------------------------
    def bind(
        self, daemon: Daemon, recorder: Callable[[], Recorder | None], demo_site: str | None
    ) -> None:
        """Subscribe to ``daemon``; ``recorder()`` is the session's current recorder."""
        self.daemon = daemon
        self._recorder = recorder
        self._demo_site = demo_site
        bus = daemon.bus
        self._unsubscribe.append(bus.subscribe(self._on_change, CHANGE_KINDS))
        self._unsubscribe.append(bus.subscribe(self._on_joints, {JointsSampled}))
        self._unsubscribe.append(daemon.motion.subscribe(self._after_cycle))
        if self._own_handler is not None:
            self._own_handler.attach()

    def start(self) -> None:
        """The daemon listens: take the first snapshot and keep them coming (on its loop)."""
        self._loop = asyncio.get_running_loop()
        self.take_snapshot()
        self._ticker = asyncio.ensure_future(self._snapshot_ticker())

    async def close(self) -> None:
        """The daemon stopped: the last snapshot says so (``running`` False); unsubscribe."""
        if self._ticker is not None:
            self._ticker.cancel()
            await asyncio.gather(self._ticker, return_exceptions=True)
            self._ticker = None
        self.unbind()
        if not self._closed:
            self._closed = True  # a snapshot still scheduled must not overwrite the last one
            snap = self._snapshot
            if snap is not None:
                self._snapshot = replace(snap, running=False, recording=self.recording_status())

    def unbind(self) -> None:
        for unsubscribe in self._unsubscribe:
            unsubscribe()
        self._unsubscribe.clear()
        if self._own_handler is not None:
            self._own_handler.detach()

    # -- the daemon's loop: subscribers and snapshots ----------------------------------------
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
            self._loop.call_soon(self.take_snapshot)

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
                self.take_snapshot()

    def _after_cycle(self, commanded: JointState, measured: JointState) -> None:
        """Called by the motion controller after each cycle: the setpoint has been sent.

        The periodic snapshot is scheduled from here so that it runs right after a cycle,
        with most of a period to spare, instead of on a timer of its own that could fall just
        before a control deadline and delay that wake-up. One comparison a cycle otherwise.
        """
        if self._loop is None:
            return
        if commanded.t >= self._next_snapshot_t and not self._snapshot_pending:
            self._next_snapshot_t = commanded.t + SNAPSHOT_PERIOD_S
            self._snapshot_pending = True
            self._loop.call_soon(self.take_snapshot)

    def recording_status(self) -> RecordingStatus | None:
        recorder = self._recorder()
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
        assert self.daemon is not None
        return float(self.daemon.clock.now())

    def take_snapshot(self) -> None:
        """A new snapshot of the daemon's state, now (on the daemon's loop)."""
        self._snapshot_pending = False
        d = self.daemon
        if d is None or self._closed:
            return
        self._last_snapshot_t = self._clock_now()
        v = d.view()  # the daemon's read model: the feed reads nothing else of it
        snap = self._snapshot = Snapshot(
            version=self._version,
            taken_wall=time.time(),
            fields=v.fields,
            platforms=v.platforms,
            holds=v.holds,
            teleop=v.teleop,
            clients=v.clients,
            rejected=v.rejected,
            last_change=dict(self._last_change),
            move=self._last_move,
            move_refusal=v.move_refusal,
            ihm_port=v.ihm_port,
            dreams_port=v.dreams_port,
            site_lines=v.site_lines,
            telemetry_lines=v.telemetry_lines,
            recording=self.recording_status(),
            demo_site=self._demo_site,
            arm_mode=v.arm_mode,
            measure_note=v.measure_note,
            live_hand=v.live_hand,
            delayed_hand=v.delayed_hand,
            teleop_target=v.teleop_target,
            scene=v.scene,
            site_age_s=v.site_age_s,
            site_still_s=v.site_still_s,
        )
        for callback in self.on_snapshot:
            callback(snap)

    # -- any thread: reading ---------------------------------------------------------------
    def snapshot(self) -> Snapshot | None:
        """The latest snapshot (None before the daemon started)."""
        return self._snapshot

    def latest_joints(self) -> JointReading | None:
        return self._latest_joints

    def joint_history(self, seconds: float) -> list[JointReading]:
        """Joint readings of the last ``seconds`` (oldest first)."""
        with self._joints_lock:
            return last_seconds(self._joints, seconds)

    def joints_after(self, t: float) -> list[JointReading]:
        """Joint readings newer than monotonic time ``t`` (s), oldest first."""
        with self._joints_lock:
            out: list[JointReading] = []
            for reading in reversed(self._joints):
                if reading.t <= t:
                    break
                out.append(reading)
        out.reverse()
        return out

    def log_since(self, seq: int) -> list[LogLine]:
        """Log lines numbered after ``seq`` (oldest first)."""
        return self.log.since(seq)
