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

It never slows the control loop (the pattern of the live Foxglove view,
:mod:`rx90tui.record.live`): the control loop's state callback stores the newest
(commanded, measured) pair in one slot, the bus subscriber only sets a flag; a thread of its
own computes FK (its own arm model) and fills pre-built CDR templates, and hands the samples to
the DDS process (:mod:`rx90tui.ros2.bridge`: the participant runs there, since the binding
holds the GIL through every write), one socket write per control tick. The diagnostics
snapshot is taken on the daemon's loop by a task of its own (at most 10 Hz) and handed over in
a slot too. Commands (:mod:`rx90tui.ros2.commands`) come back from the DDS process, and the
thread hands them to the daemon's loop with ``call_soon_threadsafe``; the streams are
coalesced to the newest message of each 5 ms poll, so a flood cannot fill the loop. The node
restarts the DDS process when it dies (reported; :data:`BRIDGE_RESTARTS` times, then the
bridge is marked down).
"""

from __future__ import annotations

import asyncio
import logging
import threading
import time
import xml.etree.ElementTree as ET
from collections.abc import Callable
from typing import Any

from rx90tui.arm.model import ArmModel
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
from rx90tui.record.topics import ArmFrames, stamp_ns
from rx90tui.ros2 import diagnostics as d
from rx90tui.ros2.bridge import Bridge, BridgeError
from rx90tui.ros2.dds import network_description, require_cyclonedds
from rx90tui.ros2.scene import NEAREST_RATE_HZ, nearest_marker, scene_markers
from rx90tui.ros2.settings import Ros2Settings
from rx90tui.tasks import spawn

log = logging.getLogger("rx90tui.ros2")

#: the DDS process is restarted this many times after it died, then the bridge is down
BRIDGE_RESTARTS = 3
#: this thread blocks this long after each message, so the daemon's thread gets the GIL (s)
YIELD_S = 0.0002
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
    node's thread builds the messages). On the daemon's loop: reads the state, the holds, the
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
        #: messages published, by topic; commands handed to the daemon, by topic
        self.published: dict[str, int] = {}
        self.commands: Any = None
        #: CPU time of the node's thread building and writing the streams (s), for the bench
        self.cpu_s = 0.0
        self._slot: tuple[Any, Any] | None = None  # newest (commanded, measured) JointState
        self._diagnostics: list[dict[str, Any]] | None = None  # newest snapshot, not yet sent
        self._changed = True
        self._samples = 0
        self._bridge: Bridge | None = None
        self._bridge_down = False
        #: times the DDS process died and was restarted
        self.restarts = 0
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self._unsubscribe: list[Callable[[], None]] = []
        self._diag_task: asyncio.Task | None = None
        self._tasks: set[asyncio.Task] = set()
        self._anchor = (0.0, 0.0)
        self._loop: asyncio.AbstractEventLoop | None = None

    # -- the daemon's side: O(1) ------------------------------------------------------------
    def _on_cycle(self, commanded: Any, measured: Any) -> None:
        self._slot = (commanded, measured)

    def _on_event(self, event: Any) -> None:
        if type(event.payload) is SampleReceived:
            self._samples += 1
            return
        self._changed = True

    async def _diagnostics_loop(self) -> None:
        """Take the diagnostics snapshot at ``diagnostics_rate_hz`` and on every change."""
        period = 1.0 / self.settings.diagnostics_rate_hz
        last_t, last_samples = self.clock.now(), self._samples
        next_t = last_t
        rate = 0.0
        while True:
            await self.clock.sleep(DIAGNOSTICS_MIN_S)
            now = self.clock.now()
            if not self._changed and now < next_t:
                continue
            if now - last_t >= 0.5:
                rate = (self._samples - last_samples) / (now - last_t)
                last_t, last_samples = now, self._samples
            self._changed = False
            next_t = now + period
            try:
                self._diagnostics = diagnostics_snapshot(self.daemon, self.commands, rate)
            except Exception:  # a bug here must not end the node
                log.exception("ros2: the diagnostics snapshot failed")

    # -- start / stop -----------------------------------------------------------------------
    async def start(self) -> None:
        """Start the DDS process (its participant, writers, readers), the thread; then
        subscribe. The wait for the DDS process to be ready (1–3 s) is off the loop: the
        control cycle goes on meanwhile.

        Raises :class:`Ros2StartError` when the extra is missing or DDS cannot start.
        """
        s = self.settings
        check_extra()
        daemon = self.daemon
        frames = ArmFrames(ArmModel(daemon.config.arm))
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
        self._latched = self._latched_samples(frames)
        self._bridge = Bridge()
        try:
            await asyncio.to_thread(self._open_bridge)
        except BridgeError as exc:
            raise Ros2StartError(f"ros2: {exc}") from None
        try:
            self._start_publishing(frames)
        except BaseException:
            self.stop()  # never a half-started node
            raise

    def _open_bridge(self) -> None:
        """Start the DDS process and write the latched topics (BridgeError when it fails)."""
        self._bridge.start(self.settings, self._writer_specs, self._reader_specs)
        for message in self._latched:
            self._send(message[1], message)
        log.info("ros2: DDS process pid %s", self._bridge.pid)

    def _start_publishing(self, frames: ArmFrames) -> None:
        """The latched topics, the thread, the subscriptions, the tasks, the start line."""
        s, daemon = self.settings, self.daemon
        self._loop = asyncio.get_running_loop()
        if s.master_site:
            daemon.external_sites[_site(s)] = "ROS 2"
            # a TCP client the start may have opened for that slot closes now
            spawn(daemon.reconcile(), name="ros2 reconcile", keep=self._tasks, logger=log)
        self._stop.clear()
        self._thread = threading.Thread(
            target=self._run, args=(frames,), name="rx90tui-ros2", daemon=True
        )
        self._thread.start()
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
        self._diag_task = spawn(
            self._diagnostics_loop(), name="ros2 diagnostics", keep=self._tasks, logger=log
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
        """Unsubscribe, end the thread (after one last publish), close the participant."""
        self.stop_commands()
        for unsubscribe in self._unsubscribe:
            unsubscribe()
        self._unsubscribe = []
        if self._diag_task is not None:
            self._diag_task.cancel()
            self._diag_task = None
        if self.settings.master_site:
            self.daemon.external_sites.pop(_site(self.settings), None)
        self._stop.set()
        if self._thread is not None:
            self._thread.join(5.0)
            if self._thread.is_alive():
                log.error("the ros2 publisher did not end within 5 s")
            self._thread = None
        if self._bridge is not None:
            self._bridge.close()
            self._bridge = None
            log.info("ros2 node stopped (%d messages published)", sum(self.published.values()))

    # -- the node's thread ------------------------------------------------------------------
    def _ns(self, t: float) -> int:
        return stamp_ns(t, *self._anchor)

    def _write_cdr(self, key: str, sample: bytes) -> None:
        self._send(key, ("w", key, sample))

    def _send(self, key: str, message: tuple) -> None:
        self._send_many([(key, message)])

    def _send_many(self, messages: list[tuple[str, tuple]]) -> None:
        """Messages to the DDS process in one write (one system call per control tick)."""
        assert self._bridge is not None
        only = [message for _key, message in messages]
        self._bridge.send(only[0] if len(only) == 1 else ("many", only))  # the GIL is released
        for key, _message in messages:
            topic = self._topics[key]
            self.published[topic] = self.published.get(topic, 0) + 1
        # hand the GIL to the daemon's thread between messages: a waiting thread otherwise
        # gets it only after the interpreter's switch interval (5 ms), and a release that
        # does not block (sleep(0)) is taken back before it wakes
        time.sleep(YIELD_S)

    def _latched_samples(self, frames: ArmFrames) -> list[tuple]:
        """The latched topics' messages to the DDS process (samples built once, in CDR; the
        scene's markers), and the encoders of the streams."""
        from rx90tui.ros2 import messages as m

        self._movable = {
            (j.find("parent").get("link", ""), j.find("child").get("link", ""))  # type: ignore[union-attr]
            for j in ET.fromstring(frames.urdf_text).iter("joint")
            if j.get("type") != "fixed"
            and j.find("parent") is not None
            and j.find("child") is not None
        }
        prefix = self.settings.frame_prefix
        # /tf's transforms, in the order of frames.edges: built once, FK per message only
        pm = frames.model.pinocchio_model
        movable = [edge for edge in frames.edges if edge in self._movable]
        self._tf_edges = [(pm.getFrameId(p), pm.getFrameId(c)) for p, c in movable]
        self._tf_encoder = m.TFMessageEncoder([(prefix + p, prefix + c) for p, c in movable])
        self._joint_encoder = m.JointStateEncoder(self._joint_names)
        stamp = m.ros_time(self._ns(self.clock.now()))
        q = self.daemon.motion.measured.q
        static = [tf for tf in frames.transforms(q) if (tf.parent, tf.child) not in self._movable]
        return [
            ("w", "tf_static", m.cdr(m.TFMessage([self._transform(tf, stamp) for tf in static]))),
            ("w", "urdf", m.cdr(m.String(frames.urdf_text))),
            self._scene_message(),
        ]

    def _scene_message(self) -> tuple:
        """The ``rx90/scene`` markers of the daemon's collision model (none: no marker)."""
        self._scene_of = collision = self.daemon.motion.collision
        markers = [] if collision is None else scene_markers(collision, self.settings.frame_prefix)
        return ("markers", "scene", self._ns(self.clock.now()), markers)

    def _publish_scene(self) -> None:
        """The nearest pair's line; the scene again when it changed (a new collision model)."""
        if self.daemon.motion.collision is not self._scene_of:
            message = self._scene_message()
            self._latched = [*self._latched[:-1], message]  # a restart publishes this one
            self._send("scene", message)
        line = nearest_marker(self.daemon.motion.proximity, self.settings.frame_prefix)
        if line is not None:
            self._send("nearest", ("markers", "nearest", self._ns(self.clock.now()), [line]))

    def _transform(self, tf: Any, stamp: Any) -> Any:
        from rx90tui.ros2 import messages as m

        prefix = self.settings.frame_prefix
        return m.TransformStamped(
            m.Header(stamp, prefix + tf.parent),
            prefix + tf.child,
            m.Transform(m.Vector3(*tf.xyz), m.Quaternion(*tf.quat_xyzw)),
        )

    def _run(self, frames: ArmFrames) -> None:
        s = self.settings
        joint_period, tf_period = 1.0 / s.joint_rate_hz, 1.0 / s.tf_rate_hz
        next_joints = next_tf = next_scene = self.clock.now()
        while True:
            stopping = self._stop.is_set()
            if self._bridge_down:
                if stopping:
                    return
                self._stop.wait(0.1)
                continue
            try:
                now = self.clock.now()
                if now >= next_joints or stopping:
                    next_joints = max(next_joints + joint_period, now)
                    tf_due = now >= next_tf
                    if tf_due:
                        next_tf = max(next_tf + tf_period, now)
                    self._publish_joints(frames, tf_due or stopping)
                if now >= next_scene:
                    next_scene = now + 1.0 / NEAREST_RATE_HZ
                    self._publish_scene()
                diagnostics, self._diagnostics = self._diagnostics, None
                if diagnostics is not None:
                    self._send(
                        "diagnostics",
                        ("diag", "diagnostics", self._ns(self.clock.now()), diagnostics),
                    )
                if stopping:
                    return
                wait = min(next_joints, next_tf, next_scene) - self.clock.now()
                self._take_commands(max(0.0, wait))
            except (EOFError, OSError):  # the DDS process is gone
                if stopping:
                    return
                self._bridge_died()
            except Exception:  # a publishing bug must not end the node, nor touch the daemon
                log.exception("ros2: publishing failed")
                if stopping:
                    return

    def _bridge_died(self) -> None:
        """The DDS process died: reported, restarted (after 1, 2, 4 … s), at most
        :data:`BRIDGE_RESTARTS` times; then the bridge is marked down."""
        assert self._bridge is not None
        how = self._bridge.exit_text()
        self._bridge.close()
        self.restarts += 1
        if self.restarts > BRIDGE_RESTARTS:
            self._bridge_down = True
            self._report(
                "error",
                f"ros2 bridge DOWN: the DDS process died ({how}) and was restarted "
                f"{BRIDGE_RESTARTS} times already; nothing is published or taken any more "
                "(restart the daemon)",
            )
            return
        delay = 2.0 ** (self.restarts - 1)
        self._report(
            "error",
            f"ros2: the DDS process died ({how}); restarting it in {delay:g} s "
            f"(restart {self.restarts} of {BRIDGE_RESTARTS})",
        )
        if self._stop.wait(delay):  # the node stops meanwhile: nothing to restart
            self._bridge_down = True
            return
        try:
            self._open_bridge()
        except BridgeError as exc:
            self._report("error", f"ros2: the DDS process did not restart: {exc}")
            self._bridge_died()
            return
        self._report("info", f"ros2: the DDS process is back (pid {self._bridge.pid})")

    def _report(self, level: str, line: str) -> None:
        """A line on the log and, from the daemon's loop, on its bus (the consoles)."""
        log.log(logging.ERROR if level == "error" else logging.INFO, "%s", line)
        loop = self._loop
        if loop is not None and not loop.is_closed():
            loop.call_soon_threadsafe(self.daemon.bus.publish, LogNoted(level, line), "ros2")

    def _publish_joints(self, frames: ArmFrames, with_tf: bool) -> None:
        """``joint_states``, ``rx90/commanded_joint_states`` and (``with_tf``) ``/tf`` of the
        newest control cycle, by the pre-built encoders: a few µs each, FK ~0.1 ms."""
        slot = self._slot
        if slot is None:
            return
        started = time.thread_time()
        commanded, measured = slot
        model = frames.model
        ns = self._ns(measured.t)
        zero = model.to_model([0.0] * 6)
        messages = []
        for key, joints in (("joints", measured), ("commanded", commanded)):
            position = model.to_model(joints.q)
            velocity = model.to_model(joints.v) - zero  # the signs only
            sample = self._joint_encoder.encode(ns, position.tolist(), velocity.tolist())
            messages.append((key, ("w", key, sample)))
        if with_tf:
            sample = self._tf_encoder.encode(ns, self._tf_poses(frames, measured.q))
            messages.append(("tf", ("w", "tf", sample)))
        self._send_many(messages)
        self.cpu_s += time.thread_time() - started

    def _tf_poses(self, frames: ArmFrames, q: Any) -> list[tuple[float, ...]]:
        """(x, y, z, qx, qy, qz, qw) of each movable joint's parent → child link."""
        import pinocchio as pin

        model = frames.model
        pm, data = model.pinocchio_model, model.pinocchio_data
        pin.forwardKinematics(pm, data, model.to_model(q))
        pin.updateFramePlacements(pm, data)
        placements = data.oMf
        poses = []
        for parent, child in self._tf_edges:
            rel = placements[parent].actInv(placements[child])
            quat = pin.Quaternion(rel.rotation).coeffs()  # x, y, z, w
            poses.append((*rel.translation.tolist(), *quat.tolist()))
        return poses

    def _take_commands(self, wait_s: float) -> None:
        """Wait up to ``wait_s`` for the DDS process; hand its commands to the daemon's loop."""
        conn = None if self._bridge is None else self._bridge.conn
        if conn is None:
            raise BrokenPipeError("the DDS process is not running")
        if not conn.poll(wait_s):  # the GIL is released while it waits
            return
        while True:
            message = conn.recv()
            loop, commands = self._loop, self.commands
            ready = loop is not None and commands is not None and not commands.closed
            if message[0] == "cmd" and ready:
                loop.call_soon_threadsafe(commands.handle, message[1], message[2])  # type: ignore[union-attr]
            if not conn.poll(0):
                return


def _site(settings: Ros2Settings) -> int:
    from rx90tui.core.platforms import PLATFORM_KEYS

    return PLATFORM_KEYS[settings.master_site]


__all__ = ["Ros2Node", "Ros2StartError", "diagnostics_snapshot", "topic_name"]
