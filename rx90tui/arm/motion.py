"""The motion controller: the control loop that drives the robot, one setpoint per period.

One mode at a time:

- ``HOLD``: at rest, commanding the same position;
- ``MOVE``: executing a planned move order (a joint :class:`~rx90tui.arm.trajectory.MovePlan`
  or a straight-line :class:`~rx90tui.arm.cartesian.CartesianPlan`);
- ``STREAM``: Ruckig's online generator towards a target that teleoperation updates (clamped
  within the joint ranges less the streamer's margin, with the braking distance in mind);
- ``STOPPING``: decelerating to rest within the limits, then ``HOLD``.

Every setpoint is checked against the joint ranges, VMAX and AMAX before it is commanded;
one that fails (never expected: it would be a bug) is not sent, and the arm holds at the last
good setpoint.

The loop runs at ``settings.control_period_s`` on the clock's ticks; trajectory time advances by
whole periods, so a late wake-up catches up (the missed ticks' periods at once) instead of
drifting. The lateness of each wake-up is kept (``lateness_s``) for the benchmarks.

Where it runs (:meth:`MotionController.run`): on the real clock, on **a thread of its own**
(``rx90tui-control``, :func:`rx90tui.clock.thread_ticks`), so that nothing else the daemon's
event loop does — a site sample's teleoperation, the consoles' snapshots, the legacy ports, a
recording — stands between a wake-up and the robot's setpoint; on a simulated clock, as a task
of the event loop, so that tests step it deterministically. Either way:

- one lock (:attr:`MotionController.cycle_lock`) makes each cycle and each order (stream target,
  move, stop, resync…) atomic with respect to the other;
- subscribers (:meth:`~MotionController.subscribe`, :meth:`~MotionController.subscribe_moves`)
  are always called on the event loop's thread, never with the lock held: from the control
  thread, each cycle's calls are handed to the loop in one batch — so a move's end reaches
  them a moment after :attr:`~MotionController.mode` has changed: to know how a move ended,
  wait for its report, not for the mode;
- a streamer that decides on a target from the state it read (teleoperation previews the
  path) commits it only if no cycle ran since (``stream_target(..., basis=cycles)``): a
  decision made on a state one cycle old is decided again, never applied.

Joint values rad (user convention), speeds rad/s, accelerations rad/s², times s.
"""

from __future__ import annotations

import asyncio
import dataclasses
import enum
import functools
import itertools
import logging
import math
import os
import threading
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from rx90tui.arm import ik
from rx90tui.arm.cartesian import CartesianPlan, IKSolve, plan_cartesian_move
from rx90tui.arm.collision import PATH_TOLERANCE_M, CollisionModel, Proximity
from rx90tui.arm.model import ArmModel, Pose
from rx90tui.arm.robot import (
    RX90_STAT_ON,
    JointState,
    MoveRefused,
    MoveRequest,
    MoveResult,
    MoveResultKind,
    Robot,
)
from rx90tui.arm.settings import ArmSettings
from rx90tui.arm.trajectory import (
    RANGE_TOLERANCE_RAD,
    JointLimits,
    MovePlan,
    MoveRejected,
    OnlineGenerator,
    PlannedPath,
    check_joint_margin,
    clamp_target_for_braking,
    plan_joint_move,
    plan_stop,
)
from rx90tui.clock import Clock, MonotonicClock, Tick, thread_ticks
from rx90tui.workers import call_soon_guarded

log = logging.getLogger(__name__)

#: Relative slack on the speed and acceleration checks (floating-point round-off only).
LIMIT_TOLERANCE = 1e-9

#: Below this speed (rad/s) and acceleration (rad/s²) on every joint the arm counts as at rest.
_REST_TOLERANCE = 1e-9

#: How many lateness values are kept.
LATENESS_HISTORY = 10_000

#: How long stopping waits for the control thread to end (s): it ends within a cycle.
THREAD_JOIN_TIMEOUT_S = 2.0

Plan = MovePlan | CartesianPlan
StateCallback = Callable[[JointState, JointState], None]
#: A subscriber's call waiting to be made on the loop: (callback kind, callback, arguments).
_Call = tuple[str, Callable[..., None], tuple]


class Mode(enum.Enum):
    HOLD = "hold"
    MOVE = "move"
    STREAM = "stream"
    STOPPING = "stopping"


class MoveEnd(enum.Enum):
    """How a move order ended."""

    FINISHED = "finished"  # reached its target
    PREEMPTED = "preempted"  # replaced by a newer move order or by streaming
    STOPPED = "stopped"  # stop() (hold, Susp, operator stop)
    ABORTED = "aborted"  # resynchronised to the measured joints, or the loop was cancelled


@dataclass(frozen=True)
class MoveOutcome:
    """What a move order became when it was accepted.

    ``requested_duration_s`` is the operator's ``tps``; ``duration_s`` is what the move takes
    (including, for a straight line started while moving, the stop before it); ``slowed`` is
    true when that is longer than requested — the operator must be told both. ``preempted``
    is the outcome of the move this one replaced, if any; ``preempted_stream`` is true when
    it replaced streaming.
    """

    move_id: int
    cartesian: bool
    requested_duration_s: float
    duration_s: float
    slowed: bool
    target_rad: np.ndarray
    preempted: MoveOutcome | None = None
    preempted_stream: bool = False
    brake_s: float = 0.0
    #: the controller runs this move itself (``Robot.executes_moves``): what it was told
    executor_note: str | None = None
    #: how it ended, as the controller said (set on the outcome a move-end callback gets)
    end_note: str | None = None

    def describe(self) -> str:
        """One line for the operator and the log."""
        kind = "straight line" if self.cartesian else "joint move"
        if self.executor_note is not None:
            if self.end_note is not None:  # ended: the controller's own duration
                text = f"{kind} #{self.move_id} on the controller: {self.end_note}"
            else:
                text = f"{kind} #{self.move_id}: {self.executor_note}"
            if self.preempted is not None:
                text += f"; preempts move #{self.preempted.move_id}"
            return text
        text = f"{kind} #{self.move_id}: {self.duration_s:.3f} s"
        if self.end_note is not None:
            text += f" ({self.end_note})"
        if self.slowed:
            text += (
                f" (slowed: {self.requested_duration_s:.3f} s requested, "
                f"{self.duration_s:.3f} s needed within the joint limits)"
            )
        if self.brake_s > 0.0:
            text += f", after {self.brake_s:.3f} s to bring the arm to rest"
        if self.preempted is not None:
            text += f"; preempts move #{self.preempted.move_id}"
        elif self.preempted_stream:
            text += "; replaces streaming"
        return text


@dataclass
class _RunningMove:
    outcome: MoveOutcome
    plans: list[Plan]
    elapsed_s: float = 0.0
    index: int = 0
    ended: list[MoveEnd] = field(default_factory=list)
    external: bool = False  # run by the controller: it ends when the controller says so
    stop_requested: bool = False


MoveCallback = Callable[[MoveOutcome, MoveEnd], None]


def _atomic(method):
    """An order of the controller: run under :attr:`MotionController.cycle_lock`, then make
    the subscribers' calls it caused, after the lock is let go (outermost order only)."""

    @functools.wraps(method)
    def order(self: MotionController, *args, **kwargs):
        calls: list[_Call] = []
        try:
            with self.cycle_lock:
                self._depth += 1
                try:
                    return method(self, *args, **kwargs)
                finally:
                    self._depth -= 1
                    if self._depth == 0:
                        calls, self._pending = self._pending, []
        finally:
            self._call(calls)

    return order


class MotionController:
    """Drives ``robot`` at ``settings.control_period_s``; see the module docstring."""

    def __init__(
        self,
        settings: ArmSettings,
        model: ArmModel,
        robot: Robot,
        clock: Clock,
        *,
        ik_solve: IKSolve = ik.solve_nearest,
        collision: CollisionModel | None = None,
    ) -> None:
        """``collision``: the arm's and the scene's shapes. With it, every move order's whole
        path is checked before it starts (:meth:`start_move`), and each cycle measures the
        commanded joints' nearest pair (:attr:`proximity`)."""
        self.settings = settings
        self.collision = collision
        #: the nearest pair at the commanded joints, measured every cycle (None: no
        #: collision model)
        self.proximity: Proximity | None = None
        self.model = model
        self.robot = robot
        self.clock = clock
        self.limits = JointLimits.from_settings(settings)
        lim = self.limits
        # _check's bounds as floats: each range widened by the tolerance, VMAX, AMAX
        self._check_limits = (
            (lim.q_min - RANGE_TOLERANCE_RAD).tolist(),
            (lim.q_max + RANGE_TOLERANCE_RAD).tolist(),
            lim.vmax.tolist(),
            lim.amax.tolist(),
        )
        self.period_s = float(settings.control_period_s)
        self._ik_solve = ik_solve
        self._generator = OnlineGenerator(self.limits, self.period_s)
        self._mode = Mode.HOLD
        self._move: _RunningMove | None = None
        self._stream_raw_target: np.ndarray | None = None
        self._stream_target: np.ndarray | None = None
        self._stream_margin_rad = 0.0  # the streamer's margin from each end of a joint range
        #: preview_stream's last clamp (its state, limits, margin, target, result), which
        #: stream_target takes when it clamps the same target from the same state
        self._previewed_clamp: tuple | None = None
        self._stream_bound = np.zeros(6, dtype=bool)
        self._drive_enabled = True
        self._lockout: str | None = None  # why new targets are refused (see lock())
        self.refused_after_lock = 0  # streamed targets ignored while locked out
        self._move_ids = itertools.count(1)
        self._state_callbacks: list[StateCallback] = []
        self._move_callbacks: list[MoveCallback] = []
        #: Held by each cycle and each order (the module docstring); re-entrant, since an
        #: order may call another (``lock`` stops).
        self.cycle_lock = threading.RLock()
        self._pending: list[_Call] = []  # subscribers' calls not yet made (under the lock)
        self._depth = 0  # nested orders under the lock (their calls wait for the outermost)
        #: the control thread while it runs (None: the loop runs the cycles)
        self.thread: threading.Thread | None = None
        #: when the control thread's next cycle is due (the clock's seconds; inf when no
        #: thread runs the cycles), in the past while a cycle runs late or runs: a streamer
        #: that would still be deciding then decides with the cycles held off
        #: (:meth:`cycle_due_within`)
        self.next_cycle_at = math.inf
        measured = robot.measured()
        self._measured = measured
        self._commanded = JointState.at_rest(clock.now(), measured.q)
        # Starting from the measured joints is the resynchronisation for a robot already on.
        self._was_driving = self._drive_enabled and robot.status == RX90_STAT_ON
        self._robot_was_on = robot.status == RX90_STAT_ON
        self.lateness_s: deque[float] = deque(maxlen=LATENESS_HISTORY)
        self.cycles = 0
        self.missed_cycles = 0
        self.safety_violations = 0
        self.last_safety_violation: str | None = None
        self.callback_errors = 0
        self.stale_targets = 0  # streamed targets decided on a state a cycle had changed

    # --- state ------------------------------------------------------------------------
    @property
    def mode(self) -> Mode:
        return self._mode

    @property
    def commanded(self) -> JointState:
        """The last setpoint computed (sent to the robot when the drive is enabled)."""
        return self._commanded

    @property
    def measured(self) -> JointState:
        """The robot's joints as last read."""
        return self._measured

    @property
    def joint_bound(self) -> tuple[bool, ...]:
        """Per joint, whether streaming is held back by a joint range (JOINT_BOUND status)."""
        return tuple(self._stream_bound.tolist())

    @property
    def current_move(self) -> MoveOutcome | None:
        return None if self._move is None else self._move.outcome

    @property
    def drive_enabled(self) -> bool:
        """``RobotRX90``: when False the setpoints are computed but not sent; the arm holds."""
        return self._drive_enabled

    @drive_enabled.setter
    def drive_enabled(self, enabled: bool) -> None:
        self._drive_enabled = bool(enabled)

    @property
    def lockout(self) -> str | None:
        """Why new targets are refused (None: they are accepted); see :meth:`lock`."""
        return self._lockout

    @_atomic
    def lock(self, reason: str) -> None:
        """Refuse every new target from now on, and bring the arm to rest within the limits.

        The first step of every stop that lets go of the arm (shutdown, ``RobotRX90`` 1 → 0):
        once locked, :meth:`start_move` raises :class:`MoveRejected` with ``reason`` and
        :meth:`stream_target` changes nothing, so no source can restart the arm while it
        brakes. :meth:`unlock` lifts it.
        """
        self._lockout = reason
        self.stop()

    @_atomic
    def unlock(self) -> None:
        self._lockout = None

    @_atomic
    def braking_time_s(self) -> float:
        """Seconds until the arm is at rest if it brakes now (0 at rest), from the limits."""
        c = self._commanded
        if self._move is not None and self._move.external:
            return self.robot.stop_settle_s  # the controller stops it; it says when
        if self._mode == Mode.HOLD or self._at_rest(c):
            return 0.0
        try:
            return float(plan_stop(c.q, c.v, c.a, self.limits).duration)
        except MoveRejected:  # the stop leaves a range (never expected): a generous bound
            lim = self.limits
            return float(np.max(np.abs(c.v) / lim.amax + 2.0 * lim.amax / lim.jmax))

    def subscribe(self, callback: StateCallback) -> Callable[[], None]:
        """Call ``callback(commanded, measured)`` every control cycle, on the loop's thread
        (keep it cheap). Returns a function that unsubscribes it."""
        with self.cycle_lock:  # replaced, never changed in place: a cycle reads it
            self._state_callbacks = [*self._state_callbacks, callback]

        def unsubscribe() -> None:
            with self.cycle_lock:
                self._state_callbacks = [c for c in self._state_callbacks if c is not callback]

        return unsubscribe

    def subscribe_moves(self, callback: MoveCallback) -> Callable[[], None]:
        """Call ``callback(outcome, how)`` when a move order ends (finished, preempted, …),
        on the loop's thread."""
        with self.cycle_lock:
            self._move_callbacks = [*self._move_callbacks, callback]

        def unsubscribe() -> None:
            with self.cycle_lock:
                self._move_callbacks = [c for c in self._move_callbacks if c is not callback]

        return unsubscribe

    # --- orders -----------------------------------------------------------------------
    @_atomic
    def use_collision(self, collision: CollisionModel | None) -> None:
        """Check with ``collision`` from now on (a reloaded scene; None: no checks). Not
        while a move order runs: its path was checked against the old shapes."""
        if self._mode is Mode.MOVE:
            raise RuntimeError("the collision model is not changed while a move order runs")
        self.collision = collision
        self.proximity = None if collision is None else collision.proximity(self._commanded.q)

    @_atomic
    def start_move(
        self,
        q_target: np.ndarray | None = None,
        pose_target: Pose | None = None,
        *,
        duration_s: float,
        cartesian: bool,
    ) -> MoveOutcome:
        """Plan and start a move order from the current commanded state (q, v, a).

        Give the target as joints (``q_target``, rad) or as a tool pose in World
        (``pose_target``). ``cartesian`` (``ArtCart``) selects a straight line of the tool;
        otherwise the move is in joint space (a pose target then goes to its IK solution
        nearest the current joints). ``duration_s`` is the minimum duration (``tps``), at most
        ``settings.max_move_duration_s``, as is the duration the move is planned to take.
        A running move is preempted from the current state. Raises :class:`MoveRejected`
        (with the reason) and changes nothing when the order cannot be made.
        """
        if self._lockout is not None:
            raise MoveRejected(self._lockout)
        if (q_target is None) == (pose_target is None):
            raise MoveRejected("a move order needs exactly one target: joints or a tool pose")
        if (
            not isinstance(duration_s, int | float)
            or not math.isfinite(duration_s)
            or duration_s <= 0.0
        ):
            raise MoveRejected(f"duration must be a positive number of seconds, got {duration_s!r}")
        longest_s = self.settings.max_move_duration_s
        if duration_s > longest_s:
            # Refused before planning: Ruckig cannot even time a move over 7600 s.
            raise MoveRejected(
                f"tps {duration_s:g} s is longer than arm.max_move_duration_s = {longest_s:g} s"
            )
        if cartesian:
            plans = self._plan_line(q_target, pose_target, duration_s)
        else:
            plans = [self._plan_joints(q_target, pose_target, duration_s)]
        self._check_clearance(plans)
        target = plans[-1].target
        brake_s = plans[0].duration if len(plans) == 2 else 0.0
        total = sum(p.duration for p in plans)
        if total > longest_s:
            raise MoveRejected(
                f"this move would take {total:.3f} s within the joint limits, longer than "
                f"arm.max_move_duration_s = {longest_s:g} s"
            )
        preempted = self._move.outcome if self._move is not None else None
        external = self.robot.executes_moves
        outcome = MoveOutcome(
            move_id=next(self._move_ids),
            cartesian=cartesian,
            requested_duration_s=float(duration_s),
            duration_s=total,
            slowed=total > float(duration_s) * (1.0 + 1e-9) + 1e-12,
            target_rad=target.copy(),
            preempted=preempted,
            preempted_stream=self._mode == Mode.STREAM,
            brake_s=brake_s,
        )
        if external:
            request = MoveRequest(outcome.move_id, target.copy(), cartesian, _travel(plans))
            try:
                note = self.robot.move_order(request)
            except MoveRefused as refusal:
                raise MoveRejected(str(refusal)) from None
            outcome = dataclasses.replace(outcome, executor_note=note, slowed=False)
        if preempted is not None:
            self._end_move(MoveEnd.PREEMPTED)
        self._leave_stream()
        self._move = _RunningMove(outcome, plans, external=external)
        self._mode = Mode.MOVE
        log.info("move order accepted: %s", outcome.describe())
        return outcome

    def _check_clearance(self, plans: list[Plan]) -> None:
        """MoveRejected when the planned path comes closer to the scene or to the arm itself
        than the stop distance (or, for an arm already closer, than it is now), naming where
        along the path and which bodies (:meth:`CollisionModel.check_path` gives the bound
        that makes the sampled check hold for the whole path)."""
        collision = self.collision
        if collision is None:
            return
        now = collision.proximity(self._commanded.q).distance_m
        floor = min(collision.stop_m, now - PATH_TOLERANCE_M)
        offset_s = 0.0
        total_s = sum(p.duration for p in plans)
        for plan in plans:
            contact, _ = collision.check_path(plan.at, plan.duration, floor_m=floor)
            if contact is not None:
                t_s = offset_s + contact.t_s
                fraction = t_s / total_s if total_s > 0.0 else 1.0
                joints = ", ".join(f"{math.degrees(v):.1f}" for v in contact.q_rad)
                raise MoveRejected(
                    f"the path comes too close: {contact.proximity.describe()} at "
                    f"{t_s:.3f} s ({fraction * 100:.0f} % of the way, joints {joints}°), "
                    f"closer than {max(floor, 0.0) * 1e3:.0f} mm (scene.proximity_stop_m)"
                )
            offset_s += plan.duration

    def _plan_joints(
        self, q_target: np.ndarray | None, pose_target: Pose | None, duration_s: float
    ) -> MovePlan:
        """A joint-space move from the commanded state (a pose goes to its nearest IK)."""
        start = self._commanded
        if q_target is not None:
            q_goal = _joint_vector(q_target)
        else:
            assert pose_target is not None
            q_goal = self._solve_pose(pose_target, start.q)
        return plan_joint_move(start.q, start.v, start.a, q_goal, duration_s, self.limits)

    def _plan_line(
        self, q_target: np.ndarray | None, pose_target: Pose | None, duration_s: float
    ) -> list[Plan]:
        """A straight line of the tool, preceded by a stop when the arm is moving."""
        start = self._commanded
        q_goal = None
        if pose_target is None:
            q_goal = _joint_vector(q_target)
            pose_target = self.model.fk(q_goal)
        q_from = start.q
        brake: MovePlan | None = None
        if not self._at_rest(start):
            # A straight line can only start from rest: brake first, then the line.
            brake = plan_stop(start.q, start.v, start.a, self.limits)
            q_from = brake.target
        line = plan_cartesian_move(
            self.model, q_from, pose_target, duration_s, self.limits, self._ik_solve
        )
        if q_goal is not None and np.max(np.abs(line.target - q_goal)) > 1e-6:
            raise MoveRejected(
                "the straight line to these joints' pose ends in another arm configuration"
            )
        return [line] if brake is None else [brake, line]

    def _solve_pose(self, pose: Pose, q_near: np.ndarray) -> np.ndarray:
        try:
            return np.asarray(self._ik_solve(self.model, pose, q_near), dtype=float)
        except ik.IKError as error:
            raise MoveRejected(f"no joint solution for the target pose: {error.reason}") from None

    @_atomic
    def stream_target(
        self, q_target: np.ndarray, *, margin_rad: float, basis: int | None = None
    ) -> tuple[bool, ...] | None:
        """Enter or continue ``STREAM`` towards ``q_target`` (rad), clamped for braking.

        The target is kept ``margin_rad`` (rad) inside each end of every joint range: the
        margin is the streamer's (teleoperation's ``joint_margin_deg``), used until the next
        target. Preempts a running move order from the current state. Returns (and sets)
        :attr:`joint_bound`. Raises ValueError for a target that is not six finite values,
        or a margin that is negative or leaves no joint range.

        ``basis``: the :attr:`cycles` count the streamer read before it looked at the state
        (:meth:`preview_stream`, :attr:`commanded`) to decide on this target. If a cycle ran
        since, the decision was made on a state that is gone: nothing changes, and None is
        returned (decide again).
        """
        raw = _joint_vector(q_target, error=ValueError)
        check_joint_margin(margin_rad, self.limits)
        if basis is not None and basis != self.cycles:
            self.stale_targets += 1
            return None
        if self._lockout is not None:  # braking to let go: nothing restarts the arm
            self.refused_after_lock += 1
            return self.joint_bound
        if self._mode == Mode.MOVE:
            self._end_move(MoveEnd.PREEMPTED)
        if self._mode in (Mode.MOVE, Mode.HOLD):
            c = self._commanded
            self._generator.reset(c.q, c.v, c.a)
        self._mode = Mode.STREAM
        self._stream_raw_target = raw
        self._stream_margin_rad = float(margin_rad)
        self._stream_target = None
        # The streamer previewed this target from this very state (no cycle since, nothing
        # reset): the preview's clamp is this one's, the same function of the same values.
        previewed, self._previewed_clamp = self._previewed_clamp, None
        if (
            previewed is not None
            and previewed[0] is self._commanded
            and previewed[1] is self.limits
            and previewed[2] == self._stream_margin_rad
            and previewed[3] == raw.tolist()
        ):
            self._apply_stream_target(previewed[4])
        else:
            self._apply_stream_target()
        return self.joint_bound

    @_atomic
    def preview_stream(
        self, q_target: np.ndarray, *, margin_rad: float, state: JointState | None = None
    ) -> PlannedPath:
        """The setpoints :meth:`stream_target` ``(q_target, margin_rad=margin_rad)`` would lead
        to, called now, if no other target followed: the same clamp for braking, the same
        generator inputs, hence the same Ruckig trajectory. Changes nothing. The streamer uses
        it to check where the arm would go (teleoperation: the flange inside its workspace)
        before it commits to a target. Raises ValueError as :meth:`stream_target` does.

        ``state``: the :attr:`commanded` state the caller decides on. When a cycle has
        replaced it since, the path starts from it all the same (the caller's decision is
        then about a state that is gone, and ``stream_target(..., basis=…)`` refuses it).
        """
        raw = _joint_vector(q_target, error=ValueError)
        check_joint_margin(margin_rad, self.limits)
        c = self._commanded if state is None else state
        clamped = clamp_target_for_braking(c.q, c.v, raw, self.limits, float(margin_rad))
        target, bound = clamped
        # kept for stream_target, which clamps the same target from the same state next
        self._previewed_clamp = (c, self.limits, float(margin_rad), raw.tolist(), clamped)
        if c is not self._commanded or self._mode in (Mode.MOVE, Mode.HOLD):
            # stream_target resets the generator to the commanded state first.
            return self._generator.preview(target, bound, start=(c.q, c.v, c.a))
        return self._generator.preview(target, bound)

    @_atomic
    def preview_stop(self) -> PlannedPath | None:
        """The setpoints :meth:`stop` would lead to, called now, while streaming or stopping
        (None in another mode: a move order's stop is planned from its plan). Changes nothing."""
        if self._mode not in (Mode.STREAM, Mode.STOPPING):
            return None
        return self._generator.preview(None)

    def _apply_stream_target(self, clamped: tuple[np.ndarray, np.ndarray] | None = None) -> None:
        """(Re)clamp the raw streamed target against the current state; retarget if it changed.
        ``clamped``: that clamp, already made (by :meth:`preview_stream`, on this state)."""
        assert self._stream_raw_target is not None
        if clamped is None:
            c = self._commanded
            clamped = clamp_target_for_braking(
                c.q, c.v, self._stream_raw_target, self.limits, self._stream_margin_rad
            )
        target, bound = clamped
        # (as lists, every cycle: np.array_equal's calls cost more than six comparisons)
        if (
            self._stream_target is None
            or target.tolist() != self._stream_target.tolist()
            or bound.tolist() != self._stream_bound.tolist()
        ):
            self._generator.set_target(target, independent=bound)
            self._stream_target = target
        self._stream_bound = bound

    @_atomic
    def stop(self) -> None:
        """Decelerate to rest within the limits (``STOPPING``, then ``HOLD``).

        Used for the operator's stop, holds and ``Susp``; a running move order ends as stopped.
        """
        if self._mode == Mode.HOLD or (self._mode == Mode.STOPPING):
            return
        if self._move is not None and self._move.external:
            # the controller runs it: Ctrl-C now; the move ends when the controller says so
            if not self._move.stop_requested:
                self._move.stop_requested = True
                self.robot.stop_move()
            return
        if self._mode == Mode.MOVE:
            self._end_move(MoveEnd.STOPPED)
            c = self._commanded
            self._generator.reset(c.q, c.v, c.a)
        self._leave_stream()
        self._generator.stop()
        self._mode = Mode.STOPPING

    @_atomic
    def resync(self) -> None:
        """Commanded state := measured joints, at rest (no jump when the drive comes back).

        A running move order is aborted (it was planned from the old commanded state);
        streaming continues from the measured joints towards its target.
        """
        measured = self.robot.measured()
        self._measured = measured
        self._commanded = JointState.at_rest(self._commanded.t, measured.q)
        if self._mode == Mode.MOVE:
            self._end_move(MoveEnd.ABORTED)
            self._mode = Mode.HOLD
        elif self._mode == Mode.STOPPING:
            self._mode = Mode.HOLD
        elif self._mode == Mode.STREAM:
            self._generator.reset(measured.q, np.zeros(6), np.zeros(6))
            self._stream_target = None
            self._apply_stream_target()

    def _leave_stream(self) -> None:
        self._stream_raw_target = None
        self._stream_target = None
        self._stream_bound = np.zeros(6, dtype=bool)

    def _end_move(
        self, how: MoveEnd, note: str | None = None, duration_s: float | None = None
    ) -> None:
        running, self._move = self._move, None
        if running is None:
            return
        outcome = running.outcome
        if note is not None or duration_s is not None:
            outcome = dataclasses.replace(
                outcome,
                end_note=note,
                duration_s=outcome.duration_s if duration_s is None else duration_s,
            )
        log.info("move #%d %s%s", outcome.move_id, how.value, f": {note}" if note else "")
        self._pending.extend(("move", cb, (outcome, how)) for cb in self._move_callbacks)

    def _call(self, calls: list[_Call]) -> None:
        """Make the subscribers' calls (on the loop's thread, without the lock)."""
        for kind, callback, args in calls:
            try:
                callback(*args)
            except Exception:  # a subscriber's bug must not stop the arm
                self._subscriber_failed(kind)

    def _subscriber_failed(self, kind: str) -> None:
        self.callback_errors += 1
        # The first failure with its traceback, then one line every 1000: not 250 a second.
        if self.callback_errors == 1 or self.callback_errors % 1000 == 0:
            log.exception("%s subscriber failed (%d failures so far)", kind, self.callback_errors)

    @staticmethod
    def _at_rest(state: JointState) -> bool:
        return bool(
            np.max(np.abs(state.v)) <= _REST_TOLERANCE
            and np.max(np.abs(state.a)) <= _REST_TOLERANCE
        )

    # --- the loop ---------------------------------------------------------------------
    async def run(self) -> None:
        """The control loop, until cancelled; cancellation leaves the arm holding. On the real
        clock the cycles run on the control thread (the module docstring), else here."""
        try:
            if isinstance(self.clock, MonotonicClock):
                await self._run_thread()
            else:
                async for tick in self.clock.ticks(self.period_s):
                    self._call(self._on_tick(tick))
        except asyncio.CancelledError:
            with self.cycle_lock:
                if self._mode != Mode.HOLD:
                    self._end_move(MoveEnd.ABORTED)
                    self._leave_stream()
                    self._mode = Mode.HOLD
                    self._commanded = JointState.at_rest(self._commanded.t, self._commanded.q)
                calls, self._pending = self._pending, []
            self._call(calls)
            raise

    async def _run_thread(self) -> None:
        """Run the cycles on the control thread until cancelled, then stop it and wait for
        it (off the loop). A failure of the thread itself (not of a cycle) ends this."""
        loop = asyncio.get_running_loop()
        ended: asyncio.Future[None] = loop.create_future()
        stop = threading.Event()

        def end(error: BaseException | None) -> None:
            if ended.done():
                return
            if error is None:
                ended.set_result(None)
            else:
                ended.set_exception(error)

        def main() -> None:
            error: BaseException | None = None
            _raise_priority(self.settings.control_rt_priority)
            self.next_cycle_at = self.clock.now() + self.period_s
            try:
                for tick in thread_ticks(self.period_s, stop):
                    calls = self._on_tick(tick)
                    # (until now it stayed this cycle's deadline, passed: due, and running)
                    self.next_cycle_at = tick.deadline + self.period_s
                    if calls:
                        call_soon_guarded(loop, self._call, calls)
            except BaseException as exc:  # handed to the loop: a daemon task's failure
                error = exc
            call_soon_guarded(loop, end, error)

        thread = threading.Thread(target=main, name="rx90tui-control", daemon=True)
        self.thread = thread
        thread.start()
        try:
            await ended
        finally:
            stop.set()
            await asyncio.shield(asyncio.to_thread(thread.join, THREAD_JOIN_TIMEOUT_S))
            self.thread = None
            self.next_cycle_at = math.inf

    def cycle_due_within(self, seconds: float) -> bool:
        """True when the control thread's next cycle is due within ``seconds`` from now, or
        is due already or running: work of about that length, started now, would meet it.
        Always False when no thread runs the cycles (the loop's own cycles never overlap
        its work)."""
        return self.next_cycle_at - self.clock.now() < seconds

    def _on_tick(self, tick: Tick) -> list[_Call]:
        """One tick's cycle, under the lock; the subscribers' calls it caused."""
        # Whole periods slept through are caught up in trajectory time.
        self.missed_cycles += tick.missed
        with self.cycle_lock:
            # late from the deadline to the cycle's start: the wake-up, then the lock
            self.lateness_s.append(tick.late_s + (self.clock.now() - tick.now))
            self._depth += 1  # an order inside the cycle (resync) leaves its calls to it
            try:
                self._cycle(tick.deadline, periods=1 + tick.missed)
            except Exception as error:  # the loop must outlive a bug: hold, log, go on
                log.exception("control cycle failed")
                self._safety_stop(f"control cycle failed: {error!r}")
                self._commanded = JointState.at_rest(tick.deadline, self._commanded.q)
                self.cycles += 1
            finally:
                self._depth -= 1
            calls, self._pending = self._pending, []
        return calls

    @_atomic
    def cycle(self, t: float, periods: int = 1) -> None:
        """One control cycle at time ``t`` (s), advancing trajectory time by ``periods``; the
        subscribers are called before it returns (tests drive the controller this way)."""
        self._cycle(t, periods)

    def _cycle(self, t: float, periods: int) -> None:
        robot_on = self.robot.status == RX90_STAT_ON
        driving = self._drive_enabled and robot_on
        if self._move is not None:
            if self._move.external:
                self._take_results()
            if self._move is not None and self._robot_was_on and not robot_on:
                self._link_lost_during_move()
        self._robot_was_on = robot_on
        if driving and not self._was_driving:
            gap = np.max(np.abs(self._commanded.q - self.robot.measured().q))
            if gap > RANGE_TOLERANCE_RAD or not self._at_rest(self._commanded):
                self.resync()
        self._was_driving = driving

        q, v, a = self._next_setpoint(periods)
        problem = self._check(q, v, a)
        if problem is not None:
            self._safety_stop(problem)
            q, v, a = self._commanded.q, np.zeros(6), np.zeros(6)
        else:
            q = np.clip(q, self.limits.q_min, self.limits.q_max)  # round-off only (checked)
        self._commanded = JointState(t, q, v, a)
        if self.collision is not None:
            self.proximity = self.collision.proximity(q)
        if driving:
            self.robot.command(self._commanded)
        self._measured = self.robot.measured()
        commanded, measured = self._commanded, self._measured
        self._pending.extend(("state", cb, (commanded, measured)) for cb in self._state_callbacks)
        self.cycles += 1  # last: a streamer's basis sees a cycle only once it is whole

    def _take_results(self) -> None:
        """The controller's word on the move it runs: the move ends with it, never before."""
        assert self._move is not None
        for result in self.robot.take_move_results():
            if result.move_id != self._move.outcome.move_id:
                continue  # an older order's end (already preempted here)
            self._end_move(_END_OF[result.kind], _result_note(result), result.duration_s)
            # the controller stopped where it stopped: continue from there, at rest
            measured = self.robot.measured()
            self._measured = measured
            self._commanded = JointState.at_rest(self._commanded.t, measured.q)
            self._mode = Mode.HOLD
            return

    def _link_lost_during_move(self) -> None:
        """The robot link failed while a move ran: the move ends now, aborted by the fault."""
        why = self.robot.fault or "the robot link is down"
        self._end_move(MoveEnd.ABORTED, f"aborted by the fault: {why}")
        self._leave_stream()
        self._mode = Mode.HOLD
        self._commanded = JointState.at_rest(self._commanded.t, self._commanded.q)

    def _next_setpoint(self, periods: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        if self._mode == Mode.MOVE and self._move is not None and self._move.external:
            # commanded: the target the controller was given (its profile is its own)
            return self._move.outcome.target_rad.copy(), np.zeros(6), np.zeros(6)
        if self._mode == Mode.MOVE and self._move is not None:
            move = self._move
            move.elapsed_s += periods * self.period_s
            plan = move.plans[move.index]
            # Finished plans hand their leftover time to the next one.
            while move.elapsed_s >= plan.duration and move.index + 1 < len(move.plans):
                move.elapsed_s -= plan.duration
                move.index += 1
                plan = move.plans[move.index]
            q, v, a = plan.at(move.elapsed_s)
            if move.elapsed_s >= plan.duration:
                self._end_move(MoveEnd.FINISHED)
                self._mode = Mode.HOLD
            return q, v, a
        if self._mode in (Mode.STREAM, Mode.STOPPING):
            if self._mode == Mode.STREAM:
                self._apply_stream_target()
            for _ in range(periods):
                q, v, a = self._generator.step()
            if self._mode == Mode.STOPPING and self._generator.finished:
                self._mode = Mode.HOLD
                v, a = np.zeros(6), np.zeros(6)
            return q, v, a
        return self._commanded.q, np.zeros(6), np.zeros(6)

    def _check(self, q: np.ndarray, v: np.ndarray, a: np.ndarray) -> str | None:
        """Why this setpoint must not be commanded, or None when it is within every limit."""
        # Every cycle, on the control thread: plain floats joint by joint (a third of the
        # numpy reductions' cost for six joints), the same verdicts and messages.
        qs, vs, accs = q.tolist(), v.tolist(), a.tolist()
        if not all(map(math.isfinite, qs + vs + accs)):
            return "setpoint with a value that is not finite"
        lo, hi, vmax, amax = self._check_limits
        for j, x in enumerate(qs):
            if x < lo[j] or x > hi[j]:
                return f"J{j + 1} at {math.degrees(x):.3f}° is outside its range"
        for name, values, limit in (("speed", vs, vmax), ("acceleration", accs, amax)):
            ratios = [abs(x) / m for x, m in zip(values, limit, strict=True)]
            worst = max(ratios)
            if worst > 1.0 + LIMIT_TOLERANCE:
                j = ratios.index(worst)
                return f"J{j + 1} {name} at {ratios[j]:.6f} × its limit"
        return None

    def _safety_stop(self, problem: str) -> None:
        """A setpoint failed the checks: not sent; hold the last good one. Never expected."""
        self.safety_violations += 1
        self.last_safety_violation = problem
        log.error("setpoint refused (%s, mode %s): holding", problem, self._mode.value)
        self._end_move(MoveEnd.ABORTED)
        self._leave_stream()
        self._mode = Mode.HOLD


_END_OF = {
    MoveResultKind.FINISHED: MoveEnd.FINISHED,
    MoveResultKind.STOPPED: MoveEnd.STOPPED,
    MoveResultKind.PREEMPTED: MoveEnd.PREEMPTED,
    MoveResultKind.NOT_REACHED: MoveEnd.ABORTED,
    MoveResultKind.REFUSED: MoveEnd.ABORTED,
    MoveResultKind.FAULT: MoveEnd.ABORTED,
}


def _raise_priority(priority: int) -> None:
    """Put the calling thread under SCHED_FIFO at ``priority`` (0: leave it alone). Refused
    (no privilege, another OS): one warning, and the normal scheduler."""
    if priority <= 0:
        return
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except (OSError, AttributeError) as error:
        log.warning(
            "arm.control_rt_priority = %d refused (%s): the control thread runs at the normal "
            "priority (grant CAP_SYS_NICE or an rtprio limit, see the manual)",
            priority,
            os.strerror(error.errno) if isinstance(error, OSError) and error.errno else error,
        )
        return
    log.info("control thread at real-time priority %d (SCHED_FIFO)", priority)


def _result_note(result: MoveResult) -> str:
    if result.kind is MoveResultKind.FINISHED:
        return f"{result.duration_s:.3f} s (the controller's time: its prompt minus the send)"
    if not result.detail:
        return result.kind.value
    # a detail that says the kind already ("stopped after 1.39 s at …") is not prefixed again
    if result.detail.startswith(result.kind.value):
        return result.detail
    return f"{result.kind.value}: {result.detail}"


def _travel(plans: list[Plan]) -> np.ndarray:
    """Each joint's travel along the planned path (rad): what a controller's time depends on."""
    total = np.zeros(6)
    for plan in plans:
        samples = min(200, max(2, int(math.ceil(plan.duration / 0.02)) + 1))
        previous = None
        for t in np.linspace(0.0, plan.duration, samples):
            q = plan.at(float(t))[0]
            if previous is not None:
                total += np.abs(q - previous)
            previous = q
    return total


def _joint_vector(value: np.ndarray | None, error: type[Exception] = MoveRejected) -> np.ndarray:
    arr = np.asarray(value, dtype=float) if value is not None else np.empty(0)
    # Scalar checks: cheaper than np.all/np.isfinite on six values (streamed every sample).
    if arr.shape != (6,) or not all(map(math.isfinite, arr.tolist())):
        raise error(f"joint target must be six finite values (rad), got {value!r}")
    return arr
