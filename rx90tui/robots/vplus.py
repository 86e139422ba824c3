"""The real RX90 through its V+ monitor terminal: a :class:`~rx90tui.arm.robot.Robot`.

The terminal, as the real controller behaves (see :mod:`rx90tui.robots.vplus_link`): ``do
move`` returns its prompt when the motion is done, and until then only Ctrl-C is read. A
serial line cannot take the motion controller's 250 setpoints a second either (9600 baud is
about 960 characters a second), so this backend adapts:

- **Move orders are run by the controller** (``executes_moves``). The motion controller hands
  the accepted order (already checked and planned by the project: ranges, VMAX, the path) to
  :meth:`VPlusRobot.move_order`; the backend checks the target against the joint ranges once
  more and sends **one** ``do set #rxj = #PPOINT(…)`` + ``do move #rxj`` (joints) or ``do set
  rxp = trans(…)`` + ``do moves rxp`` (a straight line). The reply's deadline comes from the
  move: the time the controller needs at its monitor speed for the largest joint travel, times
  ``move_timeout_margin``, plus ``command_timeout_s``; it is logged with the move. While the
  move runs the terminal is busy: no ``where`` is sent and the measured joints are the last
  read (:attr:`measure_note` says so). At the prompt, ``where`` is read: at the target within
  ``arrival_tolerance_deg`` the move is *finished*, with the controller's real duration
  (prompt time minus send time); otherwise it is *not reached*, a fault. A reply that is
  neither empty nor the echo, or a ``*`` error, is a refusal: a fault with the controller's
  text. Nothing more is sent for that order. The requested duration (``tps``) is **not**
  applied: the controller runs its own profile at ``speed N``; the outcome line says so.
- **Teleoperation** (setpoints outside a move order), ``[robot] teleop``:

  - ``"moves"``: the latest setpoint becomes a joint move at most every ``stream_period_s``
    and only while the link is idle; the arm stops at each (no blending).
  - ``"stream"``: the shipped V+ program (``rx90tui/data/rx90stream.v2``) takes ``S j1 … j6``
    lines, one in flight at a time, at most one per
    :func:`~rx90tui.robots.vplus_protocol.stream_period_s`, each clamped by
    :class:`~rx90tui.robots.limits.SetpointLimiter` (ranges, VMAX); its ``J`` replies are
    the measure. A move order leaves the program (``Q``) and runs as a monitor move.
- **Stop** (:meth:`halt`, latched; :meth:`stop_move`, the clutch or a newer order): Ctrl-C is
  written to the port at once, bypassing every queue, while a move is in flight; the queued
  motion is dropped; then the prompt (within ``command_timeout_s``), ``abort``, and ``where``
  (where the arm stopped). In the streaming program the stop is its hold, ``H``. After
  :meth:`halt`, setpoints are ignored until :meth:`resume`.
- **Faults**: a reply not finished by its deadline, a failed port, a refused or unreached
  move, an unsolicited ``*`` line (an E-stop) → ``status`` FAULT with the reason (the daemon
  latches ``robot_link``; clearing it with ``RobotRX90`` = 1 boots the link again). A move in
  flight ends *aborted by the fault*.

Power: ``connect`` (only when ``RobotRX90`` = 1; one at a time) wakes the terminal, reads
``where``, sets the controller's TOOL to the project's ``[arm]`` tool and reads it back,
sends ``en po`` (the controller asks for HIGH POWER), probes calibration with a zero-length
move and runs ``calibrate`` (answering its question) when V+ refuses it for want of
calibration, then sets ``speed``. ``disconnect`` sends ``dis po``.

Joints rad (user convention = the V+ convention by default) at this interface, degrees on the
wire; times in seconds of the daemon's clock (the link's own timeouts are wall-clock).
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import math
import threading
from collections.abc import Callable

import numpy as np

from rx90tui.arm.model import ArmModel
from rx90tui.arm.robot import (
    JointState,
    MoveRefused,
    MoveRequest,
    MoveResult,
    MoveResultKind,
    RobotBase,
    RobotStatus,
)
from rx90tui.arm.rotations import matrix_to_zyz, rpy_to_matrix, zyz_to_matrix
from rx90tui.arm.settings import ArmSettings
from rx90tui.arm.trajectory import RANGE_TOLERANCE_RAD, JointLimits
from rx90tui.clock import Clock
from rx90tui.robots.errors import RobotLinkError, describe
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
    parse_listl,
    parse_stream_joints,
    parse_where,
    stream_period_s,
    stream_setpoint_line,
    tool_commands,
)
from rx90tui.tasks import spawn, wait_event
from rx90tui.workers import call_soon_guarded

log = logging.getLogger(__name__)

Report = Callable[[str, str], None]  # (level "info"/"warning"/"error", message)

#: A streamed setpoint this close (rad) to the last one sent is not sent again.
_RESEND_TOLERANCE_RAD = math.radians(0.01)
#: A smooth move's peak speed over its mean speed (a cosine profile: π/2; a trapezoid with
#: short ramps is less): the time estimate at the monitor speed uses it.
_PROFILE_PEAK_RATIO = math.pi / 2
#: The tool read back must match what was set within this (mm, degrees).
_TOOL_TOLERANCE = 0.01

__all__ = ["RobotLinkError", "VPlusRobot"]


class _Refused(Exception):
    """The controller refused a motion command (its text is the message)."""


class VPlusRobot(RobotBase):
    """See the module docstring."""

    powers_on_request = True
    executes_moves = True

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
        self._vmax = arm.vmax_rad_s
        self._status = RobotStatus.OFF
        self._fault: str | None = None
        super().__init__(JointState.at_rest(clock.now(), arm.start_pose_rad))
        self._latest: JointState | None = None  # the latest setpoint taken
        self._sent_q: np.ndarray | None = None  # the last target sent to the controller
        self._last_stream_t = -math.inf
        self._order: MoveRequest | None = None  # a move order waiting to be sent
        self._moving: MoveRequest | None = None  # a move being sent or run
        self._moving_since = 0.0
        self._moving_stop: MoveResultKind | None = None  # why the move in flight was stopped
        self._results: list[MoveResult] = []
        self._unacked = False  # a result the motion controller has not taken yet
        # The control thread takes the results (and commands) while the loop adds them.
        self._results_lock = threading.Lock()
        self._taken = 0  # how many times results were taken: a setpoint's epoch
        self._loop_thread: int | None = None
        self._halted = False
        self._wake = asyncio.Event()
        self._task: asyncio.Task | None = None
        self._tasks: set[asyncio.Task] = set()
        self._loop: asyncio.AbstractEventLoop | None = None
        self._boot_lock = asyncio.Lock()
        self.boots = 0
        self.moves_sent = 0
        self.moves_failed = 0
        self.polls = 0
        self._limiter = SetpointLimiter(JointLimits.from_settings(arm))
        self._in_program = False  # the streaming program owns the terminal
        self.setpoints_streamed = 0
        #: the last 1000 setpoints streamed: (clock s, six joints in degrees as sent)
        self.sent_setpoints: list[tuple[float, tuple[float, ...]]] = []
        #: the moves run: (label, deadline s, the controller's duration s or None)
        self.move_log: list[tuple[str, float, float | None]] = []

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

    # --- the Robot interface (status, fault, measured: RobotBase) ----------------------
    @property
    def measure_note(self) -> str | None:
        moving = self._moving or self._order  # sent, or about to be: no poll until it ends
        if moving is None:
            return None
        age = self._clock.now() - self._measured.t
        return (
            f"joints as measured {age:.1f} s ago, before {moving.label}: the V+ terminal "
            "reads nothing until the move ends"
        )

    @property
    def stop_settle_s(self) -> float:
        # the prompt after Ctrl-C, then abort and where: each within the command timeout
        return 3.0 * self.settings.command_timeout_s

    def command(self, setpoint: JointState) -> None:
        """Keep the latest setpoint (never blocks); the drive task decides what is sent.

        Called from the control thread: the setpoint is handed to the loop with the epoch of
        the results taken so far. One that arrives after a later result was taken is from
        before the controller's move ended (its target, say) and is dropped: following it
        would replay the move."""
        epoch = self._taken
        loop = self._loop
        if loop is not None and threading.get_ident() != self._loop_thread:
            call_soon_guarded(loop, self._command, setpoint, epoch)
        else:
            self._command(setpoint, epoch)

    def _command(self, setpoint: JointState, epoch: int) -> None:
        if self._status != RobotStatus.ON or epoch != self._taken:
            return
        if self._moving is not None or self._order is not None or self._unacked:
            # a move order runs, or its end is not yet taken by the motion controller: the
            # setpoint is the order's target, not one to follow (it would replay the order)
            self._latest = None
            return
        self._latest = setpoint
        if not self._halted:
            self._wake.set()

    def move_order(self, move: MoveRequest) -> str:
        """Queue ``move`` for the controller as one controller move (a newer order preempts
        the one in flight); what the operator is told about its timing."""
        if self._status != RobotStatus.ON:
            raise MoveRefused(f"the V+ link is not on ({self._fault or 'off'})")
        if self._halted:
            raise MoveRefused("the V+ controller is stopped: clear the holds first")
        problem = self._range_problem(move.target_rad)
        if problem:
            raise MoveRefused(problem)
        if self._order is not None:
            self._result(self._order, MoveResultKind.PREEMPTED, 0.0, "replaced before it was sent")
        link = self._link
        if self._moving is not None and link is not None:
            self._moving_stop = MoveResultKind.PREEMPTED
            link.interrupt()  # Ctrl-C: the running move ends at its prompt, then this one
        self._order = move
        self._wake.set()
        estimate, deadline, _ = self._timing(move)
        return (
            f"run by the V+ controller at monitor speed {self.settings.speed_percent:g}%, "
            f"about {estimate:.1f} s (reply deadline {deadline:.1f} s); "
            "its duration is the controller's, not tps"
        )

    def take_move_results(self) -> list[MoveResult]:
        with self._results_lock:
            results, self._results = self._results, []
            if results:
                self._unacked = False  # the motion controller now commands from the arm
                self._taken += 1
        return results

    def stop_move(self) -> None:
        """The move in flight stops now (Ctrl-C); setpoints are followed afterwards."""
        self._stop_flight(MoveResultKind.STOPPED)

    def halt(self) -> None:
        """The latched stop: Ctrl-C now, queued motion dropped; setpoints ignored until
        :meth:`resume`."""
        self._halted = True
        self._stop_flight(MoveResultKind.STOPPED)

    def resume(self) -> None:
        """The holds are cleared: setpoints are followed again, from where the arm is."""
        self._halted = False
        self._latest = None  # taken before the stop: stale, the next cycle's setpoint counts
        self._sent_q = self._measured.q.copy()
        self._limiter.reset(self._measured.q, self._clock.now())

    async def connect(self) -> None:
        """Open the link, wake it, read the state, set the tool, power on, calibrate if
        needed, set the speed; ``status`` ON on success. One at a time. Raises
        :class:`RobotLinkError` (``status`` FAULT)."""
        async with self._boot_lock:
            if self._status == RobotStatus.ON:
                return
            await self._connect()

    async def _connect(self) -> None:
        await self._stop_task()
        self._fault = None
        self._loop = asyncio.get_running_loop()
        self._loop_thread = threading.get_ident()
        self.boots += 1
        try:
            await self._boot()
        except (LinkError, VPlusReplyError, RobotLinkError) as exc:
            self._set_fault(f"connect failed: {describe(exc)}")
            await self._close_link()
            raise RobotLinkError(describe(exc)) from None
        self._halted = False
        self._order = None
        self._moving = None
        with self._results_lock:
            self._results, self._unacked = [], False
        # the arm is where the controller measured it: a setpoint there needs no move
        self._sent_q = self._measured.q.copy()
        self._in_program = False
        self._limiter.reset(self._measured.q, self._clock.now())
        self._status = RobotStatus.ON
        self._say("info", "V+ controller ready: power on, calibrated, tool and speed set")
        self._task = spawn(
            self._drive(),
            name=f"vplus drive {self.settings.device}",
            keep=self._tasks,
            logger=log,
        )
        self._status_changed()

    async def disconnect(self) -> None:
        """``dis po`` and close the link; ``status`` OFF (best effort on a dead link)."""
        await self._stop_task()
        link = self._link
        if link is not None and link.is_open:
            link.interrupt()  # a move still in flight ends now (Ctrl-C), not at its deadline
            try:
                if self._in_program:
                    await self._leave_program()
                await link.run("abort", timeout_s=self.settings.command_timeout_s, urgent=True)
                await link.run("dis po", timeout_s=self.settings.command_timeout_s)
                self._say("info", "V+ controller: power off (dis po)")
            except LinkError as exc:
                self._say("warning", f"V+ controller: power off not confirmed: {describe(exc)}")
        await self._close_link()
        for task in list(self._tasks):
            task.cancel()
        await asyncio.gather(*self._tasks, return_exceptions=True)
        changed = self._status != RobotStatus.OFF
        self._status = RobotStatus.OFF
        if changed:
            self._status_changed()

    # --- stopping --------------------------------------------------------------------
    def _stop_flight(self, kind: MoveResultKind) -> None:
        """Stop what moves now: the queued order is dropped, Ctrl-C goes out at once while a
        move is in flight, then abort (or the program's hold)."""
        pending, self._order = self._order, None
        if pending is not None:
            self._result(pending, kind, 0.0, "stopped before it was sent")
        link = self._link
        if self._status != RobotStatus.ON or link is None or not link.is_open:
            return
        if self._in_program:  # the program owns the terminal: its hold, never Ctrl-C
            link.interrupt_queued()
            spawn(self._abort(link), name="vplus hold", keep=self._tasks, logger=log)
            return
        if self._moving is not None:
            self._moving_stop = kind
            if link.interrupt():
                self._say("warning", f"V+ controller: Ctrl-C sent to stop {self._moving.label}")
            return  # the drive task reads the prompt, then abort and where
        link.interrupt()  # a teleoperation move in flight, if any
        spawn(self._abort(link), name="vplus abort", keep=self._tasks, logger=log)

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
        except (LinkError, VPlusReplyError) as exc:
            self._link_failed(exc)

    # --- the streaming program ---------------------------------------------------------
    def _program_reply(self, line: str) -> bool:
        return line.startswith(STREAM_JOINTS + " ") or line.startswith("*")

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

    # --- boot ------------------------------------------------------------------------
    async def _boot(self) -> None:
        s = self.settings
        if self._link is None or not self._link.is_open:
            self._link = VPlusLink(
                s.device,
                s.baud,
                on_stray=self._stray_from_thread,
                interrupt_timeout_s=s.command_timeout_s,
            )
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
        await self._set_tool()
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

    async def _set_tool(self) -> None:
        """The controller's TOOL := the project's ``[arm]`` tool, read back with LISTL, so a
        ``trans()`` target and ``where``'s pose mean what the model means."""
        arm = self._arm
        xyz_mm = [v * 1000.0 for v in arm.tool_xyz_m]
        ypr_deg = np.degrees(matrix_to_zyz(rpy_to_matrix(*arm.tool_rpy_rad))).tolist()
        set_var, use, read = tool_commands(xyz_mm, ypr_deg)
        timeout = self.settings.command_timeout_s
        for command in (set_var, use):
            reply = await self._checked(command, timeout_s=timeout)
            if reply.lines:
                raise RobotLinkError(f"{command!r} answered {' | '.join(reply.lines)!r}")
        got = parse_listl((await self._checked(read, timeout_s=timeout)).lines)
        wanted = [*xyz_mm, *ypr_deg]
        if _transform_error(got, wanted) > _TOOL_TOLERANCE:
            raise RobotLinkError(f"the controller's tool reads {got}, not the {wanted} set")
        self._say(
            "info", f"V+ controller: tool set to trans({', '.join(f'{v:g}' for v in wanted)})"
        )

    async def _probe_calibrated(self) -> bool:
        """A zero-length joint move to where the arm is: refused before calibration."""
        assert self._link is not None
        here = np.degrees(self._measured.q)
        for command in joint_move_commands(here.tolist()):
            reply = await self._link.run(command, timeout_s=self.settings.command_timeout_s)
            if reply.error is not None:
                if self.settings.not_calibrated_text.lower() in reply.error.lower():
                    return False
                raise RobotLinkError(f"the controller refuses motion: {reply.error}")
            if reply.lines:
                raise RobotLinkError(
                    f"{command!r} answered {' | '.join(reply.lines)!r} (no '*'): "
                    "the controller did not take it"
                )
        return True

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
        # a reading after a move is not a speed sample: the arm is at rest at the prompt
        v = (q - previous.q) / dt if dt > 0 and self._moving is None else np.zeros(6)
        self._measured = JointState(now, q, v, np.zeros(6))

    # --- the drive task --------------------------------------------------------------
    async def _drive(self) -> None:
        """Send move orders and streamed setpoints, and poll ``where``, until cancelled."""
        s = self.settings
        next_poll = self._clock.now()
        while True:
            timeout = max(0.0, next_poll - self._clock.now())
            await wait_event(self._wake, timeout)
            self._wake.clear()
            try:
                if self._order is not None:
                    move, self._order = self._order, None
                    if self._in_program:
                        await self._leave_program()  # a move order runs as a monitor move
                    await self._run_move(move)
                    next_poll = self._clock.now() + s.poll_period_s  # `where` was just read
                elif self._should_stream():
                    assert self._latest is not None
                    self._last_stream_t = self._clock.now()
                    if self.streams:
                        await self._stream_setpoint(self._latest.q)
                        next_poll = self._clock.now() + s.poll_period_s  # the reply measured
                    else:
                        q = self._latest.q
                        await self._run_move(
                            MoveRequest(None, q, False, np.abs(q - self._start_q()))
                        )
                        next_poll = self._clock.now() + s.poll_period_s
                if self._clock.now() >= next_poll:
                    if self._in_program:
                        await self._program_poll()
                    else:
                        await self._poll()
                    next_poll = self._clock.now() + s.poll_period_s
            except CommandDropped:
                continue  # a stop went ahead of it: nothing to report
            except (LinkError, VPlusReplyError) as exc:
                self._link_failed(exc)
                return

    def _should_stream(self) -> bool:
        if self._halted or self._latest is None:
            return False
        if self._clock.now() - self._last_stream_t < self.stream_period:
            return False
        q = self._latest.q
        return self._sent_q is None or bool(
            np.max(np.abs(q - self._sent_q)) > _RESEND_TOLERANCE_RAD
        )

    def _start_q(self) -> np.ndarray:
        return self._sent_q if self._sent_q is not None else self._measured.q

    def _range_problem(self, q: np.ndarray) -> str | None:
        outside = (q < self._q_min - RANGE_TOLERANCE_RAD) | (q > self._q_max + RANGE_TOLERANCE_RAD)
        if q.shape != (6,) or not np.all(np.isfinite(q)) or np.any(outside):
            return f"target outside the joint ranges: {np.degrees(q).round(3).tolist()}°"
        return None

    def _timing(self, move: MoveRequest) -> tuple[float, float, str]:
        """(the controller's time at its monitor speed, the reply deadline, why) for ``move``."""
        s = self.settings
        speed = self._vmax * (s.speed_percent / 100.0)
        times = np.abs(move.travel_rad) / speed * _PROFILE_PEAK_RATIO
        j = int(np.argmax(times))
        estimate = float(times[j])
        deadline = estimate * s.move_timeout_margin + s.command_timeout_s
        why = (
            f"J{j + 1} travels {math.degrees(move.travel_rad[j]):.1f}° at "
            f"{s.speed_percent:g}% of its VMAX: about {estimate:.2f} s, × "
            f"{s.move_timeout_margin:g} + {s.command_timeout_s:g} s"
        )
        return estimate, deadline, why

    def _commands(self, move: MoveRequest) -> list[str]:
        q = move.target_rad
        if move.cartesian:
            pose = self._model.fk(q)
            xyz_mm = (pose.position_m * 1000.0).tolist()
            ypr_deg = np.degrees(matrix_to_zyz(pose.rotation)).tolist()
            return cartesian_move_commands(xyz_mm, ypr_deg)
        return joint_move_commands(np.degrees(q).tolist())

    async def _run_move(self, move: MoveRequest) -> None:
        """One controller move, start to end (see the module docstring). Raises LinkError /
        VPlusReplyError when the link fails (the move then ends aborted by the fault)."""
        assert self._link is not None
        link = self._link
        problem = self._range_problem(move.target_rad)
        if problem:
            self.moves_failed += 1
            self._result(move, MoveResultKind.REFUSED, 0.0, f"not sent: {problem}")
            self._set_fault(f"V+ {move.label} not sent: {problem}")
            return
        set_command, move_command = self._commands(move)
        self._moving, self._moving_stop = move, None
        self._moving_since = self._clock.now()
        try:
            reply = await link.run(
                set_command, timeout_s=self.settings.command_timeout_s, droppable=True
            )
            self._check_motion_reply(reply)
            estimate, deadline, why = self._timing(move)
            self._say(
                "info",
                f"V+ {move.label}: {move_command!r} sent; reply deadline {deadline:.1f} s ({why})",
            )
            reply = await link.run(move_command, timeout_s=deadline, droppable=True)
            took = reply.elapsed_s  # the send to the prompt, timed where the line is read
            self.moves_sent += 1
            if reply.interrupted or self._moving_stop is not None:
                await self._after_stop(move, reply, took)
                return
            self._check_motion_reply(reply)
            self._moving = None
            await self._poll()
            self._arrived(move, took, deadline)
        except CommandDropped:
            self._result(
                move,
                self._moving_stop or MoveResultKind.STOPPED,
                0.0,
                "stopped before the controller moved",
            )
        except _Refused as refusal:
            self.moves_failed += 1
            text = str(refusal)
            self._result(move, MoveResultKind.REFUSED, self._clock.now() - self._moving_since, text)
            self._moving = None  # reported: the fault below ends nothing more
            self._set_fault(f"V+ controller refused {move.label}: {text}")
        finally:
            self._moving = None
            self._moving_stop = None

    def _check_motion_reply(self, reply: Reply) -> None:
        """A motion command's reply is empty (or the echo): anything else is a refusal."""
        if reply.error is not None:
            raise _Refused(f"{reply.command!r}: {reply.error}")
        if reply.lines or reply.question is not None:
            text = " | ".join([*reply.lines, *([reply.question] if reply.question else [])])
            self._say(
                "warning",
                f"V+ controller answered {reply.command!r} with {text!r} and no '*': "
                "taken as a refusal",
            )
            raise _Refused(f"{reply.command!r} answered {text!r}")

    async def _after_stop(self, move: MoveRequest, reply: Reply, took: float) -> None:
        """Ctrl-C ended the move: the prompt came; abort, then where the arm stopped."""
        assert self._link is not None
        kind = self._moving_stop or MoveResultKind.STOPPED
        if reply.lines or reply.error:
            self._say("info", f"V+ controller after Ctrl-C: {' | '.join(reply.lines)}")
        await self._link.run("abort", timeout_s=self.settings.command_timeout_s, urgent=True)
        self._moving = None
        await self._poll()
        here = np.degrees(self._measured.q).round(3).tolist()
        self._result(move, kind, took, f"stopped after {took:.2f} s at {here}°")
        self._sent_q = self._measured.q.copy()
        self._say("warning", f"V+ {move.label} {kind.value} after {took:.2f} s at {here}°")

    def _arrived(self, move: MoveRequest, took: float, deadline: float) -> None:
        error = np.degrees(np.abs(self._measured.q - move.target_rad))
        self.move_log.append((move.label, deadline, took))
        del self.move_log[:-100]
        worst = int(np.argmax(error))
        if error[worst] > self.settings.arrival_tolerance_deg:
            self.moves_failed += 1
            text = (
                f"the prompt came after {took:.2f} s but `where` reads J{worst + 1} "
                f"{error[worst]:.3f}° from the target (tolerance "
                f"{self.settings.arrival_tolerance_deg:g}°)"
            )
            self._result(move, MoveResultKind.NOT_REACHED, took, text)
            self._set_fault(f"V+ {move.label} not reached: {text}")
            return
        self._sent_q = move.target_rad.copy()
        self._result(move, MoveResultKind.FINISHED, took, f"the controller took {took:.2f} s")
        self._say("info", f"V+ {move.label} finished: the controller took {took:.2f} s")

    def _result(self, move: MoveRequest, kind: MoveResultKind, took: float, detail: str) -> None:
        if move.move_id is not None:
            with self._results_lock:
                self._results.append(MoveResult(move.move_id, kind, float(took), detail))
                self._unacked = True
            self._latest = None

    # --- faults ----------------------------------------------------------------------
    def _link_failed(self, exc: Exception) -> None:
        self._set_fault(f"V+ link failed: {describe(exc)}")

    def _set_fault(self, reason: str) -> None:
        for move in (self._moving, self._order):
            if move is not None:
                self._result(
                    move, MoveResultKind.FAULT, self._clock.now() - self._moving_since, reason
                )
        self._moving = self._order = None
        changed = self._status != RobotStatus.FAULT
        self._status = RobotStatus.FAULT
        self._fault = reason
        self._measured = JointState.at_rest(self._clock.now(), self._measured.q)
        self._say("error", reason)
        if changed:
            self._status_changed()

    def _stray_from_thread(self, line: str) -> None:
        loop = self._loop
        if loop is not None:
            with contextlib.suppress(RuntimeError):
                loop.call_soon_threadsafe(self._stray, line)

    def _stray(self, line: str) -> None:
        """Output nobody asked for: an error line means the controller stopped the arm."""
        if line.startswith("*"):
            if self._status == RobotStatus.ON:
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


def _transform_error(got: tuple[float, ...], wanted: list[float]) -> float:
    """The larger of the position error (mm) and the rotation error (degrees) between two
    ``trans`` values (Z-Y-Z angles compared as rotations: V+ may print another triple)."""
    position = max(abs(g - w) for g, w in zip(got[:3], wanted[:3], strict=True))
    r_got = zyz_to_matrix(*np.radians(got[3:]))
    r_wanted = zyz_to_matrix(*np.radians(wanted[3:]))
    cos = (np.trace(r_got.T @ r_wanted) - 1.0) / 2.0
    return max(position, math.degrees(math.acos(min(1.0, max(-1.0, cos)))))
