"""The one robot interface every backend implements: the simulated arm, the V+ serial
terminal, the real-time stream. The daemon drives a :class:`Robot` and never knows which one
it is; what a backend can do is said by the interface (no attribute look-ups).

Lifecycle (as ros2_control's hardware interface): ``connect`` (configure and activate: open
the link, power, calibration) → active (``command`` every control period, ``measured``) →
``disconnect`` (deactivate and clean up: power off, close). Two ways to move:

- **setpoints** (every backend): :meth:`Robot.command` once per control period;
- **move orders run by the controller** (:attr:`Robot.executes_moves`, the V+ terminal): the
  motion controller hands the whole order to :meth:`Robot.move_order` and the move ends when
  the controller says so (:meth:`Robot.take_move_results`), never when a local plan ends.

Joint values are in the user (V+) convention, in radians; times are seconds of the daemon's
clock (:mod:`rx90tui.clock`).
"""

from __future__ import annotations

import enum
from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np


class RobotStatus(enum.IntEnum):
    """``RX90_Stat`` (SPEC §2.1): the state of the robot link."""

    OFF = 0
    ON = 1
    FAULT = -1


#: ``RX90_Stat`` values, as plain names (the wire values of :class:`RobotStatus`).
RX90_STAT_OFF = RobotStatus.OFF
RX90_STAT_ON = RobotStatus.ON
RX90_STAT_FAULT = RobotStatus.FAULT


@dataclass(frozen=True)
class JointState:
    """The arm's joints at one instant.

    ``t``: clock seconds; ``q`` rad; ``v`` rad/s; ``a`` rad/s² (six values each).
    """

    t: float
    q: np.ndarray
    v: np.ndarray
    a: np.ndarray

    @classmethod
    def at_rest(cls, t: float, q_rad: np.ndarray) -> JointState:
        """Still at ``q_rad`` (zero speed and acceleration) at time ``t``."""
        q = np.array(q_rad, dtype=float)
        return cls(t, q, np.zeros_like(q), np.zeros_like(q))


@dataclass(frozen=True, eq=False)
class MoveRequest:
    """One move for a controller that runs moves itself: ``move_id`` (None: a teleoperation
    move, reported to nobody), the target (rad), a straight line or not, and each joint's
    travel along the planned path (rad, ≥ 0: what the controller's time depends on)."""

    move_id: int | None
    target_rad: np.ndarray
    cartesian: bool
    travel_rad: np.ndarray

    @property
    def label(self) -> str:
        return "teleoperation move" if self.move_id is None else f"move #{self.move_id}"


class MoveRefused(Exception):
    """The backend cannot take this move order now (the reason is the message)."""


class MoveResultKind(enum.Enum):
    """How a move order run by the controller ended, as the controller told it."""

    FINISHED = "finished"  # its prompt came and `where` read the target
    STOPPED = "stopped"  # stopped on request (Ctrl-C, then abort): the arm is where it stopped
    PREEMPTED = "preempted"  # stopped for a newer order
    NOT_REACHED = "not reached"  # the prompt came but `where` is not at the target: a fault
    REFUSED = "refused"  # the controller refused it (a `*` or unexpected reply): a fault
    FAULT = "aborted by the fault"  # the link failed while it ran


@dataclass(frozen=True)
class MoveResult:
    """The end of move order ``move_id`` on the controller: ``duration_s`` is the
    controller's real time (its prompt's arrival minus the send), ``detail`` says why."""

    move_id: int
    kind: MoveResultKind
    duration_s: float
    detail: str = ""


@runtime_checkable
class Robot(Protocol):
    """A six-joint arm the motion controller drives; see the module docstring."""

    name: str

    #: Arm power is switched on by :meth:`connect` and off by :meth:`disconnect` (a real
    #: arm): the daemon connects only when ``RobotRX90`` = 1 (SPEC §6).
    powers_on_request: bool

    #: Move orders are run by the controller (:meth:`move_order`), not as setpoints.
    executes_moves: bool

    async def connect(self) -> None:
        """Power on / open the link; ``status`` becomes ON on success, FAULT on failure."""
        ...

    async def disconnect(self) -> None:
        """Power off / close the link; ``status`` becomes OFF."""
        ...

    def command(self, setpoint: JointState) -> None:
        """Take the setpoint for this control period; must not block."""
        ...

    def measured(self) -> JointState:
        """The latest measured joints."""
        ...

    @property
    def measure_note(self) -> str | None:
        """Why :meth:`measured` is not live (e.g. the terminal is busy with a move), else None."""
        ...

    @property
    def status(self) -> RobotStatus:
        """``RX90_Stat``: OFF, ON, FAULT."""
        ...

    @property
    def fault(self) -> str | None:
        """Why the robot is in fault (``status`` FAULT), else None."""
        ...

    def move_order(self, request: MoveRequest) -> str:
        """Run this accepted move order on the controller (``executes_moves`` only); returns
        what the operator is told about its timing. Raises :class:`MoveRefused`."""
        ...

    def take_move_results(self) -> list[MoveResult]:
        """The move orders that ended since the last call (``executes_moves`` only)."""
        ...

    def stop_move(self) -> None:
        """Stop the move order in flight now (the clutch, a newer order); setpoints are still
        followed afterwards. Never blocks."""
        ...

    def halt(self) -> None:
        """A latched stop: stop whatever runs now, ignore setpoints until :meth:`resume`."""
        ...

    def resume(self) -> None:
        """The latched holds are cleared: follow setpoints again from where the arm is."""
        ...

    @property
    def stop_settle_s(self) -> float:
        """How long the controller may take to report a stopped move (s; 0: at once)."""
        ...

    def on_status_change(self, callback: Callable[[], None]) -> None:
        """Call ``callback()`` (on the daemon's loop) whenever ``status`` changes."""
        ...


class RobotBase:
    """The defaults of :class:`Robot`: a backend that takes setpoints only, has no power of
    its own and stops by following the motion controller's braking setpoints."""

    name = "robot"
    powers_on_request = False
    executes_moves = False
    _status_callbacks: list[Callable[[], None]]
    _status: RobotStatus = RobotStatus.OFF
    _fault: str | None = None
    _measured: JointState

    @property
    def status(self) -> RobotStatus:
        return RobotStatus(self._status)

    @property
    def fault(self) -> str | None:
        return self._fault

    def measured(self) -> JointState:
        return self._measured

    @property
    def measure_note(self) -> str | None:
        return None

    def move_order(self, request: MoveRequest) -> str:
        raise MoveRefused(f"{self.name} does not run move orders itself")

    def take_move_results(self) -> list[MoveResult]:
        return []

    def stop_move(self) -> None:
        return None

    def halt(self) -> None:
        return None

    def resume(self) -> None:
        return None

    @property
    def stop_settle_s(self) -> float:
        return 0.0

    def __init__(self, measured: JointState) -> None:
        self._status_callbacks = []
        self._measured = measured

    def on_status_change(self, callback: Callable[[], None]) -> None:
        self._status_callbacks.append(callback)

    def _status_changed(self) -> None:
        for callback in self._status_callbacks:
            callback()
