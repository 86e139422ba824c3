"""The real RX90 through its V+ monitor terminal: a :class:`~rx90tui.arm.robot.Robot`.

A serial terminal cannot take the motion controller's 250 setpoints a second (9600 baud is
about 960 characters a second, shared with echoes and ``where`` polls), so this backend adapts:

- **Move orders** become controller moves. The daemon hands the accepted order's target to
  :meth:`VPlusRobot.move_order` (already checked and planned by the project: ranges, VMAX
  stretch); the backend checks the target against the joint ranges once more and sends
  ``do set #rx90j = #PPOINT(…)`` + ``do move #rx90j`` (joints), or, for a straight line,
  ``do set rx90p = trans(…)`` + ``do moves rx90p``. The per-cycle setpoints of that move are
  not sent: the controller runs its own profile at the monitor speed (``speed N``).
- **Teleoperation** (setpoints outside a move order), ``[robot] teleop``:

  - ``"moves"``: the latest setpoint becomes a joint move at most every ``stream_period_s``
    and only while the link is idle. Separate ``DO MOVE``s do not blend: the arm stops at
    each — usable for slow positioning, not for smooth servoing.
  - ``"stream"``: the shipped V+ program (``rx90tui/data/rx90stream.v2``, started with
    ``ex rx90stream`` on the first setpoint) takes ``S j1 … j6`` lines and ``MOVE``s through
    them with ``CP ON`` (blended), replying ``J j1 … j6``. One setpoint in flight at a time,
    at most one per :func:`~rx90tui.robots.vplus_protocol.stream_period_s` (what the baud
    rate carries: 5.6/s at 9600, 22.6/s at 38400), each clamped by
    :class:`~rx90tui.robots.limits.SetpointLimiter` (ranges, VMAX). A move order leaves the
    program (``Q``) and runs as a monitor move; the next setpoint re-enters it.
- **Measured joints** come from a ``where`` poll every ``poll_period_s`` (in the streaming
  program: from its ``J`` replies; the last setpoint is re-sent as the poll).
- **Faults**: a reply not finished within ``command_timeout_s`` or a failed port → ``status``
  −1 (the daemon latches a hold; the arm holds; reconnection when the operator asks). A ``*``
  reply to a move → the move is abandoned and reported (the link stays up). An unsolicited
  ``*`` line (an E-stop, power lost on the controller) → −1, with its text.
- **Stop**: :meth:`halt` sends ``abort`` (in the streaming program: its hold, ``H``) ahead
  of everything queued and drops queued motion; setpoints are then ignored until
  :meth:`resume` (the holds cleared).

Power: ``connect`` (only when ``RobotRX90`` = 1) wakes the terminal, reads ``where``, sends
``en po`` (the controller asks for HIGH POWER), probes calibration with a zero-length move to
where the arm is and runs ``calibrate`` (answering its question) when V+ refuses it for want of
calibration, then sets ``speed``. ``disconnect`` sends ``dis po``.

Joints rad (user convention = the V+ convention by default) at this interface, degrees on the
wire; times in seconds of the daemon's clock (the link's own timeouts are wall-clock).
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import math
from collections.abc import Callable

import numpy as np

from rx90tui.arm.model import ArmModel
from rx90tui.arm.robot import RX90_STAT_FAULT, RX90_STAT_OFF, RX90_STAT_ON, JointState
from rx90tui.arm.rotations import matrix_to_zyz
from rx90tui.arm.settings import ArmSettings
from rx90tui.arm.trajectory import RANGE_TOLERANCE_RAD, JointLimits
from rx90tui.clock import Clock
from rx90tui.robots.limits import SetpointLimiter
from rx90tui.robots.settings import RobotSettings
from rx90tui.robots.vplus_link import CommandDropped, LinkError, VPlusLink
from rx90tui.robots.vplus_protocol import (
    STREAM_HOLD,
    STREAM_JOINTS,
    STREAM_QUIT,
    STREAM_READY,
    Reply,
    VPlusReplyError,
    cartesian_move_commands,
    joint_move_commands,
    parse_stream_joints,
    parse_where,
    stream_period_s,
    stream_setpoint_line,
)

log = logging.getLogger(__name__)

Report = Callable[[str, str], None]  # (level "info"/"warning"/"error", message)

#: A streamed setpoint this close (rad) to the last one sent is not sent again.
_RESEND_TOLERANCE_RAD = math.radians(0.01)


class RobotLinkError(Exception):
    """Connecting failed; the message says at which step and why."""


class VPlusRobot:
    """See the module docstring."""

    #: Power is switched on by :meth:`connect` and off by :meth:`disconnect`: the daemon
    #: connects only when the robot is requested and disconnects it when it is released.
    powers_on_request = True

    def __init__(
        self,
        settings: RobotSettings,
        arm: ArmSettings,
        model: ArmModel,
        clock: Clock,
        *,
        report: Report | None = None,
        link: VPlusLink | None = None,
    ) -> None:
        self.name = f"RX90 on V+ terminal {settings.device}"
        self.settings = settings
        self._arm = arm
        self._model = model
        self._clock = clock
        self._report_cb = report
        self._link = link
        self._q_min = arm.q_min_rad
        self._q_max = arm.q_max_rad
        self._status = RX90_STAT_OFF
        self._fault: str | None = None
        self._measured = JointState.at_rest(clock.now(), arm.start_pose_rad)
        self._latest: JointState | None = None  # the latest setpoint taken
        self._sent_q: np.ndarray | None = None  # the last target sent to the controller
        self._last_stream_t = -math.inf
        self._order: tuple[np.ndarray, bool] | None = None  # a move order waiting to be sent
        self._in_order = False  # a move order runs on the controller: setpoints not streamed
        self._halted = False
        self._wake = asyncio.Event()
        self._task: asyncio.Task | None = None
        self._loop: asyncio.AbstractEventLoop | None = None
        self.moves_sent = 0
        self.moves_failed = 0
        self.polls = 0
        self._limiter = SetpointLimiter(JointLimits.from_settings(arm))
        self._in_program = False  # the streaming program owns the terminal
        self.setpoints_streamed = 0
        #: the last 1000 setpoints streamed: (clock s, six joints in degrees as sent)
        self.sent_setpoints: list[tuple[float, tuple[float, ...]]] = []

    @property
    def streams(self) -> bool:
        """Teleoperation goes through the streaming program (``[robot] teleop = "stream"``)."""
        return self.settings.teleop == "stream"

    @property
    def stream_period(self) -> float:
        """Seconds between teleoperation setpoints sent: what the line carries in stream mode."""
        if self.streams:
            return stream_period_s(self.settings.baud)
        return self.settings.stream_period_s

    # --- the Robot interface -----------------------------------------------------------
    @property
    def status(self) -> int:
        return self._status

    @property
    def fault(self) -> str | None:
        return self._fault

    def measured(self) -> JointState:
        return self._measured

    def command(self, setpoint: JointState) -> None:
        """Keep the latest setpoint (never blocks); the drive task decides what is sent."""
        if self._status != RX90_STAT_ON:
            return
        self._latest = setpoint
        if not self._in_order and not self._halted:
            self._wake.set()

    async def connect(self) -> None:
        """Open the link, wake it, read the state, power on, calibrate if needed, set the
        speed; ``status`` 1 on success. Raises :class:`RobotLinkError` (``status`` −1)."""
        await self._stop_task()
        self._fault = None
        self._loop = asyncio.get_running_loop()
        try:
            await self._boot()
        except (LinkError, VPlusReplyError, RobotLinkError) as exc:
            self._set_fault(f"connect failed: {exc}")
            await self._close_link()
            raise RobotLinkError(str(exc)) from None
        self._halted = False
        self._in_order = False
        self._order = None
        # the arm is where the controller measured it: a setpoint there needs no move (without
        # this the first hold setpoint after connect became a zero-length "do move")
        self._sent_q = self._measured.q.copy()
        self._in_program = False
        self._limiter.reset(self._measured.q, self._clock.now())
        self._status = RX90_STAT_ON
        self._say("info", "V+ controller ready: power on, calibrated, speed set")
        self._task = asyncio.ensure_future(self._drive())

    async def disconnect(self) -> None:
        """``dis po`` and close the link; ``status`` 0 (best effort on a dead link)."""
        await self._stop_task()
        link = self._link
        if link is not None and link.is_open:
            try:
                if self._in_program:
                    await self._leave_program()
                await link.run("abort", timeout_s=self.settings.command_timeout_s, urgent=True)
                await link.run("dis po", timeout_s=self.settings.command_timeout_s)
                self._say("info", "V+ controller: power off (dis po)")
            except LinkError as exc:
                self._say("warning", f"V+ controller: power off not confirmed: {exc}")
        await self._close_link()
        self._status = RX90_STAT_OFF

    # --- what the daemon adds for this backend -----------------------------------------
    def move_order(self, target_rad: np.ndarray, cartesian: bool) -> None:
        """An accepted move order: run it as one controller move (see the module docstring)."""
        if self._status != RX90_STAT_ON:
            return
        self._order = (np.asarray(target_rad, dtype=float).copy(), bool(cartesian))
        self._in_order = True
        self._halted = False
        self._wake.set()

    def halt(self) -> None:
        """The stop: ``abort`` ahead of anything queued; setpoints ignored until resume()."""
        self._halted = True
        self._order = None
        self._in_order = False
        link = self._link
        if self._status == RX90_STAT_ON and link is not None and link.is_open:
            asyncio.ensure_future(self._abort(link))

    def _program_reply(self, line: str) -> bool:
        return line.startswith(STREAM_JOINTS + " ") or line.startswith("*")

    def resume(self) -> None:
        """The holds are cleared: setpoints are followed again, from where the arm is."""
        self._halted = False
        self._latest = None  # taken before the stop: stale, the next cycle's setpoint counts
        self._sent_q = self._measured.q.copy()
        self._limiter.reset(self._measured.q, self._clock.now())

    # --- internals ---------------------------------------------------------------------
    async def _abort(self, link: VPlusLink) -> None:
        timeout = self.settings.command_timeout_s
        try:
            if self._in_program:  # the program owns the terminal: its own stop
                reply = await link.exchange(
                    STREAM_HOLD, self._program_reply, timeout_s=timeout, urgent=True
                )
                self._take_program_reply(reply)
                self._say("warning", "V+ controller: streaming program holds (stop)")
            else:
                await link.run("abort", timeout_s=timeout, urgent=True)
                self._say("warning", "V+ controller: motion aborted (stop)")
        except LinkError as exc:
            self._link_failed(exc)
        except VPlusReplyError as exc:
            self._link_failed(exc)

    # --- the streaming program ---------------------------------------------------------
    async def _enter_program(self) -> None:
        assert self._link is not None
        name = self.settings.stream_program
        reply = await self._link.exchange(
            f"ex {name}",
            lambda line: line == STREAM_READY or line.startswith("*"),
            timeout_s=self.settings.command_timeout_s,
            droppable=True,
        )
        if reply.error is not None:
            raise VPlusReplyError(f"'ex {name}' refused: {reply.error} (is the program loaded?)")
        self._in_program = True
        self._limiter.reset(self._measured.q, self._clock.now())
        self._say("info", f"V+ controller: streaming program {name} running")

    async def _leave_program(self) -> None:
        assert self._link is not None
        await self._link.exchange(
            STREAM_QUIT, lambda line: line == ".", timeout_s=self.settings.command_timeout_s
        )
        self._in_program = False
        self._say("info", f"V+ controller: streaming program {self.settings.stream_program} ended")

    async def _stream_setpoint(self, q_rad: np.ndarray) -> None:
        """One setpoint to the program, after the limiter; its ``J`` reply is the measure."""
        assert self._link is not None
        if not self._in_program:
            await self._enter_program()
        t = self._clock.now()
        q = self._limiter.limit(q_rad, t)
        line = stream_setpoint_line(np.degrees(q).tolist())
        reply = await self._link.exchange(
            line, self._program_reply, timeout_s=self.settings.command_timeout_s, droppable=True
        )
        self._take_program_reply(reply)
        self._sent_q = q.copy()
        self.setpoints_streamed += 1
        self.sent_setpoints.append((t, tuple(float(v) for v in line.split()[1:])))
        del self.sent_setpoints[:-1000]

    async def _program_poll(self) -> None:
        """The measure while the program runs: the last setpoint again (the arm goes on where
        it was going), or its hold again when held (the arm stays at rest)."""
        assert self._link is not None
        if self._halted or self._sent_q is None:
            reply = await self._link.exchange(
                STREAM_HOLD, self._program_reply, timeout_s=self.settings.command_timeout_s
            )
            self._take_program_reply(reply)
        else:
            await self._stream_setpoint(self._sent_q)

    def _take_program_reply(self, reply: Reply) -> None:
        if reply.error is not None:
            # the program refused the setpoint or the controller stopped (power lost, E-stop)
            raise VPlusReplyError(f"streaming program: {reply.error}")
        self._set_measured(np.radians(parse_stream_joints(reply.lines[-1])))

    async def _boot(self) -> None:
        s = self.settings
        if self._link is None or not self._link.is_open:
            self._link = VPlusLink(s.device, s.baud, on_stray=self._stray_from_thread)
            self._say("info", f"V+ link: opening {s.device} at {s.baud} baud 8N1")
            await asyncio.get_running_loop().run_in_executor(None, self._link.open)
        link = self._link
        for attempt in range(1, s.wake_tries + 1):
            try:
                await link.run("", timeout_s=s.command_timeout_s)
                break
            except LinkError as exc:
                if attempt == s.wake_tries:
                    raise RobotLinkError(
                        f"no prompt from the controller after {attempt} tries ({exc.reason})"
                    ) from None
                self._say("warning", f"V+ link: no prompt yet (try {attempt}): {exc.reason}")
        self._say("info", "V+ link: prompt received")
        await self._poll()
        reply = await self._checked("en po", timeout_s=s.power_timeout_s)
        for line in reply.lines:
            self._say("info", f"V+ controller: {line}")
        self._say("info", "V+ controller: power on")
        if not await self._probe_calibrated():
            self._say("info", "V+ controller: not calibrated, calibrating (the arm moves)")
            await self._checked(
                "calibrate", timeout_s=s.calibrate_timeout_s, answer=s.calibrate_answer
            )
            if not await self._probe_calibrated():
                raise RobotLinkError("the controller still refuses motion after calibrate")
            self._say("info", "V+ controller: calibrated")
        await self._checked(f"speed {s.speed_percent:.3f}", timeout_s=s.command_timeout_s)
        self._say("info", f"V+ controller: monitor speed {s.speed_percent:g}%")

    async def _probe_calibrated(self) -> bool:
        """A zero-length joint move to where the arm is: refused before calibration."""
        assert self._link is not None
        here = np.degrees(self._measured.q)
        replies = [
            await self._link.run(c, timeout_s=self.settings.command_timeout_s)
            for c in joint_move_commands(here.tolist())
        ]
        error = next((r.error for r in replies if r.error), None)
        if error is None:
            return True
        if self.settings.not_calibrated_text.lower() in error.lower():
            return False
        raise RobotLinkError(f"the controller refuses motion: {error}")

    async def _checked(self, command: str, *, timeout_s: float, answer: str | None = None) -> Reply:
        assert self._link is not None
        reply = await self._link.run(command, timeout_s=timeout_s, answer=answer)
        if reply.error is not None:
            raise RobotLinkError(f"{command!r} refused: {reply.error}")
        if reply.question is not None:
            raise RobotLinkError(f"{command!r} asked {reply.question!r} and got no answer")
        return reply

    async def _poll(self) -> None:
        assert self._link is not None
        reply = await self._link.run("where", timeout_s=self.settings.command_timeout_s)
        if reply.error is not None:
            raise VPlusReplyError(f"'where' refused: {reply.error}")
        where = parse_where(reply.lines)
        self._set_measured(np.radians(np.asarray(where.joints_deg, dtype=float)))
        self.polls += 1

    def _set_measured(self, q: np.ndarray) -> None:
        now = self._clock.now()
        previous = self._measured
        dt = now - previous.t
        v = (q - previous.q) / dt if dt > 0 else np.zeros(6)
        self._measured = JointState(now, q, v, np.zeros(6))

    async def _drive(self) -> None:
        """Send move orders and streamed setpoints, and poll ``where``, until cancelled."""
        s = self.settings
        next_poll = self._clock.now()
        while True:
            timeout = max(0.0, next_poll - self._clock.now())
            with contextlib.suppress(TimeoutError):
                await asyncio.wait_for(self._wake.wait(), timeout)
            self._wake.clear()
            try:
                if self._order is not None:
                    target, cartesian = self._order
                    self._order = None
                    if self._in_program:
                        await self._leave_program()  # a move order runs as a monitor move
                    await self._send_move(target, cartesian)
                elif self._should_stream():
                    assert self._latest is not None
                    self._last_stream_t = self._clock.now()
                    if self.streams:
                        await self._stream_setpoint(self._latest.q)
                        next_poll = self._clock.now() + s.poll_period_s  # the reply measured
                    else:
                        await self._send_move(self._latest.q, False)
                if self._clock.now() >= next_poll:
                    if self._in_program:
                        await self._program_poll()
                    else:
                        await self._poll()
                    next_poll = self._clock.now() + s.poll_period_s
                    if self._in_order and self._order is None and self._arrived():
                        self._in_order = False
            except CommandDropped:
                continue  # a stop went ahead of it: nothing to report
            except LinkError as exc:
                self._link_failed(exc)
                return
            except VPlusReplyError as exc:
                self._link_failed(exc)
                return

    def _should_stream(self) -> bool:
        if self._in_order or self._halted or self._latest is None:
            return False
        if self._clock.now() - self._last_stream_t < self.stream_period:
            return False
        q = self._latest.q
        return self._sent_q is None or bool(
            np.max(np.abs(q - self._sent_q)) > _RESEND_TOLERANCE_RAD
        )

    def _arrived(self) -> bool:
        return self._sent_q is not None and bool(
            np.max(np.abs(self._measured.q - self._sent_q)) < math.radians(0.05)
        )

    async def _send_move(self, target_rad: np.ndarray, cartesian: bool) -> None:
        """One controller move, after the project's own range check; a ``*`` reply abandons it."""
        assert self._link is not None
        q = np.asarray(target_rad, dtype=float)
        outside = (q < self._q_min - RANGE_TOLERANCE_RAD) | (q > self._q_max + RANGE_TOLERANCE_RAD)
        if q.shape != (6,) or not np.all(np.isfinite(q)) or np.any(outside):
            self.moves_failed += 1
            self._say("error", f"V+ move not sent: target outside the joint ranges {q!r}")
            return
        if cartesian:
            pose = self._model.fk(q)
            xyz_mm = (pose.position_m * 1000.0).tolist()
            ypr_deg = np.degrees(matrix_to_zyz(pose.rotation)).tolist()
            commands = cartesian_move_commands(xyz_mm, ypr_deg)
        else:
            commands = joint_move_commands(np.degrees(q).tolist())
        for text in commands:
            reply = await self._link.run(
                text, timeout_s=self.settings.command_timeout_s, droppable=True
            )
            if reply.error is not None:
                self.moves_failed += 1
                self._in_order = False
                self._halted = True  # nothing more is sent until the operator clears holds
                self._say("error", f"V+ move abandoned: {text!r} refused: {reply.error}")
                return
        self._sent_q = q.copy()
        self.moves_sent += 1

    def _link_failed(self, exc: Exception) -> None:
        self._set_fault(f"V+ link failed: {exc}")

    def _set_fault(self, reason: str) -> None:
        self._status = RX90_STAT_FAULT
        self._fault = reason
        self._measured = JointState.at_rest(self._clock.now(), self._measured.q)
        self._say("error", reason)

    def _stray_from_thread(self, line: str) -> None:
        loop = self._loop
        if loop is not None:
            with contextlib.suppress(RuntimeError):
                loop.call_soon_threadsafe(self._stray, line)

    def _stray(self, line: str) -> None:
        """Output nobody asked for: an error line means the controller stopped the arm."""
        if line.startswith("*"):
            if self._status == RX90_STAT_ON:
                self._set_fault(f"V+ controller reports: {line}")
                task, self._task = self._task, None
                if task is not None:
                    task.cancel()
            else:
                self._say("warning", f"V+ controller: {line}")
        else:
            self._say("info", f"V+ controller: {line}")

    async def _stop_task(self) -> None:
        task, self._task = self._task, None
        if task is not None:
            task.cancel()
            await asyncio.gather(task, return_exceptions=True)

    async def _close_link(self) -> None:
        link, self._link = self._link, None
        if link is not None:
            await asyncio.get_running_loop().run_in_executor(None, link.close)

    def _say(self, level: str, message: str) -> None:
        getattr(log, "warning" if level == "warning" else level)("%s", message)
        if self._report_cb is not None:
            try:
                self._report_cb(level, message)
            except Exception:  # the operator's display must not break the link
                log.exception("robot report failed")
