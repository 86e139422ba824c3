"""One session of the cell: configuration → demo site → daemon → recorder, and its stop order.

Every front end that hosts a daemon runs it through :class:`Session`: the headless
``rx90tui daemon`` command (:mod:`rx90tui.commands.cell`) and the console's bridge
(:mod:`rx90tui.console.bridge`). The start and the stop are written here once.

Start: the recorder first (so that it holds the daemon's start-up events), then the demo site
(so that the daemon's site client finds it listening), then the daemon, then the live Foxglove
view when ``[foxglove] enabled`` (``--foxglove``; :mod:`rx90tui.record.live`), a subscriber of
the daemon's bus, then the ROS 2 node when ``[ros2] enabled`` (``--ros2``; :mod:`rx90tui.ros2.node`),
then the local control socket attached consoles use
(:mod:`rx90tui.control.server`; refused, and nothing runs, when another daemon serves that
socket).

Stop, whatever asked for it (a signal, the console's quit, a hang-up, a fatal error):

1. :meth:`Session.request_stop` — synchronous, safe from a signal handler — latches the
   daemon's permanent ``shutdown`` hold and locks the motion controller out: from this
   instant no source can give the arm a new target, and the arm brakes within its limits;
   the ROS 2 node's commands stop reaching the daemon;
2. :meth:`~rx90tui.daemon.Daemon.stop` stops the sources (teleoperation, the master-site
   client; move orders are refused by the hold), waits for the arm to be at rest (bounded by
   its braking time), lets go of the drive, and closes the listeners and tasks; the live
   Foxglove view and the ROS 2 node stop right after it (they showed the whole stop);
3. the control socket closes (attached consoles watched the arm brake; their actions were
   refused by the hold), then the recorder, after the daemon, so the recording holds the whole
   stop down to the arm at rest;
4. the demo site closes last, after the daemon's client has left it.
"""

from __future__ import annotations

import asyncio
import logging
from pathlib import Path
from typing import Any

from rx90tui.clock import Clock
from rx90tui.config import Config
from rx90tui.control.feed import Feed
from rx90tui.control.server import ControlServer
from rx90tui.core.platforms import PLATFORM_KEYS
from rx90tui.daemon import Daemon
from rx90tui.demo import demo_config, make_site_simulator
from rx90tui.operations import Operations
from rx90tui.record.live import LivePublisher
from rx90tui.record.recorder import Recorder
from rx90tui.sim.site_sim import SiteSimulator

log = logging.getLogger("rx90tui.session")


class Session:
    """A daemon with its optional demo site and recorder, on the running asyncio loop.

    ``demo``: start the simulated master site too (and select it once started unless
    ``select_demo_site`` is False). ``record``: record the session to that file from the start.
    ``feed``: the buffers a front end reads (the in-process console's); without one the
    session makes its own when the control socket is enabled (``[control] enabled``).
    """

    def __init__(
        self,
        config: Config,
        *,
        demo: bool = False,
        record: str | Path | None = None,
        quiet_gc: bool = True,
        clock: Clock | None = None,
        select_demo_site: bool = True,
        feed: Feed | None = None,
    ) -> None:
        if demo:
            config = demo_config(config)
        self.config = config
        self.demo = demo
        self.select_demo_site = select_demo_site
        self.daemon = Daemon(config, clock, quiet_gc=quiet_gc)
        #: the one set of commands the front ends give (the consoles, the control socket)
        self.operations = Operations(self.daemon, self)
        self.simulator: SiteSimulator | None = make_site_simulator(config) if demo else None
        self.recorder: Recorder | None = None
        self._recorders: list[Recorder] = []  # every one started: the stop waits for each
        #: the live Foxglove view (``[foxglove] enabled``), started after the daemon
        self.live: LivePublisher | None = None
        #: the ROS 2 node (``[ros2] enabled``), started after the daemon
        self.ros2: Any = None
        self._initial_record = record
        control = config.control
        if feed is None and control.enabled:
            feed = Feed()
        self.feed = feed
        if feed is not None:
            feed.bind(self.daemon, lambda: self.recorder, config.demo.site if demo else None)
        enabled = control.enabled and feed is not None
        self.control: ControlServer | None = ControlServer(self, feed, control) if enabled else None
        self._stop_requested = asyncio.Event()
        self._stopped = asyncio.Event()
        self._stop_started = False
        #: Why the session stops (the first reason asked for), None while it runs.
        self.stop_reason: str | None = None

    # -- start -----------------------------------------------------------------------------
    async def start(self) -> None:
        """Recorder, demo site, daemon. On a failure everything started is stopped again and
        the error is raised (an ``OSError`` for a port in use, for instance)."""
        if self.config.ros2.enabled:
            from rx90tui.ros2.node import check_extra

            check_extra()  # Ros2StartError (an OSError), before anything starts
        try:
            if self._initial_record:
                await self.start_recording(self._initial_record)
            if self.simulator is not None:
                await self.simulator.start()
            await self.daemon.start()
            if self.config.foxglove.enabled:
                live = LivePublisher(
                    self.daemon.bus,
                    self.daemon.clock,
                    self.config.arm,
                    self.config.foxglove,
                    float(self.daemon.state["Retard"]),
                )
                live.start()  # LiveStartError (an OSError) when it cannot
                self.live = live
            if self.config.ros2.enabled:
                from rx90tui.ros2.node import Ros2Node

                node = Ros2Node(self.daemon, self.config.ros2, self.operations)
                await node.start()  # Ros2StartError (an OSError) when it cannot
                self.ros2 = node
            if self.feed is not None:
                self.feed.start()
            if self.control is not None:
                await self.control.start()
        except BaseException as exc:
            self.request_stop(f"could not start: {exc}")
            await self.stop()
            raise
        if self.simulator is not None and self.select_demo_site:
            site = PLATFORM_KEYS[self.config.demo.site]
            self.daemon.state.set_params({"SiteM": site}, "demo")

    # -- recording -------------------------------------------------------------------------
    async def start_recording(self, path: str | Path) -> Recorder:
        """Record from now on to ``path`` (a relative one in ``[record] directory``, which is
        made if missing); refused (ValueError) while a recording is active. The recorder's
        ``path`` is absolute. The folder and the file are made on a worker thread: the loop
        (the arm's control) never waits."""
        current = self.recorder
        if current is not None and current.status().active:
            raise ValueError(f"already recording to {current.path}")
        path = self.config.record.session_path(path)
        try:
            await asyncio.to_thread(path.parent.mkdir, parents=True, exist_ok=True)
        except OSError as exc:
            raise ValueError(f"cannot make {path.parent}: {exc.strerror or exc}") from None
        recorder = Recorder(self.daemon.recording_source(), path)
        self.recorder = recorder
        self._recorders = [r for r in self._recorders if not r.finished] + [recorder]
        await recorder.start_async()
        log.info("recording to %s", path)
        return recorder

    async def stop_recording(self) -> str:
        """Stop the active recording; returns its path, once the file is closed (ValueError if
        there is none). The loop never waits for the disk (issue 21)."""
        recorder = self.recorder
        if recorder is None or not recorder.status().active:
            raise ValueError("no recording is active")
        await recorder.stop_async()
        log.info("recording stopped: %s", recorder.path)
        return str(recorder.path)

    # -- stop ------------------------------------------------------------------------------
    def request_stop(self, reason: str) -> None:
        """Step 1 of the stop order, at once: the permanent hold and the lock-out (the arm
        brakes from here); then :meth:`wait` returns. Call it on the session's loop (a signal
        handler installed with ``loop.add_signal_handler`` is)."""
        if self.stop_reason is None:
            self.stop_reason = reason
        self.daemon.begin_stop(reason)
        if self.ros2 is not None:
            self.ros2.stop_commands()
        self._stop_requested.set()

    async def wait(self) -> str:
        """Until a stop is requested or the daemon fails; returns why."""
        requested = asyncio.ensure_future(self._stop_requested.wait())
        failed = asyncio.ensure_future(self.daemon.failed.wait())
        try:
            await asyncio.wait({requested, failed}, return_when=asyncio.FIRST_COMPLETED)
        finally:
            requested.cancel()
            failed.cancel()
        if self.stop_reason is None:
            self.request_stop(f"fatal error: {self.daemon.fatal_reason}")
        return self.stop_reason or "stop requested"

    async def stop(self, reason: str | None = None) -> None:
        """The stop order (module docstring). Safe to call twice; the second call waits."""
        self.request_stop(reason or self.stop_reason or "stop requested")
        if self._stop_started:
            await self._stopped.wait()
            return
        self._stop_started = True
        try:
            await self.daemon.stop(self.stop_reason or "stop requested")
            if self.live is not None:
                try:
                    # On the loop, not a worker thread: the daemon has stopped (no control
                    # cycle is left to delay), and the Foxglove SDK's server stopped from a
                    # worker thread lost the loop's wake-up now and then (the session hung
                    # after "foxglove live view stopped"; reproduced 1 run in 2 under load).
                    self.live.stop()
                except Exception:  # the daemon is stopped; report and go on closing
                    log.exception("the foxglove live view did not stop cleanly")
            if self.ros2 is not None:
                try:
                    self.ros2.stop()
                except Exception:  # the daemon is stopped; report and go on closing
                    log.exception("the ros2 node did not stop cleanly")
            if self.control is not None:
                await self.control.close(self.stop_reason or "stop requested")
            if self.feed is not None:
                await self.feed.close()
            for recorder in self._recorders:  # the active one, and any still closing
                try:
                    await recorder.stop_async()
                except Exception:  # the daemon is stopped; report and go on closing
                    log.exception("the recorder did not stop cleanly")
            if self.simulator is not None:
                await self.simulator.stop()
        finally:
            self._stopped.set()

    @property
    def stopped(self) -> bool:
        return self._stopped.is_set()

    async def run(self) -> str:
        """Start, run until a stop is requested or the daemon fails, stop; returns why."""
        await self.start()
        try:
            return await self.wait()
        finally:
            await self.stop()
