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
import inspect
import logging
import sys
import threading
from collections.abc import Callable
from typing import Any

from rx90tui import gcpolicy
from rx90tui.config import Config
from rx90tui.control.feed import (
    JOINT_HISTORY_S,
    LOG_LINES_KEPT,
    SNAPSHOT_PERIOD_S,
    BufferHandler,
    Change,
    Feed,
    JointReading,
    LogBuffer,
    LogLine,
    MoveReport,
    RecordingStatus,
    Snapshot,
)
from rx90tui.core.platforms import validate_address, validate_platform_number
from rx90tui.daemon import Daemon
from rx90tui.demo import demo_config
from rx90tui.protocols.ihm_param import FLAG_NAMES
from rx90tui.protocols.p3_ihm import MoveOrder
from rx90tui.record.recorder import Recorder
from rx90tui.runtime import Session
from rx90tui.sim.site_sim import SiteSimulator

log = logging.getLogger("rx90tui.console")

__all__ = [  # what the panels import from here (the feed's types, re-exported)
    "JOINT_HISTORY_S",
    "LOG_LINES_KEPT",
    "SNAPSHOT_PERIOD_S",
    "BridgeError",
    "Change",
    "DaemonBridge",
    "JointReading",
    "LogLine",
    "MoveReport",
    "RecordingStatus",
    "Snapshot",
    "validate_platform",
]

#: The GIL switch interval while the console runs (s): the daemon's own
#: (:data:`rx90tui.gcpolicy.SWITCH_INTERVAL_S`), set before the daemon's thread starts, so
#: that the control thread gets the GIL back promptly while the UI thread renders.
SWITCH_INTERVAL_S = gcpolicy.SWITCH_INTERVAL_S


class BridgeError(RuntimeError):
    """The daemon could not start, or did not answer in time."""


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

    #: This console hosts the daemon: quitting it, or losing its terminal, stops the cell.
    hosts_daemon = True
    #: Never waits for a daemon: it is the daemon (see ``ConsoleBridge.gone``).
    gone: str | None = None
    read_only = False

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
        self._log = LogBuffer()
        self._log_handler = BufferHandler(self._log)
        #: The buffers the UI reads, written on the daemon thread (also what the control
        #: socket serves to attached consoles).
        self.feed = Feed(self._log)
        self.stop_reason: str | None = None
        self._tasks: set[asyncio.Future[Any]] = set()  # async actions running on the loop

    # -- life cycle ----------------------------------------------------------------------
    def start(self, timeout_s: float = 30.0) -> None:
        """Start the daemon thread and wait until the daemon listens; raises BridgeError."""
        if self._thread is not None:
            raise BridgeError("the bridge is already started")
        self._log_handler.attach()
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

    def _restore(self) -> None:
        self._log_handler.detach()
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
            feed=self.feed,
        )
        await session.start()  # on a failure it has stopped (and closed the feed) already
        self._ready.set()
        try:
            await session.wait()
        finally:
            await session.stop()

    @property
    def daemon(self) -> Daemon | None:
        return None if self.session is None else self.session.daemon

    @property
    def simulator(self) -> SiteSimulator | None:
        return None if self.session is None else self.session.simulator

    @property
    def recorder(self) -> Recorder | None:
        return None if self.session is None else self.session.recorder

    def _take_snapshot(self) -> None:
        self.feed.take_snapshot()

    # -- UI-thread side: reading ---------------------------------------------------------
    def snapshot(self) -> Snapshot | None:
        """The latest snapshot (None before the daemon started)."""
        return self.feed.snapshot()

    def latest_joints(self) -> JointReading | None:
        return self.feed.latest_joints()

    def joint_history(self, seconds: float) -> list[JointReading]:
        """Joint readings of the last ``seconds`` (oldest first)."""
        return self.feed.joint_history(seconds)

    def log_since(self, seq: int) -> list[LogLine]:
        """Log lines numbered after ``seq`` (oldest first)."""
        return self._log.since(seq)

    def note(self, message: str, level: int = logging.INFO) -> None:
        """Add a console line to the log (a refusal shown to the operator, an action)."""
        log.log(level, message)

    # -- UI-thread side: actions -----------------------------------------------------------
    def submit(self, fn: Callable[..., Any], *args: Any) -> concurrent.futures.Future[Any]:
        """Run ``fn(*args)`` on the daemon's loop; the future holds its result or exception.
        An ``async`` ``fn`` runs as a task on that loop, the future set when it ends."""
        future: concurrent.futures.Future[Any] = concurrent.futures.Future()
        daemon = self.daemon
        if daemon is None or not self.running:
            future.set_exception(BridgeError("the daemon is not running"))
            return future

        def call() -> None:
            if not future.set_running_or_notify_cancel():
                return
            try:
                result = fn(*args)
            except Exception as exc:  # delivered to the UI, which shows it
                future.set_exception(exc)
                return
            if not inspect.isawaitable(result):
                future.set_result(result)
                return
            task = asyncio.ensure_future(result)
            self._tasks.add(task)  # kept until it ends (asyncio holds tasks only weakly)
            task.add_done_callback(lambda done: self._deliver(done, future))

        try:
            daemon.call_soon(call)
        except RuntimeError as exc:  # the loop closed under us
            future.set_exception(BridgeError(f"the daemon is not running: {exc}"))
        return future

    def _deliver(self, task: asyncio.Future[Any], future: concurrent.futures.Future[Any]) -> None:
        self._tasks.discard(task)
        if task.cancelled():
            future.set_exception(BridgeError("the daemon stopped before the action ended"))
        elif (exc := task.exception()) is not None:
            future.set_exception(exc)
        else:
            future.set_result(task.result())

    # Every action is one of the daemon's commands (rx90tui.operations), source "console".
    def set_param(self, name: str, value: int | float) -> concurrent.futures.Future[Any]:
        """Set one parameter from the console. The state validates it (once, for every front
        end): a bad value comes back as the future's ParamValueError, and changes nothing."""
        return self._do("set_params", {name: value})

    def toggle(self, name: str) -> concurrent.futures.Future[Any]:
        """Flip a 0/1 parameter, reading its value on the daemon thread (never a stale one)."""
        if name not in FLAG_NAMES:
            raise ValueError(f"{name} is not a 0/1 parameter")
        return self._do("toggle", name)

    def operator_stop(self) -> concurrent.futures.Future[Any]:
        """The stop key: a latched hold (SPEC §2.3); the arm decelerates and holds."""
        return self._do("stop")

    def clear_holds(self) -> concurrent.futures.Future[Any]:
        """The explicit clear of every latched hold; the future holds their names."""
        return self._do("clear_holds")

    def set_platform(self, number: int, host: str, port: int) -> concurrent.futures.Future[Any]:
        """Same effect as ``100 N Port AddIP``. The state validates it with the one address
        rule: a bad address comes back as the future's ValueError, and changes nothing."""
        return self._do("set_platform", number, host, port)

    def reload_scene(self) -> concurrent.futures.Future[Any]:
        """Read the configuration file's ``[scene]`` again; the future holds the outcome (a
        :class:`~rx90tui.scene.status.SceneStatus`: loaded, unchanged or refused, and why)."""
        return self._do("reload_scene")

    def move(self, order: MoveOrder) -> concurrent.futures.Future[Any]:
        """Hand a MoveOrder (protocol units: rad, m, s) to the daemon, as a ``10000`` line."""
        return self._do("move", order)

    def start_recording(self, path: str | None = None) -> concurrent.futures.Future[Any]:
        """Start recording the session to ``path`` (refused if a recording is active); the
        future's result is the file's absolute path. Without ``path`` the file is named after
        the time the recording starts; a name that is not absolute goes into
        ``[record] directory``."""

        async def start() -> str:
            file = await self._session().operations.start_recording(path, "console")
            self._take_snapshot()
            return file

        return self.submit(start)

    def stop_recording(self) -> concurrent.futures.Future[Any]:
        """Stop the active recording; the future holds its path."""

        async def stop() -> str:
            file = await self._session().operations.stop_recording("console")
            self._take_snapshot()
            return file

        return self.submit(stop)

    def _do(self, command: str, *args: Any) -> concurrent.futures.Future[Any]:
        session = self.session
        if session is None:
            future: concurrent.futures.Future[Any] = concurrent.futures.Future()
            future.set_exception(BridgeError("the daemon is not running"))
            return future
        return self.submit(getattr(session.operations, command), *args, "console")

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
