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

It never slows the control loop (the pattern of the live Foxglove view,
:mod:`rx90tui.record.live`): the control loop's state callback stores the newest
(commanded, measured) pair in one slot, the bus subscriber only sets a flag; a thread of its
own builds and writes every message (FK with its own arm model, serialisation, DDS). The
diagnostics snapshot is taken on the daemon's loop by a task of its own (at most 10 Hz) and
handed over in a slot too. Commands (:mod:`rx90tui.ros2.commands`) are taken by the thread
and handed to the daemon's loop with ``call_soon_threadsafe``; the streams are coalesced to the
newest message of each poll (at most 200 Hz), so a flood cannot fill the loop.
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
from rx90tui.ros2.dds import Participant, network_description, require_cyclonedds
from rx90tui.ros2.settings import Ros2Settings
from rx90tui.tasks import spawn

log = logging.getLogger("rx90tui.ros2")

#: the command intake polls this often (s) when commands are accepted
COMMAND_POLL_S = 0.005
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

    def __init__(self, daemon: Any, settings: Ros2Settings) -> None:
        self.daemon = daemon
        self.settings = settings
        self.clock = daemon.clock
        #: messages published, by topic; commands handed to the daemon, by topic
        self.published: dict[str, int] = {}
        self.commands: Any = None
        self._slot: tuple[Any, Any] | None = None  # newest (commanded, measured) JointState
        self._diagnostics: list[dict[str, Any]] | None = None  # newest snapshot, not yet sent
        self._changed = True
        self._samples = 0
        self._participant: Participant | None = None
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
    def start(self) -> None:
        """Open the participant, the writers (and readers), the thread; then subscribe.

        Raises :class:`Ros2StartError` when the extra is missing or DDS cannot start.
        """
        s = self.settings
        check_extra()
        from rx90tui.ros2 import messages as m

        daemon = self.daemon
        frames = ArmFrames(ArmModel(daemon.config.arm))
        self._joint_names = list(daemon.model.pinocchio_model.names)[1:7]
        try:
            self._participant = p = Participant(s)
            ns = s.namespace
            self._topics = {
                "joints": topic_name(ns, "joint_states"),
                "commanded": topic_name(ns, "rx90/commanded_joint_states"),
                "urdf": topic_name(ns, "robot_description"),
                "tf": "/tf",
                "tf_static": "/tf_static",
                "diagnostics": "/diagnostics",
            }
            t = self._topics
            self._writers = {
                "joints": p.writer(t["joints"], m.JointState),
                "commanded": p.writer(t["commanded"], m.JointState),
                "tf": p.writer(t["tf"], m.TFMessage, depth=100),
                "tf_static": p.writer(t["tf_static"], m.TFMessage, latched=True),
                "urdf": p.writer(t["urdf"], m.String, latched=True),
                "diagnostics": p.writer(t["diagnostics"], m.DiagnosticArray),
            }
            self._readers: dict[str, Any] = {}
            if s.accept_commands:
                from rx90tui.ros2.commands import (
                    JOINT_JOG,
                    MASTER_POSE,
                    TRAJECTORY,
                    TWIST,
                    Ros2Commands,
                )

                self.commands = Ros2Commands(daemon, s, self._joint_names)
                kinds = {
                    MASTER_POSE: m.PoseStamped,
                    TWIST: m.TwistStamped,
                    JOINT_JOG: m.JointJog,
                    TRAJECTORY: m.JointTrajectory,
                }
                for name, kind in kinds.items():
                    self._readers[name] = p.reader(
                        topic_name(ns, name), kind, best_effort=name != TRAJECTORY
                    )
        except Exception as exc:  # DDS reports its failures as DDSException
            self._close_participant()
            raise Ros2StartError(f"ros2: DDS could not start: {exc}") from None
        try:
            self._start_publishing(frames)
        except BaseException:
            self.stop()  # never a half-started node
            raise

    def _start_publishing(self, frames: ArmFrames) -> None:
        """The latched topics, the thread, the subscriptions, the tasks, the start line."""
        s, daemon = self.settings, self.daemon
        self._anchor = (self.clock.now(), self.clock.wall())
        self._loop = asyncio.get_running_loop()
        self._write_latched(frames)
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
        if self._participant is not None:
            self._close_participant()
            log.info("ros2 node stopped (%d messages published)", sum(self.published.values()))

    def _close_participant(self) -> None:
        participant, self._participant = self._participant, None
        self._writers = {}
        self._readers = {}
        if participant is not None:
            participant.close()

    # -- the node's thread ------------------------------------------------------------------
    def _ns(self, t: float) -> int:
        return stamp_ns(t, *self._anchor)

    def _write(self, key: str, message: Any) -> None:
        self._writers[key].write(message)
        topic = self._topics[key]
        self.published[topic] = self.published.get(topic, 0) + 1
        # hand the GIL to the daemon's thread between messages: a waiting thread otherwise
        # gets it only after the interpreter's switch interval (5 ms), and a release that
        # does not block (sleep(0)) is taken back before it wakes
        time.sleep(YIELD_S)

    def _write_latched(self, frames: ArmFrames) -> None:
        from rx90tui.ros2 import messages as m

        self._movable = {
            (j.find("parent").get("link", ""), j.find("child").get("link", ""))  # type: ignore[union-attr]
            for j in ET.fromstring(frames.urdf_text).iter("joint")
            if j.get("type") != "fixed"
            and j.find("parent") is not None
            and j.find("child") is not None
        }
        stamp = m.ros_time(self._ns(self.clock.now()))
        q = self.daemon.motion.measured.q
        static = [tf for tf in frames.transforms(q) if (tf.parent, tf.child) not in self._movable]
        self._write("tf_static", m.TFMessage([self._transform(tf, stamp) for tf in static]))
        self._write("urdf", m.String(frames.urdf_text))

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
        next_joints = next_tf = self.clock.now()
        while True:
            stopping = self._stop.is_set()
            try:
                now = self.clock.now()
                if self._readers:
                    self._take_commands()
                if now >= next_joints or stopping:
                    next_joints = max(next_joints + joint_period, now)
                    tf_due = now >= next_tf
                    if tf_due:
                        next_tf = max(next_tf + tf_period, now)
                    self._publish_joints(frames, tf_due or stopping)
                diagnostics, self._diagnostics = self._diagnostics, None
                if diagnostics is not None:
                    self._publish_diagnostics(diagnostics)
            except Exception:  # a publishing bug must not end the node, nor touch the daemon
                log.exception("ros2: publishing failed")
            if stopping:
                return
            wait = min(next_joints, next_tf) - self.clock.now()
            if self._readers:
                wait = min(wait, COMMAND_POLL_S)
            self._stop.wait(max(0.0, wait))

    def _publish_joints(self, frames: ArmFrames, with_tf: bool) -> None:
        from rx90tui.ros2 import messages as m

        slot = self._slot
        if slot is None:
            return
        commanded, measured = slot
        model = frames.model
        stamp = m.ros_time(self._ns(measured.t))
        zero = model.to_model([0.0] * 6)
        for key, joints in (("joints", measured), ("commanded", commanded)):
            position = model.to_model(joints.q)
            velocity = model.to_model(joints.v) - zero  # the signs only
            self._write(
                key,
                m.JointState(
                    m.Header(stamp, ""), self._joint_names, position.tolist(), velocity.tolist(), []
                ),
            )
        if with_tf:
            transforms = [
                self._transform(tf, stamp)
                for tf in frames.transforms(measured.q)
                if (tf.parent, tf.child) in self._movable
            ]
            self._write("tf", m.TFMessage(transforms))

    def _publish_diagnostics(self, statuses: list[dict[str, Any]]) -> None:
        from rx90tui.ros2 import messages as m

        stamp = m.ros_time(self._ns(self.clock.now()))
        self._write(
            "diagnostics",
            m.DiagnosticArray(
                m.Header(stamp, ""),
                [
                    m.DiagnosticStatus(
                        st["level"],
                        st["name"],
                        st["message"],
                        "rx90",
                        [m.KeyValue(k, v) for k, v in st["values"]],
                    )
                    for st in statuses
                ],
            ),
        )

    def _take_commands(self) -> None:
        """Every reader's new messages to the daemon's loop (streams: the newest only)."""
        from rx90tui.ros2.commands import TRAJECTORY

        loop, commands = self._loop, self.commands
        if loop is None or commands is None or commands.closed:
            return
        for topic, reader in self._readers.items():
            messages = reader.take(64)
            if not messages:
                continue
            valid = [msg for msg in messages if not _invalid(msg)]
            if topic != TRAJECTORY:
                valid = valid[-1:]
            for msg in valid:
                loop.call_soon_threadsafe(commands.handle, topic, msg)


def _invalid(sample: Any) -> bool:
    """A DDS "invalid sample" (an instance's state change, no data)."""
    from cyclonedds.internal import InvalidSample

    return isinstance(sample, InvalidSample)


def _site(settings: Ros2Settings) -> int:
    from rx90tui.core.platforms import PLATFORM_KEYS

    return PLATFORM_KEYS[settings.master_site]


__all__ = ["Ros2Node", "Ros2StartError", "diagnostics_snapshot", "topic_name"]
