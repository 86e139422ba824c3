"""The simulated arm: the embedded default backend of the :class:`~rx90tui.arm.robot.Robot`
interface.

Its measured joints follow the commanded setpoints — exactly (ideal tracking), or through a
first-order lag of time constant ``lag_s`` — starting at the configured start pose. Like a
real controller it is also a safety net: a setpoint outside a joint range, or one implying a
speed above VMAX (by its own velocity or by the distance from the previous setpoint), puts it
in fault (``RX90_Stat`` = -1); it then keeps its last position and ignores setpoints until it
is reconnected. The motion controller never sends such setpoints: the fault exists to be seen
if it ever does.

Thread-safe: the motion controller commands it from its control thread while the daemon's
loop powers it on and off and reads it (one lock around its state).
"""

from __future__ import annotations

import math
import threading

import numpy as np

from rx90tui.arm.robot import RX90_STAT_FAULT, RX90_STAT_OFF, RX90_STAT_ON, JointState, RobotBase
from rx90tui.arm.settings import ArmSettings
from rx90tui.arm.trajectory import RANGE_TOLERANCE_RAD
from rx90tui.clock import Clock

# Relative slack on the speed check: round-off of a profile that runs exactly at VMAX.
_SPEED_TOLERANCE = 1e-6


class SimulatedArm(RobotBase):
    """A simulated RX90 on the daemon's clock. Joints rad (user convention), times s."""

    def __init__(
        self, settings: ArmSettings, clock: Clock, lag_s: float = 0.0, name: str = "simulated RX90"
    ) -> None:
        if not math.isfinite(lag_s) or lag_s < 0.0:
            raise ValueError(f"lag must be a non-negative number of seconds, got {lag_s}")
        self.name = name
        self._lock = threading.Lock()
        self._clock = clock
        self._lag_s = float(lag_s)
        self._q_min = settings.q_min_rad
        self._q_max = settings.q_max_rad
        self._vmax = settings.vmax_rad_s
        # The same limits as floats, for the check of every setpoint (on the control thread)
        self._limit_floats = (
            [lo - RANGE_TOLERANCE_RAD for lo in self._q_min.tolist()],
            [hi + RANGE_TOLERANCE_RAD for hi in self._q_max.tolist()],
            self._vmax.tolist(),
            (self._vmax * (1.0 + _SPEED_TOLERANCE)).tolist(),
        )
        self._status = RX90_STAT_OFF
        self._fault: str | None = None
        now = clock.now()
        super().__init__(JointState.at_rest(now, settings.start_pose_rad))
        self._last_setpoint = self._measured
        self.commands_taken = 0
        self.commands_ignored = 0

    async def connect(self) -> None:
        """Power on; clears a fault. The arm stays where it is."""
        with self._lock:
            now = self._clock.now()
            self._measured = JointState.at_rest(now, self._measured.q)
            self._last_setpoint = self._measured
            self._fault = None
            self._status = RX90_STAT_ON

    async def disconnect(self) -> None:
        """Power off; the arm stays where it is."""
        with self._lock:
            self._measured = JointState.at_rest(self._clock.now(), self._measured.q)
            self._status = RX90_STAT_OFF

    def measured(self) -> JointState:
        with self._lock:
            if self._lag_s > 0.0 and self._status == RX90_STAT_ON:
                self._track(self._clock.now())
            return self._measured

    def command(self, setpoint: JointState) -> None:
        """Follow ``setpoint`` (ignored while off or in fault; faults if unsafe)."""
        with self._lock:
            self._command(setpoint)

    def _command(self, setpoint: JointState) -> None:
        if self._status != RX90_STAT_ON:
            self.commands_ignored += 1
            return
        problem = self._check(setpoint)
        if problem is not None:
            self._fault = problem
            self._status = RX90_STAT_FAULT
            self._measured = JointState.at_rest(self._clock.now(), self._measured.q)
            self.commands_ignored += 1
            return
        self.commands_taken += 1
        if self._lag_s > 0.0:
            self._track(setpoint.t)
        else:
            self._measured = JointState(
                setpoint.t, setpoint.q.copy(), setpoint.v.copy(), setpoint.a.copy()
            )
        self._last_setpoint = setpoint

    def _check(self, setpoint: JointState) -> str | None:
        # Every cycle: plain floats joint by joint (numpy's reductions on six values cost
        # several times the comparisons), the same verdicts and messages.
        q_array = np.asarray(setpoint.q, dtype=float)
        v_array = np.asarray(setpoint.v, dtype=float)
        if q_array.shape != self._q_min.shape or v_array.shape != q_array.shape:
            return f"setpoint of the wrong shape {q_array.shape}"
        q, v = q_array.tolist(), v_array.tolist()
        if not (all(map(math.isfinite, q + v)) and math.isfinite(setpoint.t)):
            return "setpoint with a value that is not finite"
        lowest, highest, vmax, limit = self._limit_floats
        for j, x in enumerate(q):
            if x < lowest[j] or x > highest[j]:
                return f"setpoint outside the joint range: J{j + 1} = {math.degrees(x):.3f}°"
        if any(abs(x) > m for x, m in zip(v, limit, strict=True)):
            ratios = [abs(x) / m for x, m in zip(v, vmax, strict=True)]
            j = ratios.index(max(ratios))  # (the first of the largest, as np.argmax)
            return f"setpoint speed above VMAX: J{j + 1} at {math.degrees(abs(v[j])):.1f}°/s"
        dt = setpoint.t - self._last_setpoint.t
        last = np.asarray(self._last_setpoint.q, dtype=float).tolist()
        step = [abs(a - b) for a, b in zip(q, last, strict=True)]
        if dt <= 0.0:
            if any(x > RANGE_TOLERANCE_RAD for x in step):
                return "setpoint moves the arm in no time (time stamp not after the previous one)"
            return None
        if any(x > m * dt + RANGE_TOLERANCE_RAD for x, m in zip(step, limit, strict=True)):
            # (a speed limit × a vanishing dt may underflow to 0: an infinite ratio, as numpy's)
            ratios = [
                x / (m * dt) if m * dt > 0.0 else math.inf for x, m in zip(step, vmax, strict=True)
            ]
            j = ratios.index(max(ratios))
            return (
                f"setpoint implies a speed above VMAX: J{j + 1} moves "
                f"{math.degrees(step[j]):.3f}° in {dt * 1e3:.1f} ms"
            )
        return None

    def _track(self, t: float) -> None:
        """First-order lag towards the last setpoint, integrated exactly up to ``t``."""
        dt = t - self._measured.t
        if dt <= 0.0:
            return
        target = self._last_setpoint.q
        alpha = 1.0 - math.exp(-dt / self._lag_s)
        q_prev = self._measured.q
        q = q_prev + alpha * (target - q_prev)
        v = (q - q_prev) / dt
        a = (v - self._measured.v) / dt
        self._measured = JointState(t, q, v, a)
