"""The last check before a setpoint leaves for a real controller: inside the joint ranges and
no faster than VMAX since the previous one sent. Shared by the backends that stream setpoints
(:mod:`~rx90tui.robots.vplus` with its streaming program, :mod:`~rx90tui.robots.stream`).

The motion controller already keeps its setpoints within these limits; a backend samples them
at a lower rate, so a compliant stream never needs this. It is the safety net that makes
"nothing out of range or too fast is ever sent" true whatever produced the setpoint.

Joints rad, times s of the daemon's clock.
"""

from __future__ import annotations

import numpy as np

from rx90tui.arm.trajectory import JointLimits


class SetpointLimiter:
    """Clamp each setpoint into the ranges, and its step from the previous one sent to
    ``vmax × dt``. :attr:`clamped` counts the setpoints that had to be changed."""

    def __init__(self, limits: JointLimits) -> None:
        self.limits = limits
        self._q: np.ndarray | None = None
        self._t: float | None = None
        self.clamped = 0

    def reset(self, q_rad: np.ndarray, t: float) -> None:
        """Start from where the arm is (after connect, a hold, a move order)."""
        self._q = np.clip(np.asarray(q_rad, dtype=float), self.limits.q_min, self.limits.q_max)
        self._t = t

    def limit(self, q_rad: np.ndarray, t: float) -> np.ndarray:
        """The setpoint to send at ``t`` for the wanted ``q_rad``; it becomes the previous one.

        Non-finite values are replaced by the previous setpoint's (or refused with
        ValueError when there is none): a NaN is never sent."""
        q = np.asarray(q_rad, dtype=float)
        if q.shape != self.limits.q_min.shape:
            raise ValueError(f"{self.limits.dofs} joints expected, got shape {q.shape}")
        out = q.copy()
        bad = ~np.isfinite(out)
        if np.any(bad):
            if self._q is None:
                raise ValueError(f"a setpoint is not finite: {q!r}")
            out[bad] = self._q[bad]
        out = np.clip(out, self.limits.q_min, self.limits.q_max)
        if self._q is not None and self._t is not None:
            dt = max(0.0, t - self._t)
            step = self.limits.vmax * dt
            out = np.clip(out, self._q - step, self._q + step)
        if bad.any() or not np.array_equal(out, q):
            self.clamped += 1
        self._q, self._t = out.copy(), t
        return out
