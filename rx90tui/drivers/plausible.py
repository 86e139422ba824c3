"""What a hand holding a tracker can do, and how rejections are told (issue 18).

The trackers' wire formats carry no checksum (the Flock of Birds) or come from a fit that can
jump (the Optotrak's marker fit): a wrong pose of a few millimetres is below the daemon's jump
check (50 mm / 30°) and would be followed. Each driver rejects a pose that a hand could not
have reached from the last pose it accepted — faster than ``max_speed_m_s`` or turned faster
than ``max_turn_rad_s`` — counts the rejection and says so without flooding the log
(:class:`RejectionReport`).
"""

from __future__ import annotations

import logging
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class HandLimits:
    """The fastest a hand moves (``max_speed_m_s``, default 3 m/s) and turns
    (``max_turn_rad_s``, default 20 rad/s: a fast human gesture) between two samples;
    ``min_step_s``: the shortest time two successive samples count as taken apart (default
    10 ms, a tracker's usual 100 Hz): N samples after the reference count at least N times
    that, so that samples read together (a USB adapter's burst, or a reference read late and
    the next ones on time) are not taken as taken at once. Timed by their arrival only, on a
    loaded machine a hand at 2 m/s "moved" 247 mm in 76 ms and was rejected."""

    max_speed_m_s: float = 3.0
    max_turn_rad_s: float = 20.0
    min_step_s: float = 0.01

    def __post_init__(self) -> None:
        for name in ("max_speed_m_s", "max_turn_rad_s", "min_step_s"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be a positive number, got {value!r}")


def turn_rad(a: np.ndarray, b: np.ndarray) -> float:
    """The angle (rad, 0..π) of the rotation from orientation ``a`` to ``b`` (3×3 matrices):
    right also where Euler angles trade (a Bird's elevation at ±90°)."""
    cos = (float(np.trace(a.T @ b)) - 1.0) / 2.0
    return math.acos(max(-1.0, min(1.0, cos)))


class StepCheck:
    """Rejects a pose too far from the last accepted one for the time between them.

    The step is measured from the last pose accepted, so that a rejected one never moves the
    reference, and the allowance grows with the time since: after a gap, or from a wrong
    reference, a real pose is accepted again within a fraction of a second. A time that goes
    back (a replay that starts over) starts afresh.
    """

    def __init__(self, limits: HandLimits) -> None:
        self.limits = limits
        self._last: tuple[float, tuple[float, float, float], np.ndarray] | None = None
        self._since = 0  # samples checked since the reference

    def reset(self) -> None:
        """Forget the reference (the source was re-opened: the hand may be anywhere)."""
        self._last = None
        self._since = 0

    def check(self, t: float, position_m: Sequence[float], rotation: np.ndarray) -> str | None:
        """Why the pose at ``t`` (s) is implausible, or None: then it is the new reference."""
        lim = self.limits
        position = (float(position_m[0]), float(position_m[1]), float(position_m[2]))
        self._since += 1
        if self._last is not None and t >= self._last[0]:
            t0, last_position, last_rotation = self._last
            dt = max(t - t0, self._since * lim.min_step_s)
            step = math.dist(position, last_position)
            if step > lim.max_speed_m_s * dt:
                return (
                    f"moved {step * 1000:.0f} mm in {dt * 1000:.0f} ms "
                    f"(over {lim.max_speed_m_s:g} m/s)"
                )
            turn = turn_rad(last_rotation, rotation)
            if turn > lim.max_turn_rad_s * dt:
                return (
                    f"turned {math.degrees(turn):.0f}° in {dt * 1000:.0f} ms "
                    f"(over {lim.max_turn_rad_s:g} rad/s)"
                )
        self._last = (t, position, rotation)
        self._since = 0
        return None


class RejectionReport:
    """Counts rejected samples and says so without flooding the log: the 1st, 10th, 100th…
    rejection with its reason, and a burst (:data:`BURST` within :data:`BURST_WINDOW_S`) once
    as a noisy line, then once more when the line is clean again."""

    BURST = 5
    BURST_WINDOW_S = 1.0

    def __init__(self, log: logging.Logger, what: str) -> None:
        self.log = log
        self.what = what
        self.rejected = 0
        self.noisy = False
        self._recent: list[float] = []
        self._burst_start = 0

    def reject(self, why: str, t: float) -> None:
        """One sample rejected at monotonic ``t`` (s), for the reason ``why``."""
        self.rejected += 1
        n = self.rejected
        if n == 10 ** (len(str(n)) - 1):  # 1, 10, 100, …
            self.log.warning(
                "%s rejected: %s (%d rejected so far, shown at the 1st, 10th, 100th…)",
                self.what,
                why,
                n,
            )
        self._recent = [r for r in self._recent if t - r < self.BURST_WINDOW_S] + [t]
        if not self.noisy and len(self._recent) >= self.BURST:
            self.noisy = True
            self._burst_start = n - len(self._recent)
            self.log.warning(
                "noisy line: %d %ss rejected within %g s (bad cable, ground loop, or another "
                "device on the line?)",
                len(self._recent),
                self.what,
                self.BURST_WINDOW_S,
            )

    def tick(self, t: float) -> None:
        """Called with each accepted sample: a noisy line that stayed clean is said so."""
        if self.noisy and (not self._recent or t - self._recent[-1] >= self.BURST_WINDOW_S):
            self.noisy = False
            self.log.info(
                "line clean again: %d %ss rejected in that burst",
                self.rejected - self._burst_start,
                self.what,
            )
