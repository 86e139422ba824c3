"""The cell as a ROS 2 node over DDS: ``--ros2`` on ``rx90tui`` and ``rx90tui daemon``.

Published while ``[ros2] enabled`` (topics under ``namespace`` except the absolute ``/tf``,
``/tf_static`` and ``/diagnostics``; QoS and network in :mod:`rx90tui.ros2.dds`):

- ``joint_states`` (``sensor_msgs/JointState``, ``joint_rate_hz``): the measured joints, in rad
  in the URDF's joint convention (``q_model = joint_sign * q_V+ + joint_offset``), the URDF's
  joint names, and their velocities;
- ``rx90/commanded_joint_states``: the same for the commanded joints;
- ``/tf`` (``tf2_msgs/TFMessage``, ``tf_rate_hz``): every movable URDF joint's parent link →
  child link, by the arm model's forward kinematics of the measured joints; ``/tf_static``
  (transient-local): the fixed ones (``world`` → ``mounting_face``, ``link6`` → ``flange``,
  ``flange`` → ``tool``); frame ids carry ``frame_prefix``;
- ``robot_description`` (``std_msgs/String``, transient-local): the URDF, for RViz;
- ``/diagnostics`` (``diagnostic_msgs/DiagnosticArray``, ``diagnostics_rate_hz`` and on every
  change): the ``IHM_Param`` fields, the holds, the robot link, the master site and its rate,
  teleoperation, and the ROS 2 commands (the last refused trajectory).

Stamps are ROS time (Unix epoch): the daemon's clock, anchored to the wall clock once at start
(they never go backwards).

- ``rx90/scene`` (``visualization_msgs/MarkerArray``, transient-local, at start and when the
  collision model changes) and ``rx90/nearest_pair`` (2 Hz): :mod:`rx90tui.ros2.scene`.

It never slows the control loop: the node has no thread in the daemon's process. The
participant, the forward kinematics of ``/tf`` and every message's CDR are in the DDS process
(:mod:`rx90tui.ros2.bridge`, :mod:`rx90tui.ros2.streams`: the binding holds the GIL through
every write). On the daemon's loop, the control cycle's state callback fills a preallocated
buffer with the joints at ``joint_rate_hz`` and sends it with one non-blocking ``sendmsg``
(a full buffer drops the sample and counts it in ``dropped``: never a wait). The
diagnostics snapshot (at most 10 Hz) and the nearest pair (2 Hz) are taken by a task of its
own and sent the same way. Commands (:mod:`rx90tui.ros2.commands`) come back on the same
socket, read when it is readable (``loop.add_reader``); the DDS process coalesces each
stream to the newest message of each 5 ms poll, so a flood cannot fill the loop. The node
restarts the DDS process when it dies (reported; :data:`BRIDGE_RESTARTS` times, then the
bridge is marked down).
"""

from __future__ import annotations

import asyncio
import logging
import math
import threading
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from rx90tui.core.events import (
    HoldChanged,
    LogNoted,
    MoveReported,
    ParamChanged,
    PlatformChanged,
    SampleReceived,
    StateChanged,
    TeleopStatusChanged,
)
from rx90tui.core.platforms import SITE_STATE
from rx90tui.protocols.ihm_param import SITE_IHM, SITE_NAMES
from rx90tui.record.extras import MissingExtraError
from rx90tui.record.topics import stamp_ns
from rx90tui.ros2 import diagnostics as d
from rx90tui.ros2.bridge import SEND_TIMEOUT_S, Bridge, BridgeError
from rx90tui.ros2.dds import network_description, require_cyclonedds
from rx90tui.ros2.scene import NEAREST_RATE_HZ, nearest_marker, scene_markers
from rx90tui.ros2.settings import Ros2Settings
from rx90tui.ros2.streams import SAMPLE_FIELDS, WITH_TF, fill_sample
from rx90tui.tasks import spawn

log = logging.getLogger("rx90tui.ros2")

#: the DDS process is restarted this many times after it died, then the bridge is down
BRIDGE_RESTARTS = 3
#: the diagnostics snapshot is re-taken at most this often on a change (s)
DIAGNOSTICS_MIN_S = 0.1


class Ros2StartError(OSError):
    """The node could not start (the extra missing, DDS failing): the session does not start
    either, with this message (an OSError, as any listener's failure)."""


def check_extra() -> None:
    """:class:`Ros2StartError` naming ``pip install 'rx90tui[ros2]'`` when the binding is missing."""
    try:
        require_cyclonedds()
    except MissingExtraError as exc:
        raise Ros2StartError(f"ros2: {exc}") from None


def topic_name(namespace: str, name: str) -> str:
    """A relative topic under ``namespace`` ("" or "/ns"): ``/ns/joint_states``."""
    return f"{namespace}/{name}"


def diagnostics_snapshot(daemon: Any, commands: Any, site_rate_hz: float) -> list[dict[str, Any]]:
    """The statuses of ``/diagnostics`` (plain data, :mod:`rx90tui.ros2.diagnostics`; the
    DDS process builds the messages). On the daemon's loop: reads the state, the holds, the
    robot link, the site, teleoperation, the commands."""
    state = daemon.state
    statuses = [
        d.params_status(state.fields),
        d.holds_status((h.name, h.kind, h.reason) for h in state.holds.active),
        d.robot_link_status(int(state["RX90_Stat"]), state["RobotRX90"], daemon.robot.fault or ""),
    ]
    site = int(state["SiteM"])
    values = [("SiteM", str(site)), ("name", SITE_NAMES.get(site, str(site)))]
    if site == SITE_IHM:
        level, message = d.OK, "the IHM (move orders only)"
    else:
        entry = state.platforms[site]
        ros = commands is not None and commands.site == site
        values += [
            ("source", "ROS 2 master_pose / servo" if ros else f"TCP {entry.address}"),
            ("connected", str(entry.connected).lower()),
            ("rate_hz", f"{site_rate_hz:.1f}"),
            (SITE_STATE[site], f"{state[SITE_STATE[site]]:g}"),
        ]
        name = SITE_NAMES.get(site, str(site))
        level = d.OK if entry.connected else d.WARN
        message = f"{name}: {site_rate_hz:.0f} Hz" if entry.connected else f"{name}: not connected"
    statuses.append(d.status(level, d.MASTER_SITE, message, values))
    statuses.append(d.teleop_status(state.teleop.status, state.teleop.detail))
    if commands is None:
        statuses.append(d.status(d.OK, d.COMMANDS, "not accepted (accept_commands = false)"))
    else:
        refusal = commands.refusal
        values = [(f"received {t}", str(n)) for t, n in sorted(commands.received.items())]
        values += [(f"ignored {t}", str(n)) for t, n in sorted(commands.ignored.items())]
        if refusal is not None:
            values.append(("joint_trajectory refused", refusal[0]))
            statuses.append(
                d.status(d.ERROR, d.COMMANDS, f"joint_trajectory refused: {refusal[0]}", values)
            )
        else:
            statuses.append(d.status(d.OK, d.COMMANDS, "accepted", values))
    return statuses


class Ros2Node:
    """The ROS 2 node of one daemon (module docstring). Start and stop on the daemon's loop."""

    def __init__(self, daemon: Any, settings: Ros2Settings, operations: Any = None) -> None:
        """``operations``: the session's command facade (:class:`rx90tui.operations.Operations`;
        by default one of its own on ``daemon``), through which every ROS 2 command goes."""
        self.daemon = daemon
        if operations is None:
            from rx90tui.operations import Operations

            operations = Operations(daemon)
        self.operations = operations
        self.settings = settings
        self.clock = daemon.clock
        #: messages handed to the DDS process, by topic
        self.published: dict[str, int] = {}
        #: messages dropped because the DDS process's socket was full (it lags), by topic
        self.dropped: dict[str, int] = {}
        self.commands: Any = None
        #: CPU time of the daemon's side building and sending the streams (s), for the bench
        self.cpu_s = 0.0
        self._last: tuple[Any, Any] | None = None  # newest (commanded, measured) JointState
        self._sample = np.zeros(SAMPLE_FIELDS)  # the joint sample, filled in place
        self._next_joints = self._next_tf = -math.inf
        self._joint_period = 1.0 / settings.joint_rate_hz
        self._tf_period = 1.0 / settings.tf_rate_hz
        self._changed = True
        self._samples = 0
        self._bridge: Bridge | None = None
        self._bridge_down = False
        self._stopped = False
        self._opening_lock = threading.Lock()
        self._opened: Bridge | None = None  # one the restart opened off the loop, not yet used
        #: times the DDS process died and was restarted
        self.restarts = 0
        self._unsubscribe: list[Callable[[], None]] = []
        self._slow_task: asyncio.Task | None = None
        self._restart_task: asyncio.Task | None = None
        self._tasks: set[asyncio.Task] = set()
        self._anchor = (0.0, 0.0)
        self._loop: asyncio.AbstractEventLoop | None = None
        self._scene: tuple | None = None

    # -- the daemon's side: the control cycle's callback ------------------------------------
    def _on_cycle(self, commanded: Any, measured: Any) -> None:
        """Every control cycle: at ``joint_rate_hz``, the joints to the DDS process (a few µs)."""
        self._last = (commanded, measured)
        t = commanded.t
        if t < self._next_joints:
            return
        self._next_joints = max(self._next_joints + self._joint_period, t)
        flags = 0
        if t >= self._next_tf:
            self._next_tf = max(self._next_tf + self._tf_period, t)
            flags = WITH_TF
        self._send_joints(commanded, measured, flags)

    def _send_joints(self, commanded: Any, measured: Any, flags: int) -> None:
        bridge = self._bridge
        if bridge is None or bridge.channel is None:
            return  # restarting, or down
        started = time.thread_time()
        fill_sample(self._sample, commanded, measured)
        try:
            sent = bridge.channel.send_joints(flags, self._sample)
        except OSError:  # the DDS process is gone
            self._bridge_lost()
            return
        counts = self.published if sent else self.dropped
        for key in ("joints", "commanded", "tf") if flags & WITH_TF else ("joints", "commanded"):
            topic = self._topics[key]
            counts[topic] = counts.get(topic, 0) + 1
        self.cpu_s += time.thread_time() - started

    def _send(self, key: str, message: tuple) -> None:
        """A pickled message to the DDS process, never blocking (a full socket drops it)."""
        bridge = self._bridge
        if bridge is None or bridge.channel is None:
            return
        try:
            sent = bridge.channel.send(message)
        except OSError:
            self._bridge_lost()
            return
        counts = self.published if sent else self.dropped
        topic = self._topics[key]
        counts[topic] = counts.get(topic, 0) + 1

    def _on_event(self, event: Any) -> None:
        if type(event.payload) is SampleReceived:
            self._samples += 1
            return
        self._changed = True

    def _on_readable(self) -> None:
        """The DDS process wrote: its commands to the daemon (on the loop)."""
        bridge = self._bridge
        if bridge is None or bridge.channel is None:
            return
        try:
            messages = bridge.channel.receive()
        except (EOFError, OSError):  # the DDS process is gone
            self._bridge_lost()
            return
        commands = self.commands
        for message in messages:
            if message[0] != "cmd" or commands is None or commands.closed:
                continue
            try:
                commands.handle(message[1], message[2])
            except Exception:  # a bug here must not end the node
                log.exception("ros2: a command from %s failed", message[1])

    async def _slow_loop(self) -> None:
        """The diagnostics at ``diagnostics_rate_hz`` and on every change; the nearest pair
        and a changed scene at :data:`NEAREST_RATE_HZ`."""
        period = 1.0 / self.settings.diagnostics_rate_hz
        last_t, last_samples = self.clock.now(), self._samples
        next_t = next_scene = last_t
        rate = 0.0
        while True:
            await self.clock.sleep(DIAGNOSTICS_MIN_S)
            now = self.clock.now()
            try:
                if now >= next_scene:
                    next_scene = now + 1.0 / NEAREST_RATE_HZ
                    self._publish_scene()
                if not self._changed and now < next_t:
                    continue
                if now - last_t >= 0.5:
                    rate = (self._samples - last_samples) / (now - last_t)
                    last_t, last_samples = now, self._samples
                self._changed = False
                next_t = now + period
                statuses = diagnostics_snapshot(self.daemon, self.commands, rate)
                self._send("diagnostics", ("diag", "diagnostics", self._ns(now), statuses))
            except Exception:  # a bug here must not end the node
                log.exception("ros2: the diagnostics or the scene failed")

    # -- start / stop -----------------------------------------------------------------------
    async def start(self) -> None:
        """Start the DDS process (its participant, writers, readers); then subscribe. The wait
        for the DDS process to be ready (1–3 s) is off the loop: the control cycle goes on
        meanwhile.

        Raises :class:`Ros2StartError` when the extra is missing or DDS cannot start.
        """
        s = self.settings
        check_extra()
        daemon = self.daemon
        self._joint_names = list(daemon.model.pinocchio_model.names)[1:7]
        ns = s.namespace
        self._topics = {
            "joints": topic_name(ns, "joint_states"),
            "commanded": topic_name(ns, "rx90/commanded_joint_states"),
            "urdf": topic_name(ns, "robot_description"),
            "tf": "/tf",
            "tf_static": "/tf_static",
            "diagnostics": "/diagnostics",
            "scene": topic_name(ns, "rx90/scene"),
            "nearest": topic_name(ns, "rx90/nearest_pair"),
        }
        t = self._topics
        # (key, ROS topic, type, latched, depth): the bridge's writers
        self._writer_specs = [
            ("joints", t["joints"], "JointState", False, 10),
            ("commanded", t["commanded"], "JointState", False, 10),
            ("tf", t["tf"], "TFMessage", False, 100),
            ("tf_static", t["tf_static"], "TFMessage", True, 1),
            ("urdf", t["urdf"], "String", True, 1),
            ("diagnostics", t["diagnostics"], "DiagnosticArray", False, 10),
            ("scene", t["scene"], "MarkerArray", True, 1),
            ("nearest", t["nearest"], "MarkerArray", False, 10),
        ]
        self._reader_specs: list[tuple[str, str, str, bool]] = []
        if s.accept_commands:
            from rx90tui.ros2.commands import (
                JOINT_JOG,
                MASTER_POSE,
                TRAJECTORY,
                TWIST,
                Ros2Commands,
            )

            self.commands = Ros2Commands(daemon, s, self._joint_names, self.operations)
            kinds = {
                MASTER_POSE: "PoseStamped",
                TWIST: "TwistStamped",
                JOINT_JOG: "JointJog",
                TRAJECTORY: "JointTrajectory",
            }
            self._reader_specs = [
                (name, topic_name(ns, name), kind, name != TRAJECTORY)
                for name, kind in kinds.items()
            ]
        self._anchor = (self.clock.now(), self.clock.wall())
        self._scene = self._scene_message()
        self._stopped = False
        try:
            bridge = await asyncio.to_thread(self._open_bridge)
        except BridgeError as exc:
            raise Ros2StartError(f"ros2: {exc}") from None
        try:
            self._start_publishing(bridge)
        except BaseException:
            self.stop()  # never a half-started node
            raise

    def _open_bridge(self) -> Bridge:
        """Start a DDS process, write the scene (BridgeError when it fails). Off the loop."""
        bridge = Bridge()
        arm = {
            "arm": self.daemon.config.arm,
            "frame_prefix": self.settings.frame_prefix,
            "anchor": self._anchor,
            "stamp_ns": self._ns(self.clock.now()),
        }
        bridge.start(self.settings, self._writer_specs, self._reader_specs, arm)
        try:
            assert bridge.channel is not None and self._scene is not None
            bridge.channel.send(self._scene, SEND_TIMEOUT_S)
        except OSError as exc:
            bridge.close()
            raise BridgeError(f"the DDS process took nothing ({exc})") from None
        with self._opening_lock:
            if self._stopped:  # the node stopped meanwhile: nobody will use this one
                bridge.close()
                raise BridgeError("the node stopped")
            self._opened = bridge
        log.info("ros2: DDS process pid %s", bridge.pid)
        return bridge

    def _attach(self, bridge: Bridge) -> None:
        """Use ``bridge`` from now on: its commands read on the loop."""
        with self._opening_lock:
            self._opened = None
        assert bridge.channel is not None and self._loop is not None
        self._bridge = bridge
        self._loop.add_reader(bridge.channel.fileno(), self._on_readable)

    def _detach(self) -> Bridge | None:
        bridge, self._bridge = self._bridge, None
        if bridge is not None and bridge.channel is not None and self._loop is not None:
            self._loop.remove_reader(bridge.channel.fileno())
        return bridge

    def _start_publishing(self, bridge: Bridge) -> None:
        """The bridge attached, the subscriptions, the tasks, the start line."""
        s, daemon = self.settings, self.daemon
        self._loop = asyncio.get_running_loop()
        self._attach(bridge)
        if s.master_site:
            daemon.external_sites[_site(s)] = "ROS 2"
            # a TCP client the start may have opened for that slot closes now
            spawn(daemon.reconcile(), name="ros2 reconcile", keep=self._tasks, logger=log)
        self._unsubscribe = [
            daemon.motion.subscribe(self._on_cycle),
            daemon.bus.subscribe(
                self._on_event,
                {
                    ParamChanged,
                    StateChanged,
                    HoldChanged,
                    PlatformChanged,
                    TeleopStatusChanged,
                    SampleReceived,
                    MoveReported,
                },
            ),
        ]
        self._slow_task = spawn(
            self._slow_loop(), name="ros2 diagnostics", keep=self._tasks, logger=log
        )
        if self.commands is not None:
            self.commands.start()
        self._announce()

    def _announce(self) -> None:
        s = self.settings
        if s.accept_commands:
            site = (
                f"ROS 2 master site in slot {s.master_site} (SiteM={_site(s)})"
                if s.master_site
                else "no ROS 2 master site ([ros2] master_site)"
            )
            commands = f"commands ACCEPTED (master_pose, servo, joint_trajectory; {site})"
        else:
            commands = "commands ignored (accept_commands = false)"
        line = (
            f"ros2 node on DDS domain {s.domain_id}, {network_description(s)}: "
            f"{self._topics['joints']} at {s.joint_rate_hz:g} Hz, /tf, /tf_static, "
            f"{self._topics['urdf']}, /diagnostics; {commands}"
        )
        if s.remote:
            log.warning("%s", line)
        else:
            log.info("%s", line)
        self.daemon.bus.publish(LogNoted("warning" if s.remote else "info", line), "ros2")

    def stop_commands(self) -> None:
        """No command reaches the daemon from now on (the first step of the session's stop)."""
        if self.commands is not None:
            self.commands.stop()

    def stop(self) -> None:
        """Unsubscribe, publish the newest joints one last time, close the DDS process."""
        self.stop_commands()
        for unsubscribe in self._unsubscribe:
            unsubscribe()
        self._unsubscribe = []
        for task in (self._slow_task, self._restart_task):
            if task is not None:
                task.cancel()
        self._slow_task = self._restart_task = None
        if self.settings.master_site:
            self.daemon.external_sites.pop(_site(self.settings), None)
        with self._opening_lock:
            self._stopped = True
            opened, self._opened = self._opened, None
        if opened is not None and opened is not self._bridge:
            opened.close()  # a restart's, never attached
        if self._last is not None:
            self._send_joints(*self._last, WITH_TF)
        bridge = self._detach()
        if bridge is not None:
            bridge.close()
            log.info("ros2 node stopped (%d messages published)", sum(self.published.values()))

    # -- the DDS process's supervision ------------------------------------------------------
    def _bridge_lost(self) -> None:
        """The DDS process is gone (its socket ended): restart it, off the control cycle."""
        if self._stopped or self._restart_task is not None:
            return
        bridge = self._detach()
        self._restart_task = spawn(
            self._restart(bridge), name="ros2 restart", keep=self._tasks, logger=log
        )

    async def _restart(self, bridge: Bridge | None) -> None:
        """Report the death, restart the DDS process (after 1, 2, 4 … s), at most
        :data:`BRIDGE_RESTARTS` times; then the bridge is marked down."""
        try:
            how = "not started"
            if bridge is not None:
                how = await asyncio.to_thread(bridge.exit_text)
                await asyncio.to_thread(bridge.close)
            while True:
                self.restarts += 1
                if self.restarts > BRIDGE_RESTARTS:
                    self._bridge_down = True
                    self._report(
                        "error",
                        f"ros2 bridge DOWN: the DDS process died ({how}) and was restarted "
                        f"{BRIDGE_RESTARTS} times already; nothing is published or taken any "
                        "more (restart the daemon)",
                    )
                    return
                delay = 2.0 ** (self.restarts - 1)
                self._report(
                    "error",
                    f"ros2: the DDS process died ({how}); restarting it in {delay:g} s "
                    f"(restart {self.restarts} of {BRIDGE_RESTARTS})",
                )
                await self.clock.sleep(delay)
                self._refresh_scene()
                try:
                    new = await asyncio.to_thread(self._open_bridge)
                except BridgeError as exc:
                    if self._stopped:
                        return
                    self._report("error", f"ros2: the DDS process did not restart: {exc}")
                    how = "it did not start"
                    continue
                if self._stopped:
                    return
                self._attach(new)
                self._changed = True  # the new process publishes the diagnostics at once
                self._report("info", f"ros2: the DDS process is back (pid {new.pid})")
                return
        finally:
            self._restart_task = None

    def _refresh_scene(self) -> None:
        """The scene message as it is now (a restart publishes the newest one)."""
        if self.daemon.motion.collision is not self._scene_of:
            self._scene = self._scene_message()

    def _report(self, level: str, line: str) -> None:
        """A line on the log and on the daemon's bus (the consoles). On the loop."""
        log.log(logging.ERROR if level == "error" else logging.INFO, "%s", line)
        self.daemon.bus.publish(LogNoted(level, line), "ros2")

    # -- the scene --------------------------------------------------------------------------
    def _ns(self, t: float) -> int:
        return stamp_ns(t, *self._anchor)

    def _scene_message(self) -> tuple:
        """The ``rx90/scene`` markers of the daemon's collision model (none: no marker)."""
        self._scene_of = collision = self.daemon.motion.collision
        markers = [] if collision is None else scene_markers(collision, self.settings.frame_prefix)
        return ("markers", "scene", self._ns(self.clock.now()), markers)

    def _publish_scene(self) -> None:
        """The nearest pair's line; the scene again when it changed (a new collision model)."""
        if self.daemon.motion.collision is not self._scene_of:
            self._scene = self._scene_message()  # a restart publishes this one
            self._send("scene", self._scene)
        line = nearest_marker(self.daemon.motion.proximity, self.settings.frame_prefix)
        if line is not None:
            self._send("nearest", ("markers", "nearest", self._ns(self.clock.now()), [line]))


def _site(settings: Ros2Settings) -> int:
    from rx90tui.core.platforms import PLATFORM_KEYS

    return PLATFORM_KEYS[settings.master_site]


__all__ = ["Ros2Node", "Ros2StartError", "diagnostics_snapshot", "topic_name"]
