"""ROS 2 commands into the cell's one safety pipeline (only with ``[ros2] accept_commands``).

Everything here runs on the daemon's event loop: the node reads each message from the DDS
process's socket when it is readable (:mod:`rx90tui.ros2.node`). Topics are relative, under
``[ros2] namespace``:

- ``master_pose`` (``geometry_msgs/PoseStamped``): a master site. **Selection**: ``[ros2]
  master_site`` names the platform slot ("opto", "fob" or "souris") whose samples come from ROS
  2 instead of its TCP site; the legacy IHM selects it as ever, with ``SiteM`` = that slot's
  number (0, 1 or 2), so ``SiteM`` 0..3 keep their meaning (3: the IHM, move orders). Each
  message becomes that slot's P1 sample (position m, orientation as roll/pitch/yaw, in the
  tracker frame of the slot's ``[teleop.calibration]``) and goes through teleoperation exactly
  as a P1 line: engagement without a jump, ``Susp``, ``CoefDem``, ``Retard``, the watchdog,
  the workspace, the margins, the singularities.
- ``servo/delta_twist_cmds`` (``geometry_msgs/TwistStamped``) and ``servo/delta_joint_cmds``
  (``control_msgs/JointJog``, velocities): MoveIt Servo's inputs, while the ROS 2 slot is
  selected. Every ``1 / servo_rate_hz`` the newest command is integrated into a stream of
  poses — from the tool's pose when the stream starts — fed to the same pipeline as samples of
  the slot (``CoefDem`` scales them as a tracker's motion). A twist is in the base frame
  (``header.frame_id`` "", ``world`` or ``base_link``, with ``frame_prefix``) or the tool frame
  (``tool``, ``flange``). A command older than ``incoming_command_timeout_s`` (0.1 s, MoveIt
  Servo's parameter) stops the stream: the arm comes to rest at its last target and holds.
- ``joint_trajectory`` (``trajectory_msgs/JointTrajectory``): while ``SiteM`` = 3, each point
  (the URDF's joint names, any order; positions in the URDF's convention) is a joint move order
  of ``time_from_start`` minus the previous point's, run one after the other through the same
  path and checks as a ``10000`` line (VMAX, ranges, holds); the arm stops at each point. A
  refusal stops the trajectory, is logged with its reason and shows on ``/diagnostics``; a new
  trajectory replaces a running one.

Every command goes through the one command facade, :class:`rx90tui.operations.Operations`, as
the consoles' and the control socket's do (samples, the site's connection, move orders, bad
messages; a trajectory is checked by the one rule of :mod:`rx90tui.core.permission` first),
and is logged and recorded with its source ``ros2:<topic>``; a command that is not
for the selected source is ignored and counted (one line per episode); a bad one (not finite,
unknown joint, not a quaternion) is rejected like a bad line: counted, logged, shown.
"""

from __future__ import annotations

import asyncio
import logging
import math
from collections import Counter
from dataclasses import dataclass
from typing import Any

import numpy as np
import pinocchio as pin

from rx90tui.arm.model import Pose
from rx90tui.arm.rotations import matrix_to_rpy
from rx90tui.core.events import LogNoted, MoveReported
from rx90tui.core.platforms import PLATFORM_KEYS
from rx90tui.protocols.ihm_param import SITE_NAMES
from rx90tui.protocols.p1_site import PoseSample
from rx90tui.protocols.p3_ihm import MOVE_JOINTS, BadLine, MoveOrder
from rx90tui.ros2.settings import Ros2Settings
from rx90tui.tasks import spawn
from rx90tui.teleop.mapping import calibration_pose

log = logging.getLogger("rx90tui.ros2")

MASTER_POSE = "master_pose"
TWIST = "servo/delta_twist_cmds"
JOINT_JOG = "servo/delta_joint_cmds"
TRAJECTORY = "joint_trajectory"
COMMAND_TOPICS = (MASTER_POSE, TWIST, JOINT_JOG, TRAJECTORY)
#: A ROS 2 site with no message for this long shows as disconnected (s).
SITE_SILENT_S = 1.0


def source_of(topic: str) -> str:
    """The event source of a command topic: ``ros2:master_pose``."""
    return f"ros2:{topic}"


def quaternion_matrix(x: float, y: float, z: float, w: float) -> np.ndarray:
    """The rotation of a unit quaternion; ValueError when its norm is not 1 (± 1 %)."""
    norm = math.sqrt(x * x + y * y + z * z + w * w)
    if not 0.99 <= norm <= 1.01:
        raise ValueError(f"orientation is not a unit quaternion (norm {norm:.3g})")
    q = pin.Quaternion(w / norm, x / norm, y / norm, z / norm)
    return np.asarray(q.toRotationMatrix())


def _finite(*values: float) -> bool:
    return all(isinstance(v, int | float) and math.isfinite(v) for v in values)


def _orthonormal(rotation: np.ndarray) -> np.ndarray:
    u, _s, vt = np.linalg.svd(rotation)
    return u @ vt


@dataclass(frozen=True)
class ServoCommand:
    """The newest servo command: ``topic``, arrival (daemon clock, s), and either a twist
    (``frame`` "base"/"tool", ``linear`` m/s, ``angular`` rad/s, 3 each) or joint
    velocities (``joint_velocity``, rad/s, the configured convention, 6)."""

    topic: str
    arrival: float
    frame: str = "base"
    linear: tuple[float, ...] = (0.0, 0.0, 0.0)
    angular: tuple[float, ...] = (0.0, 0.0, 0.0)
    joint_velocity: tuple[float, ...] | None = None


class Ros2Commands:
    """The command topics' handlers, on the daemon's loop (module docstring).

    ``daemon``: the :class:`~rx90tui.daemon.Daemon` (read: its state, model, clock, motion);
    ``operations``: its command facade, through which every command goes; ``joint_names``:
    the URDF's six joint names, in order.
    """

    def __init__(
        self, daemon: Any, settings: Ros2Settings, joint_names: list[str], operations: Any
    ) -> None:
        self.daemon = daemon
        self.operations = operations
        self.state = daemon.state
        self.bus = daemon.bus
        self.clock = daemon.clock
        self.model = daemon.model
        self.settings = settings
        self.joint_names = list(joint_names)
        self.site: int | None = (
            PLATFORM_KEYS[settings.master_site] if settings.master_site else None
        )
        self._tracker_in_world: Pose | None = None
        if self.site is not None:
            self._tracker_in_world = calibration_pose(
                daemon.config.teleop.calibration[settings.master_site]
            )
        prefix = settings.frame_prefix
        self._base_frames = {"", "world", "base_link", f"{prefix}world", f"{prefix}base_link"}
        self._tool_frames = {"tool", "flange", f"{prefix}tool", f"{prefix}flange"}
        #: commands received, ignored (not the selected source), by topic
        self.received: Counter[str] = Counter()
        self.ignored: Counter[str] = Counter()
        self._ignoring: set[str] = set()
        #: the last refused trajectory: (reason, daemon clock s), for /diagnostics
        self.refusal: tuple[str, float] | None = None
        self._servo: ServoCommand | None = None
        self._servo_topic: str | None = None  # the stream running (None: at rest)
        self._servo_hand: Pose | None = None  # the integrated hand pose, World
        self._servo_q: np.ndarray | None = None  # the integrated joints of a JointJog stream
        self._connected = False
        self._last_sample: float | None = None
        self._trajectory: asyncio.Task | None = None
        self._servo_task: asyncio.Task | None = None
        self._tasks: set[asyncio.Task] = set()
        self._move_rejection: str | None = None
        self._move_ends: dict[int, str] = {}
        self._unsubscribe = self.bus.subscribe(self._on_move, {MoveReported})
        self.closed = False

    # -- life cycle ---------------------------------------------------------------------------
    def start(self) -> None:
        """The servo integrator's task (on the running loop)."""
        self._servo_task = spawn(self._run_servo(), name="ros2 servo", keep=self._tasks, logger=log)

    def stop(self) -> None:
        """No command from now on; the running trajectory and servo stream end."""
        self.closed = True
        self._unsubscribe()
        for task in (self._servo_task, self._trajectory):
            if task is not None:
                task.cancel()
        self._servo = None

    def handle(self, topic: str, message: Any) -> None:
        """One message of ``topic`` (the node calls this on the daemon's loop)."""
        if self.closed:
            return
        self.received[topic] += 1
        try:
            handler = {
                MASTER_POSE: self.on_master_pose,
                TWIST: self.on_twist,
                JOINT_JOG: self.on_joint_jog,
                TRAJECTORY: self.on_trajectory,
            }[topic]
            handler(message)
        except Exception:  # a bug here must not reach the node's reader nor the loop
            log.exception("ros2: handling a %s message failed", topic)
            if topic != TRAJECTORY:
                self.operations.teleop_fail_safe(f"ros2 {topic} failed", source_of(topic))

    # -- selection ----------------------------------------------------------------------------
    def _selected(self, topic: str) -> bool:
        """Whether the ROS 2 slot is the selected site; else the command is ignored."""
        if self.site is None:
            return self._ignore(topic, "no [ros2] master_site is configured")
        if self.state["SiteM"] != self.site:
            site = int(self.state["SiteM"])
            return self._ignore(
                topic,
                f"SiteM is {site} ({SITE_NAMES.get(site, site)}); the ROS 2 site is "
                f"SiteM={self.site} ({self.settings.master_site})",
            )
        self._ignoring.discard(topic)
        return True

    def _ignore(self, topic: str, why: str) -> bool:
        self.ignored[topic] += 1
        if topic not in self._ignoring:  # one line per episode
            self._ignoring.add(topic)
            message = f"{topic} ignored: {why}"
            log.warning("ros2: %s", message)
            self.bus.publish(LogNoted("warning", message), source_of(topic))
        return False

    def _reject(self, topic: str, reason: str, raw: str) -> None:
        log.warning("ros2: %s rejected: %s", topic, reason)
        self.operations.reject_input("ros2", source_of(topic), reason, raw)

    # -- the master site ----------------------------------------------------------------------
    def on_master_pose(self, message: Any) -> None:
        if not self._selected(MASTER_POSE):
            return
        p, o = message.pose.position, message.pose.orientation
        raw = (
            f"PoseStamped {message.header.frame_id!r} {p.x:.6g} {p.y:.6g} {p.z:.6g} "
            f"{o.x:.6g} {o.y:.6g} {o.z:.6g} {o.w:.6g}"
        )
        if not _finite(p.x, p.y, p.z, o.x, o.y, o.z, o.w):
            self._reject(MASTER_POSE, "the pose holds a number that is not finite", raw)
            return
        try:
            rotation = quaternion_matrix(o.x, o.y, o.z, o.w)
        except ValueError as exc:
            self._reject(MASTER_POSE, str(exc), raw)
            return
        stamp = message.header.stamp
        site_time = int(stamp.sec) + int(stamp.nanosec) * 1e-9
        if self._servo_topic is not None:
            self._end_servo("a master_pose stream took over")
        self._feed(PoseSample(site_time, p.x, p.y, p.z, *matrix_to_rpy(rotation)), MASTER_POSE, raw)

    def _feed(self, sample: PoseSample, topic: str, raw: str) -> None:
        """``sample`` as the ROS 2 slot's P1 sample: recorded, then teleoperation."""
        assert self.site is not None
        site = self.site
        now = self.clock.now()
        ops = self.operations
        if not self._connected:
            self._connected = True
            ops.site_connected(site, True, f"ROS 2 ({topic})", source_of(topic))
        self._last_sample = now
        ops.site_sample(site, sample, raw, source_of(topic))  # as a P1 line is

    # -- MoveIt Servo -------------------------------------------------------------------------
    def on_twist(self, message: Any) -> None:
        if not self._selected(TWIST):
            return
        lin, ang = message.twist.linear, message.twist.angular
        frame_id = message.header.frame_id
        raw = (
            f"TwistStamped {frame_id!r} {lin.x:.6g} {lin.y:.6g} {lin.z:.6g} "
            f"{ang.x:.6g} {ang.y:.6g} {ang.z:.6g}"
        )
        if not _finite(lin.x, lin.y, lin.z, ang.x, ang.y, ang.z):
            self._reject(TWIST, "the twist holds a number that is not finite", raw)
            return
        if frame_id in self._base_frames:
            frame = "base"
        elif frame_id in self._tool_frames:
            frame = "tool"
        else:
            known = ", ".join(repr(f) for f in sorted(self._base_frames | self._tool_frames))
            self._reject(TWIST, f"unknown frame_id {frame_id!r} (known: {known})", raw)
            return
        self._servo = ServoCommand(
            TWIST,
            self.clock.now(),
            frame,
            (float(lin.x), float(lin.y), float(lin.z)),
            (float(ang.x), float(ang.y), float(ang.z)),
        )

    def on_joint_jog(self, message: Any) -> None:
        if not self._selected(JOINT_JOG):
            return
        names, velocities = list(message.joint_names), list(message.velocities)
        raw = (
            f"JointJog {names} velocities {velocities} displacements {list(message.displacements)}"
        )
        if message.displacements and not velocities:
            self._reject(JOINT_JOG, "displacements are not supported: send velocities", raw)
            return
        if len(names) != len(velocities):
            self._reject(
                JOINT_JOG, f"{len(names)} joint names but {len(velocities)} velocities", raw
            )
            return
        unknown = [n for n in names if n not in self.joint_names]
        if unknown:
            self._reject(
                JOINT_JOG, f"unknown joints {unknown} (known: {', '.join(self.joint_names)})", raw
            )
            return
        if not _finite(*velocities):
            self._reject(JOINT_JOG, "a velocity is not finite", raw)
            return
        v_urdf = np.zeros(6)
        for name, v in zip(names, velocities, strict=True):
            v_urdf[self.joint_names.index(name)] = float(v)
        # velocities convert by the joint signs only (the offsets cancel)
        v_user = self.model.from_model(v_urdf) - self.model.from_model(np.zeros(6))
        self._servo = ServoCommand(JOINT_JOG, self.clock.now(), joint_velocity=tuple(v_user))

    async def _run_servo(self) -> None:
        period = 1.0 / self.settings.servo_rate_hz
        next_t = self.clock.now()
        while True:
            next_t += period
            await self.clock.sleep_until(next_t)
            now = self.clock.now()
            if now - next_t > 10 * period:
                next_t = now
            try:
                self.servo_tick(now, period)
            except Exception:  # hold the arm, keep the integrator alive
                topic, self._servo_topic = self._servo_topic, None
                self.operations.teleop_fail_safe(
                    "the ROS 2 servo integrator failed", source_of(topic or TWIST)
                )

    def servo_tick(self, now: float, dt: float) -> None:
        """One servo period: integrate the newest fresh command into the next sample."""
        if (
            self._connected
            and self._last_sample is not None
            and now - self._last_sample > SITE_SILENT_S
        ):
            self._connected = False
            if self.site is not None:
                self.operations.site_connected(
                    self.site, False, "ROS 2: no message for 1 s", source_of(MASTER_POSE)
                )
        command = self._servo
        if command is None:
            return
        age = now - command.arrival
        if age > self.settings.incoming_command_timeout_s or self.state["SiteM"] != self.site:
            self._servo = None
            self._end_servo(
                f"no command for {age * 1e3:.0f} ms (incoming_command_timeout_s "
                f"{self.settings.incoming_command_timeout_s * 1e3:.0f} ms): the arm holds"
            )
            return
        motion = self.daemon.motion
        if self._servo_topic != command.topic:
            q = motion.commanded.q.copy()
            self._servo_q = q
            self._servo_hand = self.model.fk(q)
            self._servo_topic = command.topic
            message = f"servo stream started ({command.topic})"
            log.info("ros2: %s", message)
            self.bus.publish(LogNoted("info", message), source_of(command.topic))
        assert self._servo_hand is not None and self._servo_q is not None
        if command.joint_velocity is not None:
            limits = motion.limits
            margin = math.radians(self.daemon.config.teleop.joint_margin_deg)
            q = self._servo_q + np.asarray(command.joint_velocity) * dt
            self._servo_q = np.clip(q, limits.q_min + margin, limits.q_max - margin)
            hand = self.model.fk(self._servo_q)
        else:
            linear, angular = np.asarray(command.linear), np.asarray(command.angular)
            if command.frame == "tool":
                tool_rotation = self.model.fk(motion.commanded.q).rotation
                linear, angular = tool_rotation @ linear, tool_rotation @ angular
            current = self._servo_hand
            rotation = _orthonormal(np.asarray(pin.exp3(angular * dt)) @ current.rotation)
            hand = Pose(current.position_m + linear * dt, rotation)
        self._servo_hand = hand
        assert self._tracker_in_world is not None
        tracker = self._tracker_in_world
        local = Pose(
            tracker.rotation.T @ (hand.position_m - tracker.position_m),
            tracker.rotation.T @ hand.rotation,
        )
        x, y, z, phi, theta, psi = local.to_xyz_rpy()
        raw = (
            f"servo {command.topic} sample {x:.6f} {y:.6f} {z:.6f} {phi:.6f} {theta:.6f} {psi:.6f}"
        )
        self._feed(PoseSample(now, x, y, z, phi, theta, psi), command.topic, raw)

    def _end_servo(self, why: str) -> None:
        topic, self._servo_topic = self._servo_topic, None
        self._servo_hand = None
        self._servo_q = None
        if topic is not None:
            message = f"servo stream stopped: {why}"
            log.info("ros2: %s", message)
            self.bus.publish(LogNoted("info", message), source_of(topic))

    # -- move orders --------------------------------------------------------------------------
    def on_trajectory(self, message: Any) -> None:
        source = source_of(TRAJECTORY)
        points = list(message.points)
        self.bus.publish(
            LogNoted("info", f"joint_trajectory received: {len(points)} points"), source
        )
        try:
            orders = self._orders(list(message.joint_names), points)
        except ValueError as exc:
            self._refuse(str(exc))
            return
        refusal = self.operations.move_refusal()  # the one rule, before any point runs
        if refusal:
            self._refuse(refusal)
            return
        if self._trajectory is not None and not self._trajectory.done():
            self._trajectory.cancel()  # a new trajectory replaces the running one
        self.refusal = None
        self._trajectory = spawn(
            self._run_trajectory(orders), name="ros2 joint_trajectory", keep=self._tasks, logger=log
        )

    def _orders(self, names: list[str], points: list[Any]) -> list[MoveOrder]:
        """The move orders of a trajectory's points; ValueError naming what is wrong."""
        if sorted(names) != sorted(self.joint_names):
            raise ValueError(
                f"joint_names must be the arm's six joints ({', '.join(self.joint_names)}), "
                f"got {names}"
            )
        if not points:
            raise ValueError("the trajectory has no points")
        order_of = [names.index(n) for n in self.joint_names]
        orders, previous = [], 0.0
        for i, point in enumerate(points, 1):
            positions = list(point.positions)
            if len(positions) != 6:
                raise ValueError(f"point {i}: {len(positions)} positions, expected 6")
            at = int(point.time_from_start.sec) + int(point.time_from_start.nanosec) * 1e-9
            if at <= previous:
                raise ValueError(
                    f"point {i}: time_from_start {at:g} s must be after the previous point's "
                    f"({previous:g} s)"
                )
            q_urdf = np.array([positions[j] for j in order_of], dtype=float)
            try:
                order = MoveOrder(
                    MOVE_JOINTS, tuple(self.model.from_model(q_urdf).tolist()), at - previous
                )
            except BadLine as exc:
                raise ValueError(f"point {i}: {exc.reason}") from None
            orders.append(order)
            previous = at
        return orders

    async def _run_trajectory(self, orders: list[MoveOrder]) -> None:
        motion = self.daemon.motion
        source = source_of(TRAJECTORY)
        for i, order in enumerate(orders, 1):
            self._move_rejection = None
            before = motion.current_move
            self.operations.move(order, source)
            move = motion.current_move
            if self._move_rejection is not None or move is None or move is before:
                # the daemon reported the order's refusal already (a "move" event)
                self._refuse(
                    f"point {i} of {len(orders)}: {self._move_rejection or 'not started'}",
                    report=self._move_rejection is None,
                )
                return
            # Every end of a move is reported (finished, stopped, preempted, aborted). Wait for
            # that report, not for the mode: the mode is the control thread's, and the report
            # reaches the loop a moment after it changes.
            while move.move_id not in self._move_ends:
                await self.clock.sleep(self.daemon.config.arm.control_period_s)
            ended = self._move_ends.pop(move.move_id)
            if ended != "finished":
                self._refuse(f"point {i} of {len(orders)}: the move was {ended}")
                return
        self.bus.publish(LogNoted("info", f"joint_trajectory done: {len(orders)} points"), source)

    def _on_move(self, event: Any) -> None:
        report = event.payload
        if report.outcome == "rejected" and event.source == source_of(TRAJECTORY):
            self._move_rejection = report.reason
        elif report.move_id is not None and report.outcome in (
            "finished",
            "preempted",
            "stopped",
            "aborted",
        ):
            self._move_ends[report.move_id] = report.outcome

    def _refuse(self, reason: str, *, report: bool = True) -> None:
        """A refused trajectory: logged with its reason, on the bus (a ``move`` event unless
        the daemon reported the order already), on /diagnostics."""
        self.refusal = (reason, self.clock.now())
        log.error("ros2: joint_trajectory refused: %s", reason)
        if report:
            self.bus.publish(MoveReported("rejected", None, reason), source_of(TRAJECTORY))


__all__ = [
    "COMMAND_TOPICS",
    "JOINT_JOG",
    "MASTER_POSE",
    "TRAJECTORY",
    "TWIST",
    "Ros2Commands",
    "ServoCommand",
    "quaternion_matrix",
    "source_of",
]
