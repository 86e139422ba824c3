"""The daemon (``rx90Demon``, SPEC §4): assembles the state, the servers, the arm and the loops.

Data flows one way: inputs (master-site lines, IHM lines, console actions) change the state
or feed the pipeline; outputs (the arm, telemetry to DREAMS / IHM / IGRIP, the recorder, the
console) follow. The supervisory loop starts and stops the robot task, the site connection and
the telemetry as the parameters change — reacting to each change at once, and re-checking
periodically.

Everything runs on one asyncio event loop; a front end in another thread (the console) calls
:meth:`Daemon.call_soon` to act and reads snapshots.
"""

from __future__ import annotations

import asyncio
import dataclasses
import gc
import logging
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from rx90tui import gcpolicy
from rx90tui.arm.collision import CollisionModel, refuse_overlap, validate_scene
from rx90tui.arm.ik import IKError
from rx90tui.arm.model import ArmModel, Pose
from rx90tui.arm.motion import Mode, MotionController, MoveEnd, MoveOutcome
from rx90tui.arm.robot import Robot, RobotStatus
from rx90tui.arm.trajectory import MoveRejected
from rx90tui.clock import Clock, MonotonicClock
from rx90tui.config import Config, load_config
from rx90tui.core.eventlog import EventLog
from rx90tui.core.events import (
    Event,
    EventBus,
    HoldChanged,
    JointsSampled,
    LogNoted,
    MoveReported,
    OrderedMove,
    ParamChanged,
    SampleReceived,
)
from rx90tui.core.holds import OPERATOR_STOP, SHUTDOWN, TERMINAL_LOST
from rx90tui.core.permission import why_not
from rx90tui.core.platforms import DREAMS, IHM, PLATFORM_KEYS, PLATFORM_NAMES, SITE_STATE
from rx90tui.core.state import DaemonState
from rx90tui.errors import ConfigError
from rx90tui.net.dreams_server import DreamsServer
from rx90tui.net.igrip_client import IgripClient
from rx90tui.net.ihm_server import IhmServer
from rx90tui.net.server import Listener
from rx90tui.net.site_client import SiteClient
from rx90tui.protocols.ihm_param import SITE_IHM
from rx90tui.protocols.p1_site import PoseSample
from rx90tui.protocols.p2_telemetry import format_telemetry
from rx90tui.protocols.p3_ihm import MOVE_JOINTS, MoveOrder
from rx90tui.record.recorder import RecordingSource
from rx90tui.robots.errors import describe
from rx90tui.robots.sim import SimulatedArm
from rx90tui.scene.settings import SceneSettings
from rx90tui.scene.status import SceneStatus
from rx90tui.tasks import cancel_all, spawn
from rx90tui.teleop.pipeline import Teleoperation

log = logging.getLogger("rx90tui.daemon")

#: The wait for rest at a stop: the arm's braking time from its state at the stop, times this,
#: plus the slack below (s). Past it the daemon lets go anyway, and says so.
BRAKING_TIME_MARGIN = 1.5
BRAKING_TIME_SLACK_S = 0.5
#: Letting go of the robot at a stop (power off, the link closed) takes at most this plus three
#: times its settle time (s); past it the daemon stops without it, and says so.
ROBOT_RELEASE_SLACK_S = 10.0
#: How often the selected master site's silence is checked against its timeout (s).
SITE_WATCH_PERIOD_S = 0.1


@dataclass(frozen=True)
class DaemonView:
    """What a front end reads of the daemon, at one instant (:meth:`Daemon.view`, built on the
    daemon's loop; plain values only, safe to hand to another thread or encode)."""

    fields: dict[str, int | float]
    platforms: tuple[Any, ...]
    holds: tuple[Any, ...]
    teleop: Any
    clients: tuple[Any, ...]
    rejected: dict[str, int]
    move_refusal: str | None
    ihm_port: int | None
    dreams_port: int | None
    site_lines: int
    telemetry_lines: int
    arm_mode: str  # the motion controller's mode: hold, move, stream, stopping
    measure_note: str | None  # why the measured joints are not live, else None
    #: the selected site's hand in World (live, delayed) and the tool target streamed, as
    #: (x, y, z m, roll, pitch, yaw rad), or None
    live_hand: tuple[float, ...] | None
    delayed_hand: tuple[float, ...] | None
    teleop_target: tuple[float, ...] | None
    #: the scene in force and the last reload's outcome
    scene: SceneStatus | None = None
    #: the selected master site: the age of its last sample (or of its connection, before
    #: one), and how long its pose has not changed (s, the daemon's clock); None without one
    site_age_s: float | None = None
    site_still_s: float | None = None


def _xyz_rpy(pose: Pose | None) -> tuple[float, ...] | None:
    return None if pose is None else pose.to_xyz_rpy()


class Daemon:
    """The whole daemon, headless. Front ends subscribe to :attr:`bus` and read :meth:`view`."""

    def __init__(
        self, config: Config, clock: Clock | None = None, *, quiet_gc: bool = False
    ) -> None:
        """``quiet_gc``: full garbage collections only while the arm is at rest (see
        :mod:`rx90tui.gcpolicy`; process-wide, for the ``daemon`` command and the console)."""
        self.config = config
        self.quiet_gc = quiet_gc
        self._gc_held = False  # this daemon's share of the gc policy (released by stop)
        self.clock: Clock = clock or MonotonicClock()
        self.bus = EventBus(self.clock)
        self.state = DaemonState(self.bus)
        self._event_log = EventLog()
        self._event_log.attach(self.bus)

        # the arm
        self.model = ArmModel(config.arm)
        self.robot = self._build_robot(config)
        self.collision = CollisionModel(self.model, config.scene or SceneSettings())
        self.scene_status = _scene_status(self.collision, 1, config.source or "")
        self.motion = MotionController(
            config.arm, self.model, self.robot, self.clock, collision=self.collision
        )
        self.motion.subscribe_moves(self._move_ended)

        # teleoperation
        self.teleop = Teleoperation(
            state=self.state,
            motion=self.motion,
            model=self.model,
            settings=config.teleop,
            clock=self.clock,
        )
        self.stack = self.teleop.stack  # teleoperation's pose stack (counters; site stops clear it)

        self._build_servers(config)

        self._tasks: list[asyncio.Task] = []
        self._side_tasks: set[asyncio.Task] = set()  # spawned by the daemon, kept till done
        self._connect_task: asyncio.Task | None = None  # the one robot connect in flight
        self._link_fault_latched = False  # robot_link was latched for the robot's fault
        self._reconcile_pending = False
        self._reconciling = 0
        self._braking: asyncio.Task | None = None
        self._telemetry_t0: float | None = None
        self.telemetry_lines = 0
        self.telemetry_errors = 0
        self.telemetry_missed = 0  # telemetry periods skipped because the loop woke late
        # The master sites' liveness (issue 18), on the daemon's clock: each site's last
        # sample, the last change of its pose, its connection; the sites shown off (silent).
        self._site_seen: dict[int, float] = {}
        self._site_moved: dict[int, tuple[float, tuple[float, ...]]] = {}
        self._site_up: dict[int, float] = {}
        self._site_silent: set[int] = set()
        self.started = asyncio.Event()
        self._stopping = False
        self._stop_running = False
        self._stopped = asyncio.Event()
        self._teleop_task: asyncio.Task | None = None
        self.failed = asyncio.Event()  # a task died: the session must stop (fatal_reason)
        self.fatal_reason: str | None = None

        for name, (host, port) in config.platforms.items():
            number = PLATFORM_KEYS[name]
            self.state.set_platform(
                number, host, port, "config", listen_any=number in (IHM, DREAMS)
            )
        params = dict(config.params)
        if config.daemon.real_arm or self._real_robot:
            params["RobotRX90"] = 0  # SPEC §6: a real arm is powered only when requested
        self.state.set_params(params, "config")
        self.bus.subscribe(self._on_change, {ParamChanged, HoldChanged})
        self.bus.subscribe(self._on_param, {ParamChanged})
        self.robot.on_status_change(self._schedule_reconcile)

    @property
    def _real_robot(self) -> bool:
        """A backend that switches arm power on request (SPEC §6), not the simulated arm."""
        return self.robot.powers_on_request

    def _build_robot(self, config: Config) -> Robot:
        """The ``[robot]`` backend: the simulated arm, the V+ serial terminal, or a real-time
        controller's setpoint stream over TCP."""
        robot_settings = config.robot
        if robot_settings is not None and robot_settings.backend == "vplus":
            from rx90tui.robots.vplus import VPlusRobot

            def report(level: str, message: str) -> None:
                self.bus.publish(LogNoted(level, message), "robot")

            return VPlusRobot(robot_settings, config.arm, self.model, self.clock, report=report)
        if robot_settings is not None and robot_settings.backend == "stream":
            from rx90tui.robots.stream import StreamRobot

            def report_stream(level: str, message: str) -> None:
                self.bus.publish(LogNoted(level, message), "robot")

            return StreamRobot(robot_settings, config.arm, self.clock, report=report_stream)
        return SimulatedArm(config.arm, self.clock)

    def _build_servers(self, config: Config) -> None:
        """The legacy IHM and DREAMS servers with their listeners, and the IGRIP mirror (the
        master-site client is made by the supervisor when a site is selected)."""
        limit = config.daemon.client_buffer_bytes
        self.ihm = IhmServer(
            self.state,
            states_reply=config.daemon.states_reply,
            buffer_limit=limit,
            on_move=self.handle_move_order,
            on_platform=self._platform_changed,
            remote_listen=config.daemon.remote_listen,
            first_line_keeps_clutch=config.daemon.first_line_keeps_clutch,
            hold_shows_as=config.daemon.hold_shows_as,
        )
        self.dreams = DreamsServer(self.state, buffer_limit=limit)
        self.ihm_listener, self.dreams_listener = (
            Listener(
                name,
                handle,
                allow=allow,
                max_clients=config.daemon.max_clients,
                log=logging.getLogger(f"rx90tui.{name}"),
            )
            for name, handle, allow in (
                ("ihm", self.ihm.handle, config.daemon.ihm_allow),
                ("dreams", self.dreams.handle, config.daemon.dreams_allow),
            )
        )
        self.site_client: SiteClient | None = None
        #: master-site slots fed by another source (the ROS 2 node): no TCP client for them
        self.external_sites: dict[int, str] = {}
        self.igrip = IgripClient(
            self.state,
            self.clock,
            config.igrip_address,
            config.igrip,
            backoff_initial_s=config.daemon.site_backoff_initial_s,
            backoff_max_s=config.daemon.site_backoff_max_s,
        )

    # -- life cycle ----------------------------------------------------------------------
    async def start(self) -> None:
        """Open the listening sockets and start every task (SPEC §4 steps 1-2)."""
        ihm, dreams = self.state.platforms[IHM], self.state.platforms[DREAMS]
        await self.ihm_listener.open(ihm.host, ihm.port)
        await self.dreams_listener.open(dreams.host, dreams.port)
        # a configured port 0 means "any free port": the table shows the one bound
        self.state.set_platform(IHM, ihm.host, self.ihm_listener.port, "daemon")
        self.state.set_platform(DREAMS, dreams.host, self.dreams_listener.port, "daemon")
        self._teleop_task = asyncio.ensure_future(self.teleop.run())
        self._tasks = [
            asyncio.ensure_future(self.motion.run()),
            self._teleop_task,
            asyncio.ensure_future(self._telemetry_loop()),
            asyncio.ensure_future(self._supervise()),
            asyncio.ensure_future(self._watch_sites()),
        ]
        if self.quiet_gc:
            gcpolicy.install()
            self._gc_held = True
            self._tasks.append(asyncio.ensure_future(self._collect_when_still()))
        for task in self._tasks:
            task.add_done_callback(self._task_ended)
        await self.reconcile()
        self.started.set()

    def _task_ended(self, task: asyncio.Task) -> None:
        """A daemon task ended by itself: a fatal error. The arm brakes (the stop order's
        first step) and :attr:`failed` tells the session to stop."""
        if task.cancelled() or self._stopping:
            return
        error = task.exception()
        what = f"{task.get_coro().__qualname__} ended" + (f": {error!r}" if error else "")
        log.critical("fatal: %s", what, exc_info=error)
        self.fatal_reason = what
        self.begin_stop(f"fatal error: {what}")
        self.failed.set()

    async def stop(self, reason: str = "stop requested") -> None:
        """Stop for good, in the one stop order (every stop path comes here).

        1. :meth:`begin_stop`: a latched hold that nothing can clear, and the motion
           controller locked out (no new target is ever applied) and braking;
        2. the sources stop: teleoperation, the master-site client (move orders are
           refused by the lock and the hold);
        3. the arm comes to rest within its limits (bounded by its braking time);
        4. let go: the drive is released, then the outputs and listeners close and the tasks
           end.

        Safe to call twice: the second call waits for the first to finish.
        """
        self.begin_stop(reason)
        if self._stopped.is_set() or self._stop_running:
            await self._stopped.wait()
            return
        self._stop_running = True
        try:
            await self._stop_sources()
            await self._brake_to_rest()
            self.motion.drive_enabled = False
            await self.igrip.stop()
            await self.ihm_listener.close()
            await self.dreams_listener.close()
            for task in self._tasks:
                task.cancel()
            await asyncio.gather(*self._tasks, return_exceptions=True)
            await cancel_all(self._side_tasks)
            await self._disconnect_robot()
            self.state.set_state("RX90_Stat", int(self.robot.status))
            log.info("daemon stopped")
        finally:
            # even after a step that failed: a policy left installed freezes the heap for good
            if self._gc_held:
                self._gc_held = False
                gcpolicy.uninstall()
            self._stopped.set()

    async def _disconnect_robot(self) -> None:
        """Let go of the robot (power off, close its link), bounded: a stop never hangs on a
        controller that does not answer."""
        bound_s = ROBOT_RELEASE_SLACK_S + 3.0 * self.robot.stop_settle_s
        try:
            async with asyncio.timeout(bound_s):  # not wait_for: 3.11's can swallow a cancel
                await self.robot.disconnect()
        except TimeoutError:
            log.error("the robot did not let go within %.1f s: closing without it", bound_s)

    def begin_stop(self, reason: str) -> None:
        """Step 1 of :meth:`stop`, synchronous (safe from a signal handler on the loop): the
        permanent hold and the lock-out, so the arm brakes from this instant on."""
        if self._stopping:
            return
        self._stopping = True
        log.info("stopping (%s): the arm brakes to rest, then the daemon closes", reason)
        self.state.add_hold(SHUTDOWN, "latched", f"the daemon is stopping ({reason})", "daemon")
        self.motion.lock(f"the daemon is stopping ({reason})")

    @property
    def stopping(self) -> bool:
        return self._stopping

    async def _stop_sources(self) -> None:
        """Stop everything that could give the arm a new target."""
        if self._braking is not None:
            self._braking.cancel()
        teleop_task = self._teleop_task
        if teleop_task is not None:
            teleop_task.cancel()
            await asyncio.gather(teleop_task, return_exceptions=True)
        await self._stop_site()

    async def _brake_to_rest(self) -> bool:
        """Wait, on the daemon's clock, for the arm to come to rest (bounded by its braking
        time plus a margin): never let go at speed. True if it came to rest."""
        motion = self.motion
        if motion.mode is Mode.HOLD or not self._tasks:
            return True
        bound_s = motion.braking_time_s() * BRAKING_TIME_MARGIN + BRAKING_TIME_SLACK_S
        deadline = self.clock.now() + bound_s
        while motion.mode is not Mode.HOLD and self.clock.now() < deadline:
            await self.clock.sleep(self.config.arm.control_period_s)
        if motion.mode is not Mode.HOLD:
            log.error("the arm was not at rest %.2f s after the stop: letting go", bound_s)
            return False
        return True

    def call_soon(self, fn: Callable[..., Any], *args: Any) -> None:
        """Run ``fn(*args)`` on the daemon's loop (from the loop itself or another thread)."""
        loop = self._loop
        if loop is None:
            raise RuntimeError("daemon not started")
        loop.call_soon_threadsafe(fn, *args)

    def recording_source(self) -> RecordingSource:
        """What a :class:`~rx90tui.record.recorder.Recorder` of this daemon reads."""
        return RecordingSource(
            bus=self.bus,
            clock=self.clock,
            state=self.state,
            header_config=self.config.to_mapping,
            settings=self.config.record,
            call_soon=self.call_soon,
        )

    @property
    def _loop(self) -> asyncio.AbstractEventLoop | None:
        return self._tasks[0].get_loop() if self._tasks else None

    # -- supervision (SPEC §4 step 3) ----------------------------------------------------
    def _on_param(self, event: Event) -> None:
        change = event.payload
        assert isinstance(change, ParamChanged)  # subscribed to these only
        if change.name == "Susp" and change.new == 1 and self.motion.mode is Mode.MOVE:
            self.motion.stop()  # the clutch also stops a move order: decelerate and hold

    def _on_change(self, event: Event) -> None:
        hold = event.payload
        if isinstance(hold, HoldChanged) and hold.active and hold.hold_kind == "latched":
            self.robot.halt()  # the legacy hold and every latched stop reach the controller
        self._schedule_reconcile()

    def _schedule_reconcile(self) -> None:
        """A reconcile pass soon (once, however many changes come before it runs)."""
        if not self._reconcile_pending and not self._stopping:
            self._reconcile_pending = True
            asyncio.get_running_loop().call_soon(self._spawn, self._reconcile_logged(), "reconcile")

    def _spawn(self, coro: Any, name: str) -> asyncio.Task:
        """A side task of the daemon: kept, named, its failure logged (never lost)."""
        return spawn(coro, name=name, keep=self._side_tasks, logger=log)

    async def _supervise(self) -> None:
        while True:
            await self.clock.sleep(0.5)
            await self._reconcile_logged()

    async def _reconcile_logged(self) -> None:
        try:
            await self.reconcile()
        except Exception:  # keep supervising: the next pass retries
            log.exception("supervision pass failed")

    @property
    def settled(self) -> bool:
        """No parameter change is waiting for the supervisor to act on it."""
        return not self._reconcile_pending and self._reconciling == 0

    async def reconcile(self) -> None:
        """Bring tasks in line with the parameters: robot, site connection, IGRIP."""
        self._reconcile_pending = False
        if self._stopping:
            return
        self._reconciling += 1
        try:
            await self._reconcile()
        finally:
            self._reconciling -= 1

    async def _reconcile(self) -> None:
        state = self.state
        # robot: one connect in flight at most; a cleared robot_link hold boots the link again
        link_held = any(h.name == "robot_link" for h in state.holds.latched)
        status = self.robot.status
        if status == RobotStatus.FAULT and not link_held and not self._link_fault_latched:
            # the link failed while running: the arm holds until the operator clears it
            why = self.robot.fault or "the robot reported a fault without a reason"
            state.add_hold("robot_link", "latched", f"robot link failed: {why}")
            self._link_fault_latched = True
            link_held = True
        connecting = self._connect_task is not None and not self._connect_task.done()
        if (
            state["RobotRX90"] == 1
            and status != RobotStatus.ON
            and not link_held
            and not connecting
        ):
            self._connect_task = self._spawn(self._connect_robot(), "robot connect")
        drive = state["RobotRX90"] == 1 and self.robot.status == RobotStatus.ON
        if (
            not drive
            and self.motion.drive_enabled
            and self.motion.mode is not Mode.HOLD
            and self.robot.status == 1
        ):
            # RobotRX90 1 -> 0 while moving: no new target, brake within the limits, let go
            self.motion.lock("the robot is being released (RobotRX90=0): braking to rest")
            if self._braking is None or self._braking.done():
                self._braking = self._spawn(self._release_when_at_rest(), "release the robot")
        else:
            self.motion.drive_enabled = drive
            if (
                self._real_robot
                and state["RobotRX90"] != 1
                and self.robot.status != RobotStatus.OFF
                and not connecting
            ):
                await self.robot.disconnect()  # released and at rest: arm power off
                self._link_fault_latched = False
        state.set_state("RX90_Stat", int(self.robot.status))
        # master site
        site = int(state["SiteM"])
        if site == SITE_IHM or site in self.external_sites:
            if self.site_client is not None:
                await self._stop_site()
        elif (
            self.site_client is None
            or self.site_client.site != site
            or self.site_client.task is None
            or self.site_client.task.done()  # it died: start it again
        ):
            await self._stop_site()
            self.site_client = SiteClient(
                state,
                self.clock,
                site,
                on_sample=self.handle_sample,
                on_connection=self._site_connection,
                backoff_initial_s=self.config.daemon.site_backoff_initial_s,
                backoff_max_s=self.config.daemon.site_backoff_max_s,
                max_position_m=self.config.teleop.site_position_max_m,
            )
            self.site_client.start()
        # IGRIP mirror
        if state["IGRIP"] == 1:
            self.igrip.start()
        else:
            await self.igrip.stop()

    async def _connect_robot(self) -> None:
        """Connect the robot (the one connect in flight); a failure latches ``robot_link``
        with its reason. Then reconcile (``RX90_Stat``, the drive)."""
        try:
            await self.robot.connect()
        except Exception as exc:  # the link failed: latched hold, the daemon keeps running
            reason = describe(exc)  # the backend said it already; the hold says it once more
            self.state.add_hold("robot_link", "latched", f"robot link failed: {reason}")
            self._link_fault_latched = True
        else:
            self._link_fault_latched = False
        finally:
            self._schedule_reconcile()

    async def _collect_when_still(self) -> None:
        """Full garbage collections, only while nothing moves (see :mod:`rx90tui.gcpolicy`)."""
        while True:
            await self.clock.sleep(gcpolicy.FULL_GC_PERIOD_S)
            if self.motion.mode is Mode.HOLD and not self.teleop.engaged:
                gc.collect()

    async def _release_when_at_rest(self) -> None:
        """``RobotRX90`` 1 → 0 while moving: the arm is locked out and braking; once at rest
        (bounded by its braking time), let go of the drive and lift the lock-out."""
        await self._brake_to_rest()
        if self.state["RobotRX90"] != 1:
            self.motion.drive_enabled = False
        if not self._stopping:
            self.motion.unlock()
        await self._reconcile_logged()

    async def _stop_site(self) -> None:
        if self.site_client is not None:
            client, self.site_client = self.site_client, None
            await client.stop()
            self.stack.clear()

    def _platform_changed(self, number: int, source: str) -> None:
        """A platform's address changed (``100 N Port AddIP`` or the console)."""
        entry = self.state.platforms[number]
        if number in (IHM, DREAMS):
            listener = self.ihm_listener if number == IHM else self.dreams_listener
            self._spawn(self._reopen(listener, entry.host, entry.port), f"reopen {listener.role}")
        elif self.site_client is not None and self.site_client.site == number:
            client, self.site_client = self.site_client, None

            async def reconnect() -> None:
                await client.stop(f"closed by the daemon: address changed ({source})")
                await self.reconcile()

            self._spawn(reconnect(), "site reconnect")

    async def _reopen(self, listener: Listener, host: str, port: int) -> None:
        try:
            await listener.open(host, port)
        except OSError as exc:
            log.error(
                "%s: cannot listen on %s:%s (%s); the previous address stays open",
                listener.role,
                host,
                port,
                exc,
            )
            self.bus.publish(
                LogNoted("error", f"{listener.role}: cannot listen on {host}:{port}: {exc}"),
                "daemon",
            )

    def set_platform(self, number: int, host: str, port: int, source: str) -> bool:
        """Same effect as a legacy ``100 N Port AddIP`` line; raises ValueError if invalid."""
        changed = self.state.set_platform(number, host, port, source)
        if changed:
            self._platform_changed(number, source)
        return changed

    # -- inputs --------------------------------------------------------------------------
    def handle_sample(
        self, site: int, sample: PoseSample, raw: str, source: str | None = None
    ) -> None:
        """A master-site pose line arrived (from the site client, or another intake such as
        ROS 2 naming its ``source``): publish it (the recording), hand it to teleoperation
        (which stacks it)."""
        now = self.clock.now()
        values = (
            sample.site_time,
            sample.x,
            sample.y,
            sample.z,
            sample.phi,
            sample.theta,
            sample.psi,
        )
        self.bus.publish(SampleReceived(site, raw, values), source or f"site {site}")
        self._site_seen[site] = now
        moved = self._site_moved.get(site)
        if moved is None or moved[1] != values[1:]:
            self._site_moved[site] = (now, values[1:])
        if site in self._site_silent:
            self._site_heard(site, now)
        try:
            self.teleop.on_sample(site, sample, now)
        except Exception:  # never let a pipeline bug end the site connection
            self.teleop.fail_safe("teleoperation failed on a sample")

    # -- the master sites' liveness (issue 18) ----------------------------------------------
    def _site_connection(self, site: int, up: bool) -> None:
        """The site client connected or lost ``site``: its age counts from now."""
        now = self.clock.now()
        self._site_up[site] = now
        self._site_seen.pop(site, None)
        self._site_moved.pop(site, None)
        self._site_silent.discard(site)
        self.teleop.on_connection(site, up)

    def site_age(self, site: int, now: float) -> float | None:
        """Seconds since ``site``'s last sample (since its connection before one), or None."""
        last = self._site_seen.get(site, self._site_up.get(site))
        return None if last is None else max(0.0, now - last)

    async def _watch_sites(self) -> None:
        async for tick in self.clock.ticks(SITE_WATCH_PERIOD_S):  # missed ticks skipped
            self.watch_sites(tick.now)

    def watch_sites(self, now: float) -> None:
        """The selected site, connected but silent for ``[teleop] site_timeout_s``, is shown
        off (its ``*_Stat`` 0) until its next sample: the tracker is unplugged, or its
        driver lost it, behind a live connection."""
        site = int(self.state["SiteM"])
        stat = SITE_STATE.get(site)
        if stat is None or site in self._site_silent or self.state[stat] != 1:
            return
        age = self.site_age(site, now)
        timeout = self.config.teleop.site_timeout_s
        if age is None or age <= timeout:
            return
        self._site_silent.add(site)
        name = PLATFORM_NAMES[site]
        log.warning(
            "site %s: connected, but no sample for %.1f s (site timeout %g s): %s 0 until "
            "it sends again",
            name,
            age,
            timeout,
            stat,
        )
        self.state.set_state(stat, 0, f"site {name}")

    def _site_heard(self, site: int, now: float) -> None:
        self._site_silent.discard(site)
        stat = SITE_STATE[site]
        live = self.state.platforms[site].connected or site in self.external_sites
        if live and self.state[stat] == 0:  # still as the watch left it
            self.state.set_state(stat, 1, f"site {PLATFORM_NAMES[site]}")

    def handle_move_order(self, order: MoveOrder, source: str) -> None:
        """SPEC §4: a move order runs only while SiteM = 3 and no hold is latched."""
        reason = self.move_refusal()
        ordered = OrderedMove(order.kind, tuple(order.values), order.duration_s)
        if reason:
            self.bus.publish(MoveReported("rejected", ordered, reason), source)
            return
        cartesian = self.state["ArtCart"] == 1
        try:
            if order.kind == MOVE_JOINTS:
                outcome = self.motion.start_move(
                    q_target=np.asarray(order.values, dtype=float),
                    duration_s=order.duration_s,
                    cartesian=False,
                )
            else:
                pose = Pose.from_xyz_rpy(*order.values)
                outcome = self.motion.start_move(
                    pose_target=pose, duration_s=order.duration_s, cartesian=cartesian
                )
        except (MoveRejected, IKError) as exc:  # refused: the arm keeps what it was doing
            self.bus.publish(MoveReported("rejected", ordered, exc.reason or str(exc)), source)
            return
        self.teleop.on_move_started()
        started = "slowed" if outcome.slowed else "executed"
        self.bus.publish(_move_report(started, outcome, ordered), source)

    def _move_ended(self, outcome: MoveOutcome, how: MoveEnd) -> None:
        self.bus.publish(_move_report(how.value, outcome), "arm")

    def view(self) -> DaemonView:
        """The read model: one immutable copy of what the front ends show (call on the loop)."""
        st = self.state
        site = self.site_client
        now = self.clock.now()
        selected = int(st["SiteM"])
        moved = self._site_moved.get(selected)
        return DaemonView(
            fields=dict(st.fields),
            platforms=tuple(st.platforms.named()),
            holds=self.teleop.holds_at(now),
            teleop=self.teleop.status_at(now),
            clients=tuple(st.clients.values()),
            rejected=dict(st.rejected),
            move_refusal=self.move_refusal(),
            ihm_port=self.ihm_listener.port,
            dreams_port=self.dreams_listener.port,
            site_lines=site.lines if site is not None else 0,
            telemetry_lines=self.telemetry_lines,
            arm_mode=self.motion.mode.value,
            measure_note=self.robot.measure_note,
            live_hand=_xyz_rpy(self.teleop.live_pose),
            delayed_hand=_xyz_rpy(self.teleop.delayed_pose),
            teleop_target=_xyz_rpy(self.teleop.target_pose),
            scene=self.scene_status,
            site_age_s=self.site_age(selected, now) if selected in SITE_STATE else None,
            site_still_s=None if moved is None else max(0.0, now - moved[0]),
        )

    def move_refusal(self) -> str | None:
        """Why a move order would be refused now (None: it would run): the one rule."""
        refused = why_not(self.state, by="order", stopping=self._stopping)
        return None if refused is None else refused[1]

    def operator_stop(self, source: str) -> None:
        """The operator's stop: a latched hold; the arm decelerates and holds."""
        self.robot.halt()
        self.state.add_hold(OPERATOR_STOP, "latched", f"stop requested from {source}", source)
        self.motion.stop()

    def terminal_lost(self, why: str, source: str = "console") -> None:
        """The hosting console lost its terminal: a latched hold, the arm decelerates and
        holds (the session then stops)."""
        reason = f"console terminal lost ({why})"
        self.state.add_hold(TERMINAL_LOST, "latched", reason, source)
        self.motion.stop()
        self.bus.publish(LogNoted("error", f"{reason}: the arm holds; closing"), source)
        log.error("%s: latched hold, the arm holds; closing the session", reason)

    def clear_holds(self, source: str) -> list[str]:
        cleared = self.state.clear_latched(source)
        if cleared:
            self.robot.resume()
            self.motion.resync()  # the controller stopped where it was: continue from there
        return cleared

    # -- the scene (issue 20) ------------------------------------------------------------
    def reload_scene(self, source: str) -> SceneStatus:
        """Read the ``--config`` file again and put its ``[scene]`` in force; the outcome.

        The whole file is validated as at start (a syntax error anywhere, an unknown key, a
        shape overlapping the arm at READY), then the new scene against the arm where it is
        now: none of its shapes may overlap the arm there. Refused, the old scene stays, and
        the reason names the key. Refused too while a move order runs: its path was checked
        against the old scene (reload once it ended). Teleoperation goes on across a reload:
        the next sample is checked against the new scene, and if that puts the arm within
        the stop distance it holds there, free to back out. Only ``[scene]`` is reloaded; the
        other sections are read at start. Logged, recorded (the log is), and in :meth:`view`.
        """
        old = self.scene_status
        refused = self._scene_refusal()
        new_collision: CollisionModel | None = None
        if refused is None:
            try:
                new_collision = self._read_scene()
            except ConfigError as exc:
                refused = str(exc)
        now = self.clock.wall()
        if refused is not None or new_collision is None:
            why = refused or "no scene"
            self.scene_status = dataclasses.replace(
                old, last="refused", reason=why, at_wall=now, by=source
            )
            log.warning("scene reload from %s refused (the scene in force stays): %s", source, why)
            self.bus.publish(LogNoted("warning", f"scene reload refused: {why}"), source)
            return self.scene_status
        unchanged = new_collision.scene.to_mapping() == self.collision.scene.to_mapping()
        if unchanged:
            self.scene_status = dataclasses.replace(
                old, last="unchanged", reason="", at_wall=now, by=source
            )
            log.info("scene reload from %s: unchanged (%s)", source, old.describe())
            return self.scene_status
        self._use_collision(new_collision)
        status = _scene_status(new_collision, old.generation + 1, old.source)
        self.scene_status = dataclasses.replace(status, last="loaded", at_wall=now, by=source)
        message = f"scene reloaded: {status.describe()} (was {len(old.shapes)} shapes)"
        log.warning("%s, asked by %s", message, source)
        self.bus.publish(LogNoted("warning", message), source)
        return self.scene_status

    def _scene_refusal(self) -> str | None:
        """Why the scene cannot be reloaded now (None: it can)."""
        if not self.config.source:
            return "no configuration file to read again (the daemon started without --config)"
        if self.motion.mode is Mode.MOVE:
            return (
                "a move order is running (its path was checked against the scene in force): "
                "reload the scene once it has ended"
            )
        return None

    def _read_scene(self) -> CollisionModel:
        """The ``[scene]`` of the configuration file, validated; ConfigError naming the key."""
        path = str(self.config.source)
        fresh = load_config(path)
        scene = fresh.scene or SceneSettings()
        validate_scene(self.model, scene, path)  # the running arm (its [arm] is not reloaded)
        collision = CollisionModel(self.model, scene)
        refuse_overlap(collision, scene, self.motion.commanded.q, "where the arm is now", path)
        return collision

    def _use_collision(self, collision: CollisionModel) -> None:
        """Every check from now on uses ``collision`` (between two control cycles: one loop)."""
        self.collision = collision
        self.motion.use_collision(collision)
        self.teleop.use_collision(collision)

    # -- outputs: telemetry (SPEC §3 P2) -------------------------------------------------
    async def _telemetry_loop(self) -> None:
        period = 1.0 / self.config.daemon.telemetry_rate_hz
        async for tick in self.clock.ticks(period):  # missed ticks skipped: no burst
            self.telemetry_missed += tick.missed
            try:
                self.telemetry_tick(tick.now)
            except Exception:  # a bug here must not end telemetry for the session
                self.telemetry_errors += 1
                log.exception("telemetry tick failed")

    def telemetry_tick(self, now: float) -> None:
        measured = self.motion.measured
        commanded = self.motion.commanded
        self.bus.publish(
            JointsSampled(now, tuple(commanded.q.tolist()), tuple(measured.q.tolist())), "arm"
        )
        state = self.state
        wants_dreams = state["DREAMS_Telem"] == 1 and self.dreams.telemetry.clients
        wants_ihm = state["IHM_Telem"] == 1 and self.ihm.telemetry.clients
        line = None
        if wants_dreams or wants_ihm:
            if self._telemetry_t0 is None:
                self._telemetry_t0 = now
            line = format_telemetry(
                self.config.telemetry, now - self._telemetry_t0, measured.q
            ).encode("ascii")
        if wants_dreams:
            self.dreams.telemetry.send(line)
            self.telemetry_lines += 1
        delivered = self.ihm.telemetry.send(line) if wants_ihm else 0
        state.set_state("IHM_Telem_Stat", 1 if delivered else 0)
        if state["IGRIP"] == 1:
            self.igrip.send(measured.q)


def _scene_status(collision: CollisionModel, generation: int, source: str) -> SceneStatus:
    return SceneStatus(
        generation=generation,
        source=source,
        shapes=tuple(s.name for s in collision.scene.shapes),
        bodies=len(collision.bodies),
        table=collision.scene.to_mapping(),
    )


def _move_report(what: str, outcome: MoveOutcome, order: OrderedMove | None = None) -> MoveReported:
    """The event of a move that started (``what``: executed/slowed, with its ``order``) or
    ended (finished/preempted/stopped), with its plan."""
    return MoveReported(
        what,
        order,
        move_id=outcome.move_id,
        cartesian=outcome.cartesian,
        requested_duration_s=outcome.requested_duration_s,
        duration_s=outcome.duration_s,
        slowed=outcome.slowed,
        target_rad=tuple(float(v) for v in outcome.target_rad),
        description=outcome.describe(),
    )
